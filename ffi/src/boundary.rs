//! The panic boundary every export runs behind, and the pointer checks every export makes.
//!
//! The helpers below turn the raw pointers of a C call into values and references, in the
//! manner of rustls-ffi's `try_ref_from_ptr!`: each checks what can be checked (NULL, length,
//! alignment) and states, in its one SAFETY comment, what the C contract (docs/c-api.md)
//! guarantees beyond that. They are safe functions because their only callers are the exports,
//! whose pointer arguments come from C callers bound by that contract; the export bodies are
//! then safe code. Not for pointers of any other origin.

use core::panic::AssertUnwindSafe;
use std::panic::catch_unwind;

use kpbev_core::{Detection, RadarPoint};

use crate::handle::{kpbev_detector, Handle};
use crate::status::kpbev_status::{self, *};
use crate::types::{kpbev_detection, kpbev_radar_point};

/// Runs `f`, turning its `Err` into that status and a panic into `KPBEV_PANIC`: nothing
/// unwinds into C. `AssertUnwindSafe`: after a panic the only state left behind is the
/// detector the call was given, and `KPBEV_PANIC` tells the caller not to use it again.
pub fn guard<F: FnOnce() -> Result<(), kpbev_status>>(f: F) -> kpbev_status {
    match catch_unwind(AssertUnwindSafe(f)) {
        Ok(Ok(())) => KPBEV_OK,
        Ok(Err(status)) => status,
        Err(_) => KPBEV_PANIC,
    }
}

/// [`guard`] for the exports that take the detector `det`: a panic also ends that detector's
/// life (`Handle::kill`: later calls with it give `KPBEV_INVALID_INPUT`, its GPU backend is
/// freed), so a detector left mid-update is never used again; re-initialise its arena. Public
/// for the FFI tests only: `det` must be NULL or a handle pointer from `kpbev_init`, as for
/// the exports.
#[doc(hidden)]
pub fn guard_detector<F: FnOnce() -> Result<(), kpbev_status>>(det: *const kpbev_detector, f: F) -> kpbev_status {
    let status = guard(f);
    if status == KPBEV_PANIC {
        if let Ok(h) = Handle::check(det) {
            // A second panic while ending it is left behind the boundary as well.
            let _ = catch_unwind(AssertUnwindSafe(|| h.kill()));
        }
    }
    status
}

/// Like [`guard`] for the two exports that return a value, not a status: `fallback` on a panic.
pub fn guard_value<T, F: FnOnce() -> T>(fallback: T, f: F) -> T {
    catch_unwind(AssertUnwindSafe(f)).unwrap_or(fallback)
}

/// `KPBEV_NULL_ARGUMENT` when `p` is NULL.
pub fn non_null<T>(p: *const T) -> Result<(), kpbev_status> {
    if p.is_null() {
        Err(KPBEV_NULL_ARGUMENT)
    } else {
        Ok(())
    }
}

/// A copy of the caller's value behind `p` (any alignment); `KPBEV_NULL_ARGUMENT` for NULL.
pub fn read<T: Copy>(p: *const T) -> Result<T, kpbev_status> {
    non_null(p)?;
    // SAFETY: not NULL (checked); the C contract: an input pointer points to an initialised,
    // readable `T`, unchanged during the call. `read_unaligned` needs no alignment.
    Ok(unsafe { p.read_unaligned() })
}

/// Stores `v` behind the caller's output pointer `p` (any alignment) when `p` is not NULL.
pub fn write<T>(p: *mut T, v: T) {
    if !p.is_null() {
        // SAFETY: not NULL (checked); the C contract: an output pointer points to writable
        // memory of a `T` that nothing else uses during the call. No alignment needed.
        unsafe { p.write_unaligned(v) };
    }
}

/// The caller's bytes `p .. p + len` (any alignment); `KPBEV_NULL_ARGUMENT` for NULL,
/// `KPBEV_INVALID_MODEL` for a length no buffer can have.
pub fn bytes<'a>(p: *const u8, len: usize) -> Result<&'a [u8], kpbev_status> {
    non_null(p)?;
    if len > isize::MAX as usize {
        // No real buffer is that long.
        return Err(KPBEV_INVALID_MODEL);
    }
    // SAFETY: not NULL (checked), `len <= isize::MAX` (checked); the C contract: `len`
    // readable bytes that stay unchanged during the call, which is as long as `'a` is used.
    Ok(unsafe { core::slice::from_raw_parts(p, len) })
}

/// `p` as a pointer to `n` elements of `T` that may be turned into a slice: `Ok(None)` for
/// an empty array (NULL allowed), `KPBEV_NULL_ARGUMENT` for a NULL non-empty one, `too_long`
/// when its byte length cannot exist, `KPBEV_INVALID_INPUT` when misaligned for `T`.
fn checked_array<T>(p: *const T, n: usize, too_long: kpbev_status) -> Result<Option<*const T>, kpbev_status> {
    if n == 0 {
        return Ok(None);
    }
    non_null(p)?;
    if n > isize::MAX as usize / core::mem::size_of::<T>().max(1) {
        return Err(too_long);
    }
    if !(p as usize).is_multiple_of(core::mem::align_of::<T>()) {
        return Err(KPBEV_INVALID_INPUT);
    }
    Ok(Some(p))
}

/// The caller's points `p[0 .. n]` read in place as the core's `RadarPoint`s (the same
/// layout: asserted in types.rs). An empty array may be NULL; else `KPBEV_NULL_ARGUMENT` for
/// NULL, `KPBEV_CAPACITY_EXCEEDED` for a length that cannot exist, `KPBEV_INVALID_INPUT` when
/// misaligned.
pub fn radar_points<'a>(p: *const kpbev_radar_point, n: usize) -> Result<&'a [RadarPoint], kpbev_status> {
    let Some(p) = checked_array(p, n, KPBEV_CAPACITY_EXCEEDED)? else { return Ok(&[]) };
    // SAFETY: not NULL, aligned, byte length in range (checked by `checked_array`);
    // `kpbev_radar_point` and `RadarPoint` have one layout (const asserts in types.rs); the C
    // contract: `n` initialised points, unchanged during the call.
    Ok(unsafe { core::slice::from_raw_parts(p.cast::<RadarPoint>(), n) })
}

/// The caller's output array `p[0 .. n]`, zeroed, as the core's `Detection`s to be written in
/// place (the same layout: asserted in types.rs). `KPBEV_NULL_ARGUMENT` for NULL (even when
/// empty), `KPBEV_OUTPUT_TOO_SMALL` for a length that cannot exist, `KPBEV_INVALID_INPUT`
/// when misaligned.
pub fn detections_mut<'a>(p: *mut kpbev_detection, n: usize) -> Result<&'a mut [Detection], kpbev_status> {
    zeroed_out(p, n)
}

/// The caller's output points `p[0 .. n]`, zeroed, as the core's `RadarPoint`s to be written in
/// place (the same layout: asserted in types.rs); the failures of [`detections_mut`].
pub fn radar_points_mut<'a>(p: *mut kpbev_radar_point, n: usize) -> Result<&'a mut [RadarPoint], kpbev_status> {
    zeroed_out(p, n)
}

/// `p[0 .. n]` of the C type `C`, zeroed, as a slice of the core type `R` that has its layout.
/// Only for the pairs above, plain `f32`/`u32` fields, for which zero bytes are a valid value.
/// Zeroing first makes every element initialised whatever the caller's memory held (a C array
/// on the stack is not).
fn zeroed_out<'a, C, R>(p: *mut C, n: usize) -> Result<&'a mut [R], kpbev_status> {
    const { assert!(core::mem::size_of::<C>() == core::mem::size_of::<R>()) };
    const { assert!(core::mem::align_of::<C>() == core::mem::align_of::<R>()) };
    non_null(p)?;
    let Some(p) = checked_array(p.cast_const(), n, KPBEV_OUTPUT_TOO_SMALL)? else { return Ok(&mut []) };
    let p = p.cast::<R>().cast_mut();
    // SAFETY: not NULL, aligned, byte length in range (checked); `C` and `R` have one layout
    // of plain `f32`/`u32` fields, for which zero bytes are a valid value (const asserts in
    // types.rs; the callers above are the only ones); the C contract: `n <= out_cap` writable
    // elements that nothing else reads or writes during the call, which is as long as `'a`
    // is used.
    unsafe {
        core::ptr::write_bytes(p, 0, n);
        Ok(core::slice::from_raw_parts_mut(p, n))
    }
}
