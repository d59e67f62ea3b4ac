//! The dense conv kernels on the shapes of real layers (Astyx grid, compact and paper
//! backbones): the reference kernel, the register-tiled one and the fast one (what the
//! dispatching kernel `Auto` picks), and the fast one split over two threads (`conv2d_par` with
//! `kpbev::threads::TwoThreads`), with GFLOP/s printed per shape and as a fraction of this
//! machine's measured FMA peak (`kpbev::peak`, same build, same thread count): the median of 21
//! timed runs after 3 warm-up runs. Run:
//! `RUSTFLAGS="-C target-cpu=native" cargo bench --bench conv`.

use std::hint::black_box;
use std::time::Instant;

use criterion::{criterion_group, criterion_main, Criterion};
use kpbev_core::internal::model::weights::Packed;
use kpbev_core::internal::nn::conv::{out_size, Call, ConvKernel, ConvShape, Reference};
use kpbev_core::internal::nn::conv_tiled::Tiled;
use kpbev_core::internal::nn::dispatch::{conv2d_par, Auto};

fn bench(c: &mut Criterion) {
    let peak = kpbev::peak::fma_gflops_one_thread(1.0);
    let peak2 = kpbev::peak::fma_gflops(2, 1.0);
    eprintln!(
        "FMA peak (this build, fma {}, {} lanes): {peak:.1} GFLOP/s one thread, {peak2:.1} two",
        kpbev::peak::has_fma(),
        kpbev::peak::LANES
    );
    // (name, c_in, c_out, h, w, k, stride)
    let shapes = [
        ("stem0 64->32 192x192 3x3", 64, 32, 192, 192, 3, 1),
        ("stage0 32->32 96x96 3x3", 32, 32, 96, 96, 3, 1),
        ("stage1 48->48 48x48 3x3", 48, 48, 48, 48, 3, 1),
        ("head 64->64 48x48 3x3", 64, 64, 48, 48, 3, 1),
        ("down 96->48 96x96 3x3 s2", 96, 48, 96, 96, 3, 2),
        ("lateral 96->64 24x24 1x1", 96, 64, 24, 24, 1, 1),
        // The paper backbone's bottleneck 1×1s (widths [24, 48, 64, 96], expansion 4).
        ("reduce 96->24 96x96 1x1", 96, 24, 96, 96, 1, 1),
        ("expand 48->192 48x48 1x1", 48, 192, 48, 48, 1, 1),
        ("reduce 256->64 24x24 1x1", 256, 64, 24, 24, 1, 1),
        ("shortcut 96->192 96x96 1x1 s2", 96, 192, 96, 96, 1, 2),
        // The shortest reduction, where the 1×1 kernel is weakest (docs/benchmarks.md).
        ("short 32->24 96x96 1x1", 32, 24, 96, 96, 1, 1),
    ];
    // `cargo bench --bench conv -- FILTER` times only the rows whose `shape/kernel` name
    // contains FILTER (as criterion runs only those benchmarks), e.g. `-- 1x1`.
    let filter = std::env::args().skip(1).find(|a| !a.starts_with('-')).unwrap_or_default();
    let two = kpbev::threads::TwoThreads::new().expect("the fork's worker thread");
    let mut g = c.benchmark_group("conv");
    g.sample_size(10);
    for (name, c_in, c_out, h, w, k, stride) in shapes {
        let x: Vec<f32> = (0..c_in * h * w).map(|i| ((i * 7919) % 1000) as f32 / 1000.0 - 0.5).collect();
        let wt: Vec<f32> = (0..c_out * c_in * k * k).map(|i| ((i * 104729) % 1000) as f32 / 5000.0 - 0.1).collect();
        let b = vec![0.1f32; c_out];
        let layer = Packed { w: &wt, bias: &b, kernel_points: &[], c_in, c_out };
        let s = ConvShape { h, w, k, stride };
        let (oh, ow) = (out_size(h, k, stride), out_size(w, k, stride));
        let mut out = vec![0.0f32; c_out * oh * ow];
        let flops = 2.0 * (c_out * c_in * k * k * oh * ow) as f64;
        for kernel in ["reference", "tiled", "dispatch", "two threads"] {
            if (kernel == "tiled" && stride != 1) || !format!("{name}/{kernel}").contains(&filter) {
                continue;
            }
            let run = |out: &mut [f32]| {
                let c = Call::dense(black_box(&x[..]), s, false, true);
                match kernel {
                    "reference" => _ = Reference::conv(c, &layer, out),
                    "tiled" => _ = Tiled::conv(c, &layer, out),
                    "dispatch" => _ = Auto::conv(c, &layer, out),
                    _ => conv2d_par(c, &layer, out, Some(&two)),
                }
            };
            // Warm up (caches, and the two-thread pool's workers), then time.
            for _ in 0..3 {
                run(&mut out);
            }
            let mut times: Vec<f64> = (0..21)
                .map(|_| {
                    let t = Instant::now();
                    run(&mut out);
                    t.elapsed().as_secs_f64()
                })
                .collect();
            times.sort_by(f64::total_cmp);
            let secs = times[times.len() / 2];
            let gf = flops / secs / 1e9;
            let pk = if kernel == "two threads" { peak2 } else { peak };
            eprintln!("{name} [{kernel}]: {:.2} ms, {gf:.2} GFLOP/s, {:.0} % of peak", secs * 1e3, 100.0 * gf / pk);
            g.bench_function(format!("{name}/{kernel}"), |bch| bch.iter(|| run(&mut out)));
        }
    }
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
