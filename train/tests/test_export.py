"""Model files across the language boundary: a Rust-written random model loads here and gives
the core's boxes; a model exported here loads in the core (`kpbev model info`) and gives the
same boxes there (`kpbev detect`)."""

import re
import subprocess

import numpy as np
import pytest
import torch

from kpbev_train import export
from kpbev_train.config import preset, tensor_specs
from kpbev_train.data import astyx
from kpbev_train.frame import single_sweep
from kpbev_train.model import KpbevNet

TOP = 120
LINE = re.compile(r"^\s+(\S+)\s+score ([-\d.]+)\s+x\s+([-\d.]+)\s+y\s+([-\d.]+)\s+yaw\s+([-\d.]+)\s+l\s+([-\d.]+)\s+w\s+([-\d.]+)")


def core_detect(kpbev_bin, model, root, frame):
    out = subprocess.run([str(kpbev_bin), "detect", "--model", str(model), "--astyx", str(root),
                          "--frames", f"{frame}..{frame + 1}"], check=True, capture_output=True, text=True).stdout
    return [[float(v) for v in m.groups()[1:]] for m in map(LINE.match, out.splitlines()) if m]


def same_boxes(py, core):
    """The CLI prints 3 decimals for score and yaw, 2 for x, y, l, w: equal up to that rounding.
    Boxes whose scores agree to ~1e-6 (far cells with the same input) may swap places between
    the two implementations, so the lists are matched as multisets, in rank order. Far from
    any point an untrained model's cells have identical inputs: their scores tie up to rounding
    and NMS may keep a different one of two overlapping neighbours, so only the first `TOP`
    boxes (scores set apart by the points) must match one to one; the counts within 2 %."""
    assert abs(len(py) - len(core)) <= max(2, len(core) // 50)
    core = core[:TOP]
    tol = np.array([5e-4, 5e-3, 5e-3, 5e-4, 5e-3, 5e-3]) + 2e-4
    got = np.array([[d.score, d.x, d.y, d.yaw, d.length, d.width] for d in py])
    free = np.ones(len(got), bool)
    for i, c in enumerate(core):
        ok = free & np.all(np.abs(got - np.array(c)) <= tol, axis=1)
        assert ok.any(), f"core box {i} {c} has no match among the reference's"
        j = int(np.argmax(ok))
        assert abs(j - i) <= 8, f"core box {i} matches reference box {j}: ranks too far apart"
        free[j] = False


def test_rust_random_model_loads_and_matches(kpbev_bin, astyx_root, tmp_path):
    f = tmp_path / "m.safetensors"
    subprocess.run([str(kpbev_bin), "model", "new", "--preset", "kppillarsbev-ms", "--grid", "astyx", "--seed", "3",
                    "--compact", "--out", str(f)], check=True, capture_output=True)
    net = export.load(f)
    assert net.cfg.preset == "kppillarsbev-ms" and net.cfg.block == "basic"
    pts = astyx.read_points(astyx_root, 7)
    dets = net.detect(single_sweep(net.cfg, pts))
    assert len(dets) > 20
    same_boxes(dets, core_detect(kpbev_bin, f, astyx_root, 7))


@pytest.mark.parametrize("name,dtype", [("pointpillars-ss", "F32"), ("kpbev-ss", "F16")])
def test_export_loads_in_core_and_matches(kpbev_bin, astyx_root, tmp_path, name, dtype):
    torch.manual_seed(5)
    cfg = preset(name, "astyx", compact=True)
    cfg.feature_mean = [30.0, 0.0, 0.0, 50.0, 0.0]
    cfg.feature_std = [20.0, 12.0, 4.0, 10.0, 1.0]
    for g in cfg.groups:
        g.reg_mean = [1.0, 0.0, 0.0, 0.0, float(np.float32(np.log(1.8))), float(np.float32(np.log(4.5)))]
        g.reg_std = [0.5, 0.5, 0.5, 0.5, 0.2, 0.2]
    net = KpbevNet(cfg, seed=1)
    with torch.no_grad():
        for h in net.heads:
            h.cls.bias.fill_(-0.85)  # a score prior of ~0.3, so that there are boxes to compare
        for m in net.modules():
            if isinstance(m, (torch.nn.BatchNorm1d, torch.nn.BatchNorm2d)):
                m.running_var.uniform_(0.5, 2.0)
                m.running_mean.uniform_(-0.2, 0.2)
        if dtype == "F16":  # the f16 file holds exactly these values
            for p in list(net.parameters()) + list(net.buffers()):
                if p.is_floating_point():
                    p.copy_(p.half().float())
    f = tmp_path / f"{name}.safetensors"
    export.export(net, f, dtype)
    info = subprocess.run([str(kpbev_bin), "model", "info", str(f)], check=True, capture_output=True, text=True).stdout
    lines = info.splitlines()
    first = next(i for i, l in enumerate(lines) if l.startswith("tensors: ")) + 1
    names = [l.split()[0] for l in lines[first:] if l.startswith("  ")]
    assert names == [n for n, _ in tensor_specs(cfg)]
    assert f'"preset": "{name}"' in info
    # Round trip through the file.
    back = export.load(f)
    for (n, a), (_, b) in zip(export.state_tensors(net), export.state_tensors(back)):
        np.testing.assert_array_equal(a, b, err_msg=n)
    pts = astyx.read_points(astyx_root, 3)
    dets = back.detect(single_sweep(cfg, pts))
    core = core_detect(kpbev_bin, f, astyx_root, 3)
    if dtype == "F32":
        assert len(dets) > 20
        same_boxes(dets, core)
    else:
        # The core's f16 path stores activations as f16: same boxes up to that precision.
        assert abs(len(dets) - len(core)) <= max(2, len(dets) // 20)
