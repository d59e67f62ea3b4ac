//! Python values to the core's types and back: poses, points, detections.

use kpbev_core::{Detection, Error as CoreError, InputFault, Pose, RadarPoint};
use numpy::prelude::*;
use numpy::PyArray2;
use pyo3::exceptions::{PyTypeError, PyValueError};
use pyo3::prelude::*;
use pyo3::sync::PyOnceLock;
use pyo3::types::{PyByteArray, PyDict, PyList, PyTuple};

use crate::errors::core_err;

/// The fields of `kpbev.DETECTION_DTYPE`, the layout of the core's `Detection` (and of the C
/// API's `kpbev_detection`): 28 bytes, little-endian.
const DETECTION_FIELDS: [(&str, &str); 7] = [
    ("x", "<f4"),
    ("y", "<f4"),
    ("yaw", "<f4"),
    ("length", "<f4"),
    ("width", "<f4"),
    ("score", "<f4"),
    ("class", "<u4"),
];

static DETECTION_DTYPE: PyOnceLock<Py<PyAny>> = PyOnceLock::new();

/// `numpy.dtype` of the detections `Detector.detect` returns.
pub fn detection_dtype(py: Python<'_>) -> PyResult<Bound<'_, PyAny>> {
    let d = DETECTION_DTYPE.get_or_try_init(py, || -> PyResult<Py<PyAny>> {
        let fields: Vec<(&str, &str)> = DETECTION_FIELDS.to_vec();
        Ok(numpy_mod(py)?.getattr("dtype")?.call1((fields,))?.unbind())
    })?;
    Ok(d.bind(py).clone())
}

/// The `numpy` module.
pub fn numpy_mod(py: Python<'_>) -> PyResult<Bound<'_, PyModule>> {
    py.import("numpy")
}

/// The detections as a structured array of `DETECTION_DTYPE` (a copy that owns its memory).
pub fn detections_array<'py>(py: Python<'py>, boxes: &[Detection]) -> PyResult<Bound<'py, PyAny>> {
    let mut buf = Vec::with_capacity(boxes.len() * 28);
    for d in boxes {
        for v in [d.x, d.y, d.yaw, d.length, d.width, d.score] {
            buf.extend_from_slice(&v.to_le_bytes());
        }
        buf.extend_from_slice(&d.class_id.to_le_bytes());
    }
    let np = numpy_mod(py)?;
    // A bytearray is writable, so the array is too; it keeps the bytearray alive.
    np.call_method1("frombuffer", (PyByteArray::new(py, &buf), detection_dtype(py)?))
}

/// Reads a structured array (or any sequence of 7-tuples) of `DETECTION_DTYPE` back.
pub fn detections_arg(obj: &Bound<'_, PyAny>) -> PyResult<Vec<Detection>> {
    let py = obj.py();
    let arr = numpy_mod(py)?.call_method1("asarray", (obj, detection_dtype(py)?))?;
    let rows: Vec<(f32, f32, f32, f32, f32, f32, u32)> = arr.call_method0("tolist")?.extract()?;
    Ok(rows
        .into_iter()
        .map(|(x, y, yaw, length, width, score, class_id)| Detection { x, y, yaw, length, width, score, class_id })
        .collect())
}

/// `[N, 4]` float32 points (x, y, v_r, rcs) to the core's points. Anything `numpy.asarray`
/// takes is accepted and converted to float32 (rounded, if it was float64); an empty array of
/// any shape is an empty sweep.
pub fn points_arg(obj: &Bound<'_, PyAny>) -> PyResult<Vec<RadarPoint>> {
    let py = obj.py();
    let np = numpy_mod(py)?;
    let arr = np.call_method1("ascontiguousarray", (obj, np.getattr("float32")?))?;
    let shape: Vec<usize> = arr.getattr("shape")?.extract()?;
    if shape.iter().product::<usize>() == 0 {
        return Ok(Vec::new());
    }
    if shape.len() != 2 || shape[1] != 4 {
        return Err(PyValueError::new_err(format!(
            "points must be an array of shape [N, 4] (x, y, v_r, rcs), got shape {shape:?}"
        )));
    }
    let arr = arr.cast::<PyArray2<f32>>().map_err(|e| PyTypeError::new_err(e.to_string()))?;
    let ro = arr.readonly();
    let flat = ro.as_slice().map_err(|e| PyValueError::new_err(e.to_string()))?;
    Ok(flat.chunks_exact(4).map(|c| RadarPoint { x: c[0], y: c[1], v_r: c[2], rcs: c[3] }).collect())
}

/// Points as an `[N, 4]` float32 array.
pub fn points_array<'py>(py: Python<'py>, pts: &[RadarPoint]) -> PyResult<Bound<'py, PyAny>> {
    let flat: Vec<f32> = pts.iter().flat_map(|p| [p.x, p.y, p.v_r, p.rcs]).collect();
    Ok(numpy::PyArray1::from_vec(py, flat).reshape([pts.len(), 4])?.into_any())
}

/// One column of a structured array.
pub enum Column {
    F32(Vec<f32>),
    F64(Vec<f64>),
    I64(Vec<i64>),
    Str(Vec<String>),
}

/// A structured array of `n` rows with the given columns (name, numpy dtype, values).
pub fn structured<'py>(py: Python<'py>, n: usize, cols: Vec<(&str, String, Column)>) -> PyResult<Bound<'py, PyAny>> {
    let np = numpy_mod(py)?;
    let fields: Vec<(&str, &str)> = cols.iter().map(|(name, t, _)| (*name, t.as_str())).collect();
    let dtype = np.getattr("dtype")?.call1((fields,))?;
    let arr = np.call_method1("zeros", (n, dtype))?;
    for (name, _, col) in cols {
        match col {
            Column::F32(v) => arr.set_item(name, numpy::PyArray1::from_vec(py, v))?,
            Column::F64(v) => arr.set_item(name, numpy::PyArray1::from_vec(py, v))?,
            Column::I64(v) => arr.set_item(name, numpy::PyArray1::from_vec(py, v))?,
            Column::Str(v) => arr.set_item(name, PyList::new(py, v)?)?,
        }
    }
    Ok(arr)
}

/// `n` float64 values from anything `numpy.asarray` takes, with `what` in the error.
fn floats<const N: usize>(obj: &Bound<'_, PyAny>, what: &str) -> PyResult<[f64; N]> {
    let np = numpy_mod(obj.py())?;
    let arr = np
        .call_method1("asarray", (obj, np.getattr("float64")?))
        .map_err(|e| PyValueError::new_err(format!("{what}: expected {N} numbers ({e})")))?;
    let v: Vec<f64> = arr.call_method0("ravel")?.call_method0("tolist")?.extract()?;
    v.try_into().map_err(|v: Vec<f64>| PyValueError::new_err(format!("{what}: expected {N} numbers, got {}", v.len())))
}

/// A pose argument (`which` names it in errors): `None` (identity), a `(translation,
/// rotation)` pair or a mapping with the keys `translation` and `rotation` (3 floats, m, and
/// the unit quaternion `[w, x, y, z]`; passed to the core unchanged, as the C API's
/// `kpbev_pose`), or a 4×4 (or 3×4) homogeneous matrix `[R | t]`, child → parent, converted
/// to a quaternion. A matrix whose `R` is not a rotation (|RᵀR − I| > 2e-3, det ≤ 0, or a last
/// row other than `[0, 0, 0, 1]`) is the core's `InvalidInput` error for that pose.
pub fn pose_arg(obj: Option<&Bound<'_, PyAny>>, fault: InputFault, which: &str) -> PyResult<Pose> {
    let Some(obj) = obj.filter(|o| !o.is_none()) else { return Ok(Pose::IDENTITY) };
    if let Ok(d) = obj.cast::<PyDict>() {
        let get = |k: &str| -> PyResult<Bound<'_, PyAny>> {
            d.get_item(k)?.ok_or_else(|| PyValueError::new_err(format!("{which}: a pose mapping needs the key {k:?}")))
        };
        let translation = floats::<3>(&get("translation")?, &format!("{which} translation"))?;
        let rotation = floats::<4>(&get("rotation")?, &format!("{which} rotation"))?;
        return Ok(Pose { translation, rotation });
    }
    let pair = obj.cast::<PyTuple>().map(|t| t.len() == 2).unwrap_or(false)
        || obj.cast::<PyList>().map(|l| l.len() == 2).unwrap_or(false);
    if pair {
        let translation = floats::<3>(&obj.get_item(0)?, &format!("{which} translation"))?;
        let rotation = floats::<4>(&obj.get_item(1)?, &format!("{which} rotation"))?;
        return Ok(Pose { translation, rotation });
    }
    let np = numpy_mod(obj.py())?;
    let arr = np.call_method1("asarray", (obj, np.getattr("float64")?)).map_err(|_| {
        PyTypeError::new_err(format!(
            "{which}: expected None, (translation, rotation), a mapping or a 4x4 matrix, got {}",
            obj.get_type().name().map(|n| n.to_string()).unwrap_or_default()
        ))
    })?;
    let shape: Vec<usize> = arr.getattr("shape")?.extract()?;
    if shape != [4, 4] && shape != [3, 4] {
        return Err(PyValueError::new_err(format!("{which}: a pose matrix must be 4x4 or 3x4, got shape {shape:?}")));
    }
    let rows: Vec<Vec<f64>> = arr.call_method0("tolist")?.extract()?;
    matrix_pose(&rows, fault)
}

/// A rigid `[R | t]` (rows; a fourth row must be `[0, 0, 0, 1]`) as translation + quaternion
/// (Shepperd's method).
pub fn matrix_pose(rows: &[Vec<f64>], fault: InputFault) -> PyResult<Pose> {
    let bad = || core_err(CoreError::InvalidInput { fault });
    if rows.iter().flatten().any(|v| !v.is_finite()) {
        return Err(bad());
    }
    if let Some(last) = rows.get(3) {
        let want = [0.0, 0.0, 0.0, 1.0];
        if last.iter().zip(want).any(|(a, b)| (a - b).abs() > 1e-6) {
            return Err(bad());
        }
    }
    let r = |i: usize, j: usize| rows[i][j];
    for i in 0..3 {
        for j in 0..3 {
            let dot: f64 = (0..3).map(|k| r(k, i) * r(k, j)).sum();
            if (dot - if i == j { 1.0 } else { 0.0 }).abs() > 2e-3 {
                return Err(bad());
            }
        }
    }
    let det = r(0, 0) * (r(1, 1) * r(2, 2) - r(1, 2) * r(2, 1)) - r(0, 1) * (r(1, 0) * r(2, 2) - r(1, 2) * r(2, 0))
        + r(0, 2) * (r(1, 0) * r(2, 1) - r(1, 1) * r(2, 0));
    if det <= 0.0 {
        return Err(bad());
    }
    let tr = r(0, 0) + r(1, 1) + r(2, 2);
    let q = if tr > 0.0 {
        let s = (tr + 1.0).sqrt() * 2.0;
        [s / 4.0, (r(2, 1) - r(1, 2)) / s, (r(0, 2) - r(2, 0)) / s, (r(1, 0) - r(0, 1)) / s]
    } else if r(0, 0) > r(1, 1) && r(0, 0) > r(2, 2) {
        let s = (1.0 + r(0, 0) - r(1, 1) - r(2, 2)).sqrt() * 2.0;
        [(r(2, 1) - r(1, 2)) / s, s / 4.0, (r(0, 1) + r(1, 0)) / s, (r(0, 2) + r(2, 0)) / s]
    } else if r(1, 1) > r(2, 2) {
        let s = (1.0 + r(1, 1) - r(0, 0) - r(2, 2)).sqrt() * 2.0;
        [(r(0, 2) - r(2, 0)) / s, (r(0, 1) + r(1, 0)) / s, s / 4.0, (r(1, 2) + r(2, 1)) / s]
    } else {
        let s = (1.0 + r(2, 2) - r(0, 0) - r(1, 1)).sqrt() * 2.0;
        [(r(1, 0) - r(0, 1)) / s, (r(0, 2) + r(2, 0)) / s, (r(1, 2) + r(2, 1)) / s, s / 4.0]
    };
    let n = q.iter().map(|v| v * v).sum::<f64>().sqrt();
    Ok(Pose { translation: [r(0, 3), r(1, 3), r(2, 3)], rotation: q.map(|v| v / n) })
}
