//! Decoding (SPEC 7): every head cell and class with `sigmoid(logit) ≥ score_threshold`
//! becomes a candidate; the `pre_nms_top_k` best (score descending, ties by lower cell index,
//! then lower class id) are decoded into boxes, NMS-filtered per class, and the first
//! `max_detections` survivors are written in descending score order.

use crate::error::prefix_mut;
use crate::model::config::{Config, REG_OUTPUTS};
use crate::post::iou::BevBox;
use crate::post::nms::nms_with;
use crate::stats::FrameStats;

/// One detected object, in the ego frame at detect time (see `docs/conventions.md`).
///
/// `#[repr(C)]` with the layout of the C API's `kpbev_detection` (7 × 4 bytes, this field
/// order; `kpbev-ffi` asserts it at compile time), so that `kpbev_detect` hands the caller's
/// array to [`Detector::detect`](crate::Detector::detect) as it is.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Detection {
    /// Box centre x (m).
    pub x: f32,
    /// Box centre y (m).
    pub y: f32,
    /// Heading (rad, counter-clockwise from +x, in (−π, π]).
    pub yaw: f32,
    /// Extent along the heading (m).
    pub length: f32,
    /// Extent across the heading (m).
    pub width: f32,
    /// Sigmoid confidence in [score_threshold, 1].
    pub score: f32,
    /// Index into the model's class names.
    pub class_id: u32,
}

/// Decoding scratch, in the arena.
pub struct DecodeBuffers<'b> {
    /// One sort key per candidate (`Hh·Wh·num_classes`).
    pub keys: &'b mut [u64],
    /// `pre_nms_top_k × 5` decoded boxes `[x, y, yaw, length, width]`.
    pub boxes: &'b mut [f32],
    /// `max_detections` kept indices.
    pub keep: &'b mut [u32],
}

/// Logistic function.
#[inline]
pub fn sigmoid(x: f32) -> f32 {
    1.0 / (1.0 + libm::expf(-x))
}

/// Decodes the head maps (`cls [num_classes, Hh·Wh]`, `reg [groups·6, Hh·Wh]`) into `out`
/// (length ≥ `buf.keep.len()`); returns the number of boxes written.
pub fn decode(
    cfg: &Config,
    cls: &[f32],
    reg: &[f32],
    buf: DecodeBuffers<'_>,
    out: &mut [Detection],
    stats: &mut FrameStats,
) -> usize {
    let DecodeBuffers { keys, boxes, keep } = buf;
    let g = &cfg.grid;
    let shift = cfg.head_stride_log2 as usize;
    let (hh, hw) = (g.height(shift), g.width(shift));
    let plane = hh * hw;
    let nc = cfg.num_classes as usize;
    let stride = g.cell_at(shift);
    let mut m = 0usize;
    for c in 0..nc {
        let Some(map) = cls.get(c * plane..c * plane + plane) else { break };
        for (cell, &logit) in map.iter().enumerate() {
            let score = sigmoid(logit);
            if score >= cfg.score_threshold && score.is_finite() {
                if let Some(k) = keys.get_mut(m) {
                    *k = ((!score.to_bits() as u64) << 32) | (cell * nc + c) as u64;
                    m += 1;
                }
            }
        }
    }
    stats.boxes_above_threshold = m as u32;
    // `m` only grows where `keys[m]` exists.
    let keys = prefix_mut(keys, m, "decode: more candidates than keys");
    keys.sort_unstable();
    let cut = m.min(cfg.pre_nms_top_k as usize).min(boxes.len() / 5);
    let group_of = |class: usize| {
        cfg.groups().iter().position(|gr| (class as u32) < gr.first_class.saturating_add(gr.num_classes))
    };
    // Decodes the `cut` best candidates, keeping (compacted in place, in score order) those
    // with a finite box: a NaN or ∞ regression output is never a detection.
    // In bounds: top ≤ j < cut ≤ m = keys.len() and 5 · cut ≤ boxes.len().
    let mut top = 0usize;
    for j in 0..cut {
        let k = keys[j];
        let idx = (k & 0xFFFF_FFFF) as usize;
        let (cell, class) = (idx / nc.max(1), idx % nc.max(1));
        let Some((gi, grp)) = group_of(class).and_then(|gi| Some((gi, cfg.groups.get(gi)?))) else {
            debug_assert!(false, "decode: class {class} in no group of a validated config");
            continue;
        };
        let mut r = [0.0f32; REG_OUTPUTS];
        for (o, v) in r.iter_mut().enumerate() {
            let raw = reg.get((gi * REG_OUTPUTS + o) * plane + cell).copied().unwrap_or(0.0);
            *v = raw * grp.reg_std[o] + grp.reg_mean[o];
        }
        let (ix, iy) = (cell % hw.max(1), cell / hw.max(1));
        let b = [
            g.x_min + (ix as f32 + 0.5) * stride + r[2],
            g.y_min + (iy as f32 + 0.5) * stride + r[3],
            libm::atan2f(r[1], r[0]),
            libm::expf(r[5].clamp(-8.0, 8.0)),
            libm::expf(r[4].clamp(-8.0, 8.0)),
        ];
        if !b.iter().all(|v| v.is_finite()) {
            continue;
        }
        keys[top] = k;
        boxes[5 * top..5 * top + 5].copy_from_slice(&b);
        top += 1;
    }
    stats.boxes_before_nms = top as u32;
    let keys = &*keys;
    let boxes = &*boxes;
    let class_of = |i: usize| keys.get(i).map(|k| ((k & 0xFFFF_FFFF) as usize % nc.max(1)) as u32);
    let box_of = |i: usize| {
        boxes.get(5 * i..5 * i + 5).map(|b| BevBox { x: b[0], y: b[1], yaw: b[2], length: b[3], width: b[4] })
    };
    let cap = keep.len().min(out.len());
    let kept = nms_with(top, &class_of, &box_of, cfg.nms_iou, keep.split_at_mut(cap).0);
    for (o, &i) in out.iter_mut().zip(keep.iter().take(kept)) {
        let i = i as usize;
        let (Some(k), Some(b)) = (keys.get(i), boxes.get(5 * i..5 * i + 5)) else {
            debug_assert!(false, "decode: NMS kept candidate {i} beyond the decoded ones");
            continue;
        };
        *o = Detection {
            x: b[0],
            y: b[1],
            yaw: b[2],
            length: b[3],
            width: b[4],
            score: f32::from_bits(!((k >> 32) as u32)),
            class_id: ((k & 0xFFFF_FFFF) as usize % nc.max(1)) as u32,
        };
    }
    stats.boxes_after_nms = kept as u32;
    kept
}
