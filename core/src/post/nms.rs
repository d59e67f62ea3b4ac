//! Greedy rotated non-maximum suppression, per class, over a caller-owned candidate slice.

use core::cmp::Ordering;

use super::iou::{rotated_iou, BevBox};

/// A decoded box before NMS.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Candidate {
    /// The box in the BEV plane.
    pub bev: BevBox,
    /// Confidence.
    pub score: f32,
    /// Class index.
    pub class_id: u32,
    /// Index of the head cell that produced the box (a deterministic tie-break).
    pub cell: u32,
}

/// The order of [`sort_candidates`]: descending score (`f32::total_cmp`), then ascending `cell`,
/// then ascending `class_id`, then the box fields by `total_cmp` so that the order is total on
/// bit patterns and the sorted result does not depend on the input order.
fn order(a: &Candidate, b: &Candidate) -> Ordering {
    b.score
        .total_cmp(&a.score)
        .then(a.cell.cmp(&b.cell))
        .then(a.class_id.cmp(&b.class_id))
        .then(a.bev.x.total_cmp(&b.bev.x))
        .then(a.bev.y.total_cmp(&b.bev.y))
        .then(a.bev.yaw.total_cmp(&b.bev.yaw))
        .then(a.bev.length.total_cmp(&b.bev.length))
        .then(a.bev.width.total_cmp(&b.bev.width))
}

/// Sorts candidates by descending score, ties by lower `cell`, then lower `class_id` (then the box
/// fields, so that equal keys still sort the same whatever the input order). A total,
/// deterministic order via `f32::total_cmp`; in place, no allocation.
///
/// Under `total_cmp` a positive NaN score ranks above every number and a negative NaN below;
/// callers are expected to have dropped non-finite scores (e.g. by the score threshold) first.
pub fn sort_candidates(c: &mut [Candidate]) {
    c.sort_unstable_by(order);
}

/// Greedy NMS over `sorted` (already sorted by `sort_candidates`): a candidate is kept unless a
/// kept candidate of the same `class_id` has IoU > `iou_threshold` with it. Writes the indices
/// of kept candidates, in order, into `keep` and returns how many; stops when `keep` is full
/// (equal to the first `keep.len()` of the full result). O(len · keep.len()) IoUs.
pub fn nms(sorted: &[Candidate], iou_threshold: f32, keep: &mut [u32]) -> usize {
    let class_of = |i: usize| sorted.get(i).map(|c| c.class_id);
    let box_of = |i: usize| sorted.get(i).map(|c| c.bev);
    nms_with(sorted.len(), &class_of, &box_of, iou_threshold, keep)
}

/// [`nms`] over `n` candidates given by accessors (for boxes kept outside a `Candidate`
/// slice, e.g. in the arena); `class_of(i)` / `box_of(i)` describe candidate `i` in sort order.
pub fn nms_with(
    n: usize,
    class_of: &dyn Fn(usize) -> Option<u32>,
    box_of: &dyn Fn(usize) -> Option<BevBox>,
    iou_threshold: f32,
    keep: &mut [u32],
) -> usize {
    let mut kept_n = 0usize;
    for i in 0..n {
        if kept_n >= keep.len() {
            break;
        }
        let Ok(index) = u32::try_from(i) else {
            break;
        };
        let (Some(class), Some(bev)) = (class_of(i), box_of(i)) else { continue };
        // `kept_n < keep.len()` (checked above).
        let kept = keep.split_at(kept_n).0;
        let suppressed = kept.iter().any(|&k| {
            let k = k as usize;
            class_of(k) == Some(class) && box_of(k).is_some_and(|other| overlaps(&other, &bev, iou_threshold))
        });
        if !suppressed {
            if let Some(slot) = keep.get_mut(kept_n) {
                *slot = index;
                kept_n += 1;
            }
        }
    }
    kept_n
}

fn overlaps(a: &BevBox, b: &BevBox, iou_threshold: f32) -> bool {
    rotated_iou(a, b) > iou_threshold
}

#[cfg(test)]
mod tests {
    extern crate std;

    use super::*;
    use std::vec::Vec;

    use crate::test_rng::Rng;

    /// A cluttered scene: boxes around a few centres so that many overlap, a few classes, scores
    /// quantised so that ties happen, cells that sometimes repeat.
    fn random_candidates(r: &mut Rng, n: usize) -> Vec<Candidate> {
        let centres: Vec<(f32, f32)> = (0..4).map(|_| (r.range(-6.0, 6.0), r.range(-6.0, 6.0))).collect();
        (0..n)
            .map(|_| {
                let (cx, cy) = centres[r.below(centres.len() as u64) as usize];
                Candidate {
                    bev: BevBox {
                        x: cx + r.range(-1.0, 1.0),
                        y: cy + r.range(-1.0, 1.0),
                        yaw: r.range(-3.2, 3.2),
                        length: r.range(1.0, 5.0),
                        width: r.range(0.8, 2.5),
                    },
                    score: r.below(20) as f32 / 20.0,
                    class_id: r.below(3) as u32,
                    cell: r.below(2 * n as u64 + 1) as u32,
                }
            })
            .collect()
    }

    fn run(sorted: &[Candidate], thr: f32, cap: usize) -> Vec<u32> {
        let mut keep = std::vec![u32::MAX; cap];
        let n = nms(sorted, thr, &mut keep);
        assert!(n <= cap);
        assert!(keep[n..].iter().all(|&k| k == u32::MAX), "wrote past the returned count");
        keep.truncate(n);
        keep
    }

    fn iou(c: &[Candidate], i: u32, j: u32) -> f32 {
        rotated_iou(&c[i as usize].bev, &c[j as usize].bev)
    }

    fn bits(c: &Candidate) -> [u32; 8] {
        let b = c.bev;
        [
            b.x.to_bits(),
            b.y.to_bits(),
            b.yaw.to_bits(),
            b.length.to_bits(),
            b.width.to_bits(),
            c.score.to_bits(),
            c.class_id,
            c.cell,
        ]
    }

    #[test]
    fn sort_order_is_total_and_input_independent() {
        let mut r = Rng(11);
        for round in 0..200 {
            let n = r.below(80) as usize;
            let mut c = random_candidates(&mut r, n);
            let original = c.clone();
            sort_candidates(&mut c);
            for w in c.windows(2) {
                let (a, b) = (&w[0], &w[1]);
                assert!(a.score >= b.score, "round {round}: not descending");
                if a.score == b.score {
                    assert!(a.cell < b.cell || (a.cell == b.cell && a.class_id <= b.class_id));
                }
            }
            // A permutation of the input.
            let mut x: Vec<_> = original.iter().map(bits).collect();
            let mut y: Vec<_> = c.iter().map(bits).collect();
            x.sort_unstable();
            y.sort_unstable();
            assert_eq!(x, y);
            // The same result from a shuffled copy.
            let mut shuffled = original.clone();
            for i in (1..shuffled.len()).rev() {
                shuffled.swap(i, r.below(i as u64 + 1) as usize);
            }
            sort_candidates(&mut shuffled);
            let a: Vec<_> = c.iter().map(bits).collect();
            let b: Vec<_> = shuffled.iter().map(bits).collect();
            assert_eq!(a, b);
        }
    }

    #[test]
    fn nms_invariants_on_random_sets() {
        let mut r = Rng(12);
        let mut suppressed_total = 0usize;
        let mut truncated_runs = 0usize;
        for round in 0..300 {
            let n = r.below(120) as usize;
            let mut c = random_candidates(&mut r, n);
            sort_candidates(&mut c);
            let thr = [0.0, 0.1, 0.3, 0.5, 0.7][r.below(5) as usize];

            let full = run(&c, thr, n);
            // Subset, strictly increasing indices, hence in sort order (non-increasing score).
            assert!(full.iter().all(|&k| (k as usize) < n));
            assert!(full.windows(2).all(|w| w[0] < w[1]), "round {round}");
            assert!(full.windows(2).all(|w| c[w[0] as usize].score >= c[w[1] as usize].score));
            // Kept boxes of one class do not overlap beyond the threshold.
            for (a, &i) in full.iter().enumerate() {
                for &j in &full[a + 1..] {
                    if c[i as usize].class_id == c[j as usize].class_id {
                        assert!(iou(&c, i, j) <= thr, "round {round}: kept {i} and {j} overlap");
                    }
                }
            }
            // Every dropped candidate is suppressed by an earlier kept one of its class.
            for d in 0..n as u32 {
                if full.contains(&d) {
                    continue;
                }
                suppressed_total += 1;
                let by = full
                    .iter()
                    .take_while(|&&k| k < d)
                    .any(|&k| c[k as usize].class_id == c[d as usize].class_id && iou(&c, k, d) > thr);
                assert!(by, "round {round}: {d} dropped without a suppressor");
            }
            // Determinism.
            assert_eq!(full, run(&c, thr, n));
            // A full `keep` truncates: the result is the prefix of the untruncated one.
            for cap in 0..=full.len() + 2 {
                let part = run(&c, thr, cap);
                assert_eq!(part[..], full[..cap.min(full.len())], "round {round}, cap {cap}");
                if cap < full.len() {
                    truncated_runs += 1;
                }
            }
            // Classes are independent: NMS of one class alone keeps the same boxes.
            for class in 0..3 {
                let idx: Vec<u32> = (0..n as u32).filter(|&i| c[i as usize].class_id == class).collect();
                let only: Vec<Candidate> = idx.iter().map(|&i| c[i as usize]).collect();
                let alone: Vec<u32> = run(&only, thr, only.len()).iter().map(|&k| idx[k as usize]).collect();
                let within: Vec<u32> = full.iter().copied().filter(|&k| c[k as usize].class_id == class).collect();
                assert_eq!(alone, within, "round {round}, class {class}");
            }
            // Threshold 1 keeps everything (up to capacity).
            let all = run(&c, 1.0, n);
            assert_eq!(all, (0..n as u32).collect::<Vec<_>>());
            let cap = n / 2;
            assert_eq!(run(&c, 1.0, cap), (0..cap as u32).collect::<Vec<_>>());
        }
        assert!(suppressed_total > 1000, "the generator must cause suppression: {suppressed_total}");
        assert!(truncated_runs > 100);
    }

    #[test]
    fn different_classes_never_suppress() {
        let b = BevBox { x: 1.0, y: 2.0, yaw: 0.4, length: 4.0, width: 2.0 };
        let c: Vec<Candidate> =
            (0..8).map(|k| Candidate { bev: b, score: 1.0 - k as f32 * 0.1, class_id: k, cell: 0 }).collect();
        assert_eq!(run(&c, 0.0, 8), (0..8).collect::<Vec<_>>());
        let same: Vec<Candidate> = c.iter().map(|x| Candidate { class_id: 5, ..*x }).collect();
        assert_eq!(run(&same, 0.99, 8), std::vec![0]);
    }

    #[test]
    fn edge_cases() {
        let mut keep = [0u32; 4];
        assert_eq!(nms(&[], 0.5, &mut keep), 0);
        let b = BevBox { x: 0.0, y: 0.0, yaw: 0.0, length: 2.0, width: 2.0 };
        let one = [Candidate { bev: b, score: 0.9, class_id: 0, cell: 3 }];
        assert_eq!(nms(&one, 0.5, &mut []), 0);
        assert_eq!(nms(&one, 0.5, &mut keep), 1);
        assert_eq!(keep[0], 0);
        // Touching boxes (IoU 0) survive threshold 0; a NaN threshold suppresses nothing; a negative
        // one keeps one box per class.
        let c = [
            Candidate { bev: b, score: 0.9, class_id: 0, cell: 0 },
            Candidate { bev: BevBox { x: 2.0, ..b }, score: 0.8, class_id: 0, cell: 1 },
            Candidate { bev: b, score: 0.7, class_id: 0, cell: 2 },
        ];
        assert_eq!(run(&c, 0.0, 3), std::vec![0, 1]);
        assert_eq!(run(&c, f32::NAN, 3), std::vec![0, 1, 2]);
        assert_eq!(run(&c, -1.0, 3), std::vec![0]);
        // Invalid boxes neither suppress nor get suppressed.
        let bad = BevBox { x: f32::NAN, ..b };
        let c = [
            Candidate { bev: bad, score: 0.9, class_id: 0, cell: 0 },
            Candidate { bev: b, score: 0.8, class_id: 0, cell: 1 },
            Candidate { bev: bad, score: 0.7, class_id: 0, cell: 2 },
        ];
        assert_eq!(run(&c, 0.5, 3), std::vec![0, 1, 2]);
    }

    #[test]
    fn sort_with_special_scores() {
        let b = BevBox { x: 0.0, y: 0.0, yaw: 0.0, length: 1.0, width: 1.0 };
        let mk = |score: f32, cell: u32| Candidate { bev: b, score, class_id: 0, cell };
        let mut c = [mk(0.5, 9), mk(f32::INFINITY, 1), mk(-0.0, 2), mk(0.0, 3), mk(0.5, 4), mk(-1.0, 5)];
        sort_candidates(&mut c);
        let cells: Vec<u32> = c.iter().map(|x| x.cell).collect();
        assert_eq!(cells, std::vec![1, 4, 9, 3, 2, 5]);
    }
}
