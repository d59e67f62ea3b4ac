"""The core against the PyTorch reference and ONNX Runtime on the same model file and the same
real frames, the same number of threads (issue 7 item 1). Run it through `benches/compare.sh`, which
builds `kpbev` for this CPU and creates `.venv-bench`.

Frames: Astyx (one radar, one sweep), or with `--nuscenes-files DIR` real nuScenes radar files as
5 radars x 5 sweeps (`kpbev bench --nuscenes-files`, which also writes the sweeps it ran as JSON;
the reference aggregates those same sweeps). Per stage and end to end, medians over the frames
(each repeated `--repeat` times), with `--threads` 1 or 2 for all three:
- core: `kpbev bench` (its own per-stage clock), sparse (the default) and `--dense`;
- PyTorch: the reference `KpbevNet` in eval mode under `torch.inference_mode()`, stage by stage
  as its `forward` runs them, with `torch.set_num_threads(T)`;
- ONNX Runtime: backbone + FPN + heads exported from the reference (opset 17), one session
  with `intra_op_num_threads = T`; its end to end is the reference's aggregation, rendering and
  decoding around ORT's CNN (what ORT can run of this network);
- tract (`--tract`, `benches/tract-peer`, the Rust ONNX runtime a Rust user would pick): the same
  exported ONNX file on the same grids, the same thread count, its outputs checked against ORT's;
- the deployer's rows: what a deployer would build from ORT (or tract), its CNN (with the copy
  of the grids into its inputs) inside the core's own aggregation, point stages and decoding (the
  core's per-stage medians plus the runtime's), so the reference's Python decoding is out of it.
Also the CNN's FLOPs (2 · c_in · c_out · k² · H_out · W_out summed over every conv) and this
machine's measured FMA peak (`kpbev bench --peak`). The last line is
`speedup vs pytorch: X.XX, vs onnxruntime: Y.YY, vs core + onnxruntime CNN: Z.ZZ[, vs core + tract
CNN: W.WW]` (end-to-end medians, theirs / the core's; Z and W are the headline: the same pipeline
with only the CNN swapped)."""

from __future__ import annotations

import argparse
import io
import re
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import torch

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "train"))

from kpbev_train import export  # noqa: E402
from kpbev_train.data import astyx  # noqa: E402
from kpbev_train.decode import decode  # noqa: E402
from kpbev_train.frame import Sweep, aggregate, single_sweep  # noqa: E402
from kpbev_train.render import batch_anchors, scatter  # noqa: E402


class Cnn(torch.nn.Module):
    """Backbone + FPN + heads of a reference net, grids in, head maps out."""

    def __init__(self, net):
        super().__init__()
        self.net = net

    def forward(self, *grids):
        _, stages = self.net.backbone(list(grids))
        levels = self.net.fpn(stages)
        return self.net.heads(levels[self.net.cfg.head_stage])


def render(net, fr):
    """Preprocessing and every scale's renderer + scatter, as `KpbevNet.forward` runs them."""
    cfg = net.cfg
    pos = torch.as_tensor(fr.pos, dtype=torch.float32).reshape(-1, 2)
    feat = torch.as_tensor(fr.feat, dtype=torch.float32).reshape(-1, 5)
    if net.preprocess is not None:
        feat = net.preprocess.forward_points([pos], feat)
    grids = []
    for i, r in enumerate(net.render):
        anchors = batch_anchors(cfg, i, [pos])
        rows = r(pos, feat, anchors, [pos]) if cfg.renderer == "kpbev" else r(pos, feat, anchors)
        grids.append(scatter(cfg, i, anchors, rows, 1))
    return grids


def cnn_flops(net, grids) -> float:
    """FLOPs of one CNN pass: 2 · c_in · k² per output element of every conv (the reference's
    convs are `F.conv2d` calls, counted by wrapping it for one pass)."""
    import torch.nn.functional as F

    total = [0]
    real = F.conv2d

    def counting(x, w, *args, **kw):
        y = real(x, w, *args, **kw)
        total[0] += 2 * y.numel() * w.shape[1] * w.shape[2] * w.shape[3]
        return y

    F.conv2d = counting
    try:
        Cnn(net)(*grids)
    finally:
        F.conv2d = real
    return float(total[0])


def med(v) -> float:
    return float(np.median(np.asarray(v))) * 1e3


def core_bench(kpbev: Path, model: Path, a, dense: bool, sweeps_json: Path | None = None) -> dict:
    cmd = [str(kpbev), "bench", "--model", str(model), "--frames", a.frames, "--repeat", str(a.repeat),
           "--peak", "--threads", str(a.threads)]
    if a.nuscenes_files:
        cmd += ["--nuscenes-files", str(a.nuscenes_files)]
    if sweeps_json:
        cmd += ["--sweeps-json", str(sweeps_json)]
    if dense:
        cmd.append("--dense")
    out = subprocess.run(cmd, check=True, capture_output=True, text=True).stdout
    rows = {}
    for line in out.splitlines():
        m = re.match(r"^([a-z+ 0-9]+?)\s+([0-9.]+)\s+([0-9.]+)\s+([0-9.]+)$", line)
        if m:
            rows[m.group(1).strip()] = float(m.group(2))
    peak = re.search(r"fma peak[^:]*: ([0-9.]+) GFLOP/s", out)
    return {"rows": rows, "peak": float(peak.group(1)) if peak else float("nan"), "text": out}


def stages(r: dict) -> dict:
    """The core's per-stage medians grouped as the reference's stages."""
    return {"aggregation": r.get("aggregation", 0),
            "render": r.get("preprocessing", 0) + sum(r.get(f"render scale {i}", 0) for i in range(4)),
            "cnn": r.get("backbone+fpn", 0) + r.get("heads", 0),
            "decode": r.get("decode+nms", 0), "total": r.get("total", 0)}


def rig_frames(path: Path) -> list:
    """The sweeps `kpbev bench --sweeps-json` ran, as reference frames to aggregate."""
    import json

    frames = []
    for f in json.loads(path.read_text())["frames"]:
        sensors = [[] for _ in range(5)]
        for s in f["sweeps"]:
            pts = np.asarray(s["points"], dtype=np.float32).reshape(-1, 4)
            pose = (tuple(s["translation"]), tuple(s["rotation"]))
            sensors[s["sensor"]].append(Sweep(pts, s["timestamp_us"], pose))
        frames.append((sensors, f["timestamp_us"]))
    return frames


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--model", type=Path, default=REPO / "models" / "astyx-kpbev-ms.safetensors")
    ap.add_argument("--frames", default="320..330")
    ap.add_argument("--repeat", type=int, default=2)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--kpbev", type=Path, default=REPO / "target" / "native" / "release" / "kpbev")
    ap.add_argument("--nuscenes-files", type=Path, default=None,
                    help="nuScenes radar .pcd files as 5 radars x 5 sweeps instead of Astyx")
    ap.add_argument("--tract", type=Path, default=None,
                    help="the kpbev-tract-peer binary (benches/tract-peer), to time tract on the same CNN")
    a = ap.parse_args()
    if a.threads not in (1, 2):
        raise SystemExit("--threads 1 or 2 (the core splits its loops over at most two threads)")
    torch.set_num_threads(a.threads)
    net = export.load(a.model).eval()
    cfg = net.cfg
    # The core first: it also writes the nuScenes sweeps it ran, which the reference then runs.
    import tempfile

    with tempfile.TemporaryDirectory() as tmp:
        sj = Path(tmp) / "sweeps.json" if a.nuscenes_files else None
        core = core_bench(a.kpbev, a.model, a, dense=False, sweeps_json=sj)
        dense = core_bench(a.kpbev, a.model, a, dense=True)
        if a.nuscenes_files:
            frames = rig_frames(sj)
            make = lambda f: aggregate(cfg, f[0], f[1])  # noqa: E731
        else:
            root = astyx.default_root()
            if root is None:
                raise SystemExit("the Astyx dataset is absent (../shared/datasets)")
            lo, hi = (int(v) for v in a.frames.split(".."))
            frames = [astyx.read_points(root, i) for i in range(lo, hi)]
            make = lambda p: single_sweep(cfg, p)  # noqa: E731

    import onnxruntime as ort

    with torch.inference_mode():
        fr0 = make(frames[0])
        grids0 = render(net, fr0)
        flops = cnn_flops(net, grids0)
    buf = io.BytesIO()
    with torch.no_grad():
        torch.onnx.export(Cnn(net), tuple(grids0), buf, dynamo=False, opset_version=17)
    so = ort.SessionOptions()
    so.intra_op_num_threads = a.threads
    so.inter_op_num_threads = 1
    so.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
    sess = ort.InferenceSession(buf.getvalue(), so, providers=["CPUExecutionProvider"])
    names = [i.name for i in sess.get_inputs()]

    t = {k: [] for k in ("aggregation", "render", "cnn", "decode", "total", "ort feed", "ort cnn", "ort total")}
    with torch.inference_mode():
        cnn = Cnn(net)
        for p in frames[:2]:  # warm-up
            g = render(net, make(p))
            cnn(*g)
            sess.run(None, {n: x.numpy() for n, x in zip(names, g)})
        for _ in range(a.repeat):
            for p in frames:
                t0 = time.perf_counter()
                fr = make(p)
                t1 = time.perf_counter()
                g = render(net, fr)
                t2 = time.perf_counter()
                cls, reg = cnn(*g)
                t3 = time.perf_counter()
                decode(cfg, cls[0].numpy(), reg[0].numpy())
                t4 = time.perf_counter()
                feed = {n: x.numpy() for n, x in zip(names, g)}
                t5 = time.perf_counter()
                sess.run(None, feed)
                t6 = time.perf_counter()
                for k, v in (("aggregation", t1 - t0), ("render", t2 - t1), ("cnn", t3 - t2), ("decode", t4 - t3),
                             ("total", t4 - t0), ("ort feed", t5 - t4), ("ort cnn", t6 - t5),
                             ("ort total", (t1 - t0) + (t2 - t1) + (t6 - t5) + (t4 - t3))):
                    t[k].append(v)

    tr = None
    if a.tract:
        with torch.inference_mode():
            grids = [render(net, make(p)) for p in frames]
        tr = run_tract(a, buf.getvalue(), sess, names, grids)

    c, cd = stages(core["rows"]), stages(dense["rows"])
    pt = {k: med(v) for k, v in t.items()}
    src = f"nuScenes files {a.nuscenes_files.name} as 5 radars x 5 sweeps" if a.nuscenes_files else "Astyx"
    print(f"model {a.model.name}: {cfg.renderer}, {cfg.scales} scale(s), grid "
          f"{cfg.grid['x_min']}..{cfg.grid['x_max']} x {cfg.grid['y_min']}..{cfg.grid['y_max']} m; "
          f"{src} frames {a.frames} x {a.repeat} ({fr0.pos.shape[0]} points in the first); {a.threads} thread(s)")
    print(f"torch {torch.__version__}, onnxruntime {ort.__version__}; CNN {flops / 1e9:.3f} GFLOP per frame (dense); "
          f"measured FMA peak {core['peak']:.1f} GFLOP/s ({a.threads} thread(s), the core's build)")
    print(f"{'stage (median ms)':<18} {'core':>10} {'dense':>10} {'pytorch':>10} {'ratio':>7} {'onnxrt':>10} {'ratio':>7}")
    for k in ("aggregation", "render", "cnn", "decode", "total"):
        o = pt["ort cnn"] if k == "cnn" else pt["ort total"] if k == "total" else None
        ratio = pt[k] / c[k] if c[k] > 0 else float("nan")
        ocol = f"{o:>10.3f} {o / c[k]:>7.2f}" if o is not None and c[k] > 0 else f"{'':>10} {'':>7}"
        print(f"{k:<18} {c[k]:>10.3f} {cd[k]:>10.3f} {pt[k]:>10.3f} {ratio:>7.2f} {ocol}")
    print("(core: sparse, the default; dense: `--dense`, every cell computed, the same results; ratios are "
          "theirs / the core's)")
    if tr:
        print(f"tract {tr['version']}: CNN {tr['cnn']:.3f} ms (feed {tr['feed']:.3f} ms), {tr['cnn'] / c['cnn']:.2f}x the "
              f"core's sparse CNN; its outputs against ORT's: max |diff| {tr['diff']:.2e}")
    for who, ms in (("core dense", cd["cnn"]), ("pytorch", pt["cnn"]), ("onnxruntime", pt["ort cnn"]),
                    *((("tract", tr["cnn"]),) if tr else ())):
        gf = flops / (ms * 1e-3) / 1e9 if ms > 0 else float("nan")
        print(f"CNN {who}: {gf:.1f} GFLOP/s = {100 * gf / core['peak']:.0f} % of the measured peak")
    if c["cnn"] > 0:
        print(f"CNN core sparse: {c['cnn']:.3f} ms, {cd['cnn'] / c['cnn']:.2f}x faster than dense "
              f"(dense-equivalent {flops / (c['cnn'] * 1e-3) / 1e9:.1f} GFLOP/s)")
    deployer = c["aggregation"] + c["render"] + c["decode"] + pt["ort feed"] + pt["ort cnn"]
    print(f"deployer's row (core aggregation + point stages + decode, ORT's CNN and its input copy): "
          f"{deployer:.3f} ms against the core's {c['total']:.3f} ms")
    last = (f"speedup vs pytorch: {pt['total'] / c['total']:.2f}, vs onnxruntime: {pt['ort total'] / c['total']:.2f}, "
            f"vs core + onnxruntime CNN: {deployer / c['total']:.2f}")
    if tr:
        with_tract = c["aggregation"] + c["render"] + c["decode"] + tr["feed"] + tr["cnn"]
        print(f"deployer's row with tract (core aggregation + point stages + decode, tract's CNN and its input copy): "
              f"{with_tract:.3f} ms against the core's {c['total']:.3f} ms")
        last += f", vs core + tract CNN: {with_tract / c['total']:.2f}"
    print(last)


def run_tract(a, onnx_bytes: bytes, sess, names, grids) -> dict:
    """Times `benches/tract-peer` on the exported CNN and every frame's grids (the same files ORT
    ran), `--repeat` times, `--threads` threads; checks its frame-0 outputs against ORT's."""
    import tempfile

    with tempfile.TemporaryDirectory() as tmp:
        d = Path(tmp)
        (d / "cnn.onnx").write_bytes(onnx_bytes)
        for f, g in enumerate(grids):
            for j, x in enumerate(g):
                x.numpy().astype("<f4").tofile(d / f"f{f}_g{j}.f32")
        out = subprocess.run([str(a.tract), "--model", str(d / "cnn.onnx"), "--inputs", str(d), "--frames",
                              str(len(grids)), "--repeat", str(a.repeat), "--threads", str(a.threads)],
                             check=True, capture_output=True, text=True).stdout
        ms = {k: [float(v) for v in re.search(rf"^tract {k} ms: (.*)$", out, re.M).group(1).split()]
              for k in ("feed", "cnn")}
        ref = sess.run(None, {n: x.numpy() for n, x in zip(names, grids[0])})
        diff = max(float(np.abs(np.fromfile(d / f"tract_out{k}.f32", dtype="<f4") - r.ravel()).max())
                   for k, r in enumerate(ref))
    version = re.search(r'^name = "tract-onnx"\nversion = "([^"]+)"', (REPO / "benches" / "tract-peer" / "Cargo.lock")
                        .read_text(), re.M)
    return {"feed": float(np.median(ms["feed"])), "cnn": float(np.median(ms["cnn"])), "diff": diff,
            "version": version.group(1) if version else "?"}


if __name__ == "__main__":
    main()
