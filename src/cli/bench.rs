//! `kpbev bench`: per-stage latency of a model over a sequence of frames (`kpbev::bench`).

use std::io::Write;
use std::path::PathBuf;

use anyhow::{Context, Result};
use kpbev::astyx;

use super::{parse_range, read, write, Ctx, Msg};

/// Per-stage latency (p50 / p99 / max, nearest rank) of a model over a sequence of Astyx frames
/// or nuScenes radar files, and its arena bytes.
#[derive(clap::Args)]
#[command(
    after_help = "Example:\n  kpbev bench --model models/astyx-kpbev-ms.safetensors --frames 320..400 --threads 2"
)]
pub struct Args {
    #[arg(long)]
    model: PathBuf,
    /// Astyx HiRes2019 root (default: $KPBEV_DATASETS/astyx-hires2019, else
    /// ../shared/datasets/astyx-hires2019).
    #[arg(long)]
    astyx: Option<PathBuf>,
    /// Frame range `A..B`, run in order (repeated with --repeat).
    #[arg(long, default_value = "320..400")]
    frames: String,
    /// Times the frame range is run (at least 1).
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u32).range(1..))]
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
    /// Run nuScenes radar files of this directory as 5 radars × 5 sweeps, 25 files a frame in
    /// name order (`--frames` counts those frames), instead of Astyx.
    #[arg(long)]
    nuscenes_files: Option<PathBuf>,
    /// Also write the sweeps it ran (mountings, times, points) as JSON, for another
    /// implementation to run the same frames (benches/compare.py).
    #[arg(long)]
    sweeps_json: Option<PathBuf>,
    /// Also run the frames that fill every capacity of the input's detector (`kpbev::worst_case`:
    /// all sensors, sweeps and points, one point a cell, spread and packed) and decoding at its
    /// worst, each stage's times and the bound (CPU).
    #[arg(long)]
    worst_case: bool,
}

pub fn run(a: Args, ctx: &Ctx) -> Result<()> {
    let frames = parse_range(&a.frames)?;
    let input = match &a.nuscenes_files {
        Some(dir) => kpbev::bench::Input::nuscenes_files(dir, frames).msg()?,
        None => {
            let root = a
                .astyx
                .clone()
                .or_else(astyx::default_root)
                .context("the Astyx dataset is absent: pass --astyx DIR")?;
            kpbev::bench::Input::astyx(&root, frames).msg()?
        }
    };
    if let Some(path) = &a.sweeps_json {
        let json = serde_json::to_string(&serde_json::json!({ "frames": input.frames }))?;
        write(path, json)?;
    }
    let bytes = read(&a.model)?;
    let mut out = ctx.out();
    if a.peak {
        write!(out, "{}", kpbev::peak::report(a.threads as usize, 1.0))?;
        out.flush()?;
    }
    let o = kpbev::bench::Options {
        repeat: a.repeat,
        backend: a.backend,
        two_threads: a.threads == 2,
        dense: a.dense,
        worst_case: a.worst_case,
    };
    let label = format!("bench ({} frames x {})", input.frames.len(), o.repeat);
    let p = ctx.progress(&label, 0);
    let r = kpbev::bench::bench(&bytes, &input, o).msg().with_context(|| a.model.display().to_string())?;
    p.finish();
    write!(out, "{r}")?;
    Ok(())
}
