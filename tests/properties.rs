//! Property tests (proptest): the grid hash against brute force on random clouds and extents,
//! rotated IoU, NMS, pose composition, and invariance of the detections to a rigid motion of
//! the whole world frame.

use proptest::prelude::*;

use crate::common::*;
use kpbev_core::internal::grid::anchors::{build_anchors, cell_of, Anchors};
use kpbev_core::internal::grid::hash::{slots_for, CellTable};
use kpbev_core::internal::model::config::Grid;
use kpbev_core::internal::post::iou::{rotated_iou, BevBox};
use kpbev_core::internal::post::nms::{nms, sort_candidates, Candidate};
use kpbev_core::Pose;

fn bev() -> impl Strategy<Value = BevBox> {
    (-20.0f32..20.0, -20.0f32..20.0, -4.0f32..4.0, 0.2f32..8.0, 0.2f32..4.0)
        .prop_map(|(x, y, yaw, length, width)| BevBox { x, y, yaw, length, width })
}

fn quat(yaw: f64, pitch: f64, roll: f64) -> [f64; 4] {
    let (cy, sy) = ((yaw / 2.0).cos(), (yaw / 2.0).sin());
    let (cp, sp) = ((pitch / 2.0).cos(), (pitch / 2.0).sin());
    let (cr, sr) = ((roll / 2.0).cos(), (roll / 2.0).sin());
    [cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy, cr * sp * cy + sr * cp * sy, cr * cp * sy - sr * sp * cy]
}

/// `a ∘ b` of poses, through the core's matrices, back to a pose (for test inputs).
fn compose(a: &Pose, b: &Pose) -> Pose {
    let m = a.matrix().compose(&b.matrix()).m;
    // Rotation matrix → quaternion (Shepperd), enough for proper rotations.
    let tr = m[0][0] + m[1][1] + m[2][2];
    let w = (1.0 + tr).max(0.0).sqrt() / 2.0;
    let q = if w > 1e-3 {
        [w, (m[2][1] - m[1][2]) / (4.0 * w), (m[0][2] - m[2][0]) / (4.0 * w), (m[1][0] - m[0][1]) / (4.0 * w)]
    } else {
        let x = (1.0 + m[0][0] - m[1][1] - m[2][2]).max(0.0).sqrt() / 2.0;
        [(m[2][1] - m[1][2]) / (4.0 * x), x, (m[0][1] + m[1][0]) / (4.0 * x), (m[0][2] + m[2][0]) / (4.0 * x)]
    };
    Pose { translation: [m[0][3], m[1][3], m[2][3]], rotation: q }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 64, ..ProptestConfig::default() })]

    #[test]
    fn grid_hash_matches_brute_force(
        pts in prop::collection::vec((0.0f32..1.0, 0.0f32..1.0), 1..400),
        x_min in -100.0f32..100.0, y_min in -100.0f32..100.0, blocks in 1usize..8, scale in 0usize..4,
    ) {
        let grid = Grid { x_min, x_max: x_min + 8.0 * blocks as f32, y_min, y_max: y_min + 8.0 * blocks as f32, cell: 0.5 };
        let pos: Vec<f32> = pts.iter().flat_map(|(a, b)| [x_min + a * (grid.x_max - x_min), y_min + b * (grid.y_max - y_min)]).collect();
        let n = pts.len();
        let slots = slots_for(n);
        let (mut keys, mut vals) = (vec![0u64; slots], vec![0u32; slots]);
        let mut table = CellTable::new(&mut keys, &mut vals);
        let (mut cell, mut count, mut cen) = (vec![0u32; n], vec![0u32; n], vec![0f32; 2 * n]);
        let mut anchors = Anchors { cell: &mut cell, count: &mut count, centroid: &mut cen, len: 0 };
        let mut pa = vec![0u32; n];
        build_anchors(&grid, scale, &pos, n, &mut table, &mut anchors, &mut pa).expect("anchors");
        let w = grid.width(scale);
        let mut distinct: Vec<usize> = Vec::new();
        for i in 0..n {
            let (ix, iy) = cell_of(&grid, scale, pos[2 * i], pos[2 * i + 1]);
            prop_assert!(ix < w && iy < grid.height(scale));
            let c = iy * w + ix;
            if !distinct.contains(&c) {
                distinct.push(c);
            }
            prop_assert_eq!(anchors.cell[pa[i] as usize] as usize, c);
        }
        prop_assert_eq!(anchors.len, distinct.len());
        for (a, &c) in distinct.iter().enumerate() {
            prop_assert_eq!(anchors.cell[a] as usize, c);
        }
    }

    #[test]
    fn rotated_iou_is_a_symmetric_fraction(a in bev(), b in bev()) {
        let ab = rotated_iou(&a, &b);
        prop_assert_eq!(ab.to_bits(), rotated_iou(&b, &a).to_bits());
        prop_assert!((0.0..=1.0).contains(&ab));
        prop_assert_eq!(rotated_iou(&a, &a), 1.0);
    }

    #[test]
    fn nms_keeps_a_sorted_subset_without_overlaps(
        boxes in prop::collection::vec((bev(), 0.0f32..1.0, 0u32..3), 0..60), thr in 0.0f32..1.0,
    ) {
        let mut c: Vec<Candidate> = boxes.iter().enumerate().map(|(i, (b, s, k))| Candidate { bev: *b, score: *s, class_id: *k, cell: i as u32 }).collect();
        sort_candidates(&mut c);
        let mut keep = vec![0u32; c.len()];
        let n = nms(&c, thr, &mut keep);
        let kept = &keep[..n];
        for w in kept.windows(2) {
            prop_assert!(w[0] < w[1]);
            prop_assert!(c[w[0] as usize].score >= c[w[1] as usize].score);
        }
        for (i, &a) in kept.iter().enumerate() {
            for &b in &kept[i + 1..] {
                let (a, b) = (&c[a as usize], &c[b as usize]);
                if a.class_id == b.class_id {
                    prop_assert!(rotated_iou(&a.bev, &b.bev) <= thr);
                }
            }
        }
    }

    #[test]
    fn pose_composition_is_associative_and_inverts(
        t in prop::array::uniform3(-50.0f64..50.0), r in prop::array::uniform3(-3.0f64..3.0),
        u in prop::array::uniform3(-50.0f64..50.0), s in prop::array::uniform3(-3.0f64..3.0),
        p in prop::array::uniform3(-20.0f64..20.0),
    ) {
        let a = Pose { translation: t, rotation: quat(r[0], r[1], r[2]) };
        let b = Pose { translation: u, rotation: quat(s[0], s[1], s[2]) };
        prop_assert!(a.is_valid() && b.is_valid());
        let ab = a.matrix().compose(&b.matrix());
        let seq = a.matrix().apply(b.matrix().apply(p));
        let once = ab.apply(p);
        let back = ab.inverse().apply(once);
        for i in 0..3 {
            prop_assert!((seq[i] - once[i]).abs() < 1e-9);
            prop_assert!((back[i] - p[i]).abs() < 1e-9);
        }
    }
}

/// Moving the whole world frame by a rigid motion `G` (every ego_to_world becomes G ∘ pose)
/// leaves the detections, which are in the ego frame, unchanged within rounding.
#[test]
fn detections_do_not_depend_on_the_world_frame() {
    let Some(frames) = astyx_frames(50..52) else { return };
    let caps = caps(2);
    let (_, model) = &reduced_models()[7];
    let run = |g: &Pose| {
        let mut det = detector(model, &caps);
        let mut out = out_buf(&caps);
        let mut all = Vec::new();
        for (i, pts) in frames.iter().enumerate() {
            let t = 1_000_000 + 60_000 * i as u64;
            let ego = compose(g, &pose(3.0 * i as f64, 0.4 * i as f64, 0.05 * i as f64));
            push_frame(&mut det, 2, t, &ego, pts);
            let n = det.detect(t, &ego, &mut out).unwrap();
            all.push(out[..n].to_vec());
        }
        all
    };
    let base = run(&Pose::IDENTITY);
    for g in [
        Pose { translation: [1234.5, -987.25, 3.0], rotation: quat(0.7, 0.0, 0.0) },
        Pose { translation: [-50000.0, 20000.0, -12.0], rotation: quat(-2.9, 0.01, -0.02) },
    ] {
        let moved = run(&g);
        for (a, b) in base.iter().zip(moved.iter()) {
            assert!(a.len() >= 20);
            // Rounding of the world coordinates may flip a near-tie; require the boxes to
            // match one to one with tiny differences for all but a few.
            let close = a
                .iter()
                .filter(|d| {
                    b.iter().any(|e| {
                        e.class_id == d.class_id
                            && (e.x - d.x).abs() < 1e-2
                            && (e.y - d.y).abs() < 1e-2
                            && (e.score - d.score).abs() < 1e-3
                    })
                })
                .count();
            assert!(close as f64 >= 0.95 * a.len() as f64, "{close} of {} boxes unchanged", a.len());
            assert!((a.len() as i64 - b.len() as i64).abs() <= (a.len() / 20 + 1) as i64);
        }
    }
}
