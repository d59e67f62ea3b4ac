"""The FPN (SPEC 6; core/src/nn/fpn.rs): top-down from stage 4 with 1x1 laterals (conv -> BN, no
ReLU); each step up is nearest x2 upsampling, a 3x3 conv -> BN -> ReLU, plus the lateral of the
level below, down to the head stride."""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from .backbone import ConvBn
from .config import STAGES, Config


class Fpn(nn.Module):
    def __init__(self, cfg: Config):
        super().__init__()
        f, h = cfg.fpn_channels, cfg.head_stage
        self.head_stage = h
        self.lateral = nn.ModuleDict({str(j): ConvBn(cfg.stage_out(j), f, 1, 1, cfg.bn_eps) for j in range(h, STAGES)})
        self.up = nn.ModuleDict({str(j): ConvBn(f, f, 3, 1, cfg.bn_eps) for j in range(h, STAGES - 1)})

    def forward(self, stages: list) -> dict:
        """Returns every level `{j: [B, F, H_{j+1}, W_{j+1}]}`; the head input is level `head_stage`."""
        top = STAGES - 1
        level = self.lateral[str(top)](stages[top])
        levels = {top: level}
        for j in range(top - 1, self.head_stage - 1, -1):
            up = F.interpolate(level, scale_factor=2, mode="nearest")
            level = torch.relu(self.up[str(j)](up)) + self.lateral[str(j)](stages[j])
            levels[j] = level
        return levels
