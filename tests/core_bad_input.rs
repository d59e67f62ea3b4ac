//! Bad input: each gets a typed error or documented handling, changes nothing, and the
//! detector still gives the same answer afterwards as one that never saw it.

use crate::common::*;
use kpbev::model_file::{write_model, Dtype};
use kpbev_core::{arena_bytes, Capacity, Detector, Error, InputFault, ModelFault, Name, Pose, RadarPoint};

fn frame() -> Option<Vec<RadarPoint>> {
    astyx_frames(7..8).map(|mut f| f.remove(0))
}

/// Runs one valid frame and returns its detections' bits.
fn valid_run(det: &mut Detector<'_>, pts: &[RadarPoint]) -> Vec<[u32; 7]> {
    let caps = *det.capacities();
    let mut out = out_buf(&caps);
    push_frame(det, 2, 2_000_000, &Pose::IDENTITY, pts);
    let n = det.detect(2_000_000, &Pose::IDENTITY, &mut out).unwrap();
    assert!(n >= 20, "{n} boxes");
    bits(&out[..n])
}

#[test]
fn rejected_sweeps_change_nothing() {
    let Some(pts) = frame() else { return };
    let (_, model) = &reduced_models()[5];
    let caps = caps(2);
    let want = valid_run(&mut detector(model, &caps), &pts);

    let mut det = detector(model, &caps);
    det.push_sweep(0, 1_000_000, &mount(0), &Pose::IDENTITY, &pts).unwrap();
    let id = Pose::IDENTITY;
    let nan = Pose { rotation: [f64::NAN, 0.0, 0.0, 0.0], ..id };
    let non_unit = Pose { rotation: [0.5, 0.0, 0.0, 0.0], ..id };
    let inf_t = Pose { translation: [f64::INFINITY, 0.0, 0.0], ..id };
    assert_eq!(
        det.push_sweep(2, 1_500_000, &id, &id, &pts),
        Err(Error::UnknownSensor { sensor_id: 2, max_sensors: 2 })
    );
    assert_eq!(
        det.push_sweep(0, 1_500_000, &nan, &id, &pts),
        Err(Error::InvalidInput { fault: InputFault::SensorPose })
    );
    assert_eq!(
        det.push_sweep(0, 1_500_000, &id, &non_unit, &pts),
        Err(Error::InvalidInput { fault: InputFault::EgoPose })
    );
    assert_eq!(
        det.push_sweep(0, 1_500_000, &inf_t, &id, &pts),
        Err(Error::InvalidInput { fault: InputFault::SensorPose })
    );
    assert_eq!(
        det.push_sweep(0, 999_999, &id, &id, &pts),
        Err(Error::OutOfOrder { sensor_id: 0, timestamp_us: 999_999, newest_us: 1_000_000 })
    );
    let too_many = vec![RadarPoint::default(); caps.max_points_per_sweep as usize + 1];
    assert_eq!(
        det.push_sweep(0, 1_500_000, &id, &id, &too_many),
        Err(Error::CapacityExceeded { capacity: Capacity::PointsPerSweep, limit: 10_000, requested: 10_001 })
    );
    // The one accepted sweep (t = 1.0 s) lies outside the valid run's window (2.0 s − max_age
    // 0.5 s), so the answer must equal the fresh detector's.
    assert_eq!(valid_run(&mut det, &pts), want);
}

#[test]
fn bad_points_are_dropped_and_counted() {
    let Some(mut pts) = frame() else { return };
    let (_, model) = &reduced_models()[0];
    let caps = caps(1);
    let mut clean = detector(model, &caps);
    let mut out = out_buf(&caps);
    clean.push_sweep(0, 10, &Pose::IDENTITY, &Pose::IDENTITY, &pts).unwrap();
    let n = clean.detect(10, &Pose::IDENTITY, &mut out).unwrap();
    let want = bits(&out[..n]);
    let used = clean.stats().points_used;

    // Append bad points: they must be dropped without changing the answer.
    pts.push(RadarPoint { x: f32::NAN, y: 1.0, v_r: 0.0, rcs: 0.0 });
    pts.push(RadarPoint { x: 1.0, y: 1.0, v_r: f32::INFINITY, rcs: 0.0 });
    pts.push(RadarPoint { x: 1.0, y: 1.0, v_r: 0.0, rcs: f32::NEG_INFINITY });
    pts.push(RadarPoint { x: -5.0, y: 0.0, v_r: 0.0, rcs: 0.0 });
    pts.push(RadarPoint { x: 500.0, y: 0.0, v_r: 0.0, rcs: 0.0 });
    pts.push(RadarPoint { x: 10.0, y: 1e30, v_r: 0.0, rcs: 0.0 });
    let mut det = detector(model, &caps);
    det.push_sweep(0, 10, &Pose::IDENTITY, &Pose::IDENTITY, &pts).unwrap();
    let n = det.detect(10, &Pose::IDENTITY, &mut out).unwrap();
    assert_eq!(bits(&out[..n]), want);
    let s = det.stats();
    assert_eq!(s.points_dropped_nonfinite, 3);
    assert!(s.points_dropped_outside_grid >= 3);
    assert_eq!(s.points_used, used);
}

#[test]
fn features_that_overflow_the_f16_grid_are_dropped_and_counted() {
    let Some(mut pts) = frame() else { return };
    // An f16 model: a finite RCS of 1e6 or v_r of −3e5 normalises (the test models' Astyx
    // statistics: RCS 50 ± 10, v_r 0 ± 4) beyond f16's 65504.
    let m16 = model(&reduced_config(kpbev_core::Preset::KpbevMs), 1, Dtype::F16);
    let caps = caps(1);
    let mut clean = detector(&m16, &caps);
    let mut out = out_buf(&caps);
    clean.push_sweep(0, 10, &Pose::IDENTITY, &Pose::IDENTITY, &pts).unwrap();
    let n = clean.detect(10, &Pose::IDENTITY, &mut out).unwrap();
    let want = bits(&out[..n]);
    let used = clean.stats().points_used;
    pts.push(RadarPoint { x: 10.0, y: 1.0, v_r: 0.0, rcs: 1e6 });
    pts.push(RadarPoint { x: 11.0, y: -2.0, v_r: -3e5, rcs: 0.0 });
    let mut det = detector(&m16, &caps);
    det.push_sweep(0, 10, &Pose::IDENTITY, &Pose::IDENTITY, &pts).unwrap();
    let n = det.detect(10, &Pose::IDENTITY, &mut out).unwrap();
    assert_eq!(bits(&out[..n]), want);
    assert_eq!((det.stats().points_dropped_nonfinite, det.stats().points_used), (2, used));
    // The same points in an f32 model are finite features, kept.
    let (_, m32) = &reduced_models()[3];
    let mut det = detector(m32, &caps);
    det.push_sweep(0, 10, &Pose::IDENTITY, &Pose::IDENTITY, &pts).unwrap();
    det.detect(10, &Pose::IDENTITY, &mut out).unwrap();
    assert_eq!((det.stats().points_dropped_nonfinite, det.stats().points_used), (0, used + 2));
}

#[test]
fn detect_errors_and_empty_frames() {
    let Some(pts) = frame() else { return };
    let (_, model) = &reduced_models()[4];
    let caps = caps(2);
    let want = valid_run(&mut detector(model, &caps), &pts);
    let mut det = detector(model, &caps);
    let mut out = out_buf(&caps);
    // Before any sweep: 0 boxes, not an error.
    assert_eq!(det.detect(0, &Pose::IDENTITY, &mut out), Ok(0));
    let mut short = vec![kpbev_core::Detection::default(); caps.max_detections as usize - 1];
    assert_eq!(det.detect(0, &Pose::IDENTITY, &mut short), Err(Error::OutputTooSmall { needed: 500, given: 499 }));
    let bad = Pose { rotation: [0.0, 0.0, 0.0, 0.0], ..Pose::IDENTITY };
    assert_eq!(det.detect(0, &bad, &mut out), Err(Error::InvalidInput { fault: InputFault::EgoPose }));
    assert_eq!(valid_run(&mut det, &pts), want);
    // Every sweep outside the time window: 0 boxes, counted.
    assert_eq!(det.detect(10_000_000, &Pose::IDENTITY, &mut out), Ok(0));
    assert_eq!(det.stats().sweeps_outside_window, 2);
}

#[test]
fn bad_model_files_are_rejected_with_the_tensor_named() {
    let (_, model) = &reduced_models()[1];
    let caps = caps(1);
    let need = arena_bytes(model, &caps).unwrap();
    let mut arena = vec![0u8; need];
    // Truncated anywhere: an error, never a panic.
    for cut in (0..model.len()).step_by(model.len() / 97 + 1).chain([0, 7, 8, 9, model.len() - 1]) {
        assert!(Detector::new(&model[..cut], &caps, &mut arena).is_err(), "cut at {cut}");
    }
    // Garbled header bytes: an error or (if the byte was inert whitespace) a working detector.
    let hlen = u64::from_le_bytes(model[..8].try_into().unwrap()) as usize;
    for i in (8..8 + hlen).step_by(hlen / 61 + 1) {
        let mut m = model.clone();
        m[i] ^= 0x5A;
        let _ = arena_bytes(&m, &caps);
        let _ = Detector::new(&m, &caps, &mut arena);
    }
    // Wrong shape, wrong dtype, missing and extra tensors, non-finite values.
    let cfg = reduced_config(kpbev_core::Preset::PointPillarsMs);
    let tensors = kpbev::model_file::random_model(&cfg, 3).unwrap();
    let expect = |t: Vec<(String, Vec<usize>, Vec<f32>)>, fault: ModelFault, name: &str| {
        let m = write_model(&cfg, &t, Dtype::F32);
        match arena_bytes(&m, &caps) {
            Err(Error::InvalidModel { fault: f, tensor }) => {
                assert_eq!((f, tensor.as_str()), (fault, name));
            }
            other => panic!("expected {fault:?} at {name}, got {other:?}"),
        }
    };
    let mut t = tensors.clone();
    t[0].1 = vec![t[0].2.len()];
    let name0 = t[0].0.clone();
    expect(t, ModelFault::BadShape, &name0);
    let mut t = tensors.clone();
    let removed = t.remove(10).0;
    expect(t, ModelFault::MissingTensor, &removed);
    let mut t = tensors.clone();
    t.push(("render.9.linear.weight".into(), vec![2], vec![0.0, 1.0]));
    expect(t, ModelFault::UnexpectedTensor, "render.9.linear.weight");
    let mut t = tensors.clone();
    t[2].2[5] = f32::NAN;
    let name2 = t[2].0.clone();
    expect(t, ModelFault::NonFinite, &name2);
    // Finite in the file, not once BatchNorm is folded in: a zero variance under a huge
    // scale (F32), or a zero variance whose scale lifts the weights past f16's 65504 (F16).
    // `arena_bytes` and `new` both fold (so they accept the same files) and name the layer.
    for (dtype, gamma) in [(Dtype::F32, 3e38f32), (Dtype::F16, 6e4)] {
        let mut t = tensors.clone();
        let var = t.iter().position(|(n, _, _)| n.ends_with(".bn.running_var")).unwrap();
        let layer = t[var].0.trim_end_matches(".bn.running_var").to_string();
        t[var].2.iter_mut().for_each(|v| *v = 0.0);
        let gi = t.iter().position(|(n, _, _)| *n == format!("{layer}.bn.weight")).unwrap();
        t[gi].2.iter_mut().for_each(|v| *v = gamma);
        let m = write_model(&cfg, &t, dtype);
        let want = Error::InvalidModel { fault: ModelFault::NonFinite, tensor: Name::new(&format!("{layer}.weight")) };
        assert_eq!(arena_bytes(&m, &caps).err(), Some(want), "{dtype:?}");
        assert_eq!(Detector::new(&m, &caps, &mut arena).err(), Some(want), "{dtype:?}");
    }
    // A dtype other than F32/F16.
    let mut m = write_model(&cfg, &tensors, Dtype::F32);
    let hl = u64::from_le_bytes(m[..8].try_into().unwrap()) as usize;
    let header = String::from_utf8(m[8..8 + hl].to_vec()).unwrap();
    let first = &tensors[0].0;
    let at = header.find(&format!("\"{first}\"")).unwrap();
    let rel = header[at..].find("\"F32\"").unwrap();
    m[8 + at + rel + 1..8 + at + rel + 4].copy_from_slice(b"I32");
    match arena_bytes(&m, &caps) {
        Err(Error::InvalidModel { fault: ModelFault::BadDtype, tensor }) => assert_eq!(tensor.as_str(), first),
        other => panic!("expected BadDtype, got {other:?}"),
    }
}

#[test]
fn arena_too_small_and_bad_capacities() {
    let (_, model) = &reduced_models()[2];
    let caps = caps(1);
    let mut tiny = [0u8; 100];
    assert!(matches!(Detector::new(model, &caps, &mut tiny), Err(Error::ArenaTooSmall { given: 100, .. })));
    for bad in [
        kpbev_core::Capacities { max_sensors: 0, ..caps },
        kpbev_core::Capacities { sweeps_per_sensor: 0, ..caps },
        kpbev_core::Capacities { max_points_per_sweep: 0, ..caps },
        kpbev_core::Capacities { max_detections: 0, ..caps },
        kpbev_core::Capacities { max_detections: 501, ..caps },
    ] {
        assert!(matches!(arena_bytes(model, &bad), Err(Error::CapacityExceeded { .. })), "{bad:?}");
    }
}

/// The public helpers a caller may hand a config or arguments of their own: a hand-built
/// config that `validate` refuses is a typed error from `Plan::new` (not a debug-build panic
/// on a slot or a shift), out-of-range scales and slots give their documented values, and
/// `pack` into short stores is `OutputTooSmall`.
#[test]
fn hand_built_configs_and_out_of_range_arguments() {
    use kpbev_core::plan::{Plan, Slot};
    let good = reduced_config(kpbev_core::Preset::KpbevMs);
    let plan = Plan::new(&good).unwrap();
    let bad_config =
        |c: &kpbev_core::Config| matches!(Plan::new(c), Err(Error::InvalidModel { fault: ModelFault::BadConfig, .. }));
    for stride in [0, 5, 31, 64, u32::MAX] {
        assert!(bad_config(&kpbev_core::Config { head_stride_log2: stride, ..good }), "head stride 2^{stride}");
    }
    // An influence radius whose reciprocal is not finite (the kernels divide by it).
    assert!(bad_config(&kpbev_core::Config { kpbev_rho_k: 1e-40, ..good }));
    let pre = reduced_config(kpbev_core::Preset::KpPillarsBevMs);
    let p = pre.preprocess.unwrap();
    assert!(bad_config(&kpbev_core::Config { preprocess: Some(kpbev_core::Preprocess { rho_k: 1e-40, ..p }), ..pre }));
    assert!(bad_config(&kpbev_core::Config { kpbev_rho_k: f32::MAX, ..good }), "infinite at the coarsest scale");
    assert!(Plan::new(&pre).is_ok());

    for scale in [64, 1 << 40, usize::MAX] {
        assert_eq!((good.grid.width(scale), good.grid.height(scale)), (0, 0));
        assert_eq!(good.grid.cell_at(scale), f32::INFINITY);
    }
    assert_eq!(good.grid.cell_at(1), 2.0 * good.grid.cell);
    assert_eq!(plan.slot(Slot::Tower(2)).len, 0, "a slot the plan never makes is empty");
    assert!(plan.macs() > 0);

    let model = &reduced_models()[1].1;
    let file = kpbev_core::ModelFile::parse(model).unwrap();
    let sizes = file.weight_sizes().unwrap();
    let (mut w, mut b) = (vec![0f32; sizes.weights], vec![0f32; sizes.biases]);
    assert_eq!(file.pack::<f32>(&mut [], &mut b), Err(Error::OutputTooSmall { needed: sizes.weights, given: 0 }));
    assert_eq!(file.pack::<f32>(&mut w, &mut b[..1]), Err(Error::OutputTooSmall { needed: sizes.biases, given: 1 }));
    assert!(file.pack::<f32>(&mut w, &mut b).is_ok());
}
