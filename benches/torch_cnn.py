"""PyTorch's time for the CNN (backbone + FPN + heads) of a model file on one device, the peer of
`kpbev bench --backend wgpu` in `benches/gpu-run.sh`. The grids are the reference's own
rendering of real Astyx frames (on the CPU, outside the timing); per frame it times the upload of
the grids, the CNN and the readback of the head maps (`frame`), and the CNN alone between two
device synchronisations (`cnn`). Prints one JSON line: model, device, torch, frames, p50 / max
of both in ms.

Usage: python benches/torch_cnn.py --model M [--frames A..B] [--repeat N] [--device auto|cuda|cpu]
       [--astyx DIR]   (default: ../shared/datasets/astyx-hires2019, or $KPBEV_DATASETS)"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))

from compare import Cnn, render  # noqa: E402
from kpbev_train import export  # noqa: E402
from kpbev_train.data import astyx  # noqa: E402
from kpbev_train.frame import single_sweep  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--model", type=Path, required=True)
    ap.add_argument("--frames", default="320..330")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--device", default="auto", choices=("auto", "cuda", "cpu"))
    ap.add_argument("--astyx", type=Path, default=None)
    a = ap.parse_args()
    device = ("cuda" if torch.cuda.is_available() else "cpu") if a.device == "auto" else a.device
    root = a.astyx or astyx.default_root()
    if root is None:
        raise SystemExit("the Astyx dataset is absent: pass --astyx DIR")
    lo, hi = (int(v) for v in a.frames.split(".."))
    host = export.load(a.model).eval()
    cnn = Cnn(export.load(a.model).eval().to(device)).eval()
    with torch.inference_mode():
        grids = [render(host, single_sweep(host.cfg, astyx.read_points(root, i))) for i in range(lo, hi)]
    sync = torch.cuda.synchronize if device == "cuda" else (lambda: None)
    frame_ms, cnn_ms = [], []
    with torch.inference_mode():
        for g in grids[:2]:  # warm-up: kernels chosen, memory allocated
            cnn(*[x.to(device) for x in g])
        sync()
        for _ in range(a.repeat):
            for g in grids:
                t0 = time.perf_counter()
                x = [t.to(device, non_blocking=False) for t in g]
                sync()
                t1 = time.perf_counter()
                cls, reg = cnn(*x)
                sync()
                t2 = time.perf_counter()
                cls.cpu(), reg.cpu()
                t3 = time.perf_counter()
                frame_ms.append((t3 - t0) * 1e3)
                cnn_ms.append((t2 - t1) * 1e3)
    print(json.dumps({
        "model": a.model.name, "device": device,
        "gpu": torch.cuda.get_device_name() if device == "cuda" else None,
        "torch": torch.__version__, "frames": len(frame_ms),
        "frame_ms_p50": float(np.median(frame_ms)), "frame_ms_max": float(np.max(frame_ms)),
        "cnn_ms_p50": float(np.median(cnn_ms)), "cnn_ms_max": float(np.max(cnn_ms)),
    }))


if __name__ == "__main__":
    main()
