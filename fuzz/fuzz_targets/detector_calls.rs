//! Sequences of `push_sweep` / `detect` / `reset` decoded from bytes (sensor ids, timestamps,
//! poses with any bit pattern, points with NaN/∞) on a small real model: never a panic, and two
//! detectors fed the same sequence stay bit-identical.
#![no_main]

use kpbev::fuzz_input::{run_calls, Outcome};
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let a: Outcome = run_calls(data);
    let b: Outcome = run_calls(data);
    assert_eq!(a, b, "same calls, different answers");
});
