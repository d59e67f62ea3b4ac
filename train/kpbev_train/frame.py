"""Frame aggregation (SPEC 1; core/src/frame/aggregate.rs): sweeps of every sensor inside the
time window, moved to the reference ego frame with full 3D transforms in float64, cropped to
the grid, with features `[x, y, v_r, rcs, dt]` normalised as `(f - mean) / std` in float32.
Point order: sensors by id, each sensor's sweeps newest first, points as given."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .config import Config

IDENTITY = ((0.0, 0.0, 0.0), (1.0, 0.0, 0.0, 0.0))


def pose_matrix(pose) -> np.ndarray:
    """3x4 matrix of a pose `(translation[3], quaternion [w, x, y, z])` (pose.rs `matrix`)."""
    t, q = pose
    w, x, y, z = q
    n = (w * w + x * x + y * y + z * z) ** 0.5
    w, x, y, z = (w / n, x / n, y / n, z / n) if n > 0 else (1.0, 0.0, 0.0, 0.0)
    return np.array([
        [1.0 - 2.0 * (y * y + z * z), 2.0 * (x * y - w * z), 2.0 * (x * z + w * y), t[0]],
        [2.0 * (x * y + w * z), 1.0 - 2.0 * (x * x + z * z), 2.0 * (y * z - w * x), t[1]],
        [2.0 * (x * z - w * y), 2.0 * (y * z + w * x), 1.0 - 2.0 * (x * x + y * y), t[2]],
    ], dtype=np.float64)


def compose(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    m = np.zeros((3, 4))
    for i in range(3):
        for j in range(4):
            s = a[i][0] * b[0][j] + a[i][1] * b[1][j] + a[i][2] * b[2][j]
            if j == 3:
                s += a[i][3]
            m[i][j] = s
    return m


def inverse(a: np.ndarray) -> np.ndarray:
    m = np.zeros((3, 4))
    for i in range(3):
        for j in range(3):
            m[i][j] = a[j][i]
        m[i][3] = -(a[0][i] * a[0][3] + a[1][i] * a[1][3] + a[2][i] * a[2][3])
    return m


@dataclass
class Sweep:
    """One sweep: `points` is `[n, 4]` float32 `(x, y, v_r, rcs)` in the sensor frame."""

    points: np.ndarray
    timestamp_us: int = 0
    sensor_to_ego: tuple = IDENTITY
    ego_to_world: tuple = IDENTITY


@dataclass
class Frame:
    """The aggregated frame: positions `[n, 2]` (m, reference ego frame, f32) and normalised
    features `[n, 5]` (f32), plus the counts of `FrameStats`."""

    pos: np.ndarray
    feat: np.ndarray
    raw: np.ndarray
    dropped_outside: int = 0
    dropped_nonfinite: int = 0
    stats: dict = field(default_factory=dict)


def aggregate(cfg: Config, sensors: list[list[Sweep]], t_ref_us: int = 0, ego_to_world_ref=IDENTITY,
              sweeps_per_sensor: int | None = None, crop: bool = True) -> Frame:
    """`sensors[s]` lists sensor s's sweeps in push order (oldest first); the newest
    `sweeps_per_sensor` are kept, as the core's rings do. With `crop=False` points outside the
    grid are kept (for augmentation before `from_raw` crops)."""
    g = cfg.grid
    x_min, x_max = np.float32(g["x_min"]), np.float32(g["x_max"])
    y_min, y_max = np.float32(g["y_min"]), np.float32(g["y_max"])
    world_to_ref = inverse(pose_matrix(ego_to_world_ref))
    oldest = max(t_ref_us - cfg.max_age_us, 0)
    newest = t_ref_us + cfg.max_lead_us
    mean = np.asarray(cfg.feature_mean, dtype=np.float32)
    std = np.asarray(cfg.feature_std, dtype=np.float32)
    pos_l, raw_l = [], []
    outside = nonfinite = 0
    for sweeps in sensors:
        ring = sweeps if sweeps_per_sensor is None else sweeps[-sweeps_per_sensor:]
        for sw in reversed(ring):
            if sw.timestamp_us < oldest or sw.timestamp_us > newest:
                continue
            m = compose(compose(world_to_ref, pose_matrix(sw.ego_to_world)), pose_matrix(sw.sensor_to_ego))
            dt = np.float32((t_ref_us - sw.timestamp_us) * 1e-6)
            p = np.asarray(sw.points, dtype=np.float32).reshape(-1, 4)
            fin = np.isfinite(p).all(axis=1)
            nonfinite += int((~fin).sum())
            p = p[fin]
            x = p[:, 0].astype(np.float64)
            y = p[:, 1].astype(np.float64)
            qx = (m[0][0] * x + m[0][1] * y + m[0][2] * 0.0 + m[0][3]).astype(np.float32)
            qy = (m[1][0] * x + m[1][1] * y + m[1][2] * 0.0 + m[1][3]).astype(np.float32)
            if crop:
                inside = (qx >= x_min) & (qx < x_max) & (qy >= y_min) & (qy < y_max)
            else:
                inside = np.ones(qx.shape, bool)
            outside += int((~inside).sum())
            qx, qy, p = qx[inside], qy[inside], p[inside]
            pos_l.append(np.stack([qx, qy], axis=1))
            raw_l.append(np.stack([qx, qy, p[:, 2], p[:, 3], np.full_like(qx, dt)], axis=1))
    pos = np.concatenate(pos_l, 0) if pos_l else np.zeros((0, 2), np.float32)
    raw = np.concatenate(raw_l, 0) if raw_l else np.zeros((0, 5), np.float32)
    feat = ((raw - mean) / std).astype(np.float32)
    return Frame(pos=pos.astype(np.float32), feat=feat, raw=raw.astype(np.float32),
                 dropped_outside=outside, dropped_nonfinite=nonfinite)


def from_raw(cfg: Config, raw: np.ndarray) -> Frame:
    """A frame of points already in the reference frame, `raw [n, 5]` = `[x, y, v_r, rcs, dt]`
    (an uncropped, possibly augmented `aggregate`): cropped to the grid and normalised as
    `aggregate` does, so `from_raw(cfg, aggregate(..., crop=False).raw)` equals `aggregate(...)`."""
    g = cfg.grid
    raw = np.asarray(raw, dtype=np.float32).reshape(-1, 5)
    qx, qy = raw[:, 0], raw[:, 1]
    inside = ((qx >= np.float32(g["x_min"])) & (qx < np.float32(g["x_max"]))
              & (qy >= np.float32(g["y_min"])) & (qy < np.float32(g["y_max"])))
    raw = raw[inside]
    mean = np.asarray(cfg.feature_mean, dtype=np.float32)
    std = np.asarray(cfg.feature_std, dtype=np.float32)
    feat = ((raw - mean) / std).astype(np.float32)
    return Frame(pos=np.ascontiguousarray(raw[:, :2]), feat=feat, raw=raw, dropped_outside=int((~inside).sum()))


def single_sweep(cfg: Config, points: np.ndarray) -> Frame:
    """An Astyx frame: one sensor, one sweep, identity poses, dt = 0."""
    return aggregate(cfg, [[Sweep(np.asarray(points, dtype=np.float32))]])
