//! Link check: `kpbev-core` as part of a `#![no_std]`, `#![no_main]` binary.
//!
//! How it is built (`bash nostd-check/build.sh` does exactly this):
//!   1. preferred: a bare-metal target, so that std cannot sneak in — there is no std for it:
//!        rustup target add thumbv7em-none-eabihf     (skipped when already installed)
//!        cargo build --release --target thumbv7em-none-eabihf
//!      (run in `nostd-check/`; links with rust-lld, no linker script needed: `_start` below is
//!      the entry and the root that keeps the detector's code through `--gc-sections`).
//!   2. fallback, only when that target cannot be installed (no network for rustup): the host
//!      target, without the C start files:
//!        cargo rustc --release -- -C link-arg=-nostartfiles -C link-arg=-lc
//!      (libc only supplies memcpy/memset/memcmp/bcmp, which bare targets get from
//!      compiler_builtins; a `rust_eh_personality` stub satisfies the host's unwinding `core`.
//!      This proves less: the host has a std, it is just not linked).
//!
//! The program is never run. `Detector::new` would fail on the empty model; `black_box`
//! keeps the compiler from proving that, so `new`, `push_sweep`, `detect` and everything
//! they call must be compiled and linked.
#![no_std]
#![no_main]

use core::hint::black_box;
use core::panic::PanicInfo;

use kpbev_core::{arena_bytes, Capacities, Detection, Detector, Pose, RadarPoint};

/// Not a real model: this binary only has to link.
static MODEL: &[u8] = &[];

const MAX_DETECTIONS: usize = 8;

#[panic_handler]
fn panic(_info: &PanicInfo) -> ! {
    loop {
        core::hint::spin_loop();
    }
}

/// Host fallback only: the host's precompiled `core` is built with unwinding and refers to
/// this symbol; nothing calls it (panic = "abort"). Bare targets do not need it.
#[cfg(not(target_os = "none"))]
#[no_mangle]
pub extern "C" fn rust_eh_personality() {}

/// The entry point (no C runtime, no `main`).
#[no_mangle]
pub extern "C" fn _start() -> ! {
    black_box(run());
    loop {
        core::hint::spin_loop();
    }
}

fn run() -> usize {
    let caps = Capacities {
        max_sensors: 1,
        sweeps_per_sensor: 5,
        max_points_per_sweep: 16,
        max_detections: MAX_DETECTIONS as u32,
    };
    let model = black_box(MODEL);
    let needed = arena_bytes(model, black_box(&caps)).unwrap_or(0);
    let mut arena = [0u8; 4096];
    let mut det = match Detector::new(model, black_box(&caps), black_box(&mut arena[..])) {
        Ok(det) => det,
        Err(_) => return needed,
    };
    let points = black_box([RadarPoint::default(); 4]);
    if det.push_sweep(0, black_box(1_000), &Pose::IDENTITY, &Pose::IDENTITY, &points).is_err() {
        return needed;
    }
    let mut out = [Detection::default(); MAX_DETECTIONS];
    let n = det.detect(black_box(1_000), &Pose::IDENTITY, &mut out).unwrap_or(0);
    black_box(&out);
    n + needed
}
