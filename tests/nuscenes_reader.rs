//! The nuScenes reader against the devkit: every real radar PCD in `../shared/datasets` parses
//! to the same points as `RadarPointCloud.from_file` (all fields; default, disabled and no
//! filters), via `tests/devkit/pcd_dump.py` in the devkit venv (`scripts/devkit-venv.sh`).

use std::path::{Path, PathBuf};
use std::process::Command;

use kpbev::nuscenes::Filters;
use kpbev::pcd::{self, PcdPoint};
use serde_json::Value;

use crate::common::{dataset, require};

/// The devkit venv's python with `nuscenes` importable; absent, it goes through
/// [`require`] (a skip saying why, or under CI a failure).
pub fn devkit_python() -> Option<PathBuf> {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let py = root.join(".venv/bin/python");
    let ok = py.is_file()
        && Command::new(&py)
            .args(["-c", "import nuscenes.eval.detection.evaluate"])
            .output()
            .is_ok_and(|o| o.status.success());
    let what = format!("{} with nuscenes-devkit (run scripts/devkit-venv.sh)", py.display());
    require(ok.then_some(py), &what)
}

/// Runs a helper of `tests/devkit` with the devkit's python; panics with its stderr on failure.
pub fn run_devkit(py: &Path, script: &str, args: &[&std::ffi::OsStr]) {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/devkit").join(script);
    let out = Command::new(py).arg(&path).args(args).output().expect("run python");
    assert!(out.status.success(), "{script} failed:\n{}", String::from_utf8_lossy(&out.stderr));
}

/// A scratch folder under the target dir, removed on drop.
pub struct Scratch(pub PathBuf);

impl Scratch {
    pub fn new(name: &str) -> Scratch {
        let p = Path::new(env!("CARGO_TARGET_TMPDIR")).join(format!("{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&p);
        std::fs::create_dir_all(&p).expect("scratch dir");
        Scratch(p)
    }
}

impl Drop for Scratch {
    fn drop(&mut self) {
        if std::env::var_os("KPBEV_KEEP_SCRATCH").is_some() {
            eprintln!("keeping {}", self.0.display());
            return;
        }
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

/// The two folders of real nuScenes radar files (`nuscenes-mini-radar-front`,
/// `nuscenes-radar-misc` of the datasets folder), or None when one is absent (see [`dataset`]).
fn radar_dirs() -> Option<[PathBuf; 2]> {
    Some([dataset("nuscenes-mini-radar-front")?, dataset("nuscenes-radar-misc")?])
}

/// The 18 fields of a point as the devkit's float64 row holds them.
pub fn fields(p: &PcdPoint) -> [f64; 18] {
    [
        p.x as f64,
        p.y as f64,
        p.z as f64,
        p.dyn_prop as f64,
        p.id as f64,
        p.rcs as f64,
        p.vx as f64,
        p.vy as f64,
        p.vx_comp as f64,
        p.vy_comp as f64,
        p.is_quality_valid as f64,
        p.ambig_state as f64,
        p.x_rms as f64,
        p.y_rms as f64,
        p.invalid_state as f64,
        p.pdh0 as f64,
        p.vx_rms as f64,
        p.vy_rms as f64,
    ]
}

/// A JSON row of numbers (null = NaN).
pub fn row(v: &Value) -> Vec<f64> {
    v.as_array().expect("row").iter().map(|x| x.as_f64().unwrap_or(f64::NAN)).collect()
}

fn same(a: f64, b: f64) -> bool {
    a == b || (a.is_nan() && b.is_nan())
}

#[test]
fn real_pcds_match_devkit_from_file() {
    let Some(dirs) = radar_dirs() else { return };
    let mut files: Vec<PathBuf> = Vec::new();
    for dir in &dirs {
        for e in std::fs::read_dir(dir).expect("read dir") {
            let p = e.expect("entry").path();
            if p.extension().is_some_and(|x| x == "pcd") {
                files.push(p);
            }
        }
    }
    files.sort();
    assert_eq!(files.len(), 407, "404 + 3 nuScenes radar files expected");
    // Every file parses, with the counts the datasets README states.
    let mut n_all = 0;
    let mut n_default = 0;
    for f in &files {
        let pts = pcd::read(f).expect("parse");
        assert!((1..=125).contains(&pts.len()), "{}: {} points", f.display(), pts.len());
        n_all += pts.len();
        n_default += pts.iter().filter(|p| Filters::Default.keeps(p)).count();
    }
    eprintln!("{} files: {n_all} points, {n_default} with the default filters", files.len());

    let Some(py) = devkit_python() else { return };
    let scratch = Scratch::new("pcd-dump");
    let out = scratch.0.join("dump.json");
    let mut args: Vec<&std::ffi::OsStr> = vec![out.as_os_str()];
    args.extend(files.iter().map(|f| f.as_os_str()));
    run_devkit(&py, "pcd_dump.py", &args);
    let dump: Value = serde_json::from_str(&std::fs::read_to_string(&out).expect("dump")).expect("json");
    let mut matched = 0;
    let mut max_vr_dev = 0.0f64;
    for f in &files {
        let d = &dump[f.to_str().expect("utf-8 path")];
        let pts = pcd::read(f).expect("parse");
        for (key, filt) in [("all", Filters::All), ("default", Filters::Default), ("disabled", Filters::Disabled)] {
            let mine: Vec<&PcdPoint> = pts.iter().filter(|p| filt.keeps(p)).collect();
            let theirs = d[key].as_array().expect(key);
            assert_eq!(mine.len(), theirs.len(), "{} {key}: point count", f.display());
            for (i, (p, t)) in mine.iter().zip(theirs).enumerate() {
                let (a, b) = (fields(p), row(t));
                assert!(a.iter().zip(&b).all(|(x, y)| same(*x, *y)), "{} {key} point {i}: {a:?} vs {b:?}", f.display());
            }
        }
        for (p, v) in pts.iter().zip(d["v_r"].as_array().expect("v_r")) {
            let v = v.as_f64().expect("v_r");
            let dev = (p.radial_velocity() as f64 - v).abs();
            max_vr_dev = max_vr_dev.max(dev);
            assert!(dev <= 1e-5 * v.abs().max(1.0), "{}: v_r {} vs {v}", f.display(), p.radial_velocity());
        }
        matched += 1;
    }
    eprintln!(
        "{matched} of {} PCDs match the devkit exactly (3 filter settings); max |v_r − devkit| {max_vr_dev:.2e}",
        files.len()
    );
    assert_eq!(matched, files.len());
}

/// The simulator's PCD writer reproduces every real file byte for byte from its points.
#[test]
fn pcd_writer_reproduces_real_files() {
    let Some(dirs) = radar_dirs() else { return };
    let mut n = 0;
    for dir in &dirs {
        for e in std::fs::read_dir(dir).expect("read dir") {
            let p = e.expect("entry").path();
            if p.extension().is_some_and(|x| x == "pcd") {
                let bytes = std::fs::read(&p).expect("read");
                let pts = pcd::parse(&bytes).expect("parse");
                let mine = kpbev::sim::writer::pcd_bytes(&pts);
                let first = mine.iter().zip(&bytes).position(|(a, b)| a != b);
                assert!(
                    mine == bytes,
                    "{}: {} vs {} bytes, first difference at {first:?}",
                    p.display(),
                    mine.len(),
                    bytes.len()
                );
                n += 1;
            }
        }
    }
    eprintln!("{n} real PCDs rewritten byte-identically");
    assert_eq!(n, 407);
}
