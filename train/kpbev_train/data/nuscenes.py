"""nuScenes through the official devkit (`nuscenes-devkit` 1.2.0), read as src/nuscenes/ reads
it, so that a model trained here sees what `kpbev detect --dataroot` feeds the core (SPEC 1):

- per keyframe sample and radar (sensor index = position in `RADAR_CHANNELS`), the radar
  keyframe `sample_data` and its `prev` chain, at most 5 and stopping at the scene start (the
  walk of the devkit's `from_file_multisweep`); each file read by `RadarPointCloud.from_file`
  with the default state filters (or `disable_filters()`'s) and `remove_close(1 m)`; points
  `(x, y, v_r, rcs)` in f32 with `v_r = (x vx_comp + y vy_comp) / |(x, y)|` (pcd.rs); each
  sweep with its own `calibrated_sensor` and `ego_pose`;
- the reference: the LIDAR_TOP keyframe's timestamp and ego pose;
- the annotations as devkit `Box`es moved into that ego frame (translate by -t, rotate by
  q^-1), named by `category_to_detection_name` (boxes.rs has the same table), as rows
  `(class index, x, y, yaw, length, width)` with pyquaternion's yaw.

Splits: the devkit's scene lists (`mini_train` / `mini_val` for v1.0-mini, `train` / `val`
for v1.0-trainval) when both have scenes in the dataset; otherwise `scene_split` falls back
to a deterministic one by scene name (the last fifth, at least one scene, is val)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..config import Config
from ..frame import Frame, Sweep, aggregate

RADAR_CHANNELS = ["RADAR_FRONT", "RADAR_FRONT_LEFT", "RADAR_FRONT_RIGHT", "RADAR_BACK_LEFT", "RADAR_BACK_RIGHT"]
REF_CHANNEL = "LIDAR_TOP"
NSWEEPS = 5
MIN_DISTANCE = 1.0
# (invalid_states, dynprop_states, ambig_states) kept: RadarPointCloud's class defaults and
# disable_filters() (sweeps.rs `Filters::Default` / `Filters::Disabled`).
FILTERS = {
    "default": ([0], list(range(7)), [3]),
    "disabled": (list(range(18)), list(range(8)), list(range(5))),
}
DEVKIT_SPLITS = {"v1.0-mini": ("mini_train", "mini_val"), "v1.0-trainval": ("train", "val")}


def open_dataset(dataroot: str | Path, version: str = "v1.0-mini"):
    from nuscenes.nuscenes import NuScenes

    return NuScenes(version=version, dataroot=str(dataroot), verbose=False)


def pose(rec: dict) -> tuple:
    """`(translation, [w, x, y, z])` of a calibrated_sensor or ego_pose record (frame.py's pose)."""
    return tuple(float(v) for v in rec["translation"]), tuple(float(v) for v in rec["rotation"])


def radar_points(cloud) -> np.ndarray:
    """`[n, 4]` f32 `(x, y, v_r, rcs)` of a RadarPointCloud (rows 0, 1, 8, 9 = x, y, vx_comp,
    vy_comp; 5 = rcs), v_r in f32 arithmetic as `PcdPoint::radial_velocity`."""
    p = np.asarray(cloud.points, dtype=np.float64).astype(np.float32)
    x, y, rcs, vxc, vyc = p[0], p[1], p[5], p[8], p[9]
    r = np.sqrt(x * x + y * y)
    with np.errstate(divide="ignore", invalid="ignore"):
        vr = np.where(r > 0, (x * vxc + y * vyc) / r, np.float32(0.0)).astype(np.float32)
    return np.stack([x, y, vr, rcs], axis=1).astype(np.float32).reshape(-1, 4)


def channel_sweeps(nusc, sample: dict, channel: str, filters: str = "default",
                   nsweeps: int = NSWEEPS, min_distance: float = MIN_DISTANCE) -> list[Sweep]:
    """One radar's sweeps at a sample, oldest first (the order the core's ring is fed)."""
    from nuscenes.utils.data_classes import RadarPointCloud

    invalid, dynprop, ambig = FILTERS[filters]
    out = []
    tok = sample["data"].get(channel)
    if tok is None:
        return out
    sd = nusc.get("sample_data", tok)
    for _ in range(nsweeps):
        cloud = RadarPointCloud.from_file(str(Path(nusc.dataroot) / sd["filename"]), invalid, dynprop, ambig)
        cloud.remove_close(min_distance)
        cs = nusc.get("calibrated_sensor", sd["calibrated_sensor_token"])
        ep = nusc.get("ego_pose", sd["ego_pose_token"])
        out.append(Sweep(radar_points(cloud), int(sd["timestamp"]), pose(cs), pose(ep)))
        if sd["prev"] == "":
            break
        sd = nusc.get("sample_data", sd["prev"])
    return out[::-1]


def reference(nusc, sample: dict) -> tuple[int, tuple]:
    """`(t_ref_us, ego_to_world_ref)`: the LIDAR_TOP keyframe's timestamp and ego pose."""
    sd = nusc.get("sample_data", sample["data"][REF_CHANNEL])
    return int(sd["timestamp"]), pose(nusc.get("ego_pose", sd["ego_pose_token"]))


def gt_boxes(nusc, sample: dict, ego_to_world, classes: list) -> np.ndarray:
    """`[m, 6]` `(class index, x, y, yaw, length, width)` of the sample's annotations whose
    detection name is in `classes`, in the ego frame of `ego_to_world`."""
    from nuscenes.eval.detection.utils import category_to_detection_name
    from pyquaternion import Quaternion

    t, q = ego_to_world
    q_inv = Quaternion(list(q)).inverse
    rows = []
    for tok in sample["anns"]:
        name = category_to_detection_name(nusc.get("sample_annotation", tok)["category_name"])
        if name not in classes:
            continue
        box = nusc.get_box(tok)
        box.translate(-np.array(t))
        box.rotate(q_inv)
        w, l, _ = box.wlh
        rows.append([classes.index(name), box.center[0], box.center[1], box.orientation.yaw_pitch_roll[0], l, w])
    return np.asarray(rows, np.float64).reshape(-1, 6)


@dataclass
class Keyframe:
    """What the core gets at one sample: per sensor its sweeps (oldest first), the reference,
    and the ground truth in the reference ego frame."""

    token: str
    scene: str
    t_ref_us: int
    ego_to_world: tuple
    sensors: list
    boxes: np.ndarray


def keyframe(nusc, token: str, classes: list, filters: str = "default") -> Keyframe:
    sample = nusc.get("sample", token)
    t_ref, ref = reference(nusc, sample)
    sensors = [channel_sweeps(nusc, sample, ch, filters) for ch in RADAR_CHANNELS]
    scene = nusc.get("scene", sample["scene_token"])["name"]
    return Keyframe(token, scene, t_ref, ref, sensors, gt_boxes(nusc, sample, ref, classes))


def frame(cfg: Config, kf: Keyframe, crop: bool = True) -> Frame:
    """The network input of a keyframe (`frame.aggregate`, 5 sweeps per sensor)."""
    return aggregate(cfg, kf.sensors, kf.t_ref_us, kf.ego_to_world, sweeps_per_sensor=NSWEEPS, crop=crop)


def scene_samples(nusc, scene_name: str) -> list[str]:
    """The sample tokens of a scene in time order (following `next`)."""
    scene = next(s for s in nusc.scene if s["name"] == scene_name)
    out, tok = [], scene["first_sample_token"]
    while tok:
        out.append(tok)
        tok = nusc.get("sample", tok)["next"]
    return out


def scene_split(nusc, version: str) -> tuple[list[str], list[str], str]:
    """`(train scenes, val scenes, how)`: the devkit's split of `version` restricted to the
    scenes present when both parts keep a scene, else the last fifth by name as val."""
    present = sorted(s["name"] for s in nusc.scene)
    names = DEVKIT_SPLITS.get(version)
    if names is not None:
        from nuscenes.utils.splits import create_splits_scenes

        splits = create_splits_scenes()
        tr = [s for s in splits[names[0]] if s in present]
        va = [s for s in splits[names[1]] if s in present]
        if tr and va:
            return tr, va, f"devkit {names[0]} / {names[1]}"
    if len(present) < 2:
        raise ValueError(f"{version}: {len(present)} scene(s), a scene split needs 2")
    n_val = max(1, len(present) // 5)
    return present[:-n_val], present[-n_val:], f"by name: last {n_val} of {len(present)} scenes as val"
