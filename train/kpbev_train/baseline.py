"""The trivial baseline a shipped model must beat (issue 3, item 7): one car-sized box
(4.5 x 1.8 m, heading along x) per cluster of moving points (|v_r| >= 0.5 m/s, clusters =
connected components of points within 2 m), scored by the cluster's point count. Writes a
nuScenes-layout results file that `kpbev eval --astyx ROOT --pred FILE` scores.

    python -m kpbev_train.baseline --frames 320..400 --out ../out/baseline.json"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

import numpy as np

from .data import astyx

GRID = (0.0, 96.0, -48.0, 48.0)


def clusters(xy: np.ndarray, link: float) -> list:
    n = len(xy)
    parent = list(range(n))

    def find(i):
        while parent[i] != i:
            parent[i] = parent[parent[i]]
            i = parent[i]
        return i

    d2 = ((xy[:, None, :] - xy[None, :, :]) ** 2).sum(-1)
    for i, j in zip(*np.nonzero(np.triu(d2 <= link * link, 1))):
        parent[find(i)] = find(j)
    groups: dict = {}
    for i in range(n):
        groups.setdefault(find(i), []).append(i)
    return list(groups.values())


def frame_boxes(points: np.ndarray, min_speed: float = 0.5, link: float = 2.0) -> list:
    x0, x1, y0, y1 = GRID
    p = points[(points[:, 0] >= x0) & (points[:, 0] < x1) & (points[:, 1] >= y0) & (points[:, 1] < y1)]
    moving = p[np.abs(p[:, 2]) >= min_speed]
    out = []
    for members in clusters(moving[:, :2].astype(np.float64), link) if len(moving) else []:
        c = moving[members, :2].mean(0)
        out.append((float(c[0]), float(c[1]), 1.0 - math.exp(-len(members) / 5.0)))
    return out


def results(root: Path, frames) -> dict:
    res = {}
    for f in frames:
        tok = f"{f:06d}"
        res[tok] = [{"sample_token": tok, "translation": [x, y, 0.8], "size": [1.8, 4.5, 1.6],
                     "rotation": [1.0, 0.0, 0.0, 0.0], "velocity": [0.0, 0.0], "detection_name": "car",
                     "detection_score": s, "attribute_name": ""}
                    for x, y, s in sorted(frame_boxes(astyx.read_points(root, f)), key=lambda b: -b[2])[:500]]
    return {"meta": {"use_camera": False, "use_external": False, "use_lidar": False, "use_map": False,
                     "use_radar": True}, "results": res}


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description="the moving-point-cluster baseline")
    ap.add_argument("--astyx", type=Path, default=None)
    ap.add_argument("--frames", default="320..400")
    ap.add_argument("--out", type=Path, required=True)
    a = ap.parse_args(argv)
    lo, hi = (int(v) for v in a.frames.split(".."))
    root = a.astyx or astyx.default_root()
    a.out.write_text(json.dumps(results(root, range(lo, hi))))
    print(f"wrote {a.out}")


if __name__ == "__main__":
    main()
