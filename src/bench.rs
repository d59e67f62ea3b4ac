//! `kpbev bench`: a model over real frames (Astyx, or nuScenes radar files as 5 radars × 5
//! sweeps, `nuscenes::rig`), one detector call a frame (reset between frames): p50 / p99 / max
//! per stage and of the total, and the arena bytes. With
//! `--backend wgpu` the CNN runs on the GPU backend, and the report adds the adapter, the
//! grid upload, GPU execution and readback times, and per-dispatch GPU times (timestamp
//! queries, where the adapter has them) with each conv's achieved GFLOP/s. Those come from a
//! second pass over the frames with the backend's profiling on: its query resolve and second
//! readback are kept out of the stage table's times. Each pass first runs [`WARM_UP_FRAMES`]
//! frames untimed (as `benches/torch_cnn.py` warms PyTorch up).

use std::time::Instant;

use kpbev_core::{arena_bytes, Capacities, Detection, Detector, Pose, StageTimes};
#[cfg(feature = "gpu")]
use kpbev_core::{Backbone, Config, Error, Grids};
#[cfg(feature = "gpu")]
use kpbev_gpu::{plan::Op, GpuTimes, WgpuBackbone};

use crate::astyx;
use crate::demo::{percentile, Mono};
use crate::nuscenes::rig::{self, RigFrame};
use crate::worst_case::{self, Layout};

/// Where the CNN runs (`kpbev bench --backend`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum Backend {
    Cpu,
    Wgpu,
}

/// Picks one stage's time out of [`StageTimes`].
type StageOf = fn(&StageTimes) -> u64;

/// The report's rows: every stage, then the total (last).
const STAGES: [(&str, StageOf); 10] = [
    ("aggregation", |t| t.aggregation_ns),
    ("preprocessing", |t| t.preprocessing_ns),
    ("render scale 0", |t| t.rendering_ns[0]),
    ("render scale 1", |t| t.rendering_ns[1]),
    ("render scale 2", |t| t.rendering_ns[2]),
    ("render scale 3", |t| t.rendering_ns[3]),
    ("backbone+fpn", |t| t.backbone_ns),
    ("heads", |t| t.heads_ns),
    ("decode+nms", |t| t.nms_ns),
    ("total", |t| t.total_ns),
];

/// Picks one host-side phase out of [`GpuTimes`].
#[cfg(feature = "gpu")]
type PhaseOf = dyn Fn(&GpuTimes) -> u64;

fn ms_stats(v: &mut [f64]) -> (f64, f64, f64) {
    let max = v.iter().copied().fold(0.0, f64::max);
    (percentile(v, 0.5), percentile(v, 0.99), max)
}

/// Frames run untimed before each timed pass (first-touch page faults, caches, the GPU
/// driver's first submissions).
pub const WARM_UP_FRAMES: usize = 2;

/// The GPU backend, keeping each frame's timings (turn its profiling on first).
#[cfg(feature = "gpu")]
pub struct Timed<'g> {
    pub g: &'g mut WgpuBackbone,
    pub log: Vec<GpuTimes>,
}

#[cfg(feature = "gpu")]
impl Backbone for Timed<'_> {
    fn forward(&mut self, cfg: &Config, grids: Grids<'_>, cls: &mut [f32], reg: &mut [f32]) -> Result<(), Error> {
        self.g.forward(cfg, grids, cls, reg)?;
        self.log.push(self.g.times().clone());
        Ok(())
    }

    fn weights_id(&self) -> Option<u64> {
        self.g.weights_id()
    }

    fn built_for(&self) -> Option<&Config> {
        self.g.built_for()
    }
}

/// How the benchmark runs.
#[derive(Clone, Copy, Debug)]
pub struct Options {
    pub repeat: u32,
    pub backend: Backend,
    /// The convs and point loops on two threads ([`crate::threads::TwoThreads`]).
    pub two_threads: bool,
    /// Every cell computed ([`Detector::set_dense`]) instead of the sparse default.
    pub dense: bool,
    /// Also the frames that fill the input's capacities and the bound ([`worst_frames`]; CPU).
    pub worst_case: bool,
}

/// The frames a benchmark runs, read once, and the capacities they need.
pub struct Input {
    /// Per frame its sweeps in push order and the detection time.
    pub frames: Vec<RigFrame>,
    pub caps: Capacities,
}

impl Input {
    /// Astyx frames `ids` of `root`: one radar, one sweep each.
    pub fn astyx(root: &std::path::Path, ids: std::ops::Range<u32>) -> Result<Input, String> {
        let frames = ids
            .map(|id| {
                let pts = astyx::read_points(root, id).map_err(|e| e.to_string())?;
                let id = Pose::IDENTITY;
                let sweep = rig::RigSweep {
                    sensor: 0,
                    timestamp_us: 0,
                    translation: id.translation,
                    rotation: id.rotation,
                    points: pts.iter().map(|p| [p.x, p.y, p.v_r, p.rcs]).collect(),
                };
                Ok(RigFrame { timestamp_us: 0, sweeps: vec![sweep] })
            })
            .collect::<Result<_, String>>()?;
        Ok(Input { frames, caps: astyx::CAPACITIES })
    }

    /// nuScenes radar files of `dir` as 5 radars × 5 sweeps, frames `ids` (`nuscenes::rig`).
    pub fn nuscenes_files(dir: &std::path::Path, ids: std::ops::Range<u32>) -> Result<Input, String> {
        let caps = Capacities {
            max_sensors: 5,
            sweeps_per_sensor: 5,
            max_points_per_sweep: rig::MAX_POINTS as u32,
            max_detections: 500,
        };
        Ok(Input { frames: rig::frames(dir, ids)?, caps })
    }
}

/// Runs the benchmark and returns the report.
pub fn bench(model: &[u8], input: &Input, o: Options) -> Result<String, String> {
    let Options { repeat, backend, two_threads, dense, worst_case } = o;
    let caps = input.caps;
    let need = arena_bytes(model, &caps).map_err(|e| e.to_string())?;
    let pts = &input.frames;
    let mut arena = crate::arena::zeroed(need)?;
    let clock = Mono(Instant::now());
    let two = if two_threads { Some(crate::threads::TwoThreads::new()?) } else { None };
    let setup = Setup { model, caps, clock: &clock, two: two.as_ref(), dense };
    let threads = threads_label(o);
    match backend {
        Backend::Cpu => {
            let mut det = setup.detector(&mut arena)?;
            let times = run_frames(&mut det, pts, repeat, caps.max_detections)?;
            let mut r = stage_table(&times, need, threads);
            if worst_case {
                r.push_str(&worst_frames(&mut det, &caps, o, need)?);
            }
            Ok(r)
        }
        Backend::Wgpu if worst_case => Err("--worst-case runs on the CPU backend".into()),
        #[cfg(feature = "gpu")]
        Backend::Wgpu => {
            let mut g = WgpuBackbone::new(model).map_err(|e| e.to_string())?;
            let head = format!(
                "backend wgpu: {}, weights {:?}, timestamps {}\n",
                kpbev_gpu::describe(&g.adapter_info()),
                g.precision(),
                if g.has_timestamps() { "yes" } else { "no (per-op times absent)" }
            );
            let ops = g.plan().ops.clone();
            // The latencies with profiling off (its default), then a profiled pass for the
            // GPU's own table.
            let times = {
                let mut det = setup.detector(&mut arena)?;
                det.set_backbone(&mut g);
                run_frames(&mut det, pts, repeat, caps.max_detections)?
            };
            g.set_profiling(true);
            let mut timed = Timed { g: &mut g, log: Vec::new() };
            let mut det = setup.detector(&mut arena)?;
            det.set_backbone(&mut timed);
            let n = run_frames(&mut det, pts, repeat, caps.max_detections)?.len();
            // The timed frames' samples only (the warm-up frames were logged first).
            let log = timed.log.split_off(timed.log.len().saturating_sub(n));
            Ok(format!(
                "{head}{}{}",
                stage_table(&times, need, &format!("CPU stages: {threads}; CNN on the GPU")),
                gpu_table(&ops, &log)
            ))
        }
        #[cfg(not(feature = "gpu"))]
        Backend::Wgpu => Err("this kpbev was built without the `gpu` feature".into()),
    }
}

/// How each pass's detector is made: the model and capacities, the clock, the threads and
/// the sparse / dense choice.
struct Setup<'s> {
    model: &'s [u8],
    caps: Capacities,
    clock: &'s Mono,
    two: Option<&'s crate::threads::TwoThreads>,
    dense: bool,
}

impl<'s> Setup<'s> {
    /// A detector in `arena` (fails as `Detector::new` does).
    fn detector<'a>(&self, arena: &'a mut [u8]) -> Result<Detector<'a>, String>
    where
        's: 'a,
    {
        let mut det = Detector::new(self.model, &self.caps, arena).map_err(|e| e.to_string())?;
        det.set_clock(self.clock);
        if let Some(t) = self.two {
            det.set_fork(t);
        }
        det.set_dense(self.dense);
        Ok(det)
    }
}

/// [`WARM_UP_FRAMES`] frames untimed, then every frame `repeat` times, one `detect` each
/// (reset between frames); the stage times of the timed frames.
fn run_frames(
    det: &mut Detector<'_>,
    frames: &[RigFrame],
    repeat: u32,
    max_detections: u32,
) -> Result<Vec<StageTimes>, String> {
    let mut out = vec![Detection::default(); max_detections as usize];
    let mut times = Vec::new();
    let sweeps: Vec<Vec<_>> = frames.iter().map(|f| f.sweeps.iter().map(|s| s.radar_points()).collect()).collect();
    let warm_up = frames.iter().zip(&sweeps).cycle().take(WARM_UP_FRAMES).map(|f| (false, f));
    let timed = (0..repeat).flat_map(|_| frames.iter().zip(&sweeps)).map(|f| (true, f));
    for (timed, (f, pts)) in warm_up.chain(timed) {
        det.reset().map_err(|e| e.to_string())?;
        for (s, p) in f.sweeps.iter().zip(pts) {
            det.push_sweep(s.sensor, s.timestamp_us, &s.sensor_to_ego(), &Pose::IDENTITY, p)
                .map_err(|e| e.to_string())?;
        }
        det.detect(f.timestamp_us, &Pose::IDENTITY, &mut out).map_err(|e| e.to_string())?;
        if timed {
            times.push(*det.stage_times());
        }
    }
    Ok(times)
}

/// How the CPU ran, for the report.
fn threads_label(o: Options) -> &'static str {
    match (o.two_threads, o.dense) {
        (false, false) => "one thread, sparse",
        (true, false) => "two threads, sparse",
        (false, true) => "one thread, dense",
        (true, true) => "two threads, dense",
    }
}

/// p50 / p99 / max of every stage.
fn stage_table(times: &[StageTimes], arena: usize, threads: &str) -> String {
    let mut t = format!("{} frames, arena {arena} bytes, {threads}\n", times.len());
    t.push_str(&format!("{:<16} {:>10} {:>10} {:>10}\n", "stage (ms)", "p50", "p99", "max"));
    for (name, f) in STAGES {
        let (p50, p99, max) = stage_stats(times, f);
        t.push_str(&format!("{name:<16} {p50:>10.3} {p99:>10.3} {max:>10.3}\n"));
    }
    t
}

/// p50 / p99 / max of one stage, in ms.
fn stage_stats(times: &[StageTimes], f: StageOf) -> (f64, f64, f64) {
    let mut v: Vec<f64> = times.iter().map(|t| f(t) as f64 / 1e6).collect();
    ms_stats(&mut v)
}

/// The worst-case frames of `caps` (`crate::worst_case`) on `det`, each run `repeat` times,
/// and decoding at its worst: their stage tables and the bound, the sum over the stages of the
/// larger of the two frames' maxima (decode+nms: of the crafted maps' too). A frame can take
/// longer than each worst frame only by noise (the stages' loops are bounded by the same
/// capacities, docs/safety.md), so the bound is what an integrator budgets.
fn worst_frames(det: &mut Detector<'_>, caps: &Capacities, o: Options, need: usize) -> Result<String, String> {
    let cfg = *det.config();
    let threads = threads_label(o);
    let mut report = String::new();
    let mut bound = [0f64; STAGES.len() - 1];
    for layout in Layout::ALL {
        let f = worst_case::frame(&cfg, caps, layout);
        let times = run_frames(det, std::slice::from_ref(&f), o.repeat, caps.max_detections)?;
        let s = *det.stats();
        report.push_str(&format!(
            "worst case, {}: {} points, anchors {:?}, {} neighbour lists truncated\n",
            layout.describe(),
            s.points_used,
            &s.anchors[..cfg.num_scales()],
            s.neighbor_lists_truncated
        ));
        report.push_str(&stage_table(&times, need, threads));
        for (b, (_, f)) in bound.iter_mut().zip(STAGES) {
            *b = b.max(stage_stats(&times, f).2);
        }
    }
    let d = worst_case::decode_worst(&cfg, caps, (o.repeat as usize).max(20));
    let (p50, _, max) = ms_stats(&mut d.ms.clone());
    report.push_str(&format!(
        "decode+nms at its worst (crafted head maps): {} candidates, {} into NMS, {} kept: p50 {p50:.3} ms, max {max:.3} ms\n",
        d.candidates, d.before_nms, d.kept
    ));
    if let Some(b) = bound.last_mut() {
        *b = b.max(max);
    }
    let total: f64 = bound.iter().sum();
    report.push_str(&format!("worst-case bound ({threads}): {total:.3} ms (per stage the larger max of the two frames, decode+nms at its worst)\n"));
    Ok(report)
}

/// Host-side GPU phases and per-op GPU times (p50 over `samples`).
#[cfg(feature = "gpu")]
fn gpu_table(ops: &[Op], samples: &[GpuTimes]) -> String {
    let mut t = String::new();
    let phase = |f: &PhaseOf| {
        let mut v: Vec<f64> = samples.iter().map(|s| f(s) as f64 / 1e6).collect();
        ms_stats(&mut v)
    };
    t.push_str(&format!("{:<16} {:>10} {:>10} {:>10}\n", "gpu phase (ms)", "p50", "p99", "max"));
    let phases: [(&str, &PhaseOf); 3] =
        [("upload grids", &|s| s.upload_ns), ("execute+wait", &|s| s.execute_ns), ("readback", &|s| s.readback_ns)];
    for (name, f) in phases {
        let (p50, p99, max) = phase(f);
        t.push_str(&format!("{name:<16} {p50:>10.3} {p99:>10.3} {max:>10.3}\n"));
    }
    if samples.iter().all(|s| s.ops_ns.iter().all(Option::is_none)) {
        return t;
    }
    t.push_str(&format!(
        "{:>3} {:<11} {:>11} {:>9} {:>10} {:>9} {:>8}\n",
        "op", "kind", "c_in->c_out", "input", "MMAC", "gpu ms", "GFLOP/s"
    ));
    let mut total = 0.0;
    for (i, op) in ops.iter().enumerate() {
        let mut v: Vec<f64> =
            samples.iter().filter_map(|s| s.ops_ns.get(i).copied().flatten()).map(|n| n as f64 / 1e6).collect();
        if v.is_empty() {
            continue;
        }
        let ms = percentile(&mut v, 0.5);
        total += ms;
        let (chans, size) = match *op {
            Op::Conv { layer, h, w, .. } => (format!("{}->{}", layer.c_in, layer.c_out), format!("{h}x{w}")),
            Op::Upsample { c, h, w, .. } => (format!("{c}->{c}"), format!("{h}x{w}")),
            Op::Copy { len, .. } => (String::new(), format!("{len}")),
        };
        let macs = op.macs() as f64;
        let gflops = if ms > 0.0 { 2.0 * macs / (ms * 1e6) } else { 0.0 };
        t.push_str(&format!(
            "{i:>3} {:<11} {chans:>11} {size:>9} {:>10.2} {ms:>9.3} {gflops:>8.1}\n",
            op.kind(),
            macs / 1e6
        ));
    }
    t.push_str(&format!("sum of op p50s: {total:.3} ms\n"));
    t
}
