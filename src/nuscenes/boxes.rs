//! Ground-truth boxes: `sample_annotation` records (world frame) brought into the reference ego
//! frame as the devkit does (`Box.translate(-pose.t)`, then `Box.rotate(pose.q⁻¹)`), the
//! category → detection-name mapping of `nuscenes.eval.detection.utils`, and the quaternion
//! arithmetic of `pyquaternion` that both need.

use super::tables::SampleAnnotation;

/// A quaternion `[w, x, y, z]`.
pub type Quat = [f64; 4];

/// The quaternion scaled to unit norm (pyquaternion's `_normalise`; zero stays zero).
pub fn normalised(q: Quat) -> Quat {
    let n = (q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]).sqrt();
    if n > 0.0 {
        [q[0] / n, q[1] / n, q[2] / n, q[3] / n]
    } else {
        q
    }
}

/// The Hamilton product `a · b` (rotation `b` first, then `a`).
pub fn mul(a: Quat, b: Quat) -> Quat {
    [
        a[0] * b[0] - a[1] * b[1] - a[2] * b[2] - a[3] * b[3],
        a[0] * b[1] + a[1] * b[0] + a[2] * b[3] - a[3] * b[2],
        a[0] * b[2] - a[1] * b[3] + a[2] * b[0] + a[3] * b[1],
        a[0] * b[3] + a[1] * b[2] - a[2] * b[1] + a[3] * b[0],
    ]
}

/// pyquaternion's `inverse`: the conjugate divided by the squared norm.
pub fn inverse(q: Quat) -> Quat {
    let n2 = q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3];
    [q[0] / n2, -q[1] / n2, -q[2] / n2, -q[3] / n2]
}

/// The rotation matrix of `q` (normalised first, as pyquaternion's `rotation_matrix`).
pub fn rotation_matrix(q: Quat) -> [[f64; 3]; 3] {
    let [w, x, y, z] = normalised(q);
    [
        [1.0 - 2.0 * (y * y + z * z), 2.0 * (x * y - w * z), 2.0 * (x * z + w * y)],
        [2.0 * (x * y + w * z), 1.0 - 2.0 * (x * x + z * z), 2.0 * (y * z - w * x)],
        [2.0 * (x * z - w * y), 2.0 * (y * z + w * x), 1.0 - 2.0 * (x * x + y * y)],
    ]
}

/// `R · v`.
pub fn rotate(r: &[[f64; 3]; 3], v: [f64; 3]) -> [f64; 3] {
    [
        r[0][0] * v[0] + r[0][1] * v[1] + r[0][2] * v[2],
        r[1][0] * v[0] + r[1][1] * v[1] + r[1][2] * v[2],
        r[2][0] * v[0] + r[2][1] * v[1] + r[2][2] * v[2],
    ]
}

/// pyquaternion's `yaw_pitch_roll[0]`: `atan2(2 (w z − x y), 1 − 2 (y² + z²))` of the normalised
/// quaternion.
pub fn yaw(q: Quat) -> f64 {
    let [w, x, y, z] = normalised(q);
    (2.0 * (w * z - x * y)).atan2(1.0 - 2.0 * (y * y + z * z))
}

/// The quaternion of a rotation by `yaw` about +z.
pub fn from_yaw(yaw: f64) -> Quat {
    [(yaw / 2.0).cos(), 0.0, 0.0, (yaw / 2.0).sin()]
}

/// The devkit's `category_to_detection_name` (categories outside the ten classes give None).
pub fn detection_name(category: &str) -> Option<&'static str> {
    Some(match category {
        "movable_object.barrier" => "barrier",
        "vehicle.bicycle" => "bicycle",
        "vehicle.bus.bendy" | "vehicle.bus.rigid" => "bus",
        "vehicle.car" => "car",
        "vehicle.construction" => "construction_vehicle",
        "vehicle.motorcycle" => "motorcycle",
        "human.pedestrian.adult"
        | "human.pedestrian.child"
        | "human.pedestrian.construction_worker"
        | "human.pedestrian.police_officer" => "pedestrian",
        "movable_object.trafficcone" => "traffic_cone",
        "vehicle.trailer" => "trailer",
        "vehicle.truck" => "truck",
        _ => return None,
    })
}

/// One annotated object at a keyframe, in the reference ego frame and in the world frame.
#[derive(Clone, Debug, PartialEq)]
pub struct GtBox {
    /// The `sample_annotation` token.
    pub token: String,
    pub instance_token: String,
    /// The nuScenes category (`vehicle.car`, ...).
    pub category: String,
    /// The detection class, or None for categories the detection task ignores.
    pub detection_name: Option<&'static str>,
    /// Box centre in the reference ego frame (m).
    pub center: [f64; 3],
    /// Orientation in the reference ego frame (`pose.q⁻¹ · q_world`).
    pub orientation: Quat,
    /// Heading in the reference ego frame (rad, pyquaternion's yaw of `orientation`).
    pub yaw: f64,
    /// `[w, l, h]` (m), `l` along the heading.
    pub size: [f64; 3],
    /// World-frame centre (the annotation's `translation`), for results files.
    pub translation: [f64; 3],
    /// World-frame orientation (the annotation's `rotation`).
    pub rotation: Quat,
    /// Box centre minus the ego position (world axes): the devkit's `ego_translation`.
    pub ego_translation: [f64; 3],
    pub num_lidar_pts: i64,
    pub num_radar_pts: i64,
    /// The one attribute token, if any.
    pub attribute_tokens: Vec<String>,
}

impl GtBox {
    /// The annotation in the ego frame whose ego → world pose is `(t, q)`.
    pub fn from_annotation(ann: &SampleAnnotation, category: &str, t: [f64; 3], q: Quat) -> GtBox {
        let qi = inverse(q);
        let d = [ann.translation[0] - t[0], ann.translation[1] - t[1], ann.translation[2] - t[2]];
        let center = rotate(&rotation_matrix(qi), d);
        let orientation = mul(qi, ann.rotation);
        GtBox {
            token: ann.token.clone(),
            instance_token: ann.instance_token.clone(),
            category: category.to_string(),
            detection_name: detection_name(category),
            center,
            orientation,
            yaw: yaw(orientation),
            size: ann.size,
            translation: ann.translation,
            rotation: ann.rotation,
            ego_translation: d,
            num_lidar_pts: ann.num_lidar_pts,
            num_radar_pts: ann.num_radar_pts,
            attribute_tokens: ann.attribute_tokens.clone(),
        }
    }

    /// BEV distance of the centre from the ego origin (the devkit's `ego_dist`).
    pub fn ego_dist(&self) -> f64 {
        (self.ego_translation[0].powi(2) + self.ego_translation[1].powi(2)).sqrt()
    }
}
