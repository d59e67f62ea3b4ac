"""Rigid 2D KPConv (SPEC 3; core/src/point/kpconv.rs): `f_q = sum_i sum_k h_k(x_i - q) f_i W_k`,
`h_k(y) = max(0, 1 - |y - x_k| / rho_k)`, a plain sum over the neighbours, no bias; the layer
is KPConv -> BatchNorm -> ReLU, as the core runs it."""

from __future__ import annotations

import warnings

import torch
from torch import nn


def influences(q: torch.Tensor, pos: torch.Tensor, idx: torch.Tensor, mask: torch.Tensor,
               kernel_points: torch.Tensor, rho_k: float) -> tuple:
    """The nonzero influences `h_k(x_i - q) > 0` of the valid neighbours as `(rows, cols, vals)`:
    row `q * K + k`, column the neighbour's point index, ordered by row and, within a row, by
    the neighbour's rank (the core's summation order). Weight-free: no gradient."""
    nk = kernel_points.shape[0]
    qv, mv = mask.nonzero(as_tuple=True)  # valid (query, rank) pairs, row-major
    cols = idx[qv, mv]
    y = pos[cols] - q[qv]  # [P, 2]
    ex = y[:, None, 0] - kernel_points[None, :, 0]
    ey = y[:, None, 1] - kernel_points[None, :, 1]
    inv = torch.tensor(1.0, dtype=torch.float32) / torch.tensor(rho_k, dtype=torch.float32)
    h = torch.clamp(1.0 - torch.sqrt(ex * ex + ey * ey) * inv, min=0.0)  # [P, K]
    p, k = (h > 0).nonzero(as_tuple=True)  # ordered by (query, rank, k)
    rows = qv[p] * nk + k
    order = torch.argsort(rows, stable=True)  # by (query, k), ranks kept in order
    return rows[order], cols[p][order], h[p, k][order]


class _SparseSum(torch.autograd.Function):
    """`a @ f` for a constant sparse CSR matrix `a` (its transpose `at` given too): the gradient
    of `f` is `at @ g`."""

    @staticmethod
    def forward(ctx, a, at, f):
        ctx.at = at
        return torch.sparse.mm(a, f)

    @staticmethod
    def backward(ctx, g):
        return None, None, torch.sparse.mm(ctx.at, g) if ctx.needs_input_grad[2] else None


def csr(rows: torch.Tensor, cols: torch.Tensor, vals: torch.Tensor, shape: tuple) -> torch.Tensor:
    """A CSR matrix of entries already ordered by row (columns within a row as given)."""
    crow = torch.zeros(shape[0] + 1, dtype=torch.int64)
    crow[1:] = torch.cumsum(torch.bincount(rows, minlength=shape[0]), 0)
    with warnings.catch_warnings():  # "sparse CSR support is in beta": used here only for mm
        warnings.simplefilter("ignore", UserWarning)
        return torch.sparse_csr_tensor(crow, cols, vals, shape)


def aggregate(rows, cols, vals, nq: int, nk: int, feat: torch.Tensor) -> torch.Tensor:
    """`acc [Q, K, C] = sum_m h[q, m, k] feat[idx[q, m]]` from the nonzero influences, as one
    sparse-dense product: only the (neighbour, kernel point) pairs closer than rho_k count
    (about 7 % of them on Astyx), and no `[Q, M, C]` gather is made (issue 14, a faster step)."""
    n = feat.shape[0]
    a = csr(rows, cols, vals, (nq * nk, n))
    order = torch.argsort(cols, stable=True)
    at = csr(cols[order], rows[order], vals[order], (n, nq * nk))
    return _SparseSum.apply(a, at, feat).view(nq, nk, feat.shape[1])


def kpconv(q, pos, feat, idx, mask, kernel_points, weight, rho_k) -> torch.Tensor:
    """The raw KPConv sum (before BN): `[Q, C_out]`. `weight` is `[K, C_in, C_out]`."""
    k, c_in, c_out = weight.shape
    with torch.no_grad():
        rows, cols, vals = influences(q, pos, idx, mask, kernel_points, rho_k)
    acc = aggregate(rows, cols, vals, q.shape[0], k, feat)
    return acc.reshape(-1, k * c_in) @ weight.reshape(k * c_in, c_out)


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
