//! `kpbev demo`: the main job (a model over the Astyx validation frames, a summary and
//! pictures), or a simulated scene when the data is absent.

use std::io::Write;
use std::path::PathBuf;

use anyhow::Result;
use kpbev::{astyx, demo};

use super::{parse_range, Ctx, Msg};

/// The main job: a model over the 80 Astyx validation frames, with a summary and pictures
/// (a BEV picture, the PR curves, a contact sheet of six frames).
#[derive(clap::Args)]
#[command(
    after_help = "Example:\n  kpbev demo --astyx ../shared/datasets/astyx-hires2019 --frames 320..400 --out-dir demo-out"
)]
pub struct Args {
    /// Astyx HiRes2019 root (default: ../shared/datasets/astyx-hires2019).
    #[arg(long)]
    astyx: Option<PathBuf>,
    /// Where the pictures go.
    #[arg(long, default_value = "demo-out")]
    out_dir: PathBuf,
    /// Astyx frames to run (default: the 80 validation frames).
    #[arg(long, default_value = "320..400")]
    frames: String,
}

pub fn run(a: Args, ctx: &Ctx) -> Result<()> {
    let s = match a.astyx.or_else(astyx::default_root) {
        Some(root) => {
            let frames = parse_range(&a.frames)?;
            let p = ctx.progress("demo", frames.len() as u64);
            demo::run(&root, &demo::models_dir(), frames, Some(&a.out_dir), &p).msg()?
        }
        None => {
            ctx.note("the Astyx dataset is absent (../shared/datasets): running on a simulated scene instead");
            let p = ctx.progress("demo (simulated)", 0);
            demo::run_simulated(&a.out_dir, &p).msg()?
        }
    };
    write!(ctx.out(), "{}", demo::format(&s))?;
    Ok(())
}
