"""Dumps what the nuScenes devkit's RadarPointCloud.from_file reads from radar PCD files.

Usage: python pcd_dump.py OUT.json FILE.pcd [FILE.pcd ...]

OUT.json: {path: {"default": [[18 fields], ...], "disabled": [...], "all": [...], "v_r": [...]}}
- default:  the class-level default filters (invalid_state 0, dyn_prop 0..6, ambig_state 3);
- disabled: RadarPointCloud.disable_filters() (invalid_state 0..17, dyn_prop 0..7, ambig 0..4);
- all:      every point (each state filter set to range(-128, 128));
- v_r:      (x vx_comp + y vy_comp) / hypot(x, y) of the "all" points, in float64.
Fields are in file order, as the devkit's float64 matrix holds them (non-finite values as null).
"""
import json
import math
import sys

from nuscenes.utils.data_classes import RadarPointCloud


def rows(pc):
    return [[v if math.isfinite(v) else None for v in col] for col in pc.points.T.tolist()]


def main():
    out_path, files = sys.argv[1], sys.argv[2:]
    everything = list(range(-128, 128))
    out = {}
    for f in files:
        RadarPointCloud.default_filters()
        default = RadarPointCloud.from_file(f)
        RadarPointCloud.disable_filters()
        disabled = RadarPointCloud.from_file(f)
        RadarPointCloud.default_filters()
        allp = RadarPointCloud.from_file(f, invalid_states=everything, dynprop_states=everything,
                                         ambig_states=everything)
        p = allp.points
        vr = []
        for i in range(p.shape[1]):
            x, y, vxc, vyc = float(p[0, i]), float(p[1, i]), float(p[8, i]), float(p[9, i])
            r = math.hypot(x, y)
            vr.append((x * vxc + y * vyc) / r if r > 0 else 0.0)
        out[f] = {"default": rows(default), "disabled": rows(disabled), "all": rows(allp), "v_r": vr}
    with open(out_path, "w") as fh:
        json.dump(out, fh)


if __name__ == "__main__":
    main()
