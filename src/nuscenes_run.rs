//! The nuScenes side of `kpbev detect` and `kpbev eval`: a model over every keyframe of a
//! dataset (streaming each radar's new sweeps, resetting at scene starts, detecting at the
//! LIDAR_TOP keyframe), the dataset's ground truth in the results layout, and the devkit's
//! `DetectionEval` over an evaluation set (its token check, `add_center_dist` and the
//! bicycle racks of `filter_eval_boxes`).

use std::path::Path;

use kpbev_core::{arena_bytes, Capacities, Clock, Detection, Detector, StageTimes};

use crate::eval::{BikeRacks, DetectionBox, EvalConfig, RackBox, Report, Submission};
use crate::nuscenes::{mini_split, Filters, NuScenes, Pushed, SweepOptions};
use crate::results::{class_name, to_box};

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
            .map(|d| Ok(to_box(&token, d, class_name(det.config(), d.class_id)?, &kf.ego_to_world)))
            .collect::<Result<_, String>>()?;
        sub.add_boxes(&token, boxes);
    }
    Ok((sub, times, need))
}

/// The ground truth of the samples `tokens` in the results layout, as the devkit's `load_gt`
/// makes it: velocity (`box_velocity`'s x, y; NaN where it has none) and attribute name, with
/// `ego_translation`, `num_pts` (lidar + radar) and `num_radar_pts` for the devkit's filters.
pub fn ground_truth(nusc: &NuScenes, tokens: &[String]) -> Result<Submission, String> {
    ground_truth_and_racks(nusc, tokens).map(|(gt, _)| gt)
}

/// [`ground_truth`] and the samples' bicycle racks (`static_object.bicycle_rack` annotations,
/// world frame, for the devkit's third filter step), from one pass over the annotations.
pub fn ground_truth_and_racks(nusc: &NuScenes, tokens: &[String]) -> Result<(Submission, BikeRacks), String> {
    let mut gt = Submission::default();
    let mut racks = BikeRacks::new();
    for token in tokens {
        let (_, pose) = nusc.reference(token)?;
        let mut boxes = Vec::new();
        for b in nusc.boxes(token, &pose)? {
            if b.category == "static_object.bicycle_rack" {
                let rack = RackBox { translation: b.translation, size: b.size, rotation: b.rotation };
                racks.entry(token.clone()).or_default().push(rack);
            }
            let Some(name) = b.detection_name else { continue };
            let mut d = DetectionBox::new(token, b.translation, name, -1.0);
            d.size = b.size;
            d.rotation = b.rotation;
            let v = nusc.box_velocity(&b.token)?;
            d.velocity = [v[0], v[1]];
            d.attribute_name = nusc.attribute_name(nusc.annotation(&b.token)?).to_string();
            d.ego_translation = Some(b.ego_translation);
            d.num_pts = Some(b.num_lidar_pts + b.num_radar_pts);
            d.num_lidar_pts = Some(b.num_lidar_pts);
            d.num_radar_pts = Some(b.num_radar_pts);
            boxes.push(d);
        }
        gt.add_boxes(token, boxes);
    }
    Ok((gt, racks))
}

/// The devkit's `add_center_dist` on predictions: every box's `ego_translation` becomes its
/// centre minus the ego position of its sample's LIDAR_TOP keyframe (what a file holds is
/// replaced, as the devkit replaces it).
pub fn add_center_dist(nusc: &NuScenes, pred: &mut Submission) -> Result<(), String> {
    for (token, boxes) in &mut pred.results {
        let (_, pose) = nusc.reference(token)?;
        let e = pose.translation;
        for b in boxes {
            let t = b.translation;
            b.ego_translation = Some([t[0] - e[0], t[1] - e[1], t[2] - e[2]]);
        }
    }
    Ok(())
}

/// The sample tokens of an evaluation set: every sample of the dataset (`None`), or those of
/// the scenes of a v1.0-mini split (`mini_train`, `mini_val`: the devkit's
/// `create_splits_scenes`, which the devkit allows only on a `*mini` version). The full
/// dataset's splits (train, val, test: 850 scene names) are not tabled here, so a v1.0-trainval
/// evaluation takes every sample of the version's tables. A set without samples is an error.
pub fn eval_set_tokens(nusc: &NuScenes, eval_set: Option<&str>) -> Result<Vec<String>, String> {
    let Some(set) = eval_set else { return Ok(nusc.sample_tokens()) };
    if !matches!(set, "mini_train" | "mini_val") {
        return Err(format!("eval set {set:?}: the known sets are mini_train and mini_val"));
    }
    if !nusc.version.ends_with("mini") {
        return Err(format!("eval set {set}: only on a v1.0-mini dataset (this is {})", nusc.version));
    }
    let mut out = Vec::new();
    for token in nusc.sample_tokens() {
        if mini_split(nusc.scene_name(&token)?) == Some(set) {
            out.push(token);
        }
    }
    if out.is_empty() {
        return Err(format!("eval set {set}: none of its scenes is in the dataset"));
    }
    Ok(out)
}

/// The devkit's `DetectionEval` of `pred` on the samples of `eval_set` (see
/// [`eval_set_tokens`]): the predictions must name exactly those samples (the devkit asserts
/// it: a sample left out would take its ground truth with it), their `ego_translation` is
/// recomputed ([`add_center_dist`]), and with the filters on, the bicycle racks of the samples
/// drop the bicycles and motorcycles inside them. `no_filter`: no range, empty-box or rack
/// filter.
pub fn evaluate(nusc: &NuScenes, pred: &Submission, eval_set: Option<&str>, no_filter: bool) -> Result<Report, String> {
    let tokens = eval_set_tokens(nusc, eval_set)?;
    let want: std::collections::BTreeSet<&str> = tokens.iter().map(String::as_str).collect();
    let have: std::collections::BTreeSet<&str> = pred.results.iter().map(|(t, _)| t.as_str()).collect();
    if want != have {
        let set = eval_set.unwrap_or("every sample of the dataset");
        let missing = want.difference(&have).next();
        let extra = have.difference(&want).next();
        return Err(format!(
            "the predictions name {} samples, the eval set ({set}) has {}: they must be the same, as the \
             devkit requires ({})",
            have.len(),
            want.len(),
            missing
                .map(|m| format!("sample {m} has no entry"))
                .or_else(|| extra.map(|x| format!("sample {x} is not in the set")))
                .unwrap_or_default()
        ));
    }
    let (gt, racks) = ground_truth_and_racks(nusc, &tokens)?;
    let mut pred = pred.clone();
    add_center_dist(nusc, &mut pred)?;
    let mut cfg = EvalConfig::detection_cvpr_2019(no_filter);
    if !no_filter {
        cfg.bike_racks = racks;
    }
    Ok(crate::eval::evaluate_with(&gt, &pred, &cfg))
}

/// Opens a dataset, naming it in errors.
pub fn open(dataroot: &Path, version: &str) -> Result<NuScenes, String> {
    NuScenes::open(dataroot, version).map_err(|e| format!("{} ({version}): {e}", dataroot.display()))
}
