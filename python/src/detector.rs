//! `kpbev.Detector`: the core's `Detector` with its own heap arena.

use std::collections::VecDeque;
use std::sync::{Mutex, MutexGuard, OnceLock};
use std::time::Instant;

use kpbev_core::{Capacities, Clock, Detection, Detector, Error as CoreError, InputFault, Precision};
use ouroboros::self_referencing;
use pyo3::prelude::*;
use pyo3::pybacked::PyBackedBytes;
use pyo3::types::PyDict;

use crate::convert::{detections_array, points_arg, pose_arg};
use crate::errors::core_err;

/// The monotonic clock the detectors read for their stage times (std's `Instant`, from the
/// first reading on). Timing never changes what is computed.
struct StdClock;

static ORIGIN: OnceLock<Instant> = OnceLock::new();
static CLOCK: StdClock = StdClock;

impl Clock for StdClock {
    fn now_ns(&self) -> u64 {
        u64::try_from(ORIGIN.get_or_init(Instant::now).elapsed().as_nanos()).unwrap_or(u64::MAX)
    }
}

/// The arena and the detector that borrows it, in one struct: `ouroboros` boxes the arena
/// (so it never moves) and drops the detector before it. No `unsafe` here; the C API keeps
/// the same pair together by hand inside the caller's memory (ffi/src/handle.rs).
#[self_referencing]
pub struct Owned {
    arena: Vec<u8>,
    #[borrows(mut arena)]
    #[not_covariant]
    det: Detector<'this>,
}

/// What the Python object holds: the detector, its output buffer and bookkeeping.
struct Inner {
    owned: Owned,
    out: Vec<Detection>,
    /// Points of each stored sweep, per sensor (the core keeps the newest
    /// `sweeps_per_sensor`): for `stats()`.
    held: Vec<VecDeque<usize>>,
}

/// A radar object detector: the kpbev core with its own arena.
///
/// ``Detector(model_bytes, max_sensors=1, sweeps_per_sensor=1, max_points_per_sweep=16384,
/// max_detections=500)`` validates the model file (``bytes`` or ``bytearray``), allocates
/// exactly ``arena_bytes(...)`` bytes, folds BatchNorm and packs the weights; the model bytes
/// are not kept. The defaults are the capacities the CLI uses for Astyx frames (one radar,
/// one sweep a frame).
///
/// Poses (``sensor_to_ego``, ``ego_to_world``) map child to parent coordinates,
/// ``p_parent = R p_child + t`` (docs/conventions.md). Each may be ``None`` (identity), a
/// ``(translation, rotation)`` pair or a mapping with those keys (3 floats in m, and the
/// unit quaternion ``[w, x, y, z]``, e.g. a nuScenes ``ego_pose`` record; passed to the
/// core unchanged, exactly as the C API's ``kpbev_pose``), or a 4x4 (or 3x4) matrix
/// ``[R | t]`` (converted to a quaternion).
///
/// Points are a float32 array ``[N, 4]`` with the columns ``x, y`` (m, sensor frame),
/// ``v_r`` (ego-motion compensated radial velocity, m/s, positive = receding) and ``rcs``;
/// other dtypes are converted to float32.
///
/// Errors are ``kpbev.Error`` subclasses named after the core's errors, with its messages;
/// a rejected call leaves the detector as it was. ``detect`` releases the GIL; a detector
/// may be used from any thread (calls on one detector take turns).
#[pyclass(name = "Detector", module = "kpbev", frozen)]
pub struct PyDetector {
    inner: Mutex<Inner>,
    caps: Capacities,
    arena_bytes: usize,
    class_names: Vec<String>,
    precision: Precision,
    config_json: String,
}

impl PyDetector {
    fn lock(&self) -> MutexGuard<'_, Inner> {
        // The core does not panic; if something did, the detector is still consistent
        // (every core call either completes or changes nothing).
        self.inner.lock().unwrap_or_else(|e| e.into_inner())
    }
}

fn capacities(max_sensors: u32, sweeps_per_sensor: u32, max_points_per_sweep: u32, max_detections: u32) -> Capacities {
    Capacities { max_sensors, sweeps_per_sensor, max_points_per_sweep, max_detections }
}

#[pymethods]
impl PyDetector {
    #[new]
    #[pyo3(signature = (model_bytes, max_sensors=1, sweeps_per_sensor=1, max_points_per_sweep=16384, max_detections=500))]
    fn new(
        py: Python<'_>,
        model_bytes: PyBackedBytes,
        max_sensors: u32,
        sweeps_per_sensor: u32,
        max_points_per_sweep: u32,
        max_detections: u32,
    ) -> PyResult<Self> {
        let caps = capacities(max_sensors, sweeps_per_sensor, max_points_per_sweep, max_detections);
        let model: &[u8] = &model_bytes;
        let need = py.detach(|| kpbev_core::arena_bytes(model, &caps)).map_err(core_err)?;
        // Too much for the machine is Python's MemoryError, not an abort of the interpreter.
        let arena = kpbev::arena::zeroed(need).map_err(pyo3::exceptions::PyMemoryError::new_err)?;
        let built = py.detach(|| -> Result<_, CoreError> {
            let owned = OwnedTryBuilder {
                arena,
                det_builder: |arena: &mut Vec<u8>| -> Result<Detector<'_>, CoreError> {
                    let mut d = Detector::new(model, &caps, arena.as_mut_slice())?;
                    d.set_clock(&CLOCK);
                    Ok(d)
                },
            }
            .try_build()?;
            Ok(owned)
        });
        let owned = built.map_err(core_err)?;
        let (class_names, precision, config_json) = owned.with_det(|d| {
            let cfg = d.config();
            let names = (0..cfg.num_classes).map(|i| cfg.class_name(i).unwrap_or("").to_string()).collect();
            (names, d.precision(), kpbev::model_file::config_json(cfg))
        });
        Ok(PyDetector {
            inner: Mutex::new(Inner {
                owned,
                out: vec![Detection::default(); caps.max_detections as usize],
                held: vec![VecDeque::new(); caps.max_sensors as usize],
            }),
            caps,
            arena_bytes: need,
            class_names,
            precision,
            config_json,
        })
    }

    /// push_sweep(sensor, t_us, sensor_to_ego, ego_to_world, points)
    ///
    /// Stores one sweep of sensor ``sensor`` (``0 .. max_sensors``) taken at ``t_us``
    /// (microseconds): ``points`` ``[N, 4]`` in the sensor frame, the sensor's mounting
    /// ``sensor_to_ego`` and the ego pose ``ego_to_world`` at that sweep. Each sensor keeps
    /// its newest ``sweeps_per_sensor`` sweeps. Raises ``UnknownSensorError``,
    /// ``CapacityExceededError`` (more than ``max_points_per_sweep`` points),
    /// ``InvalidInputError`` (a bad pose) or ``OutOfOrderError`` (older than this sensor's
    /// newest sweep); a rejected sweep changes nothing. Non-finite points are accepted and
    /// dropped (counted in ``stats()``) by ``detect``.
    #[pyo3(signature = (sensor, t_us, sensor_to_ego, ego_to_world, points))]
    fn push_sweep(
        &self,
        py: Python<'_>,
        sensor: u32,
        t_us: u64,
        sensor_to_ego: Option<&Bound<'_, PyAny>>,
        ego_to_world: Option<&Bound<'_, PyAny>>,
        points: &Bound<'_, PyAny>,
    ) -> PyResult<()> {
        let s2e = pose_arg(sensor_to_ego, InputFault::SensorPose, "sensor_to_ego")?;
        let e2w = pose_arg(ego_to_world, InputFault::EgoPose, "ego_to_world")?;
        let pts = points_arg(points)?;
        // The lock is waited for without the GIL (a `detect` on another thread may hold it).
        py.detach(|| {
            let mut g = self.lock();
            g.owned.with_det_mut(|d| d.push_sweep(sensor, t_us, &s2e, &e2w, &pts))?;
            let keep = self.caps.sweeps_per_sensor as usize;
            if let Some(ring) = g.held.get_mut(sensor as usize) {
                ring.push_back(pts.len());
                while ring.len() > keep {
                    ring.pop_front();
                }
            }
            Ok(())
        })
        .map_err(core_err)
    }

    /// detect(t_us, ego_to_world) -> numpy structured array of DETECTION_DTYPE
    ///
    /// Runs the network on the frame at ``t_us`` seen from ``ego_to_world``: the boxes in that
    /// ego frame, best first, at most ``max_detections``, with the fields ``x, y`` (m), ``yaw``
    /// (rad, counter-clockwise from +x, in (-pi, pi]), ``length, width`` (m), ``score`` and
    /// ``class`` (an index into ``class_names``). The GIL is released meanwhile. The sweeps
    /// stay stored; a sweep older than the model's ``max_age`` drops out of the window.
    #[pyo3(signature = (t_us, ego_to_world=None))]
    fn detect<'py>(
        &self,
        py: Python<'py>,
        t_us: u64,
        ego_to_world: Option<&Bound<'py, PyAny>>,
    ) -> PyResult<Bound<'py, PyAny>> {
        let pose = pose_arg(ego_to_world, InputFault::EgoPose, "ego_to_world")?;
        let found = py.detach(|| -> Result<Vec<Detection>, CoreError> {
            // Locked and unlocked without the GIL, so a thread waiting here never blocks the
            // thread that holds the lock from taking the GIL back.
            let mut g = self.lock();
            let Inner { owned, out, .. } = &mut *g;
            let n = owned.with_det_mut(|d| d.detect(t_us, &pose, out))?;
            Ok(out[..n].to_vec())
        });
        detections_array(py, &found.map_err(core_err)?)
    }

    /// reset()
    ///
    /// Forgets every stored sweep (the weights and capacities stay); the next ``detect`` sees
    /// an empty frame, and ``stats()`` reads 0.
    fn reset(&self, py: Python<'_>) -> PyResult<()> {
        py.detach(|| {
            let mut g = self.lock();
            g.owned.with_det_mut(|d| d.reset())?;
            g.held.iter_mut().for_each(VecDeque::clear);
            Ok(())
        })
        .map_err(core_err)
    }

    /// stats() -> dict
    ///
    /// What the last ``detect`` did, as the core counts it (the C API's ``kpbev_frame_stats``
    /// and ``kpbev_stage_times``): ``sweeps_used``, ``sweeps_outside_window``, ``points_in``,
    /// ``points_used``, ``points_dropped_nonfinite``, ``points_dropped_outside_grid``,
    /// ``anchors`` (per scale), ``neighbor_lists_truncated``, ``boxes_above_threshold``,
    /// ``boxes_before_nms``, ``detections`` (boxes returned) and ``times_ns`` (per stage:
    /// ``aggregation``, ``preprocessing``, ``rendering`` per scale, ``backbone`` with the FPN,
    /// ``heads``, ``nms``, ``total``); plus the detector's ``arena_bytes`` and what it holds
    /// now: ``sweeps_held`` and ``points_held`` (all sensors).
    fn stats<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let (s, t, sweeps_held, points_held) = py.detach(|| {
            let g = self.lock();
            let (s, t) = g.owned.with_det(|d| (*d.stats(), *d.stage_times()));
            (s, t, g.held.iter().map(VecDeque::len).sum::<usize>(), g.held.iter().flatten().sum::<usize>())
        });
        let d = PyDict::new(py);
        d.set_item("arena_bytes", self.arena_bytes)?;
        d.set_item("sweeps_held", sweeps_held)?;
        d.set_item("points_held", points_held)?;
        d.set_item("sweeps_used", s.sweeps_used)?;
        d.set_item("sweeps_outside_window", s.sweeps_outside_window)?;
        d.set_item("points_in", s.points_in)?;
        d.set_item("points_used", s.points_used)?;
        d.set_item("points_dropped_nonfinite", s.points_dropped_nonfinite)?;
        d.set_item("points_dropped_outside_grid", s.points_dropped_outside_grid)?;
        d.set_item("anchors", s.anchors.to_vec())?;
        d.set_item("neighbor_lists_truncated", s.neighbor_lists_truncated)?;
        d.set_item("boxes_above_threshold", s.boxes_above_threshold)?;
        d.set_item("boxes_before_nms", s.boxes_before_nms)?;
        d.set_item("detections", s.boxes_after_nms)?;
        let times = PyDict::new(py);
        times.set_item("aggregation", t.aggregation_ns)?;
        times.set_item("preprocessing", t.preprocessing_ns)?;
        times.set_item("rendering", t.rendering_ns.to_vec())?;
        times.set_item("backbone", t.backbone_ns)?;
        times.set_item("heads", t.heads_ns)?;
        times.set_item("nms", t.nms_ns)?;
        times.set_item("total", t.total_ns)?;
        d.set_item("times_ns", times)?;
        Ok(d)
    }

    /// The names of the model's classes; ``class`` of a detection indexes this list.
    #[getter]
    fn class_names(&self) -> Vec<String> {
        self.class_names.clone()
    }

    /// The capacities fixed at init, as a dict.
    #[getter]
    fn capacities<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let d = PyDict::new(py);
        d.set_item("max_sensors", self.caps.max_sensors)?;
        d.set_item("sweeps_per_sensor", self.caps.sweeps_per_sensor)?;
        d.set_item("max_points_per_sweep", self.caps.max_points_per_sweep)?;
        d.set_item("max_detections", self.caps.max_detections)?;
        Ok(d)
    }

    /// Bytes of the detector's arena (``arena_bytes`` of its model and capacities).
    #[getter]
    fn arena_bytes(&self) -> usize {
        self.arena_bytes
    }

    /// Storage precision of the weights: ``"f32"`` or ``"f16"``.
    #[getter]
    fn precision(&self) -> &'static str {
        match self.precision {
            Precision::F32 => "f32",
            Precision::F16 => "f16",
        }
    }

    /// The model's validated config (the ``kpbev.config`` metadata) as a dict.
    #[getter]
    fn config<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        py.import("json")?.call_method1("loads", (self.config_json.as_str(),))
    }

    fn __repr__(&self) -> String {
        let preset = serde_json::from_str::<serde_json::Value>(&self.config_json)
            .ok()
            .and_then(|v| v.get("preset").and_then(|p| p.as_str()).map(str::to_string))
            .unwrap_or_default();
        format!(
            "kpbev.Detector(preset={preset:?}, classes={:?}, max_sensors={}, sweeps_per_sensor={}, max_points_per_sweep={}, max_detections={}, arena_bytes={})",
            self.class_names,
            self.caps.max_sensors,
            self.caps.sweeps_per_sensor,
            self.caps.max_points_per_sweep,
            self.caps.max_detections,
            self.arena_bytes
        )
    }
}

/// arena_bytes(model_bytes, max_sensors=1, sweeps_per_sensor=1, max_points_per_sweep=16384, max_detections=500) -> int
///
/// Exactly the bytes a detector of this model and these capacities needs (the core's
/// ``arena_bytes``; the C API's ``kpbev_arena_size`` adds its handle). Validates the whole
/// model file: the errors of ``Detector``.
#[pyfunction]
#[pyo3(signature = (model_bytes, max_sensors=1, sweeps_per_sensor=1, max_points_per_sweep=16384, max_detections=500))]
pub fn arena_bytes(
    model_bytes: PyBackedBytes,
    max_sensors: u32,
    sweeps_per_sensor: u32,
    max_points_per_sweep: u32,
    max_detections: u32,
) -> PyResult<usize> {
    let caps = capacities(max_sensors, sweeps_per_sensor, max_points_per_sweep, max_detections);
    kpbev_core::arena_bytes(&model_bytes, &caps).map_err(core_err)
}
