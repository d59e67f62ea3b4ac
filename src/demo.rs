//! `kpbev demo`: the main job in one command. Runs a model over the 80 Astyx validation frames
//! (000320–000399) and prints a summary (frames, boxes, car AP, latency per stage); writes a
//! BEV picture of the first frame, the PR curves of the evaluation and a contact sheet of six
//! frames. Uses the shipped model `models/astyx-kpbev-ms.safetensors` when present; otherwise
//! a random-weight model, and says so loudly.

use std::path::{Path, PathBuf};
use std::time::Instant;

use kpbev_core::{arena_bytes, Clock, Detection, Detector, GridKind, Pose, Preset, Size, StageTimes};

use crate::astyx;
use crate::canvas::encode_png;
use crate::eval::{evaluate_with, EvalConfig, Report, Submission};
use crate::model_file::{new_random_model, preset_config, Dtype};
use crate::progress::Progress;
use crate::render::{contact_sheet, render, DrawBox, Scene};
use crate::results::{astyx_ground_truth, astyx_token, to_box};

/// Astyx validation frames (the split of `models/README.md`).
pub const VAL_FRAMES: std::ops::Range<u32> = 320..400;

/// The score threshold of the demo's pictures (the README's picture uses the same).
pub const MIN_SCORE: f32 = 0.2;

/// Thumbnails on the contact sheet: rows × columns.
pub const SHEET: (usize, usize) = (2, 3);

/// A monotonic clock for the core's stage timings.
pub struct Mono(pub Instant);
impl Clock for Mono {
    fn now_ns(&self) -> u64 {
        self.0.elapsed().as_nanos() as u64
    }
}

/// The demo's summary.
#[derive(Debug)]
pub struct Summary {
    pub model: String,
    pub random_weights: bool,
    pub frames: usize,
    pub boxes: usize,
    pub p50_ms: f64,
    pub p99_ms: f64,
    pub max_ms: f64,
    pub stage_p50_ms: Vec<(&'static str, f64)>,
    pub arena_bytes: usize,
    pub detections: Vec<(u32, Vec<Detection>)>,
    /// Car AP at 0.5 / 1 / 2 / 4 m and mAP on these frames (Astyx labels, within the grid).
    pub car_ap: [f64; 5],
    /// The pictures written: the BEV picture of the first frame, the PR curves, the contact
    /// sheet (each when written).
    pub png: Option<PathBuf>,
    pub pr_png: Option<PathBuf>,
    pub sheet_png: Option<PathBuf>,
}

/// The `p` quantile of `v` by nearest rank: the value of rank ⌈p · n⌉ (at least 1) of the
/// sorted values, computed as `examples/c`'s `example_percentile` computes it, so the Rust and
/// C benchmarks report the same statistic (p99 of 80 frames is their maximum). Sorts `v`; 0
/// for an empty `v`.
pub fn percentile(v: &mut [f64], p: f64) -> f64 {
    v.sort_by(|a, b| a.total_cmp(b));
    let rank = ((p * v.len() as f64 + 0.999_999) as usize).clamp(1, v.len().max(1));
    v.get(rank - 1).copied().unwrap_or(0.0)
}

/// Loads the shipped model, or makes a random one (returned flag = random).
pub fn demo_model(models_dir: &Path) -> Result<(String, Vec<u8>, bool), String> {
    let shipped = models_dir.join("astyx-kpbev-ms.safetensors");
    if shipped.is_file() {
        let bytes = std::fs::read(&shipped).map_err(|e| format!("{}: {e}", shipped.display()))?;
        return Ok((shipped.display().to_string(), bytes, false));
    }
    let cfg = preset_config(Preset::KpbevMs, GridKind::Astyx, Size::Compact);
    let bytes = new_random_model(&cfg, 1, Dtype::F32).map_err(|e| e.to_string())?;
    Ok(("kpbev-ms (compact) with RANDOM weights".into(), bytes, true))
}

/// Runs the demo over `frames` of the Astyx dataset at `root`; writes its pictures into
/// `out_dir` when given. `progress` counts the frames.
pub fn run(
    root: &Path,
    models_dir: &Path,
    frames: std::ops::Range<u32>,
    out_dir: Option<&Path>,
    progress: &Progress,
) -> Result<Summary, String> {
    let (name, model, random) = demo_model(models_dir)?;
    let caps = astyx::CAPACITIES;
    let need = arena_bytes(&model, &caps).map_err(|e| format!("{name}: {e}"))?;
    let mut arena = crate::arena::zeroed(need)?;
    let clock = Mono(Instant::now());
    let mut det = Detector::new(&model, &caps, &mut arena).map_err(|e| format!("{name}: {e}"))?;
    det.set_clock(&clock);
    let mut out = vec![Detection::default(); caps.max_detections as usize];
    let mut stages: Vec<StageTimes> = Vec::new();
    let mut detections = Vec::new();
    let mut boxes = 0;
    for id in frames {
        let pts = astyx::read_points(root, id).map_err(|e| e.to_string())?;
        det.reset().map_err(|e| e.to_string())?;
        det.push_sweep(0, 0, &Pose::IDENTITY, &Pose::IDENTITY, &pts).map_err(|e| format!("frame {id:06}: {e}"))?;
        let n = det.detect(0, &Pose::IDENTITY, &mut out).map_err(|e| format!("frame {id:06}: {e}"))?;
        boxes += n;
        stages.push(*det.stage_times());
        detections.push((id, out[..n].to_vec()));
        progress.inc();
    }
    progress.finish();
    let grid = det.config().grid;
    let extent = [grid.x_min, grid.x_max, grid.y_min, grid.y_max];
    let ids: Vec<u32> = detections.iter().map(|(id, _)| *id).collect();
    let report = car_report(root, &ids, &detections, extent)?;
    let car_ap = car_ap(&report);
    let mut s = summarise(name.clone(), random, boxes, &stages, need, Vec::new(), car_ap, None);
    if let (Some(dir), false) = (out_dir, detections.is_empty()) {
        std::fs::create_dir_all(dir).map_err(|e| format!("{}: {e}", dir.display()))?;
        let model_label = model_label(&name, random);
        // One frame in full.
        let (id, dets) = &detections[0];
        let f = frame_draw(root, *id, dets)?;
        let scene = f.scene(grid, &model_label, 8.0);
        let path = dir.join(format!("bev-{id:06}.png"));
        write(&path, &encode_png(&render(&scene)?)?)?;
        s.png = Some(path);
        // The PR curves of the evaluation.
        let path = dir.join("pr-curves.png");
        crate::eval::plot::write_png(&report, &path)?;
        s.pr_png = Some(path);
        // A contact sheet of frames spread over the run.
        let n = SHEET.0 * SHEET.1;
        let picks: Vec<usize> = if detections.len() <= n {
            (0..detections.len()).collect()
        } else {
            (0..n).map(|k| k * (detections.len() - 1) / (n - 1)).collect()
        };
        let frames: Vec<FrameDraw> =
            picks.iter().map(|&k| frame_draw(root, detections[k].0, &detections[k].1)).collect::<Result<_, _>>()?;
        let scenes: Vec<Scene> = frames.iter().map(|f| f.scene(grid, &model_label, 3.0)).collect();
        let heading = format!("kpbev demo: astyx frames, {} of {} | model {model_label}", scenes.len(), ids.len());
        let path = dir.join("contact-sheet.png");
        write(&path, &encode_png(&contact_sheet(&scenes, SHEET.1, &heading)?)?)?;
        s.sheet_png = Some(path);
    }
    s.detections = detections;
    Ok(s)
}

fn write(path: &Path, bytes: &[u8]) -> Result<(), String> {
    std::fs::write(path, bytes).map_err(|e| format!("{}: {e}", path.display()))
}

/// The model's file name for titles (or what the random model is).
fn model_label(name: &str, random: bool) -> String {
    if random {
        return "random kpbev-ms (compact)".into();
    }
    Path::new(name).file_name().map_or(name.to_string(), |f| f.to_string_lossy().into_owned())
}

/// One Astyx frame's points, labels and predictions, ready to draw.
struct FrameDraw {
    id: u32,
    points: Vec<kpbev_core::RadarPoint>,
    gt: Vec<DrawBox>,
    preds: Vec<(DrawBox, f32)>,
}

fn frame_draw(root: &Path, id: u32, dets: &[Detection]) -> Result<FrameDraw, String> {
    Ok(FrameDraw {
        id,
        points: astyx::read_points(root, id).map_err(|e| e.to_string())?,
        gt: astyx_draw_boxes(root, id)?,
        preds: dets.iter().map(|d| (DrawBox::from(d), d.score)).collect(),
    })
}

impl FrameDraw {
    fn scene(&self, grid: kpbev_core::internal::model::config::Grid, model: &str, scale: f32) -> Scene<'_> {
        Scene {
            grid,
            points: &self.points,
            ground_truth: &self.gt,
            predictions: &self.preds,
            min_score: MIN_SCORE,
            all_scores: false,
            anchor_scales: 0,
            scale,
            frame: format!("astyx frame {:06}", self.id),
            model: Some(model.to_string()),
            half_fov_deg: Some(astyx::HALF_FOV_DEG),
        }
    }
}

/// Latency percentiles and per-stage medians of a run.
#[allow(clippy::too_many_arguments)]
fn summarise(
    model: String,
    random_weights: bool,
    boxes: usize,
    stages: &[StageTimes],
    arena_bytes: usize,
    detections: Vec<(u32, Vec<Detection>)>,
    car_ap: [f64; 5],
    png: Option<PathBuf>,
) -> Summary {
    let mut totals: Vec<f64> = stages.iter().map(|t| t.total_ns as f64 / 1e6).collect();
    let frames = totals.len();
    let med = |f: &dyn Fn(&StageTimes) -> u64| {
        let mut v: Vec<f64> = stages.iter().map(|t| f(t) as f64 / 1e6).collect();
        percentile(&mut v, 0.5)
    };
    let stage_p50_ms = vec![
        ("aggregation", med(&|t| t.aggregation_ns)),
        ("preprocessing", med(&|t| t.preprocessing_ns)),
        ("rendering", med(&|t| t.rendering_ns.iter().sum())),
        ("backbone+fpn", med(&|t| t.backbone_ns)),
        ("heads", med(&|t| t.heads_ns)),
        ("decode+nms", med(&|t| t.nms_ns)),
    ];
    let p50_ms = percentile(&mut totals, 0.5);
    let p99_ms = percentile(&mut totals, 0.99);
    let max_ms = totals.iter().copied().fold(0.0, f64::max);
    Summary {
        model,
        random_weights,
        frames,
        boxes,
        p50_ms,
        p99_ms,
        max_ms,
        stage_p50_ms,
        arena_bytes,
        detections,
        car_ap,
        png,
        pr_png: None,
        sheet_png: None,
    }
}

/// The demo without the Astyx data: a simulated nuScenes-format sequence (`kpbev sim`, one
/// scene, seed 0) through a nuScenes-grid model, car AP against the simulated ground truth.
/// Writes the PR curves into `out_dir`.
pub fn run_simulated(out_dir: &Path, progress: &Progress) -> Result<Summary, String> {
    let data = out_dir.join("sim");
    crate::sim::simulate(&data, 1, 0)?;
    let nusc = crate::nuscenes_run::open(&data, "v1.0-mini")?;
    let shipped = models_dir().join("nuscenes-kpbev-ms.safetensors");
    let (name, model, random) = if shipped.is_file() {
        (shipped.display().to_string(), std::fs::read(&shipped).map_err(|e| e.to_string())?, false)
    } else {
        let cfg = preset_config(Preset::KpbevMs, GridKind::Nuscenes, Size::Compact);
        (
            "kpbev-ms (compact, nuScenes grid) with RANDOM weights".to_string(),
            new_random_model(&cfg, 1, Dtype::F32).map_err(|e| e.to_string())?,
            true,
        )
    };
    let filters = crate::nuscenes::Filters::Default;
    let (pred, times, need) = crate::nuscenes_run::detect_timed(&model, &nusc, filters)?;
    let r = crate::nuscenes_run::evaluate(&nusc, &pred, None, false)?;
    progress.finish();
    let pr = out_dir.join("pr-curves.png");
    crate::eval::plot::write_png(&r, &pr)?;
    let mut s = summarise(
        format!("{name} on a simulated scene"),
        random,
        pred.num_boxes(),
        &times,
        need,
        Vec::new(),
        car_ap(&r),
        None,
    );
    s.pr_png = Some(pr);
    Ok(s)
}

/// The evaluation of `detections` against the Astyx labels of the same frames (car).
fn car_report(
    root: &Path,
    ids: &[u32],
    detections: &[(u32, Vec<Detection>)],
    extent: [f32; 4],
) -> Result<Report, String> {
    let mut gt = Submission::default();
    let mut pred = Submission::default();
    for (&id, (_, dets)) in ids.iter().zip(detections) {
        let one = astyx_ground_truth(root, [id], extent)?;
        gt.results.extend(one.results);
        let token = astyx_token(id);
        pred.add_boxes(&token, dets.iter().map(|d| to_box(&token, d, "car", &Pose::IDENTITY)).collect());
    }
    Ok(evaluate_with(&gt, &pred, &EvalConfig::within(extent)))
}

/// Car AP at 0.5 / 1 / 2 / 4 m and mAP of a report.
fn car_ap(r: &Report) -> [f64; 5] {
    [r.ap("car", 0.5), r.ap("car", 1.0), r.ap("car", 2.0), r.ap("car", 4.0), r.map("car")]
}

/// The labelled objects of an Astyx frame, as boxes to draw.
pub fn astyx_draw_boxes(root: &Path, id: u32) -> Result<Vec<DrawBox>, String> {
    Ok(astyx::read_objects(root, id)
        .map_err(|e| e.to_string())?
        .iter()
        .map(|o| DrawBox {
            x: o.center[0] as f32,
            y: o.center[1] as f32,
            yaw: o.yaw as f32,
            length: o.size[0] as f32,
            width: o.size[1] as f32,
        })
        .collect())
}

/// Runs `model` on one Astyx frame: its grid and its boxes with scores.
pub fn predict_frame(
    model: &[u8],
    pts: &[kpbev_core::RadarPoint],
) -> Result<(kpbev_core::internal::model::config::Grid, Vec<(DrawBox, f32)>), String> {
    let caps = astyx::CAPACITIES;
    let mut arena = crate::arena::zeroed(arena_bytes(model, &caps).map_err(|e| e.to_string())?)?;
    let mut det = Detector::new(model, &caps, &mut arena).map_err(|e| e.to_string())?;
    det.push_sweep(0, 0, &Pose::IDENTITY, &Pose::IDENTITY, pts).map_err(|e| e.to_string())?;
    let mut out = vec![Detection::default(); 500];
    let n = det.detect(0, &Pose::IDENTITY, &mut out).map_err(|e| e.to_string())?;
    Ok((det.config().grid, out[..n].iter().map(|d| (DrawBox::from(d), d.score)).collect()))
}

/// The summary as the table `kpbev demo` prints.
pub fn format(s: &Summary) -> String {
    let mut t = String::new();
    if s.random_weights {
        t.push_str("!!! NO TRAINED MODEL SHIPPED YET: this demo runs RANDOM weights. The boxes are meaningless;\n");
        t.push_str("!!! it shows the pipeline, the memory and the latency, not detection quality.\n");
    }
    t.push_str(&format!("model        {}\n", s.model));
    t.push_str(&format!("frames       {}\n", s.frames));
    t.push_str(&format!("boxes        {} ({:.1} per frame)\n", s.boxes, s.boxes as f64 / s.frames.max(1) as f64));
    let a = s.car_ap;
    t.push_str(&format!(
        "car AP       0.5 m {:.4}  1 m {:.4}  2 m {:.4}  4 m {:.4}  mAP {:.4}\n",
        a[0], a[1], a[2], a[3], a[4]
    ));
    t.push_str(&format!("arena        {} bytes ({:.1} MiB)\n", s.arena_bytes, s.arena_bytes as f64 / 1048576.0));
    t.push_str(&format!("latency ms   p50 {:.2}  p99 {:.2}  max {:.2}  (one thread)\n", s.p50_ms, s.p99_ms, s.max_ms));
    for (name, ms) in &s.stage_p50_ms {
        t.push_str(&format!("  {name:<14} p50 {ms:.3} ms\n"));
    }
    if let Some(p) = &s.png {
        t.push_str(&format!("picture      {}\n", p.display()));
    }
    if let Some(p) = &s.pr_png {
        t.push_str(&format!("pr curves    {}\n", p.display()));
    }
    if let Some(p) = &s.sheet_png {
        t.push_str(&format!("frames sheet {}\n", p.display()));
    }
    t
}

/// Where `models/` is: beside the current directory or the crate.
pub fn models_dir() -> PathBuf {
    let here = PathBuf::from("models");
    if here.is_dir() {
        here
    } else {
        PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("models")
    }
}

#[cfg(test)]
mod tests {
    use super::percentile;

    #[test]
    fn percentile_is_the_nearest_rank() {
        let mut v: Vec<f64> = (1..=80).rev().map(f64::from).collect();
        assert_eq!(percentile(&mut v, 0.99), 80.0);
        assert_eq!(percentile(&mut v, 0.5), 40.0);
        let mut w: Vec<f64> = (1..=1000).map(f64::from).collect();
        assert_eq!((percentile(&mut w, 0.99), percentile(&mut w, 0.5)), (990.0, 500.0));
        assert_eq!(percentile(&mut [7.0], 0.99), 7.0);
        assert_eq!(percentile(&mut [], 0.5), 0.0);
    }
}
