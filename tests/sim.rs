//! The simulator: a well-formed, deterministic nuScenes v1.0-mini layout; physically consistent
//! radar returns; and on simulated data the reader equals the devkit (`from_file_multisweep`,
//! box transforms, `box_velocity`) to 1e-5, and the devkit's `DetectionEval` runs on it.

use std::collections::HashMap;

use kpbev::nuscenes::{Filters, NuScenes, SweepOptions, MINI_VAL, RADAR_CHANNELS};
use kpbev::sim::{simulate, simulate_with, SimConfig};
use serde_json::{json, Value};

use crate::nuscenes_reader::{devkit_python, fields, row, run_devkit, Scratch};

const TABLES: [&str; 13] = [
    "category",
    "attribute",
    "visibility",
    "instance",
    "sensor",
    "calibrated_sensor",
    "ego_pose",
    "log",
    "scene",
    "sample",
    "sample_data",
    "sample_annotation",
    "map",
];

#[test]
fn sim_layout_timing_and_determinism() {
    let a = Scratch::new("sim-a");
    let b = Scratch::new("sim-b");
    let cfg = SimConfig { scenes: 2, seed: 11, duration_s: 6.0 };
    let sa = simulate_with(&a.0, &cfg).expect("simulate");
    simulate_with(&b.0, &cfg).expect("simulate");
    for t in TABLES {
        let pa = a.0.join("v1.0-mini").join(format!("{t}.json"));
        let pb = b.0.join("v1.0-mini").join(format!("{t}.json"));
        assert_eq!(std::fs::read(&pa).expect("table"), std::fs::read(&pb).expect("table"), "{t} differs");
    }
    assert!(simulate(&b.0, 0, 1).is_err() && simulate(&b.0, 11, 1).is_err());

    let nusc = NuScenes::open(&a.0, "v1.0-mini").expect("open");
    let names: Vec<&str> = nusc.tables.scene.iter().map(|s| s.name.as_str()).collect();
    assert_eq!(names, ["scene-0061", "scene-0103"]);
    assert_eq!(sa.samples, nusc.tables.sample.len());
    let samples = nusc.sample_tokens();
    assert_eq!(samples.len(), 2 * 12, "2 Hz keyframes from 0.4 s over 6 s");
    for tok in &samples {
        let (t_ref, _) = nusc.reference(tok).expect("reference");
        assert_eq!(t_ref, nusc.sample(tok).expect("sample").timestamp);
        for ch in RADAR_CHANNELS {
            let sd = nusc.sample_data(nusc.keyframe_data(tok, ch).expect("radar keyframe")).expect("sd");
            assert!(
                sd.timestamp.abs_diff(t_ref) <= 40_000,
                "{ch} keyframe {} µs from LIDAR_TOP",
                sd.timestamp.abs_diff(t_ref)
            );
            assert!(sd.filename.starts_with(&format!("samples/{ch}/")));
        }
    }
    for (k, w) in samples.windows(2).enumerate() {
        let (t0, t1) = (nusc.sample(&w[0]).expect("s").timestamp, nusc.sample(&w[1]).expect("s").timestamp);
        if k != 11 {
            assert!((t1 - t0).abs_diff(500_000) <= 3_000, "keyframe step {}", t1 - t0);
        }
    }
    // 13 Hz per radar; every file has the real layout and size and at least one point.
    let mut by_cs: HashMap<&str, Vec<u64>> = HashMap::new();
    for sd in &nusc.tables.sample_data {
        let path = a.0.join(&sd.filename);
        let bytes = std::fs::read(&path).expect("file");
        if sd.filename.ends_with(".pcd") {
            let pts = kpbev::pcd::parse(&bytes).expect("pcd");
            assert_eq!(bytes.len(), 4096 + 43 * pts.len(), "{}", sd.filename);
            assert!((1..=125).contains(&pts.len()));
            assert!(pts.iter().all(|p| p.z == 0.0));
            by_cs.entry(&sd.calibrated_sensor_token).or_default().push(sd.timestamp);
        } else {
            assert!(sd.filename.starts_with("samples/LIDAR_TOP/") && sd.filename.ends_with(".pcd.bin"));
            assert!(bytes.is_empty());
        }
    }
    assert_eq!(by_cs.len(), 10, "5 radars x 2 logs");
    for ts in by_cs.values() {
        let mut ts = ts.clone();
        ts.sort();
        for w in ts.windows(2) {
            assert!((w[1] - w[0]).abs_diff(76_923) <= 1_000, "radar step {} µs", w[1] - w[0]);
        }
    }
    // Annotations: known categories, linked per instance, a realistic share seen by radar.
    let mut radar_seen = 0;
    for ann in &nusc.tables.sample_annotation {
        let cat = nusc.category(ann);
        assert!(["vehicle.car", "vehicle.truck", "human.pedestrian.adult"].contains(&cat), "{cat}");
        assert_eq!(ann.attribute_tokens.len(), 1);
        let attr = nusc.attribute_name(ann);
        assert!(attr.starts_with(if cat.starts_with("vehicle") { "vehicle." } else { "pedestrian." }), "{cat}: {attr}");
        radar_seen += (ann.num_radar_pts > 0) as usize;
    }
    let n = nusc.tables.sample_annotation.len();
    eprintln!(
        "{} annotations, {radar_seen} with radar points; {} radar points in {} files",
        n, sa.radar_points, sa.radar_files
    );
    assert!(n > 100 && radar_seen * 10 > n && radar_seen < n);
}

/// Points inside moving vehicles carry the object's radial velocity; roadside clutter ≈ 0.
#[test]
fn sim_radial_velocity_is_ego_motion_compensated() {
    let dir = Scratch::new("sim-vr");
    simulate_with(&dir.0, &SimConfig { scenes: 1, seed: 5, duration_s: 10.0 }).expect("simulate");
    let nusc = NuScenes::open(&dir.0, "v1.0-mini").expect("open");
    let opts = SweepOptions { nsweeps: 1, filters: Filters::Default, min_distance: 1.0 };
    let (mut inside, mut good, mut clutter, mut still) = (0, 0, 0, 0);
    for tok in nusc.sample_tokens() {
        let kf = nusc.keyframe(&tok, &opts).expect("keyframe");
        for s in &kf.sweeps {
            let pts_ref = s.points_in_ref(&kf.ego_to_world);
            let sensor_ref = s_in_ref(s, &kf.ego_to_world);
            for (p, q) in s.points.iter().zip(&pts_ref) {
                let hit = kf.boxes.iter().find(|b| {
                    let (dx, dy) = (q[0] - b.center[0], q[1] - b.center[1]);
                    let (c, sn) = (b.yaw.cos(), b.yaw.sin());
                    (c * dx + sn * dy).abs() <= b.size[1] / 2.0 + 0.5
                        && (-sn * dx + c * dy).abs() <= b.size[0] / 2.0 + 0.5
                });
                match hit {
                    Some(b) if b.detection_name == Some("car") => {
                        let v = nusc.box_velocity(&b.token).expect("velocity");
                        if v[0].is_nan() || v[0].hypot(v[1]) < 1.0 {
                            continue;
                        }
                        // Box velocity (world) → reference ego axes; line of sight from the sensor.
                        let r = kpbev::nuscenes::boxes::rotation_matrix(kpbev::nuscenes::boxes::inverse(
                            kf.ego_to_world.rotation,
                        ));
                        let ve = kpbev::nuscenes::boxes::rotate(&r, v);
                        let (lx, ly) = (q[0] - sensor_ref[0], q[1] - sensor_ref[1]);
                        let l = lx.hypot(ly);
                        let expect = (ve[0] * lx + ve[1] * ly) / l;
                        inside += 1;
                        good += ((p.radial_velocity() as f64 - expect).abs() < 0.5) as usize;
                    }
                    None if p.pdh0 == 1 && q[0].hypot(q[1]) < 50.0 => {
                        clutter += 1;
                        still += (p.radial_velocity().abs() < 0.4) as usize;
                    }
                    _ => {}
                }
            }
        }
    }
    eprintln!("moving-car returns: {good}/{inside} within 0.5 m/s; clutter: {still}/{clutter} below 0.4 m/s");
    assert!(inside > 30 && good * 10 >= inside * 9);
    assert!(clutter > 100 && still * 10 >= clutter * 9);
}

/// The sensor origin of a sweep in the reference ego frame.
fn s_in_ref(s: &kpbev::nuscenes::Sweep, ego_ref: &kpbev::core::Pose) -> [f64; 3] {
    let mut one = s.clone();
    one.points = vec![kpbev::pcd::PcdPoint::default()];
    one.points_in_ref(ego_ref)[0]
}

fn close(a: &[f64], b: &[f64], tol: f64, max: &mut f64) -> bool {
    a.len() == b.len()
        && a.iter().zip(b).all(|(x, y)| {
            let d = (x - y).abs();
            if d.is_finite() {
                *max = max.max(d);
            }
            d <= tol || (x.is_nan() && y.is_nan())
        })
}

#[test]
fn sim_reader_matches_devkit() {
    let Some(py) = devkit_python() else { return };
    let dir = Scratch::new("sim-devkit");
    simulate(&dir.0, 2, 7).expect("simulate");
    let out = dir.0.join("dump.json");
    run_devkit(&py, "sim_dump.py", &[dir.0.as_os_str(), "v1.0-mini".as_ref(), out.as_os_str(), "8".as_ref()]);
    let dump: Value = serde_json::from_str(&std::fs::read_to_string(&out).expect("dump")).expect("json");
    let nusc = NuScenes::open(&dir.0, "v1.0-mini").expect("open");
    let (mut max_xyz, mut max_box, mut n_points, mut n_boxes, mut n_sweeps) = (0.0f64, 0.0f64, 0, 0, 0);
    let samples = dump["samples"].as_array().expect("samples");
    assert_eq!(samples.len(), nusc.tables.sample.len());
    for s in samples {
        let tok = s["token"].as_str().expect("token");
        let (t_ref, pose) = nusc.reference(tok).expect("reference");
        assert_eq!(t_ref, s["timestamp"].as_u64().expect("ts"));
        assert_eq!(pose.translation.to_vec(), row(&s["ego_translation"]));
        assert_eq!(pose.rotation.to_vec(), row(&s["ego_rotation"]));
        for (key, filters) in [("default", Filters::Default), ("disabled", Filters::Disabled)] {
            if s.get(key).is_none() {
                continue;
            }
            let opts = SweepOptions { nsweeps: 5, filters, min_distance: 1.0 };
            for ch in RADAR_CHANNELS {
                let d = &s[key][ch];
                let sweeps = nusc.channel_sweeps(tok, ch, &opts).expect("sweeps");
                let mut mine: Vec<(Vec<f64>, f64)> = Vec::new();
                for sw in &sweeps {
                    for (p, q) in sw.points.iter().zip(sw.points_in_ref(&pose)) {
                        let mut f = fields(p).to_vec();
                        f[..3].copy_from_slice(&q);
                        mine.push((f, sw.time_lag(t_ref)));
                    }
                }
                n_sweeps += sweeps.len();
                let theirs = d["points"].as_array().expect("points");
                let times = row(&d["times"]);
                assert_eq!(mine.len(), theirs.len(), "{tok} {ch} {key}: points");
                for (i, ((f, lag), t)) in mine.iter().zip(theirs).enumerate() {
                    let t = row(t);
                    assert!(close(&f[..3], &t[..3], 1e-5, &mut max_xyz), "{tok} {ch} {i}: {f:?} vs {t:?}");
                    assert_eq!(f[3..], t[3..], "{tok} {ch} {i}");
                    assert!((lag - times[i]).abs() < 1e-9, "{tok} {ch} {i}: lag {lag} vs {}", times[i]);
                }
                n_points += mine.len();
            }
        }
        // The keyframe as the detector gets it: sensor order, oldest first, all five radars.
        let kf = nusc.keyframe(tok, &SweepOptions::default()).expect("keyframe");
        assert_eq!(kf.timestamp_us, t_ref);
        assert!(kf.sweeps.windows(2).all(|w| (w[0].sensor, w[0].timestamp_us) < (w[1].sensor, w[1].timestamp_us)));
        assert!((0..5).all(|c| kf.sweeps.iter().any(|s| s.sensor == c && s.is_key_frame)));
        let boxes = s["boxes"].as_array().expect("boxes");
        assert_eq!(kf.boxes.len(), boxes.len());
        for (b, d) in kf.boxes.iter().zip(boxes) {
            assert_eq!(b.token, d["token"].as_str().expect("token"));
            assert!(close(&b.center, &row(&d["center"]), 1e-5, &mut max_box), "{:?} vs {}", b.center, d["center"]);
            assert_eq!(b.size.to_vec(), row(&d["wlh"]));
            assert!(close(&b.orientation, &row(&d["orientation"]), 1e-9, &mut max_box));
            assert!(close(&[b.yaw], &[d["yaw"].as_f64().expect("yaw")], 1e-9, &mut max_box));
            assert_eq!(b.detection_name, d["detection_name"].as_str());
            assert_eq!(b.category, d["category"].as_str().expect("category"));
            assert_eq!(b.num_lidar_pts, d["num_lidar_pts"].as_i64().expect("n"));
            assert_eq!(b.num_radar_pts, d["num_radar_pts"].as_i64().expect("n"));
            let v = nusc.box_velocity(&b.token).expect("velocity");
            assert!(close(&v, &row(&d["velocity"]), 1e-9, &mut max_box), "{v:?} vs {}", d["velocity"]);
            n_boxes += 1;
        }
    }
    eprintln!(
        "sim vs devkit: {} samples, {n_sweeps} sweeps, {n_points} points (max |xyz| dev {max_xyz:.2e}), {n_boxes} boxes (max dev {max_box:.2e})",
        samples.len()
    );
    assert!(n_points > 1000 && n_boxes > 100);
}

/// The devkit's `DetectionEval` (detection_cvpr_2019, mini_val) of the results file `results`
/// on the dataset at `root` (`tests/devkit/sim_eval.py`): its metrics JSON.
fn devkit_mini_val_eval(py: &std::path::Path, root: &std::path::Path, results: &std::path::Path) -> Value {
    let metrics = root.join("metrics.json");
    let eval_dir = root.join("eval");
    let args = [
        root.as_os_str(),
        "v1.0-mini".as_ref(),
        "mini_val".as_ref(),
        results.as_os_str(),
        eval_dir.as_os_str(),
        metrics.as_os_str(),
    ];
    run_devkit(py, "sim_eval.py", &args);
    serde_json::from_str(&std::fs::read_to_string(&metrics).expect("metrics")).expect("json")
}

#[test]
fn devkit_detection_eval_on_sim() {
    let Some(py) = devkit_python() else { return };
    let dir = Scratch::new("sim-eval");
    simulate(&dir.0, 2, 3).expect("simulate");
    let nusc = NuScenes::open(&dir.0, "v1.0-mini").expect("open");
    // A results file of the ground truth that survives the devkit's filters, from the reader's
    // world-frame boxes.
    let mut results = serde_json::Map::new();
    let ranges: HashMap<&str, f64> = [("car", 50.0), ("truck", 50.0), ("pedestrian", 40.0)].into_iter().collect();
    let mut counts: HashMap<&str, usize> = HashMap::new();
    for scene in MINI_VAL {
        for tok in nusc.scene_sample_tokens(scene) {
            let (_, pose) = nusc.reference(&tok).expect("reference");
            let mut boxes = Vec::new();
            for b in nusc.boxes(&tok, &pose).expect("boxes") {
                let Some(name) = b.detection_name else { continue };
                if b.num_lidar_pts + b.num_radar_pts == 0 || b.ego_dist() >= ranges[name] {
                    continue;
                }
                *counts.entry(name).or_default() += 1;
                boxes.push(json!({
                    "sample_token": tok, "translation": b.translation, "size": b.size, "rotation": b.rotation,
                    "velocity": [0.0, 0.0], "detection_name": name, "detection_score": 0.9, "attribute_name": "",
                }));
            }
            results.insert(tok.clone(), Value::Array(boxes));
        }
    }
    assert!(!results.is_empty(), "scene-0103 (mini_val) is simulated");
    let meta =
        json!({"use_camera": false, "use_lidar": false, "use_radar": true, "use_map": false, "use_external": false});
    let res_path = dir.0.join("results.json");
    std::fs::write(&res_path, json!({"meta": meta, "results": results}).to_string()).expect("write");
    let m = devkit_mini_val_eval(&py, &dir.0, &res_path);
    eprintln!("DetectionEval on the sim (mini_val): n_gt {} label_aps {}", m["n_gt"], m["label_aps"]);
    for (name, n) in &counts {
        assert_eq!(m["n_gt"][name].as_u64(), Some(*n as u64), "{name}: GT after filter_eval_boxes");
        for th in ["0.5", "1.0", "2.0", "4.0"] {
            let ap = m["label_aps"][name][th].as_f64().expect("ap");
            assert!((ap - 1.0).abs() < 1e-9, "{name} AP@{th} = {ap}");
        }
    }
    assert!(counts.get("car").is_some_and(|&n| n > 20));
}

/// Adds to the dataset's tables a `static_object.bicycle_rack` annotation (6 × 2 m, heading
/// along world x) centred at `at` in sample `token`, a bicycle inside it and one 5 m beside it
/// (both with points): the devkit's bike-rack filter drops the first.
fn add_bike_rack(root: &std::path::Path, token: &str, at: [f64; 3]) {
    let table = |name: &str| root.join("v1.0-mini").join(format!("{name}.json"));
    let load = |name: &str| -> Vec<Value> {
        serde_json::from_str(&std::fs::read_to_string(table(name)).expect("table")).expect("json")
    };
    let save = |name: &str, v: &Vec<Value>| std::fs::write(table(name), serde_json::to_string(v).unwrap()).unwrap();
    let (mut cats, mut insts, mut anns) = (load("category"), load("instance"), load("sample_annotation"));
    let mut ann0 = anns[0].clone();
    ann0["sample_token"] = json!(token);
    (ann0["prev"], ann0["next"], ann0["attribute_tokens"]) = (json!(""), json!(""), json!([]));
    let objects = [
        ("rack", "static_object.bicycle_rack", [0.0, 0.0, 0.75], [2.0, 6.0, 1.5]),
        ("bike-in", "vehicle.bicycle", [-1.5, 0.3, 0.5], [0.6, 1.7, 1.2]),
        ("bike-out", "vehicle.bicycle", [0.0, 5.0, 0.5], [0.6, 1.7, 1.2]),
    ];
    for (name, category, d, size) in objects {
        let cat = format!("cat-{category}");
        if !cats.iter().any(|c| c["token"] == json!(cat)) {
            cats.push(json!({"token": cat, "name": category, "description": ""}));
        }
        let (inst, ann) = (format!("inst-{name}"), format!("ann-{name}"));
        insts.push(json!({"token": inst, "category_token": cat, "nbr_annotations": 1,
                          "first_annotation_token": ann, "last_annotation_token": ann}));
        let mut a = ann0.clone();
        (a["token"], a["instance_token"]) = (json!(ann), json!(inst));
        a["translation"] = json!([at[0] + d[0], at[1] + d[1], d[2]]);
        (a["size"], a["rotation"]) = (json!(size), json!([1.0, 0.0, 0.0, 0.0]));
        (a["num_lidar_pts"], a["num_radar_pts"]) = (json!(5), json!(1));
        anns.push(a);
    }
    save("category", &cats);
    save("instance", &insts);
    save("sample_annotation", &anns);
}

/// `kpbev eval --dataroot`'s evaluation (`nuscenes_run::evaluate`) equals the devkit's
/// `DetectionEval` (1e-6, SPEC 9) on predictions the devkit's filters act on: the ground truth
/// of mini_val moved by up to 0.6 m (so the thresholds differ), boxes beyond their class range
/// and empty ones included; a high-scored false car 55 m from the ego in every sample, which
/// the devkit's `add_center_dist` and range filter remove (its file value of `ego_translation`,
/// 0, is replaced); and a bicycle rack with a labelled bicycle inside it (not predicted) and a
/// false bicycle inside it (predicted first), both dropped by the rack filter, beside a
/// predicted bicycle outside. A prediction file that leaves a sample out is refused, as the
/// devkit's assertion refuses it.
#[test]
fn dataroot_eval_equals_devkit_detection_eval() {
    use kpbev::eval::{DetectionBox, Submission};
    let Some(py) = devkit_python() else { return };
    let dir = Scratch::new("sim-eval-pred");
    simulate(&dir.0, 2, 3).expect("simulate");
    let nusc = NuScenes::open(&dir.0, "v1.0-mini").expect("open");
    let tokens = kpbev::nuscenes_run::eval_set_tokens(&nusc, Some("mini_val")).expect("mini_val");
    assert!(!tokens.is_empty(), "scene-0103 (mini_val) is simulated");
    let rack_sample = tokens[tokens.len() / 2].clone();
    let e = nusc.reference(&rack_sample).expect("reference").1.translation;
    let rack = [e[0] + 12.0, e[1] + 8.0, 0.0];
    add_bike_rack(&dir.0, &rack_sample, rack);
    let nusc = NuScenes::open(&dir.0, "v1.0-mini").expect("open");
    let mut pred = Submission::default();
    let (mut k, mut far) = (0usize, 0usize);
    for tok in &tokens {
        let (_, pose) = nusc.reference(tok).expect("reference");
        let mut boxes = Vec::new();
        for b in nusc.boxes(tok, &pose).expect("boxes") {
            let Some(name) = b.detection_name else { continue };
            k += 1;
            far += usize::from(b.ego_dist() >= 50.0);
            let d = 0.6 * (k % 7) as f64 / 6.0;
            let t = [b.translation[0] + d, b.translation[1] - 0.5 * d, b.translation[2]];
            let mut p = DetectionBox::new(tok, t, name, 0.9 - 0.0005 * (k % 1000) as f64);
            (p.size, p.rotation) = (b.size, b.rotation);
            boxes.push(p);
        }
        let e = pose.translation;
        let mut far_car = DetectionBox::new(tok, [e[0] + 55.0, e[1], e[2] + 0.8], "car", 0.99);
        far_car.ego_translation = Some([0.0; 3]);
        boxes.push(far_car);
        if *tok == rack_sample {
            boxes.retain(|b| b.detection_name != "bicycle" || b.translation[1] > rack[1] + 2.0);
            boxes.push(DetectionBox::new(tok, [rack[0] + 2.0, rack[1], 0.5], "bicycle", 0.95));
        }
        pred.add_boxes(tok, boxes);
    }
    assert!(far > 0, "some predictions lie beyond the car range");
    let ours = kpbev::nuscenes_run::evaluate(&nusc, &pred, Some("mini_val"), false).expect("evaluate");
    let res_path = dir.0.join("results.json");
    pred.save(&res_path).expect("save");
    let m = devkit_mini_val_eval(&py, &dir.0, &res_path);
    eprintln!("kpbev vs DetectionEval on the sim: car AP {:?} vs {}", ours.classes["car"].ap, m["label_aps"]["car"]);
    let mut checked = 0;
    for name in kpbev::eval::DETECTION_NAMES {
        for th in kpbev::eval::DIST_THS {
            let key = kpbev::eval::report::threshold_key(th);
            let theirs = m["label_aps"][name][&key].as_f64().expect("ap");
            assert!((ours.ap(name, th) - theirs).abs() < 1e-6, "{name} AP@{key}: {} vs {theirs}", ours.ap(name, th));
            checked += usize::from(theirs > 0.0);
        }
    }
    assert!(checked >= 4, "APs above 0 compared: {checked}");
    assert!((ours.ap("bicycle", 0.5) - 1.0).abs() < 1e-9, "the rack's bicycles left out");
    assert!((ours.mean_ap - m["mean_ap"].as_f64().expect("mean_ap")).abs() < 1e-6);
    // One sample of the set left out: refused, naming it.
    let mut short = pred.clone();
    let gone = short.results.remove(0).0;
    let e = kpbev::nuscenes_run::evaluate(&nusc, &short, Some("mini_val"), false).unwrap_err();
    assert!(e.contains(&gone) && e.contains("mini_val"), "{e}");
    // The ground truth carries load_gt's velocity and attribute.
    let gt = kpbev::nuscenes_run::ground_truth(&nusc, &tokens).expect("gt");
    let (mut moving, mut named) = (0, 0);
    for (tok, boxes) in &gt.results {
        let (_, pose) = nusc.reference(tok).expect("reference");
        let anns: Vec<_> =
            nusc.boxes(tok, &pose).expect("boxes").into_iter().filter(|b| b.detection_name.is_some()).collect();
        for (g, b) in boxes.iter().zip(&anns) {
            let v = nusc.box_velocity(&b.token).expect("velocity");
            assert_eq!(g.velocity.map(f64::to_bits), [v[0].to_bits(), v[1].to_bits()]);
            let a = nusc.attribute_name(nusc.annotation(&b.token).expect("annotation"));
            assert_eq!(g.attribute_name, a);
            moving += usize::from(v[0].hypot(v[1]) > 0.5);
            named += usize::from(!a.is_empty());
        }
    }
    assert!(moving > 10 && named > 10, "{moving} moving, {named} with an attribute");
    // The mini splits only on a mini version (the devkit's assertion); unknown sets refused.
    let e = kpbev::nuscenes_run::eval_set_tokens(&nusc, Some("val")).unwrap_err();
    assert!(e.contains("mini_train and mini_val"), "{e}");
    std::fs::rename(dir.0.join("v1.0-mini"), dir.0.join("v1.0-trainval")).expect("rename");
    let full = NuScenes::open(&dir.0, "v1.0-trainval").expect("open");
    let e = kpbev::nuscenes_run::eval_set_tokens(&full, Some("mini_val")).unwrap_err();
    assert!(e.contains("v1.0-mini") && e.contains("v1.0-trainval"), "{e}");
}

/// The reader's keyframes drive the detector: every sweep of SPEC 1 lands in the frame's time
/// window, and streaming (only new sweeps, via `Pushed`) gives bit-identical boxes to a fresh
/// detector fed each keyframe's sweeps.
#[test]
fn sim_keyframes_feed_the_detector() {
    use kpbev::model_file::{new_random_model, preset_config, Dtype};
    use kpbev::nuscenes::Pushed;
    use kpbev_core::{Capacities, GridKind, Preset, Size};

    let dir = Scratch::new("sim-detect");
    simulate_with(&dir.0, &SimConfig { scenes: 2, seed: 9, duration_s: 2.0 }).expect("simulate");
    let nusc = NuScenes::open(&dir.0, "v1.0-mini").expect("open");
    let mut cfg = preset_config(Preset::KpbevMs, GridKind::Nuscenes, Size::Compact);
    (cfg.grid.x_min, cfg.grid.x_max, cfg.grid.y_min, cfg.grid.y_max) = (-32.0, 32.0, -32.0, 32.0);
    let model = new_random_model(&cfg, 3, Dtype::F32).expect("model");
    let caps = Capacities { max_sensors: 5, sweeps_per_sensor: 5, max_points_per_sweep: 125, max_detections: 100 };
    let mut stream = crate::common::detector(&model, &caps);
    let mut fresh = crate::common::detector(&model, &caps);
    let mut out_s = crate::common::out_buf(&caps);
    let mut out_f = crate::common::out_buf(&caps);
    let mut pushed = Pushed::default();
    let mut frames = 0;
    for tok in nusc.sample_tokens() {
        let kf = nusc.keyframe(&tok, &SweepOptions::default()).expect("keyframe");
        let (new_scene, new) = pushed.take(&kf);
        if new_scene {
            stream.reset().expect("reset");
        }
        for s in new {
            stream
                .push_sweep(s.sensor, s.timestamp_us, &s.sensor_to_ego, &s.ego_to_world, &s.radar_points())
                .expect("push");
        }
        let ns = stream.detect(kf.timestamp_us, &kf.ego_to_world, &mut out_s).expect("detect");
        let stats = *stream.stats();
        fresh.reset().expect("reset");
        for s in &kf.sweeps {
            fresh
                .push_sweep(s.sensor, s.timestamp_us, &s.sensor_to_ego, &s.ego_to_world, &s.radar_points())
                .expect("push");
        }
        let nf = fresh.detect(kf.timestamp_us, &kf.ego_to_world, &mut out_f).expect("detect");
        let n_points: usize = kf.sweeps.iter().map(|s| s.points.len()).sum();
        assert_eq!(stats.sweeps_used as usize, kf.sweeps.len(), "{tok}: all sweeps in the window");
        assert_eq!(stats.points_in as usize, n_points);
        assert_eq!(fresh.stats().points_in as usize, n_points);
        assert_eq!(crate::common::bits(&out_s[..ns]), crate::common::bits(&out_f[..nf]), "{tok}");
        frames += 1;
    }
    assert_eq!(frames, 2 * 4);
}
