"""Training targets (SPEC 8): a head cell is positive for a class when its centre lies inside a
ground-truth BEV box of that class (the nearest box's centre wins when several contain it);
regression targets at positive cells are `[cos, sin, dx, dy, log w, log l]` (dx, dy from the
cell centre to the box centre), standardised with the group's `reg_mean` / `reg_std`."""

from __future__ import annotations

import numpy as np

from .config import REG_OUTPUTS, Config


def head_centres(cfg: Config) -> tuple[np.ndarray, np.ndarray]:
    shift = cfg.head_stride_log2
    hh, hw = cfg.height(shift), cfg.width(shift)
    s = float(cfg.cell_at(shift))
    xs = cfg.grid["x_min"] + (np.arange(hw) + 0.5) * s
    ys = cfg.grid["y_min"] + (np.arange(hh) + 0.5) * s
    return np.meshgrid(xs, ys)  # [Hh, Wh] each


def inside_box(cx: np.ndarray, cy: np.ndarray, x, y, yaw, length, width) -> tuple[np.ndarray, np.ndarray]:
    """Which cell centres `(cx, cy)` lie inside the box, and their squared distances to its
    centre: SPEC 8's positive test, shared by `raw_targets` and `positives`."""
    dx, dy = cx - x, cy - y
    co, si = np.cos(yaw), np.sin(yaw)
    inside = (np.abs(dx * co + dy * si) <= length / 2) & (np.abs(-dx * si + dy * co) <= width / 2)
    return inside, dx * dx + dy * dy


def raw_targets(cfg: Config, boxes: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """`boxes [m, 6]`: `(class_id, x, y, yaw, length, width)`. Returns `cls [C, Hh, Wh]` (0/1),
    `reg [G*6, Hh, Wh]` (raw, not standardised) and `pos [G, Hh, Wh]` (bool)."""
    cx, cy = head_centres(cfg)
    hh, hw = cx.shape
    nc, ng = cfg.num_classes, len(cfg.groups)
    cls = np.zeros((nc, hh, hw), np.float32)
    reg = np.zeros((ng * REG_OUTPUTS, hh, hw), np.float32)
    pos = np.zeros((ng, hh, hw), bool)
    best = np.full((ng, hh, hw), np.inf)
    group_of = []
    for gi, g in enumerate(cfg.groups):
        group_of += [gi] * g.classes
    for c, x, y, yaw, length, width in np.asarray(boxes, np.float64).reshape(-1, 6):
        c = int(c)
        if c < 0 or c >= nc or length <= 0 or width <= 0:
            continue
        g = group_of[c]
        inside, d2 = inside_box(cx, cy, x, y, yaw, length, width)
        take = inside & (d2 < best[g])
        if not take.any():
            continue
        best[g][take] = d2[take]
        # The cell now belongs to this box: positive for its class only, within the group
        # (a nearer box of another class of the group takes the cell from the farther one).
        first = cfg.groups[g].first_class
        cls[first:first + cfg.groups[g].classes, take] = 0.0
        cls[c][take] = 1.0
        pos[g][take] = True
        vals = [np.cos(yaw), np.sin(yaw), x - cx, y - cy, np.log(width), np.log(length)]
        for o, v in enumerate(vals):
            reg[g * REG_OUTPUTS + o][take] = np.broadcast_to(v, cx.shape)[take]
    return cls, reg, pos


def standardise(cfg: Config, reg: np.ndarray) -> np.ndarray:
    out = reg.copy()
    for gi, g in enumerate(cfg.groups):
        m = np.asarray(g.reg_mean, np.float32)[:, None, None]
        s = np.asarray(g.reg_std, np.float32)[:, None, None]
        out[gi * REG_OUTPUTS:(gi + 1) * REG_OUTPUTS] = (reg[gi * REG_OUTPUTS:(gi + 1) * REG_OUTPUTS] - m) / s
    return out


def targets(cfg: Config, boxes: np.ndarray):
    cls, reg, pos = raw_targets(cfg, boxes)
    return cls, standardise(cfg, reg), pos
