//! The Astyx radar-text and label-JSON readers on arbitrary text: never a panic.
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    if let Ok(text) = std::str::from_utf8(data) {
        let _ = kpbev::astyx::parse_points(text);
        let _ = kpbev::astyx::parse_objects(text);
    }
});
