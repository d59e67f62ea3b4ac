"""Rotated BEV IoU and greedy per-class NMS (core/src/post/iou.rs, nms.rs): Sutherland-Hodgman
clipping of the smaller box by the larger one in the larger box's frame, in float64; a box is
suppressed when a kept box of its class has IoU > threshold."""

from __future__ import annotations

import math
import struct

import numpy as np


def _bits(v: float) -> int:
    return struct.unpack("<I", struct.pack("<f", v))[0]


def _valid(b) -> bool:
    return all(math.isfinite(v) for v in b) and b[3] > 0.0 and b[4] > 0.0


def _clip(poly, axis: int, sign: float, bound: float):
    out = []
    if not poly:
        return out
    prev = poly[-1]
    d_prev = bound - sign * prev[axis]
    for cur in poly:
        d_cur = bound - sign * cur[axis]
        prev_in, cur_in = d_prev >= 0.0, d_cur >= 0.0
        if prev_in != cur_in:
            t = d_prev / (d_prev - d_cur)
            on = sign * bound
            if axis == 0:
                out.append((on, prev[1] + t * (cur[1] - prev[1])))
            else:
                out.append((prev[0] + t * (cur[0] - prev[0]), on))
        if cur_in:
            out.append(cur)
        prev, d_prev = cur, d_cur
    return out[:16]


def rotated_iou(a, b) -> float:
    """IoU of boxes `(x, y, yaw, length, width)` given as f32 values."""
    a = tuple(float(np.float32(v)) for v in a)
    b = tuple(float(np.float32(v)) for v in b)
    if not _valid(a) or not _valid(b):
        return 0.0
    ba, bb = [_bits(v) for v in a], [_bits(v) for v in b]
    if ba == bb:
        return 1.0
    area_a, area_b = a[3] * a[4], b[3] * b[4]
    a_clips = area_a > area_b if area_a != area_b else ba < bb
    clip, subj, area_c, area_s = (a, b, area_a, area_b) if a_clips else (b, a, area_b, area_a)
    dx, dy = subj[0] - clip[0], subj[1] - clip[1]
    cl, cw, sl, sw = clip[3], clip[4], subj[3], subj[4]
    reach = 0.5 * (math.sqrt(cl * cl + cw * cw) + math.sqrt(sl * sl + sw * sw))
    if dx * dx + dy * dy > reach * reach:
        return 0.0
    sc, cc = math.sin(clip[2]), math.cos(clip[2])
    px = dx * cc + dy * sc
    py = -dx * sc + dy * cc
    rel = subj[2] - clip[2]
    sr, cr = math.sin(rel), math.cos(rel)
    hl, hw = 0.5 * sl, 0.5 * sw
    fx, fy = cr * hl, sr * hl
    lx, ly = -sr * hw, cr * hw
    poly = [(px + fx - lx, py + fy - ly), (px + fx + lx, py + fy + ly),
            (px - fx + lx, py - fy + ly), (px - fx - lx, py - fy - ly)]
    chl, chw = 0.5 * cl, 0.5 * cw
    for axis, sign, bound in ((0, 1.0, chl), (0, -1.0, chl), (1, 1.0, chw), (1, -1.0, chw)):
        poly = _clip(poly, axis, sign, bound)
        if len(poly) < 3:
            return 0.0
    twice, prev = 0.0, poly[-1]
    for cur in poly:
        twice += prev[0] * cur[1] - cur[0] * prev[1]
        prev = cur
    inter = min(max(0.5 * twice, 0.0), min(area_c, area_s))
    union = area_c + area_s - inter
    if union <= 0.0 or not math.isfinite(inter) or not math.isfinite(union):
        return 0.0
    iou = float(np.float32(inter / union))
    return min(max(iou, 0.0), 1.0) if math.isfinite(iou) else 0.0


def nms(boxes, classes, iou_threshold: float, max_keep: int) -> list[int]:
    """Greedy NMS over candidates already in rank order; returns the kept indices in order."""
    keep: list[int] = []
    thr = float(np.float32(iou_threshold))
    for i in range(len(boxes)):
        if len(keep) >= max_keep:
            break
        if not any(classes[k] == classes[i] and rotated_iou(boxes[k], boxes[i]) > thr for k in keep):
            keep.append(i)
    return keep
