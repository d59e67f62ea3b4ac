//! The nuScenes side of `kpbev detect` and `kpbev eval`: a model over every keyframe of a
//! dataset (streaming each radar's new sweeps, resetting at scene starts, detecting at the
//! LIDAR_TOP keyframe), and the dataset's ground truth in the results layout.

use std::path::Path;

use kpbev_core::{arena_bytes, Capacities, Clock, Detection, Detector, StageTimes};

use crate::eval::{DetectionBox, Submission};
use crate::nuscenes::{Filters, NuScenes, Pushed, SweepOptions};
use crate::results::to_box;

/// Capacities for nuScenes: 5 radars × 5 sweeps, up to 125 points a sweep as in the files
/// (more with the filters disabled: 200).
pub fn capacities(filters: Filters) -> Capacities {
    let points = if filters == Filters::Default { 125 } else { 200 };
    Capacities { max_sensors: 5, sweeps_per_sensor: 5, max_points_per_sweep: points, max_detections: 500 }
}

/// Runs `model` over every keyframe of the dataset; the boxes in the world frame.
pub fn detect(model: &[u8], nusc: &NuScenes, filters: Filters) -> Result<Submission, String> {
    detect_timed(model, nusc, filters).map(|(s, _, _)| s)
}

/// [`detect`], with the stage times of every keyframe and the arena size.
pub fn detect_timed(
    model: &[u8],
    nusc: &NuScenes,
    filters: Filters,
) -> Result<(Submission, Vec<StageTimes>, usize), String> {
    struct Mono(std::time::Instant);
    impl Clock for Mono {
        fn now_ns(&self) -> u64 {
            self.0.elapsed().as_nanos() as u64
        }
    }
    let clock = Mono(std::time::Instant::now());
    let caps = capacities(filters);
    let need = arena_bytes(model, &caps).map_err(|e| e.to_string())?;
    let mut arena = crate::arena::zeroed(need)?;
    let mut det = Detector::new(model, &caps, &mut arena).map_err(|e| e.to_string())?;
    det.set_clock(&clock);
    let mut times = Vec::new();
    let mut out = vec![Detection::default(); caps.max_detections as usize];
    let opts = SweepOptions { filters, ..SweepOptions::default() };
    let mut pushed = Pushed::default();
    let mut sub = Submission::default();
    for token in nusc.sample_tokens() {
        let kf = nusc.keyframe(&token, &opts)?;
        let (new_scene, sweeps) = pushed.take(&kf);
        if new_scene {
            det.reset().map_err(|e| e.to_string())?;
        }
        for s in sweeps {
            let mut pts = s.radar_points();
            pts.truncate(caps.max_points_per_sweep as usize);
            det.push_sweep(s.sensor, s.timestamp_us, &s.sensor_to_ego, &s.ego_to_world, &pts)
                .map_err(|e| format!("sample {token}, {}: {e}", s.channel))?;
        }
        let n = det.detect(kf.timestamp_us, &kf.ego_to_world, &mut out).map_err(|e| format!("sample {token}: {e}"))?;
        times.push(*det.stage_times());
        let boxes = out[..n]
            .iter()
            .map(|d| to_box(&token, d, det.class_name(d.class_id).unwrap_or("car"), &kf.ego_to_world))
            .collect();
        sub.add_boxes(&token, boxes);
    }
    Ok((sub, times, need))
}

/// The ground truth of the samples `tokens` in the results layout, with `ego_translation`,
/// `num_pts` (lidar + radar) and `num_radar_pts` for the devkit's filters.
pub fn ground_truth(nusc: &NuScenes, tokens: &[String]) -> Result<Submission, String> {
    let mut gt = Submission::default();
    for token in tokens {
        let (_, pose) = nusc.reference(token)?;
        let boxes = nusc
            .boxes(token, &pose)?
            .into_iter()
            .filter_map(|b| {
                let name = b.detection_name?;
                let mut d = DetectionBox::new(token, b.translation, name, -1.0);
                d.size = b.size;
                d.rotation = b.rotation;
                d.ego_translation = Some(b.ego_translation);
                d.num_pts = Some(b.num_lidar_pts + b.num_radar_pts);
                d.num_lidar_pts = Some(b.num_lidar_pts);
                d.num_radar_pts = Some(b.num_radar_pts);
                Some(d)
            })
            .collect();
        gt.add_boxes(token, boxes);
    }
    Ok(gt)
}

/// Opens a dataset, naming it in errors.
pub fn open(dataroot: &Path, version: &str) -> Result<NuScenes, String> {
    NuScenes::open(dataroot, version).map_err(|e| format!("{} ({version}): {e}", dataroot.display()))
}
