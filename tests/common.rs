//! Shared helpers: test models, real Astyx frames, running frames through a detector, and
//! the data from `../shared` (`datasets.rs`: absent data skips a test, or fails it under CI).

use std::sync::OnceLock;

use kpbev::astyx;
use kpbev::model_file::{new_random_model, preset_config, Dtype};
use kpbev_core::internal::grid::hash::slots_for;
use kpbev_core::internal::grid::neighbors::IndexBuffers;
use kpbev_core::internal::point::scratch::Scratch;
use kpbev_core::{arena_bytes, Capacities, Config, Detection, Detector, GridKind, Pose, Preset, RadarPoint, Size};

#[path = "datasets.rs"]
mod datasets;
pub use datasets::{astyx_root, dataset, require};

/// The compact backbone on a reduced Astyx grid (x 0..48 m, y −24..24 m, 96 × 96 cells):
/// what loops over all presets use.
pub fn reduced_config(p: Preset) -> Config {
    let mut cfg = preset_config(p, GridKind::Astyx, Size::Compact);
    cfg.grid.x_max = 48.0;
    cfg.grid.y_min = -24.0;
    cfg.grid.y_max = 24.0;
    cfg
}

/// A random-weight model file of `cfg`.
pub fn model(cfg: &Config, seed: u64, dtype: Dtype) -> Vec<u8> {
    new_random_model(cfg, seed, dtype).expect("model")
}

/// The reduced compact model of every preset (f32, seed 1), built once.
pub fn reduced_models() -> &'static [(Preset, Vec<u8>)] {
    static M: OnceLock<Vec<(Preset, Vec<u8>)>> = OnceLock::new();
    M.get_or_init(|| Preset::ALL.iter().map(|&p| (p, model(&reduced_config(p), 1, Dtype::F32))).collect())
}

/// Frames `ids` of Astyx, read once per call; None when the dataset is absent (see [`astyx_root`]).
pub fn astyx_frames(ids: std::ops::Range<u32>) -> Option<Vec<Vec<RadarPoint>>> {
    let root = astyx_root()?;
    Some(ids.map(|i| astyx::read_points(&root, i).expect("astyx frame")).collect())
}

/// Capacities for Astyx frames pushed as `sensors` sensors.
pub fn caps(sensors: u32) -> Capacities {
    Capacities { max_sensors: sensors, sweeps_per_sensor: 2, max_points_per_sweep: 10_000, max_detections: 500 }
}

/// A yaw-only pose.
pub fn pose(x: f64, y: f64, yaw: f64) -> Pose {
    Pose { translation: [x, y, 0.0], rotation: [(yaw / 2.0).cos(), 0.0, 0.0, (yaw / 2.0).sin()] }
}

/// The mounting of test sensor `s` of a multi-sensor rig (sensor 0 at the origin).
pub fn mount(s: u32) -> Pose {
    pose(0.3 * s as f64, -0.2 * s as f64, 0.02 * s as f64)
}

/// Feeds one frame: every sensor sees the same Astyx points at its mounting, at time `t`.
pub fn push_frame(det: &mut Detector<'_>, sensors: u32, t: u64, ego: &Pose, pts: &[RadarPoint]) {
    for s in 0..sensors {
        det.push_sweep(s, t, &mount(s), ego, pts).expect("push_sweep");
    }
}

/// A detector for `model` in a fresh arena (leaked for the test's lifetime).
pub fn detector(model: &[u8], caps: &Capacities) -> Detector<'static> {
    let n = arena_bytes(model, caps).expect("arena_bytes");
    let arena: &'static mut [u8] = Box::leak(vec![0u8; n].into_boxed_slice());
    Detector::new(model, caps, arena).expect("Detector::new")
}

/// Output buffer for `caps`.
pub fn out_buf(caps: &Capacities) -> Vec<Detection> {
    vec![Detection::default(); caps.max_detections as usize]
}

/// Bit patterns of detections, for exact comparison.
pub use kpbev::fuzz_input::bits;

/// Owned buffers behind the point loops' `Scratch` (the detector carves them from its arena).
pub struct ScratchBufs {
    input: Vec<f32>,
    out: Vec<f32>,
    cand: Vec<u64>,
    nb: Vec<u32>,
    acc: Vec<f32>,
    kp_out: Vec<f32>,
}

/// The radius index's six buffers for `n` points, owned (the arena's sizes:
/// `core/src/arena.rs`, `carve_points`).
pub struct IndexBufs {
    keys: Vec<u64>,
    vals: Vec<u32>,
    start: Vec<u32>,
    fill: Vec<u32>,
    bucket: Vec<u32>,
    order: Vec<u32>,
}

impl IndexBufs {
    /// The arena's cell table (`slots_for(n)` slots).
    pub fn new(n: usize) -> Self {
        Self::with_slots(slots_for(n), n)
    }

    /// A cell table of `slots` slots (fewer than `slots_for(n)`: the full-table tests).
    pub fn with_slots(slots: usize, n: usize) -> Self {
        IndexBufs {
            keys: vec![0; slots],
            vals: vec![0; slots],
            start: vec![0; n + 1],
            fill: vec![0; n],
            bucket: vec![0; n],
            order: vec![0; n],
        }
    }

    pub fn buffers(&mut self) -> IndexBuffers<'_> {
        IndexBuffers {
            keys: &mut self.keys,
            vals: &mut self.vals,
            start: &mut self.start,
            fill: &mut self.fill,
            bucket: &mut self.bucket,
            order: &mut self.order,
        }
    }
}

impl ScratchBufs {
    /// `input` floats of a renderer's input row, `out` of its output (and of the KPConv's),
    /// `points` neighbour candidates, `max_neighbors` neighbours, `acc` accumulator floats.
    pub fn new(input: usize, out: usize, points: usize, max_neighbors: usize, acc: usize) -> Self {
        ScratchBufs {
            input: vec![0.0; input],
            out: vec![0.0; out],
            cand: vec![0; points],
            nb: vec![0; max_neighbors],
            acc: vec![0.0; acc],
            kp_out: vec![0.0; out],
        }
    }

    pub fn scratch(&mut self) -> Scratch<'_, f32> {
        Scratch {
            input: &mut self.input,
            out: &mut self.out,
            cand: &mut self.cand,
            nb: &mut self.nb,
            acc: &mut self.acc,
            kp_out: &mut self.kp_out,
        }
    }
}
