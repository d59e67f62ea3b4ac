//! The nuScenes radar PCD reader on arbitrary bytes: an error or points, never a panic.
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    if let Ok(points) = kpbev::pcd::parse(data) {
        for p in &points {
            let _ = p.radar_point();
            let _ = p.passes_default_filters();
        }
    }
});
