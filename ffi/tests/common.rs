//! Shared helpers: test models, real Astyx frames, a detector in a heap arena behind the C API.

use std::ffi::CStr;
use std::os::raw::c_char;
use std::ptr;
use std::sync::OnceLock;

use kpbev::astyx;
use kpbev::model_file::{new_random_model, preset_config, Dtype};
use kpbev_core::{Config, GridKind, Preset, RadarPoint, Size};
use kpbev_ffi::*;

/// The compact backbone on a reduced Astyx grid (x 0..48 m, y −24..24 m): fast in tests.
pub fn reduced_config(p: Preset) -> Config {
    let mut cfg = preset_config(p, GridKind::Astyx, Size::Compact);
    cfg.grid.x_max = 48.0;
    cfg.grid.y_min = -24.0;
    cfg.grid.y_max = 24.0;
    cfg
}

/// The reduced compact model of `kpbev-ms` (f32, seed 1) and of `kppillarsbev-ms` (f16,
/// seed 2: preprocessing and half storage), built once.
pub fn models() -> &'static [(Preset, Vec<u8>)] {
    static M: OnceLock<Vec<(Preset, Vec<u8>)>> = OnceLock::new();
    M.get_or_init(|| {
        vec![
            (Preset::KpbevMs, new_random_model(&reduced_config(Preset::KpbevMs), 1, Dtype::F32).unwrap()),
            (Preset::KpPillarsBevMs, new_random_model(&reduced_config(Preset::KpPillarsBevMs), 2, Dtype::F16).unwrap()),
        ]
    })
}

/// The rule for data from `../shared` (the integration tests' helper): absent data skips a
/// test, saying why, or fails it under CI.
#[allow(dead_code)]
#[path = "../../tests/datasets.rs"]
mod datasets;

/// Frames `ids` of Astyx; None when the dataset is absent (a failure under CI: see
/// `tests/datasets.rs`).
pub fn astyx_frames(ids: std::ops::Range<u32>) -> Option<Vec<Vec<RadarPoint>>> {
    let root = datasets::astyx_root()?;
    Some(ids.map(|i| astyx::read_points(&root, i).expect("astyx frame")).collect())
}

/// A few synthetic points inside every grid of the tests.
pub fn synthetic_points() -> Vec<kpbev_radar_point> {
    (0..200)
        .map(|i| {
            let f = i as f32;
            kpbev_radar_point { x: 5.0 + (f * 0.37) % 30.0, y: -10.0 + (f * 0.71) % 20.0, v_r: 0.1 * f, rcs: 40.0 }
        })
        .collect()
}

pub fn c_points(pts: &[RadarPoint]) -> Vec<kpbev_radar_point> {
    pts.iter().map(|p| kpbev_radar_point { x: p.x, y: p.y, v_r: p.v_r, rcs: p.rcs }).collect()
}

pub const CAPS: kpbev_capacities =
    kpbev_capacities { max_sensors: 2, sweeps_per_sensor: 2, max_points_per_sweep: 4000, max_detections: 100 };

pub const IDENTITY: kpbev_pose = kpbev_pose { translation: [0.0; 3], rotation: [1.0, 0.0, 0.0, 0.0] };

/// A yaw-only pose.
pub fn pose(x: f64, y: f64, yaw: f64) -> kpbev_pose {
    kpbev_pose { translation: [x, y, 0.0], rotation: [(yaw / 2.0).cos(), 0.0, 0.0, (yaw / 2.0).sin()] }
}

/// `kpbev_arena_size` of a model.
pub fn arena_size(model: &[u8], caps: &kpbev_capacities) -> usize {
    let mut n = 0usize;
    assert_eq!(kpbev_arena_size(model.as_ptr(), model.len(), caps, &mut n), kpbev_status::KPBEV_OK);
    n
}

/// A detector behind the C API in a heap arena of `len` bytes starting `offset` bytes into
/// its allocation (the arena's address is otherwise whatever the allocator gives).
pub struct CDet {
    pub arena: Vec<u8>,
    pub det: *mut kpbev_detector,
}

impl CDet {
    pub fn try_new(model: &[u8], caps: &kpbev_capacities, offset: usize, len: usize) -> (kpbev_status, CDet) {
        let mut arena = vec![0xA5u8; offset + len];
        let mut det = ptr::null_mut();
        let s = kpbev_init(
            model.as_ptr(),
            model.len(),
            caps,
            unsafe { arena.as_mut_ptr().add(offset) }.cast(),
            len,
            &mut det,
        );
        (s, CDet { arena, det })
    }

    pub fn new(model: &[u8], caps: &kpbev_capacities) -> CDet {
        let (s, d) = CDet::try_new(model, caps, 0, arena_size(model, caps));
        assert_eq!(s, kpbev_status::KPBEV_OK);
        assert!(!d.det.is_null());
        d
    }

    pub fn push(
        &mut self,
        sensor: u32,
        t: u64,
        mount: &kpbev_pose,
        ego: &kpbev_pose,
        pts: &[kpbev_radar_point],
    ) -> kpbev_status {
        kpbev_push_sweep(self.det, sensor, t, mount, ego, pts.as_ptr(), pts.len())
    }

    /// Runs `kpbev_detect` with an output array of `cap` boxes; returns status and boxes.
    pub fn detect(&mut self, t: u64, ego: &kpbev_pose, cap: usize) -> (kpbev_status, Vec<kpbev_detection>) {
        let mut out = vec![kpbev_detection::default(); cap];
        let mut n = usize::MAX;
        let s = kpbev_detect(self.det, t, ego, out.as_mut_ptr(), out.len(), &mut n);
        out.truncate(n);
        (s, out)
    }
}

/// The text of a status.
pub fn text(code: u32) -> &'static str {
    unsafe { CStr::from_ptr(kpbev_status_str(code)) }.to_str().unwrap()
}

/// A fixed C string buffer as text.
pub fn fixed_str(b: &[c_char]) -> &str {
    let bytes: &[u8] = unsafe { std::slice::from_raw_parts(b.as_ptr().cast(), b.len()) };
    CStr::from_bytes_until_nul(bytes).unwrap().to_str().unwrap()
}
