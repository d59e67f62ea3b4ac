//! Sparse execution (the default) against dense (`Detector::set_dense(true)`) on real Astyx
//! frames: every preset with random weights (BatchNorm away from identity, so every map past
//! the first conv has a nonzero background and the padding band matters), f16 storage, a
//! multi-sensor frame, and the shipped trained models on the full grid. The background is
//! summed in the kernels' own order, so the head maps and the boxes are the same bits.

use std::path::Path;

use crate::common::*;
use kpbev::model_file::Dtype;
use kpbev_core::{Detector, Pose, RadarPoint};

/// Head maps and boxes of one frame, sparse and dense, must be the same bits; the box count.
fn both<'a>(
    sparse: &mut Detector<'a>,
    dense: &mut Detector<'a>,
    sensors: u32,
    pts: &[RadarPoint],
    what: &str,
) -> usize {
    let caps = *sparse.capacities();
    let (mut os, mut od) = (out_buf(&caps), out_buf(&caps));
    let mut n = [0usize; 2];
    for (k, (d, o)) in [(&mut *sparse, &mut os), (&mut *dense, &mut od)].into_iter().enumerate() {
        d.reset().expect("reset");
        push_frame(d, sensors, 0, &Pose::IDENTITY, pts);
        n[k] = d.detect(0, &Pose::IDENTITY, o).unwrap();
    }
    let maps = |d: &mut Detector<'_>| -> Vec<f32> {
        d.head_maps().map(|(c, r)| c.iter().chain(r).copied().collect()).unwrap()
    };
    let (hs, hd) = (maps(sparse), maps(dense));
    let worst = hs.iter().zip(&hd).map(|(a, b)| (a - b).abs()).fold(0f32, f32::max);
    let differ = hs.iter().zip(&hd).filter(|(a, b)| a.to_bits() != b.to_bits()).count();
    assert!(differ == 0, "{what}: {differ} of {} head-map values differ (max {worst:e})", hs.len());
    assert_eq!(bits(&os[..n[0]]), bits(&od[..n[1]]), "{what}: boxes differ");
    n[0]
}

#[test]
fn sparse_equals_dense_for_every_preset() {
    let Some(frames) = astyx_frames(200..203) else { return };
    let caps = caps(2);
    for (p, m) in reduced_models() {
        let (mut s, mut d) = (detector(m, &caps), detector(m, &caps));
        d.set_dense(true);
        for (i, pts) in frames.iter().enumerate() {
            let n = both(&mut s, &mut d, 1, pts, &format!("{} frame {i}", p.name()));
            assert!(n >= 20, "{}: {n} boxes", p.name());
        }
        // Two sensors at different mountings: more occupied cells.
        both(&mut s, &mut d, 2, &frames[0], &format!("{} two sensors", p.name()));
    }
    // f16 storage: the stem reads f16 grids through the tiled kernel.
    let (p, _) = reduced_models()[3];
    let m16 = model(&reduced_config(p), 2, Dtype::F16);
    let (mut s, mut d) = (detector(&m16, &caps), detector(&m16, &caps));
    d.set_dense(true);
    both(&mut s, &mut d, 1, &frames[1], &format!("{} f16", p.name()));
}

#[test]
fn sparse_equals_dense_on_the_shipped_models() {
    let Some(frames) = astyx_frames(320..322) else { return };
    let caps = caps(1);
    for name in ["astyx-kpbev-ms", "astyx-pointpillars-ms"] {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("models").join(format!("{name}.safetensors"));
        let m = std::fs::read(&path).expect("shipped model");
        let (mut s, mut d) = (detector(&m, &caps), detector(&m, &caps));
        d.set_dense(true);
        for (i, pts) in frames.iter().enumerate() {
            both(&mut s, &mut d, 1, pts, &format!("{name} frame {i}"));
        }
    }
}

#[test]
fn a_single_point_leaves_almost_all_background() {
    // One point: the stem computes a 3 × 3 patch, every other map is its background but for
    // the dilated patch and the padding band; sparse still gives the dense maps (a random
    // model's head biases make it emit boxes from the background too).
    let caps = caps(1);
    let one = [RadarPoint { x: 20.0, y: 1.5, v_r: -0.8, rcs: 4.0 }];
    for (p, m) in reduced_models() {
        let (mut s, mut d) = (detector(m, &caps), detector(m, &caps));
        d.set_dense(true);
        let n = both(&mut s, &mut d, 1, &one, &format!("{} one point", p.name()));
        assert!(n > 0, "{}: no box, the CNN did not run", p.name());
    }
}
