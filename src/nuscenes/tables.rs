//! The 13 JSON tables of a nuScenes version folder (`v1.0-mini/*.json`), as serde records with
//! the devkit's field names. Writing them back gives files the devkit's `NuScenes` loads.

use std::path::Path;

use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};

/// `scene.json`: one 20 s drive.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Scene {
    pub token: String,
    pub log_token: String,
    pub nbr_samples: u32,
    pub first_sample_token: String,
    pub last_sample_token: String,
    pub name: String,
    pub description: String,
}

/// `sample.json`: one keyframe (2 Hz); `prev` / `next` are `""` at the scene's ends.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Sample {
    pub token: String,
    pub timestamp: u64,
    pub prev: String,
    pub next: String,
    pub scene_token: String,
}

/// `sample_data.json`: one sensor reading (keyframe or sweep), linked per sensor by `prev` / `next`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SampleData {
    pub token: String,
    pub sample_token: String,
    pub ego_pose_token: String,
    pub calibrated_sensor_token: String,
    pub timestamp: u64,
    pub fileformat: String,
    pub is_key_frame: bool,
    pub height: u32,
    pub width: u32,
    pub filename: String,
    pub prev: String,
    pub next: String,
}

/// `ego_pose.json`: ego → world at a sample_data's time (`rotation` `[w, x, y, z]`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct EgoPose {
    pub token: String,
    pub timestamp: u64,
    pub rotation: [f64; 4],
    pub translation: [f64; 3],
}

/// `calibrated_sensor.json`: sensor → ego (`camera_intrinsic` empty for radar and lidar).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CalibratedSensor {
    pub token: String,
    pub sensor_token: String,
    pub translation: [f64; 3],
    pub rotation: [f64; 4],
    #[serde(default)]
    pub camera_intrinsic: Vec<Vec<f64>>,
}

/// `sensor.json`: a channel (`RADAR_FRONT`, `LIDAR_TOP`, ...) and its modality.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Sensor {
    pub token: String,
    pub channel: String,
    pub modality: String,
}

/// `sample_annotation.json`: a 3D box in the world frame at one keyframe; `size` is `[w, l, h]`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SampleAnnotation {
    pub token: String,
    pub sample_token: String,
    pub instance_token: String,
    pub visibility_token: String,
    pub attribute_tokens: Vec<String>,
    pub translation: [f64; 3],
    pub size: [f64; 3],
    pub rotation: [f64; 4],
    pub prev: String,
    pub next: String,
    pub num_lidar_pts: i64,
    pub num_radar_pts: i64,
}

/// `category.json` (`index` only in the lidarseg versions of the table).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Category {
    pub token: String,
    pub name: String,
    pub description: String,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub index: Option<u32>,
}

/// `instance.json`: one object tracked over a scene.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Instance {
    pub token: String,
    pub category_token: String,
    pub nbr_annotations: u32,
    pub first_annotation_token: String,
    pub last_annotation_token: String,
}

/// `log.json`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Log {
    pub token: String,
    pub logfile: String,
    pub vehicle: String,
    pub date_captured: String,
    pub location: String,
}

/// `map.json` (the devkit requires the mask file `filename` to exist).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Map {
    pub category: String,
    pub token: String,
    pub filename: String,
    pub log_tokens: Vec<String>,
}

/// `attribute.json`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Attribute {
    pub token: String,
    pub name: String,
    pub description: String,
}

/// `visibility.json` (`level` like `"v80-100"`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Visibility {
    pub description: String,
    pub token: String,
    pub level: String,
}

/// All 13 tables of a version, in the files' order.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Tables {
    pub category: Vec<Category>,
    pub attribute: Vec<Attribute>,
    pub visibility: Vec<Visibility>,
    pub instance: Vec<Instance>,
    pub sensor: Vec<Sensor>,
    pub calibrated_sensor: Vec<CalibratedSensor>,
    pub ego_pose: Vec<EgoPose>,
    pub log: Vec<Log>,
    pub scene: Vec<Scene>,
    pub sample: Vec<Sample>,
    pub sample_data: Vec<SampleData>,
    pub sample_annotation: Vec<SampleAnnotation>,
    pub map: Vec<Map>,
}

fn load<T: DeserializeOwned>(dir: &Path, name: &str) -> Result<Vec<T>, String> {
    let path = dir.join(format!("{name}.json"));
    let text = std::fs::read_to_string(&path).map_err(|e| format!("{}: {e}", path.display()))?;
    serde_json::from_str(&text).map_err(|e| format!("{}: {e}", path.display()))
}

fn save<T: Serialize>(dir: &Path, name: &str, rows: &[T]) -> Result<(), String> {
    let path = dir.join(format!("{name}.json"));
    let text = serde_json::to_string(rows).map_err(|e| format!("{name}: {e}"))?;
    std::fs::write(&path, text).map_err(|e| format!("{}: {e}", path.display()))
}

impl Tables {
    /// Reads the 13 tables from a version folder (`<dataroot>/<version>`). The tables the radar
    /// reader does not need (log, map, attribute, visibility) may be absent: they read as empty.
    pub fn load(dir: &Path) -> Result<Tables, String> {
        let optional = |name: &str| dir.join(format!("{name}.json")).exists();
        Ok(Tables {
            category: load(dir, "category")?,
            attribute: if optional("attribute") { load(dir, "attribute")? } else { Vec::new() },
            visibility: if optional("visibility") { load(dir, "visibility")? } else { Vec::new() },
            instance: load(dir, "instance")?,
            sensor: load(dir, "sensor")?,
            calibrated_sensor: load(dir, "calibrated_sensor")?,
            ego_pose: load(dir, "ego_pose")?,
            log: if optional("log") { load(dir, "log")? } else { Vec::new() },
            scene: load(dir, "scene")?,
            sample: load(dir, "sample")?,
            sample_data: load(dir, "sample_data")?,
            sample_annotation: load(dir, "sample_annotation")?,
            map: if optional("map") { load(dir, "map")? } else { Vec::new() },
        })
    }

    /// Writes all 13 tables into `dir` (created if needed).
    pub fn save(&self, dir: &Path) -> Result<(), String> {
        std::fs::create_dir_all(dir).map_err(|e| format!("{}: {e}", dir.display()))?;
        save(dir, "category", &self.category)?;
        save(dir, "attribute", &self.attribute)?;
        save(dir, "visibility", &self.visibility)?;
        save(dir, "instance", &self.instance)?;
        save(dir, "sensor", &self.sensor)?;
        save(dir, "calibrated_sensor", &self.calibrated_sensor)?;
        save(dir, "ego_pose", &self.ego_pose)?;
        save(dir, "log", &self.log)?;
        save(dir, "scene", &self.scene)?;
        save(dir, "sample", &self.sample)?;
        save(dir, "sample_data", &self.sample_data)?;
        save(dir, "sample_annotation", &self.sample_annotation)?;
        save(dir, "map", &self.map)
    }
}
