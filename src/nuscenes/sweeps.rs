//! Radar sweeps of one keyframe, walked as the devkit's `from_file_multisweep` walks them: from
//! the radar keyframe `sample_data` back along `prev`, at most `nsweeps`, stopping at the
//! scene's start; each file read with the chosen filters and `remove_close(min_distance)`.

use kpbev_core::{Pose, RadarPoint};

use super::boxes::{rotate, rotation_matrix};
use crate::pcd::PcdPoint;

/// Which points of a file are kept (the devkit's class-level state filters).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Filters {
    /// `RadarPointCloud`'s defaults: invalid_state ∈ {0}, dyn_prop ∈ 0..=6, ambig_state ∈ {3}.
    Default,
    /// `RadarPointCloud.disable_filters()`: invalid_state ∈ 0..=17, dyn_prop ∈ 0..=7,
    /// ambig_state ∈ 0..=4 (values outside those ranges are still dropped, as in the devkit).
    Disabled,
    /// Every point of the file.
    All,
}

impl Filters {
    /// Whether `p` is kept.
    pub fn keeps(self, p: &PcdPoint) -> bool {
        match self {
            Filters::Default => p.passes_default_filters(),
            Filters::Disabled => {
                (0..=17).contains(&p.invalid_state) && (0..=7).contains(&p.dyn_prop) && (0..=4).contains(&p.ambig_state)
            }
            Filters::All => true,
        }
    }
}

/// How sweeps are gathered.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SweepOptions {
    /// Sweeps per radar, the keyframe's included (devkit `nsweeps`; SPEC 1: 5).
    pub nsweeps: usize,
    pub filters: Filters,
    /// `remove_close` radius in the sensor frame (devkit `min_distance`: 1 m); 0 disables it.
    pub min_distance: f64,
}

impl Default for SweepOptions {
    fn default() -> Self {
        SweepOptions { nsweeps: 5, filters: Filters::Default, min_distance: 1.0 }
    }
}

/// The devkit's `remove_close`: drops points with |x| < r **and** |y| < r.
pub fn remove_close(points: &mut Vec<PcdPoint>, radius: f64) {
    points.retain(|p| !((p.x as f64).abs() < radius && (p.y as f64).abs() < radius));
}

/// One radar sweep, ready for `push_sweep`.
#[derive(Clone, Debug, PartialEq)]
pub struct Sweep {
    /// Sensor index: position of the channel in [`super::RADAR_CHANNELS`].
    pub sensor: u32,
    pub channel: &'static str,
    /// The `sample_data` token.
    pub token: String,
    pub timestamp_us: u64,
    pub is_key_frame: bool,
    /// From the sweep's `calibrated_sensor`.
    pub sensor_to_ego: Pose,
    /// From the sweep's own `ego_pose`.
    pub ego_to_world: Pose,
    /// Points in the sensor frame, after the filters and `remove_close`.
    pub points: Vec<PcdPoint>,
}

/// `[R | t]` of a pose, rotation normalised (the devkit's `transform_matrix`).
fn matrix(p: &Pose) -> ([[f64; 3]; 3], [f64; 3]) {
    (rotation_matrix(p.rotation), p.translation)
}

impl Sweep {
    /// The points as the detector takes them (x, y, v_r from vx_comp / vy_comp, rcs).
    pub fn radar_points(&self) -> Vec<RadarPoint> {
        self.points.iter().map(PcdPoint::radar_point).collect()
    }

    /// The devkit's lag `1e-6 · (t_ref − t_sweep)` in seconds (negative for sweeps after t_ref).
    pub fn time_lag(&self, t_ref_us: u64) -> f64 {
        1e-6 * t_ref_us as f64 - 1e-6 * self.timestamp_us as f64
    }

    /// The points' `(x, y, z)` moved sensor → ego(sweep) → world → ego(ref), as the devkit's
    /// `from_file_multisweep` moves them (with the reference = the ego frame, no `ref_from_car`).
    pub fn points_in_ref(&self, ego_to_world_ref: &Pose) -> Vec<[f64; 3]> {
        let (rs, ts) = matrix(&self.sensor_to_ego);
        let (re, te) = matrix(&self.ego_to_world);
        let (rr, tr) = matrix(ego_to_world_ref);
        let rrt = [[rr[0][0], rr[1][0], rr[2][0]], [rr[0][1], rr[1][1], rr[2][1]], [rr[0][2], rr[1][2], rr[2][2]]];
        self.points
            .iter()
            .map(|p| {
                let s = [p.x as f64, p.y as f64, p.z as f64];
                let e = add(rotate(&rs, s), ts);
                let w = add(rotate(&re, e), te);
                rotate(&rrt, [w[0] - tr[0], w[1] - tr[1], w[2] - tr[2]])
            })
            .collect()
    }
}

fn add(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[0] + b[0], a[1] + b[1], a[2] + b[2]]
}
