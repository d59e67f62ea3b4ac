"""Decoding (SPEC 7; core/src/post/decode.rs): every head cell and class with
`sigmoid(logit) >= score_threshold` is a candidate, ranked by score (descending), ties by lower
cell then lower class; the `pre_nms_top_k` best are decoded (cell centre + (dx, dy), yaw =
atan2(sin, cos), length = exp(log l), width = exp(log w), logs clamped to [-8, 8], after
de-standardising raw * std + mean) and NMS-filtered per class; at most `max_detections` kept."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .config import REG_OUTPUTS, Config
from .nms import nms


@dataclass
class Detection:
    x: float
    y: float
    yaw: float
    length: float
    width: float
    score: float
    class_id: int


def sigmoid(x: np.ndarray) -> np.ndarray:
    x = np.asarray(x, dtype=np.float32)
    with np.errstate(over="ignore"):
        return (np.float32(1.0) / (np.float32(1.0) + np.exp(-x))).astype(np.float32)


def decode(cfg: Config, cls: np.ndarray, reg: np.ndarray, max_detections: int = 500) -> list[Detection]:
    """`cls [num_classes, Hh, Wh]` logits and `reg [groups * 6, Hh, Wh]` of one frame."""
    shift = cfg.head_stride_log2
    hh, hw = cfg.height(shift), cfg.width(shift)
    plane = hh * hw
    nc = cfg.num_classes
    cls = np.asarray(cls, dtype=np.float32).reshape(nc, plane)
    reg = np.asarray(reg, dtype=np.float32).reshape(len(cfg.groups) * REG_OUTPUTS, plane)
    scores = sigmoid(cls)
    thr = np.float32(cfg.score_threshold)
    c_idx, cell_idx = np.nonzero((scores >= thr) & np.isfinite(scores))
    s = scores[c_idx, cell_idx]
    key = cell_idx.astype(np.int64) * nc + c_idx
    order = np.lexsort((key, -s))
    top = min(len(order), cfg.pre_nms_top_k)
    order = order[:top]
    stride = cfg.cell_at(shift)
    x_min, y_min = np.float32(cfg.grid["x_min"]), np.float32(cfg.grid["y_min"])
    group_of = []
    for gi, g in enumerate(cfg.groups):
        group_of += [gi] * g.classes
    boxes, classes, sc = [], [], []
    for o in order:
        cell, c = int(cell_idx[o]), int(c_idx[o])
        gi = group_of[c]
        g = cfg.groups[gi]
        raw = reg[gi * REG_OUTPUTS:(gi + 1) * REG_OUTPUTS, cell]
        r = (raw * np.asarray(g.reg_std, np.float32) + np.asarray(g.reg_mean, np.float32)).astype(np.float32)
        ix, iy = cell % hw, cell // hw
        x = x_min + (np.float32(ix) + np.float32(0.5)) * stride + r[2]
        y = y_min + (np.float32(iy) + np.float32(0.5)) * stride + r[3]
        yaw = np.arctan2(r[1], r[0]).astype(np.float32)
        length = np.exp(np.clip(r[5], np.float32(-8), np.float32(8))).astype(np.float32)
        width = np.exp(np.clip(r[4], np.float32(-8), np.float32(8))).astype(np.float32)
        boxes.append((float(x), float(y), float(yaw), float(length), float(width)))
        classes.append(c)
        sc.append(float(s[o]))
    keep = nms(boxes, classes, cfg.nms_iou, max_detections)
    return [Detection(*boxes[i], sc[i], classes[i]) for i in keep]
