//! Dataset readers and model files: the host crate's `astyx`, `pcd`, `results` and
//! `model_file`, as numpy arrays and dicts.

use std::path::{Path, PathBuf};

use kpbev::model_file::{new_random_model, preset_config, Dtype};
use kpbev_core::{GridKind, Preset, Size};
use pyo3::exceptions::{PyFileNotFoundError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::PyBytes;

use crate::convert::{points_array, structured, Column};
use crate::errors::core_err;

/// A reader's error: `FileNotFoundError` when `path` does not exist, else `ValueError`.
fn read_err(path: &Path, msg: String) -> PyErr {
    if path.exists() {
        PyValueError::new_err(msg)
    } else {
        PyFileNotFoundError::new_err(msg)
    }
}

/// random_model(preset, grid="astyx", seed=0, compact=False, f16=False) -> bytes
///
/// A model file with deterministic random weights, exactly what ``kpbev model new --preset
/// PRESET --grid GRID --seed SEED [--compact] [--f16]`` writes: for tests and demos.
/// ``preset`` is one of ``pointpillars``, ``kppillars``, ``kpbev``, ``kppillarsbev``, each
/// ``-ss`` or ``-ms``; ``grid`` is ``astyx`` or ``nuscenes``.
#[pyfunction]
#[pyo3(signature = (preset, grid="astyx", seed=0, compact=false, f16=false))]
pub fn random_model<'py>(
    py: Python<'py>,
    preset: &str,
    grid: &str,
    seed: u64,
    compact: bool,
    f16: bool,
) -> PyResult<Bound<'py, PyBytes>> {
    let p = Preset::from_name(preset).ok_or_else(|| {
        let names: Vec<&str> = Preset::ALL.iter().map(|p| p.name()).collect();
        PyValueError::new_err(format!("unknown preset {preset:?}; one of {}", names.join(", ")))
    })?;
    let grid = match grid {
        "astyx" => GridKind::Astyx,
        "nuscenes" => GridKind::Nuscenes,
        _ => return Err(PyValueError::new_err(format!("unknown grid {grid:?}; astyx or nuscenes"))),
    };
    let cfg = preset_config(p, grid, if compact { Size::Compact } else { Size::Paper });
    let dtype = if f16 { Dtype::F16 } else { Dtype::F32 };
    let bytes = py.detach(|| new_random_model(&cfg, seed, dtype)).map_err(core_err)?;
    Ok(PyBytes::new(py, &bytes))
}

/// read_astyx(root, frame) -> (points, objects)
///
/// Frame ``frame`` of Astyx HiRes2019 under ``root`` (the folder holding ``radar_6455/`` and
/// ``groundtruth_obj3d/``), as the CLI reads it: ``points``, float32 ``[N, 4]`` (x, y, v_r,
/// rcs = the sensor's Mag; z dropped) in the radar frame, ready for ``push_sweep``; and
/// ``objects``, a structured array of the labels with the fields ``class`` (str, e.g.
/// ``Car``), ``x, y, z`` (centre, m), ``length, width, height`` (m), ``yaw`` (rad) and the
/// orientation quaternion ``qw, qx, qy, qz``.
#[pyfunction]
pub fn read_astyx<'py>(py: Python<'py>, root: PathBuf, frame: u32) -> PyResult<(Bound<'py, PyAny>, Bound<'py, PyAny>)> {
    let points_path = root.join("radar_6455").join(format!("{frame:06}.txt"));
    let pts = kpbev::astyx::read_points(&root, frame).map_err(|e| read_err(&points_path, e.to_string()))?;
    let labels_path = root.join("groundtruth_obj3d").join(format!("{frame:06}.json"));
    let objs = kpbev::astyx::read_objects(&root, frame).map_err(|e| read_err(&labels_path, e.to_string()))?;
    let width = objs.iter().map(|o| o.class.chars().count()).max().unwrap_or(0).max(1);
    let f64s = |f: &dyn Fn(&kpbev::astyx::Object) -> f64| -> Column { Column::F64(objs.iter().map(f).collect()) };
    let cols = vec![
        ("class", format!("<U{width}"), Column::Str(objs.iter().map(|o| o.class.clone()).collect())),
        ("x", "<f8".into(), f64s(&|o| o.center[0])),
        ("y", "<f8".into(), f64s(&|o| o.center[1])),
        ("z", "<f8".into(), f64s(&|o| o.center[2])),
        ("length", "<f8".into(), f64s(&|o| o.size[0])),
        ("width", "<f8".into(), f64s(&|o| o.size[1])),
        ("height", "<f8".into(), f64s(&|o| o.size[2])),
        ("yaw", "<f8".into(), f64s(&|o| o.yaw)),
        ("qw", "<f8".into(), f64s(&|o| o.rotation[0])),
        ("qx", "<f8".into(), f64s(&|o| o.rotation[1])),
        ("qy", "<f8".into(), f64s(&|o| o.rotation[2])),
        ("qz", "<f8".into(), f64s(&|o| o.rotation[3])),
    ];
    let objects = structured(py, objs.len(), cols)?;
    Ok((points_array(py, &pts)?, objects))
}

/// astyx_ground_truth(root, frames) -> dict
///
/// The car labels of Astyx ``frames`` (an iterable of frame ids) as a nuScenes-results
/// style dict (``{"meta": ..., "results": {"000320": [box, ...], ...}}``), exactly the ground
/// truth of ``kpbev eval --astyx``: class ``Car`` as ``car``, only boxes whose centre lies in
/// the Astyx grid (``ASTYX_EXTENT``: 0..96 m × -48..48 m); every frame gets an entry. Score it
/// with ``evaluate(gt, pred, extent=ASTYX_EXTENT)`` (predictions outside the grid left out
/// too, no nuScenes range or empty-box filter), as the CLI.
#[pyfunction]
pub fn astyx_ground_truth<'py>(py: Python<'py>, root: PathBuf, frames: Vec<u32>) -> PyResult<Bound<'py, PyAny>> {
    let sub = py
        .detach(|| kpbev::results::astyx_ground_truth(&root, frames, kpbev::astyx::EXTENT))
        .map_err(|e| read_err(&root, e))?;
    py.import("json")?.call_method1("loads", (sub.to_json(),))
}

/// read_nuscenes_pcd(path, filters=True, raw=False) -> numpy array
///
/// A nuScenes ``RADAR_*`` point cloud (PCD v0.7, binary). By default the points as the
/// detector takes them: float32 ``[N, 4]`` (x, y, v_r, rcs) in the sensor frame, with
/// ``v_r = (x vx_comp + y vy_comp) / |(x, y)|``. ``filters`` applies the devkit's default
/// filters (invalid_state 0, dyn_prop 0..6, ambig_state 3), as ``kpbev detect --dataroot``
/// does. ``raw=True`` returns every field of the file instead, as a structured array
/// (``x y z dyn_prop id rcs vx vy vx_comp vy_comp is_quality_valid ambig_state x_rms y_rms
/// invalid_state pdh0 vx_rms vy_rms``).
#[pyfunction]
#[pyo3(signature = (path, filters=true, raw=false))]
pub fn read_nuscenes_pcd<'py>(py: Python<'py>, path: PathBuf, filters: bool, raw: bool) -> PyResult<Bound<'py, PyAny>> {
    let pts = kpbev::pcd::read(&path).map_err(|e| read_err(&path, e))?;
    let pts: Vec<_> = pts.into_iter().filter(|p| !filters || p.passes_default_filters()).collect();
    if !raw {
        let rp: Vec<_> = pts.iter().map(|p| p.radar_point()).collect();
        return points_array(py, &rp);
    }
    let f32s = |n: &'static str, f: fn(&kpbev::pcd::PcdPoint) -> f32| {
        (n, "<f4".to_string(), Column::F32(pts.iter().map(f).collect()))
    };
    let i8s = |n: &'static str, f: fn(&kpbev::pcd::PcdPoint) -> i8| {
        (n, "i1".to_string(), Column::I64(pts.iter().map(|p| i64::from(f(p))).collect()))
    };
    let cols = vec![
        f32s("x", |p| p.x),
        f32s("y", |p| p.y),
        f32s("z", |p| p.z),
        i8s("dyn_prop", |p| p.dyn_prop),
        ("id", "<i2".to_string(), Column::I64(pts.iter().map(|p| i64::from(p.id)).collect())),
        f32s("rcs", |p| p.rcs),
        f32s("vx", |p| p.vx),
        f32s("vy", |p| p.vy),
        f32s("vx_comp", |p| p.vx_comp),
        f32s("vy_comp", |p| p.vy_comp),
        i8s("is_quality_valid", |p| p.is_quality_valid),
        i8s("ambig_state", |p| p.ambig_state),
        i8s("x_rms", |p| p.x_rms),
        i8s("y_rms", |p| p.y_rms),
        i8s("invalid_state", |p| p.invalid_state),
        i8s("pdh0", |p| p.pdh0),
        i8s("vx_rms", |p| p.vx_rms),
        i8s("vy_rms", |p| p.vy_rms),
    ];
    structured(py, pts.len(), cols)
}
