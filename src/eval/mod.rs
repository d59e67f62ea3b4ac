//! The nuScenes detection AP (SPEC 9), exactly as the official devkit computes it
//! (nuscenes-devkit 1.2.0, `detection_cvpr_2019`; cross-checked by `tests/eval_devkit.rs`).
//!
//! - [`boxes`]: the submission layout (`{"meta": .., "results": {token: [box, ..]}}`).
//! - [`filter`]: `filter_eval_boxes` (class range, empty boxes, bicycle racks where the
//!   dataset's racks are given: [`bike_rack`]), or the Astyx grid.
//! - [`ap`]: `accumulate` and `calc_ap`; [`numpy`]: the numpy routines they go through.
//! - [`report`]: REPORT.json; [`plot`]: the PR-curve PNG.
//!
//! ```no_run
//! use std::path::Path;
//! let report = kpbev::eval::eval_files(
//!     Path::new("GT.json"), Path::new("PRED.json"), false, Path::new("REPORT.json"), None,
//! ).unwrap();
//! println!("car mAP {:.4}", report.map("car"));
//! ```

pub mod ap;
pub mod bike_rack;
pub mod boxes;
pub mod filter;
pub mod numpy;
pub mod plot;
pub mod report;

use std::path::Path;

pub use ap::{accumulate, calc_ap, MetricData, DIST_THS, MIN_PRECISION, MIN_RECALL};
pub use bike_rack::{BikeRacks, RackBox};
pub use boxes::{DetectionBox, Submission, DETECTION_NAMES, MAX_BOXES_PER_SAMPLE};
pub use filter::{Filter, PointCount, CLASS_RANGE_CVPR_2019};
pub use report::{ClassReport, Curve, Report, Variant};

/// What to evaluate with. [`EvalConfig::detection_cvpr_2019`] is the devkit's configuration.
#[derive(Clone, Debug, PartialEq)]
pub struct EvalConfig {
    /// Per-class range for the range filter (`None`: no range filter). Classes not listed are
    /// not range-filtered.
    pub class_range: Option<Vec<(String, f64)>>,
    /// Drop boxes with `num_pts == 0` (and report the radar-only variant where possible).
    pub drop_empty: bool,
    /// Matching thresholds (m).
    pub dist_ths: Vec<f64>,
    pub min_recall: f64,
    pub min_precision: f64,
    /// The bicycle racks of each sample (the devkit's third filter step; empty: none).
    pub bike_racks: BikeRacks,
    /// Keep only boxes, ground truth and predictions, centred in this `[x_min, x_max, y_min,
    /// y_max]` (the Astyx class range, SPEC 9: [`EvalConfig::within`]).
    pub extent: Option<[f32; 4]>,
}

impl EvalConfig {
    /// `config_factory('detection_cvpr_2019')`; `no_filter` turns both filters off.
    pub fn detection_cvpr_2019(no_filter: bool) -> Self {
        EvalConfig {
            class_range: (!no_filter).then(|| CLASS_RANGE_CVPR_2019.iter().map(|&(n, r)| (n.to_string(), r)).collect()),
            drop_empty: !no_filter,
            dist_ths: DIST_THS.to_vec(),
            min_recall: MIN_RECALL,
            min_precision: MIN_PRECISION,
            bike_racks: BikeRacks::new(),
            extent: None,
        }
    }

    /// The devkit's thresholds with the class range of a grid (Astyx, SPEC 9): boxes centred
    /// outside `extent` are left out, ground truth and predictions alike; no empty-box filter.
    pub fn within(extent: [f32; 4]) -> Self {
        EvalConfig { extent: Some(extent), ..EvalConfig::detection_cvpr_2019(true) }
    }

    /// The box filter of this configuration.
    pub fn filter(&self, points: PointCount) -> Filter {
        Filter {
            class_range: self.class_range.clone(),
            drop_empty: self.drop_empty,
            points,
            bike_racks: self.bike_racks.clone(),
            extent: self.extent,
        }
    }
}

/// Evaluates predictions against ground truth with the devkit's detection_cvpr_2019 settings
/// (`no_filter`: no range and no empty-box filter).
pub fn evaluate(gt: &Submission, pred: &Submission, no_filter: bool) -> Report {
    evaluate_with(gt, pred, &EvalConfig::detection_cvpr_2019(no_filter))
}

/// Evaluates with an explicit configuration (e.g. other class ranges, for Astyx).
pub fn evaluate_with(gt: &Submission, pred: &Submission, cfg: &EvalConfig) -> Report {
    report::build(gt, pred, cfg)
}

/// `kpbev eval --gt GT --pred PRED [--no-filter] --out REPORT [--png FILE]`: loads both files,
/// checks them as the devkit's loaders would (class and attribute names, NaNs, at most 500
/// predictions per sample), evaluates, writes REPORT.json (pretty) and optionally the PR-curve
/// PNG.
pub fn eval_files(gt: &Path, pred: &Path, no_filter: bool, out: &Path, png: Option<&Path>) -> Result<Report, String> {
    let gt_s = Submission::load(gt)?;
    let pred_s = Submission::load(pred)?;
    gt_s.validate(None).map_err(|e| format!("{}: {e}", gt.display()))?;
    pred_s.validate(Some(MAX_BOXES_PER_SAMPLE)).map_err(|e| format!("{}: {e}", pred.display()))?;
    let report = evaluate(&gt_s, &pred_s, no_filter);
    std::fs::write(out, report.to_json_pretty() + "\n").map_err(|e| format!("{}: {e}", out.display()))?;
    if let Some(p) = png {
        plot::write_png(&report, p)?;
    }
    Ok(report)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn gt_box(t: &str, x: f64, name: &str, num_pts: i64, radar: i64) -> DetectionBox {
        let mut b = DetectionBox::new(t, [x, 0.0, 0.0], name, -1.0);
        b.ego_translation = Some([x, 0.0, 0.0]);
        b.num_pts = Some(num_pts);
        b.num_radar_pts = Some(radar);
        b
    }

    #[test]
    fn filters_change_the_result_and_radar_only_is_reported() {
        let mut gt = Submission::default();
        gt.add_boxes(
            "s",
            vec![
                gt_box("s", 10.0, "car", 5, 2),
                gt_box("s", 20.0, "car", 3, 0),  // lidar only: gone in radar-only
                gt_box("s", 55.0, "car", 9, 9),  // beyond 50 m
                gt_box("s", 30.0, "car", 0, 0),  // empty
                gt_box("s", 5.0, "truck", 1, 1), // a class without predictions
            ],
        );
        let mut pred = Submission::default();
        pred.add_boxes(
            "s",
            vec![
                DetectionBox::new("s", [10.1, 0.0, 0.0], "car", 0.9),
                DetectionBox::new("s", [3.0, 3.0, 0.0], "bus", 0.9), // a class without GT
            ],
        );
        let r = evaluate(&gt, &pred, false);
        let car = &r.classes["car"];
        assert_eq!((car.num_gt_input, car.num_gt, car.num_pred), (4, 2, 1));
        // One TP out of 2 GT: precision 1 up to recall 0.5, then 0: AP = 40 * 0.9 / 81.
        let half = 40.0 * 0.9 / 81.0;
        for th in DIST_THS {
            assert!((r.ap("car", th) - half).abs() < 1e-12, "{th}: {}", r.ap("car", th));
        }
        assert!((r.map("car") - half).abs() < 1e-12);
        assert!(r.classes["truck"].has_gt && !r.classes["truck"].has_pred);
        assert_eq!(r.map("truck"), 0.0);
        assert!(!r.classes["bus"].has_gt && r.classes["bus"].has_pred);
        assert_eq!(r.map("bus"), 0.0);
        assert!(!r.classes.contains_key("pedestrian"));
        assert!((r.mean_ap - half / 10.0).abs() < 1e-12);
        let radar = r.radar_only.as_ref().unwrap();
        assert_eq!(radar.classes["car"].num_gt, 1);
        assert!((radar.classes["car"].map - 1.0).abs() < 1e-12);
        // No filter: all four cars count, no radar-only variant.
        let n = evaluate(&gt, &pred, true);
        assert_eq!(n.classes["car"].num_gt, 4);
        assert!(n.radar_only.is_none());
        assert!(!n.filtered && r.filtered);
        let curve = &r.classes["car"].curves["0.5"];
        assert_eq!((curve.recall.len(), curve.precision.len(), curve.confidence.len()), (101, 101, 101));
    }

    #[test]
    fn radar_only_needs_num_radar_pts_on_every_gt_box() {
        let mut gt = Submission::default();
        let mut b = gt_box("s", 1.0, "car", 1, 1);
        gt.add_boxes("s", vec![b.clone()]);
        b.num_radar_pts = None;
        gt.add_boxes("t", vec![b]);
        let r = evaluate(&gt, &Submission::default(), false);
        assert!(r.radar_only.is_none());
        assert_eq!(r.samples.gt_only, 2);
    }

    #[test]
    fn eval_files_writes_report_and_png() {
        let dir = std::env::temp_dir().join(format!("kpbev-eval-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let mut gt = Submission::default();
        gt.add_boxes("s", vec![gt_box("s", 10.0, "car", 5, 2), gt_box("s", 20.0, "car", 5, 2)]);
        let mut pred = Submission::default();
        pred.add_boxes(
            "s",
            vec![
                DetectionBox::new("s", [10.3, 0.0, 0.0], "car", 0.8),
                DetectionBox::new("s", [21.5, 0.0, 0.0], "car", 0.6),
            ],
        );
        gt.save(&dir.join("gt.json")).unwrap();
        pred.save(&dir.join("pred.json")).unwrap();
        let out = dir.join("report.json");
        let png = dir.join("pr.png");
        let r = eval_files(&dir.join("gt.json"), &dir.join("pred.json"), false, &out, Some(&png)).unwrap();
        let v: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&out).unwrap()).unwrap();
        assert!((v["classes"]["car"]["ap"]["4.0"].as_f64().unwrap() - 1.0).abs() < 1e-12);
        assert_eq!(v["classes"]["car"]["map"].as_f64().unwrap(), r.map("car"));
        assert!(v["radar_only"]["classes"]["car"]["ap"]["0.5"].is_number());
        let bytes = std::fs::read(&png).unwrap();
        assert_eq!(&bytes[1..4], b"PNG");
        // A bad class name is refused, as the devkit's loader would.
        let mut bad = pred.clone();
        bad.results[0].1[0].detection_name = "lorry".into();
        bad.save(&dir.join("bad.json")).unwrap();
        let e = eval_files(&dir.join("gt.json"), &dir.join("bad.json"), false, &out, None).unwrap_err();
        assert!(e.contains("lorry"), "{e}");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
