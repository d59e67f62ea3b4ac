//! `kpbev eval`: the nuScenes detection AP of a results file against a ground-truth file,
//! the Astyx labels or a nuScenes-format dataset.

use std::io::Write;
use std::path::PathBuf;

use anyhow::{bail, Context, Result};
use kpbev::eval::{Report, Submission, MAX_BOXES_PER_SAMPLE};

use super::{write, Ctx, Msg};

/// nuScenes detection AP (the devkit's metric) of a results file.
#[derive(clap::Args)]
#[command(after_help = "Example:\n  kpbev eval --astyx ../shared/datasets/astyx-hires2019 --pred pred.json \
--out report.json --png pr.png")]
pub struct Args {
    /// Ground truth in the results layout (may carry ego_translation and num_pts).
    #[arg(long, conflicts_with = "astyx")]
    gt: Option<PathBuf>,
    /// Astyx HiRes2019 root: ground truth from its labels (Car -> car, within the grid), for
    /// the frames the predictions name.
    #[arg(long)]
    astyx: Option<PathBuf>,
    /// nuScenes dataset root: the devkit's DetectionEval over --eval-set (the predictions must
    /// name exactly its samples).
    #[arg(long, requires = "version", conflicts_with_all = ["gt", "astyx"])]
    dataroot: Option<PathBuf>,
    #[arg(long, requires = "dataroot", conflicts_with_all = ["gt", "astyx"])]
    version: Option<String>,
    /// With --dataroot: the devkit's evaluation set (mini_train, mini_val, on a v1.0-mini
    /// dataset) [default: every sample of the dataset].
    #[arg(long, requires = "dataroot")]
    eval_set: Option<String>,
    /// Predictions (results layout).
    #[arg(long)]
    pred: PathBuf,
    /// Skip the range, empty-box and bicycle-rack filters (with --astyx: boxes, ground truth
    /// and predictions, outside the Astyx grid are always left out, no other filter).
    #[arg(long)]
    no_filter: bool,
    /// REPORT.json to write.
    #[arg(long, default_value = "report.json")]
    out: PathBuf,
    /// PR-curve PNG to write.
    #[arg(long)]
    png: Option<PathBuf>,
}

fn load_pred(a: &Args) -> Result<Submission> {
    let p = Submission::load(&a.pred).msg()?;
    p.validate(Some(MAX_BOXES_PER_SAMPLE)).msg().with_context(|| a.pred.display().to_string())?;
    Ok(p)
}

pub fn run(a: Args, ctx: &Ctx) -> Result<()> {
    let report = match (&a.gt, &a.astyx, &a.dataroot) {
        (Some(gt), None, _) => kpbev::eval::eval_files(gt, &a.pred, a.no_filter, &a.out, a.png.as_deref()).msg()?,
        (None, Some(root), _) => {
            let p = load_pred(&a)?;
            let mut gt = Submission::default();
            let bar = ctx.progress("eval (Astyx labels)", p.results.len() as u64);
            for (token, _) in &p.results {
                let id = kpbev::results::astyx_id(token).with_context(|| {
                    format!(
                        "{}: sample token {token:?} is not an Astyx frame id (six digits: 000331)",
                        a.pred.display()
                    )
                })?;
                let one = kpbev::results::astyx_ground_truth(root, [id], kpbev::astyx::EXTENT).msg()?;
                gt.results.extend(one.results);
                bar.inc();
            }
            bar.finish();
            finish(&a, kpbev::eval::evaluate_with(&gt, &p, &kpbev::eval::EvalConfig::within(kpbev::astyx::EXTENT)))?
        }
        (None, None, Some(dataroot)) => {
            let nusc = kpbev::nuscenes_run::open(dataroot, a.version.as_deref().unwrap_or_default()).msg()?;
            let p = load_pred(&a)?;
            let r = kpbev::nuscenes_run::evaluate(&nusc, &p, a.eval_set.as_deref(), a.no_filter)
                .msg()
                .with_context(|| a.pred.display().to_string())?;
            finish(&a, r)?
        }
        _ => bail!("give --gt GT.json, --astyx DIR or --dataroot D --version V"),
    };
    ctx.note(format_args!("wrote {}", a.out.display()));
    print_report(&mut ctx.out(), &report)?;
    Ok(())
}

/// Writes REPORT.json and the PR-curve PNG when asked.
fn finish(a: &Args, r: Report) -> Result<Report> {
    write(&a.out, r.to_json_pretty() + "\n")?;
    if let Some(png) = &a.png {
        kpbev::eval::plot::write_png(&r, png).msg()?;
    }
    Ok(r)
}

fn print_report(out: &mut impl Write, r: &Report) -> std::io::Result<()> {
    writeln!(out, "{:<22} {:>7} {:>7} {:>7} {:>7} {:>7}", "class", "AP0.5", "AP1.0", "AP2.0", "AP4.0", "mAP")?;
    for (name, _) in r.classes.iter() {
        writeln!(
            out,
            "{:<22} {:>7.4} {:>7.4} {:>7.4} {:>7.4} {:>7.4}",
            name,
            r.ap(name, 0.5),
            r.ap(name, 1.0),
            r.ap(name, 2.0),
            r.ap(name, 4.0),
            r.map(name)
        )?;
    }
    Ok(())
}
