"""Val AP of a model file measured by running the Rust core on it (issue 3, item 7):
`kpbev detect --out` over the val frames, then `kpbev eval --astyx` (the devkit's metric),
next to the moving-point-cluster baseline (`baseline.py`).

    python -m kpbev_train.evaluate --model ../models/astyx-kpbev-ms.safetensors"""

from __future__ import annotations

import argparse
import json
import subprocess
from pathlib import Path

from . import baseline
from .data import astyx

REPO = Path(__file__).resolve().parents[2]


def ap(kpbev: Path, root: Path, pred: Path, report: Path) -> dict:
    subprocess.run([str(kpbev), "eval", "--astyx", str(root), "--pred", str(pred), "--out", str(report)],
                   check=True, capture_output=True, text=True)
    return json.loads(report.read_text())


def main(argv=None) -> None:
    ap_ = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap_.add_argument("--model", type=Path, required=True)
    ap_.add_argument("--frames", default="320..400")
    ap_.add_argument("--astyx", type=Path, default=None)
    ap_.add_argument("--kpbev", type=Path, default=REPO / "target" / "release" / "kpbev")
    ap_.add_argument("--work", type=Path, default=REPO / "out" / "eval")
    a = ap_.parse_args(argv)
    root = a.astyx or astyx.default_root()
    a.work.mkdir(parents=True, exist_ok=True)
    pred = a.work / (a.model.stem + ".results.json")
    subprocess.run([str(a.kpbev), "detect", "--model", str(a.model), "--astyx", str(root), "--frames", a.frames,
                    "--out", str(pred)], check=True, capture_output=True, text=True)
    rep = ap(a.kpbev, root, pred, a.work / (a.model.stem + ".report.json"))
    lo, hi = (int(v) for v in a.frames.split(".."))
    bpred = a.work / "baseline.results.json"
    bpred.write_text(json.dumps(baseline.results(root, range(lo, hi))))
    brep = ap(a.kpbev, root, bpred, a.work / "baseline.report.json")
    for name, r in ((a.model.name, rep), ("baseline (moving-point clusters)", brep)):
        c = r["classes"]["car"]
        aps = "  ".join(f"AP{k} {v:.4f}" for k, v in c["ap"].items())
        print(f"{name}: car {aps}  mAP {c['map']:.4f}  ({c['num_pred']} predictions, {c['num_gt']} ground truth)")


if __name__ == "__main__":
    main()
