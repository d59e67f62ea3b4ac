"""Astyx HiRes2019 (`radar_6455/*.txt`, `groundtruth_obj3d/*.json`), as src/astyx.rs reads it:
one front radar, one sweep per frame, boxes in the radar frame (identity calibration)."""

from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

TRAIN = range(0, 320)
VAL = range(320, 400)


def default_root() -> Path | None:
    cands = []
    if os.environ.get("KPBEV_DATASETS"):
        cands.append(Path(os.environ["KPBEV_DATASETS"]) / "astyx-hires2019")
    here = Path(__file__).resolve()
    cands.append(Path("../shared/datasets/astyx-hires2019"))
    cands.append(here.parents[3] / "../shared/datasets/astyx-hires2019")
    for c in cands:
        if (c / "radar_6455").is_dir():
            return c.resolve()
    return None


def read_points(root: Path, frame: int) -> np.ndarray:
    """`[n, 4]` float32 `(x, y, v_r, rcs=Mag)`; z dropped. Each number is parsed straight to
    f32 as Rust's `str::parse::<f32>` does (round-to-nearest of the decimal)."""
    path = Path(root) / "radar_6455" / f"{frame:06d}.txt"
    lines = [l for l in path.read_text().splitlines() if l.strip()]
    if lines[0].split() != ["X", "Y", "Z", "V_r", "Mag"]:
        raise ValueError(f"{path}: unexpected header {lines[0]!r}")
    rows = [l.split() for l in lines[1:]]
    # float -> f32 double rounding can differ from a direct decimal -> f32 rounding only for
    # decimals within 2^-54 relative of an f32 midpoint; the golden test checks equality.
    arr = np.array([[float(r[0]), float(r[1]), float(r[3]), float(r[4])] for r in rows], dtype=np.float64)
    return arr.astype(np.float32).reshape(-1, 4)


@dataclass
class Box:
    cls: str
    x: float
    y: float
    yaw: float
    length: float
    width: float


def read_boxes(root: Path, frame: int) -> list[Box]:
    path = Path(root) / "groundtruth_obj3d" / f"{frame:06d}.json"
    d = json.loads(path.read_text())
    out = []
    for o in d.get("objects", []):
        w, x, y, z = o["orientation_quat"]
        yaw = math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
        c, s = o["center3d"], o["dimension3d"]
        out.append(Box(o.get("classname", ""), float(c[0]), float(c[1]), yaw, float(s[0]), float(s[1])))
    return out
