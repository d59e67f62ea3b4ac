//! Detections as nuScenes results boxes, and the nuScenes detection metric (`kpbev::eval`).

use std::path::PathBuf;

use kpbev::eval::{EvalConfig, Submission, MAX_BOXES_PER_SAMPLE};
use kpbev_core::InputFault;
use pyo3::exceptions::{PyTypeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyString};

use crate::convert::{detections_arg, pose_arg};

/// results_boxes(sample_token, detections, class_names, ego_to_world=None) -> list[dict]
///
/// The detections of one frame (the array ``Detector.detect`` returns) as nuScenes results
/// boxes, exactly as ``kpbev detect --out`` writes them: moved to the world frame by
/// ``ego_to_world`` (a pose as ``Detector`` takes it; ``None`` = identity, as for Astyx),
/// ``size = [width, length, h]`` and centre z = h/2 with a per-class height, velocity
/// ``[0, 0]``. Put them under ``{"results": {sample_token: boxes}}`` for ``evaluate``.
#[pyfunction]
#[pyo3(signature = (sample_token, detections, class_names, ego_to_world=None))]
pub fn results_boxes<'py>(
    py: Python<'py>,
    sample_token: &str,
    detections: &Bound<'py, PyAny>,
    class_names: Vec<String>,
    ego_to_world: Option<&Bound<'py, PyAny>>,
) -> PyResult<Bound<'py, PyAny>> {
    let pose = pose_arg(ego_to_world, InputFault::EgoPose, "ego_to_world")?;
    let dets = detections_arg(detections)?;
    let mut boxes = Vec::with_capacity(dets.len());
    for d in &dets {
        let class = class_names.get(d.class_id as usize).ok_or_else(|| {
            PyValueError::new_err(format!(
                "class id {} is not one of the {} class names",
                d.class_id,
                class_names.len()
            ))
        })?;
        boxes.push(kpbev::results::to_box(sample_token, d, class, &pose));
    }
    let text = serde_json::to_string(&boxes).map_err(|e| PyValueError::new_err(e.to_string()))?;
    py.import("json")?.call_method1("loads", (text,))
}

/// A submission argument: a dict (nuScenes results layout), its JSON text, or a path to a
/// JSON file (`os.PathLike`).
fn submission_arg(obj: &Bound<'_, PyAny>, what: &str) -> PyResult<Submission> {
    let py = obj.py();
    let text: String = if obj.cast::<PyString>().is_ok() {
        obj.extract()?
    } else if obj.cast::<PyDict>().is_ok() {
        py.import("json")?.call_method1("dumps", (obj,))?.extract()?
    } else if let Ok(p) = obj.extract::<PathBuf>() {
        std::fs::read_to_string(&p).map_err(|e| PyValueError::new_err(format!("{what}: {}: {e}", p.display())))?
    } else {
        return Err(PyTypeError::new_err(format!("{what}: expected a dict, a JSON string or a path")));
    };
    Submission::from_json(&text).map_err(|e| PyValueError::new_err(format!("{what}: {e}")))
}

/// evaluate(gt, pred, no_filter=False, extent=None) -> dict
///
/// The nuScenes detection metric (detection_cvpr_2019), exactly the devkit's and ``kpbev
/// eval``'s: ``gt`` and ``pred`` are nuScenes-results style submissions (``{"meta": ...,
/// "results": {sample_token: [box, ...]}}``), each a dict, its JSON text (a ``str``) or a
/// path (``pathlib.Path`` or another ``os.PathLike``; a ``str`` is read as JSON). Both are
/// checked as the devkit's loaders do (class and attribute names, NaNs, at most 500
/// predictions per sample; ``ValueError`` on a problem). The class-range filter reads each
/// box's ``ego_translation`` (``results_boxes`` writes it; a box without one counts as at the
/// ego). ``no_filter`` turns off the class range and empty-box filters. ``extent`` =
/// ``(x_min, x_max, y_min, y_max)`` replaces them with the class range of a grid: boxes,
/// ground truth and predictions, centred outside it are left out (for Astyx pass
/// ``ASTYX_EXTENT``, as ``kpbev eval --astyx`` does). Returns the report ``kpbev eval``
/// writes as REPORT.json: per class ``ap`` per distance threshold, ``map``, counts and PR
/// curves; ``mean_ap``; ``radar_only``; ``samples``.
#[pyfunction]
#[pyo3(signature = (gt, pred, no_filter=false, extent=None))]
pub fn evaluate<'py>(
    py: Python<'py>,
    gt: &Bound<'py, PyAny>,
    pred: &Bound<'py, PyAny>,
    no_filter: bool,
    extent: Option<[f32; 4]>,
) -> PyResult<Bound<'py, PyAny>> {
    let gt = submission_arg(gt, "gt")?;
    let pred = submission_arg(pred, "pred")?;
    gt.validate(None).map_err(|e| PyValueError::new_err(format!("gt: {e}")))?;
    pred.validate(Some(MAX_BOXES_PER_SAMPLE)).map_err(|e| PyValueError::new_err(format!("pred: {e}")))?;
    let cfg = extent.map_or_else(|| EvalConfig::detection_cvpr_2019(no_filter), EvalConfig::within);
    let text = py.detach(|| kpbev::eval::evaluate_with(&gt, &pred, &cfg).to_json_pretty());
    py.import("json")?.call_method1("loads", (text,))
}
