//! The evaluator against the official nuScenes devkit: `tests/devkit/crosscheck.py` (run with
//! the venv of `scripts/devkit-venv.sh`) writes seeded random GT / prediction sets and the APs
//! that the devkit's `filter_eval_boxes`, `accumulate` and `calc_ap` give for them; every AP,
//! class mAP, mean AP and 101-point precision value of `kpbev::eval` must agree to 1e-6
//! (in practice they are bit-identical). Skips, saying why, when `.venv` is absent, except
//! under CI (`CI` set), where that is a failure.

use std::path::{Path, PathBuf};
use std::process::Command;

use kpbev::eval::{evaluate, Report, Submission, Variant, DETECTION_NAMES};
use serde_json::Value;

const SETS: usize = 60;
const SEED: u64 = 2024;
const TOL: f64 = 1e-6;

fn venv_python() -> Option<PathBuf> {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let py = root.join(".venv/bin/python");
    let what = format!("{} (run `bash scripts/devkit-venv.sh`)", py.display());
    crate::common::require(py.exists().then_some(py), &what)
}

/// Running comparison statistics.
#[derive(Default)]
struct Stats {
    compared: usize,
    bit_equal: usize,
    max_abs: f64,
    failures: Vec<String>,
}

impl Stats {
    fn check(&mut self, what: &str, ours: f64, devkit: f64) {
        self.compared += 1;
        if ours.to_bits() == devkit.to_bits() {
            self.bit_equal += 1;
        }
        let d = (ours - devkit).abs();
        if d > self.max_abs || d.is_nan() {
            self.max_abs = if d.is_nan() { f64::INFINITY } else { d };
        }
        let ok = d <= TOL; // false for NaN
        if !ok && self.failures.len() < 20 {
            self.failures.push(format!("{what}: kpbev {ours:e}, devkit {devkit:e}"));
        }
    }
}

/// The class table of a report variant (classes absent from the report have AP 0, as in the
/// devkit, which evaluates all ten).
fn ap_of(v: &Variant, class: &str, th: &str) -> f64 {
    v.classes.get(class).and_then(|c| c.ap.get(th)).copied().unwrap_or(0.0)
}

fn compare_variant(stats: &mut Stats, set: &str, mode: &str, ours: &Variant, want: &Value) {
    for class in DETECTION_NAMES {
        for (th, ap) in want["ap"][class].as_object().expect("ap object") {
            stats.check(&format!("{set} {mode} {class} AP@{th}"), ap_of(ours, class, th), ap.as_f64().unwrap());
        }
        let map = ours.classes.get(class).map_or(0.0, |c| c.map);
        stats.check(&format!("{set} {mode} {class} mAP"), map, want["map"][class].as_f64().unwrap());
    }
    stats.check(&format!("{set} {mode} mean AP"), ours.mean_ap, want["mean_ap"].as_f64().unwrap());
    if let Some(prec) = want.get("precision").and_then(Value::as_object) {
        for (class, by_th) in prec {
            for (th, curve) in by_th.as_object().unwrap() {
                let mine = &ours.classes[class].curves[th].precision;
                let theirs = curve.as_array().unwrap();
                assert_eq!(mine.len(), theirs.len(), "{set} {class} {th}: curve length");
                for (i, (a, b)) in mine.iter().zip(theirs).enumerate() {
                    stats.check(&format!("{set} {mode} {class} P@{th}[{i}]"), *a, b.as_f64().unwrap());
                }
            }
        }
    }
}

fn main_variant(r: &Report) -> Variant {
    Variant { classes: r.classes.clone(), mean_ap: r.mean_ap }
}

#[test]
fn agrees_with_the_nuscenes_devkit() {
    let Some(python) = venv_python() else { return };
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let dir = std::env::temp_dir().join(format!("kpbev-devkit-crosscheck-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let status = Command::new(&python)
        .arg(root.join("tests/devkit/crosscheck.py"))
        .args(["--out".as_ref(), dir.as_os_str()])
        .args(["--sets", &SETS.to_string(), "--seed", &SEED.to_string()])
        .status()
        .expect("run crosscheck.py");
    assert!(status.success(), "crosscheck.py failed: {status}");
    let expected: Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("expected.json")).expect("expected.json")).unwrap();
    let sets = expected["sets"].as_object().expect("sets");
    assert_eq!(sets.len(), SETS);

    let mut stats = Stats::default();
    let mut radar_sets = 0;
    for (name, want) in sets {
        let gt = Submission::load(&dir.join(name).join("gt.json")).unwrap();
        let pred = Submission::load(&dir.join(name).join("pred.json")).unwrap();
        gt.validate(None).unwrap();
        pred.validate(Some(kpbev::eval::MAX_BOXES_PER_SAMPLE)).unwrap();
        let filtered = evaluate(&gt, &pred, false);
        compare_variant(&mut stats, name, "filtered", &main_variant(&filtered), &want["filtered"]);
        let unfiltered = evaluate(&gt, &pred, true);
        compare_variant(&mut stats, name, "no_filter", &main_variant(&unfiltered), &want["no_filter"]);
        match (&filtered.radar_only, want["radar_only"].is_null()) {
            (Some(r), false) => {
                radar_sets += 1;
                compare_variant(&mut stats, name, "radar_only", r, &want["radar_only"]);
            }
            (None, true) => {}
            (ours, _) => panic!("{name}: radar-only variant present in kpbev: {}", ours.is_some()),
        }
    }
    eprintln!(
        "eval_devkit: {SETS} sets ({radar_sets} with the radar-only variant) against nuscenes-devkit {} / numpy {}: \
         {} values compared, {} bit-identical, max |delta| {:e}",
        expected["devkit_version"].as_str().unwrap_or("?"),
        expected["numpy_version"].as_str().unwrap_or("?"),
        stats.compared,
        stats.bit_equal,
        stats.max_abs
    );
    assert!(stats.failures.is_empty(), "disagreements with the devkit:\n{}", stats.failures.join("\n"));
    assert!(stats.compared > 10_000, "too few comparisons: {}", stats.compared);
    let _ = std::fs::remove_dir_all(&dir);
}
