//! Determinism: two detectors in different arenas fed the same sequence give bit-identical
//! detections; `reset` and replay give the same bits again. Many boxes per frame, so an empty
//! output cannot pass.

use crate::common::*;

#[test]
fn two_arenas_and_replay_are_bit_identical() {
    let Some(frames) = astyx_frames(100..106) else { return };
    let caps = caps(2);
    for (preset, model) in reduced_models() {
        let mut a = detector(model, &caps);
        let mut b = detector(model, &caps);
        let mut oa = out_buf(&caps);
        let mut ob = out_buf(&caps);
        let run = |det: &mut kpbev_core::Detector<'_>, out: &mut Vec<kpbev_core::Detection>| {
            let mut all = Vec::new();
            for (i, pts) in frames.iter().enumerate() {
                let t = 5_000_000 + i as u64 * 70_000;
                let ego = pose(2.0 * i as f64, 0.5 * i as f64, 0.01 * i as f64);
                push_frame(det, 2, t, &ego, pts);
                let n = det.detect(t, &ego, out).unwrap();
                all.push(bits(&out[..n]));
            }
            all
        };
        let ra = run(&mut a, &mut oa);
        let rb = run(&mut b, &mut ob);
        assert_eq!(ra, rb, "{}: two arenas differ", preset.name());
        a.reset().expect("reset");
        let replay = run(&mut a, &mut oa);
        assert_eq!(ra, replay, "{}: reset + replay differs", preset.name());
        let total: usize = ra.iter().map(|f| f.len()).sum();
        assert!(total >= 20 * frames.len(), "{}: {total} boxes in {} frames", preset.name(), frames.len());
    }
}
