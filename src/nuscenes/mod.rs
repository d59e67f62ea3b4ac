//! nuScenes reader: the JSON tables of a version (`<dataroot>/<version>/*.json`) and the
//! RADAR_* PCD files, giving per keyframe what the detector takes: the radar sweeps of SPEC 1
//! (each radar's keyframe `sample_data` and its `prev` chain, as the devkit's
//! `from_file_multisweep` walks them), the reference (the LIDAR_TOP keyframe's timestamp and
//! ego pose) and the ground-truth boxes in that reference ego frame.
//!
//! ```no_run
//! # use kpbev::nuscenes::{NuScenes, SweepOptions};
//! let nusc = NuScenes::open("data/nuscenes".as_ref(), "v1.0-mini").unwrap();
//! for token in nusc.sample_tokens() {
//!     let kf = nusc.keyframe(&token, &SweepOptions::default()).unwrap();
//!     for s in &kf.sweeps {
//!         // detector.push_sweep(s.sensor, s.timestamp_us, &s.sensor_to_ego, &s.ego_to_world, &s.radar_points())
//!     }
//!     // detector.detect(kf.timestamp_us, &kf.ego_to_world, &mut out)
//! }
//! ```

pub mod boxes;
pub mod rig;
pub mod sweeps;
pub mod tables;

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use kpbev_core::Pose;

pub use boxes::{detection_name, GtBox};
pub use sweeps::{remove_close, Filters, Sweep, SweepOptions};
pub use tables::Tables;

use tables::{CalibratedSensor, EgoPose, Sample, SampleAnnotation, SampleData};

/// The five radars, in sensor-index order (`Sweep::sensor` is the position here).
pub const RADAR_CHANNELS: [&str; 5] =
    ["RADAR_FRONT", "RADAR_FRONT_LEFT", "RADAR_FRONT_RIGHT", "RADAR_BACK_LEFT", "RADAR_BACK_RIGHT"];

/// The reference channel of a keyframe.
pub const REF_CHANNEL: &str = "LIDAR_TOP";

/// The devkit's `mini_train` scenes.
pub const MINI_TRAIN: [&str; 8] =
    ["scene-0061", "scene-0553", "scene-0655", "scene-0757", "scene-0796", "scene-1077", "scene-1094", "scene-1100"];
/// The devkit's `mini_val` scenes.
pub const MINI_VAL: [&str; 2] = ["scene-0103", "scene-0916"];
/// The ten scenes of v1.0-mini, in the order of its `scene.json`.
pub const MINI_SCENES: [&str; 10] = [
    "scene-0061",
    "scene-0103",
    "scene-0553",
    "scene-0655",
    "scene-0757",
    "scene-0796",
    "scene-0916",
    "scene-1077",
    "scene-1094",
    "scene-1100",
];

/// Everything the detector needs at one keyframe.
#[derive(Clone, Debug, PartialEq)]
pub struct Keyframe {
    pub sample_token: String,
    pub scene_name: String,
    /// `t_ref`: the LIDAR_TOP keyframe's timestamp (µs).
    pub timestamp_us: u64,
    /// The reference ego → world pose (the LIDAR_TOP keyframe's `ego_pose`).
    pub ego_to_world: Pose,
    /// Sorted by sensor index, each sensor's sweeps oldest first (the order `push_sweep` needs).
    pub sweeps: Vec<Sweep>,
    /// All annotations of the sample, in the reference ego frame (filter by `detection_name`).
    pub boxes: Vec<GtBox>,
}

/// What a streaming detector already holds: the newest sweep pushed per sensor. Consecutive
/// keyframes share sweeps (the devkit takes each radar's last five at every keyframe), so a
/// detector fed keyframe after keyframe without `reset` must get only the new ones.
///
/// ```no_run
/// # use kpbev::nuscenes::{NuScenes, Pushed, SweepOptions};
/// # let nusc = NuScenes::open("d".as_ref(), "v1.0-mini").unwrap();
/// let mut pushed = Pushed::default();
/// for token in nusc.sample_tokens() {
///     let kf = nusc.keyframe(&token, &SweepOptions::default()).unwrap();
///     let (new_scene, sweeps) = pushed.take(&kf);
///     // if new_scene { detector.reset() }; push `sweeps` in order; detect at kf.timestamp_us
/// }
/// ```
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct Pushed {
    scene: String,
    newest: [Option<u64>; 5],
}

impl Pushed {
    /// The sweeps of `kf` not pushed yet (in `kf.sweeps` order: sensor, then oldest first), and
    /// whether `kf` starts another scene (then the detector should be reset first; all its
    /// sweeps are returned).
    pub fn take<'a>(&mut self, kf: &'a Keyframe) -> (bool, Vec<&'a Sweep>) {
        let new_scene = kf.scene_name != self.scene;
        if new_scene {
            self.scene = kf.scene_name.clone();
            self.newest = [None; 5];
        }
        let mut out = Vec::new();
        for s in &kf.sweeps {
            let n = &mut self.newest[s.sensor as usize];
            if n.is_none_or(|t| s.timestamp_us > t) {
                *n = Some(s.timestamp_us);
                out.push(s);
            }
        }
        (new_scene, out)
    }
}

/// An opened nuScenes version: the tables and their token indices.
pub struct NuScenes {
    pub dataroot: PathBuf,
    pub version: String,
    pub tables: Tables,
    sample: HashMap<String, usize>,
    sample_data: HashMap<String, usize>,
    ego_pose: HashMap<String, usize>,
    calibrated_sensor: HashMap<String, usize>,
    annotation: HashMap<String, usize>,
    /// sample_data token → channel.
    channel: HashMap<String, String>,
    /// (sample token, channel) → keyframe sample_data token.
    keyframe_data: HashMap<(String, String), String>,
    /// sample token → its annotation tokens, in table order.
    anns: HashMap<String, Vec<String>>,
    /// instance token → category name.
    category_of_instance: HashMap<String, String>,
    scene_name: HashMap<String, String>,
}

fn index<T>(rows: &[T], token: impl Fn(&T) -> &str) -> HashMap<String, usize> {
    rows.iter().enumerate().map(|(i, r)| (token(r).to_string(), i)).collect()
}

/// A pose from a table's translation and rotation.
pub fn pose(translation: [f64; 3], rotation: [f64; 4]) -> Pose {
    Pose { translation, rotation }
}

impl NuScenes {
    /// Loads `<dataroot>/<version>/*.json` and indexes it.
    pub fn open(dataroot: &Path, version: &str) -> Result<NuScenes, String> {
        let dir = dataroot.join(version);
        if !dir.is_dir() {
            return Err(format!("database version not found: {}", dir.display()));
        }
        Ok(NuScenes::from_tables(dataroot, version, Tables::load(&dir)?))
    }

    /// Indexes tables already in memory (files are still read from `dataroot`).
    pub fn from_tables(dataroot: &Path, version: &str, tables: Tables) -> NuScenes {
        let sensor_channel: HashMap<&str, &str> =
            tables.sensor.iter().map(|s| (s.token.as_str(), s.channel.as_str())).collect();
        let cs_channel: HashMap<&str, &str> = tables
            .calibrated_sensor
            .iter()
            .map(|c| (c.token.as_str(), *sensor_channel.get(c.sensor_token.as_str()).unwrap_or(&"")))
            .collect();
        let mut channel = HashMap::new();
        let mut keyframe_data = HashMap::new();
        for sd in &tables.sample_data {
            let ch = cs_channel.get(sd.calibrated_sensor_token.as_str()).copied().unwrap_or("").to_string();
            if sd.is_key_frame {
                keyframe_data.insert((sd.sample_token.clone(), ch.clone()), sd.token.clone());
            }
            channel.insert(sd.token.clone(), ch);
        }
        let mut anns: HashMap<String, Vec<String>> = HashMap::new();
        for a in &tables.sample_annotation {
            anns.entry(a.sample_token.clone()).or_default().push(a.token.clone());
        }
        let category: HashMap<&str, &str> =
            tables.category.iter().map(|c| (c.token.as_str(), c.name.as_str())).collect();
        let category_of_instance = tables
            .instance
            .iter()
            .map(|i| (i.token.clone(), category.get(i.category_token.as_str()).copied().unwrap_or("").to_string()))
            .collect();
        let scene_name = tables.scene.iter().map(|s| (s.token.clone(), s.name.clone())).collect();
        NuScenes {
            dataroot: dataroot.to_path_buf(),
            version: version.to_string(),
            sample: index(&tables.sample, |r| &r.token),
            sample_data: index(&tables.sample_data, |r| &r.token),
            ego_pose: index(&tables.ego_pose, |r| &r.token),
            calibrated_sensor: index(&tables.calibrated_sensor, |r| &r.token),
            annotation: index(&tables.sample_annotation, |r| &r.token),
            channel,
            keyframe_data,
            anns,
            category_of_instance,
            scene_name,
            tables,
        }
    }

    /// A sample by token.
    pub fn sample(&self, token: &str) -> Result<&Sample, String> {
        self.sample.get(token).map(|&i| &self.tables.sample[i]).ok_or_else(|| format!("no sample {token}"))
    }

    /// A sample_data record by token.
    pub fn sample_data(&self, token: &str) -> Result<&SampleData, String> {
        self.sample_data
            .get(token)
            .map(|&i| &self.tables.sample_data[i])
            .ok_or_else(|| format!("no sample_data {token}"))
    }

    /// An ego_pose record by token.
    pub fn ego_pose(&self, token: &str) -> Result<&EgoPose, String> {
        self.ego_pose.get(token).map(|&i| &self.tables.ego_pose[i]).ok_or_else(|| format!("no ego_pose {token}"))
    }

    /// A calibrated_sensor record by token.
    pub fn calibrated_sensor(&self, token: &str) -> Result<&CalibratedSensor, String> {
        self.calibrated_sensor
            .get(token)
            .map(|&i| &self.tables.calibrated_sensor[i])
            .ok_or_else(|| format!("no calibrated_sensor {token}"))
    }

    /// A sample_annotation record by token.
    pub fn annotation(&self, token: &str) -> Result<&SampleAnnotation, String> {
        self.annotation
            .get(token)
            .map(|&i| &self.tables.sample_annotation[i])
            .ok_or_else(|| format!("no sample_annotation {token}"))
    }

    /// The channel of a sample_data record (`""` when its sensor is unknown).
    pub fn channel(&self, sample_data_token: &str) -> &str {
        self.channel.get(sample_data_token).map(String::as_str).unwrap_or("")
    }

    /// The keyframe sample_data token of `channel` in a sample (the devkit's `sample['data'][channel]`).
    pub fn keyframe_data(&self, sample_token: &str, channel: &str) -> Option<&str> {
        self.keyframe_data.get(&(sample_token.to_string(), channel.to_string())).map(String::as_str)
    }

    /// The path of a sample_data's file.
    pub fn data_path(&self, sd: &SampleData) -> PathBuf {
        self.dataroot.join(&sd.filename)
    }

    /// All sample tokens, scene by scene (scene table order), each scene's samples in time order.
    pub fn sample_tokens(&self) -> Vec<String> {
        self.tables.scene.iter().flat_map(|s| self.scene_sample_tokens(&s.name)).collect()
    }

    /// The sample tokens of the scene named `name`, in time order (empty when unknown).
    pub fn scene_sample_tokens(&self, name: &str) -> Vec<String> {
        let mut out = Vec::new();
        let Some(scene) = self.tables.scene.iter().find(|s| s.name == name) else { return out };
        let mut tok = scene.first_sample_token.clone();
        while !tok.is_empty() {
            let Ok(s) = self.sample(&tok) else { break };
            out.push(tok.clone());
            tok = s.next.clone();
        }
        out
    }

    /// The scene name of a sample.
    pub fn scene_name(&self, sample_token: &str) -> Result<&str, String> {
        let s = self.sample(sample_token)?;
        self.scene_name.get(&s.scene_token).map(String::as_str).ok_or_else(|| format!("no scene {}", s.scene_token))
    }

    /// The category name of an annotation (through its instance).
    pub fn category(&self, ann: &SampleAnnotation) -> &str {
        self.category_of_instance.get(&ann.instance_token).map(String::as_str).unwrap_or("")
    }

    /// The name of an annotation's attribute (`""` when it has none; the first when several).
    pub fn attribute_name(&self, ann: &SampleAnnotation) -> &str {
        let Some(tok) = ann.attribute_tokens.first() else { return "" };
        self.tables.attribute.iter().find(|a| &a.token == tok).map(|a| a.name.as_str()).unwrap_or("")
    }

    /// The sweeps of one radar channel at a sample, newest first (the devkit's walk order).
    pub fn channel_sweeps(&self, sample_token: &str, channel: &str, opts: &SweepOptions) -> Result<Vec<Sweep>, String> {
        let sensor =
            RADAR_CHANNELS.iter().position(|&c| c == channel).ok_or_else(|| format!("{channel} is no radar"))?;
        let mut out = Vec::new();
        let Some(mut tok) = self.keyframe_data(sample_token, channel).map(str::to_string) else { return Ok(out) };
        for _ in 0..opts.nsweeps {
            let sd = self.sample_data(&tok)?;
            let mut points = crate::pcd::read(&self.data_path(sd))?;
            points.retain(|p| opts.filters.keeps(p));
            if opts.min_distance > 0.0 {
                remove_close(&mut points, opts.min_distance);
            }
            let cs = self.calibrated_sensor(&sd.calibrated_sensor_token)?;
            let ep = self.ego_pose(&sd.ego_pose_token)?;
            out.push(Sweep {
                sensor: sensor as u32,
                channel: RADAR_CHANNELS[sensor],
                token: sd.token.clone(),
                timestamp_us: sd.timestamp,
                is_key_frame: sd.is_key_frame,
                sensor_to_ego: pose(cs.translation, cs.rotation),
                ego_to_world: pose(ep.translation, ep.rotation),
                points,
            });
            if sd.prev.is_empty() {
                break;
            }
            tok = sd.prev.clone();
        }
        Ok(out)
    }

    /// The reference of a sample: the LIDAR_TOP keyframe's timestamp and ego pose.
    pub fn reference(&self, sample_token: &str) -> Result<(u64, Pose), String> {
        let tok = self
            .keyframe_data(sample_token, REF_CHANNEL)
            .ok_or_else(|| format!("sample {sample_token} has no {REF_CHANNEL} keyframe"))?;
        let sd = self.sample_data(tok)?;
        let ep = self.ego_pose(&sd.ego_pose_token)?;
        Ok((sd.timestamp, pose(ep.translation, ep.rotation)))
    }

    /// The annotations of a sample in the ego frame of `ego_to_world`.
    pub fn boxes(&self, sample_token: &str, ego_to_world: &Pose) -> Result<Vec<GtBox>, String> {
        let mut out = Vec::new();
        for tok in self.anns.get(sample_token).map(Vec::as_slice).unwrap_or(&[]) {
            let a = self.annotation(tok)?;
            out.push(GtBox::from_annotation(a, self.category(a), ego_to_world.translation, ego_to_world.rotation));
        }
        Ok(out)
    }

    /// Everything for one keyframe: sweeps of all five radars (sensor order, oldest first), the
    /// reference and the boxes.
    pub fn keyframe(&self, sample_token: &str, opts: &SweepOptions) -> Result<Keyframe, String> {
        let (timestamp_us, ego_to_world) = self.reference(sample_token)?;
        let mut sweeps = Vec::new();
        for ch in RADAR_CHANNELS {
            let mut s = self.channel_sweeps(sample_token, ch, opts)?;
            s.reverse();
            sweeps.extend(s);
        }
        Ok(Keyframe {
            sample_token: sample_token.to_string(),
            scene_name: self.scene_name(sample_token)?.to_string(),
            timestamp_us,
            ego_to_world,
            boxes: self.boxes(sample_token, &ego_to_world)?,
            sweeps,
        })
    }

    /// The devkit's `box_velocity` (world frame, m/s): centred difference over the annotation's
    /// `prev` / `next` (one-sided at the ends), NaN when there is neither or when the time gap
    /// exceeds 1.5 s (3 s for a centred difference).
    pub fn box_velocity(&self, ann_token: &str) -> Result<[f64; 3], String> {
        let cur = self.annotation(ann_token)?;
        let nan = [f64::NAN; 3];
        if cur.prev.is_empty() && cur.next.is_empty() {
            return Ok(nan);
        }
        let first = if cur.prev.is_empty() { cur } else { self.annotation(&cur.prev)? };
        let last = if cur.next.is_empty() { cur } else { self.annotation(&cur.next)? };
        let t_last = 1e-6 * self.sample(&last.sample_token)?.timestamp as f64;
        let t_first = 1e-6 * self.sample(&first.sample_token)?.timestamp as f64;
        let dt = t_last - t_first;
        let max_dt = if !cur.prev.is_empty() && !cur.next.is_empty() { 3.0 } else { 1.5 };
        if dt > max_dt {
            return Ok(nan);
        }
        let d = |i: usize| (last.translation[i] - first.translation[i]) / dt;
        Ok([d(0), d(1), d(2)])
    }
}

/// The mini split a scene belongs to (`"mini_train"` / `"mini_val"`), if any.
pub fn mini_split(scene_name: &str) -> Option<&'static str> {
    if MINI_TRAIN.contains(&scene_name) {
        Some("mini_train")
    } else if MINI_VAL.contains(&scene_name) {
        Some("mini_val")
    } else {
        None
    }
}
