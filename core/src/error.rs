//! The one error type of the core, and the checks of the core's internal invariants.
//!
//! Each variant says what the caller needs to act on it and documents the state it leaves
//! behind (the C API numbers them: `kpbev-ffi`'s `map_error`, not the core). It implements
//! `core::error::Error` (hence `std::error::Error` on hosts), so `?` takes it into
//! `Box<dyn Error>` or `anyhow::Error` as it is.
//!
//! Errors the caller causes are typed variants. A broken internal invariant (a bug of the
//! core, never of its input) is loud: [`Error::internal`] fires a `debug_assert!` in debug
//! builds and gives [`Error::Internal`] in release; on the hot paths that return no `Result`,
//! [`prefix`] / [`prefix_mut`] do the same check next to a bounded fallback.

use core::fmt;

/// The longest name, in bytes, anywhere in the core and its C API: what a [`Name`] holds, the
/// longest class or preset name a model's config may have (a longer one is `BadConfig`), and
/// the longest name the C API copies out (NUL-terminated, so 64 bytes always hold one).
pub const MAX_NAME_BYTES: usize = 63;

/// A short, fixed-capacity copy of a name (tensor, field) carried inside an error, so that an
/// error never borrows the model bytes and never allocates.
#[derive(Clone, Copy, PartialEq, Eq)]
pub struct Name {
    bytes: [u8; MAX_NAME_BYTES],
    len: u8,
}

// `len` is a `u8`.
const _: () = assert!(MAX_NAME_BYTES <= u8::MAX as usize);

impl Name {
    /// An empty name.
    pub const EMPTY: Name = Name { bytes: [0; MAX_NAME_BYTES], len: 0 };

    /// Copies `s`, truncated to [`MAX_NAME_BYTES`] at a character boundary.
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
        // `push` keeps `len <= MAX_NAME_BYTES` and the bytes whole UTF-8 characters.
        let b = prefix(&self.bytes, self.len as usize, "Name: length beyond its buffer");
        let s = core::str::from_utf8(b);
        debug_assert!(s.is_ok(), "Name: bytes are not UTF-8");
        s.unwrap_or("")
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
    /// A value that must be finite (weight, statistic) is NaN or infinite, a BN variance is
    /// negative, a feature standard deviation is not positive, or a weight or bias with its
    /// BatchNorm folded in is not finite in the weights' precision.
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
    /// `Capacities::max_detections` (zero, or above [`crate::MAX_DETECTIONS_LIMIT`]).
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
    /// The model file is malformed: `tensor` names the tensor (or config field)
    /// at fault. Nothing was created; an existing detector is untouched.
    InvalidModel {
        /// What is wrong.
        fault: ModelFault,
        /// The tensor or config field.
        tensor: Name,
    },
    /// The file is well-formed but asks for something this build does not run
    /// (a format version, preset layout, dtype mix or size beyond the core's limits).
    /// Nothing was created. From `detect`: the plugged-in backbone belongs to another model
    /// (another config, or another file's weights); nothing changed.
    UnsupportedModel {
        /// What this build does not run.
        what: Name,
    },
    /// The arena is shorter than `arena_bytes(..)`. Nothing was created.
    ArenaTooSmall {
        /// Bytes `arena_bytes` asks for.
        needed: usize,
        /// Bytes given.
        given: usize,
    },
    /// A request exceeds a capacity fixed at init. For `push_sweep` the sweep is
    /// rejected and the detector is unchanged.
    CapacityExceeded {
        /// Which capacity.
        capacity: Capacity,
        /// Its limit.
        limit: u64,
        /// What the call asked for.
        requested: u64,
    },
    /// A pose is NaN, infinite or not a unit quaternion. The call changed nothing.
    InvalidInput {
        /// Which input.
        fault: InputFault,
    },
    /// `sensor_id >= max_sensors`. The sweep is rejected; nothing changed.
    UnknownSensor {
        /// The id given.
        sensor_id: u32,
        /// The detector's `max_sensors`.
        max_sensors: u32,
    },
    /// The sweep is older than that sensor's newest sweep. Nothing changed.
    OutOfOrder {
        /// The sensor.
        sensor_id: u32,
        /// The rejected sweep's time.
        timestamp_us: u64,
        /// That sensor's newest stored sweep's time.
        newest_us: u64,
    },
    /// The output slice of `detect` is shorter than `max_detections`.
    /// Nothing was computed; the sweeps are kept.
    OutputTooSmall {
        /// Boxes the slice must hold (`max_detections`).
        needed: usize,
        /// Boxes it holds.
        given: usize,
    },
    /// The requested backend (e.g. a GPU adapter) is not available. Nothing was
    /// created, or the detector still runs on its previous backend.
    BackendUnavailable,
    /// An internal invariant of the core is broken: a bug of the core, not of the caller's
    /// input (please report it with `what`). `what` names the invariant that failed. Debug
    /// builds stop at a `debug_assert!` before this is returned. The call that returns it
    /// changed nothing it could not finish: a failed `new` created nothing; after a failed
    /// `detect` the sweeps are kept, but the detector's answers are not to be trusted until
    /// it is built again.
    Internal {
        /// The invariant that failed.
        what: &'static str,
    },
}

impl Error {
    /// The error of a broken internal invariant `what`: a `debug_assert!` fails in debug
    /// builds (so tests stop right there); release builds return [`Error::Internal`].
    #[track_caller]
    #[inline(never)]
    #[cold]
    pub fn internal(what: &'static str) -> Error {
        debug_assert!(false, "kpbev-core internal invariant broken: {what}");
        Error::Internal { what }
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
            Error::Internal { what } => write!(f, "internal error (a bug of kpbev, please report it): {what}"),
        }
    }
}

/// No variant wraps another error: `source()` is None.
impl core::error::Error for Error {}

/// `&s[..n]` on a path that returns no `Result`, where `n <= s.len()` is an internal
/// invariant (`what` names it): a `debug_assert!` checks it in debug builds; release builds
/// fall back to the whole of `s` (bounded: never out of the slice, never a panic).
#[track_caller]
#[inline(always)]
pub(crate) fn prefix<'a, T>(s: &'a [T], n: usize, what: &'static str) -> &'a [T] {
    debug_assert!(n <= s.len(), "kpbev-core internal invariant broken: {what} ({n} > {})", s.len());
    s.split_at(n.min(s.len())).0
}

/// [`prefix`] for a mutable slice.
#[track_caller]
#[inline(always)]
pub(crate) fn prefix_mut<'a, T>(s: &'a mut [T], n: usize, what: &'static str) -> &'a mut [T] {
    debug_assert!(n <= s.len(), "kpbev-core internal invariant broken: {what} ({n} > {})", s.len());
    let len = s.len();
    s.split_at_mut(n.min(len)).0
}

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
        let e = Error::Internal { what: "test invariant" };
        assert_eq!(e.to_string(), "internal error (a bug of kpbev, please report it): test invariant");
    }

    #[test]
    fn names_hold_max_name_bytes() {
        let long = "n".repeat(MAX_NAME_BYTES + 10);
        assert_eq!(Name::new(&long).as_str(), &long[..MAX_NAME_BYTES]);
        // A character that would cross the limit is left out whole.
        let accented = std::format!("{}é", "a".repeat(MAX_NAME_BYTES - 1));
        assert_eq!(Name::new(&accented).as_str().len(), MAX_NAME_BYTES - 1);
        let mut n = Name::new("layer.");
        n.push_u32(4_294_967_295);
        assert_eq!(n.as_str(), "layer.4294967295");
    }

    #[test]
    fn prefixes_within_bounds_are_exact() {
        let v = [1, 2, 3];
        assert_eq!(prefix(&v, 2, "test"), &[1, 2]);
        assert_eq!(prefix(&v, 3, "test"), &[1, 2, 3]);
        let mut w = [1, 2, 3];
        prefix_mut(&mut w, 1, "test")[0] = 9;
        assert_eq!(w, [9, 2, 3]);
    }

    // A broken invariant stops a debug build at the `debug_assert!` ...
    #[cfg(debug_assertions)]
    #[test]
    #[should_panic(expected = "internal invariant broken: test invariant")]
    fn internal_fires_the_debug_assert() {
        let _ = Error::internal("test invariant");
    }

    #[cfg(debug_assertions)]
    #[test]
    #[should_panic(expected = "internal invariant broken: test prefix (4 > 3)")]
    fn prefix_beyond_the_slice_fires_the_debug_assert() {
        let _ = prefix(&[1, 2, 3], 4, "test prefix");
    }

    #[cfg(debug_assertions)]
    #[test]
    #[should_panic(expected = "internal invariant broken: test prefix (9 > 0)")]
    fn prefix_mut_beyond_the_slice_fires_the_debug_assert() {
        let _ = prefix_mut::<u8>(&mut [], 9, "test prefix");
    }

    // ... and is a typed error (or a bounded fallback) in release.
    #[cfg(not(debug_assertions))]
    #[test]
    fn internal_is_an_error_in_release() {
        assert_eq!(Error::internal("test invariant"), Error::Internal { what: "test invariant" });
        assert_eq!(prefix(&[1, 2, 3], 4, "test prefix"), &[1, 2, 3]);
        assert_eq!(prefix_mut::<u8>(&mut [], 9, "test prefix"), &mut [] as &mut [u8]);
    }
}
