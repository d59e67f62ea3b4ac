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
    row `k * Q + q`, column the neighbour's point index, ordered by row and, within a row, by
    the neighbour's rank (the core's summation order). One kernel point at a time: contiguous
    `[P]` vectors instead of `[P, K]` temporaries, and the rows come out in order (no sort).
    Weight-free: no gradient."""
    nq = q.shape[0]
    qv, mv = mask.nonzero(as_tuple=True)  # valid (query, rank) pairs, row-major
    cols = idx[qv, mv]
    y = pos[cols] - q[qv]  # [P, 2]
    y0, y1 = y[:, 0].contiguous(), y[:, 1].contiguous()
    inv = torch.tensor(1.0, dtype=torch.float32) / torch.tensor(rho_k, dtype=torch.float32)
    rows, cs, vals = [], [], []
    for k in range(kernel_points.shape[0]):
        ex, ey = y0 - kernel_points[k, 0], y1 - kernel_points[k, 1]
        h = torch.clamp(1.0 - torch.sqrt(ex * ex + ey * ey) * inv, min=0.0)
        p = (h > 0).nonzero().squeeze(1)
        rows.append(qv[p] + k * nq)
        cs.append(cols[p])
        vals.append(h[p])
    return torch.cat(rows), torch.cat(cs), torch.cat(vals)


class _SparseSum(torch.autograd.Function):
    """`A @ f` for a constant sparse `A` given by row-ordered `(rows, cols, vals)`: the gradient of
    `f` is `A^T @ g`, whose CSR form is made only when a gradient is wanted."""

    @staticmethod
    def forward(ctx, rows, cols, vals, shape, f):
        ctx.save_for_backward(rows, cols, vals)
        ctx.shape = shape
        return torch.sparse.mm(csr(rows, cols, vals, shape), f)

    @staticmethod
    def backward(ctx, g):
        if not ctx.needs_input_grad[4]:
            return None, None, None, None, None
        rows, cols, vals = ctx.saved_tensors
        order = torch.argsort(cols, stable=True)
        at = csr(cols[order], rows[order], vals[order], (ctx.shape[1], ctx.shape[0]))
        return None, None, None, None, torch.sparse.mm(at, g)


def csr(rows: torch.Tensor, cols: torch.Tensor, vals: torch.Tensor, shape: tuple) -> torch.Tensor:
    """A CSR matrix of entries already ordered by row (columns within a row as given)."""
    crow = torch.zeros(shape[0] + 1, dtype=torch.int64, device=rows.device)
    crow[1:] = torch.cumsum(torch.bincount(rows, minlength=shape[0]), 0)
    with warnings.catch_warnings():  # "sparse CSR support is in beta": used here only for mm
        warnings.simplefilter("ignore", UserWarning)
        return torch.sparse_csr_tensor(crow, cols, vals, shape)


def aggregate(rows, cols, vals, nq: int, nk: int, feat: torch.Tensor) -> torch.Tensor:
    """`acc [K, Q, C] = sum_m h[q, m, k] feat[idx[q, m]]` from the nonzero influences, as one
    sparse-dense product: only the (neighbour, kernel point) pairs closer than rho_k count (a
    small fraction: each neighbour lies near few of the K points), and no `[Q, M, C]` gather is
    made (issue 14, a faster step)."""
    return _SparseSum.apply(rows, cols, vals, (nk * nq, feat.shape[0]), feat).view(nk, nq, feat.shape[1])


def kpconv(q, pos, feat, idx, mask, kernel_points, weight, rho_k) -> torch.Tensor:
    """The raw KPConv sum (before BN): `[Q, C_out]`. `weight` is `[K, C_in, C_out]`."""
    with torch.no_grad():
        rows, cols, vals = influences(q, pos, idx, mask, kernel_points, rho_k)
    acc = aggregate(rows, cols, vals, q.shape[0], weight.shape[0], feat)
    return torch.einsum("kqc,kco->qo", acc, weight)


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
