//! `kpbev sim`: a synthetic dataset in the nuScenes v1.0-mini layout.

use std::path::PathBuf;

use anyhow::{Context, Result};

use super::{Ctx, Msg};

/// Write a synthetic dataset in the nuScenes v1.0-mini layout (no licence attached).
#[derive(clap::Args)]
#[command(after_help = "Example:\n  kpbev sim --out sim-data --scenes 2 --seed 0")]
pub struct Args {
    #[arg(long)]
    out: PathBuf,
    #[arg(long, default_value_t = 2)]
    scenes: usize,
    #[arg(long, default_value_t = 0)]
    seed: u64,
}

pub fn run(a: Args, ctx: &Ctx) -> Result<()> {
    let p = ctx.progress(&format!("sim ({} scenes)", a.scenes), 0);
    let s = kpbev::sim::simulate_with(&a.out, &kpbev::sim::SimConfig::new(a.scenes, a.seed))
        .msg()
        .with_context(|| format!("sim into {}", a.out.display()))?;
    p.finish();
    ctx.note(format_args!(
        "wrote {}: {} scenes, {} samples, {} radar files, {} annotations, {} radar points",
        a.out.display(),
        s.scenes,
        s.samples,
        s.radar_files,
        s.annotations,
        s.radar_points
    ));
    Ok(())
}
