"""Training curves of the Astyx runs (issue 14): per preset a PNG of the train loss (mean per
epoch) and the val car AP per epoch (0.5 / 1 / 2 / 4 m and mAP, measured by the Rust core),
one line style per seed, and a summary PNG of every preset's val car mAP per epoch.

    cd train && ../.venv/bin/python -m kpbev_train.plot_runs --out ../models/plots

Reads the run folders (`~/kpbev-runs/<preset>-s<seed>`: `log.csv`, `val.csv`, written by
`train.py --val-ap`) and the committed run records (`models/runs`, `record.py`), a live folder
before the record of the same run. A record without a curve (its run was lost before records
existed) is drawn in the summary as its best epoch's point."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from .config import PRESETS
from .record import LIVE, RECORDS, epoch_losses, run_dirs, val_curve

THRESHOLDS = ("0.5", "1.0", "2.0", "4.0")


def read_run(run: Path) -> dict:
    """`{"loss": {epoch: mean train loss}, "val": [{epoch, ap0.5, ..., map}], "epochs": the
    schedule's length}` of one run folder or record."""
    epochs = json.loads((run / "summary.json").read_text()).get("epochs") if (run / "summary.json").exists() else None
    return {"loss": epoch_losses(run), "val": val_curve(run), "epochs": epochs}


def best_map(run: dict) -> float:
    """The highest val car mAP of a run's epochs."""
    return max(v["map"] for v in run["val"])


def seed_label(seed: int, run: dict) -> str:
    """`seed S, N epochs`: a legend names each curve's schedule, which differs between runs."""
    return f"seed {seed}, {run['epochs']} epochs" if run.get("epochs") else f"seed {seed}"


def plot_preset(plt, name: str, curves: dict, path: Path) -> int:
    """Draws one preset's train loss and val AP per epoch, a line style per seed, into `path`;
    returns the seed of the best val mAP."""
    styles = ["-", "--", ":", "-."]
    colours = {"4.0": "tab:blue", "2.0": "tab:green", "1.0": "tab:orange", "0.5": "tab:red", "map": "black"}
    fig, (ax_l, ax_v) = plt.subplots(1, 2, figsize=(11, 4), dpi=100)
    for i, (seed, r) in enumerate(sorted(curves.items())):
        ls = styles[i % len(styles)]
        ax_l.plot(list(r["loss"]), list(r["loss"].values()), ls, color="tab:purple", label=seed_label(seed, r))
        ep = [v["epoch"] for v in r["val"]]
        for t in THRESHOLDS:
            ax_v.plot(ep, [v[f"ap{t}"] for v in r["val"]], ls, color=colours[t], label=f"AP {t} m" if i == 0 else None)
        ax_v.plot(ep, [v["map"] for v in r["val"]], ls, color=colours["map"], lw=2, label="mAP" if i == 0 else None)
    ax_l.set(title=f"{name}: train loss (mean per epoch)", xlabel="epoch", ylabel="loss")
    ax_l.grid(alpha=0.3)
    ax_l.legend()
    ax_v.set(title=f"{name}: val car AP (Rust core, frames 320-399)", xlabel="epoch", ylabel="AP", ylim=(0, 1))
    ax_v.grid(alpha=0.3)
    ax_v.legend(fontsize=8, ncol=2)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return max(curves, key=lambda s: best_map(curves[s]))


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--runs", type=Path, nargs="+", default=[LIVE, RECORDS],
                    help="roots of run folders and records, the first holding a run wins")
    ap.add_argument("--out", type=Path, default=RECORDS.parent / "plots")
    a = ap.parse_args(argv)
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    a.out.mkdir(parents=True, exist_ok=True)
    runs = run_dirs(a.runs)
    fig_s, ax_s = plt.subplots(figsize=(8, 5), dpi=100)
    for name in PRESETS:
        curves = {s: r for s, r in ((s, read_run(d)) for s, d in runs.get(name, {}).items()) if r["val"]}
        if curves:
            top = plot_preset(plt, name, curves, a.out / f"{name}.png")
            ax_s.plot([v["epoch"] for v in curves[top]["val"]], [v["map"] for v in curves[top]["val"]],
                      label=f"{name} ({seed_label(top, curves[top])}, best {best_map(curves[top]):.3f})")
        elif name in runs:
            # Only records without a curve: the best epoch of the best seed, as a point.
            seed, b = max(((s, json.loads((d / "best.json").read_text())) for s, d in runs[name].items()),
                          key=lambda sb: sb[1]["map"])
            label = seed_label(seed, read_run(runs[name][seed]))
            ax_s.plot([b["epoch"]], [b["map"]], "o", label=f"{name} ({label}, best {b['map']:.3f}; curve lost)")
    ax_s.set(title="Astyx val car mAP per epoch (compact backbone, Rust core)", xlabel="epoch", ylabel="car mAP")
    ax_s.grid(alpha=0.3)
    ax_s.legend(fontsize=8)
    fig_s.tight_layout()
    fig_s.savefig(a.out / "summary.png")
    print(f"plots of {sorted(runs)} in {a.out}")


if __name__ == "__main__":
    main()
