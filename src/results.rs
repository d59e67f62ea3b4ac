//! Detections as nuScenes results boxes (`kpbev::eval::DetectionBox`), and Astyx labels as
//! ground truth in the same layout, so one evaluator serves both datasets.

use std::path::Path;

use kpbev_core::{Detection, Pose};

use crate::astyx;
use crate::eval::filter::in_extent;
#[cfg(doc)]
use crate::eval::EvalConfig;
use crate::eval::{DetectionBox, Submission};

/// Height (m) written for a class, since boxes carry no height (docs/conventions.md).
pub fn class_height(name: &str) -> f64 {
    match name {
        "car" => 1.6,
        "truck" => 3.0,
        "bus" => 3.4,
        "trailer" => 3.5,
        "construction_vehicle" => 3.2,
        "pedestrian" => 1.75,
        "bicycle" | "motorcycle" => 1.4,
        _ => 1.0,
    }
}

/// The name of class `id` of a model's config; an id outside its classes is an error (never
/// a silent default).
pub fn class_name(cfg: &kpbev_core::Config, id: u32) -> Result<&str, String> {
    cfg.class_name(id).ok_or_else(|| format!("class id {id} is not one of the model's {} classes", cfg.num_classes))
}

/// A unit quaternion `[w, x, y, z]` for a rotation by `yaw` about z.
pub fn yaw_quat(yaw: f64) -> [f64; 4] {
    [(yaw / 2.0).cos(), 0.0, 0.0, (yaw / 2.0).sin()]
}

/// One detection (ego frame) as a results box, moved to the world frame by `ego_to_world`
/// (identity for Astyx, whose "world" is the radar frame). z = h/2, velocity (0, 0);
/// `ego_translation` is the centre minus the ego position (world axes), what the devkit's
/// `add_center_dist` gives a prediction, so the class-range filter sees its distance.
pub fn to_box(token: &str, d: &Detection, class: &str, ego_to_world: &Pose) -> DetectionBox {
    let h = class_height(class);
    let m = ego_to_world.matrix();
    let t = m.apply([d.x as f64, d.y as f64, h / 2.0]);
    let q = ego_to_world.rotation;
    let y = yaw_quat(d.yaw as f64);
    // q ⊗ y (Hamilton product): the box's heading in the world frame.
    let rot = [
        q[0] * y[0] - q[1] * y[1] - q[2] * y[2] - q[3] * y[3],
        q[0] * y[1] + q[1] * y[0] + q[2] * y[3] - q[3] * y[2],
        q[0] * y[2] - q[1] * y[3] + q[2] * y[0] + q[3] * y[1],
        q[0] * y[3] + q[1] * y[2] - q[2] * y[1] + q[3] * y[0],
    ];
    let mut b = DetectionBox::new(token, t, class, d.score as f64);
    b.size = [d.width as f64, d.length as f64, h];
    b.rotation = rot;
    let e = ego_to_world.translation;
    b.ego_translation = Some([t[0] - e[0], t[1] - e[1], t[2] - e[2]]);
    b
}

/// The Astyx sample token of a frame: its 6-digit id.
pub fn astyx_token(id: u32) -> String {
    format!("{id:06}")
}

/// The frame of an Astyx sample token: exactly six ASCII digits (`astyx_token`'s form; "331",
/// "+00331" or a 7-digit id is None, since no ground truth is stored under it).
pub fn astyx_id(token: &str) -> Option<u32> {
    (token.len() == 6 && token.bytes().all(|b| b.is_ascii_digit())).then(|| token.parse().ok()).flatten()
}

/// Astyx labels of `frames` as ground truth: `Car` → `car`, only boxes whose centre lies in
/// `[x_min, x_max) × [y_min, y_max)` (the model's grid; evaluate with
/// [`EvalConfig::within`] the same extent, which leaves predictions outside it out too). Other
/// classes are left out (the Astyx benchmark of this project is car AP). Every frame gets an
/// entry, empty or not.
pub fn astyx_ground_truth(
    root: &Path,
    frames: impl IntoIterator<Item = u32>,
    extent: [f32; 4],
) -> Result<Submission, String> {
    let mut gt = Submission::default();
    for id in frames {
        let objs = astyx::read_objects(root, id).map_err(|e| e.to_string())?;
        let token = astyx_token(id);
        let boxes = objs
            .iter()
            .filter(|o| o.class == "Car")
            .filter(|o| in_extent(extent, o.center))
            .map(|o| {
                let mut b = DetectionBox::new(&token, o.center, "car", -1.0);
                b.size = [o.size[1], o.size[0], o.size[2]];
                b.rotation = o.rotation;
                b.ego_translation = Some(o.center);
                b
            })
            .collect();
        gt.add_boxes(&token, boxes);
    }
    Ok(gt)
}

#[cfg(test)]
mod tests {
    use super::*;
    use kpbev_core::{Config, GridKind, Preset, Size};

    #[test]
    fn astyx_ids_are_six_digits() {
        assert_eq!(astyx_id("000331"), Some(331));
        assert_eq!(astyx_id(&astyx_token(999_999)), Some(999_999));
        for bad in ["331", "+00331", "0003310", "4294967295", "00033a", "", "-00001"] {
            assert_eq!(astyx_id(bad), None, "{bad:?}");
        }
    }

    #[test]
    fn boxes_carry_their_distance_from_the_ego() {
        let d = Detection { x: 30.0, y: -40.0, width: 1.8, length: 4.5, score: 0.5, ..Detection::default() };
        let pose = Pose { translation: [100.0, 200.0, 1.0], rotation: [1.0, 0.0, 0.0, 0.0] };
        let b = to_box("s", &d, "car", &pose);
        assert_eq!(b.translation, [130.0, 160.0, 1.8]);
        assert_eq!(b.ego_translation, Some([30.0, -40.0, 0.8]));
        assert_eq!(b.ego_dist(), 50.0, "at the car range: the filter drops it");
    }

    #[test]
    fn unknown_class_id_is_an_error() {
        let cfg = Config::preset(Preset::KpbevMs, GridKind::Astyx, Size::Compact);
        assert_eq!(class_name(&cfg, 0).unwrap(), "car");
        let e = class_name(&cfg, 1).unwrap_err();
        assert!(e.contains("class id 1") && e.contains("1 classes"), "{e}");
    }
}
