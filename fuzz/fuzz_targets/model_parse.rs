//! Model-file parsing: `arena_bytes` and `Detector::new` on arbitrary bytes never panic, and
//! agree with each other.
#![no_main]

use kpbev_core::{arena_bytes, Capacities, Detector};
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let caps = Capacities { max_sensors: 1, sweeps_per_sensor: 1, max_points_per_sweep: 64, max_detections: 16 };
    match arena_bytes(data, &caps) {
        Ok(n) if n <= 64 << 20 => {
            let mut arena = vec![0u8; n];
            assert!(Detector::new(data, &caps, &mut arena).is_ok(), "arena_bytes accepted what new rejects");
        }
        Ok(_) => {}
        Err(e) => {
            let mut arena = vec![0u8; 4096];
            assert!(Detector::new(data, &caps, &mut arena).is_err(), "new accepted what arena_bytes rejects: {e}");
        }
    }
});
