//! The public API end to end: every preset on real frames, names, stats, stage times, and
//! one full-size frame (the paper's backbone on the full Astyx grid) per preset.

use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};

use crate::common::*;
use kpbev::model_file::{preset_config, Dtype};
use kpbev_core::{Clock, GridKind, Pose, Preset, Size};

struct FakeClock(AtomicU64);
impl Clock for FakeClock {
    fn now_ns(&self) -> u64 {
        self.0.fetch_add(1000, Ordering::Relaxed)
    }
}

#[test]
fn stats_names_and_stage_times() {
    let Some(frames) = astyx_frames(42..43) else { return };
    let caps = caps(1);
    let (_, model) = &reduced_models()[7];
    let mut det = detector(model, &caps);
    assert_eq!(det.class_name(0), Some("car"));
    assert_eq!(det.class_name(1), None);
    assert_eq!(det.stage_times().total_ns, 0);
    let clock: &'static FakeClock = Box::leak(Box::new(FakeClock(AtomicU64::new(0))));
    det.set_clock(clock);
    let mut out = out_buf(&caps);
    det.push_sweep(0, 0, &Pose::IDENTITY, &Pose::IDENTITY, &frames[0]).unwrap();
    let n = det.detect(0, &Pose::IDENTITY, &mut out).unwrap();
    let s = *det.stats();
    assert_eq!(s.points_in as usize, frames[0].len());
    assert_eq!(s.points_used + s.points_dropped_outside_grid + s.points_dropped_nonfinite, s.points_in);
    assert!(s.anchors[0] > 0 && s.anchors[0] <= s.points_used);
    assert!(s.anchors[3] > 0 && s.anchors[3] <= s.anchors[2] && s.anchors[2] <= s.anchors[1]);
    assert_eq!(s.boxes_after_nms as usize, n);
    assert!(s.boxes_before_nms >= s.boxes_after_nms && s.boxes_above_threshold >= s.boxes_before_nms);
    let t = det.stage_times();
    assert!(t.total_ns > 0 && t.backbone_ns > 0 && t.rendering_ns.iter().all(|&r| r > 0));
    // Boxes are sorted by score and finite.
    for w in out[..n].windows(2) {
        assert!(w[0].score >= w[1].score);
    }
    assert!(out[..n].iter().all(|d| d.x.is_finite() && d.y.is_finite() && d.length > 0.0 && d.width > 0.0));
}

#[test]
fn full_size_frame_per_preset() {
    let Some(frames) = astyx_frames(320..321) else { return };
    let caps = caps(1);
    for p in Preset::ALL {
        let cfg = preset_config(p, GridKind::Astyx, Size::Paper);
        let m = model(&cfg, 9, Dtype::F32);
        let mut det = detector(&m, &caps);
        let mut out = out_buf(&caps);
        det.push_sweep(0, 0, &Pose::IDENTITY, &Pose::IDENTITY, &frames[0]).unwrap();
        let n = det.detect(0, &Pose::IDENTITY, &mut out).unwrap();
        assert!(n >= 20, "{}: {n} boxes", p.name());
        assert!(det.stats().anchors[0] > 0);
    }
}

/// A backend that replays recorded head maps (NaN where a test put them) and checks it is
/// handed real grids; it fails while `fail` is set, and reports `weights` as its weights id.
struct Replay {
    cls: Vec<f32>,
    reg: Vec<f32>,
    calls: &'static AtomicU64,
    fail: &'static AtomicBool,
    weights: Option<u64>,
    /// What `built_for` answers.
    built_for: Option<kpbev_core::Config>,
}

/// Leaked counters for a `Replay`: its calls and its failure switch.
fn replay_state() -> (&'static AtomicU64, &'static AtomicBool) {
    (Box::leak(Box::default()), Box::leak(Box::default()))
}

impl kpbev_core::Backbone for Replay {
    fn forward(
        &mut self,
        cfg: &kpbev_core::Config,
        grids: kpbev_core::Grids<'_>,
        cls: &mut [f32],
        reg: &mut [f32],
    ) -> Result<(), kpbev_core::Error> {
        if self.fail.load(Ordering::Relaxed) {
            return Err(kpbev_core::Error::BackendUnavailable);
        }
        let kpbev_core::Grids::F32(g) = grids else { return Err(kpbev_core::Error::BackendUnavailable) };
        for (i, grid) in g.iter().enumerate().take(cfg.num_scales()) {
            let cells = cfg.grid.width(i) * cfg.grid.height(i);
            assert_eq!(grid.len(), cfg.render_channels as usize * cells);
            assert!(grid.iter().any(|&v| v > 0.0), "scale {i} grid is empty");
        }
        cls.copy_from_slice(&self.cls);
        reg.copy_from_slice(&self.reg);
        self.calls.fetch_add(1, Ordering::Relaxed);
        Ok(())
    }

    fn weights_id(&self) -> Option<u64> {
        self.weights
    }

    fn built_for(&self) -> Option<&kpbev_core::Config> {
        self.built_for.as_ref()
    }
}

#[test]
fn nonfinite_head_outputs_and_a_failing_backbone() {
    let Some(frames) = astyx_frames(9..10) else { return };
    let caps = caps(1);
    let (_, model) = &reduced_models()[1];
    let mut cpu = detector(model, &caps);
    assert!(cpu.head_maps().is_none(), "head maps before any detect");
    let mut out = out_buf(&caps);
    cpu.push_sweep(0, 0, &Pose::IDENTITY, &Pose::IDENTITY, &frames[0]).unwrap();
    let n = cpu.detect(0, &Pose::IDENTITY, &mut out).unwrap();
    assert!(n >= 2);
    let before = cpu.stats().boxes_before_nms;
    let (cls, mut reg) = cpu.head_maps().map(|(c, r)| (c.to_vec(), r.to_vec())).unwrap();
    // The best box's cell: the highest logit (Astyx: one class, so one plane).
    let plane = cls.len();
    let best = (0..plane).max_by(|&a, &b| cls[a].total_cmp(&cls[b])).unwrap();
    reg[2 * plane + best] = f32::NAN; // its x offset
    let (calls, fail) = replay_state();
    let backend: &'static mut Replay =
        Box::leak(Box::new(Replay { cls, reg, calls, fail, weights: None, built_for: None }));
    let mut det = detector(model, &caps);
    det.set_backbone(backend);
    det.push_sweep(0, 0, &Pose::IDENTITY, &Pose::IDENTITY, &frames[0]).unwrap();
    let m = det.detect(0, &Pose::IDENTITY, &mut out).unwrap();
    // The NaN box is no detection; the others are finite.
    assert!(m >= 1);
    assert_eq!(det.stats().boxes_before_nms, before - 1);
    assert!(out[..m].iter().all(|d| [d.x, d.y, d.yaw, d.length, d.width, d.score].iter().all(|v| v.is_finite())));
    let good = bits(&out[..m]);
    let stats = *det.stats();
    assert!(det.head_maps().is_some());
    // A failing backbone: its error, the stats of the last good frame, no head maps; then
    // the same answer again.
    fail.store(true, Ordering::Relaxed);
    assert_eq!(det.detect(0, &Pose::IDENTITY, &mut out), Err(kpbev_core::Error::BackendUnavailable));
    assert_eq!(*det.stats(), stats);
    assert!(det.head_maps().is_none());
    fail.store(false, Ordering::Relaxed);
    let m = det.detect(0, &Pose::IDENTITY, &mut out).unwrap();
    assert_eq!(bits(&out[..m]), good);
    assert_eq!(calls.load(Ordering::Relaxed), 2, "the failing call wrote no head maps");
}

#[test]
fn a_plugged_in_backbone_replaces_the_cpu_one() {
    let Some(frames) = astyx_frames(9..10) else { return };
    let caps = caps(1);
    let (_, model) = &reduced_models()[5];
    let mut cpu = detector(model, &caps);
    let mut out = out_buf(&caps);
    cpu.push_sweep(0, 0, &Pose::IDENTITY, &Pose::IDENTITY, &frames[0]).unwrap();
    let n = cpu.detect(0, &Pose::IDENTITY, &mut out).unwrap();
    assert!(n >= 20);
    let want = bits(&out[..n]);
    let (cls, reg) = cpu.head_maps().map(|(c, r)| (c.to_vec(), r.to_vec())).unwrap();
    let (calls, fail) = replay_state();
    let backend: &'static mut Replay =
        Box::leak(Box::new(Replay { cls, reg, calls, fail, weights: None, built_for: None }));
    let mut det = detector(model, &caps);
    det.set_backbone(backend);
    det.push_sweep(0, 0, &Pose::IDENTITY, &Pose::IDENTITY, &frames[0]).unwrap();
    let m = det.detect(0, &Pose::IDENTITY, &mut out).unwrap();
    assert_eq!(bits(&out[..m]), want);
    assert_eq!(calls.load(Ordering::Relaxed), 1, "the plugged-in backbone was not used");
}

/// A backbone holding another file's weights (same config, another seed), or built for
/// another config, is refused before anything runs, and the detector answers as before; one with the detector's weights id
/// runs. The id tells the seeds apart and is the same for two detectors of one file.
#[test]
fn a_backbone_with_another_files_weights_is_refused() {
    let Some(frames) = astyx_frames(9..10) else { return };
    let caps = caps(1);
    let cfg = reduced_config(Preset::KpbevSs);
    let (a, b) = (model(&cfg, 1, Dtype::F32), model(&cfg, 2, Dtype::F32));
    let mut det = detector(&a, &caps);
    let other = detector(&b, &caps).weights_id();
    assert_ne!(det.weights_id(), other, "two seeds, one config");
    assert_eq!(det.weights_id(), detector(&a, &caps).weights_id());
    let mut out = out_buf(&caps);
    det.push_sweep(0, 0, &Pose::IDENTITY, &Pose::IDENTITY, &frames[0]).unwrap();
    let n = det.detect(0, &Pose::IDENTITY, &mut out).unwrap();
    let want = bits(&out[..n]);
    let (cls, reg) = det.head_maps().map(|(c, r)| (c.to_vec(), r.to_vec())).unwrap();
    let stats = *det.stats();
    let (calls, fail) = replay_state();
    let wrong: &'static mut Replay = Box::leak(Box::new(Replay {
        cls: cls.clone(),
        reg: reg.clone(),
        calls,
        fail,
        weights: Some(other),
        built_for: None,
    }));
    det.set_backbone(wrong);
    let e = det.detect(0, &Pose::IDENTITY, &mut out).unwrap_err();
    assert!(matches!(e, kpbev_core::Error::UnsupportedModel { .. }), "{e:?}");
    assert_eq!((calls.load(Ordering::Relaxed), *det.stats()), (0, stats), "nothing ran");
    assert!(det.head_maps().is_some(), "the last frame's head maps stay");
    // The file's weights, but built for another config (only a threshold differs): refused
    // before the point stages too.
    let mut other_cfg = *det.config();
    other_cfg.score_threshold += 0.01;
    let built_elsewhere: &'static mut Replay = Box::leak(Box::new(Replay {
        cls: cls.clone(),
        reg: reg.clone(),
        calls,
        fail,
        weights: Some(det.weights_id()),
        built_for: Some(other_cfg),
    }));
    det.set_backbone(built_elsewhere);
    let e = det.detect(0, &Pose::IDENTITY, &mut out).unwrap_err();
    assert!(matches!(e, kpbev_core::Error::UnsupportedModel { .. }), "{e:?}");
    assert_eq!((calls.load(Ordering::Relaxed), *det.stats()), (0, stats), "nothing ran");
    assert!(det.head_maps().is_some(), "the last frame's head maps stay");
    let right: &'static mut Replay = Box::leak(Box::new(Replay {
        cls,
        reg,
        calls,
        fail,
        weights: Some(det.weights_id()),
        built_for: Some(*det.config()),
    }));
    det.set_backbone(right);
    let m = det.detect(0, &Pose::IDENTITY, &mut out).unwrap();
    assert_eq!(bits(&out[..m]), want);
    assert_eq!(calls.load(Ordering::Relaxed), 1);
}
