//! The frames that fill a model's capacities (`kpbev bench --worst-case`), for a latency
//! bound an integrator can budget with instead of a median.
//!
//! Every sensor, every sweep of its ring, every point of a sweep, all inside the time window
//! and the grid, each point in a cell of its own (so every point is an anchor at scale 0 and
//! as many cells as possible are occupied at every scale). Two layouts, because the stages'
//! worst cases pull apart: *spread* puts the points evenly over the whole grid (every tile of
//! every conv active: the sparse CNN computes everything), *packed* puts them one a cell in a
//! square block (every radius search finds the most neighbours: full KPConv lists). Decoding's
//! worst case, `pre_nms_top_k` candidates of which `max_detections` survive NMS, needs head
//! maps no trained model gives: [`decode_worst`] times the core's decoder on crafted maps (every
//! score above the threshold, tiny boxes that never overlap).

use std::time::Instant;

use kpbev_core::internal::post::decode::{decode, DecodeBuffers};
use kpbev_core::{Capacities, Config, Detection, FrameStats, Pose};

use crate::nuscenes::rig::{RigFrame, RigSweep};

/// How the points of a worst-case frame lie.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Layout {
    /// Evenly over the whole grid, one a cell (every cell once there are at least as many points).
    Spread,
    /// One a cell in a square block at the grid's centre.
    Packed,
}

impl Layout {
    /// Both, in report order.
    pub const ALL: [Layout; 2] = [Layout::Spread, Layout::Packed];

    /// What the report calls it.
    pub fn describe(self) -> &'static str {
        match self {
            Layout::Spread => "spread: one point a cell, evenly over the grid (every conv tile active)",
            Layout::Packed => "packed: one point a cell in a square block (full neighbour lists)",
        }
    }
}

/// The frame of `layout` that fills `caps` for `cfg`: `max_sensors × sweeps_per_sensor`
/// sweeps of `max_points_per_sweep` points, each sensor at the ego origin, its sweeps spaced
/// inside `max_age_us` before the frame's time.
pub fn frame(cfg: &Config, caps: &Capacities, layout: Layout) -> RigFrame {
    let (s, r, p) = (caps.max_sensors as usize, caps.sweeps_per_sensor as usize, caps.max_points_per_sweep as usize);
    let n = s * r * p;
    let g = &cfg.grid;
    let (w, h) = (g.width(0), g.height(0));
    let cells = w * h;
    // The cell of point i, as (column, row).
    let cell_of = |i: usize| -> (usize, usize) {
        match layout {
            _ if n >= cells => (i % cells % w, i % cells / w),
            Layout::Spread => {
                let c = (i as u128 * cells as u128 / n as u128) as usize;
                (c % w, c / w)
            }
            Layout::Packed => {
                let side = ((n as f64).sqrt().ceil() as usize).clamp(1, w);
                let rows = n.div_ceil(side);
                let (x0, y0) = ((w - side) / 2, h.saturating_sub(rows) / 2);
                (x0 + i % side, (y0 + i / side).min(h - 1))
            }
        }
    };
    let t_frame = 1_000_000u64;
    let step = cfg.max_age_us / r.max(1) as u64;
    let id = Pose::IDENTITY;
    let mut sweeps = Vec::with_capacity(s * r);
    // Oldest sweeps first, so every sensor's timestamps increase.
    for k in 0..r {
        for sensor in 0..s {
            let first = (k * s + sensor) * p;
            let points = (first..first + p)
                .map(|i| {
                    let (cx, cy) = cell_of(i);
                    // Inside the cell, off its centre by a deterministic quarter cell at most.
                    let jx = ((i * 7919) % 101) as f32 / 100.0 - 0.5;
                    let jy = ((i * 104729) % 103) as f32 / 102.0 - 0.5;
                    let x = g.x_min + (cx as f32 + 0.5 + 0.5 * jx) * g.cell;
                    let y = g.y_min + (cy as f32 + 0.5 + 0.5 * jy) * g.cell;
                    [x, y, (i % 21) as f32 - 10.0, (i % 13) as f32]
                })
                .collect();
            sweeps.push(RigSweep {
                sensor: sensor as u32,
                timestamp_us: t_frame - (r - 1 - k) as u64 * step,
                translation: id.translation,
                rotation: id.rotation,
                points,
            });
        }
    }
    RigFrame { timestamp_us: t_frame, sweeps }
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
