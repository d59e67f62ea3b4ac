//! Struct sizes and alignments, asserted here and by `_Static_assert`s in the header's
//! trailer: both sides state the same numbers.

use std::mem::{align_of, size_of};

use kpbev_ffi::*;

/// (C type, size, alignment) of every struct of the API, as Rust lays it out. Three are
/// named by their tags: their names are also those of functions.
fn rust_layouts() -> Vec<(&'static str, usize, usize)> {
    vec![
        ("kpbev_capacities", size_of::<kpbev_capacities>(), align_of::<kpbev_capacities>()),
        ("kpbev_pose", size_of::<kpbev_pose>(), align_of::<kpbev_pose>()),
        ("kpbev_radar_point", size_of::<kpbev_radar_point>(), align_of::<kpbev_radar_point>()),
        ("kpbev_detection", size_of::<kpbev_detection>(), align_of::<kpbev_detection>()),
        ("struct kpbev_frame_stats", size_of::<kpbev_frame_stats>(), align_of::<kpbev_frame_stats>()),
        ("struct kpbev_stage_times", size_of::<kpbev_stage_times>(), align_of::<kpbev_stage_times>()),
        ("struct kpbev_model_info", size_of::<kpbev_model_info>(), align_of::<kpbev_model_info>()),
    ]
}

#[test]
fn sizes_and_alignments() {
    let expected = [
        ("kpbev_capacities", 16, 4),
        ("kpbev_pose", 56, 8),
        ("kpbev_radar_point", 16, 4),
        ("kpbev_detection", 28, 4),
        ("struct kpbev_frame_stats", 56, 4),
        ("struct kpbev_stage_times", 80, 8),
        ("struct kpbev_model_info", 148, 4),
    ];
    assert_eq!(rust_layouts(), expected.to_vec());
    assert_eq!(size_of::<kpbev_status>(), 4);
    assert_eq!(size_of::<kpbev_radar_point>(), size_of::<kpbev_core::RadarPoint>());
}

#[test]
fn header_asserts_the_same_layouts() {
    let h = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/../include/kpbev.h")).unwrap();
    for (name, size, align) in rust_layouts() {
        let s = format!("KPBEV_STATIC_ASSERT(sizeof({name}) == {size}, ");
        let a = format!("KPBEV_STATIC_ASSERT(KPBEV_ALIGNOF({name}) == {align}, ");
        assert!(h.contains(&s), "header lacks {s:?}");
        assert!(h.contains(&a), "header lacks {a:?}");
    }
    assert!(h.contains("KPBEV_STATIC_ASSERT(sizeof(kpbev_status) == 4, "));
}

#[test]
fn version_constants_match_the_crate() {
    let v = kpbev_version();
    assert_eq!(v >> 16, KPBEV_VERSION_MAJOR);
    assert_eq!((v >> 8) & 0xff, KPBEV_VERSION_MINOR);
    assert_eq!(v & 0xff, KPBEV_VERSION_PATCH);
    assert_eq!(KPBEV_VERSION_MAJOR.to_string(), env!("CARGO_PKG_VERSION_MAJOR"));
    assert_eq!(KPBEV_VERSION_MINOR.to_string(), env!("CARGO_PKG_VERSION_MINOR"));
    assert_eq!(KPBEV_VERSION_PATCH.to_string(), env!("CARGO_PKG_VERSION_PATCH"));
    assert_eq!(KPBEV_MAX_SCALES, kpbev_core::internal::model::config::MAX_SCALES);
    assert_eq!(KPBEV_MAX_CLASSES, kpbev_core::internal::model::config::MAX_CLASSES);
    assert_eq!(KPBEV_MAX_DETECTIONS, kpbev_core::internal::model::config::MAX_DETECTIONS_LIMIT);
}
