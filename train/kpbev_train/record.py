"""Run records: what of an Astyx run is committed beside the models (issue 14).

A run folder (`~/kpbev-runs/<preset>-s<seed>`, written by `train.py --val-ap`) lives outside the
checkout and only as long as its machine; several were lost with theirs. Its record,
`models/runs/<preset>-s<seed>/`, keeps what the plots, cards and comparisons read, a few
kilobytes: `summary.json` (epochs done and scheduled), `best.json` (the best epoch's val car AP
as the Rust core measured it), `val.csv` (the val AP of every epoch) and `loss.csv` (the mean
train loss of every epoch, from the run's `log.csv`). So `plot_runs` and `compare_runs` can draw
and compare every recorded seed on any machine, beside the live run folders.

    cd train && ../.venv/bin/python -m kpbev_train.record ~/kpbev-runs/kpbev-ms-s0

A record whose run folder was lost before records existed holds only `summary.json` and
`best.json`, rebuilt from its model card and marked `"source"`; it has no curve."""

from __future__ import annotations

import argparse
import csv
import json
import re
import shutil
from collections import defaultdict
from pathlib import Path

from .config import PRESETS
from .evaluate import REPO

#: Where the records are committed.
RECORDS = REPO / "models" / "runs"
#: The run folders of this machine (outside the checkout).
LIVE = Path.home() / "kpbev-runs"
#: Files copied as they are from a run folder into its record.
COPIED = ("summary.json", "best.json", "val.csv")

RUN = re.compile(r"^(?P<preset>[a-z]+-(?:ss|ms))-s(?P<seed>\d+)$")


def epoch_losses(run: Path) -> dict[int, float]:
    """`{epoch: mean train loss}` of a run folder's `log.csv` (a resumed run logs the steps it
    redid again; the last row of each step counts) or, in a record, of its `loss.csv`."""
    if not (run / "log.csv").exists():
        if not (run / "loss.csv").exists():
            return {}
        with open(run / "loss.csv") as f:
            return {int(r["epoch"]): float(r["loss"]) for r in csv.DictReader(f)}
    steps = {}
    with open(run / "log.csv") as f:
        for r in csv.DictReader(f):
            if r["step"] != "end" and r["loss"]:
                steps[(int(r["epoch"]), int(r["step"]))] = float(r["loss"])
    per_epoch = defaultdict(list)
    for (e, _), v in steps.items():
        per_epoch[e].append(v)
    return {e: sum(v) / len(v) for e, v in sorted(per_epoch.items())}


def val_curve(run: Path) -> list[dict]:
    """The val rows of a run folder or record (`val.csv`: epoch, epoch_s, val loss, car AP at
    0.5 / 1 / 2 / 4 m, mAP, predictions), one per epoch in epoch order (a resumed run's repeated
    epoch: its last row); empty when the run has no `val.csv` (a record rebuilt from a card)."""
    rows = {}
    if (run / "val.csv").exists():
        with open(run / "val.csv") as f:
            for r in csv.DictReader(f):
                rows[int(r["epoch"])] = {k: float(v) for k, v in r.items()}
    return [rows[e] for e in sorted(rows)]


def finished(summary: dict) -> bool:
    """Whether a run's `summary.json` says all the epochs of its schedule are done."""
    return summary.get("epochs_done") == summary.get("epochs")


def write(run: Path, records: Path = RECORDS, force: bool = False) -> Path:
    """Writes (or replaces) the record of run folder `run` under `records`; returns its folder.
    Raises `FileNotFoundError` when the run lacks `summary.json`, `best.json` or `val.csv`
    (a run of `train.py` without `--val-ap`), `ValueError` for a folder not named
    `<preset>-s<seed>`, and `FileExistsError` (unless `force`) where it would replace the
    record of a finished run by that of an unfinished run or of another schedule (a trial
    run reusing a seed's name must not erase the seed)."""
    m = RUN.match(run.name)
    if not m or m["preset"] not in PRESETS:
        raise ValueError(f"{run}: not a run folder named <preset>-s<seed>")
    missing = [n for n in COPIED if not (run / n).exists()]
    if missing:
        raise FileNotFoundError(f"{run} has no {', '.join(missing)} (a run of train.py --val-ap)")
    dest = records / run.name
    if (dest / "summary.json").exists() and not force:
        old = json.loads((dest / "summary.json").read_text())
        new = json.loads((run / "summary.json").read_text())
        if finished(old) and (not finished(new) or new.get("epochs") != old.get("epochs")):
            raise FileExistsError(f"{dest} records a finished {old.get('epochs')}-epoch run; {run} has "
                                  f"{new.get('epochs_done')} of {new.get('epochs')} epochs (--force replaces it)")
    dest.mkdir(parents=True, exist_ok=True)
    for n in COPIED:
        shutil.copyfile(run / n, dest / n)
    with open(dest / "loss.csv", "w") as f:
        f.write("epoch,loss\n")
        for e, v in epoch_losses(run).items():
            f.write(f"{e},{v:.5f}\n")
    return dest


def run_dirs(roots: list[Path]) -> dict[str, dict[int, Path]]:
    """`{preset: {seed: folder}}` of the run folders and records named `<preset>-s<seed>` under
    `roots`; where two roots hold the same run, the first root's folder is taken (so pass the
    live runs before the records to read a run that is still going)."""
    out: dict[str, dict[int, Path]] = defaultdict(dict)
    for root in roots:
        for d in sorted(root.iterdir()) if root.is_dir() else []:
            m = RUN.match(d.name)
            if m and m["preset"] in PRESETS and (d / "summary.json").exists():
                out[m["preset"]].setdefault(int(m["seed"]), d)
    return {p: dict(sorted(s.items())) for p, s in out.items()}


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("runs", type=Path, nargs="+", help="run folders <preset>-s<seed>")
    ap.add_argument("--records", type=Path, default=RECORDS)
    ap.add_argument("--force", action="store_true", help="replace a finished run's record whatever the run")
    a = ap.parse_args(argv)
    for run in a.runs:
        print(f"record of {run.name}: {write(run, a.records, a.force)}")


if __name__ == "__main__":
    main()
