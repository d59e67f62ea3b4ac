"""The loss (SPEC 8): sigmoid focal loss (alpha 0.25, gamma 2) over all head cells plus
smooth-L1 (beta 1/9) over the positive cells on standardised regression targets, each
normalised by the number of positive cells; total = cls + reg."""

from __future__ import annotations

import torch
import torch.nn.functional as F

from .config import REG_OUTPUTS


def focal_loss(logits: torch.Tensor, target: torch.Tensor, alpha: float = 0.25, gamma: float = 2.0) -> torch.Tensor:
    p = torch.sigmoid(logits)
    ce = F.binary_cross_entropy_with_logits(logits, target, reduction="none")
    p_t = p * target + (1 - p) * (1 - target)
    a_t = alpha * target + (1 - alpha) * (1 - target)
    return (a_t * (1 - p_t) ** gamma * ce).sum()


def detection_loss(cls, reg, cls_t, reg_t, pos, beta: float = 1.0 / 9.0) -> dict:
    """`cls [B, C, H, W]`, `reg [B, G*6, H, W]`, targets alike, `pos [B, G, H, W]` (bool)."""
    n_pos = pos.sum().clamp(min=1).to(cls.dtype)
    l_cls = focal_loss(cls, cls_t) / n_pos
    b, g6, h, w = reg.shape
    g = g6 // REG_OUTPUTS
    r = reg.view(b, g, REG_OUTPUTS, h, w).permute(0, 1, 3, 4, 2)[pos]
    t = reg_t.view(b, g, REG_OUTPUTS, h, w).permute(0, 1, 3, 4, 2)[pos]
    l_reg = F.smooth_l1_loss(r, t, beta=beta, reduction="sum") / n_pos if r.numel() else reg.sum() * 0.0
    return {"loss": l_cls + l_reg, "cls": l_cls.detach(), "reg": l_reg.detach(), "positives": n_pos.detach()}
