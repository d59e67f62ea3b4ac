//! Errors of the GPU backend. Each maps onto the core's typed [`kpbev_core::Error`] (and so
//! onto a C status): a bad model stays a model error, a call against the backend's contract
//! is `Internal` (through the detector, a bug: never a reason to fall back to the CPU),
//! everything about the GPU itself is `BackendUnavailable`; the message says what happened.

use core::fmt;

/// Why the GPU backend could not be created or could not run a frame.
#[derive(Debug)]
pub enum GpuError {
    /// The model file was rejected (the same error the CPU detector gives).
    Model(kpbev_core::Error),
    /// No adapter matched (`WGPU_BACKEND` / `WGPU_ADAPTER_NAME` as given).
    NoAdapter { backends: String, name: Option<String> },
    /// The adapter refused the device, a buffer is beyond its limits, a shader failed to
    /// build, the device was lost or a readback failed.
    Device(String),
    /// `run` was called against its contract (head-map slices shorter than the plan's, a grid
    /// shorter than its plan slot), or the backend's own buffers disagree with its plan. The
    /// detector never does the former, so through it this is a bug of kpbev.
    Internal(&'static str),
}

impl fmt::Display for GpuError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            GpuError::Model(e) => write!(f, "model rejected: {e:?}"),
            GpuError::NoAdapter { backends, name: Some(n) } => {
                write!(f, "no GPU adapter named like {n:?} on backends {backends}")
            }
            GpuError::NoAdapter { backends, name: None } => write!(f, "no GPU adapter on backends {backends}"),
            GpuError::Device(m) => write!(f, "GPU device error: {m}"),
            GpuError::Internal(what) => write!(f, "GPU backend called against its contract: {what}"),
        }
    }
}

impl core::error::Error for GpuError {}

impl From<kpbev_core::Error> for GpuError {
    fn from(e: kpbev_core::Error) -> Self {
        GpuError::Model(e)
    }
}

impl From<GpuError> for kpbev_core::Error {
    fn from(e: GpuError) -> Self {
        match e {
            GpuError::Model(m) => m,
            GpuError::Internal(what) => kpbev_core::Error::Internal { what },
            GpuError::NoAdapter { .. } | GpuError::Device(_) => kpbev_core::Error::BackendUnavailable,
        }
    }
}
