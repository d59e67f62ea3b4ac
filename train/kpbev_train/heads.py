"""The heads (SPEC 6; core/src/nn/head.rs), one per class group: a tower of 3x3 conv -> BN ->
ReLU, then a 3x3 classification conv (logits) and a 3x3 regression conv (6 standardised
outputs `[cos, sin, dx, dy, log w, log l]`), both with a bias."""

from __future__ import annotations

import math

import torch
from torch import nn

from .backbone import ConvBn
from .config import REG_OUTPUTS, Config


class Head(nn.Module):
    def __init__(self, cfg: Config, classes: int):
        super().__init__()
        hc, c_in, tower = cfg.head_channels, cfg.fpn_channels, []
        for _ in range(cfg.head_convs):
            tower.append(ConvBn(c_in, hc, 3, 1, cfg.bn_eps))
            c_in = hc
        self.tower = nn.ModuleList(tower)
        self.cls = nn.Conv2d(c_in, classes, 3, padding=1)
        self.reg = nn.Conv2d(c_in, REG_OUTPUTS, 3, padding=1)
        nn.init.normal_(self.cls.weight, std=0.01)
        nn.init.constant_(self.cls.bias, -math.log(99.0))
        nn.init.normal_(self.reg.weight, std=0.01)
        nn.init.zeros_(self.reg.bias)

    def forward(self, x):
        for t in self.tower:
            x = torch.relu(t(x))
        return self.cls(x), self.reg(x)


class Heads(nn.ModuleList):
    def __init__(self, cfg: Config):
        super().__init__([Head(cfg, g.classes) for g in cfg.groups])

    def forward(self, x):
        outs = [h(x) for h in self]
        return torch.cat([c for c, _ in outs], 1), torch.cat([r for _, r in outs], 1)
