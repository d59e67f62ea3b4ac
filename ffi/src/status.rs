//! The numbered status codes of the C API and their texts. `0` is success; `2..=10` are the
//! core's `Error` variants one to one (`Error::status_code`); `1` and `11` belong to the FFI
//! layer. Append only: a code never changes its number.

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
    /// `kpbev_push_sweep`: too many points). The call changed nothing.
    KPBEV_CAPACITY_EXCEEDED = 5,
    /// A pose is NaN, infinite or not a unit quaternion; or a handle is not a live detector
    /// (never initialised, failed or released), a class id is out of range, or an array
    /// pointer is misaligned. The call changed nothing.
    KPBEV_INVALID_INPUT = 6,
    /// `sensor_id >= max_sensors`. The sweep was rejected; nothing changed.
    KPBEV_UNKNOWN_SENSOR = 7,
    /// The sweep is older than that sensor's newest one. Nothing changed.
    KPBEV_OUT_OF_ORDER = 8,
    /// The output array of `kpbev_detect` holds fewer than `max_detections` boxes. Nothing
    /// was computed; the sweeps are kept.
    KPBEV_OUTPUT_TOO_SMALL = 9,
    /// The requested backend (a GPU) is not available in this build or on this machine.
    KPBEV_BACKEND_UNAVAILABLE = 10,
    /// A Rust panic was caught at the API boundary (a bug: please report it). The detector
    /// passed to the call, if any, must not be used again except to re-initialise its arena.
    KPBEV_PANIC = 11,
}

use kpbev_status::*;

impl kpbev_status {
    /// The status of a core error: its `status_code` (2..=10), one to one.
    pub fn from_error(e: &Error) -> kpbev_status {
        match e.status_code() {
            2 => KPBEV_INVALID_MODEL,
            3 => KPBEV_UNSUPPORTED_MODEL,
            4 => KPBEV_ARENA_TOO_SMALL,
            5 => KPBEV_CAPACITY_EXCEEDED,
            6 => KPBEV_INVALID_INPUT,
            7 => KPBEV_UNKNOWN_SENSOR,
            8 => KPBEV_OUT_OF_ORDER,
            9 => KPBEV_OUTPUT_TOO_SMALL,
            10 => KPBEV_BACKEND_UNAVAILABLE,
            // `Error` is non-exhaustive: a variant added to the core gets a new code there and
            // a new status here (tests/status.rs checks every known variant). Until then the
            // closest honest answer is "the input was rejected".
            _ => KPBEV_INVALID_INPUT,
        }
    }

    /// The NUL-terminated text of a status code; any value, unknown ones included.
    pub fn text(code: u32) -> &'static core::ffi::CStr {
        match code {
            0 => c"ok",
            1 => c"null argument",
            2 => c"invalid model",
            3 => c"unsupported model",
            4 => c"arena too small",
            5 => c"capacity exceeded",
            6 => c"invalid input",
            7 => c"unknown sensor",
            8 => c"out of order",
            9 => c"output too small",
            10 => c"backend unavailable",
            11 => c"panic",
            _ => c"unknown status",
        }
    }

    /// The text as a C pointer to static storage.
    pub(crate) fn text_ptr(code: u32) -> *const c_char {
        kpbev_status::text(code).as_ptr()
    }
}

impl From<Error> for kpbev_status {
    fn from(e: Error) -> kpbev_status {
        kpbev_status::from_error(&e)
    }
}
