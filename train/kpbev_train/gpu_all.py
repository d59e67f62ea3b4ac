"""All eight presets, compact and paper backbone, trained on one CUDA GPU inside a time budget
(issue 14, item 4): `train/gpu-all.sh` runs this. Per job it measures the step time on the
device (`bench_step.bench`), sizes the one-cycle schedule to the job's share of the budget
(paper backbones get twice a compact one's), trains on Astyx frames 000000-000319 with the
checkpoint picked by val car mAP when the Rust CLI is built (`--val-ap`), exports
`<out>/astyx-<preset>[-paper].safetensors` and writes `<out>/summary.json`.

    bash train/gpu-all.sh [--minutes 12] [--out ~/kpbev-runs/gpu]
    bash train/gpu-all.sh --smoke --out /tmp/smoke   # one step per preset on the CPU (pytest)"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import torch

from . import bench_step, train
from .config import PRESETS
from .data import astyx
from .evaluate import KPBEV

STEPS_PER_EPOCH = 320 // 4
# Per epoch: the val loss and, with --val-ap, the Rust core's 80 val frames on the CPU (measured
# on the 2-core dev machine: 8.1 s for pointpillars-ss, 22.1 s for kppillarsbev-ms; the
# device's 16 cores run it faster, so the slower one is an upper estimate).
EVAL_S = 22.0


def plan_epochs(budget_s: float, step_ms: float, val_ap: bool) -> int:
    """The most whole epochs (1..200) whose steps and per-epoch evaluation fit `budget_s`."""
    per_epoch = step_ms * 1e-3 * STEPS_PER_EPOCH * 1.1 + (EVAL_S if val_ap else 2.0)
    return max(1, min(200, int(budget_s // per_epoch)))


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--minutes", type=float, default=12.0, help="the whole budget, set-up included")
    ap.add_argument("--out", type=Path, default=Path.home() / "kpbev-runs" / "gpu")
    ap.add_argument("--presets", default=",".join(PRESETS))
    ap.add_argument("--backbones", default="compact,paper")
    ap.add_argument("--smoke", action="store_true", help="one step per preset, reduced grid, on the CPU")
    ap.add_argument("--astyx", type=Path, default=None)
    a = ap.parse_args(argv)
    t0 = time.time()
    root = a.astyx or astyx.default_root()
    if root is None:
        raise SystemExit("the Astyx dataset is absent (set KPBEV_DATASETS or pass --astyx)")
    cuda = torch.cuda.is_available() and not a.smoke
    if not cuda and not a.smoke:
        raise SystemExit("no CUDA device: gpu-all trains on a GPU (use --smoke for the CPU check)")
    device = torch.device("cuda" if cuda else "cpu")
    val_ap = KPBEV.exists() and not a.smoke
    jobs = [(p, b) for b in a.backbones.split(",") for p in a.presets.split(",")]
    weight = {"compact": 1.0, "paper": 2.0}
    total_w = sum(weight[b] for _, b in jobs)
    a.out.mkdir(parents=True, exist_ok=True)
    summary = {"device": torch.cuda.get_device_name(0) if cuda else "cpu", "torch": torch.__version__,
               "minutes": a.minutes, "smoke": a.smoke, "val_ap": val_ap, "jobs": []}
    for name, backbone in jobs:
        left = a.minutes * 60 - (time.time() - t0)
        share = left * weight[backbone] / total_w
        total_w -= weight[backbone]
        stem = f"astyx-{name}" + ("" if backbone == "compact" else "-paper")
        run = a.out / stem
        args = ["--preset", name, "--astyx", str(root), "--batch", "4", "--lr", "2e-3", "--out", str(run),
                "--export", str(a.out / f"{stem}.safetensors")]
        args += ["--compact"] if backbone == "compact" else []
        if a.smoke:
            args += ["--reduced", "--epochs", "1", "--max-steps", "1", "--threads", "1", "--train-frames", "0..4",
                     "--val-frames", "320..322", "--val-limit", "1"]
            step_ms, epochs = None, 1
        else:
            r = bench_step.bench(name, root, steps=5, warmup=2, batch=4, compact=backbone == "compact", device=device)
            step_ms = r["total"]
            epochs = plan_epochs(share - 20.0, step_ms, val_ap)  # 20 s: loading the frames
            args += ["--epochs", str(epochs), "--val-limit", "20"] + (["--val-ap"] if val_ap else [])
        t_job = time.time()
        train.main(args)
        done = json.loads((run / "summary.json").read_text())
        best = run / "best.json"
        summary["jobs"].append({"preset": name, "backbone": backbone, "share_s": round(share, 1), "step_ms": step_ms,
                                "epochs": epochs, "wall_s": round(time.time() - t_job, 1),
                                "val_loss": done["val_loss"],
                                "best": json.loads(best.read_text()) if best.exists() else None,
                                "model": f"{stem}.safetensors"})
        (a.out / "summary.json").write_text(json.dumps(summary, indent=1))
        print(f"gpu-all: {stem}: {epochs} epochs in {time.time() - t_job:.0f} s", flush=True)
    summary["wall_s"] = round(time.time() - t0, 1)
    (a.out / "summary.json").write_text(json.dumps(summary, indent=1))
    print(f"gpu-all: {len(jobs)} jobs in {summary['wall_s']:.0f} s; {a.out / 'summary.json'}")


if __name__ == "__main__":
    main()
