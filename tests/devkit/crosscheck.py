#!/usr/bin/env python3
"""Cross-check data for kpbev's evaluator (src/eval) against the official nuScenes devkit.

Generates seeded random ground-truth / prediction sets in the submission layout and computes
their APs with the devkit's own functions: `EvalBoxes.deserialize(.., DetectionBox)`,
`filter_eval_boxes` with `config_factory('detection_cvpr_2019').class_range`, `accumulate`
with `center_distance`, and `calc_ap`; class mAP and mean AP as `DetectionMetrics` takes them
(`np.mean`). The Rust test `tests/eval_devkit.rs` evaluates the same files with `kpbev::eval`
and compares.

    .venv/bin/python tests/devkit/crosscheck.py --out DIR [--sets 60] [--seed 2024]

writes DIR/set_NNN/{gt,pred}.json and DIR/expected.json:
    {"devkit_version": .., "numpy_version": .., "sets": {"set_NNN": {
        "filtered":   {"ap": {class: {"0.5": ap, ..}}, "map": {class: m}, "mean_ap": x,
                       "precision": {class: {"0.5": [101 values], ..}}},
        "no_filter":  {...same, without precision...},
        "radar_only": {...same, without precision...} or null}}}

Each set mixes: score ties (a few discrete scores, or all equal), predictions at exactly a
matching threshold and within 1e-6 of it on both sides, ground truth at its class range
(just below, exactly at, just above), num_pts = 0 and lidar-only boxes (num_radar_pts = 0),
empty samples, prediction-only samples, classes with ground truth and no predictions and the
reverse, competing predictions on one box, and predictions that carry ego_translation (the
devkit range-filters predictions too).
"""

import argparse
import copy
import json
import math
import os
import random
import sys

import numpy as np
from importlib.metadata import version

from nuscenes.eval.common.config import config_factory
from nuscenes.eval.common.data_classes import EvalBoxes
from nuscenes.eval.common.loaders import filter_eval_boxes
from nuscenes.eval.common.utils import center_distance
from nuscenes.eval.detection.algo import accumulate, calc_ap
from nuscenes.eval.detection.constants import DETECTION_NAMES
from nuscenes.eval.detection.data_classes import DetectionBox


class NuscStub:
    """What `filter_eval_boxes` reads from its `nusc` argument: only the bike-rack step, through
    nusc.get('sample', token)['anns'] and nusc.get('sample_annotation', ann). These sets have
    no annotations table, hence no bicycle racks: every sample has no annotations."""

    def get(self, table, token):
        if table == "sample":
            return {"anns": []}
        raise KeyError(f"NuscStub has no table {table!r}")


CFG = config_factory("detection_cvpr_2019")
THS = CFG.dist_ths  # [0.5, 1.0, 2.0, 4.0]
# Offsets from a threshold or range edge: both sides, within 1e-6.
EDGE = [-1e-6, -5e-7, -1e-7, 0.0, 1e-7, 5e-7, 1e-6]


def th_key(th):
    return str(float(th))


def make_box(token, trans, name, score=None, attr="", ego=None, num_pts=None, radar=None, lidar=None):
    b = {
        "sample_token": token,
        "translation": list(trans),
        "size": [1.8, 4.5, 1.6],
        "rotation": [1.0, 0.0, 0.0, 0.0],
        "velocity": [0.0, 0.0],
        "detection_name": name,
        "attribute_name": attr,
    }
    if score is not None:
        b["detection_score"] = float(score)
    if ego is not None:
        b["ego_translation"] = list(ego)
    if num_pts is not None:
        b["num_pts"] = int(num_pts)
    if lidar is not None:
        b["num_lidar_pts"] = int(lidar)
    if radar is not None:
        b["num_radar_pts"] = int(radar)
    return b


def gen_set(rng, k):
    """One random set: (gt_results, pred_results)."""
    flavour = k % 6  # cycles through score / geometry regimes
    n_samples = rng.randint(1, 8)
    tokens = [f"s{k:03d}_{i}" for i in range(n_samples)]
    gt_classes = rng.sample(DETECTION_NAMES, rng.randint(1, 4))
    # Some classes only in predictions (no GT), some GT classes never predicted.
    pred_only = [c for c in DETECTION_NAMES if c not in gt_classes]
    pred_classes = [c for c in gt_classes if rng.random() < 0.8] + rng.sample(pred_only, rng.randint(0, 2))
    if not pred_classes:
        pred_classes = [gt_classes[0]]
    with_radar = k % 7 != 3  # some sets have no num_radar_pts: no radar-only variant
    pred_ego = k % 2 == 0  # predictions carry ego_translation in half the sets
    if flavour == 0:
        score_of = lambda: rng.choice([0.1, 0.3, 0.3, 0.5, 0.7, 0.7, 0.9])
    elif flavour == 1:
        score_of = lambda: 0.5  # all tied
    elif flavour == 2:
        score_of = lambda: rng.random()
    else:
        score_of = lambda: round(rng.random(), 1)
    gt, pred = {}, {}
    for token in tokens:
        ego = (rng.uniform(-500, 500), rng.uniform(-500, 500), 0.0)
        gts, preds = [], []
        n_gt = 0 if rng.random() < 0.15 else rng.randint(1, 12)  # empty samples
        for _ in range(n_gt):
            name = rng.choice(gt_classes)
            rmax = CFG.class_range[name]
            u = rng.random()
            if u < 0.25:
                # At the range edge: just below, exactly at, just above.
                r = rmax + rng.choice(EDGE)
                if rng.random() < 0.5:
                    e = (r * rng.choice([1.0, -1.0]), 0.0) if rng.random() < 0.5 else (0.0, r)
                else:
                    a = rng.uniform(0, 2 * math.pi)
                    e = (r * math.cos(a), r * math.sin(a))
            else:
                r = rng.uniform(0, 1.2 * rmax)
                a = rng.uniform(0, 2 * math.pi)
                e = (r * math.cos(a), r * math.sin(a))
            if rng.random() < 0.2:
                # Exactly representable centre (multiples of 1/8) for exact-threshold offsets.
                e = (round(e[0] * 8) / 8, round(e[1] * 8) / 8)
                ego_s = (round(ego[0] * 8) / 8, round(ego[1] * 8) / 8, 0.0)
            else:
                ego_s = ego
            z = rng.uniform(-1, 2)
            trans = (ego_s[0] + e[0], ego_s[1] + e[1], z)
            ego_t = (trans[0] - ego_s[0], trans[1] - ego_s[1], z)
            v = rng.random()
            if v < 0.15:
                lidar, radar = 0, 0
            elif v < 0.3:
                lidar, radar = rng.randint(1, 30), 0  # lidar only
            else:
                lidar, radar = rng.randint(0, 30), rng.randint(1, 6)
            num_pts = lidar + radar
            gts.append(make_box(token, trans, name, ego=ego_t, num_pts=num_pts,
                                radar=radar if with_radar else None, lidar=lidar))
            # Predictions for this GT box.
            for _ in range(rng.choice([0, 1, 1, 1, 2, 3])):
                pname = name if name in pred_classes and rng.random() < 0.9 else rng.choice(pred_classes)
                w = rng.random()
                if w < 0.35:
                    th = rng.choice(THS)
                    d = th + rng.choice(EDGE)
                    if d == th and rng.random() < 0.7:
                        # Exactly at the threshold along an axis: an exact float distance.
                        off = rng.choice([(th, 0.0), (-th, 0.0), (0.0, th), (0.0, -th)])
                    else:
                        a = rng.uniform(0, 2 * math.pi)
                        off = (d * math.cos(a), d * math.sin(a))
                else:
                    d = rng.choice([rng.uniform(0, 0.6), rng.uniform(0, 2.5), rng.uniform(0, 6)])
                    a = rng.uniform(0, 2 * math.pi)
                    off = (d * math.cos(a), d * math.sin(a))
                pt = (trans[0] + off[0], trans[1] + off[1], z + rng.uniform(-0.5, 0.5))
                pe = (pt[0] - ego_s[0], pt[1] - ego_s[1], pt[2]) if pred_ego else None
                preds.append(make_box(token, pt, pname, score=score_of(), ego=pe,
                                      attr=rng.choice(["", "vehicle.moving"]) if pname == "car" else ""))
        # False positives anywhere.
        for _ in range(rng.randint(0, 6)):
            pname = rng.choice(pred_classes)
            r = rng.uniform(0, 60)
            a = rng.uniform(0, 2 * math.pi)
            pt = (ego[0] + r * math.cos(a), ego[1] + r * math.sin(a), 0.5)
            pe = (pt[0] - ego[0], pt[1] - ego[1], 0.5) if pred_ego else None
            preds.append(make_box(token, pt, pname, score=score_of(), ego=pe))
        rng.shuffle(preds)
        gt[token] = gts
        if rng.random() < 0.1:
            preds = []  # a sample without predictions
        pred[token] = preds
    if rng.random() < 0.2:
        # A prediction-only sample (no GT entry): its predictions are false positives.
        t = f"s{k:03d}_extra"
        pred[t] = [make_box(t, (1.0, 2.0, 0.0), rng.choice(pred_classes), score=score_of())]
    if sum(len(v) for v in pred.values()) == 0:
        t = tokens[0]
        pred[t] = [make_box(t, (0.0, 0.0, 0.0), pred_classes[0], score=0.5)]
    # Shuffle sample order of the prediction file (order decides tie ranking).
    items = list(pred.items())
    rng.shuffle(items)
    return gt, dict(items)


def devkit_eval(gt_results, pred_results, mode):
    """APs through the devkit. mode: 'filtered', 'no_filter' or 'radar_only'."""
    gt_results = copy.deepcopy(gt_results)
    if mode == "radar_only":
        # nuScenes-devkit issue #1114: num_pts = num_radar_pts for a radar-only evaluation.
        for boxes in gt_results.values():
            for b in boxes:
                b["num_pts"] = b["num_radar_pts"]
    gt = EvalBoxes.deserialize(gt_results, DetectionBox)
    pred = EvalBoxes.deserialize(copy.deepcopy(pred_results), DetectionBox)
    if mode != "no_filter":
        nusc = NuscStub()
        # filter_eval_boxes asserts on a set without any box; filtering that is a no-op anyway.
        if len(gt.all) > 0:
            gt = filter_eval_boxes(nusc, gt, CFG.class_range)
        if len(pred.all) > 0:
            pred = filter_eval_boxes(nusc, pred, CFG.class_range)
    out = {"ap": {}, "map": {}}
    if mode == "filtered":
        out["precision"] = {}
    for name in CFG.class_names:
        aps = {}
        for th in THS:
            md = accumulate(gt, pred, name, center_distance, th)
            aps[th_key(th)] = calc_ap(md, CFG.min_recall, CFG.min_precision)
            if mode == "filtered" and any(b.detection_name == name for b in gt.all):
                out["precision"].setdefault(name, {})[th_key(th)] = md.precision.tolist()
        out["ap"][name] = aps
        out["map"][name] = float(np.mean(list(aps.values())))
    out["mean_ap"] = float(np.mean(list(out["map"].values())))
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--out", required=True)
    ap.add_argument("--sets", type=int, default=60)
    ap.add_argument("--seed", type=int, default=2024)
    args = ap.parse_args()
    assert list(CFG.class_range.keys()) == list(DETECTION_NAMES)
    os.makedirs(args.out, exist_ok=True)
    expected = {"devkit_version": version("nuscenes-devkit"), "numpy_version": np.__version__, "sets": {}}
    for k in range(args.sets):
        rng = random.Random(args.seed * 1000 + k)
        gt, pred = gen_set(rng, k)
        name = f"set_{k:03d}"
        d = os.path.join(args.out, name)
        os.makedirs(d, exist_ok=True)
        with open(os.path.join(d, "gt.json"), "w") as f:
            json.dump({"meta": {"kind": "gt"}, "results": gt}, f)
        with open(os.path.join(d, "pred.json"), "w") as f:
            # `meta` omitted: optional on input.
            json.dump({"results": pred}, f)
        has_radar = all("num_radar_pts" in b for boxes in gt.values() for b in boxes) and any(gt.values())
        expected["sets"][name] = {
            "filtered": devkit_eval(gt, pred, "filtered"),
            "no_filter": devkit_eval(gt, pred, "no_filter"),
            "radar_only": devkit_eval(gt, pred, "radar_only") if has_radar else None,
        }
    with open(os.path.join(args.out, "expected.json"), "w") as f:
        json.dump(expected, f)
    print(f"crosscheck: {args.sets} sets written to {args.out} (nuscenes-devkit {expected['devkit_version']}, "
          f"numpy {np.__version__})")


if __name__ == "__main__":
    sys.exit(main())
