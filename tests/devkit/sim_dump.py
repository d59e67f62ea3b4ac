"""Dumps what the nuScenes devkit computes on a (simulated) nuScenes dataset, for the reader's test.

Usage: python sim_dump.py DATAROOT VERSION OUT.json [DISABLED_EVERY]

For every sample (table order): the LIDAR_TOP reference (timestamp, ego pose); per radar channel
the output of RadarPointCloud.from_file_multisweep(nusc, sample, chan, 'LIDAR_TOP', nsweeps=5,
min_distance=1.0) with the default filters, moved from the LIDAR_TOP sensor frame to its ego frame
(SPEC 1's reference: the ego frame of the LIDAR_TOP keyframe) by the LIDAR_TOP calibrated_sensor
transform, as rows of 18 fields (x, y, z replaced) and the per-point time lags; for every
DISABLED_EVERY-th sample also the same with RadarPointCloud.disable_filters(); and the boxes:
nusc.get_box(ann) translated by -pose.translation and rotated by pose.rotation^-1, with yaw,
detection name, point counts and nusc.box_velocity.
"""
import json
import math
import sys

import numpy as np
from pyquaternion import Quaternion

from nuscenes.eval.detection.utils import category_to_detection_name
from nuscenes.nuscenes import NuScenes
from nuscenes.utils.data_classes import RadarPointCloud
from nuscenes.utils.geometry_utils import transform_matrix

CHANNELS = ['RADAR_FRONT', 'RADAR_FRONT_LEFT', 'RADAR_FRONT_RIGHT', 'RADAR_BACK_LEFT', 'RADAR_BACK_RIGHT']


def fin(v):
    return v if math.isfinite(v) else None


def sweeps(nusc, sample, car_from_ref):
    out = {}
    for chan in CHANNELS:
        pc, times = RadarPointCloud.from_file_multisweep(nusc, sample, chan, 'LIDAR_TOP', nsweeps=5,
                                                         min_distance=1.0)
        pts = pc.points.copy()
        xyz1 = np.vstack((pts[:3, :], np.ones((1, pts.shape[1]))))
        pts[:3, :] = (car_from_ref @ xyz1)[:3, :]
        out[chan] = {"points": [[fin(v) for v in col] for col in pts.T.tolist()],
                     "times": times[0].tolist()}
    return out


def main():
    dataroot, version, out_path = sys.argv[1], sys.argv[2], sys.argv[3]
    every = int(sys.argv[4]) if len(sys.argv) > 4 else 0
    nusc = NuScenes(version=version, dataroot=dataroot, verbose=False)
    samples = []
    for n, sample in enumerate(nusc.sample):
        ref_sd = nusc.get('sample_data', sample['data']['LIDAR_TOP'])
        ref_pose = nusc.get('ego_pose', ref_sd['ego_pose_token'])
        ref_cs = nusc.get('calibrated_sensor', ref_sd['calibrated_sensor_token'])
        car_from_ref = transform_matrix(ref_cs['translation'], Quaternion(ref_cs['rotation']), inverse=False)
        rec = {"token": sample['token'], "timestamp": ref_sd['timestamp'],
               "ego_translation": ref_pose['translation'], "ego_rotation": ref_pose['rotation']}
        RadarPointCloud.default_filters()
        rec["default"] = sweeps(nusc, sample, car_from_ref)
        if every > 0 and n % every == 0:
            RadarPointCloud.disable_filters()
            rec["disabled"] = sweeps(nusc, sample, car_from_ref)
            RadarPointCloud.default_filters()
        boxes = []
        for ann_token in sample['anns']:
            ann = nusc.get('sample_annotation', ann_token)
            box = nusc.get_box(ann_token)
            box.translate(-np.array(ref_pose['translation']))
            box.rotate(Quaternion(ref_pose['rotation']).inverse)
            boxes.append({
                "token": ann_token,
                "center": box.center.tolist(),
                "wlh": box.wlh.tolist(),
                "orientation": box.orientation.q.tolist(),
                "yaw": box.orientation.yaw_pitch_roll[0],
                "category": ann['category_name'],
                "detection_name": category_to_detection_name(ann['category_name']),
                "num_lidar_pts": ann['num_lidar_pts'],
                "num_radar_pts": ann['num_radar_pts'],
                "velocity": [fin(v) for v in nusc.box_velocity(ann_token).tolist()],
            })
        rec["boxes"] = boxes
        samples.append(rec)
    with open(out_path, "w") as fh:
        json.dump({"samples": samples}, fh)


if __name__ == "__main__":
    main()
