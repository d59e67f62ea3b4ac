//! `kpbev bench`: a model over real Astyx frames, one detector call a frame (reset between
//! frames): p50 / p99 / max per stage and of the total, and the arena bytes. With
//! `--backend wgpu` the CNN runs on the GPU backend, and the report adds the adapter, the
//! grid upload, GPU execution and readback times, and per-dispatch GPU times (timestamp
//! queries, where the adapter has them) with each conv's achieved GFLOP/s.

use std::path::Path;
use std::time::Instant;

use kpbev_core::{arena_bytes, Backbone, Capacities, Config, Detection, Detector, Error, Grids, Pose, StageTimes};
use kpbev_gpu::plan::Op;
use kpbev_gpu::{GpuTimes, WgpuBackbone};

use crate::astyx;
use crate::demo::{percentile, Mono};

/// Where the CNN runs.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Backend {
    Cpu,
    Wgpu,
}

/// Picks one stage's time out of [`StageTimes`].
type StageOf = dyn Fn(&StageTimes) -> u64;

/// Picks one host-side phase out of [`GpuTimes`].
type PhaseOf = dyn Fn(&GpuTimes) -> u64;

fn ms_stats(v: &mut [f64]) -> (f64, f64, f64) {
    let max = v.iter().copied().fold(0.0, f64::max);
    (percentile(v, 0.5), percentile(v, 0.99), max)
}

/// The GPU backend, keeping each frame's timings.
struct Timed<'g> {
    g: &'g mut WgpuBackbone,
    log: Vec<GpuTimes>,
}

impl Backbone for Timed<'_> {
    fn forward(&mut self, cfg: &Config, grids: Grids<'_>, cls: &mut [f32], reg: &mut [f32]) -> Result<(), Error> {
        self.g.forward(cfg, grids, cls, reg)?;
        self.log.push(self.g.times().clone());
        Ok(())
    }
}

/// Runs the benchmark and returns the report.
pub fn bench(
    model: &[u8],
    root: &Path,
    frames: std::ops::Range<u32>,
    repeat: u32,
    backend: Backend,
) -> Result<String, String> {
    let caps = Capacities { max_sensors: 1, sweeps_per_sensor: 1, max_points_per_sweep: 16_384, max_detections: 500 };
    let need = arena_bytes(model, &caps).map_err(|e| e.to_string())?;
    let mut gpu = match backend {
        Backend::Wgpu => {
            let mut g = WgpuBackbone::new(model).map_err(|e| e.to_string())?;
            g.set_profiling(true);
            Some(g)
        }
        Backend::Cpu => None,
    };
    let mut head = String::new();
    if let Some(g) = &gpu {
        head = format!(
            "backend wgpu: {}, weights {:?}, timestamps {}\n",
            kpbev_gpu::describe(&g.adapter_info()),
            g.precision(),
            if g.has_timestamps() { "yes" } else { "no (per-op times absent)" }
        );
    }
    let plan = gpu.as_ref().map(|g| g.plan().clone());
    let mut arena = vec![0u8; need];
    let clock = Mono(Instant::now());
    let mut det = Detector::new(model, &caps, &mut arena).map_err(|e| e.to_string())?;
    det.set_clock(&clock);
    let pts: Vec<_> =
        frames.map(|id| astyx::read_points(root, id).map_err(|e| e.to_string())).collect::<Result<_, _>>()?;
    let mut out = vec![Detection::default(); caps.max_detections as usize];
    let mut times: Vec<StageTimes> = Vec::new();
    let mut timed = gpu.as_mut().map(|g| Timed { g, log: Vec::new() });
    if let Some(tb) = timed.as_mut() {
        det.set_backbone(tb);
    }
    for _ in 0..repeat {
        for p in &pts {
            det.reset();
            det.push_sweep(0, 0, &Pose::IDENTITY, &Pose::IDENTITY, p).map_err(|e| e.to_string())?;
            det.detect(0, &Pose::IDENTITY, &mut out).map_err(|e| e.to_string())?;
            times.push(*det.stage_times());
        }
    }
    let gtimes = timed.map(|t| t.log).unwrap_or_default();

    let stat = |f: &StageOf| {
        let mut v: Vec<f64> = times.iter().map(|t| f(t) as f64 / 1e6).collect();
        ms_stats(&mut v)
    };
    let threads = if backend == Backend::Cpu { "one thread" } else { "CPU stages on one thread" };
    let mut t = format!("{head}{} frames, arena {} bytes, {threads}\n", times.len(), need);
    t.push_str(&format!("{:<16} {:>10} {:>10} {:>10}\n", "stage (ms)", "p50", "p99", "max"));
    let rows: [(&str, &StageOf); 10] = [
        ("aggregation", &|t| t.aggregation_ns),
        ("preprocessing", &|t| t.preprocessing_ns),
        ("render scale 0", &|t| t.rendering_ns[0]),
        ("render scale 1", &|t| t.rendering_ns[1]),
        ("render scale 2", &|t| t.rendering_ns[2]),
        ("render scale 3", &|t| t.rendering_ns[3]),
        ("backbone+fpn", &|t| t.backbone_ns),
        ("heads", &|t| t.heads_ns),
        ("decode+nms", &|t| t.nms_ns),
        ("total", &|t| t.total_ns),
    ];
    for (name, f) in rows {
        let (p50, p99, max) = stat(f);
        t.push_str(&format!("{name:<16} {p50:>10.3} {p99:>10.3} {max:>10.3}\n"));
    }
    if let (Some(plan), false) = (plan, gtimes.is_empty()) {
        t.push_str(&gpu_table(&plan.ops, &gtimes));
    }
    Ok(t)
}

/// Host-side GPU phases and per-op GPU times (p50 over `samples`).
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
