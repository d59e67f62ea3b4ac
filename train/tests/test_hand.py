"""The hand-worked cases of tests/hand/*.json (also checked by tests/hand_cases.rs) against the
PyTorch reference's stage modules."""

import json

import numpy as np
import pytest
import torch

from kpbev_train.backbone import ConvBn
from kpbev_train.config import Group, preset
from kpbev_train.decode import decode
from kpbev_train.grid import build_anchors, radius_neighbors
from kpbev_train.kpconv import kpconv
from kpbev_train.nms import nms, rotated_iou
from kpbev_train.render import KpbevRenderer, PillarsRenderer, batch_anchors

TOL = 1e-5


def case(repo, name):
    return json.loads((repo / "tests" / "hand" / name).read_text())


def t(v):
    return torch.tensor(v, dtype=torch.float32)


def identity_bn(module):
    """Every BatchNorm of `module` the identity (eval mode, eps 0)."""
    for m in module.modules():
        if isinstance(m, (torch.nn.BatchNorm1d, torch.nn.BatchNorm2d)):
            m.eps = 0.0
            m.reset_running_stats()
            m.weight.data.fill_(1.0)
            m.bias.data.zero_()
    return module.eval()


def hand_cfg(c, point_channels, renderer):
    cfg = preset("pointpillars-ss" if renderer == "pointpillars" else "kpbev-ss", "astyx", compact=True)
    cfg.grid = dict(c["grid"])
    cfg.render_channels = point_channels
    return cfg


def test_kpconv_and_neighbours(repo):
    c = case(repo, "kpconv.json")
    pos, feat, q = t(c["points"]), t(c["features"]), t([c["query"]])
    idx, mask, _ = radius_neighbors(q, pos, c["radius"], c["cap"])
    assert sorted(idx[0][mask[0]].tolist()) == c["expected_neighbors"]
    w = t(c["weight_k_cin_cout"])
    out = kpconv(q, pos, feat, idx, mask, t(c["kernel_points"]), w, c["rho_k"])[0]
    out = torch.relu(out + t(c["bias"]))
    np.testing.assert_allclose(out.numpy(), c["expected"], atol=TOL)


def test_pillars_renderer(repo):
    c = case(repo, "pillars.json")
    cfg = hand_cfg(c, 3, "pointpillars")
    cfg.point_channels = lambda: 1
    pos = t(c["points"])
    a = build_anchors(cfg, 0, pos)
    assert a.cell.tolist() == c["expected_cells"]
    assert a.count.tolist() == c["expected_counts"]
    np.testing.assert_allclose(a.centroid.numpy(), c["expected_centroids"], atol=TOL)
    r = PillarsRenderer(cfg, 0)
    r.linear.weight.data = t(c["weight"])
    identity_bn(r)
    with torch.no_grad():
        rows = r(pos, t(c["features"]), batch_anchors(cfg, 0, [pos]))
    np.testing.assert_allclose(rows.numpy(), c["expected_rows"], atol=TOL)


def test_kpbev_renderer(repo):
    c = case(repo, "kpbev.json")
    cfg = hand_cfg(c, 2, "kpbev")
    cfg.point_channels = lambda: 1
    cfg.kernel_points = 1
    cfg.max_neighbors = c["max_neighbors"]
    cfg.kpbev = {"rho": c["rho"], "rho_k": c["rho_k"]}
    r = KpbevRenderer(cfg, 0)
    # linear1: 8 -> 2; kpconv 2 -> 1 would need render_channels 1 on the output side: build the
    # layers by hand with the case's shapes.
    r.linear1.weight.data = t(c["linear1"])
    r.linear1.bn = torch.nn.BatchNorm1d(2)
    r.kpconv.weight.data = t(c["kpconv_k_cin_cout"])
    r.kpconv.kernel_points = t(c["kernel_points"])
    r.kpconv.bn = torch.nn.BatchNorm1d(1)
    r.linear2.weight.data = t(c["linear2"])
    r.linear2.bn = torch.nn.BatchNorm1d(1)
    identity_bn(r)
    pos = t(c["points"])
    anchors = batch_anchors(cfg, 0, [pos])
    assert anchors.cell.tolist() == c["expected_cells"]
    keep = {}
    with torch.no_grad():
        rows = r(pos, t(c["features"]), anchors, [pos], keep=keep)
    np.testing.assert_allclose(keep["point_feat"].numpy(), c["expected_point_features"], atol=TOL)
    np.testing.assert_allclose(rows.numpy(), c["expected_rows"], atol=TOL)


@pytest.mark.parametrize("key,stride", [("stride1", 1), ("stride2", 2)])
def test_conv(repo, key, stride):
    c = case(repo, "conv.json")
    s = c[key]
    m = identity_bn(ConvBn(1, 1, 3, stride, 1e-3))
    m.weight.data = t(c["kernel"])[None, None]
    m.bn.bias.data.fill_(s["bias"])
    with torch.no_grad():
        out = m(t(c["input"])[None, None])[0, 0]
    if s["relu"]:
        out = torch.relu(out)
    np.testing.assert_allclose(out.numpy(), s["expected"], atol=TOL)


def test_decode(repo):
    c = case(repo, "decode.json")
    cfg = preset("pointpillars-ss", "astyx", compact=True)
    cfg.grid = dict(c["grid"])
    cfg.head_stride = c["head_stride"]
    cfg.groups = [Group(1, c["reg_mean"], c["reg_std"], 0)]
    cfg.score_threshold, cfg.nms_iou = c["score_threshold"], c["nms_iou"]
    dets = decode(cfg, np.array(c["cls"], np.float32), np.array(c["reg"], np.float32))
    got = [[d.x, d.y, d.yaw, d.length, d.width, d.score, d.class_id] for d in dets]
    np.testing.assert_allclose(np.array(got), c["expected_xy_yaw_length_width_score_class"], atol=TOL)


def test_nms(repo):
    c = case(repo, "nms.json")
    boxes = [tuple(b) for b in c["boxes"]]
    for i, j, iou in c["expected_iou_pairs"]:
        assert abs(rotated_iou(boxes[i], boxes[j]) - iou) <= TOL
    assert nms(boxes, c["classes"], c["iou_threshold"], len(boxes)) == c["expected_keep"]
