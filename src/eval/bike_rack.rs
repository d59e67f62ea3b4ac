//! The devkit's bike-rack step of `filter_eval_boxes`: bicycle and motorcycle boxes (ground
//! truth and predictions) whose centre lies inside a `static_object.bicycle_rack` annotation
//! of their sample are dropped. The test is `points_in_box` of
//! `nuscenes.utils.geometry_utils`, computed the same way (corners, then projections onto the
//! box's edges), so boundary cases round as the devkit's do.

use std::collections::BTreeMap;

use crate::nuscenes::boxes::{rotate, rotation_matrix, Quat};

/// The classes the step applies to.
pub const RACK_CLASSES: [&str; 2] = ["bicycle", "motorcycle"];

/// One bicycle-rack annotation (world frame, as `sample_annotation` holds it).
#[derive(Clone, Debug, PartialEq)]
pub struct RackBox {
    pub translation: [f64; 3],
    /// `[w, l, h]` (m).
    pub size: [f64; 3],
    pub rotation: Quat,
}

/// The racks of each sample, by sample token.
pub type BikeRacks = BTreeMap<String, Vec<RackBox>>;

fn sub(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

fn dot(a: [f64; 3], b: [f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

impl RackBox {
    /// `Box.corners()[:, i]` for the corners `points_in_box` reads (0, 1, 3, 4).
    fn corner(&self, r: &[[f64; 3]; 3], sx: f64, sy: f64, sz: f64) -> [f64; 3] {
        let [w, l, h] = self.size;
        let c = rotate(r, [l / 2.0 * sx, w / 2.0 * sy, h / 2.0 * sz]);
        [c[0] + self.translation[0], c[1] + self.translation[1], c[2] + self.translation[2]]
    }

    /// `points_in_box(self, point)`: whether `point` lies inside the box, faces included.
    pub fn contains(&self, point: [f64; 3]) -> bool {
        let r = rotation_matrix(self.rotation);
        let p1 = self.corner(&r, 1.0, 1.0, 1.0);
        let p_x = self.corner(&r, -1.0, 1.0, 1.0);
        let p_y = self.corner(&r, 1.0, -1.0, 1.0);
        let p_z = self.corner(&r, 1.0, 1.0, -1.0);
        let v = sub(point, p1);
        [sub(p_x, p1), sub(p_y, p1), sub(p_z, p1)].iter().all(|&e| {
            let ev = dot(e, v);
            0.0 <= ev && ev <= dot(e, e)
        })
    }
}

/// Whether the step drops a box of class `name` at `translation` in sample `token`.
pub fn in_a_rack(racks: &BikeRacks, token: &str, name: &str, translation: [f64; 3]) -> bool {
    RACK_CLASSES.contains(&name) && racks.get(token).is_some_and(|r| r.iter().any(|b| b.contains(translation)))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::nuscenes::boxes::from_yaw;

    #[test]
    fn inside_is_the_rotated_box_faces_included() {
        // 4 m long (along its heading, 90° = +y), 2 m wide, 1 m high, centred at (10, 5, 0.5).
        let b = RackBox {
            translation: [10.0, 5.0, 0.5],
            size: [2.0, 4.0, 1.0],
            rotation: from_yaw(std::f64::consts::FRAC_PI_2),
        };
        assert!(b.contains([10.0, 5.0, 0.5]));
        assert!(b.contains([10.0, 6.9, 0.5]), "along the length (y)");
        assert!(!b.contains([10.0, 7.1, 0.5]));
        assert!(b.contains([10.9, 5.0, 0.5]), "across the width (x)");
        assert!(!b.contains([11.1, 5.0, 0.5]));
        assert!(!b.contains([10.0, 5.0, 1.1]), "above it");
        // A face: exactly on the top (z = 1) counts as inside, as `<=` in the devkit.
        let flat = RackBox { translation: [0.0; 3], size: [2.0, 2.0, 2.0], rotation: [1.0, 0.0, 0.0, 0.0] };
        assert!(flat.contains([0.0, 0.0, 1.0]) && flat.contains([1.0, 1.0, -1.0]));
        assert!(!flat.contains([1.0 + 1e-9, 0.0, 0.0]));
    }

    #[test]
    fn only_bicycles_and_motorcycles_of_the_sample() {
        let rack = RackBox { translation: [0.0; 3], size: [2.0, 2.0, 2.0], rotation: [1.0, 0.0, 0.0, 0.0] };
        let racks: BikeRacks = [("s".to_string(), vec![rack])].into_iter().collect();
        assert!(in_a_rack(&racks, "s", "bicycle", [0.5, 0.0, 0.0]));
        assert!(in_a_rack(&racks, "s", "motorcycle", [0.5, 0.0, 0.0]));
        assert!(!in_a_rack(&racks, "s", "pedestrian", [0.5, 0.0, 0.0]));
        assert!(!in_a_rack(&racks, "t", "bicycle", [0.5, 0.0, 0.0]), "another sample's rack");
        assert!(!in_a_rack(&racks, "s", "bicycle", [3.0, 0.0, 0.0]));
    }
}
