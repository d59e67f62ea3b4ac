//! The exported functions. Each one: null-checks every pointer, runs behind the panic
//! boundary, and maps core errors to statuses one to one. Output pointers that are not NULL
//! are set to a zero value (NULL, 0, a zeroed struct) before anything can fail, so a failed
//! call never leaves an output undefined. The prose contract is docs/c-api.md.
//!
//! The functions take raw pointers but are not `unsafe fn`: their callers are C programs,
//! bound by the header's contract, not Rust code. Their bodies are safe code: every pointer
//! goes through a helper of `boundary` or `handle` (rustls-ffi's `try_ref_from_ptr!`), whose
//! one SAFETY comment states what the contract guarantees.

// The exports dereference their pointer arguments (through the checked helpers); that is the
// point of a C API, whose callers are bound by the documented contract.
#![allow(clippy::not_unsafe_ptr_arg_deref)]

use core::ffi::{c_char, c_void};
use core::ptr;

use kpbev_core::worst_case::{self, Layout};
use kpbev_core::{Capacities, Detector, Pose};

use crate::boundary::{
    bytes, detections_mut, guard, guard_detector, guard_value, non_null, radar_points, radar_points_mut, read, write,
};
use crate::handle::{self, kpbev_detector, Handle};
use crate::status::kpbev_status::{self, *};
use crate::types::{
    kpbev_capacities, kpbev_detection, kpbev_frame_stats, kpbev_model_info, kpbev_pose, kpbev_radar_point,
    kpbev_stage_times, KPBEV_LAYOUT_PACKED, KPBEV_LAYOUT_SPREAD,
};

const fn parse_u32(s: &str) -> u32 {
    let b = s.as_bytes();
    let mut v = 0u32;
    let mut i = 0;
    while i < b.len() {
        v = v * 10 + (b[i] - b'0') as u32;
        i += 1;
    }
    v
}

/// `(major << 16) | (minor << 8) | patch` of this crate's version.
pub const VERSION: u32 = (parse_u32(env!("CARGO_PKG_VERSION_MAJOR")) << 16)
    | (parse_u32(env!("CARGO_PKG_VERSION_MINOR")) << 8)
    | parse_u32(env!("CARGO_PKG_VERSION_PATCH"));

/// The library's version: `(major << 16) | (minor << 8) | patch`. Compare with
/// `KPBEV_VERSION_MAJOR` etc. of the header to catch a header/library mismatch.
#[no_mangle]
pub extern "C" fn kpbev_version() -> u32 {
    guard_value(0, || VERSION)
}

/// The text of a status code: any value works; unknown codes give "unknown status". The
/// string is static and NUL-terminated; never free it.
#[no_mangle]
pub extern "C" fn kpbev_status_str(status: u32) -> *const c_char {
    guard_value(c"panic".as_ptr(), || kpbev_status::text_ptr(status))
}

/// Writes to `*out_bytes` how many bytes `kpbev_init` needs for `model` and `caps`, at any
/// alignment of the arena. Validates the whole model file (the same errors as `kpbev_init`).
/// `*out_bytes` is 0 on failure.
#[no_mangle]
pub extern "C" fn kpbev_arena_size(
    model: *const u8,
    model_len: usize,
    caps: *const kpbev_capacities,
    out_bytes: *mut usize,
) -> kpbev_status {
    guard(|| {
        non_null(out_bytes)?;
        write(out_bytes, 0);
        let model = bytes(model, model_len)?;
        let caps: Capacities = read(caps)?.into();
        let core_bytes = kpbev_core::arena_bytes(model, &caps)?;
        write(out_bytes, handle::arena_size(core_bytes)?);
        Ok(())
    })
}

/// Builds a detector inside `arena` (`arena_len` bytes, any alignment, at least
/// `kpbev_arena_size`) and writes its handle to `*out` (NULL on failure). The model bytes
/// may be freed afterwards. The arena belongs to the caller: it must outlive the detector,
/// not move, and not be touched while the detector is in use. Init zeroes the arena.
/// The model must not lie inside the arena (`KPBEV_INVALID_INPUT`, nothing touched).
/// Otherwise initialising an arena again ends the detector that was in it, whatever the
/// outcome: on success the same pointer is the new detector; on failure the old handle gives
/// `KPBEV_INVALID_INPUT`. Init writes nothing outside `arena .. arena + arena_len`: an
/// `arena_len` too short to reach the handle's magic word (its first 8 bytes at the arena's
/// first address aligned for a handle) leaves a detector there alive (`KPBEV_ARENA_TOO_SMALL`).
#[no_mangle]
pub extern "C" fn kpbev_init(
    model: *const u8,
    model_len: usize,
    caps: *const kpbev_capacities,
    arena: *mut c_void,
    arena_len: usize,
    out: *mut *mut kpbev_detector,
) -> kpbev_status {
    guard(|| {
        non_null(out)?;
        write(out, ptr::null_mut());
        let model = bytes(model, model_len)?;
        let caps: Capacities = read(caps)?.into();
        non_null(arena)?;
        let h = handle::init(model, &caps, arena.cast::<u8>(), arena_len)?;
        write(out, h);
        Ok(())
    })
}

/// The GPU (wgpu) variant of `kpbev_init`, same arguments: backbone, FPN and heads run on
/// the adapter that `WGPU_BACKEND` / `WGPU_ADAPTER_NAME` select (headless), everything else
/// in the arena as on the CPU. The model is checked first (the statuses of `kpbev_init`);
/// without a usable adapter (or in a build without the `wgpu` feature) it returns
/// `KPBEV_BACKEND_UNAVAILABLE`, sets `*out` to NULL and does not touch the arena. The GPU
/// resources live on the heap until `kpbev_release` (or a re-init of the arena) frees them.
#[no_mangle]
pub extern "C" fn kpbev_init_wgpu(
    model: *const u8,
    model_len: usize,
    caps: *const kpbev_capacities,
    arena: *mut c_void,
    arena_len: usize,
    out: *mut *mut kpbev_detector,
) -> kpbev_status {
    guard(|| {
        non_null(out)?;
        write(out, ptr::null_mut());
        let model = bytes(model, model_len)?;
        let caps: Capacities = read(caps)?.into();
        non_null(arena)?;
        kpbev_core::arena_bytes(model, &caps)?;
        let gpu = new_gpu(model)?;
        let h = handle::init(model, &caps, arena.cast::<u8>(), arena_len)?;
        attach(h, gpu);
        write(out, h);
        Ok(())
    })
}

#[cfg(feature = "wgpu")]
fn new_gpu(model: &[u8]) -> Result<Box<handle::Gpu>, kpbev_status> {
    kpbev_gpu::WgpuBackbone::new(model).map(Box::new).map_err(|e| kpbev_core::Error::from(e).into())
}

#[cfg(not(feature = "wgpu"))]
fn new_gpu(_: &[u8]) -> Result<Box<handle::Gpu>, kpbev_status> {
    Err(KPBEV_BACKEND_UNAVAILABLE)
}

/// Gives the handle `handle::init` just returned its GPU backend.
#[cfg(feature = "wgpu")]
fn attach(h: *mut kpbev_detector, gpu: Box<handle::Gpu>) {
    if let Ok(h) = Handle::check(h) {
        h.attach_gpu(gpu);
    }
}

#[cfg(not(feature = "wgpu"))]
fn attach(_: *mut kpbev_detector, gpu: Box<handle::Gpu>) {
    match *gpu {}
}

/// Stores one sweep of sensor `sensor_id` (points in the sensor frame, `n_points` of them;
/// `points` may be NULL when `n_points` is 0). Rejected, changing nothing:
/// `KPBEV_UNKNOWN_SENSOR` (id ≥ max_sensors), `KPBEV_CAPACITY_EXCEEDED` (more than
/// `max_points_per_sweep`), `KPBEV_INVALID_INPUT` (a NaN/∞ or non-unit pose, or a misaligned
/// `points`), `KPBEV_OUT_OF_ORDER` (older than this sensor's newest sweep). Non-finite
/// points are accepted and dropped (and counted) by `kpbev_detect`.
#[no_mangle]
pub extern "C" fn kpbev_push_sweep(
    det: *mut kpbev_detector,
    sensor_id: u32,
    timestamp_us: u64,
    sensor_to_ego: *const kpbev_pose,
    ego_to_world: *const kpbev_pose,
    points: *const kpbev_radar_point,
    n_points: usize,
) -> kpbev_status {
    guard_detector(det, || {
        let h = Handle::check(det)?;
        let sensor_to_ego: Pose = read(sensor_to_ego)?.into();
        let ego_to_world: Pose = read(ego_to_world)?.into();
        let points = radar_points(points, n_points)?;
        h.det_mut().push_sweep(sensor_id, timestamp_us, &sensor_to_ego, &ego_to_world, points)?;
        Ok(())
    })
}

/// Runs the network on the frame at `timestamp_us` seen from `ego_to_world` and writes the
/// boxes, best first, to `out[0 .. *n_out]` (the rest of `out[0 .. max_detections]` is
/// zeroed). `out_cap` must be at least `max_detections` (else `KPBEV_OUTPUT_TOO_SMALL`,
/// nothing computed). A NaN/∞ or non-unit pose, or an `out` misaligned for
/// `kpbev_detection`, is `KPBEV_INVALID_INPUT`. The sweeps stay stored; `*n_out` is 0 on
/// failure.
#[no_mangle]
pub extern "C" fn kpbev_detect(
    det: *mut kpbev_detector,
    timestamp_us: u64,
    ego_to_world: *const kpbev_pose,
    out: *mut kpbev_detection,
    out_cap: usize,
    n_out: *mut usize,
) -> kpbev_status {
    guard_detector(det, || {
        non_null(n_out)?;
        write(n_out, 0);
        let h = Handle::check(det)?;
        let ego_to_world: Pose = read(ego_to_world)?.into();
        non_null(out)?;
        let d = h.det_mut();
        let max = d.capacities().max_detections as usize;
        if out_cap < max {
            return Err(KPBEV_OUTPUT_TOO_SMALL);
        }
        // The core writes the caller's array in place (`Detection` has its layout).
        let boxes = detections_mut(out, max)?;
        let n = d.detect(timestamp_us, &ego_to_world, boxes)?;
        write(n_out, n);
        Ok(())
    })
}

/// Forgets every stored sweep; the weights, the clock and the capacities stay. The next
/// `kpbev_detect` sees an empty frame.
#[no_mangle]
pub extern "C" fn kpbev_reset(det: *mut kpbev_detector) -> kpbev_status {
    guard_detector(det, || {
        Handle::check(det)?.det_mut().reset()?;
        Ok(())
    })
}

/// Writes to `*out_name` the NUL-terminated name of class `class_id` (NULL on failure),
/// or returns `KPBEV_INVALID_INPUT` when the model has no such class. The string lives in
/// the detector's arena: valid until the arena is re-initialised, released or freed.
#[no_mangle]
pub extern "C" fn kpbev_class_name(
    det: *const kpbev_detector,
    class_id: u32,
    out_name: *mut *const c_char,
) -> kpbev_status {
    guard_detector(det, || {
        non_null(out_name)?;
        write(out_name, ptr::null());
        let h = Handle::check(det)?;
        if class_id >= h.det().config().num_classes {
            return Err(KPBEV_INVALID_INPUT);
        }
        let name = h.name(class_id as usize).ok_or(KPBEV_INVALID_INPUT)?;
        write(out_name, name);
        Ok(())
    })
}

/// Frees the detector's backend resources (the GPU's, after `kpbev_init_wgpu`; none on the
/// CPU) and ends the handle's life:
/// every later call with it returns `KPBEV_INVALID_INPUT` (a second release too). Afterwards
/// the arena may be freed or reused. Calling it is optional on the CPU path.
#[no_mangle]
pub extern "C" fn kpbev_release(det: *mut kpbev_detector) -> kpbev_status {
    guard_detector(det, || {
        Handle::check(det)?.kill();
        Ok(())
    })
}

/// Copies the counts of the last `kpbev_detect` (all 0 before the first, and after
/// `kpbev_reset`) to `*out` (zeroed on failure).
#[no_mangle]
pub extern "C" fn kpbev_frame_stats(det: *const kpbev_detector, out: *mut kpbev_frame_stats) -> kpbev_status {
    copy_out(det, out, |d| kpbev_frame_stats::from(d.stats()))
}

/// Copies what the detector runs (preset, renderer, grid, scales, classes, weight precision,
/// capacities) to `*out` (zeroed on failure).
#[no_mangle]
pub extern "C" fn kpbev_model_info(det: *const kpbev_detector, out: *mut kpbev_model_info) -> kpbev_status {
    copy_out(det, out, |d| kpbev_model_info::new(d.config(), d.capacities(), d.precision()))
}

/// Hands in the clock for per-stage timing: `now_ns(ctx)` returns nanoseconds since any fixed
/// origin, monotonic. It is called from the thread running `kpbev_detect`, a few times per
/// frame, and must not unwind (no C++ exception, no longjmp). `ctx` is passed through and may
/// be NULL; `now_ns` may not. Replaces an earlier clock; survives `kpbev_reset`.
#[no_mangle]
pub extern "C" fn kpbev_set_clock(
    det: *mut kpbev_detector,
    now_ns: Option<unsafe extern "C" fn(ctx: *mut c_void) -> u64>,
    ctx: *mut c_void,
) -> kpbev_status {
    guard_detector(det, || {
        let h = Handle::check(det)?;
        let now_ns = now_ns.ok_or(KPBEV_NULL_ARGUMENT)?;
        h.clock().set(now_ns, ctx);
        Ok(())
    })
}

/// Copies the per-stage times of the last `kpbev_detect` (ns; all 0 without a clock) to
/// `*out` (zeroed on failure).
#[no_mangle]
pub extern "C" fn kpbev_stage_times(det: *const kpbev_detector, out: *mut kpbev_stage_times) -> kpbev_status {
    copy_out(det, out, |d| kpbev_stage_times::from(d.stage_times()))
}

/// The body of the exports that copy something of a live detector to `*out`: `*out` zeroed
/// first (so it is zeroed on failure), then `read`'s value of the detector `det` written.
fn copy_out<T: Default>(
    det: *const kpbev_detector,
    out: *mut T,
    read: impl FnOnce(&Detector<'static>) -> T,
) -> kpbev_status {
    guard_detector(det, || {
        non_null(out)?;
        write(out, T::default());
        let d = Handle::check(det)?.det();
        write(out, read(d));
        Ok(())
    })
}

/// Writes sweep `sweep` (0 = the oldest … `sweeps_per_sensor − 1` = the newest) of sensor
/// `sensor_id` of the frame that fills every capacity of `det` (every sensor, every sweep,
/// `max_points_per_sweep` points each, one a grid cell, laid out as `layout`:
/// `KPBEV_LAYOUT_SPREAD` or `KPBEV_LAYOUT_PACKED`) to `out[0 .. *n_out]` and its time to
/// `*timestamp_us`: the frame a worst-case latency bound is measured on. Push the sweeps oldest
/// first with identity poses (every sensor's sweep 0, then every sensor's sweep 1, …), then
/// detect at the newest sweep's time. The detector is not changed. Fails with
/// `KPBEV_INVALID_INPUT` (an unknown layout, or a misaligned `out`), `KPBEV_UNKNOWN_SENSOR`,
/// `KPBEV_CAPACITY_EXCEEDED` (`sweep ≥ sweeps_per_sensor`), `KPBEV_OUTPUT_TOO_SMALL`
/// (`out_cap < max_points_per_sweep`); then `*n_out` and `*timestamp_us` are 0.
#[no_mangle]
#[allow(clippy::too_many_arguments)] // the C signature: one value or pointer per argument
pub extern "C" fn kpbev_worst_case_sweep(
    det: *const kpbev_detector,
    layout: u32,
    sweep: u32,
    sensor_id: u32,
    out: *mut kpbev_radar_point,
    out_cap: usize,
    n_out: *mut usize,
    timestamp_us: *mut u64,
) -> kpbev_status {
    guard_detector(det, || {
        non_null(n_out)?;
        non_null(timestamp_us)?;
        write(n_out, 0);
        write(timestamp_us, 0);
        let d = Handle::check(det)?.det();
        let layout = match layout {
            KPBEV_LAYOUT_SPREAD => Layout::Spread,
            KPBEV_LAYOUT_PACKED => Layout::Packed,
            _ => return Err(KPBEV_INVALID_INPUT),
        };
        let max = d.capacities().max_points_per_sweep as usize;
        if out_cap < max {
            return Err(KPBEV_OUTPUT_TOO_SMALL);
        }
        let points = radar_points_mut(out, max)?;
        let t = worst_case::sweep(d.config(), d.capacities(), layout, sweep, sensor_id, points)?;
        write(n_out, max);
        write(timestamp_us, t);
        Ok(())
    })
}
