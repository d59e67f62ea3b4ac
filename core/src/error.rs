//! The one error type of the core. Each variant maps 1:1 to a C status code (2..=10) and says
//! what the caller needs to act on it. Every variant documents the state it leaves behind.
//! It implements `core::error::Error` (hence `std::error::Error` on hosts), so `?` takes it
//! into `Box<dyn Error>` or `anyhow::Error` as it is.

use core::fmt;

/// A short, fixed-capacity copy of a name (tensor, field) carried inside an error, so that an
/// error never borrows the model bytes and never allocates.
#[derive(Clone, Copy, PartialEq, Eq)]
pub struct Name {
    bytes: [u8; 64],
    len: u8,
}

impl Name {
    /// An empty name.
    pub const EMPTY: Name = Name { bytes: [0; 64], len: 0 };

    /// Copies `s`, truncated to 64 bytes at a character boundary.
    pub fn new(s: &str) -> Name {
        let mut n = Name::EMPTY;
        n.push(s);
        n
    }

    /// Appends `s` as far as it fits (whole characters only).
    pub fn push(&mut self, s: &str) {
        for ch in s.chars() {
            let mut buf = [0u8; 4];
            let enc = ch.encode_utf8(&mut buf).as_bytes();
            let at = self.len as usize;
            let end = at + enc.len();
            if end > self.bytes.len() {
                return;
            }
            if let Some(dst) = self.bytes.get_mut(at..end) {
                dst.copy_from_slice(enc);
                self.len = end as u8;
            }
        }
    }

    /// Appends a decimal number.
    pub fn push_u32(&mut self, v: u32) {
        let mut digits = [0u8; 10];
        let mut n = 0;
        let mut x = v;
        loop {
            if let Some(d) = digits.get_mut(n) {
                *d = b'0' + (x % 10) as u8;
            }
            n += 1;
            x /= 10;
            if x == 0 || n >= digits.len() {
                break;
            }
        }
        for i in (0..n).rev() {
            let d = digits.get(i).copied().unwrap_or(b'0');
            let s = [d];
            if let Ok(s) = core::str::from_utf8(&s) {
                self.push(s);
            }
        }
    }

    /// The name as text.
    pub fn as_str(&self) -> &str {
        let b = self.bytes.get(..self.len as usize).unwrap_or(&[]);
        core::str::from_utf8(b).unwrap_or("")
    }
}

impl fmt::Debug for Name {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        fmt::Debug::fmt(self.as_str(), f)
    }
}

impl fmt::Display for Name {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

/// What is wrong with a model file.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[non_exhaustive]
pub enum ModelFault {
    /// The file ends before the header or a tensor's data does.
    Truncated,
    /// The safetensors JSON header is not valid JSON of the expected layout.
    BadHeader,
    /// The `kpbev.config` metadata is missing, not JSON, or has a bad or missing field.
    BadConfig,
    /// A tensor the config needs is not in the file.
    MissingTensor,
    /// A tensor is in the file that the config does not use.
    UnexpectedTensor,
    /// A tensor has a dtype other than F32 / F16.
    BadDtype,
    /// A tensor's shape differs from the one the config implies.
    BadShape,
    /// A tensor's data range is out of the file, overlaps, or has the wrong byte count.
    BadOffsets,
    /// A value that must be finite (weight, statistic) is NaN or infinite, or a BN variance
    /// or a feature standard deviation is not positive.
    NonFinite,
}

/// Which capacity a request exceeded.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[non_exhaustive]
pub enum Capacity {
    /// `Capacities::max_points_per_sweep`.
    PointsPerSweep,
    /// `Capacities::max_sensors` (a zero capacity).
    Sensors,
    /// `Capacities::sweeps_per_sensor` (a zero capacity).
    SweepsPerSensor,
    /// `Capacities::max_detections` (zero, or above the config's limit of 500).
    Detections,
    /// A size derived from the capacities overflows `usize` (e.g. on a 32-bit target).
    ArenaSize,
}

/// Which input of a call is malformed.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[non_exhaustive]
pub enum InputFault {
    /// The sensor-to-ego pose has a non-finite value or a quaternion whose norm is not 1
    /// (|‖q‖ − 1| > 1e-3).
    SensorPose,
    /// The ego-to-world pose has a non-finite value or a non-unit quaternion.
    EgoPose,
}

/// The errors of the core. `#[non_exhaustive]`: match with a wildcard arm.
#[derive(Clone, Copy, Debug, PartialEq)]
#[non_exhaustive]
pub enum Error {
    /// C status 2. The model file is malformed: `tensor` names the tensor (or config field)
    /// at fault. Nothing was created; an existing detector is untouched.
    InvalidModel { fault: ModelFault, tensor: Name },
    /// C status 3. The file is well-formed but asks for something this build does not run
    /// (a format version, preset layout, dtype mix or size beyond the core's limits).
    /// Nothing was created.
    UnsupportedModel { what: Name },
    /// C status 4. The arena is shorter than `arena_bytes(..)`. Nothing was created.
    ArenaTooSmall { needed: usize, given: usize },
    /// C status 5. A request exceeds a capacity fixed at init. For `push_sweep` the sweep is
    /// rejected and the detector is unchanged.
    CapacityExceeded { capacity: Capacity, limit: u64, requested: u64 },
    /// C status 6. A pose is NaN, infinite or not a unit quaternion. The call changed nothing.
    InvalidInput { fault: InputFault },
    /// C status 7. `sensor_id >= max_sensors`. The sweep is rejected; nothing changed.
    UnknownSensor { sensor_id: u32, max_sensors: u32 },
    /// C status 8. The sweep is older than that sensor's newest sweep. Nothing changed.
    OutOfOrder { sensor_id: u32, timestamp_us: u64, newest_us: u64 },
    /// C status 9. The output slice of `detect` is shorter than `max_detections`.
    /// Nothing was computed; the sweeps are kept.
    OutputTooSmall { needed: usize, given: usize },
    /// C status 10. The requested backend (e.g. a GPU adapter) is not available. Nothing was
    /// created, or the detector still runs on its previous backend.
    BackendUnavailable,
}

impl Error {
    /// The C API status code of this error (2..=10).
    pub fn status_code(&self) -> u32 {
        match self {
            Error::InvalidModel { .. } => 2,
            Error::UnsupportedModel { .. } => 3,
            Error::ArenaTooSmall { .. } => 4,
            Error::CapacityExceeded { .. } => 5,
            Error::InvalidInput { .. } => 6,
            Error::UnknownSensor { .. } => 7,
            Error::OutOfOrder { .. } => 8,
            Error::OutputTooSmall { .. } => 9,
            Error::BackendUnavailable => 10,
        }
    }

    pub(crate) fn model(fault: ModelFault, tensor: &str) -> Error {
        Error::InvalidModel { fault, tensor: Name::new(tensor) }
    }

    pub(crate) fn unsupported(what: &str) -> Error {
        Error::UnsupportedModel { what: Name::new(what) }
    }

    pub(crate) fn overflow() -> Error {
        Error::CapacityExceeded { capacity: Capacity::ArenaSize, limit: usize::MAX as u64, requested: u64::MAX }
    }
}

impl fmt::Display for Error {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Error::InvalidModel { fault, tensor } => write!(f, "invalid model: {fault:?} at '{tensor}'"),
            Error::UnsupportedModel { what } => write!(f, "unsupported model: {what}"),
            Error::ArenaTooSmall { needed, given } => {
                write!(f, "arena too small: {needed} bytes needed, {given} given")
            }
            Error::CapacityExceeded { capacity, limit, requested } => {
                write!(f, "capacity exceeded: {capacity:?} allows {limit}, {requested} requested")
            }
            Error::InvalidInput { fault } => write!(f, "invalid input: {fault:?}"),
            Error::UnknownSensor { sensor_id, max_sensors } => {
                write!(f, "unknown sensor {sensor_id} (max_sensors = {max_sensors})")
            }
            Error::OutOfOrder { sensor_id, timestamp_us, newest_us } => {
                write!(f, "sweep of sensor {sensor_id} at {timestamp_us} us is older than its newest ({newest_us} us)")
            }
            Error::OutputTooSmall { needed, given } => {
                write!(f, "output too small: room for {needed} detections needed, {given} given")
            }
            Error::BackendUnavailable => f.write_str("backend unavailable"),
        }
    }
}

/// No variant wraps another error: `source()` is None.
impl core::error::Error for Error {}

#[cfg(test)]
mod tests {
    extern crate std;
    use super::*;
    use std::string::ToString;

    #[test]
    fn is_a_core_error_with_its_message() {
        let e = Error::ArenaTooSmall { needed: 4096, given: 100 };
        let dyn_e: &dyn core::error::Error = &e;
        assert_eq!(dyn_e.to_string(), "arena too small: 4096 bytes needed, 100 given");
        assert!(dyn_e.source().is_none());
        let e = Error::model(ModelFault::BadShape, "stem.conv.weight");
        let dyn_e: &(dyn core::error::Error + Send + Sync + 'static) = &e;
        assert_eq!(dyn_e.to_string(), "invalid model: BadShape at 'stem.conv.weight'");
        assert_eq!(
            Error::UnknownSensor { sensor_id: 3, max_sensors: 2 }.to_string(),
            "unknown sensor 3 (max_sensors = 2)"
        );
        // Boxed as std code holds errors, and back.
        let boxed: std::boxed::Box<dyn core::error::Error + Send + Sync> =
            std::boxed::Box::new(Error::BackendUnavailable);
        assert_eq!(boxed.to_string(), "backend unavailable");
        assert_eq!(boxed.downcast_ref::<Error>(), Some(&Error::BackendUnavailable));
    }
}
