//! REPORT.json: per class AP at each distance threshold, the class mAP (mean of its four APs),
//! the 101-point precision / recall / confidence curves, and the radar-only variant.
//!
//! ```json
//! {"classes": {"car": {"ap": {"0.5": a, "1.0": b, "2.0": c, "4.0": d}, "map": m,
//!                      "has_gt": true, "has_pred": true, "num_gt": .., "num_gt_input": ..,
//!                      "num_pred": .., "num_pred_input": ..,
//!                      "curves": {"0.5": {"recall": [101], "precision": [101],
//!                                         "confidence": [101]}, ...}}, ...},
//!  "mean_ap": ..,
//!  "radar_only": {"classes": {...same layout...}, "mean_ap": ..} | null,
//!  "filtered": true, "dist_ths": [0.5, 1.0, 2.0, 4.0],
//!  "samples": {"gt": .., "pred": .., "gt_only": .., "pred_only": ..}}
//! ```
//!
//! - `classes` lists every class that has ground truth or predictions in the input files
//!   (before filtering): `has_gt` / `has_pred` say which; `num_gt` / `num_pred` count the
//!   boxes after filtering, `*_input` before. A class with no ground truth left has AP 0 (the
//!   devkit's "no predictions").
//! - `mean_ap` is the devkit's `mean_ap`: the mean of the class mAPs over its ten detection
//!   classes (a class absent from the files counts as 0).
//! - `radar_only` is the same evaluation with the empty-box filter reading `num_radar_pts` in
//!   place of `num_pts` (nuScenes-devkit issue #1114); it is present when filtering is on and
//!   every ground-truth box carries `num_radar_pts`, `null` otherwise.
//! - `samples`: sample tokens in each file, and those in only one of them (the devkit's
//!   `DetectionEval` requires the two sets to be equal; here predictions of a sample without
//!   ground truth are false positives, and a sample without predictions simply has none).

use std::collections::{BTreeMap, HashSet};

use serde::{Deserialize, Serialize};

use super::ap::{accumulate, calc_ap};
use super::boxes::{Submission, DETECTION_NAMES};
use super::filter::{Filter, PointCount};
use super::numpy;
use super::EvalConfig;

/// The 101-point curves of one class at one threshold.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Curve {
    pub recall: Vec<f64>,
    pub precision: Vec<f64>,
    pub confidence: Vec<f64>,
}

/// One class.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ClassReport {
    /// AP per threshold, keyed as Python prints the threshold ("0.5", "1.0", ...).
    pub ap: BTreeMap<String, f64>,
    /// Mean of the APs over the thresholds (`np.mean`).
    pub map: f64,
    pub has_gt: bool,
    pub has_pred: bool,
    pub num_gt: usize,
    pub num_gt_input: usize,
    pub num_pred: usize,
    pub num_pred_input: usize,
    pub curves: BTreeMap<String, Curve>,
}

/// All classes of one evaluation.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Variant {
    pub classes: BTreeMap<String, ClassReport>,
    pub mean_ap: f64,
}

/// Sample-token counts.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SampleCounts {
    pub gt: usize,
    pub pred: usize,
    pub gt_only: usize,
    pub pred_only: usize,
}

/// REPORT.json.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Report {
    pub classes: BTreeMap<String, ClassReport>,
    pub mean_ap: f64,
    pub radar_only: Option<Variant>,
    pub filtered: bool,
    pub dist_ths: Vec<f64>,
    pub samples: SampleCounts,
}

/// The key of a threshold: Python's `str(float)` for these values ("0.5", "1.0", "2.0").
pub fn threshold_key(th: f64) -> String {
    format!("{th:?}")
}

impl Report {
    /// AP of a class at a threshold (0 for a class not in the report).
    pub fn ap(&self, class: &str, th: f64) -> f64 {
        self.classes.get(class).and_then(|c| c.ap.get(&threshold_key(th))).copied().unwrap_or(0.0)
    }

    /// mAP of a class (0 for a class not in the report).
    pub fn map(&self, class: &str) -> f64 {
        self.classes.get(class).map_or(0.0, |c| c.map)
    }

    /// Pretty JSON text.
    pub fn to_json_pretty(&self) -> String {
        serde_json::to_string_pretty(self).expect("a report always serializes")
    }
}

/// Classes present in either file, in first-seen order (GT first).
fn classes_in(gt: &Submission, pred: &Submission) -> Vec<String> {
    let mut seen = HashSet::new();
    let mut out = Vec::new();
    for b in gt.all().chain(pred.all()) {
        if seen.insert(b.detection_name.as_str()) {
            out.push(b.detection_name.clone());
        }
    }
    out
}

fn variant(gt: &Submission, pred: &Submission, classes: &[String], filter: &Filter, cfg: &EvalConfig) -> Variant {
    let gt_f = filter.apply(gt);
    let pred_f = filter.apply(pred);
    let mut out = BTreeMap::new();
    for class in classes {
        let count = |s: &Submission| s.all().filter(|b| &b.detection_name == class).count();
        let mut ap = BTreeMap::new();
        let mut aps = Vec::new();
        let mut curves = BTreeMap::new();
        let (mut num_gt, mut num_pred) = (0, 0);
        for &th in &cfg.dist_ths {
            let md = accumulate(&gt_f, &pred_f, class, th);
            num_gt = md.npos;
            num_pred = md.npred;
            let a = calc_ap(&md, cfg.min_recall, cfg.min_precision);
            aps.push(a);
            ap.insert(threshold_key(th), a);
            curves.insert(
                threshold_key(th),
                Curve { recall: md.recall, precision: md.precision, confidence: md.confidence },
            );
        }
        let (num_gt_input, num_pred_input) = (count(gt), count(pred));
        out.insert(
            class.clone(),
            ClassReport {
                ap,
                map: numpy::mean(&aps),
                has_gt: num_gt_input > 0,
                has_pred: num_pred_input > 0,
                num_gt,
                num_gt_input,
                num_pred,
                num_pred_input,
                curves,
            },
        );
    }
    // DetectionMetrics.mean_ap: np.mean over the configured classes' mean_dist_aps.
    let maps: Vec<f64> = DETECTION_NAMES.iter().map(|n| out.get(*n).map_or(0.0, |c: &ClassReport| c.map)).collect();
    Variant { classes: out, mean_ap: numpy::mean(&maps) }
}

/// The full evaluation (see the module doc).
pub fn build(gt: &Submission, pred: &Submission, cfg: &EvalConfig) -> Report {
    let classes = classes_in(gt, pred);
    let main = variant(gt, pred, &classes, &cfg.filter(PointCount::NumPts), cfg);
    let radar_ok = cfg.drop_empty && gt.num_boxes() > 0 && gt.all().all(|b| b.num_radar_pts.is_some());
    let radar_only = radar_ok.then(|| variant(gt, pred, &classes, &cfg.filter(PointCount::NumRadarPts), cfg));
    let gt_tokens: HashSet<&str> = gt.results.iter().map(|(t, _)| t.as_str()).collect();
    let pred_tokens: HashSet<&str> = pred.results.iter().map(|(t, _)| t.as_str()).collect();
    Report {
        classes: main.classes,
        mean_ap: main.mean_ap,
        radar_only,
        filtered: cfg.class_range.is_some() || cfg.drop_empty,
        dist_ths: cfg.dist_ths.clone(),
        samples: SampleCounts {
            gt: gt_tokens.len(),
            pred: pred_tokens.len(),
            gt_only: gt_tokens.difference(&pred_tokens).count(),
            pred_only: pred_tokens.difference(&gt_tokens).count(),
        },
    }
}
