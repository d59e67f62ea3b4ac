"""Runs the nuScenes devkit's DetectionEval (detection_cvpr_2019) on a dataset and a results file.

Usage: python sim_eval.py DATAROOT VERSION EVAL_SET RESULTS.json OUT_DIR METRICS.json

METRICS.json: {"label_aps": {class: {dist_th: ap}}, "mean_dist_aps": {class: map}, "mean_ap": m,
"n_gt": {class: count after filter_eval_boxes}}.
"""
import json
import sys

from nuscenes.eval.common.config import config_factory
from nuscenes.eval.detection.evaluate import DetectionEval
from nuscenes.nuscenes import NuScenes


def main():
    dataroot, version, eval_set, results, out_dir, metrics_path = sys.argv[1:7]
    nusc = NuScenes(version=version, dataroot=dataroot, verbose=False)
    cfg = config_factory('detection_cvpr_2019')
    ev = DetectionEval(nusc, cfg, results, eval_set=eval_set, output_dir=out_dir, verbose=False)
    metrics, _ = ev.evaluate()
    ser = metrics.serialize()
    n_gt = {}
    for boxes in ev.gt_boxes.boxes.values():
        for b in boxes:
            n_gt[b.detection_name] = n_gt.get(b.detection_name, 0) + 1
    out = {"label_aps": ser["label_aps"], "mean_dist_aps": ser["mean_dist_aps"], "mean_ap": ser["mean_ap"],
           "n_gt": n_gt}
    with open(metrics_path, "w") as fh:
        json.dump(out, fh)


if __name__ == "__main__":
    main()
