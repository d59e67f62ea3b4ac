//! The results-JSON reader (nuScenes submission layout) and the evaluator on what it accepts:
//! never a panic.
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    if let Ok(text) = std::str::from_utf8(data) {
        if let Ok(sub) = kpbev::eval::Submission::from_json(text) {
            if sub.validate(Some(kpbev::eval::MAX_BOXES_PER_SAMPLE)).is_ok() && sub.num_boxes() < 2000 {
                let _ = kpbev::eval::evaluate(&sub, &sub, false);
            }
        }
    }
});
