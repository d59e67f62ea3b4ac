"""Val AP of a model file measured by running the Rust core on it (issue 3, item 7):
`kpbev detect --out` over the val frames, then `kpbev eval --astyx` (the devkit's metric),
next to the moving-point-cluster baseline (`baseline.py`). `train.py --val-ap` calls
`core_ap` after every epoch to pick the checkpoint.

    python -m kpbev_train.evaluate --model ../models/astyx-kpbev-ms.safetensors"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
from pathlib import Path

from . import baseline
from .data import astyx

REPO = Path(__file__).resolve().parents[2]
# The CLI that measures: `KPBEV_CLI` when set (the training queue points it at a copy, so that a
# rebuild of target/ during a long run cannot swap the binary under it), else the release build.
KPBEV = Path(os.environ.get("KPBEV_CLI", REPO / "target" / "release" / "kpbev"))


def ap(kpbev: Path, root: Path, pred: Path, report: Path) -> dict:
    subprocess.run([str(kpbev), "eval", "--astyx", str(root), "--pred", str(pred), "--out", str(report)],
                   check=True, capture_output=True, text=True)
    return json.loads(report.read_text())


def core_ap(model: Path, root: Path, frames: str, work: Path, kpbev: Path = KPBEV) -> dict:
    """The car AP of `model` on Astyx `frames` ("A..B") as the Rust core detects it:
    `{"ap": {"0.5": ..., "1.0": ..., "2.0": ..., "4.0": ...}, "map": ..., "num_pred": ..., ...}`.
    Raises `FileNotFoundError` when the `kpbev` binary is missing (`cargo build --release`)."""
    if not kpbev.exists():
        raise FileNotFoundError(f"{kpbev} is missing: run `cargo build --release -p kpbev` first")
    work.mkdir(parents=True, exist_ok=True)
    pred = work / (model.stem + ".results.json")
    subprocess.run([str(kpbev), "detect", "--model", str(model), "--astyx", str(root), "--frames", frames,
                    "--out", str(pred)], check=True, capture_output=True, text=True)
    return ap(kpbev, root, pred, work / (model.stem + ".report.json"))["classes"]["car"]


def line(name: str, car: dict) -> str:
    aps = "  ".join(f"AP{k} {v:.4f}" for k, v in car["ap"].items())
    return f"{name}: car {aps}  mAP {car['map']:.4f}  ({car['num_pred']} predictions, {car['num_gt']} ground truth)"


def main(argv=None) -> None:
    ap_ = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap_.add_argument("--model", type=Path, required=True)
    ap_.add_argument("--frames", default="320..400")
    ap_.add_argument("--astyx", type=Path, default=None)
    ap_.add_argument("--kpbev", type=Path, default=KPBEV)
    ap_.add_argument("--work", type=Path, default=REPO / "out" / "eval")
    a = ap_.parse_args(argv)
    root = a.astyx or astyx.default_root()
    car = core_ap(a.model, root, a.frames, a.work, a.kpbev)
    lo, hi = (int(v) for v in a.frames.split(".."))
    bpred = a.work / "baseline.results.json"
    bpred.write_text(json.dumps(baseline.results(root, range(lo, hi))))
    brep = ap(a.kpbev, root, bpred, a.work / "baseline.report.json")
    print(line(a.model.name, car))
    print(line("baseline (moving-point clusters)", brep["classes"]["car"]))


if __name__ == "__main__":
    main()
