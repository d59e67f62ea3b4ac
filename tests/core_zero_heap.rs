//! Zero heap: `arena_bytes`, `Detector::new`, 20 frames of `push_sweep` (3 sensors) and
//! `detect` allocate and free nothing, for every preset, on real Astyx frames.

use crate::alloc_count::count;
use crate::common::*;
use kpbev_core::{arena_bytes, Detection, Detector};

#[test]
fn no_allocation_in_any_preset() {
    let Some(frames) = astyx_frames(0..20) else { return };
    let caps = caps(3);
    for (preset, model) in reduced_models() {
        let n = arena_bytes(model, &caps).unwrap();
        let mut arena = vec![0u8; n];
        let mut out = vec![Detection::default(); caps.max_detections as usize];
        let (boxes, allocs, frees) = count(|| {
            let n2 = arena_bytes(model, &caps).unwrap();
            assert_eq!(n, n2);
            let mut det = Detector::new(model, &caps, &mut arena).unwrap();
            let mut total = 0;
            for (i, pts) in frames.iter().enumerate() {
                let t = 1_000_000 + i as u64 * 100_000;
                let ego = pose(i as f64 * 1.5, 0.0, 0.0);
                push_frame(&mut det, 3, t, &ego, pts);
                total += det.detect(t, &ego, &mut out).unwrap();
            }
            det.reset().expect("reset");
            total
        });
        assert_eq!((allocs, frees), (0, 0), "{}: heap used", preset.name());
        assert!(boxes >= 20 * 20, "{}: only {boxes} boxes in 20 frames", preset.name());
    }
}
