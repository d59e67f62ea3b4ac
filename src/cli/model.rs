//! `kpbev model new|info`: a model file with deterministic random weights, or what one holds.

use std::io::Write;
use std::path::PathBuf;

use anyhow::{Context, Result};
use clap::{Subcommand, ValueEnum};
use kpbev::model_file::{config_json, new_random_model, preset_config, Dtype};
use kpbev_core::internal::arena::Sizes;
use kpbev_core::internal::pool::Placement;
use kpbev_core::plan::{Op, Plan, Slot};
use kpbev_core::{arena_bytes, Capacities, Detector, GridKind, Preset, Size};

use super::{read, write, Ctx, Msg};

/// Model files: make a random-weight one, or describe one.
#[derive(clap::Args)]
#[command(
    after_help = "Example:\n  kpbev model info models/astyx-kpbev-ms.safetensors --sensors 1 --sweeps 1 --points 16384"
)]
pub struct Args {
    #[command(subcommand)]
    cmd: Cmd,
}

#[derive(Subcommand)]
enum Cmd {
    New(NewArgs),
    Info(InfoArgs),
}

#[derive(Clone, Copy, ValueEnum)]
enum GridArg {
    Astyx,
    Nuscenes,
}

/// Write a model with deterministic random weights (for tests and demos, not detection).
#[derive(clap::Args)]
#[command(
    after_help = "Example:\n  kpbev model new --preset kpbev-ms --grid astyx --compact --seed 1 --out m.safetensors"
)]
struct NewArgs {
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
}

/// Print a model's config, tensors and arena size.
#[derive(clap::Args)]
#[command(after_help = "Example:\n  kpbev model info m.safetensors --sensors 5 --sweeps 5 --points 200")]
struct InfoArgs {
    file: PathBuf,
    #[arg(long, default_value_t = 5)]
    sensors: u32,
    #[arg(long, default_value_t = 5)]
    sweeps: u32,
    #[arg(long, default_value_t = 200)]
    points: u32,
    /// Also print the network's plan: every CNN op, each activation slot's size, and every
    /// buffer of the frame pool with its lifetime.
    #[arg(long)]
    slots: bool,
}

pub fn run(a: Args, ctx: &Ctx) -> Result<()> {
    match a.cmd {
        Cmd::New(a) => new(a, ctx),
        Cmd::Info(a) => info(a, ctx),
    }
}

fn new(a: NewArgs, ctx: &Ctx) -> Result<()> {
    let p = Preset::from_name(&a.preset).with_context(|| {
        let names: Vec<&str> = Preset::ALL.iter().map(|p| p.name()).collect();
        format!("unknown preset {:?}; one of {}", a.preset, names.join(", "))
    })?;
    let grid = match a.grid {
        GridArg::Astyx => GridKind::Astyx,
        GridArg::Nuscenes => GridKind::Nuscenes,
    };
    let cfg = preset_config(p, grid, if a.compact { Size::Compact } else { Size::Paper });
    let bytes = new_random_model(&cfg, a.seed, if a.f16 { Dtype::F16 } else { Dtype::F32 })
        .with_context(|| format!("making a {} model", p.name()))?;
    write(&a.out, &bytes)?;
    ctx.note(format_args!(
        "wrote {} ({} bytes): {} random weights, seed {}",
        a.out.display(),
        bytes.len(),
        p.name(),
        a.seed
    ));
    Ok(())
}

fn info(a: InfoArgs, ctx: &Ctx) -> Result<()> {
    let InfoArgs { file, sensors, sweeps, points, slots } = a;
    let bytes = read(&file)?;
    let caps = Capacities {
        max_sensors: sensors,
        sweeps_per_sensor: sweeps,
        max_points_per_sweep: points,
        max_detections: kpbev_core::MAX_DETECTIONS_LIMIT,
    };
    let need = arena_bytes(&bytes, &caps)
        .with_context(|| format!("{} with --sensors {sensors} --sweeps {sweeps} --points {points}", file.display()))?;
    let st = kpbev_core::internal::model::safetensors::SafeTensors::parse(&bytes)
        .with_context(|| file.display().to_string())?;
    let mut arena = kpbev::arena::zeroed(need).msg()?;
    let det = Detector::new(&bytes, &caps, &mut arena).with_context(|| file.display().to_string())?;
    let mut out = ctx.out();
    writeln!(out, "config: {}", config_json(det.config()))?;
    writeln!(out, "tensors: {}", st.len())?;
    for i in 0..st.len() {
        if let Some((k, t)) = st.tensor_at(i) {
            let mut buf = [0u8; 128];
            let n = k.copy_str(&mut buf).unwrap_or(0);
            writeln!(out, "  {} {:?} {:?}", String::from_utf8_lossy(&buf[..n]), t.dtype, t.shape())?;
        }
    }
    writeln!(out, "arena bytes for {sensors} sensors x {sweeps} sweeps x {points} points, 500 detections: {need}")?;
    let dtype = match det.precision() {
        kpbev_core::Precision::F32 => kpbev_core::WeightDtype::F32,
        kpbev_core::Precision::F16 => kpbev_core::WeightDtype::F16,
    };
    let place = Sizes::new(det.config(), det.plan(), &caps, dtype)?.place;
    writeln!(
        out,
        "of which the frame pool: {} (the most alive at one step: {}; buffers: {})",
        place.pool_bytes(),
        place.peak_bytes(),
        place.placed().len()
    )?;
    if slots {
        write_plan(&mut out, det.plan())?;
        write_pool(&mut out, &place)?;
    }
    Ok(())
}

/// The pool's buffers: what, the steps alive (0 = point stages, k + 1 = op k, last = decoding),
/// offset and bytes.
fn write_pool(out: &mut impl Write, place: &Placement) -> Result<()> {
    writeln!(out, "pool buffers (steps alive, byte offset, bytes):")?;
    for b in place.placed().iter().filter(|b| b.bytes > 0) {
        let what = format!("{:?}", b.what);
        writeln!(out, "  {what:<20} {:>3}..={:<3} {:>10} {:>10}", b.first, b.last, b.start, b.bytes)?;
    }
    Ok(())
}

/// The plan's CNN ops, one a line, and the slots with their largest extents.
fn write_plan(out: &mut impl Write, plan: &Plan) -> Result<()> {
    writeln!(out, "cnn ops: {} ({:.1} GMAC a frame, every cell computed)", plan.ops().len(), plan.macs() as f64 / 1e9)?;
    for (i, op) in plan.ops().iter().enumerate() {
        let what = match op {
            Op::Conv(c) => {
                let names: Vec<String> = plan
                    .layers()
                    .iter()
                    .skip(c.layer)
                    .take(c.layers)
                    .map(|l| l.prefix().as_str().to_string())
                    .collect();
                format!(
                    "{:?} -> {:?}: {} {}->{} at {}x{}{}{}",
                    c.src,
                    c.dst,
                    names.join(" + "),
                    c.c_in,
                    c.c_out,
                    c.h,
                    c.w,
                    if c.accumulate { ", added" } else { "" },
                    if c.relu { ", relu" } else { "" }
                )
            }
            other => format!("{other:?}"),
        };
        writeln!(out, "  {i:>3} {:<10} {what}", op.kind())?;
    }
    writeln!(out, "slots (f32 values, mask cells, background channels):")?;
    for slot in Slot::ALL {
        let s = plan.slot(slot);
        if s.len > 0 {
            writeln!(out, "  {:<12} {:>10} {:>8} {:>5}", format!("{slot:?}"), s.len, s.cells, s.channels)?;
        }
    }
    Ok(())
}
