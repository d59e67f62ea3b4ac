"""The PIXOR-like backbone (SPEC 6; core/src/nn/backbone.rs): a stem of 3x3 conv -> BN -> ReLU,
then four residual stages, each starting with a stride-2 unit whose shortcut is a 1x1 stride-2
conv -> BN; multi-scale models concatenate the grid of the next scale to stages 1..3's input."""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from .config import STAGES, Config
from .grid_conv import anchor_conv3x3


class ConvBn(nn.Module):
    """Unit `P`: `P.weight [C_out, C_in, k, k]` (no bias, padding k/2) -> `P.bn`."""

    def __init__(self, c_in: int, c_out: int, k: int, stride: int, eps: float):
        super().__init__()
        self.k, self.stride = k, stride
        self.weight = nn.Parameter(torch.empty(c_out, c_in, k, k))
        nn.init.kaiming_normal_(self.weight, nonlinearity="relu")
        self.bn = nn.BatchNorm2d(c_out, eps=eps)

    def forward(self, x: torch.Tensor, cells: torch.Tensor | None = None) -> torch.Tensor:
        """`cells`: the flat anchor cells of a rendered grid `x` (zero elsewhere), for the
        anchor-only backward of `grid_conv` (3x3 stride 1 only)."""
        if cells is not None and self.k == 3 and self.stride == 1:
            return self.bn(anchor_conv3x3(x, self.weight, cells))
        if self.k == 1 and self.stride > 1:
            # The same products as a strided 1x1 conv, but its backward is a plain conv: the
            # strided one's input gradient was far slower than its forward in oneDNN (issue 14).
            return self.bn(F.conv2d(x[:, :, :: self.stride, :: self.stride], self.weight))
        return self.bn(F.conv2d(x, self.weight, stride=self.stride, padding=self.k // 2))


class Block(nn.Module):
    def __init__(self, cfg: Config, c_in: int, width: int, c_out: int, first: bool):
        super().__init__()
        stride = 2 if first else 1
        eps = cfg.bn_eps
        self.basic = cfg.block == "basic"
        if first:
            self.downsample = ConvBn(c_in, c_out, 1, 2, eps)
        else:
            self.downsample = None
        if self.basic:
            self.conv1 = ConvBn(c_in, width, 3, stride, eps)
            self.conv2 = ConvBn(width, width, 3, 1, eps)
        else:
            self.conv1 = ConvBn(c_in, width, 1, 1, eps)
            self.conv2 = ConvBn(width, width, 3, stride, eps)
            self.conv3 = ConvBn(width, c_out, 1, 1, eps)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        short = self.downsample(x) if self.downsample is not None else x
        if self.basic:
            y = self.conv2(torch.relu(self.conv1(x)))
        else:
            y = self.conv3(torch.relu(self.conv2(torch.relu(self.conv1(x)))))
        return torch.relu(short + y)


class Stage(nn.Module):
    def __init__(self, cfg: Config, s: int):
        super().__init__()
        c_in, w, o = cfg.stage_in(s), cfg.widths[s], cfg.stage_out(s)
        self.blocks = nn.ModuleList([Block(cfg, c_in if b == 0 else o, w, o, b == 0) for b in range(cfg.blocks[s])])

    def forward(self, x):
        for b in self.blocks:
            x = b(x)
        return x


class Backbone(nn.Module):
    def __init__(self, cfg: Config):
        super().__init__()
        self.scales = cfg.scales
        c_in, stem = cfg.render_channels, []
        for _ in range(cfg.stem_convs):
            stem.append(ConvBn(c_in, cfg.stem_channels, 3, 1, cfg.bn_eps))
            c_in = cfg.stem_channels
        self.stem = nn.ModuleList(stem)
        self.stages = nn.ModuleList([Stage(cfg, s) for s in range(STAGES)])

    def forward(self, grids: list, cells: torch.Tensor | None = None) -> tuple[torch.Tensor, list]:
        """`grids[i]`: `[B, 64, H_i, W_i]`; `cells`: the flat anchor cells of `grids[0]` (optional,
        a faster backward). Returns the stem output and each stage's output (without the
        concatenated grid)."""
        x = grids[0]
        for n, conv in enumerate(self.stem):
            x = torch.relu(conv(x, cells if n == 0 else None))
        stem = x
        outs = []
        for s, stage in enumerate(self.stages):
            x = stage(x)
            outs.append(x)
            if s + 1 < self.scales:
                x = torch.cat([x, grids[s + 1].to(x.dtype)], dim=1)
        return stem, outs
