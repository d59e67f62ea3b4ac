//! `detect` for every preset on real frames: Astyx HiRes2019 (one sweep of one radar) and
//! nuScenes radar keyframes replicated as 5 sensors × 5 sweeps. Criterion times the whole
//! `detect`; a clock handed to the detector gives the per-stage medians, printed after each
//! preset. Run: `cargo bench --bench detect` (add `-- kpbev-ms` to filter). Set
//! `KPBEV_BENCH_SIZE=compact` for the compact backbone.

use std::path::PathBuf;
use std::time::Instant;

use criterion::{criterion_group, criterion_main, Criterion};
use kpbev::model_file::{new_random_model, preset_config, Dtype};
use kpbev_core::{
    arena_bytes, Capacities, Clock, Detection, Detector, GridKind, Pose, Preset, RadarPoint, Size, StageTimes,
};

struct Mono(Instant);
impl Clock for Mono {
    fn now_ns(&self) -> u64 {
        self.0.elapsed().as_nanos() as u64
    }
}

fn datasets() -> PathBuf {
    std::env::var("KPBEV_DATASETS")
        .map(PathBuf::from)
        .unwrap_or_else(|_| PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../shared/datasets"))
}

fn astyx_frames() -> Vec<Vec<RadarPoint>> {
    let root = datasets().join("astyx-hires2019");
    (320..330).filter_map(|i| kpbev::astyx::read_points(&root, i).ok()).collect()
}

fn nuscenes_sweeps() -> Vec<Vec<RadarPoint>> {
    let dir = datasets().join("nuscenes-mini-radar-front");
    let mut files: Vec<PathBuf> = std::fs::read_dir(&dir)
        .map(|d| {
            d.filter_map(|e| e.ok().map(|e| e.path())).filter(|p| p.extension().is_some_and(|x| x == "pcd")).collect()
        })
        .unwrap_or_default();
    files.sort();
    files
        .iter()
        .take(25)
        .filter_map(|f| kpbev::pcd::read(f).ok())
        .map(|pts| pts.iter().filter(|p| p.passes_default_filters()).map(|p| p.radar_point()).collect())
        .collect()
}

/// nuScenes radar mountings (approximate): front, front-left, front-right, back-left, back-right.
fn nuscenes_mount(s: u32) -> Pose {
    let (x, y, yaw): (f64, f64, f64) =
        [(3.4, 0.0, 0.0), (2.4, 0.8, 1.54), (2.4, -0.8, -1.54), (-0.6, 0.8, 3.1), (-0.6, -0.8, -3.1)][s as usize];
    Pose { translation: [x, y, 0.5], rotation: [(yaw / 2.0).cos(), 0.0, 0.0, (yaw / 2.0).sin()] }
}

fn median(mut v: Vec<u64>) -> u64 {
    v.sort_unstable();
    v.get(v.len() / 2).copied().unwrap_or(0)
}

fn report(name: &str, times: &[StageTimes]) {
    if times.is_empty() {
        return; // filtered out on the command line
    }
    let m = |f: &dyn Fn(&StageTimes) -> u64| median(times.iter().map(f).collect()) as f64 / 1e6;
    eprintln!(
        "{name}: median ms: aggregation {:.3}, preprocessing {:.3}, render [{:.3} {:.3} {:.3} {:.3}], backbone+fpn {:.3}, heads {:.3}, decode+nms {:.3}, total {:.3}",
        m(&|t| t.aggregation_ns),
        m(&|t| t.preprocessing_ns),
        m(&|t| t.rendering_ns[0]),
        m(&|t| t.rendering_ns[1]),
        m(&|t| t.rendering_ns[2]),
        m(&|t| t.rendering_ns[3]),
        m(&|t| t.backbone_ns),
        m(&|t| t.heads_ns),
        m(&|t| t.nms_ns),
        m(&|t| t.total_ns),
    );
}

fn bench(c: &mut Criterion) {
    let size = if std::env::var("KPBEV_BENCH_SIZE").as_deref() == Ok("compact") { Size::Compact } else { Size::Paper };
    let astyx = astyx_frames();
    let nusc = nuscenes_sweeps();
    if astyx.is_empty() {
        eprintln!("skipping Astyx benches: dataset absent");
    }
    if nusc.len() < 25 {
        eprintln!("skipping nuScenes benches: fewer than 25 radar files");
    }
    let clock: &'static Mono = Box::leak(Box::new(Mono(Instant::now())));
    let mut g = c.benchmark_group("detect");
    g.sample_size(10);
    for p in Preset::ALL {
        for (grid, label) in [(GridKind::Astyx, "astyx"), (GridKind::Nuscenes, "nuscenes")] {
            let (sensors, sweeps) = if grid == GridKind::Astyx { (1, 1) } else { (5, 5) };
            if (grid == GridKind::Astyx && astyx.is_empty()) || (grid == GridKind::Nuscenes && nusc.len() < 25) {
                continue;
            }
            let cfg = preset_config(p, grid, size);
            let model = new_random_model(&cfg, 1, Dtype::F32).expect("model");
            let caps = Capacities {
                max_sensors: sensors,
                sweeps_per_sensor: sweeps,
                max_points_per_sweep: 10_000,
                max_detections: 500,
            };
            let mut arena = vec![0u8; arena_bytes(&model, &caps).expect("arena")];
            let mut det = Detector::new(&model, &caps, &mut arena).expect("detector");
            det.set_clock(clock);
            let mut out = vec![Detection::default(); 500];
            let mut times = Vec::new();
            let mut frame = 0usize;
            let name = format!("{}/{label}", p.name());
            g.bench_function(&name, |b| {
                b.iter(|| {
                    frame += 1;
                    let t = frame as u64 * 77_000;
                    if grid == GridKind::Astyx {
                        det.reset().expect("reset");
                        det.push_sweep(0, t, &Pose::IDENTITY, &Pose::IDENTITY, &astyx[frame % astyx.len()])
                            .expect("push");
                    } else {
                        for s in 0..5 {
                            det.push_sweep(
                                s,
                                t,
                                &nuscenes_mount(s),
                                &Pose::IDENTITY,
                                &nusc[(frame + s as usize) % nusc.len()],
                            )
                            .expect("push");
                        }
                    }
                    let n = det.detect(t, &Pose::IDENTITY, &mut out).expect("detect");
                    times.push(*det.stage_times());
                    n
                })
            });
            report(&name, &times);
        }
    }
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
