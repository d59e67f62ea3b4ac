//! The `kpbev` command line.

use std::path::PathBuf;
use std::process::ExitCode;

use clap::{Parser, Subcommand, ValueEnum};
use kpbev::astyx;
use kpbev::model_file::{new_random_model, preset_config, Dtype};
use kpbev_core::{arena_bytes, Capacities, Detection, Detector, GridKind, Pose, Preset, Size};

#[derive(Parser)]
#[command(name = "kpbev", version, about = "Radar object detection with the KPPillarsBEV family")]
struct Cli {
    #[command(subcommand)]
    cmd: Cmd,
}

#[derive(Subcommand)]
enum Cmd {
    /// Model files: make a random-weight one, or describe one.
    Model {
        #[command(subcommand)]
        cmd: ModelCmd,
    },
    /// The main job: a model over the 80 Astyx validation frames, with a summary.
    Demo {
        /// Astyx HiRes2019 root (default: ../shared/datasets/astyx-hires2019).
        #[arg(long)]
        astyx: Option<PathBuf>,
        /// Where the BEV picture goes.
        #[arg(long, default_value = "demo-out")]
        out_dir: PathBuf,
        /// Astyx frames to run (default: the 80 validation frames).
        #[arg(long, default_value = "320..400")]
        frames: String,
    },
    /// Run a model over dataset frames and print the boxes.
    Detect {
        /// The model file (safetensors).
        #[arg(long)]
        model: PathBuf,
        /// Astyx HiRes2019 root (with radar_6455/).
        #[arg(long, required_unless_present = "dataroot", conflicts_with = "dataroot")]
        astyx: Option<PathBuf>,
        /// nuScenes dataset root (with <version>/*.json, samples/, sweeps/).
        #[arg(long, requires = "version")]
        dataroot: Option<PathBuf>,
        /// nuScenes version, e.g. v1.0-mini.
        #[arg(long)]
        version: Option<String>,
        /// nuScenes: keep every radar point (the devkit's disable_filters()).
        #[arg(long)]
        no_radar_filters: bool,
        /// Frame range `A..B` (B exclusive), e.g. `320..400`.
        #[arg(long, default_value = "0..1")]
        frames: String,
        /// Write the boxes as a nuScenes results JSON (sample token = 6-digit frame id).
        #[arg(long)]
        out: Option<PathBuf>,
    },
    /// A bird's-eye-view PNG of one Astyx frame: points, labels, and a model's boxes.
    Render {
        #[arg(long)]
        astyx: PathBuf,
        #[arg(long)]
        frame: u32,
        /// Draw this model's predictions (dashed, with scores).
        #[arg(long)]
        model: Option<PathBuf>,
        /// Also draw the anchors (non-empty cell centres) of this many scales.
        #[arg(long, default_value_t = 0)]
        anchors: usize,
        /// Draw only predictions with at least this score.
        #[arg(long, default_value_t = 0.0)]
        min_score: f32,
        #[arg(long, default_value = "bev.png")]
        out: PathBuf,
    },
    /// nuScenes detection AP (the devkit's metric) of a results file.
    Eval {
        /// Ground truth in the results layout (may carry ego_translation and num_pts).
        #[arg(long, conflicts_with = "astyx")]
        gt: Option<PathBuf>,
        /// Astyx HiRes2019 root: ground truth from its labels (Car -> car, within the grid),
        /// for the frames the predictions name.
        #[arg(long)]
        astyx: Option<PathBuf>,
        /// nuScenes dataset root: ground truth of the samples the predictions name.
        #[arg(long, requires = "version", conflicts_with_all = ["gt", "astyx"])]
        dataroot: Option<PathBuf>,
        #[arg(long)]
        version: Option<String>,
        /// Predictions (results layout).
        #[arg(long)]
        pred: PathBuf,
        /// Skip the range and empty-box filters.
        #[arg(long)]
        no_filter: bool,
        /// REPORT.json to write.
        #[arg(long, default_value = "report.json")]
        out: PathBuf,
        /// PR-curve PNG to write.
        #[arg(long)]
        png: Option<PathBuf>,
    },
    /// Per-stage latency (p50 / p99 / max) of a model over a sequence of Astyx frames, and its
    /// arena bytes.
    Bench {
        #[arg(long)]
        model: PathBuf,
        #[arg(long)]
        astyx: Option<PathBuf>,
        /// Frame range `A..B`, run in order (repeated with --repeat).
        #[arg(long, default_value = "320..400")]
        frames: String,
        #[arg(long, default_value_t = 1)]
        repeat: u32,
        /// Where the CNN runs: `cpu` (the core) or `wgpu` (kpbev-gpu; WGPU_BACKEND and
        /// WGPU_ADAPTER_NAME pick the adapter).
        #[arg(long, value_enum, default_value_t = kpbev::bench::Backend::Cpu)]
        backend: kpbev::bench::Backend,
        /// First measure this machine's f32 FMA peak (this build, `--threads` threads; ~1 s).
        #[arg(long)]
        peak: bool,
        /// 1, or 2: the convs and the point loops split over two threads (same results).
        #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u32).range(1..=2))]
        threads: u32,
        /// Compute every cell of every conv (the default skips the background: same results).
        #[arg(long)]
        dense: bool,
        /// Run nuScenes radar files of this directory as 5 radars × 5 sweeps, 25 files a frame
        /// in name order (`--frames` counts those frames), instead of Astyx.
        #[arg(long)]
        nuscenes_files: Option<PathBuf>,
        /// Also write the sweeps it ran (mountings, times, points) as JSON, for another
        /// implementation to run the same frames (benches/compare.py).
        #[arg(long)]
        sweeps_json: Option<PathBuf>,
    },
    /// Write a synthetic dataset in the nuScenes v1.0-mini layout (no licence attached).
    Sim {
        #[arg(long)]
        out: PathBuf,
        #[arg(long, default_value_t = 2)]
        scenes: usize,
        #[arg(long, default_value_t = 0)]
        seed: u64,
    },
}

#[derive(Clone, Copy, ValueEnum)]
enum GridArg {
    Astyx,
    Nuscenes,
}

#[derive(Subcommand)]
enum ModelCmd {
    /// Write a model with deterministic random weights (for tests and demos, not detection).
    New {
        #[arg(long)]
        preset: String,
        #[arg(long, value_enum)]
        grid: GridArg,
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Basic-block backbone instead of the paper's bottlenecks.
        #[arg(long)]
        compact: bool,
        /// Store the weights as f16.
        #[arg(long)]
        f16: bool,
        #[arg(long)]
        out: PathBuf,
    },
    /// Print a model's config, tensors and arena size.
    Info {
        file: PathBuf,
        #[arg(long, default_value_t = 5)]
        sensors: u32,
        #[arg(long, default_value_t = 5)]
        sweeps: u32,
        #[arg(long, default_value_t = 200)]
        points: u32,
    },
}

fn parse_range(s: &str) -> Result<(u32, u32), String> {
    let (a, b) = s.split_once("..").ok_or_else(|| format!("frame range {s:?} is not A..B"))?;
    let a: u32 = a.parse().map_err(|_| format!("bad frame {a:?}"))?;
    let b: u32 = b.parse().map_err(|_| format!("bad frame {b:?}"))?;
    if b <= a {
        return Err(format!("empty frame range {s:?}"));
    }
    Ok((a, b))
}

fn run(cli: Cli) -> Result<(), String> {
    match cli.cmd {
        Cmd::Model { cmd: ModelCmd::New { preset, grid, seed, compact, f16, out } } => {
            let p = Preset::from_name(&preset).ok_or_else(|| {
                let names: Vec<&str> = Preset::ALL.iter().map(|p| p.name()).collect();
                format!("unknown preset {preset:?}; one of {}", names.join(", "))
            })?;
            let grid = match grid {
                GridArg::Astyx => GridKind::Astyx,
                GridArg::Nuscenes => GridKind::Nuscenes,
            };
            let cfg = preset_config(p, grid, if compact { Size::Compact } else { Size::Paper });
            let bytes =
                new_random_model(&cfg, seed, if f16 { Dtype::F16 } else { Dtype::F32 }).map_err(|e| e.to_string())?;
            std::fs::write(&out, &bytes).map_err(|e| format!("{}: {e}", out.display()))?;
            eprintln!("wrote {} ({} bytes): {} random weights, seed {seed}", out.display(), bytes.len(), p.name());
            Ok(())
        }
        Cmd::Model { cmd: ModelCmd::Info { file, sensors, sweeps, points } } => {
            let bytes = std::fs::read(&file).map_err(|e| format!("{}: {e}", file.display()))?;
            let caps = Capacities {
                max_sensors: sensors,
                sweeps_per_sensor: sweeps,
                max_points_per_sweep: points,
                max_detections: 500,
            };
            let need = arena_bytes(&bytes, &caps).map_err(|e| format!("{}: {e}", file.display()))?;
            let st = kpbev_core::model::safetensors::SafeTensors::parse(&bytes).map_err(|e| e.to_string())?;
            let cfg_text = st
                .metadata("kpbev.config")
                .and_then(|d| d.root())
                .map(|_| ())
                .map(|_| {
                    let mut arena = vec![0u8; need];
                    Detector::new(&bytes, &caps, &mut arena).map(|d| kpbev::model_file::config_json(d.config()))
                })
                .transpose()
                .map_err(|e| e.to_string())?
                .unwrap_or_default();
            println!("config: {cfg_text}");
            println!("tensors: {}", st.len());
            for i in 0..st.len() {
                if let Some((k, t)) = st.tensor_at(i) {
                    let mut buf = [0u8; 128];
                    let n = k.copy_str(&mut buf).unwrap_or(0);
                    println!("  {} {:?} {:?}", String::from_utf8_lossy(&buf[..n]), t.dtype, t.shape());
                }
            }
            println!("arena bytes for {sensors} sensors x {sweeps} sweeps x {points} points, 500 detections: {need}");
            Ok(())
        }
        Cmd::Demo { astyx: root, out_dir, frames } => {
            let s = match root.or_else(astyx::default_root) {
                Some(root) => {
                    let (a, b) = parse_range(&frames)?;
                    kpbev::demo::run(&root, &kpbev::demo::models_dir(), a..b, Some(&out_dir))?
                }
                None => {
                    eprintln!("the Astyx dataset is absent (../shared/datasets): running on a simulated scene instead");
                    kpbev::demo::run_simulated(&out_dir)?
                }
            };
            print!("{}", kpbev::demo::format(&s));
            Ok(())
        }
        Cmd::Render { astyx: root, frame, model, anchors, min_score, out } => {
            let pts = astyx::read_points(&root, frame).map_err(|e| e.to_string())?;
            let gt = kpbev::demo::astyx_draw_boxes(&root, frame)?;
            let (grid, preds) = match model {
                Some(m) => {
                    let bytes = std::fs::read(&m).map_err(|e| format!("{}: {e}", m.display()))?;
                    kpbev::demo::predict_frame(&bytes, &pts)?
                }
                None => (kpbev_core::Config::preset(Preset::KpbevMs, GridKind::Astyx, Size::Paper).grid, Vec::new()),
            };
            let preds: Vec<_> = preds.into_iter().filter(|(_, s)| *s >= min_score).collect();
            let scene = kpbev::render::Scene {
                grid,
                points: &pts,
                ground_truth: &gt,
                predictions: &preds,
                anchor_scales: anchors,
                scale: 8.0,
            };
            let png = kpbev::canvas::encode_png(&kpbev::render::render(&scene))?;
            std::fs::write(&out, png).map_err(|e| format!("{}: {e}", out.display()))?;
            eprintln!("wrote {}", out.display());
            Ok(())
        }
        Cmd::Bench {
            model,
            astyx: root,
            frames,
            repeat,
            backend,
            peak,
            threads,
            dense,
            nuscenes_files,
            sweeps_json,
        } => {
            let (a, b) = parse_range(&frames)?;
            let input = match nuscenes_files {
                Some(dir) => kpbev::bench::Input::nuscenes_files(&dir, a..b)?,
                None => {
                    let root =
                        root.or_else(astyx::default_root).ok_or("the Astyx dataset is absent: pass --astyx DIR")?;
                    kpbev::bench::Input::astyx(&root, a..b)?
                }
            };
            if let Some(path) = sweeps_json {
                let json =
                    serde_json::to_string(&serde_json::json!({ "frames": input.frames })).map_err(|e| e.to_string())?;
                std::fs::write(&path, json).map_err(|e| format!("{}: {e}", path.display()))?;
            }
            let bytes = std::fs::read(&model).map_err(|e| format!("{}: {e}", model.display()))?;
            if peak {
                print!("{}", kpbev::peak::report(threads as usize, 1.0));
            }
            let o = kpbev::bench::Options { repeat: repeat.max(1), backend, two_threads: threads == 2, dense };
            let r = kpbev::bench::bench(&bytes, &input, o)?;
            print!("{r}");
            Ok(())
        }
        Cmd::Sim { out, scenes, seed } => {
            let s = kpbev::sim::simulate_with(&out, &kpbev::sim::SimConfig::new(scenes, seed))?;
            eprintln!(
                "wrote {}: {} scenes, {} samples, {} radar files, {} annotations, {} radar points",
                out.display(),
                s.scenes,
                s.samples,
                s.radar_files,
                s.annotations,
                s.radar_points
            );
            Ok(())
        }
        Cmd::Eval { gt, astyx: root, dataroot, version, pred, no_filter, out, png } => {
            let report = match (gt, root) {
                (None, None) if dataroot.is_some() => {
                    let (dataroot, version) = (dataroot.unwrap_or_default(), version.unwrap_or_default());
                    let nusc = kpbev::nuscenes_run::open(&dataroot, &version)?;
                    let p = kpbev::eval::Submission::load(&pred)?;
                    p.validate(Some(kpbev::eval::MAX_BOXES_PER_SAMPLE))
                        .map_err(|e| format!("{}: {e}", pred.display()))?;
                    let tokens: Vec<String> = p.results.iter().map(|(t, _)| t.clone()).collect();
                    let gt = kpbev::nuscenes_run::ground_truth(&nusc, &tokens)?;
                    let r = kpbev::eval::evaluate(&gt, &p, no_filter);
                    std::fs::write(&out, r.to_json_pretty() + "\n").map_err(|e| format!("{}: {e}", out.display()))?;
                    if let Some(png) = png {
                        kpbev::eval::plot::write_png(&r, &png)?;
                    }
                    r
                }
                (Some(gt), None) => kpbev::eval::eval_files(&gt, &pred, no_filter, &out, png.as_deref())?,
                (None, Some(root)) => {
                    let p = kpbev::eval::Submission::load(&pred)?;
                    p.validate(Some(kpbev::eval::MAX_BOXES_PER_SAMPLE))
                        .map_err(|e| format!("{}: {e}", pred.display()))?;
                    let mut gt = kpbev::eval::Submission::default();
                    for (token, _) in &p.results {
                        let id: u32 =
                            token.parse().map_err(|_| format!("sample token {token:?} is not an Astyx frame id"))?;
                        let one = kpbev::results::astyx_ground_truth(&root, id..id + 1, ASTYX_EXTENT)?;
                        gt.results.extend(one.results);
                    }
                    let cfg = kpbev::eval::EvalConfig {
                        class_range: None,
                        drop_empty: false,
                        ..kpbev::eval::EvalConfig::detection_cvpr_2019(true)
                    };
                    let r = kpbev::eval::evaluate_with(&gt, &p, &cfg);
                    std::fs::write(&out, r.to_json_pretty() + "\n").map_err(|e| format!("{}: {e}", out.display()))?;
                    if let Some(png) = png {
                        kpbev::eval::plot::write_png(&r, &png)?;
                    }
                    r
                }
                _ => return Err("give --gt GT.json or --astyx DIR".into()),
            };
            print_report(&report);
            Ok(())
        }
        Cmd::Detect {
            model, astyx: None, dataroot: Some(dataroot), version, no_radar_filters, out: results, ..
        } => {
            let bytes = std::fs::read(&model).map_err(|e| format!("{}: {e}", model.display()))?;
            let nusc = kpbev::nuscenes_run::open(&dataroot, version.as_deref().unwrap_or_default())?;
            let filters =
                if no_radar_filters { kpbev::nuscenes::Filters::Disabled } else { kpbev::nuscenes::Filters::Default };
            let sub = kpbev::nuscenes_run::detect(&bytes, &nusc, filters)?;
            println!("{} samples, {} boxes", sub.results.len(), sub.num_boxes());
            let path = results.unwrap_or_else(|| PathBuf::from("pred.json"));
            sub.save(&path)?;
            eprintln!("wrote {}", path.display());
            Ok(())
        }
        Cmd::Detect { model, astyx, frames, out: results, .. } => {
            let root = astyx.ok_or("give --astyx DIR or --dataroot D --version V")?;
            let (a, b) = parse_range(&frames)?;
            let bytes = std::fs::read(&model).map_err(|e| format!("{}: {e}", model.display()))?;
            let caps =
                Capacities { max_sensors: 1, sweeps_per_sensor: 1, max_points_per_sweep: 16384, max_detections: 500 };
            let need = arena_bytes(&bytes, &caps).map_err(|e| format!("{}: {e}", model.display()))?;
            let mut arena = vec![0u8; need];
            let mut det = Detector::new(&bytes, &caps, &mut arena).map_err(|e| format!("{}: {e}", model.display()))?;
            let mut out = vec![Detection::default(); caps.max_detections as usize];
            let mut sub = kpbev::eval::Submission::default();
            for id in a..b {
                let pts = astyx::read_points(&root, id).map_err(|e| e.to_string())?;
                det.reset();
                det.push_sweep(0, 0, &Pose::IDENTITY, &Pose::IDENTITY, &pts)
                    .map_err(|e| format!("frame {id:06}: {e}"))?;
                let n = det.detect(0, &Pose::IDENTITY, &mut out).map_err(|e| format!("frame {id:06}: {e}"))?;
                println!("frame {id:06}: {} points, {n} boxes", pts.len());
                let token = kpbev::results::astyx_token(id);
                let boxes = out[..n]
                    .iter()
                    .map(|d| {
                        kpbev::results::to_box(&token, d, det.class_name(d.class_id).unwrap_or("car"), &Pose::IDENTITY)
                    })
                    .collect();
                sub.add_boxes(&token, boxes);
                for d in &out[..n] {
                    println!(
                        "  {:<8} score {:.3}  x {:7.2}  y {:7.2}  yaw {:6.3}  l {:5.2}  w {:5.2}",
                        det.class_name(d.class_id).unwrap_or("?"),
                        d.score,
                        d.x,
                        d.y,
                        d.yaw,
                        d.length,
                        d.width
                    );
                }
            }
            if let Some(path) = results {
                sub.save(&path)?;
                eprintln!("wrote {}", path.display());
            }
            Ok(())
        }
    }
}

/// The Astyx grid extent `[x_min, x_max, y_min, y_max]` (SPEC 2).
const ASTYX_EXTENT: [f32; 4] = [0.0, 96.0, -48.0, 48.0];

fn print_report(r: &kpbev::eval::Report) {
    println!("{:<22} {:>7} {:>7} {:>7} {:>7} {:>7}", "class", "AP0.5", "AP1.0", "AP2.0", "AP4.0", "mAP");
    for (name, _) in r.classes.iter() {
        println!(
            "{:<22} {:>7.4} {:>7.4} {:>7.4} {:>7.4} {:>7.4}",
            name,
            r.ap(name, 0.5),
            r.ap(name, 1.0),
            r.ap(name, 2.0),
            r.ap(name, 4.0),
            r.map(name)
        );
    }
}

fn main() -> ExitCode {
    match run(Cli::parse()) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("kpbev: {e}");
            ExitCode::FAILURE
        }
    }
}
