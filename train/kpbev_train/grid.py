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
                     chunk: int = 4096) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Neighbours of every query within `radius` (`|x_i - q|^2 <= radius^2` in f32), at most
    `cap` of them: the nearest, ties by lower index (neighbors.rs). Returns `idx [Q, M]`
    (padded with 0), `mask [Q, M]` (bool) and `truncated [Q]` (bool), M = cap.

    Only the points whose x is within the radius (plus a margin) of the query's are candidates:
    the points sorted by x, each query reads one window of them; the test and the order are the
    same as over all points (issue 14: a faster training step)."""
    nq, n = q.shape[0], pos.shape[0]
    m = max(cap, 1)
    dev = q.device
    r2 = torch.tensor(radius, dtype=torch.float32) * torch.tensor(radius, dtype=torch.float32)
    idx_out = torch.zeros(nq, m, dtype=torch.int64, device=dev)
    mask_out = torch.zeros(nq, m, dtype=torch.bool, device=dev)
    trunc_out = torch.zeros(nq, dtype=torch.bool, device=dev)
    if n == 0 or nq == 0:
        return idx_out, mask_out, trunc_out
    xs, by_x = torch.sort(pos[:, 0])
    reach = radius * (1.0 + 1e-5) + 1e-5  # wider than the f32 test: the test decides
    for s in range(0, nq, chunk):
        qq = q[s:s + chunk]
        lo = torch.searchsorted(xs, qq[:, 0] - reach)
        hi = torch.searchsorted(xs, qq[:, 0] + reach, right=True)
        width = max(int((hi - lo).max()), 1)
        slot = lo[:, None] + torch.arange(width, device=dev)
        in_window = slot < hi[:, None]
        cand = by_x[slot.clamp(max=n - 1)]  # [q, width] point indices
        ex = pos[cand, 0] - qq[:, 0, None]
        ey = pos[cand, 1] - qq[:, 1, None]
        d2 = ex * ex + ey * ey
        inside = (d2 <= r2) & in_window
        # The nearest m by (distance, index): the bits of a non-negative f32 order as the value
        # does, so the key (bits << 32 | index) is unique and a top-k of it is a stable sort's
        # first m (outside the radius: +inf, last).
        d2 = torch.where(inside, d2, torch.full_like(d2, float("inf")))
        key = (d2.view(torch.int32).to(torch.int64) << 32) | cand
        key = torch.where(inside, key, torch.full_like(key, torch.iinfo(torch.int64).max))
        take = min(m, width)
        top = torch.topk(key, take, dim=1, largest=False, sorted=True).indices
        ok = torch.gather(inside, 1, top)
        order = torch.gather(cand, 1, top)
        idx_out[s:s + chunk, :take] = torch.where(ok, order, torch.zeros_like(order))
        mask_out[s:s + chunk, :take] = ok
        trunc_out[s:s + chunk] = inside.sum(1) > cap
    return idx_out, mask_out, trunc_out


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
