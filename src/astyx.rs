//! Astyx HiRes2019 (`radar_6455/*.txt`, `groundtruth_obj3d/*.json`): one front radar, one
//! sweep per frame, boxes in the radar frame (identity calibration for radar_6455).

use std::fmt;
use std::path::{Path, PathBuf};

use kpbev_core::{Capacities, RadarPoint};

/// Capacities for Astyx frames: one radar, one sweep a frame (a frame has up to ~10,000
/// points), 500 boxes. What every host tool that runs Astyx frames uses.
pub const CAPACITIES: Capacities =
    Capacities { max_sensors: 1, sweeps_per_sensor: 1, max_points_per_sweep: 16_384, max_detections: 500 };

/// The Astyx grid extent `[x_min, x_max, y_min, y_max]` in metres (SPEC 2; the preset's grid).
pub const EXTENT: [f32; 4] = [0.0, 96.0, -48.0, 48.0];

/// Half the horizontal field of view of the radar_6455 sensor (degrees), drawn in the
/// pictures. The dataset states none; measured on its 400 frames: 98 % of the points lie
/// within ±60° of +x (6.6 % beyond ±55°, 0.4 % beyond ±65°).
pub const HALF_FOV_DEG: f32 = 60.0;

/// A reader error: the file and what is wrong.
#[derive(Debug)]
pub struct ReadError {
    pub path: PathBuf,
    pub reason: String,
}

impl fmt::Display for ReadError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}: {}", self.path.display(), self.reason)
    }
}

impl std::error::Error for ReadError {}

fn err(path: &Path, reason: impl Into<String>) -> ReadError {
    ReadError { path: path.to_path_buf(), reason: reason.into() }
}

/// One labelled object (the radar frame; z and height kept for writing 3D boxes).
#[derive(Clone, Debug, PartialEq)]
pub struct Object {
    pub class: String,
    pub center: [f64; 3],
    /// `[length, width, height]`, length along the heading.
    pub size: [f64; 3],
    /// Heading about z (rad), from the orientation quaternion.
    pub yaw: f64,
    pub rotation: [f64; 4],
}

/// The radar points of frame `id` (z dropped; Mag used as the RCS feature).
pub fn read_points(root: &Path, id: u32) -> Result<Vec<RadarPoint>, ReadError> {
    let path = root.join("radar_6455").join(format!("{id:06}.txt"));
    let text = std::fs::read_to_string(&path).map_err(|e| err(&path, e.to_string()))?;
    parse_points(&text).map_err(|r| err(&path, r))
}

/// Parses the text of a radar file: a header line `X Y Z V_r Mag`, then one point a line.
pub fn parse_points(text: &str) -> Result<Vec<RadarPoint>, String> {
    let mut lines = text.lines().skip_while(|l| l.trim().is_empty());
    let header = lines.next().ok_or("empty file")?;
    let cols: Vec<&str> = header.split_whitespace().collect();
    if cols != ["X", "Y", "Z", "V_r", "Mag"] {
        return Err(format!("unexpected header {header:?}"));
    }
    let mut pts = Vec::new();
    for (n, line) in lines.enumerate() {
        if line.trim().is_empty() {
            continue;
        }
        let v: Vec<f32> = line
            .split_whitespace()
            .map(|t| t.parse::<f32>().map_err(|_| format!("line {}: bad number {t:?}", n + 2)))
            .collect::<Result<_, _>>()?;
        if v.len() != 5 {
            return Err(format!("line {}: {} values, expected 5", n + 2, v.len()));
        }
        pts.push(RadarPoint { x: v[0], y: v[1], v_r: v[3], rcs: v[4] });
    }
    Ok(pts)
}

/// The frame ids present in `root/radar_6455` (files named `NNNNNN.txt`), ascending.
/// Fails when the folder cannot be read; other file names are ignored.
pub fn frame_ids(root: &Path) -> Result<Vec<u32>, ReadError> {
    let dir = root.join("radar_6455");
    let entries = std::fs::read_dir(&dir).map_err(|e| err(&dir, e.to_string()))?;
    let mut ids = Vec::new();
    for e in entries {
        let name = e.map_err(|e| err(&dir, e.to_string()))?.file_name();
        let Some(stem) = name.to_str().and_then(|n| n.strip_suffix(".txt")) else { continue };
        if stem.len() == 6 && stem.bytes().all(|b| b.is_ascii_digit()) {
            if let Ok(id) = stem.parse() {
                ids.push(id);
            }
        }
    }
    ids.sort_unstable();
    Ok(ids)
}

/// The labelled objects of frame `id`.
pub fn read_objects(root: &Path, id: u32) -> Result<Vec<Object>, ReadError> {
    let path = root.join("groundtruth_obj3d").join(format!("{id:06}.json"));
    let text = std::fs::read_to_string(&path).map_err(|e| err(&path, e.to_string()))?;
    parse_objects(&text).map_err(|r| err(&path, r))
}

/// Parses the text of a ground-truth JSON file (`objects[]` with `classname`, `center3d`,
/// `dimension3d` = [length, width, height], `orientation_quat` = [w, x, y, z]).
pub fn parse_objects(text: &str) -> Result<Vec<Object>, String> {
    let v: serde_json::Value = serde_json::from_str(text).map_err(|e| e.to_string())?;
    let objs = v.get("objects").and_then(|o| o.as_array()).ok_or("no objects[]")?;
    let nums = |o: &serde_json::Value, k: &str, n: usize| -> Result<Vec<f64>, String> {
        let a = o.get(k).and_then(|a| a.as_array()).ok_or_else(|| format!("object without {k}"))?;
        let f: Vec<f64> = a.iter().filter_map(|x| x.as_f64()).collect();
        if f.len() != n || a.len() != n {
            return Err(format!("{k} is not {n} numbers"));
        }
        Ok(f)
    };
    let mut out = Vec::new();
    for o in objs {
        let class = o.get("classname").and_then(|c| c.as_str()).unwrap_or("").to_string();
        let q = nums(o, "orientation_quat", 4)?;
        let c = nums(o, "center3d", 3)?;
        let d = nums(o, "dimension3d", 3)?;
        let rotation = [q[0], q[1], q[2], q[3]];
        let [w, x, y, z] = rotation;
        let yaw = (2.0 * (w * z + x * y)).atan2(1.0 - 2.0 * (y * y + z * z));
        out.push(Object { class, center: [c[0], c[1], c[2]], size: [d[0], d[1], d[2]], yaw, rotation });
    }
    Ok(out)
}

/// The dataset root under `shared/`, if present: `$KPBEV_DATASETS/astyx-hires2019` when that
/// variable is set (and only then), else `../shared/datasets/astyx-hires2019` from the current
/// directory or the crate.
pub fn default_root() -> Option<PathBuf> {
    let mut cands = Vec::new();
    if let Ok(d) = std::env::var("KPBEV_DATASETS") {
        let p = PathBuf::from(d).join("astyx-hires2019");
        return p.join("radar_6455").is_dir().then_some(p);
    }
    cands.push(PathBuf::from("../shared/datasets/astyx-hires2019"));
    cands.push(PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../shared/datasets/astyx-hires2019"));
    cands.into_iter().find(|p| p.join("radar_6455").is_dir())
}

#[cfg(test)]
mod tests {
    use super::*;
    use kpbev_core::{Config, GridKind, Preset, Size};

    #[test]
    fn extent_is_the_presets_grid() {
        let g = Config::preset(Preset::KpbevMs, GridKind::Astyx, Size::Paper).grid;
        assert_eq!(EXTENT, [g.x_min, g.x_max, g.y_min, g.y_max]);
    }

    #[test]
    fn frame_ids_lists_six_digit_txt_files_in_order() {
        let root = std::env::temp_dir().join(format!("kpbev-astyx-ids-{}", std::process::id()));
        let dir = root.join("radar_6455");
        std::fs::create_dir_all(&dir).unwrap();
        for n in ["000007.txt", "000002.txt", "notes.txt", "12.txt", "000003.json"] {
            std::fs::write(dir.join(n), "").unwrap();
        }
        assert_eq!(frame_ids(&root).unwrap(), [2, 7]);
        std::fs::remove_dir_all(&root).unwrap();
        assert!(frame_ids(&root).unwrap_err().to_string().contains("radar_6455"));
    }
}
