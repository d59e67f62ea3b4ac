//! The panic boundary every export runs behind, and the pointer checks every export makes.

use core::panic::AssertUnwindSafe;
use std::panic::catch_unwind;

use crate::status::kpbev_status::{self, *};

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

/// Copies the value behind a caller's pointer (any alignment).
///
/// # Safety
/// A non-NULL `p` points to a readable, initialised `T`.
pub unsafe fn read<T: Copy>(p: *const T) -> Result<T, kpbev_status> {
    non_null(p)?;
    // SAFETY: not NULL (checked) and readable (contract); `read_unaligned` needs no alignment.
    Ok(unsafe { p.read_unaligned() })
}

/// Stores `v` behind a caller's pointer (any alignment) when `p` is not NULL.
///
/// # Safety
/// A non-NULL `p` points to writable memory of a `T`.
pub unsafe fn write<T>(p: *mut T, v: T) {
    if !p.is_null() {
        // SAFETY: not NULL (checked) and writable (contract).
        unsafe { p.write_unaligned(v) };
    }
}

/// The caller's bytes `p .. p + len`.
///
/// # Safety
/// A non-NULL `p` points to `len` readable bytes that stay unchanged during the call.
pub unsafe fn bytes<'a>(p: *const u8, len: usize) -> Result<&'a [u8], kpbev_status> {
    non_null(p)?;
    if len > isize::MAX as usize {
        // No real buffer is that long.
        return Err(KPBEV_INVALID_MODEL);
    }
    // SAFETY: not NULL, `len` readable bytes (contract), `len <= isize::MAX`.
    Ok(unsafe { core::slice::from_raw_parts(p, len) })
}

/// The caller's array `p[0 .. n]` as a slice of `U`, a type with `T`'s layout. An empty
/// array may be NULL; a non-empty one is `KPBEV_NULL_ARGUMENT` when NULL, `too_long` when
/// its byte length cannot exist, and `KPBEV_INVALID_INPUT` when misaligned.
///
/// # Safety
/// A non-NULL `p` points to `n` initialised `T`s, unchanged during the call; `U` has the
/// size, alignment and field layout of `T` (asserted at compile time where used).
pub unsafe fn array<'a, T, U>(p: *const T, n: usize, too_long: kpbev_status) -> Result<&'a [U], kpbev_status> {
    if n == 0 {
        return Ok(&[]);
    }
    non_null(p)?;
    if n > isize::MAX as usize / core::mem::size_of::<T>().max(1) {
        return Err(too_long);
    }
    if !(p as usize).is_multiple_of(core::mem::align_of::<U>()) {
        return Err(KPBEV_INVALID_INPUT);
    }
    // SAFETY: not NULL, aligned, `n` elements of the same layout (contract), size in range.
    Ok(unsafe { core::slice::from_raw_parts(p.cast::<U>(), n) })
}
