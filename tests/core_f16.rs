//! The f16 path (weights and point / anchor / grid features in f16, f32 accumulation) against
//! f32 on real frames, same weights. The bound is documented in `docs/precision.md`.

use crate::common::*;
use kpbev::model_file::Dtype;
use kpbev_core::{Precision, Preset};

#[test]
fn f16_stays_close_to_f32() {
    let Some(frames) = astyx_frames(200..203) else { return };
    let caps = caps(1);
    for p in Preset::ALL {
        let cfg = reduced_config(p);
        // The f32 model holds the f16-rounded weights, so only storage and feature rounding differ.
        let m16 = model(&cfg, 4, Dtype::F16);
        let mut d16 = detector(&m16, &caps);
        assert_eq!(d16.precision(), Precision::F16);
        let tensors: Vec<_> = kpbev::model_file::random_model(&cfg, 4)
            .unwrap()
            .into_iter()
            .map(|(n, s, v)| (n, s, v.into_iter().map(|x| half::f16::from_f32(x).to_f32()).collect()))
            .collect();
        let m32 = kpbev::model_file::write_model(&cfg, &tensors, Dtype::F32);
        let mut d32 = detector(&m32, &caps);
        let (mut o16, mut o32) = (out_buf(&caps), out_buf(&caps));
        let mut worst = 0.0f32;
        for pts in &frames {
            for (d, o) in [(&mut d16, &mut o16), (&mut d32, &mut o32)] {
                d.reset().expect("reset");
                d.push_sweep(0, 0, &kpbev_core::Pose::IDENTITY, &kpbev_core::Pose::IDENTITY, pts).unwrap();
                d.detect(0, &kpbev_core::Pose::IDENTITY, o).unwrap();
            }
            let (c16, r16) = d16.head_maps().map(|(c, r)| (c.to_vec(), r.to_vec())).unwrap();
            let (c32, r32) = d32.head_maps().map(|(c, r)| (c.to_vec(), r.to_vec())).unwrap();
            for (a, b) in c16.iter().chain(r16.iter()).zip(c32.iter().chain(r32.iter())) {
                worst = worst.max((a - b).abs() / b.abs().max(1.0));
            }
        }
        eprintln!("{}: f16 vs f32 head maps, max |Δ| / max(1, |ref|) = {worst:.2e}", p.name());
        // Measured (docs/precision.md): ≤ 8e-4 without multi-scale KPBEV, ≤ 8.5e-3 with it.
        let bound = if matches!(p, Preset::KpbevMs | Preset::KpPillarsBevMs) { 1e-2 } else { 2e-3 };
        assert!(worst < bound, "{}: f16 deviates by {worst} (bound {bound})", p.name());
    }
}
