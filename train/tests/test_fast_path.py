"""The faster training step (issue 14) computes what the plain forms do: the anchor-only stem
backward, the sparse KPConv sums and the bucketed neighbour search, each against the dense
form written out here."""

import torch
import torch.nn.functional as F

from kpbev_train.grid import radius_neighbors
from kpbev_train.grid_conv import anchor_conv3x3
from kpbev_train.kpconv import kpconv


def rel(a, b):
    return float((a - b).abs().max() / b.abs().max())


def test_anchor_conv_gradients_equal_the_dense_conv():
    torch.manual_seed(0)
    b, c, h, w, o = 2, 8, 12, 10, 5
    cells = torch.randperm(b * h * w)[:30]
    rows = torch.randn(30, c, dtype=torch.float64, requires_grad=True)
    weight = torch.randn(o, c, 3, 3, dtype=torch.float64, requires_grad=True)
    g = torch.randn(b, o, h, w, dtype=torch.float64)
    out = []
    for fast in (False, True):
        rows.grad, weight.grad = None, None
        x = rows.new_zeros(b * h * w, c).index_copy(0, cells, rows).view(b, h * w, c)
        x = x.permute(0, 2, 1).reshape(b, c, h, w)
        y = anchor_conv3x3(x, weight, cells) if fast else F.conv2d(x, weight, padding=1)
        (y * g).sum().backward()
        out.append((y.detach(), rows.grad.clone(), weight.grad.clone()))
    for a, d in zip(*out):
        assert rel(a, d) < 1e-12  # float64: the same sums, in another order


def dense_kpconv(q, pos, feat, idx, mask, kp, weight, rho_k):
    y = pos[idx] - q[:, None, :]
    d = torch.sqrt((y[:, :, None, 0] - kp[:, 0]) ** 2 + (y[:, :, None, 1] - kp[:, 1]) ** 2)
    h = torch.clamp(1.0 - d / rho_k, min=0.0) * mask[:, :, None]
    return torch.einsum("qmk,qmc,kco->qo", h, feat[idx], weight)


def test_sparse_kpconv_equals_the_dense_sum():
    torch.manual_seed(1)
    pos = torch.rand(300, 2) * 20
    q = pos[:120]
    idx, mask, _ = radius_neighbors(q, pos, 2.5, 16)
    kp = torch.randn(15, 2) * 1.2
    feat = torch.randn(300, 6, requires_grad=True)
    weight = torch.randn(15, 6, 4, requires_grad=True)
    res = []
    for f in (dense_kpconv, kpconv):
        feat.grad, weight.grad = None, None
        y = f(q, pos, feat, idx, mask, kp, weight, 1.0)
        (y * y).sum().backward()
        res.append((y.detach(), feat.grad.clone(), weight.grad.clone()))
    for a, d in zip(*res):
        assert rel(a, d) < 1e-5


def test_bucketed_neighbours_equal_a_stable_sort_over_all_points():
    torch.manual_seed(2)
    for trial in range(40):
        n = int(torch.randint(1, 600, (1,)))
        pos = (torch.rand(n, 2) * 30).round() / 2 - 10  # many exact ties, negative coordinates
        # Queries on points, anywhere, and outside the points' box.
        q = torch.cat([pos[torch.randint(0, n, (50,))], torch.rand(20, 2) * 30 - 10, torch.rand(5, 2) * 80 - 40])
        cap = [1, 5, 64][trial % 3]
        radius = [2.5, 0.5, 20.0, 1.0][trial % 4]
        budget = [1 << 21, 300, 1][trial % 3]  # one chunk, several, one query a chunk
        idx, mask, trunc = radius_neighbors(q, pos, radius, cap, budget=budget)
        d2 = (pos[None, :, 0] - q[:, 0, None]) ** 2 + (pos[None, :, 1] - q[:, 1, None]) ** 2
        inside = d2 <= torch.tensor(radius, dtype=torch.float32) ** 2
        d2 = torch.where(inside, d2, torch.full_like(d2, float("inf")))
        order = torch.sort(d2, dim=1, stable=True).indices
        for i in range(q.shape[0]):
            want = order[i][inside[i][order[i]]][:cap]
            assert torch.equal(idx[i][mask[i]], want), (trial, i)
            assert not idx[i][~mask[i]].any()
            assert bool(trunc[i]) == (int(inside[i].sum()) > cap)
