//! The frames that fill a model's capacities (`kpbev bench --worst-case`), for a latency
//! bound an integrator can budget with instead of a median.
//!
//! The frame itself (points, layouts) is the core's [`kpbev_core::worst_case`], which the C
//! API exposes too, so the Rust and the C bench run the same points. Decoding's
//! worst case, `pre_nms_top_k` candidates of which `max_detections` survive NMS, needs head
//! maps no trained model gives: [`decode_worst`] times the core's decoder on crafted maps (every
//! score above the threshold, tiny boxes that never overlap).

use std::time::Instant;

use kpbev_core::internal::post::decode::{decode, DecodeBuffers};
use kpbev_core::worst_case::{sweep, FRAME_US};
use kpbev_core::{Capacities, Config, Detection, FrameStats, Pose, RadarPoint};

use crate::nuscenes::rig::{RigFrame, RigSweep};

pub use kpbev_core::worst_case::Layout;

/// The frame of `layout` that fills `caps` for `cfg` (the core's [`sweep`], every sensor at the
/// ego origin): `max_sensors × sweeps_per_sensor` sweeps of `max_points_per_sweep` points.
pub fn frame(cfg: &Config, caps: &Capacities, layout: Layout) -> RigFrame {
    let id = Pose::IDENTITY;
    let mut buf = vec![RadarPoint::default(); caps.max_points_per_sweep as usize];
    let mut sweeps = Vec::with_capacity((caps.max_sensors * caps.sweeps_per_sensor) as usize);
    // Oldest sweeps first, so every sensor's timestamps increase.
    for k in 0..caps.sweeps_per_sensor {
        for sensor in 0..caps.max_sensors {
            let timestamp_us = sweep(cfg, caps, layout, k, sensor, &mut buf).expect("indices within the capacities");
            sweeps.push(RigSweep {
                sensor,
                timestamp_us,
                translation: id.translation,
                rotation: id.rotation,
                points: buf.iter().map(|p| [p.x, p.y, p.v_r, p.rcs]).collect(),
            });
        }
    }
    RigFrame { timestamp_us: FRAME_US, sweeps }
}

/// Decoding and NMS at their worst, timed `runs` times on the core's decoder.
#[derive(Clone, Debug)]
pub struct DecodeWorst {
    /// Candidates above the threshold (every class at every head cell).
    pub candidates: u32,
    /// Boxes entering NMS (`pre_nms_top_k`).
    pub before_nms: u32,
    /// Boxes kept (`max_detections`, when `pre_nms_top_k` is at least that).
    pub kept: u32,
    /// Milliseconds of each run.
    pub ms: Vec<f64>,
}

/// Crafted head maps (every logit 10, so every score passes; boxes e⁻⁸ m on a side at their
/// cells' centres, so none overlaps another) through [`decode`] with buffers as large as the
/// arena's, `runs` times.
pub fn decode_worst(cfg: &Config, caps: &Capacities, runs: usize) -> DecodeWorst {
    let g = &cfg.grid;
    let shift = cfg.head_stride_log2 as usize;
    let plane = g.width(shift) * g.height(shift);
    let nc = cfg.num_classes as usize;
    let groups = cfg.groups().len();
    let cls = vec![10.0f32; nc * plane];
    let mut reg = vec![0.0f32; groups * 6 * plane];
    for gi in 0..groups {
        // Outputs 4 and 5 are the log sizes: far below the clamp.
        for o in 4..6 {
            reg[(gi * 6 + o) * plane..(gi * 6 + o + 1) * plane].fill(-1e3);
        }
    }
    let mut keys = vec![0u64; nc * plane];
    let mut boxes = vec![0f32; 5 * cfg.pre_nms_top_k as usize];
    let mut keep = vec![0u32; caps.max_detections as usize];
    let mut out = vec![Detection::default(); caps.max_detections as usize];
    let mut stats = FrameStats::default();
    let mut ms = Vec::with_capacity(runs);
    for _ in 0..runs.max(1) {
        let t = Instant::now();
        let buf = DecodeBuffers { keys: &mut keys, boxes: &mut boxes, keep: &mut keep };
        decode(cfg, &cls, &reg, buf, &mut out, &mut stats);
        ms.push(t.elapsed().as_secs_f64() * 1e3);
    }
    DecodeWorst {
        candidates: stats.boxes_above_threshold,
        before_nms: stats.boxes_before_nms,
        kept: stats.boxes_after_nms,
        ms,
    }
}
