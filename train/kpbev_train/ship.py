"""Ships a finished Astyx run (issue 14): its best epoch becomes `models/astyx-<preset>.safetensors`
after the Rust core has measured that file again and found the val AP the run recorded; then
the run's record (`record.py`) is written, the plots are redrawn from the records and the model
card (every recorded seed of the preset) is printed.

    cd train && ../.venv/bin/python -m kpbev_train.ship ~/kpbev-runs/kpbev-ms-s0

Needs the release CLI (`cargo build --release -p kpbev --bin kpbev`). Exits with an error,
leaving `models/` as it was, when the run is unfinished or the core measures another AP."""

from __future__ import annotations

import argparse
import json
import math
import shutil
import tempfile
from pathlib import Path

from . import card, plot_runs, record
from .data import astyx
from .evaluate import KPBEV, core_ap


def measured(run: Path, root: Path, frames: str, kpbev: Path) -> dict:
    """The core's car AP of the run's `best.safetensors`; raises `ValueError` where it differs
    from `best.json` (a file that is not the one the run measured, or another CLI)."""
    best = json.loads((run / "best.json").read_text())
    with tempfile.TemporaryDirectory() as work:
        car = core_ap(run / "best.safetensors", root, frames, Path(work), kpbev)
    got = [car["map"]] + [car["ap"][t] for t in plot_runs.THRESHOLDS]
    want = [best["map"]] + [best["ap"][t] for t in plot_runs.THRESHOLDS]
    if not all(math.isclose(g, w, abs_tol=1e-9) for g, w in zip(got, want)):
        raise ValueError(f"{run}: the core measures mAP / AP {got}, the run recorded {want}")
    return car


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("run", type=Path, help="a finished run folder <preset>-s<seed>")
    ap.add_argument("--astyx", type=Path, default=None)
    ap.add_argument("--frames", default="320..400", help="the val frames the run measured")
    ap.add_argument("--kpbev", type=Path, default=KPBEV)
    ap.add_argument("--models", type=Path, default=record.RECORDS.parent)
    a = ap.parse_args(argv)
    s = json.loads((a.run / "summary.json").read_text())
    if s["epochs_done"] != s["epochs"]:
        raise SystemExit(f"{a.run}: {s['epochs_done']} of {s['epochs']} epochs done; ship a finished run")
    root = a.astyx or astyx.default_root()
    car = measured(a.run, root, a.frames, a.kpbev)
    model = a.models / f"astyx-{s['preset']}.safetensors"
    shutil.copyfile(a.run / "best.safetensors", model)
    rec = record.write(a.run, a.models / "runs")
    # The plots are of the records only, so that they show what is committed.
    plot_runs.main(["--runs", str(a.models / "runs"), "--out", str(a.models / "plots")])
    print(f"shipped {model} (val car AP4.0 {car['ap']['4.0']:.4f}, mAP {car['map']:.4f}; record {rec})\n")
    print(card.card(model, list(record.run_dirs([a.models / "runs"])[s["preset"]].values())))


if __name__ == "__main__":
    main()
