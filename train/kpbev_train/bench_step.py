"""Training step benchmark (issue 14): milliseconds per step of batch B on Astyx train frames,
split into data (augmentation, frames, targets), point stages (preprocessing and grid rendering,
forward), CNN forward (backbone, FPN, heads and the loss), backward and optimizer (gradient clip,
AdamW, one-cycle), per preset, with the epoch time these imply (320 frames).

    cd train && ../.venv/bin/python -m kpbev_train.bench_step --threads 2 [--presets a,b] [--steps 10]

Run it on an idle machine: what else runs changes every figure (docs/training.md)."""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch

from .config import PRESETS, preset
from .data import astyx
from .loss import detection_loss
from .model import KpbevNet
from .train import augment, fit_statistics, load_astyx, make_batch

PARTS = ("data", "points", "cnn_fwd", "backward", "optim")


def bench(name: str, root, steps: int, warmup: int, batch: int, compact: bool, seed: int = 0,
          device: torch.device = torch.device("cpu")) -> dict:
    """Median ms of each part over `steps` timed steps (after `warmup`), one preset."""
    torch.manual_seed(seed)
    cfg = preset(name, "astyx", compact=compact)
    data = load_astyx(root, range(0, 4 * batch), cfg)
    fit_statistics(cfg, data)
    net = KpbevNet(cfg, seed=seed).to(device)
    sync = torch.cuda.synchronize if device.type == "cuda" else (lambda: None)
    net.train()
    opt = torch.optim.AdamW(net.parameters(), lr=1e-4, weight_decay=1e-2)
    sched = torch.optim.lr_scheduler.OneCycleLR(opt, max_lr=1e-4, total_steps=warmup + steps + 1)
    rng = np.random.default_rng(seed)
    times = {k: [] for k in PARTS}
    for s in range(warmup + steps):
        sync()
        t0 = time.perf_counter()
        idx = rng.choice(len(data), batch, replace=False)
        samples = [augment(*data[j], rng) for j in idx]
        frames, c, r, p = make_batch(cfg, samples, device)
        sync()
        t1 = time.perf_counter()
        grids, cells = net.point_stages(frames)
        sync()
        t2 = time.perf_counter()
        cls, reg = net.cnn(grids, cells)
        loss = detection_loss(cls, reg, c, r, p)["loss"]
        sync()
        t3 = time.perf_counter()
        opt.zero_grad(set_to_none=True)
        loss.backward()
        sync()
        t4 = time.perf_counter()
        torch.nn.utils.clip_grad_norm_(net.parameters(), 10.0)
        opt.step()
        sched.step()
        sync()
        t5 = time.perf_counter()
        if s >= warmup:
            for k, a, b in zip(PARTS, (t0, t1, t2, t3, t4), (t1, t2, t3, t4, t5)):
                times[k].append((b - a) * 1e3)
    out = {k: float(np.median(v)) for k, v in times.items()}
    out["total"] = sum(out[k] for k in PARTS)
    return out


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--presets", default=",".join(PRESETS))
    ap.add_argument("--steps", type=int, default=10)
    ap.add_argument("--warmup", type=int, default=2)
    ap.add_argument("--batch", type=int, default=4)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--paper", action="store_true", help="the paper backbone instead of the compact one")
    ap.add_argument("--astyx", default=None)
    a = ap.parse_args(argv)
    torch.set_num_threads(a.threads)
    root = a.astyx or astyx.default_root()
    if root is None:
        raise SystemExit("the Astyx dataset is absent (set KPBEV_DATASETS or pass --astyx)")
    steps_per_epoch = 320 // a.batch
    print(f"torch {torch.__version__}, {a.threads} threads, batch {a.batch}, "
          f"{'paper' if a.paper else 'compact'} backbone, median of {a.steps} steps (ms)")
    print("| preset | data | points | CNN fwd + loss | backward | optimizer | step | epoch (s) |")
    print("|---|---|---|---|---|---|---|---|")
    for name in a.presets.split(","):
        r = bench(name, root, a.steps, a.warmup, a.batch, compact=not a.paper)
        cells = " | ".join(f"{r[k]:.0f}" for k in PARTS)
        print(f"| {name} | {cells} | {r['total']:.0f} | {r['total'] * steps_per_epoch / 1e3:.0f} |", flush=True)


if __name__ == "__main__":
    main()
