//! Statuses: the core's errors map one to one onto 2..=10 and 12 (`map_error`), every code
//! has a text, every pointer argument is NULL-checked, and a panic becomes `KPBEV_PANIC`.

use std::ffi::c_void;
use std::ptr;

use crate::common::*;
use kpbev_core::{Capacity, Error, InputFault, ModelFault, Name};
use kpbev_ffi::kpbev_status::*;
use kpbev_ffi::*;

#[test]
fn core_errors_map_one_to_one() {
    let cases = [
        (Error::InvalidModel { fault: ModelFault::Truncated, tensor: Name::new("t") }, KPBEV_INVALID_MODEL),
        (Error::UnsupportedModel { what: Name::new("w") }, KPBEV_UNSUPPORTED_MODEL),
        (Error::ArenaTooSmall { needed: 2, given: 1 }, KPBEV_ARENA_TOO_SMALL),
        (
            Error::CapacityExceeded { capacity: Capacity::PointsPerSweep, limit: 1, requested: 2 },
            KPBEV_CAPACITY_EXCEEDED,
        ),
        (Error::InvalidInput { fault: InputFault::EgoPose }, KPBEV_INVALID_INPUT),
        (Error::UnknownSensor { sensor_id: 3, max_sensors: 1 }, KPBEV_UNKNOWN_SENSOR),
        (Error::OutOfOrder { sensor_id: 0, timestamp_us: 1, newest_us: 2 }, KPBEV_OUT_OF_ORDER),
        (Error::OutputTooSmall { needed: 2, given: 1 }, KPBEV_OUTPUT_TOO_SMALL),
        (Error::BackendUnavailable, KPBEV_BACKEND_UNAVAILABLE),
        (Error::Internal { what: "w" }, KPBEV_INTERNAL),
    ];
    let mut seen = Vec::new();
    for (e, s) in cases {
        assert_eq!(map_error(&e), s, "{e}");
        assert_eq!(kpbev_status::from(e), s, "{e}");
        seen.push(s as u32);
    }
    assert_eq!(seen, (2..=10).chain([12]).collect::<Vec<u32>>());
}

#[test]
fn every_code_has_a_text() {
    let texts: Vec<&str> = (0..=12).map(text).collect();
    assert_eq!(texts[0], "ok");
    assert_eq!(texts[11], "panic");
    assert_eq!(texts[12], "internal error");
    for (i, t) in texts.iter().enumerate() {
        assert_ne!(*t, "unknown status", "code {i}");
        assert_eq!(texts.iter().filter(|u| *u == t).count(), 1, "{t} twice");
    }
    for code in [13, 100, u32::MAX] {
        assert_eq!(text(code), "unknown status");
    }
}

#[test]
fn a_panic_is_caught_at_the_boundary() {
    let s = kpbev_ffi::guard(|| panic!("test panic behind the boundary"));
    assert_eq!(s, KPBEV_PANIC);
    assert_eq!(kpbev_ffi::guard(|| Err(KPBEV_OUT_OF_ORDER)), KPBEV_OUT_OF_ORDER);
    assert_eq!(kpbev_ffi::guard(|| Ok(())), KPBEV_OK);
}

/// A panic in an export that was given a detector ends that detector: it is never used again
/// half-updated (later calls: `KPBEV_INVALID_INPUT`), and re-initialising its arena gives a
/// working one. Other detectors are unaffected.
#[test]
fn a_panic_ends_the_detector_of_its_call() {
    let (_, model) = &models()[0];
    let mut a = CDet::new(model, &CAPS);
    let mut b = CDet::new(model, &CAPS);
    assert_eq!(kpbev_ffi::guard_detector(a.det, || Err(KPBEV_OUT_OF_ORDER)), KPBEV_OUT_OF_ORDER);
    assert_eq!(a.detect(0, &IDENTITY, 100).0, KPBEV_OK, "an error is not a panic");
    assert_eq!(kpbev_ffi::guard_detector(a.det, || panic!("test panic behind the boundary")), KPBEV_PANIC);
    assert_eq!(a.detect(0, &IDENTITY, 100).0, KPBEV_INVALID_INPUT);
    assert_eq!(kpbev_reset(a.det), KPBEV_INVALID_INPUT);
    assert_eq!(b.detect(0, &IDENTITY, 100).0, KPBEV_OK);
    let len = a.arena.len();
    let mut out = std::ptr::null_mut();
    assert_eq!(kpbev_init(model.as_ptr(), model.len(), &CAPS, a.arena.as_mut_ptr().cast(), len, &mut out), KPBEV_OK);
    assert_eq!(out, a.det);
    assert_eq!(a.detect(0, &IDENTITY, 100).0, KPBEV_OK);
    // A NULL or dead detector: the panic is still caught, nothing else happens.
    assert_eq!(kpbev_ffi::guard_detector(std::ptr::null(), || panic!("test panic, no detector")), KPBEV_PANIC);
}

unsafe extern "C" fn zero_clock(_: *mut c_void) -> u64 {
    0
}

#[test]
fn every_pointer_is_null_checked() {
    let (_, model) = &models()[0];
    let mut d = CDet::new(model, &CAPS);
    let (m, ml) = (model.as_ptr(), model.len());
    let mut n = 0usize;
    let mut out = ptr::null_mut();
    let mut arena = vec![0u8; arena_size(model, &CAPS)];
    let a: *mut c_void = arena.as_mut_ptr().cast();
    let al = arena.len();

    assert_eq!(kpbev_arena_size(ptr::null(), ml, &CAPS, &mut n), KPBEV_NULL_ARGUMENT);
    assert_eq!(kpbev_arena_size(m, ml, ptr::null(), &mut n), KPBEV_NULL_ARGUMENT);
    assert_eq!(kpbev_arena_size(m, ml, &CAPS, ptr::null_mut()), KPBEV_NULL_ARGUMENT);
    for init in [kpbev_init, kpbev_init_wgpu] {
        assert_eq!(init(ptr::null(), ml, &CAPS, a, al, &mut out), KPBEV_NULL_ARGUMENT);
        assert_eq!(init(m, ml, ptr::null(), a, al, &mut out), KPBEV_NULL_ARGUMENT);
        assert_eq!(init(m, ml, &CAPS, ptr::null_mut(), al, &mut out), KPBEV_NULL_ARGUMENT);
        assert_eq!(init(m, ml, &CAPS, a, al, ptr::null_mut()), KPBEV_NULL_ARGUMENT);
        assert!(out.is_null());
    }
    let pts = synthetic_points();
    let (p, pn) = (pts.as_ptr(), pts.len());
    assert_eq!(kpbev_push_sweep(ptr::null_mut(), 0, 0, &IDENTITY, &IDENTITY, p, pn), KPBEV_NULL_ARGUMENT);
    assert_eq!(kpbev_push_sweep(d.det, 0, 0, ptr::null(), &IDENTITY, p, pn), KPBEV_NULL_ARGUMENT);
    assert_eq!(kpbev_push_sweep(d.det, 0, 0, &IDENTITY, ptr::null(), p, pn), KPBEV_NULL_ARGUMENT);
    assert_eq!(kpbev_push_sweep(d.det, 0, 0, &IDENTITY, &IDENTITY, ptr::null(), pn), KPBEV_NULL_ARGUMENT);
    // An empty sweep may have a NULL array.
    assert_eq!(kpbev_push_sweep(d.det, 0, 0, &IDENTITY, &IDENTITY, ptr::null(), 0), KPBEV_OK);
    let mut boxes = vec![kpbev_detection::default(); 100];
    let b = boxes.as_mut_ptr();
    assert_eq!(kpbev_detect(ptr::null_mut(), 0, &IDENTITY, b, 100, &mut n), KPBEV_NULL_ARGUMENT);
    assert_eq!(kpbev_detect(d.det, 0, ptr::null(), b, 100, &mut n), KPBEV_NULL_ARGUMENT);
    assert_eq!(kpbev_detect(d.det, 0, &IDENTITY, ptr::null_mut(), 100, &mut n), KPBEV_NULL_ARGUMENT);
    assert_eq!(kpbev_detect(d.det, 0, &IDENTITY, b, 100, ptr::null_mut()), KPBEV_NULL_ARGUMENT);
    assert_eq!(kpbev_reset(ptr::null_mut()), KPBEV_NULL_ARGUMENT);
    let mut name = ptr::null();
    assert_eq!(kpbev_class_name(ptr::null(), 0, &mut name), KPBEV_NULL_ARGUMENT);
    assert_eq!(kpbev_class_name(d.det, 0, ptr::null_mut()), KPBEV_NULL_ARGUMENT);
    let mut stats = kpbev_frame_stats::default();
    assert_eq!(kpbev_frame_stats(ptr::null(), &mut stats), KPBEV_NULL_ARGUMENT);
    assert_eq!(kpbev_frame_stats(d.det, ptr::null_mut()), KPBEV_NULL_ARGUMENT);
    let mut info = kpbev_model_info::default();
    assert_eq!(kpbev_model_info(ptr::null(), &mut info), KPBEV_NULL_ARGUMENT);
    assert_eq!(kpbev_model_info(d.det, ptr::null_mut()), KPBEV_NULL_ARGUMENT);
    let mut times = kpbev_stage_times::default();
    assert_eq!(kpbev_stage_times(ptr::null(), &mut times), KPBEV_NULL_ARGUMENT);
    assert_eq!(kpbev_stage_times(d.det, ptr::null_mut()), KPBEV_NULL_ARGUMENT);
    assert_eq!(kpbev_set_clock(ptr::null_mut(), Some(zero_clock), ptr::null_mut()), KPBEV_NULL_ARGUMENT);
    assert_eq!(kpbev_set_clock(d.det, None, ptr::null_mut()), KPBEV_NULL_ARGUMENT);
    assert_eq!(kpbev_set_clock(d.det, Some(zero_clock), ptr::null_mut()), KPBEV_OK, "ctx may be NULL");
    let mut pts = vec![kpbev_radar_point::default(); CAPS.max_points_per_sweep as usize];
    let (p, pn, mut t) = (pts.as_mut_ptr(), pts.len(), 0u64);
    assert_eq!(kpbev_worst_case_sweep(ptr::null(), 0, 0, 0, p, pn, &mut n, &mut t), KPBEV_NULL_ARGUMENT);
    assert_eq!(kpbev_worst_case_sweep(d.det, 0, 0, 0, ptr::null_mut(), pn, &mut n, &mut t), KPBEV_NULL_ARGUMENT);
    assert_eq!(kpbev_worst_case_sweep(d.det, 0, 0, 0, p, pn, ptr::null_mut(), &mut t), KPBEV_NULL_ARGUMENT);
    assert_eq!(kpbev_worst_case_sweep(d.det, 0, 0, 0, p, pn, &mut n, ptr::null_mut()), KPBEV_NULL_ARGUMENT);
    assert_eq!(kpbev_release(ptr::null_mut()), KPBEV_NULL_ARGUMENT);
    // None of that hurt the detector.
    assert_eq!(d.detect(0, &IDENTITY, 100).0, KPBEV_OK);
}
