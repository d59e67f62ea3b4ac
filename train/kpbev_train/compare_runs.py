"""The paper's three comparisons from the finished Astyx runs (issue 14), with seed means and
spreads: every preset's best val car AP at 4 m and mAP per seed (`best.json`: the epoch the
Rust core measured best), then multi-scale against single-scale for each renderer, kpbev-ss
against pointpillars-ss, and which preset has the highest mean mAP.

    cd train && ../.venv/bin/python -m kpbev_train.compare_runs --epochs 60

Only finished runs count (`summary.json`: `epochs_done == epochs`) and only those of the
schedule asked for, so that a 12-epoch run is never set against a 60-epoch one. The spread is
the sample standard deviation over seeds (none for one seed) and the seeds' range; a
comparison says whether the two presets' seed ranges overlap, nothing stronger (three seeds
support no significance test).

The best epoch is picked on the same val frames it is scored on, so its AP is the maximum of
a noisy curve and reads high. Beside it each table gives the mean of the last `LAST` epochs'
val AP, which picks nothing (the one-cycle schedule has annealed by then); runs whose curve was
not recorded (`val.csv`) have no such value. A last line says how noisy the curves are: the
best epochs' range, and over the last `TAIL` epochs the largest epoch-to-epoch change of val
mAP and the curves' spans. Prints markdown (for `models/README.md`, docs/training.md)."""

from __future__ import annotations

import argparse
import json
import statistics
from pathlib import Path

from .config import PRESETS
from .record import LIVE, RECORDS, finished, run_dirs, val_curve

#: The renderers whose single- and multi-scale presets are compared (SPEC 10 names).
RENDERERS = ("pointpillars", "kppillars", "kpbev", "kppillarsbev")
#: How many final epochs the selection-free statistic averages.
LAST = 5
#: How many final epochs the noise statistic (`tail_noise`) looks at.
TAIL = 20
#: The final epochs `curves` counts best epochs in.
LATE = 10


def tail_rows(curve: list[dict], epochs: int, n: int) -> list[dict] | None:
    """The rows of epochs `epochs - n` .. `epochs - 1` of a val curve (`record.val_curve`), in
    order; None unless the curve holds each of them."""
    rows = {int(r["epoch"]): r for r in curve}
    tail = [rows.get(e) for e in range(epochs - n, epochs)]
    if n < 1 or epochs < n or any(r is None for r in tail):
        return None
    return tail


def last_epochs(curve: list[dict], epochs: int, n: int = LAST) -> dict | None:
    """`{"ap4", "map"}`: the mean car AP 4 m and mAP of the curve's last `n` epochs
    (`tail_rows`); None unless the curve holds each of them."""
    last = tail_rows(curve, epochs, n)
    if last is None:
        return None
    return {"ap4": statistics.fmean(r["ap4.0"] for r in last), "map": statistics.fmean(r["map"] for r in last)}


def tail_noise(curve: list[dict], epochs: int, n: int = TAIL) -> dict | None:
    """`{"step", "step_epoch", "span"}` of the val mAP over the curve's last `n` epochs: the
    largest change from one epoch to the next (and the epoch it ends at) and max - min; None
    unless the curve holds each of them. How far the best epoch's pick can read high."""
    rows = tail_rows(curve, epochs, n) if n >= 2 else None
    if rows is None:
        return None
    tail = [r["map"] for r in rows]
    steps = [(abs(b - a), epochs - n + i + 1) for i, (a, b) in enumerate(zip(tail, tail[1:]))]
    step, at = max(steps, key=lambda s: s[0])  # the first of equal steps
    return {"step": step, "step_epoch": at, "span": max(tail) - min(tail)}


def finished_runs(roots: list[Path], epochs: int) -> dict[str, dict[int, dict]]:
    """`{preset: {seed: best.json}}` of the finished runs of `epochs` epochs in the run folders
    and records under `roots`, the first root that holds a finished one of a seed winning (a
    live folder that is unfinished or of another schedule does not hide the seed's record);
    each `best.json` with `"last"` and `"noise"` added: `last_epochs` and `tail_noise` of the
    run's curve (None without one)."""
    out: dict[str, dict[int, dict]] = {}
    for root in roots:
        for preset, seeds in run_dirs([root]).items():
            for seed, d in seeds.items():
                if seed in out.get(preset, {}):
                    continue
                try:
                    summary = json.loads((d / "summary.json").read_text())
                    best = json.loads((d / "best.json").read_text())
                except (OSError, ValueError):
                    continue
                if summary.get("epochs") != epochs or not finished(summary):
                    continue
                curve = val_curve(d)
                out.setdefault(preset, {})[seed] = {**best, "last": last_epochs(curve, epochs),
                                                    "noise": tail_noise(curve, epochs)}
    return {p: dict(sorted(out[p].items())) for p in PRESETS if p in out}


def stats(values: list[float]) -> dict:
    """Mean, sample standard deviation (None for one value), min and max of `values`."""
    return {
        "n": len(values),
        "mean": statistics.fmean(values),
        "std": statistics.stdev(values) if len(values) > 1 else None,
        "min": min(values),
        "max": max(values),
    }


def summarise(runs: dict[str, dict[int, dict]]) -> dict[str, dict]:
    """Per preset: its seeds and the stats of their best AP 4 m and mAP; and, where some seeds
    have a curve, those seeds (`last_seeds`) and the stats of their last-epochs means
    (`last_ap4`, `last_map`)."""
    out = {}
    for preset in PRESETS:
        seeds = runs.get(preset)
        if not seeds:
            continue
        out[preset] = {
            "seeds": sorted(seeds),
            "ap4": stats([seeds[s]["ap"]["4.0"] for s in sorted(seeds)]),
            "map": stats([seeds[s]["map"] for s in sorted(seeds)]),
        }
        curved = [s for s in sorted(seeds) if seeds[s].get("last")]
        if curved:
            out[preset]["last_seeds"] = curved
            out[preset]["last_ap4"] = stats([seeds[s]["last"]["ap4"] for s in curved])
            out[preset]["last_map"] = stats([seeds[s]["last"]["map"] for s in curved])
    return out


def compare(summary: dict[str, dict], a: str, b: str, key: str = "map") -> dict | None:
    """`a` against `b` on the statistic `key` (`map`: the best epochs', `last_map`: the last
    epochs' means): the difference of means and whether their seed ranges overlap; None where
    either preset lacks it."""
    if key not in summary.get(a, {}) or key not in summary.get(b, {}):
        return None
    x, y = summary[a][key], summary[b][key]
    return {
        "a": a,
        "b": b,
        "diff": x["mean"] - y["mean"],
        "overlap": x["min"] <= y["max"] and y["min"] <= x["max"],
        "seeds": (x["n"], y["n"]),
    }


def comparisons(summary: dict[str, dict], key: str = "map") -> list[tuple[str, dict | None]]:
    """The paper's comparisons on `key`, in its order: each renderer's multi- against
    single-scale, then kpbev-ss against pointpillars-ss."""
    pairs = [(f"{r}: multi- vs single-scale", f"{r}-ms", f"{r}-ss") for r in RENDERERS]
    pairs.append(("kpbev-ss vs pointpillars-ss", "kpbev-ss", "pointpillars-ss"))
    return [(name, compare(summary, a, b, key)) for name, a, b in pairs]


def fmt(s: dict) -> str:
    """`mean ± std [min–max]` (just the value for one seed)."""
    if s["n"] == 1:
        return f"{s['mean']:.4f}"
    return f"{s['mean']:.4f} ± {s['std']:.4f} [{s['min']:.4f}–{s['max']:.4f}]"


def comparison_cells(c: dict | None) -> str:
    """`difference | seed ranges | seeds` of one comparison, blank cells where not measured."""
    if c is None:
        return "– | |"
    ranges = "one seed each" if c["seeds"] == (1, 1) else "overlap" if c["overlap"] else "apart"
    return f"{c['diff']:+.4f} | {ranges} | {c['seeds'][0]} / {c['seeds'][1]}"


def highest(summary: dict[str, dict], key: str) -> str | None:
    """The preset with the highest mean of `key`, with its stats; None where none has it."""
    having = [p for p in summary if key in summary[p]]
    if not having:
        return None
    best = max(having, key=lambda p: summary[p][key]["mean"])
    return f"{best} ({fmt(summary[best][key])})"


def curves(runs: dict[str, dict[int, dict]], epochs: int) -> dict:
    """Over every finished run: how many, their best epochs' range and how many fall in the last
    `LATE` epochs; over those with a curve: how many, the largest epoch-to-epoch val mAP change of
    the last `TAIL` epochs (with its run and epoch) and the range of their spans."""
    flat = [(f"{p}-s{s}", b) for p, seeds in runs.items() for s, b in seeds.items()]
    best = [b["epoch"] for _, b in flat]
    noisy = [(name, b["noise"]) for name, b in flat if b.get("noise")]
    out: dict = {"runs": len(flat), "curves": len(noisy)}
    if best:
        out |= {"best_min": min(best), "best_max": max(best), "best_late": sum(e >= epochs - LATE for e in best)}
    if noisy:
        name, top = max(noisy, key=lambda x: x[1]["step"])
        out |= {"step": top["step"], "step_run": name, "step_epoch": top["step_epoch"],
                "span_min": min(n["span"] for _, n in noisy), "span_max": max(n["span"] for _, n in noisy)}
    return out


def curves_line(c: dict) -> str:
    """One sentence of `curves`, for the docs' account of how noisy the best epoch is."""
    if not c["runs"]:
        return ""
    line = (f"Best epochs of the {c['runs']} finished runs: {c['best_min']}–{c['best_max']}, "
            f"{c['best_late']} in the last {LATE}.")
    if c["curves"]:
        line += (f" Over the last {TAIL} epochs of the {c['curves']} recorded curves the val mAP moves by up to"
                 f" {c['step']:.3f} from one epoch to the next ({c['step_run']}, epoch {c['step_epoch']})"
                 f" and spans {c['span_min']:.3f}–{c['span_max']:.3f}.")
    return line


def report(summary: dict[str, dict], epochs: int, noise: str = "") -> str:
    """The markdown tables: per preset, then the comparisons and the best preset, each for the
    best epoch and for the mean of the last `LAST` epochs."""
    lines = [
        f"Finished {epochs}-epoch runs (car AP by the Rust core, frames 320–399): the best val epoch"
        f" per seed, and the mean of each seed's last {LAST} epochs (seeds with a recorded curve):",
        "",
        f"| preset | seeds | best: car AP 4 m | best: mAP | last {LAST}: seeds | last {LAST}: car AP 4 m | last {LAST}: mAP |",
        "|---|---|---|---|---|---|---|",
    ]
    for preset, s in summary.items():
        last = (f"{', '.join(map(str, s['last_seeds']))} | {fmt(s['last_ap4'])} | {fmt(s['last_map'])}"
                if "last_seeds" in s else "– | |")
        lines.append(f"| {preset} | {', '.join(map(str, s['seeds']))} | {fmt(s['ap4'])} | {fmt(s['map'])} | {last} |")
    lines += ["", f"| comparison (mAP) | best: difference of means | seed ranges | seeds "
                  f"| last {LAST}: difference of means | seed ranges | seeds |", "|---|---|---|---|---|---|---|"]
    for (name, c), (_, c_last) in zip(comparisons(summary, "map"), comparisons(summary, "last_map")):
        lines.append(f"| {name} | {comparison_cells(c)} | {comparison_cells(c_last)} |")
    if summary:
        missing = [p for p in PRESETS if p not in summary]
        last = highest(summary, "last_map")
        lines += ["", f"Highest mean mAP of the finished presets: {highest(summary, 'map')} (best epochs)"
                  + (f", {last} (last {LAST} epochs)" if last else "")
                  + (f"; not finished: {', '.join(missing)}" if missing else "") + "."]
    if noise:
        lines += ["", noise]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--runs", type=Path, nargs="+", default=[LIVE, RECORDS],
                    help="roots of run folders and records, the first holding a run wins")
    ap.add_argument("--epochs", type=int, default=60, help="the schedule compared (finished runs of it only)")
    ap.add_argument("--json", type=Path, help="also write the per-preset stats and comparisons as JSON")
    args = ap.parse_args(argv)
    runs = finished_runs(args.runs, args.epochs)
    summary = summarise(runs)
    noise = curves(runs, args.epochs)
    print(report(summary, args.epochs, curves_line(noise)))
    if args.json:
        args.json.write_text(json.dumps({"epochs": args.epochs, "last": LAST, "presets": summary,
                                         "comparisons": dict(comparisons(summary, "map")),
                                         "comparisons_last": dict(comparisons(summary, "last_map")),
                                         "curves": noise}, indent=1))


if __name__ == "__main__":
    main()
