"""Rigid 2D KPConv (SPEC 3; core/src/point/kpconv.rs): `f_q = sum_i sum_k h_k(x_i - q) f_i W_k`,
`h_k(y) = max(0, 1 - |y - x_k| / rho_k)`, a plain sum over the neighbours, no bias; the layer
is KPConv -> BatchNorm -> ReLU, as the core runs it."""

from __future__ import annotations

import torch
from torch import nn


def kernel_weights(q: torch.Tensor, pos: torch.Tensor, idx: torch.Tensor, mask: torch.Tensor,
                   kernel_points: torch.Tensor, rho_k: float) -> torch.Tensor:
    """Influences `h [Q, M, K]` of every kernel point on every neighbour (0 for padding)."""
    y = pos[idx] - q[:, None, :]  # [Q, M, 2]
    ex = y[:, :, None, 0] - kernel_points[None, None, :, 0]
    ey = y[:, :, None, 1] - kernel_points[None, None, :, 1]
    inv = torch.tensor(1.0, dtype=torch.float32) / torch.tensor(rho_k, dtype=torch.float32)
    h = 1.0 - torch.sqrt(ex * ex + ey * ey) * inv
    h = torch.clamp(h, min=0.0)
    return h * mask[:, :, None].to(h.dtype)


def kpconv(q, pos, feat, idx, mask, kernel_points, weight, rho_k) -> torch.Tensor:
    """The raw KPConv sum (before BN): `[Q, C_out]`. `weight` is `[K, C_in, C_out]`."""
    h = kernel_weights(q, pos, idx, mask, kernel_points, rho_k)
    f = feat[idx]  # [Q, M, C_in]
    acc = torch.einsum("qmk,qmc->qkc", h, f)  # sum over neighbours first, as the core does
    return torch.einsum("qkc,kco->qo", acc, weight)


class KPConvBn(nn.Module):
    """Unit `P`: `P.kernel_points [K, 2]` (metres), `P.weight [K, C_in, C_out]`, `P.bn`."""

    def __init__(self, c_in: int, c_out: int, k: int, rho: float, rho_k: float, eps: float):
        super().__init__()
        self.rho, self.rho_k = float(rho), float(rho_k)
        self.register_buffer("kernel_points", torch.zeros(k, 2))
        self.weight = nn.Parameter(torch.empty(k, c_in, c_out))
        nn.init.normal_(self.weight, std=(2.0 / (c_in * k)) ** 0.5)
        self.bn = nn.BatchNorm1d(c_out, eps=eps)

    def forward(self, q, pos, feat, idx, mask) -> torch.Tensor:
        out = kpconv(q, pos, feat, idx, mask, self.kernel_points, self.weight, self.rho_k)
        return torch.relu(self.bn(out))
