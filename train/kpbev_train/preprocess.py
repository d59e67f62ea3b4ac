"""The optional preprocessing of KPPillars / KPPillarsBEV (SPEC 4; core/src/point/preprocess.rs):
KPConv layers on all points (queries = supports, within each frame), each KPConv -> BN ->
ReLU, no residual; the output is `[raw 5 | 64]`."""

from __future__ import annotations

import torch
from torch import nn

from .config import RAW_FEATURES, Config
from .grid import batched_neighbors
from .kpconv import KPConvBn


class Preprocess(nn.ModuleList):
    def __init__(self, cfg: Config):
        p = cfg.preprocess
        c_in, mods = RAW_FEATURES, []
        for _ in range(p["layers"]):
            mods.append(KPConvBn(c_in, p["channels"], cfg.kernel_points, p["rho"], p["rho_k"], cfg.bn_eps))
            c_in = p["channels"]
        super().__init__(mods)
        self.rho = p["rho"]
        self.cap = cfg.max_neighbors

    def forward_points(self, pos_list: list, feat: torch.Tensor) -> torch.Tensor:
        """All frames' points concatenated: `[N, 5]` -> `[N, 5 + 64]`."""
        idx, mask, _ = batched_neighbors(pos_list, pos_list, self.rho, self.cap)
        pos = torch.cat(pos_list)
        x = feat
        for layer in self:
            x = layer(pos, pos, x, idx, mask)
        return torch.cat([feat, x], dim=1)
