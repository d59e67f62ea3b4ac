"""Training curves of the Astyx runs (issue 14): per preset a PNG of the train loss (mean per
epoch) and the val car AP per epoch (0.5 / 1 / 2 / 4 m and mAP, measured by the Rust core),
one line style per seed, and a summary PNG of every preset's val car mAP per epoch.

    cd train && ../.venv/bin/python -m kpbev_train.plot_runs --runs ~/kpbev-runs --out ../models/plots

Reads `<runs>/<preset>-s<seed>/log.csv` and `val.csv` (written by `train.py --val-ap`); a run
that was resumed logs the steps it redid again, and the last row of each step counts."""

from __future__ import annotations

import argparse
import csv
import re
from collections import defaultdict
from pathlib import Path

from .config import PRESETS

THRESHOLDS = ("0.5", "1.0", "2.0", "4.0")


def read_run(run: Path) -> dict:
    """`{"loss": {epoch: mean train loss}, "val": [{epoch, ap0.5, ..., map}]}` of one run folder."""
    steps = {}
    with open(run / "log.csv") as f:
        for r in csv.DictReader(f):
            if r["step"] != "end" and r["loss"]:
                steps[(int(r["epoch"]), int(r["step"]))] = float(r["loss"])
    per_epoch = defaultdict(list)
    for (e, _), v in steps.items():
        per_epoch[e].append(v)
    val = {}
    if (run / "val.csv").exists():
        with open(run / "val.csv") as f:
            for r in csv.DictReader(f):
                val[int(r["epoch"])] = {k: float(v) for k, v in r.items()}
    return {"loss": {e: sum(v) / len(v) for e, v in sorted(per_epoch.items())},
            "val": [val[e] for e in sorted(val)]}


def find_runs(root: Path) -> dict:
    """`{preset: {seed: run folder}}` of the folders named `<preset>-s<seed>` under `root`."""
    out = defaultdict(dict)
    for d in sorted(root.iterdir()):
        m = re.fullmatch(r"(.+)-s(\d+)", d.name)
        if m and m.group(1) in PRESETS and (d / "log.csv").exists():
            out[m.group(1)][int(m.group(2))] = d
    return out


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--runs", type=Path, default=Path.home() / "kpbev-runs")
    ap.add_argument("--out", type=Path, default=Path(__file__).resolve().parents[2] / "models" / "plots")
    a = ap.parse_args(argv)
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    a.out.mkdir(parents=True, exist_ok=True)
    runs = find_runs(a.runs)
    styles = ["-", "--", ":", "-."]
    colours = {"4.0": "tab:blue", "2.0": "tab:green", "1.0": "tab:orange", "0.5": "tab:red", "map": "black"}
    fig_s, ax_s = plt.subplots(figsize=(8, 5), dpi=100)
    for name in PRESETS:
        if name not in runs:
            continue
        fig, (ax_l, ax_v) = plt.subplots(1, 2, figsize=(11, 4), dpi=100)
        best_map, best_curve = -1.0, None
        for i, (seed, run) in enumerate(sorted(runs[name].items())):
            r = read_run(run)
            ls = styles[i % len(styles)]
            ax_l.plot(list(r["loss"]), list(r["loss"].values()), ls, color="tab:purple", label=f"seed {seed}")
            ep = [v["epoch"] for v in r["val"]]
            for t in THRESHOLDS:
                ax_v.plot(ep, [v[f"ap{t}"] for v in r["val"]], ls, color=colours[t],
                          label=f"AP {t} m" if i == 0 else None)
            ax_v.plot(ep, [v["map"] for v in r["val"]], ls, color=colours["map"], lw=2,
                      label="mAP" if i == 0 else None)
            top = max((v["map"] for v in r["val"]), default=-1.0)
            if top > best_map:
                best_map, best_curve = top, (ep, [v["map"] for v in r["val"]], seed)
        ax_l.set(title=f"{name}: train loss (mean per epoch)", xlabel="epoch", ylabel="loss")
        ax_l.grid(alpha=0.3)
        ax_l.legend()
        ax_v.set(title=f"{name}: val car AP (Rust core, frames 320-399)", xlabel="epoch", ylabel="AP", ylim=(0, 1))
        ax_v.grid(alpha=0.3)
        ax_v.legend(fontsize=8, ncol=2)
        fig.tight_layout()
        fig.savefig(a.out / f"{name}.png")
        plt.close(fig)
        if best_curve:
            ep, mp, seed = best_curve
            ax_s.plot(ep, mp, label=f"{name} (seed {seed}, best {best_map:.3f})")
    ax_s.set(title="Astyx val car mAP per epoch (compact backbone, Rust core)", xlabel="epoch", ylabel="car mAP")
    ax_s.grid(alpha=0.3)
    ax_s.legend(fontsize=8)
    fig_s.tight_layout()
    fig_s.savefig(a.out / "summary.png")
    print(f"plots of {sorted(runs)} in {a.out}")


if __name__ == "__main__":
    main()
