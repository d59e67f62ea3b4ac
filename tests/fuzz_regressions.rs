//! What the fuzz targets check, in the ordinary test run: every input saved under
//! `fuzz/regressions/<target>/` (crashes found by fuzzing, kept forever) and a few thousand
//! pseudo-random inputs, through the same code as the targets.

use kpbev::fuzz_input::run_calls;
use kpbev::rng::Rng;
use kpbev_core::{arena_bytes, Capacities, Detector};

fn regressions(target: &str) -> Vec<Vec<u8>> {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("fuzz/regressions").join(target);
    let mut v: Vec<_> =
        std::fs::read_dir(&dir).map(|d| d.filter_map(|e| e.ok()).map(|e| e.path()).collect()).unwrap_or_default();
    v.sort();
    v.iter().filter_map(|p| std::fs::read(p).ok()).collect()
}

fn random_inputs(seed: u64, n: usize, max_len: usize) -> Vec<Vec<u8>> {
    let mut r = Rng::new(seed);
    (0..n).map(|_| (0..(r.next_u64() as usize % max_len)).map(|_| r.next_u64() as u8).collect()).collect()
}

#[test]
fn detector_call_sequences_never_panic_and_replay_identically() {
    let mut busy = 0;
    for data in regressions("detector_calls").into_iter().chain(random_inputs(1, 300, 3000)) {
        let a = run_calls(&data);
        assert_eq!(a, run_calls(&data));
        busy += a.iter().filter(|(e, d)| e.is_none() && !d.is_empty()).count();
    }
    if busy == 0 {
        let mut hist = std::collections::BTreeMap::new();
        for data in random_inputs(1, 300, 3000) {
            for (e, d) in run_calls(&data) {
                // The error's kind (its Debug text up to the payload), boxes or none.
                let kind = e.map(|e| format!("{e:?}").split([' ', '{']).next().unwrap_or("").to_string());
                *hist.entry((kind, d.len().min(1))).or_insert(0) += 1;
            }
        }
        eprintln!("status histogram: {hist:?}");
    }
    assert!(busy > 0, "no random sequence ever produced boxes: the decoder is too hostile");
}

#[test]
fn model_parsing_never_panics() {
    let caps = Capacities { max_sensors: 1, sweeps_per_sensor: 1, max_points_per_sweep: 64, max_detections: 16 };
    let mut inputs = regressions("model_parse");
    // Mutations of a real model file.
    let mut r = Rng::new(2);
    for _ in 0..300 {
        let mut m = kpbev::fuzz_input::MODEL.to_vec();
        for _ in 0..1 + r.next_u64() % 4 {
            let i = r.next_u64() as usize % m.len().min(4096);
            m[i] = r.next_u64() as u8;
        }
        inputs.push(m);
    }
    for data in inputs {
        if let Ok(n) = arena_bytes(&data, &caps) {
            let mut arena = vec![0u8; n];
            assert!(Detector::new(&data, &caps, &mut arena).is_ok());
        }
    }
}

#[test]
fn readers_never_panic() {
    for data in regressions("pcd_reader").into_iter().chain(random_inputs(3, 300, 600)) {
        let _ = kpbev::pcd::parse(&data);
    }
    for data in
        regressions("astyx_reader").into_iter().chain(regressions("results_json")).chain(random_inputs(4, 300, 300))
    {
        let text = String::from_utf8_lossy(&data);
        let _ = kpbev::astyx::parse_points(&text);
        let _ = kpbev::astyx::parse_objects(&text);
        if let Ok(s) = kpbev::eval::Submission::from_json(&text) {
            if s.validate(Some(500)).is_ok() {
                let _ = kpbev::eval::evaluate(&s, &s, false);
            }
        }
    }
}
