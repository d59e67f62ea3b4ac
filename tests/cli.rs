//! Every `kpbev` command, run as a user would, on real data (Astyx frames from
//! ../shared/datasets; nuScenes-format data from `kpbev sim`).

use std::io::Read;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};

use crate::common::{astyx_root, dataset};

/// Width, height and RGB bytes of a PNG file.
fn decode_png(path: &Path) -> (usize, usize, Vec<u8>) {
    let dec = png::Decoder::new(std::io::BufReader::new(std::fs::File::open(path).unwrap()));
    let mut reader = dec.read_info().unwrap();
    let mut buf = vec![0; reader.output_buffer_size()];
    let info = reader.next_frame(&mut buf).unwrap();
    assert_eq!(info.color_type, png::ColorType::Rgb);
    buf.truncate(info.buffer_size());
    (info.width as usize, info.height as usize, buf)
}

fn kpbev(args: &[&str]) -> (bool, String, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_kpbev")).args(args).output().expect("run kpbev");
    (
        out.status.success(),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

fn scratch(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("kpbev-cli-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

#[test]
fn model_new_and_info() {
    let d = scratch("model");
    let m = d.join("m.safetensors");
    let (ok, _, err) = kpbev(&[
        "model",
        "new",
        "--preset",
        "kppillarsbev-ms",
        "--grid",
        "astyx",
        "--compact",
        "--seed",
        "3",
        "--out",
        s(&m),
    ]);
    assert!(ok, "{err}");
    let (ok, out, err) = kpbev(&["model", "info", s(&m), "--sensors", "1", "--sweeps", "1", "--points", "1000"]);
    assert!(ok, "{err}");
    assert!(out.contains("\"preset\":\"kppillarsbev-ms\"") || out.contains("kppillarsbev-ms"), "{out}");
    assert!(out.contains("render.3.kpconv.kernel_points"), "{out}");
    let bytes: usize = out
        .lines()
        .find(|l| l.starts_with("arena bytes"))
        .and_then(|l| l.rsplit(' ').next())
        .and_then(|n| n.parse().ok())
        .expect("arena line");
    let model = std::fs::read(&m).unwrap();
    let caps = kpbev_core::Capacities {
        max_sensors: 1,
        sweeps_per_sensor: 1,
        max_points_per_sweep: 1000,
        max_detections: 500,
    };
    assert_eq!(bytes, kpbev_core::arena_bytes(&model, &caps).unwrap());
    // Errors name the file and exit non-zero.
    std::fs::write(d.join("bad.safetensors"), b"not a model").unwrap();
    // With --slots: every CNN op of the plan, one a line, and the slots it uses.
    let (ok, out, err) = kpbev(&["model", "info", s(&m), "--slots"]);
    assert!(ok, "{err}");
    let plan = kpbev_core::plan::Plan::new(kpbev_core::ModelFile::parse(&model).unwrap().config()).unwrap();
    assert!(out.contains(&format!("cnn ops: {}", plan.ops().len())), "{out}");
    assert!(out.contains("backbone.stem.0 "), "{out}");
    assert!(out.contains("heads.0.cls + heads.0.reg"), "{out}");
    assert!(out.contains("StageOut(3)"), "{out}");
    let (ok, _, err) = kpbev(&["model", "info", s(&d.join("bad.safetensors"))]);
    assert!(!ok && err.contains("bad.safetensors"), "{err}");
    let (ok, _, err) = kpbev(&["model", "new", "--preset", "nope", "--grid", "astyx", "--out", s(&d.join("x"))]);
    assert!(!ok && err.contains("unknown preset"), "{err}");
    // --quiet: no chatter, the file still written.
    let q = d.join("q.safetensors");
    let (ok, _, err) =
        kpbev(&["--quiet", "model", "new", "--preset", "pointpillars-ss", "--grid", "astyx", "--out", s(&q)]);
    assert!(ok && err.is_empty() && q.is_file(), "{err}");
}

/// `kpbev model info F | head -1`: a reader that goes away ends the command quietly.
#[test]
fn closed_pipe_is_a_quiet_exit() {
    let m = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/fixtures/model-v1.safetensors");
    for read_first_line in [false, true] {
        let mut child = Command::new(env!("CARGO_BIN_EXE_kpbev"))
            .args(["model", "info", m])
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .expect("run kpbev");
        let mut stdout = child.stdout.take().unwrap();
        if read_first_line {
            let mut b = [0u8; 1];
            while stdout.read(&mut b).unwrap() == 1 && b[0] != b'\n' {}
        }
        drop(stdout);
        let out = child.wait_with_output().unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(!err.contains("panicked") && !err.contains("Broken pipe"), "{err}");
        assert_ne!(out.status.code(), Some(101), "{err}");
    }
}

#[test]
fn detect_writes_its_file_when_the_printout_pipe_closes() {
    let Some(root) = astyx_root() else { return };
    let d = scratch("pipe");
    let m = d.join("m.safetensors");
    let new = ["model", "new", "--preset", "pointpillars-ss", "--grid", "astyx", "--compact", "--out", s(&m)];
    assert!(kpbev(&new).0);
    let pred = d.join("pred.json");
    // Closed before the first frame is printed (`kpbev detect ... | true`).
    let mut child = Command::new(env!("CARGO_BIN_EXE_kpbev"))
        .args(["detect", "--model", s(&m), "--astyx", s(&root), "--frames", "320..323", "--out", s(&pred)])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("run kpbev");
    drop(child.stdout.take());
    let out = child.wait_with_output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{err}");
    let sub = kpbev::eval::Submission::load(&pred).expect("--out written");
    assert_eq!(sub.results.len(), 3);
    // Sample tokens that are not six digits have no ground truth under them: an error, not
    // an AP of 0.
    let text = std::fs::read_to_string(&pred).unwrap().replace("\"000321\"", "\"321\"");
    let bad = d.join("bad.json");
    std::fs::write(&bad, text).unwrap();
    let (ok, _, err) = kpbev(&["eval", "--astyx", s(&root), "--pred", s(&bad), "--out", s(&d.join("r.json"))]);
    assert!(!ok && err.contains("\"321\" is not an Astyx frame id"), "{err}");
}

/// Every subcommand's --help shows an example.
#[test]
fn help_has_examples() {
    for cmd in [
        &["demo"][..],
        &["detect"],
        &["eval"],
        &["bench"],
        &["render"],
        &["sim"],
        &["model", "new"],
        &["model", "info"],
    ] {
        let mut args = cmd.to_vec();
        args.push("--help");
        let (ok, out, err) = kpbev(&args);
        assert!(ok && out.contains("Example:\n  kpbev "), "{cmd:?}: {out}{err}");
    }
}

/// `kpbev detect --astyx DIR` without --frames runs every frame of the folder.
#[test]
fn detect_without_frames_runs_the_whole_folder() {
    let Some(root) = astyx_root() else { return };
    let d = scratch("detect-all");
    let fake = d.join("astyx");
    std::fs::create_dir_all(fake.join("radar_6455")).unwrap();
    for id in ["000320", "000321", "000399"] {
        let f = format!("{id}.txt");
        std::fs::copy(root.join("radar_6455").join(&f), fake.join("radar_6455").join(&f)).unwrap();
    }
    std::fs::write(fake.join("radar_6455/README"), "not a frame").unwrap();
    let m = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/fixtures/model-v1.safetensors");
    let pred = d.join("pred.json");
    let (ok, out, err) = kpbev(&["detect", "--model", m, "--astyx", s(&fake), "--out", s(&pred)]);
    assert!(ok, "{err}");
    let frames: Vec<&str> = out.lines().filter(|l| l.starts_with("frame ")).map(|l| &l[6..12]).collect();
    assert_eq!(frames, ["000320", "000321", "000399"], "{out}");
    let sub = kpbev::eval::Submission::load(&pred).unwrap();
    assert_eq!(sub.results.iter().map(|(t, _)| t.as_str()).collect::<Vec<_>>(), ["000320", "000321", "000399"]);
    // An empty folder is an error that names it.
    let empty = d.join("empty");
    std::fs::create_dir_all(empty.join("radar_6455")).unwrap();
    let (ok, _, err) = kpbev(&["detect", "--model", m, "--astyx", s(&empty)]);
    assert!(!ok && err.contains("radar_6455") && err.contains("no frames"), "{err}");
}

#[test]
fn detect_eval_render_on_astyx() {
    let Some(root) = astyx_root() else { return };
    let d = scratch("astyx");
    let m = d.join("m.safetensors");
    assert!(
        kpbev(&[
            "model",
            "new",
            "--preset",
            "pointpillars-ss",
            "--grid",
            "astyx",
            "--compact",
            "--seed",
            "1",
            "--out",
            s(&m)
        ])
        .0
    );
    let pred = d.join("pred.json");
    let (ok, out, err) =
        kpbev(&["detect", "--model", s(&m), "--astyx", s(&root), "--frames", "320..323", "--out", s(&pred)]);
    assert!(ok, "{err}");
    assert_eq!(out.lines().filter(|l| l.starts_with("frame ")).count(), 3);
    let sub = kpbev::eval::Submission::load(&pred).unwrap();
    assert_eq!(sub.results.iter().map(|(t, _)| t.as_str()).collect::<Vec<_>>(), ["000320", "000321", "000322"]);
    assert!(sub.num_boxes() >= 60);
    // Against the Astyx labels.
    let report = d.join("report.json");
    let png = d.join("pr.png");
    let (ok, out, err) =
        kpbev(&["eval", "--astyx", s(&root), "--pred", s(&pred), "--out", s(&report), "--png", s(&png)]);
    assert!(ok, "{err}");
    assert!(out.contains("car"), "{out}");
    let r: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&report).unwrap()).unwrap();
    for th in ["0.5", "1.0", "2.0", "4.0"] {
        let ap = r["classes"]["car"]["ap"][th].as_f64().unwrap();
        assert!((0.0..=1.0).contains(&ap));
    }
    assert_eq!(&std::fs::read(&png).unwrap()[..8], b"\x89PNG\r\n\x1a\n");
    // The predictions evaluated against themselves: perfect.
    let (ok, _, err) = kpbev(&["eval", "--gt", s(&pred), "--pred", s(&pred), "--no-filter", "--out", s(&report)]);
    assert!(ok, "{err}");
    let r: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&report).unwrap()).unwrap();
    // (The devkit's arithmetic gives 1 + 4e-16 here too.)
    assert!((r["classes"]["car"]["map"].as_f64().unwrap() - 1.0).abs() < 1e-9);
    // Per-stage latency and arena bytes.
    let (ok, out, err) =
        kpbev(&["bench", "--model", s(&m), "--astyx", s(&root), "--frames", "320..323", "--repeat", "2"]);
    assert!(ok, "{err}");
    assert!(out.starts_with("6 frames, arena "), "{out}");
    for row in ["aggregation", "backbone+fpn", "heads", "decode+nms", "total"] {
        assert!(out.lines().any(|l| l.starts_with(row)), "{row} missing in {out}");
    }
    // A BEV picture with predictions and anchors.
    let bev = d.join("bev.png");
    let (ok, _, err) =
        kpbev(&["render", "--astyx", s(&root), "--frame", "321", "--model", s(&m), "--anchors", "2", "--out", s(&bev)]);
    assert!(ok, "{err}");
    // The layout's size, and a legend that is drawn (dark ink in its rectangle).
    let grid = kpbev_core::Config::preset(
        kpbev_core::Preset::PointPillarsSs,
        kpbev_core::GridKind::Astyx,
        kpbev_core::Size::Compact,
    )
    .grid;
    let l = kpbev::render::layout(&grid, 8.0);
    let (w, h, rgb) = decode_png(&bev);
    assert_eq!((w, h), (l.width, l.height));
    let r = l.legend;
    let dark = (r.y..r.y + r.h)
        .flat_map(|y| (r.x..r.x + r.w).map(move |x| (x as usize, y as usize)))
        .filter(|&(x, y)| rgb[(y * w + x) * 3..(y * w + x) * 3 + 3].iter().all(|&c| c < 100))
        .count();
    assert!(dark > 1000, "legend drawn: {dark} dark pixels");
}

#[test]
fn sim_detect_eval_on_nuscenes_format() {
    let d = scratch("sim");
    let data = d.join("data");
    let (ok, _, err) = kpbev(&["sim", "--out", s(&data), "--scenes", "1", "--seed", "5"]);
    assert!(ok, "{err}");
    assert!(data.join("v1.0-mini/sample.json").is_file());
    let m = d.join("m.safetensors");
    assert!(
        kpbev(&[
            "model",
            "new",
            "--preset",
            "pointpillars-ss",
            "--grid",
            "nuscenes",
            "--compact",
            "--seed",
            "1",
            "--out",
            s(&m)
        ])
        .0
    );
    let pred = d.join("pred.json");
    let (ok, out, err) =
        kpbev(&["detect", "--model", s(&m), "--dataroot", s(&data), "--version", "v1.0-mini", "--out", s(&pred)]);
    assert!(ok, "{err}");
    assert!(out.contains("samples"), "{out}");
    let sub = kpbev::eval::Submission::load(&pred).unwrap();
    assert!(sub.results.len() >= 30 && sub.num_boxes() > 20 * sub.results.len());
    assert!(sub.results.iter().all(|(_, b)| b.len() <= 500));
    let report = d.join("report.json");
    let (ok, out, err) =
        kpbev(&["eval", "--dataroot", s(&data), "--version", "v1.0-mini", "--pred", s(&pred), "--out", s(&report)]);
    assert!(ok, "{err}");
    assert!(out.contains("car"), "{out}");
}

#[test]
fn demo_prints_its_summary_and_picture() {
    let Some(_) = astyx_root() else { return };
    let d = scratch("demo");
    let (ok, out, err) = kpbev(&["demo", "--frames", "320..324", "--out-dir", s(&d)]);
    assert!(ok, "{err}");
    for key in ["frames       4", "boxes", "car AP", "arena", "latency ms", "picture"] {
        assert!(out.contains(key), "{key} missing in {out}");
    }
    let shipped = Path::new(env!("CARGO_MANIFEST_DIR")).join("models/astyx-kpbev-ms.safetensors");
    assert_eq!(out.contains("RANDOM"), !shipped.exists(), "{out}");
    assert!(d.join("bev-000320.png").is_file());
    // The PR curves of its evaluation and a contact sheet of its frames (4 frames: 2 rows).
    for key in ["pr curves", "frames sheet"] {
        assert!(out.contains(key), "{key} missing in {out}");
    }
    let (w, h, _) = decode_png(&d.join("pr-curves.png"));
    assert!(w >= 300 && h >= 300);
    let (w, h, _) = decode_png(&d.join("contact-sheet.png"));
    assert!(w >= 3 * 288 && h >= 2 * 288, "{w}x{h}");
}

/// `kpbev bench --backend wgpu`: the GPU phases and per-dispatch table on an adapter; a clear
/// error when none can exist (`WGPU_BACKEND=gl`, a backend this build lacks).
#[cfg(feature = "gpu")]
#[test]
fn bench_on_the_wgpu_backend() {
    let Some(root) = astyx_root() else { return };
    let m = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/fixtures/model-v1.safetensors");
    let args = ["bench", "--model", m, "--astyx", s(&root), "--frames", "320..322", "--backend", "wgpu"];
    let out = Command::new(env!("CARGO_BIN_EXE_kpbev")).args(args).env("WGPU_BACKEND", "gl").output().unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("no GPU adapter"), "{out:?}");
    let (ok, out, err) = kpbev(&args);
    if !ok && err.contains("no GPU adapter") && std::env::var("KPBEV_EXPECT_GPU").as_deref() != Ok("1") {
        eprintln!("skipping the GPU half: {err}");
        return;
    }
    assert!(ok, "{err}");
    assert!(out.starts_with("backend wgpu: "), "{out}");
    for row in ["backbone+fpn", "upload grids", "execute+wait", "readback"] {
        assert!(out.lines().any(|l| l.starts_with(row)), "{row} missing in {out}");
    }
}

/// `kpbev bench --threads 2` splits the convs over two threads; other counts are refused.
#[test]
fn bench_on_two_threads() {
    let Some(root) = astyx_root() else { return };
    let m = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/fixtures/model-v1.safetensors");
    let (ok, out, err) = kpbev(&["bench", "--model", m, "--astyx", s(&root), "--frames", "320..322", "--threads", "2"]);
    assert!(ok, "{err}");
    assert!(out.starts_with("2 frames, arena ") && out.contains("two threads, sparse"), "{out}");
    let (ok, _, err) = kpbev(&["bench", "--model", m, "--astyx", s(&root), "--frames", "320..322", "--threads", "3"]);
    assert!(!ok && err.contains("--threads"), "{err}");
}

/// `kpbev bench --nuscenes-files`: real nuScenes radar files as 5 radars × 5 sweeps, the sweeps
/// it ran written as JSON (what benches/compare.py feeds the reference); too few files is an error.
#[test]
fn bench_on_nuscenes_files() {
    let Some(dir) = dataset("nuscenes-mini-radar-front") else { return };
    let m = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/fixtures/model-v1.safetensors");
    let tmp = std::env::temp_dir().join(format!("kpbev-sweeps-{}.json", std::process::id()));
    let args =
        ["bench", "--model", m, "--nuscenes-files", s(&dir), "--frames", "1..3", "--dense", "--sweeps-json", s(&tmp)];
    let (ok, out, err) = kpbev(&args);
    assert!(ok, "{err}");
    assert!(out.starts_with("2 frames, arena ") && out.contains("one thread, dense"), "{out}");
    let j: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&tmp).unwrap()).unwrap();
    std::fs::remove_file(&tmp).ok();
    let frames = j["frames"].as_array().unwrap();
    assert_eq!(frames.len(), 2);
    let files = kpbev::nuscenes::rig::files(&dir).unwrap();
    for (f, frame) in frames.iter().enumerate() {
        let sweeps = frame["sweeps"].as_array().unwrap();
        assert_eq!(sweeps.len(), 25);
        for (k, sw) in sweeps.iter().enumerate() {
            assert_eq!(sw["sensor"].as_u64().unwrap() as usize, k / 5);
            let dt = frame["timestamp_us"].as_u64().unwrap() - sw["timestamp_us"].as_u64().unwrap();
            assert_eq!(dt, (4 - k as u64 % 5) * kpbev::nuscenes::rig::SWEEP_INTERVAL_US);
            // The points are the file's, through the devkit's default filters.
            let want: Vec<_> = kpbev::pcd::read(&files[(f + 1) * 25 + k])
                .unwrap()
                .iter()
                .filter(|p| p.passes_default_filters())
                .map(|p| p.radar_point())
                .collect();
            let got = sw["points"].as_array().unwrap();
            assert!(!want.is_empty() && got.len() == want.len().min(125));
            for (g, w) in got.iter().zip(&want) {
                assert_eq!(g[0].as_f64().unwrap() as f32, w.x);
                assert_eq!(g[2].as_f64().unwrap() as f32, w.v_r);
            }
        }
    }
    let n = files.len() / 25;
    let (ok, _, err) =
        kpbev(&["bench", "--model", m, "--nuscenes-files", s(&dir), "--frames", &format!("0..{}", n + 1)]);
    assert!(!ok && err.contains(&format!("frame {n} needs files")), "{err}");
}
