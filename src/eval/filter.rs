//! The devkit's `filter_eval_boxes`, applied to ground truth and predictions alike.
//!
//! Per sample, in this order:
//! 1. keep boxes with `ego_dist < class_range[detection_name]` (strict; `ego_dist` is the xy norm
//!    of `ego_translation`, so a box without one has distance 0 and is kept: boxes from
//!    `results::to_box` and the nuScenes ground truth carry it, and `kpbev eval --dataroot`
//!    recomputes it for every prediction as the devkit's `add_center_dist` does);
//! 2. drop boxes with `num_pts == 0` (a box without `num_pts` holds -1 and is kept, so in
//!    practice only ground truth is affected);
//! 3. drop bicycle / motorcycle boxes whose centre lies inside a `static_object.bicycle_rack`
//!    annotation of their sample ([`super::bike_rack`]). The racks come from the dataset's
//!    `sample_annotation` table, not from the submission files, so the step runs where they
//!    are given (`kpbev eval --dataroot`; [`Filter::bike_racks`] is empty otherwise).
//!
//! For Astyx, whose class range is the model's grid (SPEC 9), [`Filter::extent`] keeps only
//! boxes whose centre lies in it, ground truth and predictions alike, in place of steps 1–2.
//!
//! Sample tokens are all kept (a sample may end up with no boxes), as in the devkit.

use super::bike_rack::{in_a_rack, BikeRacks};
use super::boxes::{DetectionBox, Submission};

/// `class_range` of the devkit's `detection_cvpr_2019` configuration (metres).
pub const CLASS_RANGE_CVPR_2019: [(&str, f64); 10] = [
    ("car", 50.0),
    ("truck", 50.0),
    ("bus", 50.0),
    ("trailer", 50.0),
    ("construction_vehicle", 50.0),
    ("pedestrian", 40.0),
    ("motorcycle", 40.0),
    ("bicycle", 40.0),
    ("traffic_cone", 30.0),
    ("barrier", 30.0),
];

/// The detection_cvpr_2019 range of a class (`None` for a name outside the ten).
pub fn class_range_cvpr_2019(name: &str) -> Option<f64> {
    CLASS_RANGE_CVPR_2019.iter().find(|(n, _)| *n == name).map(|&(_, r)| r)
}

/// Which count the empty-box filter reads.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PointCount {
    /// `num_pts` (lidar + radar points: the official evaluation).
    NumPts,
    /// `num_radar_pts` in place of `num_pts` (the radar-only variant of nuScenes-devkit issue
    /// #1114); a box without `num_radar_pts` falls back to `num_pts`.
    NumRadarPts,
}

/// Which filters to apply.
#[derive(Clone, Debug, PartialEq)]
pub struct Filter {
    /// Per-class range; `None` disables the range step. A class not in the list is not
    /// range-filtered (the devkit would fail on it with a `KeyError`).
    pub class_range: Option<Vec<(String, f64)>>,
    /// Whether to drop boxes with zero points (step 2).
    pub drop_empty: bool,
    /// The count step 2 reads.
    pub points: PointCount,
    /// The bicycle racks of step 3 (empty: no box is dropped by it).
    pub bike_racks: BikeRacks,
    /// `[x_min, x_max, y_min, y_max]` (m): keep only centres inside it ([`in_extent`]).
    pub extent: Option<[f32; 4]>,
}

/// Whether a centre lies in `[x_min, x_max) × [y_min, y_max)`, compared in f32 as the grid's
/// cells are (the Astyx class range).
pub fn in_extent(extent: [f32; 4], translation: [f64; 3]) -> bool {
    let (x, y) = (translation[0] as f32, translation[1] as f32);
    x >= extent[0] && x < extent[1] && y >= extent[2] && y < extent[3]
}

impl Filter {
    /// The devkit's filter with the detection_cvpr_2019 ranges.
    pub fn cvpr_2019(points: PointCount) -> Self {
        Filter {
            class_range: Some(CLASS_RANGE_CVPR_2019.iter().map(|&(n, r)| (n.to_string(), r)).collect()),
            drop_empty: true,
            points,
            bike_racks: BikeRacks::new(),
            extent: None,
        }
    }

    /// No filtering at all (`--no-filter`).
    pub fn none() -> Self {
        Filter {
            class_range: None,
            drop_empty: false,
            points: PointCount::NumPts,
            bike_racks: BikeRacks::new(),
            extent: None,
        }
    }

    fn range_of(&self, name: &str) -> Option<f64> {
        self.class_range.as_ref()?.iter().find(|(n, _)| n == name).map(|&(_, r)| r)
    }

    /// Whether a box filed under sample `token` survives the filter (the racks are those of
    /// `token`, the results key, as in the devkit, whatever the box's own `sample_token`).
    pub fn keeps(&self, token: &str, b: &DetectionBox) -> bool {
        if let Some(range) = self.range_of(&b.detection_name) {
            // Kept only when `ego_dist < range` holds, so a NaN distance is dropped, as in Python.
            let inside = b.ego_dist() < range;
            if !inside {
                return false;
            }
        }
        if self.drop_empty {
            let n = match self.points {
                PointCount::NumPts => b.num_pts,
                PointCount::NumRadarPts => b.num_radar_pts.or(b.num_pts),
            };
            if n.unwrap_or(-1) == 0 {
                return false;
            }
        }
        if in_a_rack(&self.bike_racks, token, &b.detection_name, b.translation) {
            return false;
        }
        self.extent.is_none_or(|e| in_extent(e, b.translation))
    }

    /// `filter_eval_boxes`: the submission with only the boxes that survive, in order.
    pub fn apply(&self, s: &Submission) -> Submission {
        Submission {
            meta: s.meta.clone(),
            results: s
                .results
                .iter()
                .map(|(t, boxes)| (t.clone(), boxes.iter().filter(|b| self.keeps(t, b)).cloned().collect()))
                .collect(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn gt(name: &str, ego: [f64; 3], num_pts: Option<i64>, radar: Option<i64>) -> DetectionBox {
        let mut b = DetectionBox::new("s", ego, name, -1.0);
        b.ego_translation = Some(ego);
        b.num_pts = num_pts;
        b.num_radar_pts = radar;
        b
    }

    #[test]
    fn ranges_are_the_cvpr_2019_ones() {
        assert_eq!(class_range_cvpr_2019("car"), Some(50.0));
        assert_eq!(class_range_cvpr_2019("construction_vehicle"), Some(50.0));
        assert_eq!(class_range_cvpr_2019("bicycle"), Some(40.0));
        assert_eq!(class_range_cvpr_2019("pedestrian"), Some(40.0));
        assert_eq!(class_range_cvpr_2019("barrier"), Some(30.0));
        assert_eq!(class_range_cvpr_2019("traffic_cone"), Some(30.0));
        assert_eq!(class_range_cvpr_2019("lorry"), None);
    }

    #[test]
    fn range_is_strict_on_the_xy_norm() {
        let f = Filter::cvpr_2019(PointCount::NumPts);
        assert!(f.keeps("s", &gt("car", [49.999999, 0.0, 0.0], Some(5), None)));
        assert!(!f.keeps("s", &gt("car", [50.0, 0.0, 0.0], Some(5), None)));
        assert!(!f.keeps("s", &gt("car", [30.0, 40.0, 0.0], Some(5), None)), "3-4-5: exactly 50");
        assert!(!f.keeps("s", &gt("car", [50.000001, 0.0, 0.0], Some(5), None)));
        // z does not count.
        assert!(f.keeps("s", &gt("car", [0.0, 49.0, 100.0], Some(5), None)));
        assert!(!f.keeps("s", &gt("pedestrian", [0.0, 40.0, 0.0], Some(5), None)));
        assert!(f.keeps("s", &gt("pedestrian", [0.0, 39.5, 0.0], Some(5), None)));
        assert!(!f.keeps("s", &gt("barrier", [-30.0, 0.0, 0.0], Some(5), None)));
        // No ego_translation: distance 0.
        assert!(f.keeps("s", &DetectionBox::new("s", [1e6, 0.0, 0.0], "car", 0.5)));
        // Unknown class: not range-filtered.
        assert!(f.keeps("s", &gt("lorry", [1e3, 0.0, 0.0], Some(5), None)));
    }

    #[test]
    fn empty_boxes_dropped_only_at_zero() {
        let f = Filter::cvpr_2019(PointCount::NumPts);
        assert!(!f.keeps("s", &gt("car", [1.0, 0.0, 0.0], Some(0), Some(0))));
        assert!(f.keeps("s", &gt("car", [1.0, 0.0, 0.0], Some(1), Some(0))));
        assert!(f.keeps("s", &gt("car", [1.0, 0.0, 0.0], None, None)), "-1: kept");
        assert!(f.keeps("s", &gt("car", [1.0, 0.0, 0.0], Some(-1), None)));
        let r = Filter::cvpr_2019(PointCount::NumRadarPts);
        assert!(!r.keeps("s", &gt("car", [1.0, 0.0, 0.0], Some(7), Some(0))), "lidar only: dropped");
        assert!(r.keeps("s", &gt("car", [1.0, 0.0, 0.0], Some(7), Some(2))));
        assert!(!r.keeps("s", &gt("car", [1.0, 0.0, 0.0], Some(0), None)), "falls back to num_pts");
        let n = Filter::none();
        assert!(n.keeps("s", &gt("car", [1e3, 0.0, 0.0], Some(0), Some(0))));
    }

    #[test]
    fn racks_and_extent_apply_to_every_box() {
        use super::super::bike_rack::RackBox;
        let rack = RackBox { translation: [5.0, 0.0, 0.0], size: [2.0, 2.0, 2.0], rotation: [1.0, 0.0, 0.0, 0.0] };
        let mut f = Filter::cvpr_2019(PointCount::NumPts);
        f.bike_racks.insert("s".into(), vec![rack]);
        let pred = |name: &str, x: f64| DetectionBox::new("s", [x, 0.0, 0.0], name, 0.5);
        assert!(!f.keeps("s", &pred("bicycle", 5.5)), "a prediction in a rack");
        assert!(!f.keeps("s", &gt("motorcycle", [5.0, 0.0, 0.0], Some(3), None)), "ground truth in a rack");
        assert!(f.keeps("s", &pred("car", 5.5)) && f.keeps("s", &pred("bicycle", 6.5)));
        // The racks of the results key, not of the box's own sample_token (the devkit's).
        let mut filed = pred("bicycle", 5.5);
        filed.sample_token = "t".into();
        assert!(!f.keeps("s", &filed) && f.keeps("t", &pred("bicycle", 5.5)));
        let g = Filter { extent: Some([0.0, 96.0, -48.0, 48.0]), ..Filter::none() };
        assert!(g.keeps("s", &pred("car", 0.0)) && g.keeps("s", &pred("car", 95.9)));
        assert!(!g.keeps("s", &pred("car", -0.1)) && !g.keeps("s", &pred("car", 96.0)), "predictions too");
        assert!(!g.keeps("s", &DetectionBox::new("s", [10.0, 48.0, 0.0], "car", 0.5)));
        assert!(g.keeps("s", &DetectionBox::new("s", [10.0, -48.0, 0.0], "car", 0.5)));
    }

    #[test]
    fn apply_keeps_samples_and_order() {
        let mut s = Submission::default();
        s.add_boxes("a", vec![gt("car", [60.0, 0.0, 0.0], Some(1), None)]);
        s.add_boxes(
            "b",
            vec![
                gt("car", [1.0, 0.0, 0.0], Some(1), None),
                gt("car", [2.0, 0.0, 0.0], Some(0), None),
                gt("truck", [3.0, 0.0, 0.0], Some(2), None),
            ],
        );
        let f = Filter::cvpr_2019(PointCount::NumPts).apply(&s);
        assert_eq!(f.results.len(), 2);
        assert!(f.results[0].1.is_empty());
        let xs: Vec<f64> = f.results[1].1.iter().map(|b| b.ego_translation.unwrap()[0]).collect();
        assert_eq!(xs, [1.0, 3.0]);
    }
}
