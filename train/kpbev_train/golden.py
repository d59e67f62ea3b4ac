"""Golden parity files (issue 3, item 6): for each of the eight presets, the compact backbone
on the reduced Astyx grid (x 0..48 m, y -24..24 m), deterministic random weights made here
(rounded to f16, so that the same file serves the core's f32 and f16 paths) and one real
Astyx frame; writes the model file and every stage's output to `tests/golden/`:

- `<preset>.model.safetensors`: the model file (F16 tensors; the Rust test widens them to F32
  for the f32 path).
- `<preset>.stages.safetensors`: F32 tensors, the reference of every stage (the frame itself,
  dataset content, is not stored: the tests read it from ../shared): `points.out` (presets with
  preprocessing: the features the renderers
  read: the normalised raw 5, or `[raw 5 | 64]` after the preprocessing), per scale i
  `anchors.{i}.cell` / `.count` / `.centroid` and `render.{i}` (anchor rows of the grid, in
  first-appearance order; the grid is these rows scattered, zeros elsewhere),
  `backbone.stage.{s}` (`[C, H, W]`, without the concatenated grid), `fpn.level.{j}`,
  `heads.cls`, `heads.reg`, and `boxes` (`[n, 7]`: x, y, yaw, length, width, score, class).
  Its metadata `golden.index` is a JSON index (preset, frame, counts, names).
- `index.json`: the presets, frame, files and their SHA-256.

Usage: python -m kpbev_train.golden [--out DIR] [--frame N] [--astyx ROOT]
Regeneration is deterministic (the tests regenerate to a temporary folder and compare bytes)."""

from __future__ import annotations

import argparse
import hashlib
import json
import math
from pathlib import Path

import numpy as np
import torch

from . import export
from .config import PRESETS, layers, reduced, tensor_specs, unit_kernel
from .data import astyx
from .decode import decode
from .frame import single_sweep
from .model import KpbevNet

FRAME = 0
SEED = 20261214


def golden_config(name: str):
    """`reduced(name)` with the statistics of `kpbev::model_file::preset_config` (Astyx)."""
    cfg = reduced(name)
    f = lambda v: float(np.float32(v))  # noqa: E731
    cfg.feature_mean = [f(v) for v in (30.0, 0.0, 0.0, 50.0, 0.0)]
    cfg.feature_std = [f(v) for v in (20.0, 12.0, 4.0, 10.0, 1.0)]
    for g in cfg.groups:
        g.reg_mean = [f(v) for v in (1.0, 0.0, 0.0, 0.0, math.log(1.8), math.log(4.5))]
        g.reg_std = [f(v) for v in (0.5, 0.5, 0.5, 0.5, 0.2, 0.2)]
    return cfg


def random_tensors(cfg, seed: int) -> dict:
    """Deterministic random weights in the spirit of `kpbev model new`: He-normal weights (x0.1
    for KPConv and the output convs), BatchNorm statistics away from identity, the last BN of
    each residual branch small, score bias -0.85, kernel points rotated per layer; every value
    rounded to f16."""
    rng = np.random.default_rng(seed)
    lay = {L.prefix: L for L in layers(cfg)}
    radius = []
    if cfg.preprocess:
        radius += [cfg.preprocess["rho"]] * cfg.preprocess["layers"]
    if cfg.renderer == "kpbev":
        radius += [cfg.kpbev_radius(i)[0] for i in range(cfg.scales)]
    last = ".conv2.bn.weight" if cfg.block == "basic" else ".conv3.bn.weight"
    out = {}
    for name, shape in tensor_specs(cfg):
        n = int(np.prod(shape))
        prefix = name.rsplit(".", 1)[0]
        prefix = prefix[:-3] if prefix.endswith(".bn") else prefix
        if name.endswith(".kernel_points"):
            rho = radius.pop(0)
            rot = rng.uniform(0.0, 2.0 * math.pi)
            c, s = math.cos(rot), math.sin(rot)
            u = unit_kernel(shape[0])
            v = np.stack([c * u[:, 0] - s * u[:, 1], s * u[:, 0] + c * u[:, 1]], 1) * rho
        elif name.endswith(".bn.weight"):
            lo, hi = (0.1, 0.3) if name.startswith("backbone.stages.") and name.endswith(last) else (0.7, 1.3)
            v = rng.uniform(lo, hi, n)
        elif name.endswith(".bn.bias"):
            v = rng.uniform(-0.1, 0.2, n)
        elif name.endswith(".bn.running_mean"):
            v = rng.uniform(-0.2, 0.2, n)
        elif name.endswith(".bn.running_var"):
            v = rng.uniform(0.5, 2.0, n)
        elif name.endswith(".cls.bias"):
            v = np.full(n, -0.85)
        elif name.endswith(".reg.bias"):
            v = np.zeros(n)
        else:
            L = lay[prefix]
            fan_in = {"conv_bn": L.c_in * L.k * L.k, "conv_bias": L.c_in * 9, "linear_bn": L.c_in,
                      "kpconv_bn": L.c_in * L.k}[L.kind]
            std = math.sqrt(2.0 / max(fan_in, 1))
            if L.kind in ("conv_bias", "kpconv_bn"):
                std *= 0.1
            v = rng.standard_normal(n) * std
        out[name] = np.asarray(v, dtype=np.float64).reshape(shape).astype(np.float16).astype(np.float32)
    return out


def net_from_tensors(cfg, tensors: dict) -> KpbevNet:
    net = KpbevNet(cfg)
    sd = net.state_dict()
    for k, v in tensors.items():
        sd[k] = torch.from_numpy(v.copy())
    net.load_state_dict(sd)
    return net.eval()


def run_stages(net: KpbevNet, points: np.ndarray) -> tuple[list, dict]:
    """Every stage's output for one frame, as `[(name, float32 array)]`, plus an index."""
    cfg = net.cfg
    fr = single_sweep(cfg, points)
    keep: dict = {}
    with torch.no_grad():
        cls, reg = net([fr], keep=keep)
    dets = decode(cfg, cls[0].numpy(), reg[0].numpy(), 500)
    # The frame itself (its points, positions and normalised features) is dataset content
    # (CC BY-NC-SA): it is not stored; the tests read it from ../shared/datasets. Only the
    # network's outputs are: the preprocessing's features (for presets that have it) onwards.
    t = []
    if cfg.preprocess is not None:
        t.append(("points.out", keep["point_feat"].numpy()))
    anchors = []
    for i in range(cfg.scales):
        a = keep[f"anchors.{i}"]
        t += [(f"anchors.{i}.cell", a.cell.numpy().astype(np.float32)),
              (f"anchors.{i}.count", a.count.numpy().astype(np.float32)),
              (f"anchors.{i}.centroid", a.centroid.numpy()),
              (f"render.{i}", keep[f"render.{i}"].numpy())]
        anchors.append(int(a.cell.shape[0]))
    for s, x in enumerate(keep["stages"]):
        t.append((f"backbone.stage.{s}", x[0].numpy()))
    for j in sorted(keep["fpn"]):
        t.append((f"fpn.level.{j}", keep["fpn"][j][0].numpy()))
    t += [("heads.cls", cls[0].numpy()), ("heads.reg", reg[0].numpy())]
    boxes = np.array([[d.x, d.y, d.yaw, d.length, d.width, d.score, d.class_id] for d in dets],
                     dtype=np.float32).reshape(-1, 7)
    t.append(("boxes", boxes))
    index = {"points_in": int(points.shape[0]), "points_used": int(fr.pos.shape[0]), "anchors": anchors,
             "boxes": len(dets), "head_stage": cfg.head_stage}
    return [(k, np.ascontiguousarray(v, dtype=np.float32)) for k, v in t], index


def generate(out: Path, root: Path, frame: int = FRAME) -> dict:
    out.mkdir(parents=True, exist_ok=True)
    torch.set_num_threads(1)
    points = astyx.read_points(root, frame)
    files = {}
    summary = {}
    for pi, name in enumerate(PRESETS):
        cfg = golden_config(name)
        tensors = random_tensors(cfg, SEED + pi)
        net = net_from_tensors(cfg, tensors)
        model = export.model_bytes(net, "F16")
        stages, index = run_stages(net, points)
        index.update(preset=name, frame=frame, seed=SEED + pi, tensors=[k for k, _ in stages])
        meta = {"golden.index": json.dumps(index)}
        data = export.write_safetensors(stages, meta, "F32")
        for fname, blob in ((f"{name}.model.safetensors", model), (f"{name}.stages.safetensors", data)):
            (out / fname).write_bytes(blob)
            files[fname] = hashlib.sha256(blob).hexdigest()
        summary[name] = {"boxes": index["boxes"], "points_used": index["points_used"], "anchors": index["anchors"]}
    idx = {"frame": frame, "grid": {"x_min": 0.0, "x_max": 48.0, "y_min": -24.0, "y_max": 24.0, "cell": 0.5},
           "size": "compact", "presets": PRESETS, "summary": summary, "sha256": files,
           "generator": "python -m kpbev_train.golden (train/kpbev_train/golden.py)"}
    (out / "index.json").write_text(json.dumps(idx, indent=1, sort_keys=True) + "\n")
    return idx


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--out", type=Path, default=Path(__file__).resolve().parents[2] / "tests" / "golden")
    ap.add_argument("--frame", type=int, default=FRAME)
    ap.add_argument("--astyx", type=Path, default=None)
    a = ap.parse_args(argv)
    root = a.astyx or astyx.default_root()
    if root is None:
        raise SystemExit("the Astyx dataset is absent (set KPBEV_DATASETS or pass --astyx)")
    idx = generate(a.out, root, a.frame)
    for k, v in idx["summary"].items():
        print(f"{k:18s} boxes {v['boxes']:4d} points {v['points_used']} anchors {v['anchors']}")


if __name__ == "__main__":
    main()
