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
    },
    /// Run a model over dataset frames and print the boxes.
    Detect {
        /// The model file (safetensors).
        #[arg(long)]
        model: PathBuf,
        /// Astyx HiRes2019 root (with radar_6455/).
        #[arg(long)]
        astyx: PathBuf,
        /// Frame range `A..B` (B exclusive), e.g. `320..400`.
        #[arg(long, default_value = "0..1")]
        frames: String,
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
        Cmd::Demo { astyx: root } => {
            let root = root.or_else(astyx::default_root).ok_or(
                "the Astyx dataset is absent: pass --astyx DIR (see ../shared/datasets/README.md)".to_string(),
            )?;
            let s = kpbev::demo::run(&root, &kpbev::demo::models_dir(), kpbev::demo::VAL_FRAMES)?;
            print!("{}", kpbev::demo::format(&s));
            Ok(())
        }
        Cmd::Detect { model, astyx: root, frames } => {
            let (a, b) = parse_range(&frames)?;
            let bytes = std::fs::read(&model).map_err(|e| format!("{}: {e}", model.display()))?;
            let caps =
                Capacities { max_sensors: 1, sweeps_per_sensor: 1, max_points_per_sweep: 16384, max_detections: 500 };
            let need = arena_bytes(&bytes, &caps).map_err(|e| format!("{}: {e}", model.display()))?;
            let mut arena = vec![0u8; need];
            let mut det = Detector::new(&bytes, &caps, &mut arena).map_err(|e| format!("{}: {e}", model.display()))?;
            let mut out = vec![Detection::default(); caps.max_detections as usize];
            for id in a..b {
                let pts = astyx::read_points(&root, id).map_err(|e| e.to_string())?;
                det.reset();
                det.push_sweep(0, 0, &Pose::IDENTITY, &Pose::IDENTITY, &pts)
                    .map_err(|e| format!("frame {id:06}: {e}"))?;
                let n = det.detect(0, &Pose::IDENTITY, &mut out).map_err(|e| format!("frame {id:06}: {e}"))?;
                println!("frame {id:06}: {} points, {n} boxes", pts.len());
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
            Ok(())
        }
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
