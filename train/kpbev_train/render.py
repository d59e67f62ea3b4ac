"""Grid renderers (SPEC 5; core/src/render/): PointPillars and KPBEV, one per scale with its own
weights, over a batch of frames (points concatenated, anchors found per frame)."""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import nn

from .config import Config
from .grid import build_anchors, radius_neighbors
from .kpconv import KPConvBn


class LinearBn(nn.Module):
    """Unit `P`: `P.weight [C_out, C_in]` (no bias) -> `P.bn` -> ReLU."""

    def __init__(self, c_in: int, c_out: int, eps: float):
        super().__init__()
        self.weight = nn.Parameter(torch.empty(c_out, c_in))
        nn.init.kaiming_normal_(self.weight, nonlinearity="relu")
        self.bn = nn.BatchNorm1d(c_out, eps=eps)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return torch.relu(self.bn(x @ self.weight.t()))


@dataclass
class BatchAnchors:
    """Anchors of all frames at one scale; indices are into the concatenated points."""

    cell: torch.Tensor  # [A]
    count: torch.Tensor  # [A]
    centroid: torch.Tensor  # [A, 2]
    xy: torch.Tensor  # [A, 2]
    point_anchor: torch.Tensor  # [N] global anchor index of each point
    frame: torch.Tensor  # [A] frame of each anchor
    per_frame: list  # [(first anchor, count)] per frame


def batch_anchors(cfg: Config, scale: int, pos_list: list) -> BatchAnchors:
    parts, off, per = [], 0, []
    for p in pos_list:
        a = build_anchors(cfg, scale, p)
        per.append((off, a.cell.shape[0]))
        parts.append((a, off))
        off += a.cell.shape[0]
    return BatchAnchors(
        cell=torch.cat([a.cell for a, _ in parts]),
        count=torch.cat([a.count for a, _ in parts]),
        centroid=torch.cat([a.centroid for a, _ in parts]),
        xy=torch.cat([a.xy for a, _ in parts]),
        point_anchor=torch.cat([a.point_anchor + o for a, o in parts]),
        frame=torch.cat([torch.full((a.cell.shape[0],), b, dtype=torch.int64) for b, (a, _) in enumerate(parts)]),
        per_frame=per,
    )


def scatter(cfg: Config, scale: int, anchors: BatchAnchors, rows: torch.Tensor, batch: int) -> torch.Tensor:
    """Anchor features `[A, C]` onto `[B, C, H, W]` grids; empty cells are 0."""
    h, w = cfg.height(scale), cfg.width(scale)
    # A channels-last view: oneDNN's forward convs run faster on it than on NCHW on the CPU.
    c = rows.shape[1]
    grid = rows.new_zeros(batch, h * w, c)
    grid[anchors.frame, anchors.cell] = rows
    return grid.view(batch, h * w, c).permute(0, 2, 1).reshape(batch, c, h, w)


class PillarsRenderer(nn.Module):
    """Per point `[f | x - x_mean | y - y_mean | x - x_p | y - y_p]` -> Linear -> BN -> ReLU, max
    over the cell's points (pillars.rs)."""

    def __init__(self, cfg: Config, scale: int):
        super().__init__()
        self.linear = LinearBn(cfg.point_channels() + 4, cfg.render_channels, cfg.bn_eps)

    def forward(self, pos, feat, anchors: BatchAnchors, pos_list=None) -> torch.Tensor:
        pa = anchors.point_anchor
        m = anchors.centroid[pa]
        centre = anchors.xy[pa]
        extra = torch.stack([pos[:, 0] - m[:, 0], pos[:, 1] - m[:, 1],
                             pos[:, 0] - centre[:, 0], pos[:, 1] - centre[:, 1]], dim=1)
        x = self.linear(torch.cat([feat, extra], dim=1))
        out = x.new_zeros(anchors.cell.shape[0], x.shape[1])
        # ReLU outputs are >= 0, so a max that starts at 0 is the max over the real points.
        return out.scatter_reduce(0, pa[:, None].expand_as(x), x, reduce="amax", include_self=True)


class KpbevRenderer(nn.Module):
    """Per point `[f | x - x_a (2) | x - x_c (2) | x_c (2) | n]` -> Linear -> BN -> ReLU; KPConv at
    every anchor over the points within rho_i -> BN -> ReLU; Linear -> BN -> ReLU (kpbev.rs)."""

    def __init__(self, cfg: Config, scale: int):
        super().__init__()
        rc = cfg.render_channels
        self.rho, self.rho_k = cfg.kpbev_radius(scale)
        self.cap = cfg.max_neighbors
        self.linear1 = LinearBn(cfg.point_channels() + 7, rc, cfg.bn_eps)
        self.kpconv = KPConvBn(rc, rc, cfg.kernel_points, self.rho, self.rho_k, cfg.bn_eps)
        self.linear2 = LinearBn(rc, rc, cfg.bn_eps)

    def point_features(self, pos, feat, anchors: BatchAnchors) -> torch.Tensor:
        pa = anchors.point_anchor
        xa = anchors.xy[pa]
        m = anchors.centroid[pa]
        cnt = anchors.count[pa].to(torch.float32)
        extra = torch.stack([pos[:, 0] - xa[:, 0], pos[:, 1] - xa[:, 1], pos[:, 0] - m[:, 0],
                             pos[:, 1] - m[:, 1], m[:, 0], m[:, 1], cnt], dim=1)
        return self.linear1(torch.cat([feat, extra], dim=1))

    def neighbors(self, anchors: BatchAnchors, pos_list: list):
        idx_l, mask_l, off = [], [], 0
        for (a0, na), p in zip(anchors.per_frame, pos_list):
            idx, mask, _ = radius_neighbors(anchors.xy[a0:a0 + na], p, self.rho, self.cap)
            idx_l.append(idx + off)
            mask_l.append(mask)
            off += p.shape[0]
        return torch.cat(idx_l), torch.cat(mask_l)

    def forward(self, pos, feat, anchors: BatchAnchors, pos_list=None, keep=None) -> torch.Tensor:
        pf = self.point_features(pos, feat, anchors)
        idx, mask = self.neighbors(anchors, pos_list)
        kp = self.kpconv(anchors.xy, pos, pf, idx, mask)
        out = self.linear2(kp)
        if keep is not None:
            keep.update(point_feat=pf, kpconv=kp)
        return out


def make_renderer(cfg: Config, scale: int) -> nn.Module:
    return PillarsRenderer(cfg, scale) if cfg.renderer == "pointpillars" else KpbevRenderer(cfg, scale)
