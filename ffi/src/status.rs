//! The numbered status codes of the C API, their texts, and [`map_error`]: the numbers live
//! here, in the enum only, not in the core. `KPBEV_OK` is success; `KPBEV_NULL_ARGUMENT` and
//! `KPBEV_PANIC` belong to the FFI layer; the others are the core's `Error` variants one to
//! one. Append only: a code never changes its number.

use core::ffi::c_char;

use kpbev_core::Error;

/// What every fallible function of the C API returns.
///
/// Append only; never renumber. The state each status leaves is documented in
/// `docs/c-api.md`.
#[allow(non_camel_case_types)]
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum kpbev_status {
    /// Success.
    KPBEV_OK = 0,
    /// A pointer argument that must not be NULL was NULL. Nothing was done.
    KPBEV_NULL_ARGUMENT = 1,
    /// The model file is malformed. Nothing was created.
    KPBEV_INVALID_MODEL = 2,
    /// The model file is well-formed but asks for something this build does not run.
    KPBEV_UNSUPPORTED_MODEL = 3,
    /// The arena is shorter than `kpbev_arena_size` says. Nothing was created.
    KPBEV_ARENA_TOO_SMALL = 4,
    /// A request exceeds a capacity (at init: a zero or too large capacity; in
    /// `kpbev_push_sweep`: too many points; in `kpbev_worst_case_sweep`: a sweep index past
    /// `sweeps_per_sensor`). The call changed nothing.
    KPBEV_CAPACITY_EXCEEDED = 5,
    /// A pose is NaN, infinite or not a unit quaternion; or a handle is not a live detector
    /// (never initialised, failed, released or ended by a panic), a class id is out of range,
    /// an array pointer is misaligned, or `kpbev_init`'s model lies inside its arena. The call
    /// changed nothing.
    KPBEV_INVALID_INPUT = 6,
    /// `sensor_id >= max_sensors`. The sweep was rejected; nothing changed.
    KPBEV_UNKNOWN_SENSOR = 7,
    /// The sweep is older than that sensor's newest one. Nothing changed.
    KPBEV_OUT_OF_ORDER = 8,
    /// The output array of `kpbev_detect` holds fewer than `max_detections` boxes (of
    /// `kpbev_worst_case_sweep`: fewer than `max_points_per_sweep` points). Nothing was
    /// computed; the sweeps are kept.
    KPBEV_OUTPUT_TOO_SMALL = 9,
    /// The requested backend (a GPU) is not available in this build or on this machine.
    KPBEV_BACKEND_UNAVAILABLE = 10,
    /// A Rust panic was caught at the API boundary (a bug: please report it). The detector
    /// passed to the call, if any, is ended (later calls: `KPBEV_INVALID_INPUT`); re-initialise
    /// its arena for a working one.
    KPBEV_PANIC = 11,
    /// An internal invariant of the library broke (a bug: please report it, with the text of
    /// the core's error if you have it). The call did not finish: at init nothing was created;
    /// at detect the sweeps are kept, but the detector should be re-initialised.
    KPBEV_INTERNAL = 12,
}

use kpbev_status::*;

/// The status of a core error, one to one (rustls-ffi's `map_error`).
pub fn map_error(e: &Error) -> kpbev_status {
    match e {
        Error::InvalidModel { .. } => KPBEV_INVALID_MODEL,
        Error::UnsupportedModel { .. } => KPBEV_UNSUPPORTED_MODEL,
        Error::ArenaTooSmall { .. } => KPBEV_ARENA_TOO_SMALL,
        Error::CapacityExceeded { .. } => KPBEV_CAPACITY_EXCEEDED,
        Error::InvalidInput { .. } => KPBEV_INVALID_INPUT,
        Error::UnknownSensor { .. } => KPBEV_UNKNOWN_SENSOR,
        Error::OutOfOrder { .. } => KPBEV_OUT_OF_ORDER,
        Error::OutputTooSmall { .. } => KPBEV_OUTPUT_TOO_SMALL,
        Error::BackendUnavailable => KPBEV_BACKEND_UNAVAILABLE,
        Error::Internal { .. } => KPBEV_INTERNAL,
        // `Error` is non-exhaustive: a variant the core adds gets its own status here (the
        // tests map every known variant). Until then it is this library's fault, not the
        // caller's: an internal error.
        _ => KPBEV_INTERNAL,
    }
}

/// Every status, in number order (the test below: 0, 1, 2, … without a gap).
const ALL: [kpbev_status; 13] = [
    KPBEV_OK,
    KPBEV_NULL_ARGUMENT,
    KPBEV_INVALID_MODEL,
    KPBEV_UNSUPPORTED_MODEL,
    KPBEV_ARENA_TOO_SMALL,
    KPBEV_CAPACITY_EXCEEDED,
    KPBEV_INVALID_INPUT,
    KPBEV_UNKNOWN_SENSOR,
    KPBEV_OUT_OF_ORDER,
    KPBEV_OUTPUT_TOO_SMALL,
    KPBEV_BACKEND_UNAVAILABLE,
    KPBEV_PANIC,
    KPBEV_INTERNAL,
];

impl kpbev_status {
    /// The status's NUL-terminated text.
    pub fn as_text(self) -> &'static core::ffi::CStr {
        match self {
            KPBEV_OK => c"ok",
            KPBEV_NULL_ARGUMENT => c"null argument",
            KPBEV_INVALID_MODEL => c"invalid model",
            KPBEV_UNSUPPORTED_MODEL => c"unsupported model",
            KPBEV_ARENA_TOO_SMALL => c"arena too small",
            KPBEV_CAPACITY_EXCEEDED => c"capacity exceeded",
            KPBEV_INVALID_INPUT => c"invalid input",
            KPBEV_UNKNOWN_SENSOR => c"unknown sensor",
            KPBEV_OUT_OF_ORDER => c"out of order",
            KPBEV_OUTPUT_TOO_SMALL => c"output too small",
            KPBEV_BACKEND_UNAVAILABLE => c"backend unavailable",
            KPBEV_PANIC => c"panic",
            KPBEV_INTERNAL => c"internal error",
        }
    }

    /// The NUL-terminated text of a status code; any value, unknown ones included.
    pub fn text(code: u32) -> &'static core::ffi::CStr {
        match ALL.iter().find(|&&s| s as u32 == code) {
            Some(s) => s.as_text(),
            None => c"unknown status",
        }
    }

    /// The text as a C pointer to static storage.
    pub(crate) fn text_ptr(code: u32) -> *const c_char {
        kpbev_status::text(code).as_ptr()
    }
}

impl From<Error> for kpbev_status {
    fn from(e: Error) -> kpbev_status {
        map_error(&e)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn all_lists_every_status_once_in_number_order() {
        for (i, s) in ALL.iter().enumerate() {
            assert_eq!(*s as usize, i, "{s:?}");
            assert_eq!(kpbev_status::text(i as u32), s.as_text());
        }
    }
}
