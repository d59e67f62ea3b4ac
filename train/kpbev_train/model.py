"""The whole network (SPEC 1-7) as one module whose parameter names are the model file's tensor
names (docs/model-format.md): `preprocess.{l}`, `render.{i}.*`, `backbone.*`, `fpn.*`, `heads.{g}.*`."""

from __future__ import annotations

import numpy as np
import torch
from torch import nn

from .backbone import Backbone
from .config import Config, unit_kernel
from .decode import decode
from .fpn import Fpn
from .frame import Frame
from .heads import Heads
from .preprocess import Preprocess
from .render import batch_anchors, make_renderer, scatter


class KpbevNet(nn.Module):
    def __init__(self, cfg: Config, seed: int = 0):
        super().__init__()
        self.cfg = cfg
        self.preprocess = Preprocess(cfg) if cfg.preprocess else None
        self.render = nn.ModuleList([make_renderer(cfg, i) for i in range(cfg.scales)])
        self.backbone = Backbone(cfg)
        self.fpn = Fpn(cfg)
        self.heads = Heads(cfg)
        self.init_kernel_points(seed)

    def kpconv_layers(self):
        """The KPConv units in execution order, with their radius."""
        out = []
        if self.preprocess is not None:
            out += [(f"preprocess.{l}", m) for l, m in enumerate(self.preprocess)]
        if self.cfg.renderer == "kpbev":
            out += [(f"render.{i}.kpconv", r.kpconv) for i, r in enumerate(self.render)]
        return out

    def init_kernel_points(self, seed: int) -> None:
        """The unit table scaled by each layer's rho and rotated by a seeded random angle."""
        rng = np.random.default_rng(seed)
        for _, m in self.kpconv_layers():
            k = m.kernel_points.shape[0]
            rot = rng.uniform(0.0, 2.0 * np.pi)
            c, s = np.cos(rot), np.sin(rot)
            u = unit_kernel(k)
            pts = np.stack([c * u[:, 0] - s * u[:, 1], s * u[:, 0] + c * u[:, 1]], 1) * m.rho
            m.kernel_points.copy_(torch.from_numpy(pts.astype(np.float32)))

    def forward(self, frames: list, keep: dict | None = None):
        """`frames`: a list of `Frame` (or `(pos, feat)` pairs). Returns `(cls, reg)` head maps
        `[B, num_classes, Hh, Wh]`, `[B, groups * 6, Hh, Wh]`. With `keep`, every stage's output
        is stored in it (for the golden files)."""
        grids, cells = self.point_stages(frames, keep)
        return self.cnn(grids, cells, keep)

    def point_stages(self, frames: list, keep: dict | None = None) -> tuple[list, torch.Tensor]:
        """Preprocessing and grid rendering: one `[B, C_i, H_i, W_i]` grid per scale, and the flat
        cells (`b * H * W + cell`) of the first grid's anchors."""
        cfg = self.cfg
        dev = next(self.parameters()).device
        pos_list, feat_list = [], []
        for f in frames:
            p, x = (f.pos, f.feat) if isinstance(f, Frame) else f
            pos_list.append(torch.as_tensor(p, dtype=torch.float32, device=dev).reshape(-1, 2))
            feat_list.append(torch.as_tensor(x, dtype=torch.float32, device=dev).reshape(-1, 5))
        b = len(frames)
        pos = torch.cat(pos_list)
        feat = torch.cat(feat_list)
        if self.preprocess is not None:
            feat = self.preprocess.forward_points(pos_list, feat)
        if keep is not None:
            keep["point_feat"] = feat
        grids = []
        for i, r in enumerate(self.render):
            anchors = batch_anchors(cfg, i, [p.cpu() for p in pos_list])
            anchors = type(anchors)(*(v.to(dev) if torch.is_tensor(v) else v for v in vars(anchors).values()))
            extra = {} if keep is not None else None
            if cfg.renderer == "kpbev":
                rows = r(pos, feat, anchors, pos_list, keep=extra)
            else:
                rows = r(pos, feat, anchors)
            grids.append(scatter(cfg, i, anchors, rows, b))
            if i == 0:
                cells = anchors.frame * (cfg.height(0) * cfg.width(0)) + anchors.cell
            if keep is not None:
                keep[f"anchors.{i}"] = anchors
                keep[f"render.{i}"] = rows
        return grids, cells

    def cnn(self, grids: list, cells: torch.Tensor | None = None, keep: dict | None = None):
        """Backbone, FPN and heads on the rendered grids: `(cls, reg)`. `cells` (from
        `point_stages`) gives the stem the anchor-only backward of `grid_conv`."""
        cfg = self.cfg
        stem, stages = self.backbone(grids, cells)
        levels = self.fpn(stages)
        cls, reg = self.heads(levels[cfg.head_stage])
        if keep is not None:
            keep["stem"] = stem
            keep["stages"] = stages
            keep["fpn"] = levels
        return cls, reg

    @torch.no_grad()
    def detect(self, frame, max_detections: int = 500):
        was = self.training
        self.eval()
        cls, reg = self([frame])
        self.train(was)
        return decode(self.cfg, cls[0].cpu().numpy(), reg[0].cpu().numpy(), max_detections)
