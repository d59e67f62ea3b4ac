"""Grid cells, anchors and bounded radius neighbours (SPEC 2, 3, 5; core/src/grid/)."""

from __future__ import annotations

from dataclasses import dataclass

import torch

from .config import Config


def cell_of(cfg: Config, scale: int, pos: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """`(ix, iy)` = floor((x - x_min) / s), in f32, clamped into the grid (anchors.rs `cell_of`)."""
    s = torch.tensor(float(cfg.cell_at(scale)), dtype=torch.float32)
    x_min = torch.tensor(cfg.grid["x_min"], dtype=torch.float32)
    y_min = torch.tensor(cfg.grid["y_min"], dtype=torch.float32)
    ix = torch.floor((pos[:, 0] - x_min) / s)
    iy = torch.floor((pos[:, 1] - y_min) / s)
    ix = ix.clamp(min=0).to(torch.int64).clamp(max=cfg.width(scale) - 1)
    iy = iy.clamp(min=0).to(torch.int64).clamp(max=cfg.height(scale) - 1)
    return ix, iy


def anchor_xy(cfg: Config, scale: int, ix: torch.Tensor, iy: torch.Tensor) -> torch.Tensor:
    """Cell centres `x_min + (ix + 0.5) * s` in f32 (anchors.rs `anchor_of`)."""
    s = torch.tensor(float(cfg.cell_at(scale)), dtype=torch.float32)
    x = torch.tensor(cfg.grid["x_min"], dtype=torch.float32) + (ix.to(torch.float32) + 0.5) * s
    y = torch.tensor(cfg.grid["y_min"], dtype=torch.float32) + (iy.to(torch.float32) + 0.5) * s
    return torch.stack([x, y], dim=1)


@dataclass
class Anchors:
    """The non-empty cells of one scale in order of their first point."""

    cell: torch.Tensor  # [A] linear index iy * W + ix
    count: torch.Tensor  # [A] points per cell
    centroid: torch.Tensor  # [A, 2] mean of the cell's points
    xy: torch.Tensor  # [A, 2] cell centres
    point_anchor: torch.Tensor  # [n] anchor of each point


def build_anchors(cfg: Config, scale: int, pos: torch.Tensor) -> Anchors:
    n = pos.shape[0]
    w = cfg.width(scale)
    ix, iy = cell_of(cfg, scale, pos)
    key = iy * w + ix
    uniq, inv = torch.unique(key, return_inverse=True)
    first = torch.full((uniq.shape[0],), n, dtype=torch.int64)
    first = first.scatter_reduce(0, inv, torch.arange(n), reduce="amin")
    order = torch.argsort(first)  # anchors in first-appearance order
    rank = torch.empty_like(order)
    rank[order] = torch.arange(order.shape[0])
    pa = rank[inv]
    cell = uniq[order]
    a = cell.shape[0]
    count = torch.zeros(a, dtype=torch.int64).index_add_(0, pa, torch.ones(n, dtype=torch.int64))
    sums = torch.zeros(a, 2, dtype=torch.float32).index_add_(0, pa, pos)
    centroid = sums / count.clamp(min=1).to(torch.float32)[:, None]
    xy = anchor_xy(cfg, scale, cell % w, cell // w)
    return Anchors(cell, count, centroid, xy, pa)


def radius_neighbors(q: torch.Tensor, pos: torch.Tensor, radius: float, cap: int,
                     budget: int | None = None) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Neighbours of every query within `radius` (`|x_i - q|^2 <= radius^2` in f32), at most
    `cap` of them: the nearest, ties by lower index (neighbors.rs). Returns `idx [Q, M]`
    (padded with 0), `mask [Q, M]` (bool) and `truncated [Q]` (bool), M = cap.

    Only the points in the 3 x 3 square cells (side a little over the radius) around the query's
    cell are candidates: the points sorted by cell, each query reads three runs of them (one per
    column of cells); the test and the order are the same as over all points (issue 14: a
    faster training step). Queries go in order of their candidate count, in chunks of at most
    `budget` (query, candidate) pairs, so that a chunk pads little (default: 2^15 on the CPU,
    where 2^14–2^16 were level and the fastest of 2^13–2^21, docs/training.md; 2^22 on a GPU,
    where each chunk costs some thirty kernel launches)."""
    nq, n = q.shape[0], pos.shape[0]
    m = max(cap, 1)
    dev = q.device
    r2 = torch.tensor(radius, dtype=torch.float32) * torch.tensor(radius, dtype=torch.float32)
    idx_out = torch.zeros(nq, m, dtype=torch.int64, device=dev)
    mask_out = torch.zeros(nq, m, dtype=torch.bool, device=dev)
    trunc_out = torch.zeros(nq, dtype=torch.bool, device=dev)
    if n == 0 or nq == 0:
        return idx_out, mask_out, trunc_out
    if budget is None:
        budget = 1 << 15 if dev.type == "cpu" else 1 << 22
    lo, width, order = cell_runs(q, pos, radius * (1.0 + 1e-5) + 1e-5)
    total = width.sum(1)
    by_count = torch.argsort(total)
    px, py = pos[:, 0].contiguous(), pos[:, 1].contiguous()
    s = 0
    while s < nq:
        # As many queries (fewest candidates first) as fit the budget at the chunk's widest,
        # its last: k rows fit while k * widths[k - 1] <= budget, which grows with k.
        widths = total[by_count[s:]].clamp(min=1)
        k = max(int((torch.arange(1, widths.shape[0] + 1, device=dev) * widths <= budget).sum()), 1)
        rows = by_count[s:s + k]
        s += k
        cand, in_runs = candidates(lo[rows], width[rows], order)
        qq = q[rows]
        ex = px[cand] - qq[:, 0, None]
        ey = py[cand] - qq[:, 1, None]
        d2 = ex * ex + ey * ey
        inside = (d2 <= r2) & in_runs
        # The nearest m by (distance, index): the bits of a non-negative f32 order as the value
        # does, so the key (bits << 32 | index) is unique and a top-k of it is a stable sort's
        # first m (outside the radius: the largest key, last).
        key = (d2.view(torch.int32).to(torch.int64) << 32) | cand
        key = torch.where(inside, key, torch.full_like(key, torch.iinfo(torch.int64).max))
        take = min(m, cand.shape[1])
        top = torch.topk(key, take, dim=1, largest=False, sorted=True).indices
        ok = torch.gather(inside, 1, top)
        nearest = torch.gather(cand, 1, top)
        idx_out[rows, :take] = torch.where(ok, nearest, torch.zeros_like(nearest))
        mask_out[rows, :take] = ok
        trunc_out[rows] = inside.sum(1) > cap
    return idx_out, mask_out, trunc_out


def cell_runs(q: torch.Tensor, pos: torch.Tensor, side: float):
    """The points bucketed in square cells of `side` (float64 coordinates, so that every point
    within `side` of a query lies in the 3 x 3 cells around the query's): `(lo [Q, 3], width
    [Q, 3], order [n])`, where the points `order[lo[:, c] : lo[:, c] + width[:, c]]` are those of
    column `c` (query column - 1, 0, + 1) of the query's three rows of cells."""
    both = torch.cat([q, pos]).to(torch.float64)
    origin = both.min(0).values
    cell = torch.floor((both - origin) / side).to(torch.int64)
    cell[:, 1] += 1  # rows from 1: a query's row - 1 stays in its column
    height = int(cell[:, 1].max()) + 2
    key = cell[:, 0] * height + cell[:, 1]
    qkey, pkey = key[:q.shape[0]], key[q.shape[0]:]
    sorted_key, order = torch.sort(pkey, stable=True)
    cols = torch.tensor([-height, 0, height], dtype=torch.int64, device=q.device)
    first = qkey[:, None] + cols - 1
    last = qkey[:, None] + cols + 1
    lo = torch.searchsorted(sorted_key, first)
    hi = torch.searchsorted(sorted_key, last, right=True)
    return lo, hi - lo, order


def candidates(lo: torch.Tensor, width: torch.Tensor, order: torch.Tensor):
    """Each query's three runs side by side: `(cand [Q, W], in_runs [Q, W])`, point indices
    padded to the widest query's `W` (padding: in_runs False)."""
    total = width.sum(1)
    w = max(int(total.max()), 1)
    j = torch.arange(w, device=lo.device)[None, :]
    end0 = width[:, 0:1]
    end1 = end0 + width[:, 1:2]
    slot = torch.where(j < end0, lo[:, 0:1] + j,
                       torch.where(j < end1, lo[:, 1:2] + (j - end0), lo[:, 2:3] + (j - end1)))
    cand = order[slot.clamp(min=0, max=order.shape[0] - 1)]
    return cand, j < total[:, None]


def batched_neighbors(queries: list, points: list, radius: float, cap: int):
    """`radius_neighbors` per frame, with indices into the concatenation of `points`."""
    idx_l, mask_l, trunc_l, off = [], [], [], 0
    for q, p in zip(queries, points):
        idx, mask, trunc = radius_neighbors(q, p, radius, cap)
        idx_l.append(idx + off)
        mask_l.append(mask)
        trunc_l.append(trunc)
        off += p.shape[0]
    return torch.cat(idx_l), torch.cat(mask_l), torch.cat(trunc_l)
