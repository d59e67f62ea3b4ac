//! The C API end to end: the same boxes as the core, any arena alignment, re-initialising
//! and releasing, rejected calls that change nothing, names, model info and the clock.

use std::ffi::{c_void, CStr};
use std::ptr;

use crate::common::*;
use kpbev_core::worst_case::{self, Layout};
use kpbev_core::{arena_bytes, Capacities, Detection, Detector, Pose, RadarPoint};
use kpbev_ffi::kpbev_status::*;
use kpbev_ffi::*;

fn bits(d: &[kpbev_detection]) -> Vec<[u32; 7]> {
    d.iter()
        .map(|d| [d.x, d.y, d.yaw, d.length, d.width, d.score, f32::from_bits(d.class_id)].map(f32::to_bits))
        .collect()
}

/// `model` with its format version patched from 1 to 9 (same length: the file stays valid).
pub fn unsupported_model(model: &[u8]) -> Vec<u8> {
    let key = br#""kpbev.format_version":"1""#;
    let at = model.windows(key.len()).position(|w| w == key).expect("format version in header");
    let mut m = model.to_vec();
    m[at + key.len() - 2] = b'9';
    m
}

#[test]
fn same_boxes_as_the_core() {
    let Some(frames) = astyx_frames(0..5) else { return };
    for (preset, model) in models() {
        let caps: Capacities = CAPS.into();
        let n = arena_bytes(model, &caps).unwrap();
        let mut arena = vec![0u8; n];
        let mut core = Detector::new(model, &caps, &mut arena).unwrap();
        let mut c = CDet::new(model, &CAPS);
        let mut core_out = vec![Detection::default(); CAPS.max_detections as usize];
        let mut total = 0;
        for (i, pts) in frames.iter().enumerate() {
            let t = 1_000_000 + i as u64 * 100_000;
            let ego = pose(i as f64 * 1.5, 0.2, 0.01 * i as f64);
            let mount = pose(0.3, -0.2, 0.02);
            let cp = c_points(pts);
            for s in 0..2 {
                let m = if s == 0 { IDENTITY } else { mount };
                core.push_sweep(s, t, &Pose::from(m), &Pose::from(ego), pts).unwrap();
                assert_eq!(c.push(s, t, &m, &ego, &cp), KPBEV_OK);
            }
            let k = core.detect(t, &Pose::from(ego), &mut core_out).unwrap();
            let (s, boxes) = c.detect(t, &ego, CAPS.max_detections as usize + 7);
            assert_eq!(s, KPBEV_OK);
            let want: Vec<kpbev_detection> = core_out[..k].iter().map(|&d| d.into()).collect();
            assert_eq!(bits(&boxes), bits(&want), "{}: frame {i}", preset.name());
            let mut st = kpbev_frame_stats::default();
            assert_eq!(kpbev_frame_stats(c.det, &mut st), KPBEV_OK);
            assert_eq!(st, kpbev_frame_stats::from(core.stats()));
            assert_eq!(st.boxes_after_nms as usize, boxes.len());
            total += k;
        }
        assert!(total >= 5, "{}: only {total} boxes", preset.name());
    }
}

#[test]
fn any_arena_alignment_gives_the_same_boxes() {
    let (_, model) = &models()[0];
    let pts = synthetic_points();
    let len = arena_size(model, &CAPS);
    let mut first = None;
    for offset in [0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 15, 31, 33, 63, 64, 65] {
        let (s, mut d) = CDet::try_new(model, &CAPS, offset, len);
        assert_eq!(s, KPBEV_OK, "offset {offset}");
        assert_eq!(d.push(0, 10, &IDENTITY, &IDENTITY, &pts), KPBEV_OK);
        let (s, boxes) = d.detect(10, &IDENTITY, 100);
        assert_eq!(s, KPBEV_OK);
        let b = bits(&boxes);
        assert!(!b.is_empty());
        assert_eq!(first.get_or_insert(b.clone()), &b, "offset {offset}");
    }
    for short in [0, 1, 100, HANDLE_BYTES, len / 2] {
        let (s, d) = CDet::try_new(model, &CAPS, 3, short);
        assert_eq!(s, KPBEV_ARENA_TOO_SMALL, "{short} bytes");
        assert!(d.det.is_null());
    }
    let mut n = 0;
    assert_eq!(kpbev_arena_size(model.as_ptr(), model.len(), &CAPS, &mut n), KPBEV_OK);
    let caps: Capacities = CAPS.into();
    assert_eq!(n, arena_bytes(model, &caps).unwrap() + HANDLE_BYTES);
}

#[test]
fn reinit_release_and_dead_handles() {
    let (_, model) = &models()[0];
    let pts = synthetic_points();
    let len = arena_size(model, &CAPS);
    let (s, mut d) = CDet::try_new(model, &CAPS, 5, len);
    assert_eq!(s, KPBEV_OK);
    let old = d.det;
    let arena = unsafe { d.arena.as_mut_ptr().add(5) }.cast::<c_void>();
    // Re-initialising with a bad model ends the old detector.
    let mut out = ptr::null_mut();
    let junk = [7u8; 64];
    assert_eq!(kpbev_init(junk.as_ptr(), junk.len(), &CAPS, arena, len, &mut out), KPBEV_INVALID_MODEL);
    assert!(out.is_null());
    assert_eq!(d.push(0, 0, &IDENTITY, &IDENTITY, &pts), KPBEV_INVALID_INPUT);
    assert_eq!(d.detect(0, &IDENTITY, 100).0, KPBEV_INVALID_INPUT);
    // Re-initialising with a good one gives the same handle, working.
    assert_eq!(kpbev_init(model.as_ptr(), model.len(), &CAPS, arena, len, &mut out), KPBEV_OK);
    assert_eq!(out, old);
    assert_eq!(d.push(0, 0, &IDENTITY, &IDENTITY, &pts), KPBEV_OK);
    assert_eq!(d.detect(0, &IDENTITY, 100).0, KPBEV_OK);
    // Release ends it; a second release and every other call say so.
    assert_eq!(kpbev_release(d.det), KPBEV_OK);
    assert_eq!(kpbev_release(d.det), KPBEV_INVALID_INPUT);
    assert_eq!(kpbev_reset(d.det), KPBEV_INVALID_INPUT);
    assert_eq!(d.detect(0, &IDENTITY, 100).0, KPBEV_INVALID_INPUT);
    let mut name = ptr::null();
    assert_eq!(kpbev_class_name(d.det, 0, &mut name), KPBEV_INVALID_INPUT);
    // An arena shorter than the magic word is not touched: the detector in it lives on.
    assert_eq!(kpbev_init(model.as_ptr(), model.len(), &CAPS, arena, len, &mut out), KPBEV_OK);
    assert_eq!(kpbev_init(model.as_ptr(), model.len(), &CAPS, arena, 4, &mut out), KPBEV_ARENA_TOO_SMALL);
    assert!(out.is_null());
    assert_eq!(d.detect(0, &IDENTITY, 100).0, KPBEV_OK);
    // A model inside the arena (init zeroes the arena while it still reads the model): refused,
    // nothing touched, at the front, in the middle and at the end.
    assert!(model.len() < len);
    for at in [0, (len - model.len()) / 2, len - model.len()] {
        let inside = unsafe { arena.cast::<u8>().add(at) };
        assert_eq!(kpbev_init(inside, model.len(), &CAPS, arena, len, &mut out), KPBEV_INVALID_INPUT, "at {at}");
        assert_eq!(d.detect(0, &IDENTITY, 100).0, KPBEV_OK);
    }
    assert_eq!(kpbev_release(d.det), KPBEV_OK);
    // A model right after the arena in one buffer does not overlap it; one byte more does.
    let mut buf = vec![0u8; len + 1 + model.len()];
    let base = buf.as_mut_ptr();
    let m = unsafe { base.add(len + 1) };
    unsafe { ptr::copy_nonoverlapping(model.as_ptr(), m, model.len()) };
    let a = unsafe { base.add(1) }.cast::<c_void>();
    assert_eq!(kpbev_init(m, model.len(), &CAPS, a, len + 1, &mut out), KPBEV_INVALID_INPUT);
    assert_eq!(kpbev_init(m, model.len(), &CAPS, a, len, &mut out), KPBEV_OK);
    assert_eq!(kpbev_release(out), KPBEV_OK);
    drop(buf);
    // Zeroed memory and misaligned pointers are not detectors.
    let mut zeros = vec![0u64; 4096];
    let fake = zeros.as_mut_ptr().cast::<kpbev_detector>();
    assert_eq!(kpbev_reset(fake), KPBEV_INVALID_INPUT);
    let odd = unsafe { zeros.as_mut_ptr().cast::<u8>().add(1) }.cast::<kpbev_detector>();
    assert_eq!(kpbev_reset(odd), KPBEV_INVALID_INPUT);
    // A bad model is a model error on the wgpu path too, and the arena's detector lives on.
    let (s, mut d2) = CDet::try_new(model, &CAPS, 0, len);
    assert_eq!(s, KPBEV_OK);
    let a2 = d2.arena.as_mut_ptr().cast::<c_void>();
    let mut out2 = d2.det;
    assert_eq!(kpbev_init_wgpu(junk.as_ptr(), junk.len(), &CAPS, a2, len, &mut out2), KPBEV_INVALID_MODEL);
    assert!(out2.is_null());
    assert_eq!(d2.detect(0, &IDENTITY, 100).0, KPBEV_OK);
}

/// `kpbev_init_wgpu`: on an adapter (lavapipe in CI) the same boxes as the CPU handle; without
/// one `KPBEV_BACKEND_UNAVAILABLE` with the arena untouched (a failure if `KPBEV_EXPECT_GPU=1`).
#[test]
fn wgpu_init_runs_like_the_cpu_or_is_unavailable() {
    let (_, model) = &models()[1];
    let len = arena_size(model, &CAPS);
    let pts = synthetic_points();
    let mut cpu = CDet::new(model, &CAPS);
    let (s, mut g) = CDet::try_new(model, &CAPS, 0, len);
    assert_eq!(s, KPBEV_OK);
    let arena = g.arena.as_mut_ptr().cast::<c_void>();
    let mut out = g.det;
    let s = kpbev_init_wgpu(model.as_ptr(), model.len(), &CAPS, arena, len, &mut out);
    if s == KPBEV_BACKEND_UNAVAILABLE {
        assert!(std::env::var("KPBEV_EXPECT_GPU").as_deref() != Ok("1"), "KPBEV_EXPECT_GPU=1 but no adapter");
        eprintln!("skipping the GPU half: no adapter (KPBEV_BACKEND_UNAVAILABLE)");
        assert!(out.is_null());
        // Not touched: the CPU detector that was in the arena still works.
        assert_eq!(g.detect(0, &IDENTITY, 100).0, KPBEV_OK);
        return;
    }
    assert_eq!(s, KPBEV_OK);
    assert_eq!(out, g.det);
    for d in [&mut cpu, &mut g] {
        assert_eq!(d.push(0, 0, &IDENTITY, &IDENTITY, &pts), KPBEV_OK);
    }
    let (sc, bc) = cpu.detect(0, &IDENTITY, 100);
    let (sg, bg) = g.detect(0, &IDENTITY, 100);
    assert_eq!((sc, sg), (KPBEV_OK, KPBEV_OK));
    assert_eq!(bc.len(), bg.len());
    for (a, b) in bc.iter().zip(&bg) {
        assert!((a.x - b.x).abs() < 1e-3 && (a.y - b.y).abs() < 1e-3 && (a.score - b.score).abs() < 1e-4);
    }
    // An arena too short for even the magic word is not touched: the GPU handle there, and
    // its backend, live on (init refuses the size).
    for short in [1, 4] {
        assert_eq!(kpbev_init(model.as_ptr(), model.len(), &CAPS, arena, short, &mut out), KPBEV_ARENA_TOO_SMALL);
        let (s, again) = g.detect(0, &IDENTITY, 100);
        assert_eq!((s, again.len()), (KPBEV_OK, bg.len()), "after a {short}-byte init");
    }
    // Re-initialising the arena frees the GPU backend of the old handle; release frees the new one's.
    let s = kpbev_init_wgpu(model.as_ptr(), model.len(), &CAPS, arena, len, &mut out);
    assert_eq!(s, KPBEV_OK);
    assert_eq!(kpbev_release(g.det), KPBEV_OK);
    assert_eq!(kpbev_release(g.det), KPBEV_INVALID_INPUT);
}

#[test]
fn init_errors() {
    let (_, model) = &models()[0];
    let mut n = 1;
    let junk = b"not a model at all";
    assert_eq!(kpbev_arena_size(junk.as_ptr(), junk.len(), &CAPS, &mut n), KPBEV_INVALID_MODEL);
    assert_eq!(n, 0);
    let truncated = &model[..model.len() / 2];
    assert_eq!(kpbev_arena_size(truncated.as_ptr(), truncated.len(), &CAPS, &mut n), KPBEV_INVALID_MODEL);
    let unsupported = unsupported_model(model);
    assert_eq!(kpbev_arena_size(unsupported.as_ptr(), unsupported.len(), &CAPS, &mut n), KPBEV_UNSUPPORTED_MODEL);
    for caps in [
        kpbev_capacities { max_sensors: 0, ..CAPS },
        kpbev_capacities { sweeps_per_sensor: 0, ..CAPS },
        kpbev_capacities { max_points_per_sweep: 0, ..CAPS },
        kpbev_capacities { max_detections: 0, ..CAPS },
        kpbev_capacities { max_detections: 501, ..CAPS },
        kpbev_capacities { max_sensors: u32::MAX, sweeps_per_sensor: u32::MAX, ..CAPS },
    ] {
        assert_eq!(kpbev_arena_size(model.as_ptr(), model.len(), &caps, &mut n), KPBEV_CAPACITY_EXCEEDED, "{caps:?}");
        let (s, d) = CDet::try_new(model, &caps, 0, 1 << 16);
        assert_eq!(s, KPBEV_CAPACITY_EXCEEDED, "{caps:?}");
        assert!(d.det.is_null());
    }
    let (s, _) = CDet::try_new(&unsupported, &CAPS, 0, 1 << 16);
    assert_eq!(s, KPBEV_UNSUPPORTED_MODEL);
    // The model bytes may be freed after init.
    let copy = model.clone();
    let mut d = CDet::new(&copy, &CAPS);
    drop(copy);
    assert_eq!(d.push(0, 0, &IDENTITY, &IDENTITY, &synthetic_points()), KPBEV_OK);
    assert_eq!(d.detect(0, &IDENTITY, 100).0, KPBEV_OK);
}

#[test]
fn rejected_calls_change_nothing() {
    let (_, model) = &models()[1];
    let pts = synthetic_points();
    let mut d = CDet::new(model, &CAPS);
    assert_eq!(d.push(0, 1000, &IDENTITY, &IDENTITY, &pts), KPBEV_OK);
    let (s, base) = d.detect(1000, &IDENTITY, 100);
    assert_eq!(s, KPBEV_OK);
    let bad = kpbev_pose { rotation: [1.0, 1.0, 0.0, 0.0], ..IDENTITY };
    let nan = kpbev_pose { translation: [f64::NAN, 0.0, 0.0], ..IDENTITY };
    let many = vec![pts[0]; CAPS.max_points_per_sweep as usize + 1];
    assert_eq!(d.push(2, 2000, &IDENTITY, &IDENTITY, &pts), KPBEV_UNKNOWN_SENSOR);
    assert_eq!(d.push(0, 2000, &IDENTITY, &IDENTITY, &many), KPBEV_CAPACITY_EXCEEDED);
    assert_eq!(d.push(0, 2000, &bad, &IDENTITY, &pts), KPBEV_INVALID_INPUT);
    assert_eq!(d.push(0, 2000, &IDENTITY, &nan, &pts), KPBEV_INVALID_INPUT);
    assert_eq!(d.push(0, 999, &IDENTITY, &IDENTITY, &pts), KPBEV_OUT_OF_ORDER);
    let raw: Vec<u8> = vec![0; 16 * 11];
    let odd = unsafe { raw.as_ptr().add(2) }.cast::<kpbev_radar_point>();
    assert_eq!(kpbev_push_sweep(d.det, 0, 2000, &IDENTITY, &IDENTITY, odd, 10), KPBEV_INVALID_INPUT);
    let huge = usize::MAX / 4;
    assert_eq!(kpbev_push_sweep(d.det, 0, 2000, &IDENTITY, &IDENTITY, pts.as_ptr(), huge), KPBEV_CAPACITY_EXCEEDED);
    let (s, boxes) = d.detect(1000, &IDENTITY, 99);
    assert_eq!((s, boxes.len()), (KPBEV_OUTPUT_TOO_SMALL, 0));
    let (s, boxes) = d.detect(1000, &bad, 100);
    assert_eq!((s, boxes.len()), (KPBEV_INVALID_INPUT, 0));
    let (s, again) = d.detect(1000, &IDENTITY, 100);
    assert_eq!(s, KPBEV_OK);
    assert_eq!(bits(&again), bits(&base));
    // Reset forgets the sweeps.
    assert_eq!(kpbev_reset(d.det), KPBEV_OK);
    let (s, none) = d.detect(1000, &IDENTITY, 100);
    assert_eq!((s, none.len()), (KPBEV_OK, 0));
}

unsafe extern "C" fn counting_clock(ctx: *mut c_void) -> u64 {
    let n = unsafe { &mut *ctx.cast::<u64>() };
    *n += 1000;
    *n
}

#[test]
fn names_info_and_clock() {
    let (_, model) = &models()[1];
    let mut d = CDet::new(model, &CAPS);
    let mut name = ptr::null();
    assert_eq!(kpbev_class_name(d.det, 0, &mut name), KPBEV_OK);
    assert_eq!(unsafe { CStr::from_ptr(name) }.to_str().unwrap(), "car");
    assert_eq!(kpbev_class_name(d.det, 1, &mut name), KPBEV_INVALID_INPUT);
    assert!(name.is_null());
    let mut info = kpbev_model_info::default();
    assert_eq!(kpbev_model_info(d.det, &mut info), KPBEV_OK);
    assert_eq!(fixed_str(&info.preset), "kppillarsbev-ms");
    assert_eq!(fixed_str(&info.renderer), "kpbev");
    assert_eq!((info.x_min, info.x_max, info.y_min, info.y_max, info.cell), (0.0, 48.0, -24.0, 24.0, 0.5));
    assert_eq!((info.grid_width, info.grid_height, info.scales), (96, 96, 4));
    assert_eq!((info.preprocess_layers, info.num_classes, info.weight_bits), (3, 1, 16));
    assert_eq!(info.capacities, CAPS);

    let pts = synthetic_points();
    assert_eq!(d.push(0, 0, &IDENTITY, &IDENTITY, &pts), KPBEV_OK);
    assert_eq!(d.detect(0, &IDENTITY, 100).0, KPBEV_OK);
    let mut t = kpbev_stage_times::default();
    assert_eq!(kpbev_stage_times(d.det, &mut t), KPBEV_OK);
    assert_eq!(t, kpbev_stage_times::default(), "no clock: all zero");
    let mut ticks: u64 = 0;
    let ctx = (&mut ticks as *mut u64).cast::<c_void>();
    assert_eq!(kpbev_set_clock(d.det, Some(counting_clock), ctx), KPBEV_OK);
    assert_eq!(kpbev_reset(d.det), KPBEV_OK);
    assert_eq!(d.push(0, 0, &IDENTITY, &IDENTITY, &pts), KPBEV_OK);
    assert_eq!(d.detect(0, &IDENTITY, 100).0, KPBEV_OK);
    assert_eq!(kpbev_stage_times(d.det, &mut t), KPBEV_OK);
    assert!(t.total_ns > 0 && t.aggregation_ns > 0 && t.preprocessing_ns > 0 && t.backbone_ns > 0, "{t:?}");
    assert!(t.rendering_ns.iter().all(|&r| r > 0) && t.heads_ns > 0 && t.nms_ns > 0, "{t:?}");
    let parts = t.aggregation_ns + t.preprocessing_ns + t.rendering_ns.iter().sum::<u64>() + t.backbone_ns;
    assert!(parts + t.heads_ns + t.nms_ns <= t.total_ns, "{t:?}");
    assert!(ticks > 0);
    // Reset clears stats and times.
    assert_eq!(kpbev_reset(d.det), KPBEV_OK);
    assert_eq!(kpbev_stage_times(d.det, &mut t), KPBEV_OK);
    assert_eq!(t.total_ns, 0);
    let mut st = kpbev_frame_stats { points_in: 9, ..Default::default() };
    assert_eq!(kpbev_frame_stats(d.det, &mut st), KPBEV_OK);
    assert_eq!(st, kpbev_frame_stats::default());
}

/// `kpbev_detect` writes the caller's array in place: the boxes, then zeros up to
/// `max_detections`, nothing beyond; a misaligned array is `KPBEV_INVALID_INPUT` and changes
/// nothing, after which the same frame gives the same boxes.
#[test]
fn detect_writes_the_callers_array_in_place() {
    let (_, model) = &models()[0];
    let mut d = CDet::new(model, &CAPS);
    assert_eq!(d.push(0, 10, &IDENTITY, &IDENTITY, &synthetic_points()), KPBEV_OK);
    let max = CAPS.max_detections as usize;
    let junk = kpbev_detection { x: 7.0, y: 7.0, yaw: 7.0, length: 7.0, width: 7.0, score: 7.0, class_id: 7 };
    let mut out = vec![junk; max + 5];
    let mut n = usize::MAX;
    assert_eq!(kpbev_detect(d.det, 10, &IDENTITY, out.as_mut_ptr(), out.len(), &mut n), KPBEV_OK);
    assert!(n > 0, "no boxes");
    let (_, want) = d.detect(10, &IDENTITY, max);
    assert_eq!(bits(&out[..n]), bits(&want));
    assert!(out[n..max].iter().all(|b| *b == kpbev_detection::default()));
    assert!(out[max..].iter().all(|b| *b == junk));
    // A frame without points: no boxes, the whole of out[0 .. max] zeroed.
    assert_eq!(kpbev_reset(d.det), KPBEV_OK);
    out.fill(junk);
    assert_eq!(kpbev_detect(d.det, 10, &IDENTITY, out.as_mut_ptr(), out.len(), &mut n), KPBEV_OK);
    assert_eq!(n, 0);
    assert!(out[..max].iter().all(|b| *b == kpbev_detection::default()));
    assert!(out[max..].iter().all(|b| *b == junk));
    assert_eq!(d.push(0, 10, &IDENTITY, &IDENTITY, &synthetic_points()), KPBEV_OK);

    // The same array one byte off: rejected before anything is computed or written.
    let mut raw = vec![0u32; 7 * (max + 1) + 1];
    let odd = unsafe { raw.as_mut_ptr().cast::<u8>().add(1) }.cast::<kpbev_detection>();
    let mut n = usize::MAX;
    assert_eq!(kpbev_detect(d.det, 10, &IDENTITY, odd, max, &mut n), KPBEV_INVALID_INPUT);
    assert_eq!(n, 0);
    assert!(raw.iter().all(|&w| w == 0));
    assert_eq!(bits(&d.detect(10, &IDENTITY, max).1), bits(&want));
}

#[test]
fn worst_case_sweeps_are_the_cores_frame() {
    let (_, model) = &models()[0];
    let mut d = CDet::new(model, &CAPS);
    let caps = Capacities::from(CAPS);
    let cfg = reduced_config(kpbev_core::Preset::KpbevMs);
    let per = CAPS.max_points_per_sweep as usize;
    let mut pts = vec![kpbev_radar_point::default(); per];
    let (mut n, mut t) = (7usize, 7u64);
    for (layout, core_layout) in [(KPBEV_LAYOUT_SPREAD, Layout::Spread), (KPBEV_LAYOUT_PACKED, Layout::Packed)] {
        assert_eq!(kpbev_reset(d.det), KPBEV_OK);
        let mut newest = 0;
        for k in 0..CAPS.sweeps_per_sensor {
            for s in 0..CAPS.max_sensors {
                let st = kpbev_worst_case_sweep(d.det, layout, k, s, pts.as_mut_ptr(), per, &mut n, &mut t);
                assert_eq!((st, n), (KPBEV_OK, per));
                let mut want = vec![RadarPoint::default(); per];
                assert_eq!(worst_case::sweep(&cfg, &caps, core_layout, k, s, &mut want), Ok(t));
                assert_eq!(pts, c_points(&want), "layout {layout} sweep {k} sensor {s}");
                assert_eq!(d.push(s, t, &IDENTITY, &IDENTITY, &pts), KPBEV_OK);
                newest = t;
            }
        }
        assert_eq!(newest, worst_case::FRAME_US);
        assert_eq!(d.detect(newest, &IDENTITY, 100).0, KPBEV_OK);
        let mut stats = kpbev_frame_stats::default();
        assert_eq!(kpbev_frame_stats(d.det, &mut stats), KPBEV_OK);
        // Every point of every sweep inside the window and the grid.
        let all = (CAPS.max_sensors * CAPS.sweeps_per_sensor) as usize * per;
        assert_eq!((stats.points_in as usize, stats.points_used as usize), (all, all), "layout {layout}");
    }
    // Rejected: outputs zeroed, the detector untouched.
    let p = pts.as_mut_ptr();
    for (st, want) in [
        (kpbev_worst_case_sweep(d.det, 2, 0, 0, p, per, &mut n, &mut t), KPBEV_INVALID_INPUT),
        (kpbev_worst_case_sweep(d.det, 0, 0, CAPS.max_sensors, p, per, &mut n, &mut t), KPBEV_UNKNOWN_SENSOR),
        (kpbev_worst_case_sweep(d.det, 0, CAPS.sweeps_per_sensor, 0, p, per, &mut n, &mut t), KPBEV_CAPACITY_EXCEEDED),
        (kpbev_worst_case_sweep(d.det, 0, 0, 0, p, per - 1, &mut n, &mut t), KPBEV_OUTPUT_TOO_SMALL),
    ] {
        assert_eq!((st, n, t), (want, 0, 0));
    }
    assert_eq!(d.detect(worst_case::FRAME_US, &IDENTITY, 100).0, KPBEV_OK);
}
