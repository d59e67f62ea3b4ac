"""How many positive head cells each ground-truth box gets under SPEC 8's target rule (a head
cell is positive when its centre lies inside the box; of several boxes, the nearest centre
wins): the head's cells are 2 m apart on the Astyx grid and a car is about 1.8 m wide, so some
cars get no positive cell and are trained as background. A measurement for docs/training.md,
not part of training.

    cd train && ../.venv/bin/python -m kpbev_train.positives --frames 0..320"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from .config import Config, preset
from .data import astyx
from .targets import head_centres, inside_box
from .train import load_astyx, parse_range


def positives_per_box(cfg: Config, boxes: np.ndarray) -> np.ndarray:
    """`boxes [m, 6]` (class, x, y, yaw, length, width) -> the positive cells each box owns
    (one group: the nearest containing box's centre takes a cell, as `targets.raw_targets`)."""
    cx, cy = head_centres(cfg)
    if len(boxes) == 0:
        return np.zeros(0, int)
    d2 = np.full((len(boxes),) + cx.shape, np.inf)
    for i, (_, x, y, yaw, length, width) in enumerate(np.asarray(boxes, np.float64).reshape(-1, 6)):
        inside, dist2 = inside_box(cx, cy, x, y, yaw, length, width)
        d2[i][inside] = dist2[inside]
    owner = np.where(np.isfinite(d2).any(0), d2.argmin(0), -1)
    return np.array([(owner == i).sum() for i in range(len(boxes))])


def in_grid(cfg: Config, boxes: np.ndarray) -> np.ndarray:
    g = cfg.grid
    b = np.asarray(boxes, np.float64).reshape(-1, 6)
    return (b[:, 1] >= g["x_min"]) & (b[:, 1] < g["x_max"]) & (b[:, 2] >= g["y_min"]) & (b[:, 2] < g["y_max"])


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--root", type=Path, default=None, help="Astyx HiRes2019 root (default: ../shared/datasets)")
    ap.add_argument("--frames", default="0..320", help="frames a..b (default: the train split)")
    a = ap.parse_args(argv)
    root = a.root or astyx.default_root()
    if root is None:
        raise SystemExit("positives: no Astyx root (pass --root)")
    cfg = preset("kpbev-ss")  # every preset has the same grid and head stride
    counts = []
    for _, boxes in load_astyx(root, parse_range(a.frames), cfg):
        counts += list(positives_per_box(cfg, boxes)[in_grid(cfg, boxes)])
    c = np.array(counts)
    print(f"{len(c)} boxes with their centre in the grid, frames {a.frames}; "
          f"positive head cells per box: mean {c.mean():.2f}")
    for k in range(4):
        print(f"  {k}: {(c == k).sum():5d} ({(c == k).mean():.1%})")
    print(f"  4+: {(c >= 4).sum():4d} ({(c >= 4).mean():.1%})")


if __name__ == "__main__":
    main()
