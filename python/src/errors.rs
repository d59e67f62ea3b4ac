//! `kpbev.Error` and one subclass per variant of the core's `Error`, raised with the core's
//! message. Each class carries the C API's status code as `status` (docs/c-api.md).

use kpbev_core::Error as CoreError;
use pyo3::create_exception;
use pyo3::exceptions::PyException;
use pyo3::prelude::*;

create_exception!(kpbev, Error, PyException, "Base class of the errors of the kpbev core.");
create_exception!(
    kpbev,
    InvalidModelError,
    Error,
    "The model file is malformed (truncated, bad header or config, missing or unexpected tensor, bad dtype, shape or offsets, non-finite weights). C status 2."
);
create_exception!(kpbev, UnsupportedModelError, Error, "A well-formed model file this build does not run. C status 3.");
create_exception!(kpbev, ArenaTooSmallError, Error, "The arena is shorter than arena_bytes says. C status 4.");
create_exception!(
    kpbev,
    CapacityExceededError,
    Error,
    "A capacity is 0 or too large, or a sweep has more than max_points_per_sweep points. C status 5."
);
create_exception!(
    kpbev,
    InvalidInputError,
    Error,
    "A pose is NaN/inf, not a unit quaternion or not a rigid transform. C status 6."
);
create_exception!(kpbev, UnknownSensorError, Error, "sensor >= max_sensors. C status 7.");
create_exception!(
    kpbev,
    OutOfOrderError,
    Error,
    "The sweep is older than that sensor's newest stored sweep. C status 8."
);
create_exception!(
    kpbev,
    OutputTooSmallError,
    Error,
    "The output has room for fewer than max_detections boxes. C status 9."
);
create_exception!(kpbev, BackendUnavailableError, Error, "The requested backend is not available. C status 10.");
create_exception!(
    kpbev,
    InternalError,
    Error,
    "An internal invariant of the core broke: a bug of kpbev, please report it. C status 12."
);

/// The Python exception of a core error, with the core's message.
pub fn core_err(e: CoreError) -> PyErr {
    let msg = e.to_string();
    match e {
        CoreError::InvalidModel { .. } => InvalidModelError::new_err(msg),
        CoreError::UnsupportedModel { .. } => UnsupportedModelError::new_err(msg),
        CoreError::ArenaTooSmall { .. } => ArenaTooSmallError::new_err(msg),
        CoreError::CapacityExceeded { .. } => CapacityExceededError::new_err(msg),
        CoreError::InvalidInput { .. } => InvalidInputError::new_err(msg),
        CoreError::UnknownSensor { .. } => UnknownSensorError::new_err(msg),
        CoreError::OutOfOrder { .. } => OutOfOrderError::new_err(msg),
        CoreError::OutputTooSmall { .. } => OutputTooSmallError::new_err(msg),
        CoreError::BackendUnavailable => BackendUnavailableError::new_err(msg),
        CoreError::Internal { .. } => InternalError::new_err(msg),
        // The core's Error is #[non_exhaustive]: a variant added later is still a kpbev.Error.
        _ => Error::new_err(msg),
    }
}

/// Adds the classes to the module, each with its C status code as `status`.
pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    let py = m.py();
    m.add("Error", py.get_type::<Error>())?;
    let classes = [
        ("InvalidModelError", py.get_type::<InvalidModelError>(), 2),
        ("UnsupportedModelError", py.get_type::<UnsupportedModelError>(), 3),
        ("ArenaTooSmallError", py.get_type::<ArenaTooSmallError>(), 4),
        ("CapacityExceededError", py.get_type::<CapacityExceededError>(), 5),
        ("InvalidInputError", py.get_type::<InvalidInputError>(), 6),
        ("UnknownSensorError", py.get_type::<UnknownSensorError>(), 7),
        ("OutOfOrderError", py.get_type::<OutOfOrderError>(), 8),
        ("OutputTooSmallError", py.get_type::<OutputTooSmallError>(), 9),
        ("BackendUnavailableError", py.get_type::<BackendUnavailableError>(), 10),
        ("InternalError", py.get_type::<InternalError>(), 12),
    ];
    for (name, ty, status) in classes {
        ty.setattr("status", status)?;
        m.add(name, ty)?;
    }
    Ok(())
}
