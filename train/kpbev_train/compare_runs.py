"""The paper's three comparisons from the finished Astyx runs (issue 14), with seed means and
spreads: every preset's best val car AP at 4 m and mAP per seed (`best.json`: the epoch the
Rust core measured best), then multi-scale against single-scale for each renderer, kpbev-ss
against pointpillars-ss, and which preset has the highest mean mAP.

    cd train && ../.venv/bin/python -m kpbev_train.compare_runs --epochs 60

Only finished runs count (`summary.json`: `epochs_done == epochs`) and only those of the
schedule asked for, so that a 12-epoch run is never set against a 60-epoch one. The spread is
the sample standard deviation over seeds (none for one seed) and the seeds' range; a
comparison says whether the two presets' seed ranges overlap, nothing stronger (three seeds
support no significance test). Prints markdown (for `models/README.md`)."""

from __future__ import annotations

import argparse
import json
import statistics
from pathlib import Path

from .config import PRESETS
from .record import LIVE, RECORDS, run_dirs

#: The renderers whose single- and multi-scale presets are compared (SPEC 10 names).
RENDERERS = ("pointpillars", "kppillars", "kpbev", "kppillarsbev")


def finished_runs(roots: list[Path], epochs: int) -> dict[str, dict[int, dict]]:
    """`{preset: {seed: best.json}}` of the finished runs of `epochs` epochs in the run folders
    and records under `roots` (`record.run_dirs`: the first root holding a run wins)."""
    out: dict[str, dict[int, dict]] = {}
    for preset, seeds in run_dirs(roots).items():
        for seed, d in seeds.items():
            try:
                summary = json.loads((d / "summary.json").read_text())
                best = json.loads((d / "best.json").read_text())
            except (OSError, ValueError):
                continue
            if summary.get("epochs") != epochs or summary.get("epochs_done") != epochs:
                continue
            out.setdefault(preset, {})[seed] = best
    return out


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
    """Per preset: its seeds and the stats of their best AP 4 m and mAP."""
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
    return out


def compare(summary: dict[str, dict], a: str, b: str) -> dict | None:
    """`a` against `b` on mAP: the difference of means and whether their seed ranges overlap;
    None where either has no finished run."""
    if a not in summary or b not in summary:
        return None
    x, y = summary[a]["map"], summary[b]["map"]
    return {
        "a": a,
        "b": b,
        "diff": x["mean"] - y["mean"],
        "overlap": x["min"] <= y["max"] and y["min"] <= x["max"],
        "seeds": (x["n"], y["n"]),
    }


def comparisons(summary: dict[str, dict]) -> list[tuple[str, dict | None]]:
    """The paper's comparisons, in its order: each renderer's multi- against single-scale, then
    kpbev-ss against pointpillars-ss."""
    out = [(f"{r}: multi- vs single-scale", compare(summary, f"{r}-ms", f"{r}-ss")) for r in RENDERERS]
    out.append(("kpbev-ss vs pointpillars-ss", compare(summary, "kpbev-ss", "pointpillars-ss")))
    return out


def fmt(s: dict) -> str:
    """`mean ± std [min–max]` (just the value for one seed)."""
    if s["n"] == 1:
        return f"{s['mean']:.4f}"
    return f"{s['mean']:.4f} ± {s['std']:.4f} [{s['min']:.4f}–{s['max']:.4f}]"


def report(summary: dict[str, dict], epochs: int) -> str:
    """The markdown tables: per preset, then the comparisons and the best preset."""
    lines = [
        f"Finished {epochs}-epoch runs, best val epoch per seed (car AP by the Rust core, frames 320–399):",
        "",
        "| preset | seeds | car AP 4 m | mAP |",
        "|---|---|---|---|",
    ]
    for preset, s in summary.items():
        lines.append(f"| {preset} | {', '.join(map(str, s['seeds']))} | {fmt(s['ap4'])} | {fmt(s['map'])} |")
    lines += ["", "| comparison (mAP) | difference of means | seed ranges | seeds |", "|---|---|---|---|"]
    for name, c in comparisons(summary):
        if c is None:
            lines.append(f"| {name} | not measured (a preset has no finished run) | | |")
            continue
        ranges = "overlap" if c["overlap"] else "apart"
        lines.append(f"| {name} | {c['diff']:+.4f} | {ranges} | {c['seeds'][0]} / {c['seeds'][1]} |")
    if summary:
        best = max(summary, key=lambda p: summary[p]["map"]["mean"])
        missing = [p for p in PRESETS if p not in summary]
        lines += ["", f"Highest mean mAP of the finished presets: {best} ({fmt(summary[best]['map'])})"
                  + (f"; not finished: {', '.join(missing)}" if missing else "") + "."]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--runs", type=Path, nargs="+", default=[LIVE, RECORDS],
                    help="roots of run folders and records, the first holding a run wins")
    ap.add_argument("--epochs", type=int, default=60, help="the schedule compared (finished runs of it only)")
    ap.add_argument("--json", type=Path, help="also write the per-preset stats and comparisons as JSON")
    args = ap.parse_args(argv)
    summary = summarise(finished_runs(args.runs, args.epochs))
    print(report(summary, args.epochs))
    if args.json:
        args.json.write_text(json.dumps({"epochs": args.epochs, "presets": summary,
                                         "comparisons": dict(comparisons(summary))}, indent=1))


if __name__ == "__main__":
    main()
