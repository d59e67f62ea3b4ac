//! Benchmark frames of real nuScenes radar files without the dataset's tables (`kpbev bench
//! --nuscenes-files`): the `.pcd` files of a directory in name order (in
//! `../shared/datasets/nuscenes-mini-radar-front`, each log's RADAR_FRONT keyframes in time
//! order), 25 to a frame, as 5 radars × 5 sweeps: file `j` of frame `f` is sweep `j mod 5` (oldest
//! first) of radar `j / 5`, at the nominal nuScenes mountings ([`crate::sim::RADAR_MOUNTS`]),
//! sweeps [`SWEEP_INTERVAL_US`] apart, the ego at rest, the devkit's default filters, at most
//! [`MAX_POINTS`] points a sweep. The point distributions and counts are real; the geometry
//! between the five radars is not (every file was seen by a front radar).

use std::ops::Range;
use std::path::{Path, PathBuf};

use kpbev_core::{Pose, RadarPoint};
use serde::Serialize;

use crate::nuscenes::boxes::from_yaw;
use crate::pcd;
use crate::sim::RADAR_MOUNTS;

/// Sweeps of one radar are this far apart (13 Hz, as nuScenes' radars).
pub const SWEEP_INTERVAL_US: u64 = 75_000;
/// Radars × sweeps: files per frame.
pub const FILES_PER_FRAME: usize = 25;
/// Points kept of a sweep (nuScenes' files hold at most 125).
pub const MAX_POINTS: usize = 125;

/// One sweep as pushed: radar id, time, mounting, points in the radar's frame.
#[derive(Clone, Debug, Serialize)]
pub struct RigSweep {
    pub sensor: u32,
    pub timestamp_us: u64,
    pub translation: [f64; 3],
    /// Quaternion `[w, x, y, z]` of the mounting (sensor → ego).
    pub rotation: [f64; 4],
    /// `[x, y, v_r, rcs]` per point.
    pub points: Vec<[f32; 4]>,
}

impl RigSweep {
    pub fn sensor_to_ego(&self) -> Pose {
        Pose { translation: self.translation, rotation: self.rotation }
    }

    pub fn radar_points(&self) -> Vec<RadarPoint> {
        self.points.iter().map(|p| RadarPoint { x: p[0], y: p[1], v_r: p[2], rcs: p[3] }).collect()
    }
}

/// One frame: its sweeps in push order and the detection time (the newest sweep's).
#[derive(Clone, Debug, Serialize)]
pub struct RigFrame {
    pub timestamp_us: u64,
    pub sweeps: Vec<RigSweep>,
}

/// The `.pcd` files of `dir`, in name order.
pub fn files(dir: &Path) -> Result<Vec<PathBuf>, String> {
    let mut v: Vec<PathBuf> = std::fs::read_dir(dir)
        .map_err(|e| format!("{}: {e}", dir.display()))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|x| x == "pcd"))
        .collect();
    v.sort();
    Ok(v)
}

/// Frames `ids` of the files in `dir`.
pub fn frames(dir: &Path, ids: Range<u32>) -> Result<Vec<RigFrame>, String> {
    let all = files(dir)?;
    let mut out = Vec::new();
    for id in ids {
        let at = id as usize * FILES_PER_FRAME;
        let Some(chunk) = all.get(at..at + FILES_PER_FRAME) else {
            return Err(format!(
                "{}: frame {id} needs files {at}..{}, there are {}",
                dir.display(),
                at + FILES_PER_FRAME,
                all.len()
            ));
        };
        let t_ref = (id as u64 + 1) * 1_000_000;
        let mut sweeps = Vec::with_capacity(FILES_PER_FRAME);
        for (j, path) in chunk.iter().enumerate() {
            let (sensor, k) = (j / 5, (j % 5) as u64);
            let (t, yaw_deg) = RADAR_MOUNTS[sensor];
            let mut points: Vec<[f32; 4]> = pcd::read(path)?
                .iter()
                .filter(|p| p.passes_default_filters())
                .map(|p| {
                    let r = p.radar_point();
                    [r.x, r.y, r.v_r, r.rcs]
                })
                .collect();
            points.truncate(MAX_POINTS);
            sweeps.push(RigSweep {
                sensor: sensor as u32,
                timestamp_us: t_ref - (4 - k) * SWEEP_INTERVAL_US,
                translation: t,
                rotation: from_yaw(yaw_deg.to_radians()),
                points,
            });
        }
        out.push(RigFrame { timestamp_us: t_ref, sweeps });
    }
    Ok(out)
}

/// The default directory (`../shared/datasets/nuscenes-mini-radar-front`), if present.
pub fn default_dir() -> Option<PathBuf> {
    let sub = "nuscenes-mini-radar-front";
    if let Ok(d) = std::env::var("KPBEV_DATASETS") {
        let p = PathBuf::from(d).join(sub);
        return p.is_dir().then_some(p);
    }
    [
        PathBuf::from("../shared/datasets").join(sub),
        PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../shared/datasets").join(sub),
    ]
    .into_iter()
    .find(|p| p.is_dir())
}
