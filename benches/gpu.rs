//! The wgpu backend: `detect` per preset (compact backbone, Astyx grid, random weights) on real
//! Astyx frames with the CNN on the GPU, against the same model on the CPU core in the same
//! run. After each preset it prints the backend's host phases (grid upload, execute + wait,
//! readback) and the per-dispatch GPU times from timestamp queries (where the adapter has
//! them). Run: `cargo bench --bench gpu` (`-- kpbev-ms` to filter; `WGPU_BACKEND`,
//! `WGPU_ADAPTER_NAME` pick the adapter). Prints why it skips without an adapter or data.
//! On lavapipe (a CPU Vulkan driver) the numbers are functional only.

use std::path::PathBuf;

use criterion::{criterion_group, criterion_main, Criterion};
use kpbev::model_file::{new_random_model, preset_config, Dtype};
use kpbev_core::{arena_bytes, Capacities, Detection, Detector, GridKind, Pose, Preset, RadarPoint, Size};
use kpbev_gpu::WgpuBackbone;

fn astyx_frames() -> Vec<Vec<RadarPoint>> {
    let root = std::env::var("KPBEV_DATASETS")
        .map(PathBuf::from)
        .unwrap_or_else(|_| PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../shared/datasets"))
        .join("astyx-hires2019");
    (320..325).filter_map(|i| kpbev::astyx::read_points(&root, i).ok()).collect()
}

/// The `q` quantile (nearest rank, `kpbev::demo::percentile`) of nanosecond samples, in ms.
fn p(v: &mut [u64], q: f64) -> f64 {
    let mut ms: Vec<f64> = v.iter().map(|&n| n as f64 / 1e6).collect();
    kpbev::demo::percentile(&mut ms, q)
}

fn bench(c: &mut Criterion) {
    let frames = astyx_frames();
    if frames.is_empty() {
        eprintln!("gpu bench: skipping: ../shared/datasets/astyx-hires2019 is absent");
        return;
    }
    let caps = Capacities { max_sensors: 1, sweeps_per_sensor: 1, max_points_per_sweep: 16_384, max_detections: 500 };
    for preset in Preset::ALL {
        let model = new_random_model(&preset_config(preset, GridKind::Astyx, Size::Compact), 1, Dtype::F32).unwrap();
        let mut gpu = match WgpuBackbone::new(&model) {
            Ok(g) => g,
            Err(e) => {
                eprintln!("gpu bench: skipping: {e}");
                return;
            }
        };
        let need = arena_bytes(&model, &caps).unwrap();
        let mut out = vec![Detection::default(); caps.max_detections as usize];
        let mut group = c.benchmark_group(preset.name());
        group.sample_size(10);
        for on_gpu in [false, true] {
            let mut arena = vec![0u8; need];
            let mut det = Detector::new(&model, &caps, &mut arena).unwrap();
            if on_gpu {
                det.set_backbone(&mut gpu);
            }
            let mut i = 0usize;
            group.bench_function(if on_gpu { "detect wgpu" } else { "detect cpu" }, |b| {
                b.iter(|| {
                    let pts = &frames[i % frames.len()];
                    i += 1;
                    det.reset().expect("reset");
                    det.push_sweep(0, 0, &Pose::IDENTITY, &Pose::IDENTITY, pts).unwrap();
                    det.detect(0, &Pose::IDENTITY, &mut out).unwrap()
                })
            });
        }
        group.finish();
        // A few frames more for the backend's own timings, profiled (the latencies above ran
        // without the profiling's query resolve and second readback).
        gpu.set_profiling(true);
        let mut arena = vec![0u8; need];
        let mut det = Detector::new(&model, &caps, &mut arena).unwrap();
        let mut timed = kpbev::bench::Timed { g: &mut gpu, log: Vec::new() };
        det.set_backbone(&mut timed);
        for pts in frames.iter().cycle().take(10) {
            det.reset().expect("reset");
            det.push_sweep(0, 0, &Pose::IDENTITY, &Pose::IDENTITY, pts).unwrap();
            det.detect(0, &Pose::IDENTITY, &mut out).unwrap();
        }
        let samples = timed.log;
        let ph = |f: &dyn Fn(&kpbev_gpu::GpuTimes) -> u64| {
            let mut v: Vec<u64> = samples.iter().map(f).collect();
            (p(&mut v, 0.5), p(&mut v, 0.99))
        };
        let (u50, u99) = ph(&|t| t.upload_ns);
        let (e50, e99) = ph(&|t| t.execute_ns);
        let (r50, r99) = ph(&|t| t.readback_ns);
        eprintln!(
            "{}: upload p50 {u50:.3} / p99 {u99:.3} ms, execute+wait {e50:.3} / {e99:.3} ms, readback {r50:.3} / {r99:.3} ms",
            preset.name()
        );
        for (k, op) in gpu.plan().ops.iter().enumerate() {
            let mut v: Vec<u64> = samples.iter().filter_map(|t| t.ops_ns.get(k).copied().flatten()).collect();
            if !v.is_empty() {
                eprintln!("  op {k:>2} {:<11} p50 {:.3} ms", op.kind(), p(&mut v, 0.5));
            }
        }
    }
}

criterion_group!(benches, bench);
criterion_main!(benches);
