"""The first conv on a rendered grid (the stem's), with a backward that reads only the anchor
cells (issue 14, a faster training step). The grid is zero off its anchors, so of the dense conv
backward only the terms at anchor cells are nonzero: the weight gradient is
`sum_a x_a (x) g[a - d]` and the input gradient is needed at the anchors alone (the renderer's
scatter reads it there). Forward is the dense conv itself; the gradients are the same sums,
taken in another order (float rounding only)."""

from __future__ import annotations

import torch
import torch.nn.functional as F


class AnchorConv3x3(torch.autograd.Function):
    """`conv2d(x, w, padding=1)` for `x [B, C, H, W]` that is zero except at the flat cells
    `cells [A]` (`b * H * W + row * W + col`), `w [O, C, 3, 3]`."""

    @staticmethod
    def forward(ctx, x: torch.Tensor, w: torch.Tensor, cells: torch.Tensor) -> torch.Tensor:
        b, c, h, wd = x.shape
        rows = x.permute(0, 2, 3, 1).reshape(b * h * wd, c)[cells]
        ctx.save_for_backward(rows, w, cells)
        ctx.shape = (b, c, h, wd)
        return F.conv2d(x, w, padding=1)

    @staticmethod
    def backward(ctx, g: torch.Tensor):
        rows, w, cells = ctx.saved_tensors
        b, c, h, wd = ctx.shape
        o = w.shape[0]
        frame, cell = cells // (h * wd), cells % (h * wd)
        i, j = cell // wd, cell % wd
        gp = F.pad(g, (1, 1, 1, 1)).permute(0, 2, 3, 1)  # [B, H + 2, W + 2, O]
        # x at (i, j) feeds y at (i + 1 - u, j + 1 - v) for tap (u, v): padded (i + 2 - u, j + 2 - v).
        taps = [gp[frame, i + 2 - u, j + 2 - v] for u in range(3) for v in range(3)]  # 9 x [A, O]
        gt = torch.stack(taps, 2)  # [A, O, 9]
        wm = w.reshape(o, c, 9)
        gx = gw = None
        if ctx.needs_input_grad[0]:
            gx_rows = gt.reshape(-1, o * 9) @ wm.permute(0, 2, 1).reshape(o * 9, c)  # [A, C]
            gx = g.new_zeros(b * h * wd, c).index_copy(0, cells, gx_rows)
            gx = gx.view(b, h, wd, c).permute(0, 3, 1, 2)
        if ctx.needs_input_grad[1]:
            gw = (rows.t() @ gt.reshape(-1, o * 9)).view(c, o, 9).permute(1, 0, 2).reshape(o, c, 3, 3)
        return gx, gw, None


def anchor_conv3x3(x: torch.Tensor, w: torch.Tensor, cells: torch.Tensor) -> torch.Tensor:
    """`AnchorConv3x3` when a gradient is wanted, the plain conv otherwise."""
    if torch.is_grad_enabled() and (x.requires_grad or w.requires_grad):
        return AnchorConv3x3.apply(x, w, cells)
    return F.conv2d(x, w, padding=1)
