//! `kpbev render`: a bird's-eye-view PNG of one Astyx frame (`kpbev::render`).

use std::path::PathBuf;

use anyhow::{Context, Result};
use kpbev::astyx;
use kpbev_core::{GridKind, Preset, Size};

use super::{read, write, Ctx, Msg};

/// A bird's-eye-view PNG of one Astyx frame: points, labels, a model's boxes, with axes,
/// the radar's field of view, a legend and a scale bar.
#[derive(clap::Args)]
#[command(after_help = "Example:\n  kpbev render --astyx ../shared/datasets/astyx-hires2019 --frame 331 \
--model models/astyx-kpbev-ms.safetensors --min-score 0.2 --out docs/bev-example.png")]
pub struct Args {
    /// Astyx HiRes2019 root (with radar_6455/ and groundtruth_obj3d/).
    #[arg(long)]
    astyx: PathBuf,
    #[arg(long)]
    frame: u32,
    /// Draw this model's predictions (dashed, with scores).
    #[arg(long)]
    model: Option<PathBuf>,
    /// Also draw the anchors (non-empty cell centres) of this many scales (0..=4).
    #[arg(long, default_value_t = 0, value_parser = clap::value_parser!(u8).range(..=4))]
    anchors: u8,
    /// Draw only predictions with at least this score.
    #[arg(long, default_value_t = kpbev::demo::MIN_SCORE)]
    min_score: f32,
    /// Also draw the predictions below --min-score (faint, without scores).
    #[arg(long)]
    all_scores: bool,
    /// Pixels per metre.
    #[arg(long, default_value_t = 8.0)]
    scale: f32,
    #[arg(long, default_value = "bev.png")]
    out: PathBuf,
}

pub fn run(a: Args, ctx: &Ctx) -> Result<()> {
    let frame = format!("frame {:06}", a.frame);
    let pts = astyx::read_points(&a.astyx, a.frame)?;
    let gt = kpbev::demo::astyx_draw_boxes(&a.astyx, a.frame).msg().context(frame.clone())?;
    let (grid, preds, model) = match &a.model {
        Some(m) => {
            let bytes = read(m)?;
            let (grid, preds) =
                kpbev::demo::predict_frame(&bytes, &pts).msg().with_context(|| format!("{}, {frame}", m.display()))?;
            let name = m.file_name().map_or(m.display().to_string(), |f| f.to_string_lossy().into_owned());
            (grid, preds, Some(name))
        }
        None => (kpbev_core::Config::preset(Preset::KpbevMs, GridKind::Astyx, Size::Paper).grid, Vec::new(), None),
    };
    if !(0.5..=40.0).contains(&a.scale) {
        anyhow::bail!("--scale {} is outside 0.5..=40 pixels per metre", a.scale);
    }
    let scene = kpbev::render::Scene {
        grid,
        points: &pts,
        ground_truth: &gt,
        predictions: &preds,
        min_score: a.min_score,
        all_scores: a.all_scores,
        anchor_scales: a.anchors as usize,
        scale: a.scale,
        frame: format!("astyx {frame}"),
        model,
        half_fov_deg: Some(astyx::HALF_FOV_DEG),
    };
    let png = kpbev::canvas::encode_png(&kpbev::render::render(&scene).msg()?).msg()?;
    write(&a.out, png)?;
    ctx.note(format_args!("wrote {}", a.out.display()));
    Ok(())
}
