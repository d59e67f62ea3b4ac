//! `kpbev detect`: a model over Astyx frames (all of a folder, or a range) or over every
//! keyframe of a nuScenes-format dataset; the boxes printed and optionally saved.

use std::io::Write;
use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};
use kpbev::astyx;
use kpbev_core::{arena_bytes, Detection, Detector, Pose};

use super::{parse_range, read, Ctx, Msg};

/// Run a model over dataset frames and print the boxes.
#[derive(clap::Args)]
#[command(after_help = "Example:\n  kpbev detect --model models/astyx-kpbev-ms.safetensors \
--astyx ../shared/datasets/astyx-hires2019 --frames 320..400 --out pred.json")]
pub struct Args {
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
    #[arg(long, requires = "dataroot", conflicts_with = "astyx")]
    version: Option<String>,
    /// nuScenes: keep every radar point (the devkit's disable_filters()).
    #[arg(long)]
    no_radar_filters: bool,
    /// Astyx frame range `A..B` (B exclusive), e.g. `320..400`; default: every frame of the
    /// folder.
    #[arg(long)]
    frames: Option<String>,
    /// Write the boxes as a nuScenes results JSON (Astyx: sample token = 6-digit frame id).
    #[arg(long)]
    out: Option<PathBuf>,
}

pub fn run(a: Args, ctx: &Ctx) -> Result<()> {
    match (&a.astyx, &a.dataroot) {
        (Some(root), _) => astyx_frames(&a, root, ctx),
        (None, Some(dataroot)) => nuscenes(&a, dataroot, ctx),
        (None, None) => bail!("give --astyx DIR or --dataroot D --version V"),
    }
}

fn nuscenes(a: &Args, dataroot: &Path, ctx: &Ctx) -> Result<()> {
    let bytes = read(&a.model)?;
    let version = a.version.as_deref().unwrap_or_default();
    let nusc = kpbev::nuscenes_run::open(dataroot, version).msg()?;
    let filters =
        if a.no_radar_filters { kpbev::nuscenes::Filters::Disabled } else { kpbev::nuscenes::Filters::Default };
    let p = ctx.progress("detect (nuScenes keyframes)", 0);
    let sub = kpbev::nuscenes_run::detect(&bytes, &nusc, filters)
        .msg()
        .with_context(|| format!("detect with {} on {}", a.model.display(), dataroot.display()))?;
    p.finish();
    // The file first: it is the result, and a closed stdout (`| head`) ends the command.
    let path = a.out.clone().unwrap_or_else(|| PathBuf::from("pred.json"));
    sub.save(&path).msg()?;
    ctx.note(format_args!("wrote {}", path.display()));
    writeln!(ctx.out(), "{} samples, {} boxes", sub.results.len(), sub.num_boxes())?;
    Ok(())
}

fn astyx_frames(a: &Args, root: &Path, ctx: &Ctx) -> Result<()> {
    // A range is walked, not collected first: `0..4294967295` fails at its first missing frame
    // instead of allocating 16 GiB of ids.
    let (ids, count): (Box<dyn Iterator<Item = u32>>, usize) = match &a.frames {
        Some(r) => {
            let r = parse_range(r)?;
            let count = r.len();
            (Box::new(r), count)
        }
        None => {
            let ids = astyx::frame_ids(root)?;
            if ids.is_empty() {
                bail!("{}: no frames (NNNNNN.txt)", root.join("radar_6455").display());
            }
            let count = ids.len();
            (Box::new(ids.into_iter()), count)
        }
    };
    let bytes = read(&a.model)?;
    let model = a.model.display().to_string();
    let caps = astyx::CAPACITIES;
    let need = arena_bytes(&bytes, &caps).context(model.clone())?;
    let mut arena = kpbev::arena::zeroed(need).msg()?;
    let mut det = Detector::new(&bytes, &caps, &mut arena).context(model)?;
    let mut found = vec![Detection::default(); caps.max_detections as usize];
    let mut sub = kpbev::eval::Submission::default();
    let p = ctx.progress("detect", count as u64);
    let mut out = ctx.out();
    // Once stdout is closed (`| head`), the frames still go to `--out`, unprinted; without
    // `--out` the command ends there, as a closed pipe, quietly.
    let mut closed: Option<std::io::Error> = None;
    for id in ids {
        let pts = astyx::read_points(root, id)?;
        det.reset()?;
        det.push_sweep(0, 0, &Pose::IDENTITY, &Pose::IDENTITY, &pts).with_context(|| format!("frame {id:06}"))?;
        let n = det.detect(0, &Pose::IDENTITY, &mut found).with_context(|| format!("frame {id:06}"))?;
        let token = kpbev::results::astyx_token(id);
        let mut boxes = Vec::with_capacity(n);
        let mut text = format!("frame {id:06}: {} points, {n} boxes\n", pts.len());
        for d in &found[..n] {
            let class =
                kpbev::results::class_name(det.config(), d.class_id).msg().with_context(|| format!("frame {id:06}"))?;
            boxes.push(kpbev::results::to_box(&token, d, class, &Pose::IDENTITY));
            text.push_str(&format!(
                "  {:<8} score {:.3}  x {:7.2}  y {:7.2}  yaw {:6.3}  l {:5.2}  w {:5.2}\n",
                class, d.score, d.x, d.y, d.yaw, d.length, d.width
            ));
        }
        sub.add_boxes(&token, boxes);
        if closed.is_none() {
            match p.suspend(|| out.write_all(text.as_bytes())) {
                Err(e) if e.kind() == std::io::ErrorKind::BrokenPipe => closed = Some(e),
                r => r?,
            }
        }
        if closed.is_some() && a.out.is_none() {
            break;
        }
        p.inc();
    }
    p.finish();
    if let Some(path) = &a.out {
        sub.save(path).msg()?;
        ctx.note(format_args!("wrote {}", path.display()));
    }
    closed.map_or(Ok(()), |e| Err(e.into()))
}
