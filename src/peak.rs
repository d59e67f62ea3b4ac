//! This machine's f32 multiply-add peak, measured: independent chains of the 1×1 kernel's own
//! step (`fast_step::madd_lanes`: one fused multiply-add of [`LANES`] lanes, 8 with AVX2 + FMA
//! and 16 where the build targets AVX-512, e.g. `-C target-cpu=native` on a server x86; a
//! multiply and an add where the build has no FMA), enough chains to cover the FMA latency of
//! two pipes. The theoretical peak it is compared with is `cores × clock × lanes × 2 pipes × 2`,
//! the clock read from `/proc/cpuinfo`.

use std::hint::black_box;
use std::time::Instant;

use kpbev_core::internal::nn::fast_step::{madd_lanes, FUSED};

/// Independent accumulator vectors (FMA latency 4–5 cycles × 2 pipes < 12).
const CHAINS: usize = 12;
/// f32 lanes per vector of this build's widest FMA (the kernel's).
pub use kpbev_core::internal::nn::fast_step::LANES;

#[inline(never)]
fn chains(n: u64, a: f32, b: f32) -> [[f32; LANES]; CHAINS] {
    let a = [a; LANES];
    let mut acc = [[0.0f32; LANES]; CHAINS];
    for (i, r) in acc.iter_mut().enumerate() {
        for (j, v) in r.iter_mut().enumerate() {
            *v = (i * LANES + j) as f32 * 1e-3;
        }
    }
    for _ in 0..n {
        for r in acc.iter_mut() {
            madd_lanes(r, &a, b, FUSED);
        }
    }
    acc
}

/// Measured GFLOP/s of one thread over about `seconds`.
pub fn fma_gflops_one_thread(seconds: f64) -> f64 {
    let n = 1_000_000u64;
    let mut done = 0u64;
    let t = Instant::now();
    while t.elapsed().as_secs_f64() < seconds {
        black_box(chains(black_box(n), black_box(0.999_999), black_box(1e-6)));
        done += n;
    }
    (done as f64 * (CHAINS * LANES * 2) as f64) / t.elapsed().as_secs_f64() / 1e9
}

/// Measured GFLOP/s with `threads` threads at once (each its own chains).
pub fn fma_gflops(threads: usize, seconds: f64) -> f64 {
    std::thread::scope(|s| {
        let hs: Vec<_> = (0..threads.max(1)).map(|_| s.spawn(move || fma_gflops_one_thread(seconds))).collect();
        hs.into_iter().map(|h| h.join().unwrap_or(0.0)).sum()
    })
}

/// The clock of CPU 0 in MHz as `/proc/cpuinfo` states it (nominal on most VMs), if readable.
pub fn cpu_mhz() -> Option<f64> {
    let s = std::fs::read_to_string("/proc/cpuinfo").ok()?;
    s.lines().find(|l| l.starts_with("cpu MHz"))?.split(':').nth(1)?.trim().parse().ok()
}

/// Theoretical f32 peak in GFLOP/s of `threads` cores at `mhz` with two [`LANES`]-wide FMA pipes.
pub fn theoretical_gflops(threads: usize, mhz: f64) -> f64 {
    threads as f64 * mhz * 1e-3 * (LANES * 2 * 2) as f64
}

/// Whether this build's kernels (and the chains) use FMA instructions.
pub fn has_fma() -> bool {
    cfg!(target_feature = "fma")
}

/// The lines `kpbev bench --peak` prints: measured peak of `threads` threads and, where the
/// clock is known, the theoretical peak at that clock and the ratio.
pub fn report(threads: usize, seconds: f64) -> String {
    let got = fma_gflops(threads, seconds);
    let fma = if has_fma() { "FMA instructions" } else { "no FMA in this build: use -C target-cpu=native" };
    let mut t = format!("fma peak ({threads} thread(s), this build, {fma}, {LANES} lanes): {got:.1} GFLOP/s\n");
    if let Some(mhz) = cpu_mhz() {
        let th = theoretical_gflops(threads, mhz);
        t.push_str(&format!(
            "theoretical at the nominal {mhz:.0} MHz (2 pipes x {LANES} lanes x 2 flops): {th:.1} GFLOP/s; measured = {:.0} % (boost clocks exceed 100 %)\n",
            100.0 * got / th
        ));
    }
    t
}
