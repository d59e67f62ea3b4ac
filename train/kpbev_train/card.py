"""A model card (models/README.md) from run folders of `train.py --val-ap`: per seed the epochs
done, the training time, the best epoch's val car AP as the Rust core measured it; the shipped
file's size and SHA-256. Prints Markdown.

    cd train && ../.venv/bin/python -m kpbev_train.card --model ../models/astyx-kpbev-ss.safetensors \\
        ~/kpbev-runs/kpbev-ss-s0 [~/kpbev-runs/kpbev-ss-s1 ...]"""

from __future__ import annotations

import argparse
import hashlib
import json
from pathlib import Path

from .plot_runs import THRESHOLDS, read_run


def seed_row(run: Path) -> dict:
    """Epochs done and scheduled, training seconds (sum of epoch times; None for a record without
    its curve), best epoch and its AP."""
    s = json.loads((run / "summary.json").read_text())
    b = json.loads((run / "best.json").read_text())
    val = read_run(run)["val"]
    return {"run": run.name, "done": s["epochs_done"], "epochs": s["epochs"],
            "train_s": sum(v["epoch_s"] for v in val) if val else None, "best_epoch": b["epoch"], "ap": b["ap"],
            "map": b["map"], "num_pred": b.get("num_pred")}


def card(model: Path, runs: list) -> str:
    rows = [seed_row(r) for r in runs]
    data = model.read_bytes()
    lines = [f"## {model.name}", "", "| seed (run) | epochs | training | best epoch | car AP 0.5 m | 1 m | 2 m | 4 m | mAP |",
             "|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        aps = " | ".join(f"{r['ap'][t]:.4f}" for t in THRESHOLDS)
        hours = "–" if r["train_s"] is None else f"{r['train_s'] / 3600:.2f} h"
        lines.append(f"| {r['run']} | {r['done']} of {r['epochs']} | {hours} | {r['best_epoch']} | "
                     f"{aps} | {r['map']:.4f} |")
    lines += ["", f"file: {len(data)} bytes, SHA-256 `{hashlib.sha256(data).hexdigest()}`"]
    return "\n".join(lines)


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--model", type=Path, required=True)
    ap.add_argument("runs", type=Path, nargs="+")
    a = ap.parse_args(argv)
    print(card(a.model, a.runs))


if __name__ == "__main__":
    main()
