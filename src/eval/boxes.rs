//! The devkit's submission layout, for predictions and for ground truth:
//! `{"meta": {...}, "results": {sample_token: [box, ...]}}`.
//!
//! A box is the devkit's `DetectionBox`: `sample_token`, `translation` [x, y, z] (m, global
//! frame), `size` [w, l, h] (m), `rotation` [w, x, y, z] (unit quaternion), `velocity`
//! [vx, vy] (m/s; `null` entries, the devkit's NaN, read as NaN), `detection_name`,
//! `detection_score` (absent = -1, as for the devkit's GT boxes) and `attribute_name` (''
//! allowed; absent = ''). Boxes may add `ego_translation` [3] (box centre minus
//! the ego position; absent = [0, 0, 0], as in `DetectionBox.deserialize`), `num_pts` (lidar +
//! radar points in the box; absent = -1, which no filter drops), and `num_lidar_pts` /
//! `num_radar_pts` (for the radar-only variant). `meta` may be absent on input; on output it is
//! always written (the devkit's `load_prediction` reads it).
//!
//! The order of `results` is kept as in the file (the devkit's `EvalBoxes` iterates samples in
//! insertion order, and that order decides which of two equal scores is ranked first); a
//! repeated key keeps its first position and its last value, as Python's `json.load` does.

use std::collections::HashMap;
use std::fmt;
use std::path::Path;

use serde::de::{Deserializer, MapAccess, Visitor};
use serde::ser::{SerializeMap, Serializer};
use serde::{Deserialize, Serialize};

/// The ten detection classes of the nuScenes detection challenge (`DETECTION_NAMES`).
pub const DETECTION_NAMES: [&str; 10] = [
    "car",
    "truck",
    "bus",
    "trailer",
    "construction_vehicle",
    "pedestrian",
    "motorcycle",
    "bicycle",
    "traffic_cone",
    "barrier",
];

/// The devkit's `ATTRIBUTE_NAMES` ('' is allowed as well).
pub const ATTRIBUTE_NAMES: [&str; 8] = [
    "pedestrian.moving",
    "pedestrian.sitting_lying_down",
    "pedestrian.standing",
    "cycle.with_rider",
    "cycle.without_rider",
    "vehicle.moving",
    "vehicle.parked",
    "vehicle.stopped",
];

/// The devkit's `max_boxes_per_sample` (detection_cvpr_2019), checked by `load_prediction`.
pub const MAX_BOXES_PER_SAMPLE: usize = 500;

fn minus_one_f64() -> f64 {
    -1.0
}

/// One box (the devkit's `DetectionBox`), prediction or ground truth.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct DetectionBox {
    pub sample_token: String,
    pub translation: [f64; 3],
    /// [w, l, h].
    pub size: [f64; 3],
    /// Quaternion [w, x, y, z].
    pub rotation: [f64; 4],
    #[serde(deserialize_with = "de_velocity")]
    pub velocity: [f64; 2],
    pub detection_name: String,
    #[serde(default = "minus_one_f64")]
    pub detection_score: f64,
    #[serde(default)]
    pub attribute_name: String,
    /// Box centre minus ego position (GT files, and predictions `results::to_box` writes; the
    /// range filter uses its xy norm).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub ego_translation: Option<[f64; 3]>,
    /// Lidar + radar points in the box (GT files); `None` reads as the devkit's -1.
    #[serde(default, skip_serializing_if = "Option::is_none", deserialize_with = "de_opt_int")]
    pub num_pts: Option<i64>,
    #[serde(default, skip_serializing_if = "Option::is_none", deserialize_with = "de_opt_int")]
    pub num_lidar_pts: Option<i64>,
    #[serde(default, skip_serializing_if = "Option::is_none", deserialize_with = "de_opt_int")]
    pub num_radar_pts: Option<i64>,
}

impl DetectionBox {
    /// A box with the given centre, class and score, and neutral other fields.
    pub fn new(sample_token: &str, translation: [f64; 3], detection_name: &str, detection_score: f64) -> Self {
        DetectionBox {
            sample_token: sample_token.to_string(),
            translation,
            size: [1.0, 1.0, 1.0],
            rotation: [1.0, 0.0, 0.0, 0.0],
            velocity: [0.0, 0.0],
            detection_name: detection_name.to_string(),
            detection_score,
            attribute_name: String::new(),
            ego_translation: None,
            num_pts: None,
            num_lidar_pts: None,
            num_radar_pts: None,
        }
    }

    /// `EvalBox.ego_dist`: `np.sqrt(np.sum(np.array(ego_translation[:2]) ** 2))`.
    pub fn ego_dist(&self) -> f64 {
        let e = self.ego_translation.unwrap_or([0.0; 3]);
        (0.0 + e[0] * e[0] + e[1] * e[1]).sqrt()
    }

    /// `num_pts` as the devkit holds it (-1 when absent).
    pub fn num_pts_or_default(&self) -> i64 {
        self.num_pts.unwrap_or(-1)
    }
}

/// `velocity` entries may be `null` (the devkit writes NaN velocities of some annotations).
fn de_velocity<'de, D: Deserializer<'de>>(d: D) -> Result<[f64; 2], D::Error> {
    let v: [Option<f64>; 2] = Deserialize::deserialize(d)?;
    Ok([v[0].unwrap_or(f64::NAN), v[1].unwrap_or(f64::NAN)])
}

/// An integer count that may be written as a float (`int(content['num_pts'])` accepts 3.0).
fn de_opt_int<'de, D: Deserializer<'de>>(d: D) -> Result<Option<i64>, D::Error> {
    let v: Option<f64> = Deserialize::deserialize(d)?;
    Ok(v.map(|x| x.trunc() as i64))
}

/// A results file: predictions or ground truth.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Submission {
    /// The `meta` object as read (`None` when absent).
    pub meta: Option<serde_json::Value>,
    /// `results`, in file order: (sample token, boxes).
    pub results: Vec<(String, Vec<DetectionBox>)>,
}

/// The `meta` written when a submission has none: a radar-only method.
pub fn default_meta() -> serde_json::Value {
    serde_json::json!({
        "use_camera": false,
        "use_lidar": false,
        "use_radar": true,
        "use_map": false,
        "use_external": false
    })
}

impl Submission {
    /// All boxes, in the devkit's `EvalBoxes.all` order.
    pub fn all(&self) -> impl Iterator<Item = &DetectionBox> {
        self.results.iter().flat_map(|(_, b)| b.iter())
    }

    /// Number of boxes.
    pub fn num_boxes(&self) -> usize {
        self.results.iter().map(|(_, b)| b.len()).sum()
    }

    /// Appends boxes to a sample (created at the end when new), like `EvalBoxes.add_boxes`.
    pub fn add_boxes(&mut self, sample_token: &str, boxes: Vec<DetectionBox>) {
        match self.results.iter_mut().find(|(t, _)| t == sample_token) {
            Some((_, b)) => b.extend(boxes),
            None => self.results.push((sample_token.to_string(), boxes)),
        }
    }

    /// Parses the JSON text of a submission.
    pub fn from_json(text: &str) -> Result<Self, String> {
        serde_json::from_str(text).map_err(|e| format!("invalid submission JSON: {e}"))
    }

    /// Serializes to JSON (compact).
    pub fn to_json(&self) -> String {
        serde_json::to_string(self).expect("a submission always serializes")
    }

    /// Reads a submission file.
    pub fn load(path: &Path) -> Result<Self, String> {
        let text = std::fs::read_to_string(path).map_err(|e| format!("{}: {e}", path.display()))?;
        Self::from_json(&text).map_err(|e| format!("{}: {e}", path.display()))
    }

    /// Writes a submission file (compact JSON).
    pub fn save(&self, path: &Path) -> Result<(), String> {
        std::fs::write(path, self.to_json()).map_err(|e| format!("{}: {e}", path.display()))
    }

    /// What the devkit's `DetectionBox` constructor asserts on (class and attribute names, a
    /// non-NaN score and coordinates) and, with `max_boxes_per_sample`, `load_prediction`'s
    /// limit. Returns every problem found (at most 20 listed).
    pub fn validate(&self, max_boxes_per_sample: Option<usize>) -> Result<(), String> {
        let mut problems = Vec::new();
        let mut count = 0usize;
        let mut note = |p: String| {
            count += 1;
            if count <= 20 {
                problems.push(p);
            }
        };
        for (token, boxes) in &self.results {
            if let Some(max) = max_boxes_per_sample {
                if boxes.len() > max {
                    note(format!("sample {token}: {} boxes, more than {max}", boxes.len()));
                }
            }
            for (i, b) in boxes.iter().enumerate() {
                let at = || format!("sample {token} box {i}");
                if !DETECTION_NAMES.contains(&b.detection_name.as_str()) {
                    note(format!("{}: unknown detection_name {:?}", at(), b.detection_name));
                }
                if !b.attribute_name.is_empty() && !ATTRIBUTE_NAMES.contains(&b.attribute_name.as_str()) {
                    note(format!("{}: unknown attribute_name {:?}", at(), b.attribute_name));
                }
                if b.detection_score.is_nan() {
                    note(format!("{}: detection_score is NaN", at()));
                }
                let coords = b.translation.iter().chain(&b.size).chain(&b.rotation);
                if coords.chain(b.ego_translation.iter().flatten()).any(|v| v.is_nan()) {
                    note(format!("{}: NaN in translation, size, rotation or ego_translation", at()));
                }
            }
        }
        if count == 0 {
            Ok(())
        } else {
            let more = if count > 20 { format!(" (and {} more)", count - 20) } else { String::new() };
            Err(format!("{}{more}", problems.join("; ")))
        }
    }
}

impl Serialize for Submission {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        struct Results<'a>(&'a [(String, Vec<DetectionBox>)]);
        impl Serialize for Results<'_> {
            fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
                let mut m = s.serialize_map(Some(self.0.len()))?;
                for (token, boxes) in self.0 {
                    m.serialize_entry(token, boxes)?;
                }
                m.end()
            }
        }
        let mut m = s.serialize_map(Some(2))?;
        match &self.meta {
            Some(meta) => m.serialize_entry("meta", meta)?,
            None => m.serialize_entry("meta", &default_meta())?,
        }
        m.serialize_entry("results", &Results(&self.results))?;
        m.end()
    }
}

/// `results` read in file order.
struct OrderedResults(Vec<(String, Vec<DetectionBox>)>);

impl<'de> Deserialize<'de> for OrderedResults {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct V;
        impl<'de> Visitor<'de> for V {
            type Value = OrderedResults;
            fn expecting(&self, f: &mut fmt::Formatter) -> fmt::Result {
                f.write_str("an object mapping sample tokens to lists of boxes")
            }
            fn visit_map<A: MapAccess<'de>>(self, mut map: A) -> Result<OrderedResults, A::Error> {
                let mut out: Vec<(String, Vec<DetectionBox>)> = Vec::new();
                let mut index: HashMap<String, usize> = HashMap::new();
                while let Some((token, boxes)) = map.next_entry::<String, Vec<DetectionBox>>()? {
                    match index.get(&token) {
                        Some(&i) => out[i].1 = boxes,
                        None => {
                            index.insert(token.clone(), out.len());
                            out.push((token, boxes));
                        }
                    }
                }
                Ok(OrderedResults(out))
            }
        }
        d.deserialize_map(V)
    }
}

impl<'de> Deserialize<'de> for Submission {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        #[derive(Deserialize)]
        struct Raw {
            #[serde(default)]
            meta: Option<serde_json::Value>,
            results: OrderedResults,
        }
        let raw = Raw::deserialize(d)?;
        Ok(Submission { meta: raw.meta, results: raw.results.0 })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const TEXT: &str = r#"{"results": {
        "s2": [{"sample_token": "s2", "translation": [1.5, 2, 0], "size": [1, 4, 1.5],
                "rotation": [1, 0, 0, 0], "velocity": [null, 0.5], "detection_name": "car",
                "attribute_name": "", "ego_translation": [3, 4, 0], "num_pts": 3.0,
                "num_radar_pts": 1}],
        "s1": [],
        "s0": [{"sample_token": "s0", "translation": [0, 0, 0], "size": [1, 1, 1],
                "rotation": [1, 0, 0, 0], "velocity": [0, 0], "detection_name": "pedestrian",
                "detection_score": 0.25, "attribute_name": "pedestrian.moving"}]}}"#;

    #[test]
    fn parses_in_file_order_with_defaults() {
        let s = Submission::from_json(TEXT).unwrap();
        assert!(s.meta.is_none());
        let tokens: Vec<&str> = s.results.iter().map(|(t, _)| t.as_str()).collect();
        assert_eq!(tokens, ["s2", "s1", "s0"]);
        let b = &s.results[0].1[0];
        assert_eq!(b.detection_score, -1.0);
        assert!(b.velocity[0].is_nan() && b.velocity[1] == 0.5);
        assert_eq!(b.num_pts, Some(3));
        assert_eq!(b.num_radar_pts, Some(1));
        assert_eq!(b.num_lidar_pts, None);
        assert_eq!(b.ego_dist(), 5.0);
        let p = &s.results[2].1[0];
        assert_eq!(p.num_pts_or_default(), -1);
        assert_eq!(p.ego_dist(), 0.0);
        assert_eq!(s.num_boxes(), 2);
        s.validate(Some(MAX_BOXES_PER_SAMPLE)).unwrap();
    }

    #[test]
    fn round_trips_and_writes_meta() {
        let s = Submission::from_json(TEXT).unwrap();
        let text = s.to_json();
        let v: serde_json::Value = serde_json::from_str(&text).unwrap();
        assert_eq!(v["meta"]["use_radar"], true);
        let back = Submission::from_json(&text).unwrap();
        assert_eq!(back.results.len(), 3);
        assert_eq!(back.results[0].0, "s2");
        assert_eq!(back.results[2].1, s.results[2].1);
        // Optional GT fields are not written when absent.
        assert!(v["results"]["s0"][0].get("num_pts").is_none());
    }

    #[test]
    fn repeated_key_keeps_first_position_last_value() {
        let t = r#"{"meta": {"a": 1}, "results": {"a": [], "b": [], "a": [{"sample_token": "a",
            "translation": [0, 0, 0], "size": [1, 1, 1], "rotation": [1, 0, 0, 0],
            "velocity": [0, 0], "detection_name": "car", "detection_score": 1}]}}"#;
        let s = Submission::from_json(t).unwrap();
        assert_eq!(s.results.len(), 2);
        assert_eq!(s.results[0].0, "a");
        assert_eq!(s.results[0].1.len(), 1);
        assert_eq!(s.meta.unwrap()["a"], 1);
    }

    #[test]
    fn floats_parse_correctly_rounded() {
        // Python's repr output; serde_json's default float parser gets about 1 in 10 such
        // 17-digit values wrong by an ulp (hence the `float_roundtrip` feature).
        for text in ["-48.806484527285164", "29.389262016036042", "49.99999999999999"] {
            let v: f64 = serde_json::from_str(text).unwrap();
            assert_eq!(v, text.parse::<f64>().unwrap(), "{text}");
        }
    }

    #[test]
    fn validate_reports_devkit_assertions() {
        let mut s = Submission::default();
        let mut b = DetectionBox::new("x", [0.0; 3], "lorry", f64::NAN);
        b.attribute_name = "flying".into();
        s.add_boxes("x", vec![b]);
        let e = s.validate(None).unwrap_err();
        assert!(e.contains("lorry") && e.contains("flying") && e.contains("NaN"), "{e}");
        let mut s = Submission::default();
        s.add_boxes("x", vec![DetectionBox::new("x", [0.0; 3], "car", 0.5); 3]);
        assert!(s.validate(Some(2)).is_err());
        assert!(s.validate(Some(3)).is_ok());
        assert!(Submission::from_json(r#"{"meta": {}}"#).is_err());
    }
}
