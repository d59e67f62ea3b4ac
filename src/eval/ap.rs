//! The devkit's `accumulate` and `calc_ap` (nuscenes/eval/detection/algo.py) for one class
//! and one distance threshold.
//!
//! - `npos` = ground-truth boxes of the class (after filtering). `npos == 0` gives the devkit's
//!   "no predictions" data (precision and confidence all 0), so AP 0.
//! - The predictions of the class, over all samples in `EvalBoxes.all` order, are ranked by
//!   descending score; the devkit sorts `(score, index)` pairs ascending and reverses the list,
//!   so of two equal scores the one with the larger index comes first.
//! - Each prediction in turn takes the nearest not yet taken ground truth of the class in the
//!   sample named by its own `sample_token` (first one on equal distances), by BEV centre
//!   distance; it is a true positive if that distance is `< dist_th` (strict).
//! - No true positive at all also gives "no predictions".
//! - Otherwise `prec = tp_c / (tp_c + fp_c)`, `rec = tp_c / npos` (cumulative sums), and both
//!   precision and confidence are resampled with `np.interp` at `np.linspace(0, 1, 101)` with
//!   `right = 0` (no precision envelope; precision `prec[0]` below the first recall).
//! - `calc_ap`: the 101-point precision from index `round(100 min_recall) + 1` (= 11) on, minus
//!   `min_precision`, clipped at 0, averaged (`np.mean`), divided by `1 - min_precision`.

use std::collections::HashMap;

use super::boxes::{DetectionBox, Submission};
use super::numpy;

/// `DetectionMetricData.nelem`.
pub const NELEM: usize = 101;

/// The devkit's `detection_cvpr_2019` `dist_ths`.
pub const DIST_THS: [f64; 4] = [0.5, 1.0, 2.0, 4.0];
/// `min_recall` of detection_cvpr_2019.
pub const MIN_RECALL: f64 = 0.1;
/// `min_precision` of detection_cvpr_2019.
pub const MIN_PRECISION: f64 = 0.1;

/// The parts of `DetectionMetricData` that AP uses: 101-point recall, precision, confidence.
#[derive(Clone, Debug, PartialEq)]
pub struct MetricData {
    /// `np.linspace(0, 1, 101)`.
    pub recall: Vec<f64>,
    /// Precision interpolated at `recall` (0 beyond the highest recall reached).
    pub precision: Vec<f64>,
    /// Score interpolated at `recall` (0 beyond the highest recall reached).
    pub confidence: Vec<f64>,
    /// Ground-truth boxes of the class (after filtering).
    pub npos: usize,
    /// Predictions of the class (after filtering).
    pub npred: usize,
    /// True positives.
    pub tp: usize,
}

impl MetricData {
    /// `DetectionMetricData.no_predictions()`.
    pub fn no_predictions(npos: usize, npred: usize) -> Self {
        MetricData {
            recall: numpy::linspace(0.0, 1.0, NELEM),
            precision: vec![0.0; NELEM],
            confidence: vec![0.0; NELEM],
            npos,
            npred,
            tp: 0,
        }
    }
}

/// `center_distance`: `np.linalg.norm(pred_xy - gt_xy)`. numpy computes the norm as
/// `sqrt(x.dot(x))`, and OpenBLAS's `ddot` on FMA-capable x86-64 (as on the machines here)
/// fuses the second product: `sqrt(fma(dy, dy, dx * dx))`. That is reproduced, so distances
/// are bit-identical to the devkit's; elsewhere the two may differ by an ulp.
pub fn center_distance(gt: &DetectionBox, pred: &DetectionBox) -> f64 {
    let dx = pred.translation[0] - gt.translation[0];
    let dy = pred.translation[1] - gt.translation[1];
    dy.mul_add(dy, dx * dx).sqrt()
}

/// The devkit's ranking: indices sorted by `(score, index)` ascending, then reversed.
pub fn rank_by_score(scores: &[f64]) -> Vec<usize> {
    let mut idx: Vec<usize> = (0..scores.len()).collect();
    idx.sort_by(|&a, &b| {
        scores[b].partial_cmp(&scores[a]).unwrap_or(std::cmp::Ordering::Equal).then_with(|| b.cmp(&a))
    });
    idx
}

/// `accumulate(gt_boxes, pred_boxes, class_name, center_distance, dist_th)` on filtered boxes.
pub fn accumulate(gt: &Submission, pred: &Submission, class_name: &str, dist_th: f64) -> MetricData {
    let npos = gt.all().filter(|b| b.detection_name == class_name).count();
    let preds: Vec<&DetectionBox> = pred.all().filter(|b| b.detection_name == class_name).collect();
    if npos == 0 {
        return MetricData::no_predictions(npos, preds.len());
    }
    let scores: Vec<f64> = preds.iter().map(|b| b.detection_score).collect();
    let order = rank_by_score(&scores);

    // `gt_boxes[token]`: the first sample of that token (tokens are unique after loading).
    let mut by_token: HashMap<&str, &[DetectionBox]> = HashMap::new();
    for (token, boxes) in &gt.results {
        by_token.entry(token.as_str()).or_insert(boxes.as_slice());
    }
    let mut taken: HashMap<&str, Vec<bool>> = HashMap::new();

    let mut is_tp = Vec::with_capacity(order.len());
    let mut conf = Vec::with_capacity(order.len());
    let mut ntp = 0usize;
    for &i in &order {
        let p = preds[i];
        let gts = by_token.get(p.sample_token.as_str()).copied().unwrap_or(&[]);
        let taken_here = taken.entry(p.sample_token.as_str()).or_insert_with(|| vec![false; gts.len()]);
        let mut min_dist = f64::INFINITY;
        let mut best = None;
        for (j, g) in gts.iter().enumerate() {
            if g.detection_name == class_name && !taken_here[j] {
                let d = center_distance(g, p);
                if d < min_dist {
                    min_dist = d;
                    best = Some(j);
                }
            }
        }
        let hit = min_dist < dist_th;
        if hit {
            // min_dist < dist_th <= inf implies a candidate was found.
            if let Some(j) = best {
                taken_here[j] = true;
            }
            ntp += 1;
        }
        is_tp.push(hit);
        conf.push(p.detection_score);
    }
    if ntp == 0 {
        return MetricData::no_predictions(npos, preds.len());
    }

    let tp = numpy::cumsum_flags(&is_tp);
    let is_fp: Vec<bool> = is_tp.iter().map(|&t| !t).collect();
    let fp = numpy::cumsum_flags(&is_fp);
    let prec: Vec<f64> = tp.iter().zip(&fp).map(|(&t, &f)| t / (f + t)).collect();
    let rec: Vec<f64> = tp.iter().map(|&t| t / npos as f64).collect();
    let rec_interp = numpy::linspace(0.0, 1.0, NELEM);
    let precision = numpy::interp(&rec_interp, &rec, &prec, None, Some(0.0));
    let confidence = numpy::interp(&rec_interp, &rec, &conf, None, Some(0.0));
    MetricData { recall: rec_interp, precision, confidence, npos, npred: preds.len(), tp: ntp }
}

/// `calc_ap(md, min_recall, min_precision)`.
pub fn calc_ap(md: &MetricData, min_recall: f64, min_precision: f64) -> f64 {
    assert!((0.0..1.0).contains(&min_precision), "min_precision must be in [0, 1)");
    assert!((0.0..=1.0).contains(&min_recall), "min_recall must be in [0, 1]");
    // Python's round(): half to even.
    let start = ((100.0 * min_recall).round_ties_even() as usize + 1).min(md.precision.len());
    let p: Vec<f64> = md.precision[start..]
        .iter()
        .map(|&v| {
            let v = v - min_precision;
            if v < 0.0 {
                0.0
            } else {
                v
            }
        })
        .collect();
    numpy::mean(&p) / (1.0 - min_precision)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sub(samples: &[(&str, Vec<DetectionBox>)]) -> Submission {
        let mut s = Submission::default();
        for (t, b) in samples {
            s.add_boxes(t, b.clone());
        }
        s
    }
    fn bx(t: &str, x: f64, y: f64, name: &str, score: f64) -> DetectionBox {
        DetectionBox::new(t, [x, y, 0.0], name, score)
    }

    #[test]
    fn ranking_ties_go_to_the_larger_index() {
        assert_eq!(rank_by_score(&[0.5, 0.9, 0.5, 0.1, 0.9]), vec![4, 1, 2, 0, 3]);
        assert_eq!(rank_by_score(&[0.0, -0.0]), vec![1, 0], "0.0 == -0.0: index decides");
        assert!(rank_by_score(&[]).is_empty());
    }

    /// Three predictions, two GT cars in one sample, threshold 1 m, worked by hand:
    ///
    /// ```text
    /// GT:   g0 = (0, 0), g1 = (10, 0)
    /// pred: p0 = (0.2, 0)  score 0.9   -> nearest free GT g0, d = 0.2 < 1   -> TP
    ///       p1 = (0.5, 0)  score 0.8   -> g0 taken; g1 at d = 9.5 >= 1      -> FP
    ///       p2 = (10.9, 0) score 0.7   -> g1, d = 0.9 (0.9000000000000004)  -> TP
    /// tp_c = [1, 1, 2], fp_c = [0, 1, 1]
    /// prec = [1, 1/2, 2/3], rec = [1/2, 1/2, 1]   (npos = 2)
    /// np.interp at r = i/100 (right = 0):
    ///   r <= 0.5  -> 1 below the first point; at r = 0.5 (repeated x) the last of the run, 1/2
    ///   0.5 < r < 1 -> 1/2 + (r - 0.5) / 0.5 * (2/3 - 1/2) = 1/2 + (r - 0.5) / 3
    ///   r = 1     -> 2/3
    /// AP = 1/90 sum_{i=11}^{100} max(0, P(i/100) - 0.1) / 0.9
    ///    = [39 * 0.9 + (0.5 - 0.1) + sum_{k=1}^{50} (0.4 + k/300)] / 81
    ///    = [35.1 + 0.4 + 20 + 1275/300] / 81 = 59.75 / 81 = 0.737654320987...
    /// ```
    /// (i = 11..49: 39 bins at precision 1; i = 50: 0.5; i = 51..100: k = i - 50.)
    #[test]
    fn three_predictions_by_hand() {
        let gt = sub(&[("s", vec![bx("s", 0.0, 0.0, "car", -1.0), bx("s", 10.0, 0.0, "car", -1.0)])]);
        let pred = sub(&[(
            "s",
            vec![bx("s", 0.2, 0.0, "car", 0.9), bx("s", 0.5, 0.0, "car", 0.8), bx("s", 10.9, 0.0, "car", 0.7)],
        )]);
        let md = accumulate(&gt, &pred, "car", 1.0);
        assert_eq!((md.npos, md.npred, md.tp), (2, 3, 2));
        assert_eq!(md.precision[0], 1.0);
        assert_eq!(md.precision[49], 1.0);
        assert_eq!(md.precision[50], 0.5);
        assert!((md.precision[80] - (0.5 + 0.3 / 3.0)).abs() < 1e-12);
        assert!((md.precision[100] - 2.0 / 3.0).abs() < 1e-15);
        assert_eq!(md.confidence[0], 0.9);
        assert_eq!(md.confidence[50], 0.8);
        let ap = calc_ap(&md, MIN_RECALL, MIN_PRECISION);
        assert!((ap - 59.75 / 81.0).abs() < 1e-12, "{ap}");
        // At 0.5 m only p0 matches: prec = [1, 1/2, 1/3], rec = [1/2, 1/2, 1/2]. P = prec[0] = 1
        // below r = 0.5, the last of the repeated x at r = 0.5 (1/3), 0 beyond.
        let md = accumulate(&gt, &pred, "car", 0.5);
        assert_eq!(md.precision[49], 1.0);
        assert_eq!(md.precision[50], 1.0 / 3.0);
        assert_eq!(md.precision[51], 0.0);
        let want = (39.0 * 0.9 + (1.0 / 3.0 - 0.1)) / 90.0 / 0.9;
        assert!((calc_ap(&md, MIN_RECALL, MIN_PRECISION) - want).abs() < 1e-12);
    }

    #[test]
    fn strict_threshold_and_first_nearest() {
        let gt = sub(&[("s", vec![bx("s", 0.0, 0.0, "car", -1.0)])]);
        let at = sub(&[("s", vec![bx("s", 0.5, 0.0, "car", 0.5)])]);
        assert_eq!(accumulate(&gt, &at, "car", 0.5).tp, 0, "d == th is no match");
        assert_eq!(accumulate(&gt, &at, "car", 0.5000001).tp, 1);
        // Two GT at the same distance: the first in the list is taken.
        let gt2 = sub(&[("s", vec![bx("s", -1.0, 0.0, "car", -1.0), bx("s", 1.0, 0.0, "car", -1.0)])]);
        let p = sub(&[("s", vec![bx("s", 0.0, 0.0, "car", 0.9), bx("s", 1.9, 0.0, "car", 0.8)])]);
        // p0 takes g0 (first of the equidistant pair), p1 then matches g1 at 0.9 < 1.
        assert_eq!(accumulate(&gt2, &p, "car", 1.01).tp, 2);
    }

    #[test]
    fn ties_change_the_result_by_index() {
        // Equal scores: the later prediction (a false positive) is ranked first.
        let gt = sub(&[("s", vec![bx("s", 0.0, 0.0, "car", -1.0)])]);
        let p = sub(&[("s", vec![bx("s", 0.0, 0.0, "car", 0.5), bx("s", 9.0, 0.0, "car", 0.5)])]);
        let md = accumulate(&gt, &p, "car", 2.0);
        // Ranked: FP then TP: prec = [0, 1/2], rec = [0, 1].
        assert_eq!(md.precision[0], 0.0);
        assert_eq!(md.precision[100], 0.5);
        assert!((md.precision[50] - 0.25).abs() < 1e-15);
    }

    #[test]
    fn no_gt_or_no_match_gives_zero() {
        let gt = sub(&[("s", vec![bx("s", 0.0, 0.0, "car", -1.0)])]);
        let p = sub(&[("s", vec![bx("s", 0.0, 0.0, "truck", 0.9), bx("s", 50.0, 0.0, "car", 0.9)])]);
        let md = accumulate(&gt, &p, "truck", 4.0);
        assert_eq!((md.npos, md.npred), (0, 1));
        assert_eq!(calc_ap(&md, MIN_RECALL, MIN_PRECISION), 0.0);
        let md = accumulate(&gt, &p, "car", 4.0);
        assert_eq!(md.tp, 0);
        assert_eq!(md.precision, vec![0.0; NELEM]);
        assert_eq!(calc_ap(&md, MIN_RECALL, MIN_PRECISION), 0.0);
        // Predictions in a sample with no GT at all are false positives.
        let p = sub(&[("s", vec![bx("s", 0.0, 0.0, "car", 0.4)]), ("other", vec![bx("other", 0.0, 0.0, "car", 0.9)])]);
        let md = accumulate(&gt, &p, "car", 4.0);
        assert_eq!(md.tp, 1);
        assert_eq!(md.precision[100], 0.5);
    }

    #[test]
    fn perfect_detector_has_ap_one() {
        let gt = sub(&[("s", (0..7).map(|i| bx("s", i as f64 * 10.0, 0.0, "car", -1.0)).collect())]);
        let p = sub(&[("s", (0..7).map(|i| bx("s", i as f64 * 10.0, 0.1, "car", 0.9 - i as f64 * 0.1)).collect())]);
        for th in DIST_THS {
            let md = accumulate(&gt, &p, "car", th);
            // numpy gives 1.0000000000000004 too (mean of 90 times 0.9, over 0.9).
            assert_eq!(calc_ap(&md, MIN_RECALL, MIN_PRECISION), 1.0000000000000004, "th {th}");
        }
    }

    #[test]
    fn center_distance_ignores_z() {
        let a = DetectionBox::new("s", [0.0, 0.0, 0.0], "car", 1.0);
        let b = DetectionBox::new("s", [3.0, 4.0, 100.0], "car", 1.0);
        assert_eq!(center_distance(&a, &b), 5.0);
    }
}
