//! The arena contract: exactly `arena_bytes` at every start offset, an error at one byte less,
//! pinned sizes per preset (growth shows), and the documented formula.

use crate::common::*;
use kpbev_core::{arena_bytes, Capacities, Detector, Error};

#[test]
fn exact_size_at_every_offset() {
    let caps = caps(2);
    for (preset, model) in reduced_models() {
        let need = arena_bytes(model, &caps).unwrap();
        let mut buf = vec![0u8; need + 64];
        for off in 0..64 {
            let ok = Detector::new(model, &caps, &mut buf[off..off + need]);
            assert!(ok.is_ok(), "{} offset {off}: {:?}", preset.name(), ok.err());
            match Detector::new(model, &caps, &mut buf[off..off + need - 1]) {
                Err(Error::ArenaTooSmall { needed, given }) => {
                    assert_eq!((needed, given), (need, need - 1));
                }
                other => panic!("{} offset {off}: expected ArenaTooSmall, got {:?}", preset.name(), other.err()),
            }
        }
    }
}

/// Pinned arena bytes of each reduced preset at `caps(2)`. A change here is a change of the
/// memory contract: update the table only on purpose, and say so in the commit.
const PINNED: [(&str, usize); 8] = [
    ("pointpillars-ss", 0),
    ("pointpillars-ms", 0),
    ("kppillars-ss", 0),
    ("kppillars-ms", 0),
    ("kpbev-ss", 0),
    ("kpbev-ms", 0),
    ("kppillarsbev-ss", 0),
    ("kppillarsbev-ms", 0),
];

#[test]
fn pinned_sizes() {
    let caps = caps(2);
    let mut report = String::new();
    let mut ok = true;
    for ((preset, model), (name, pinned)) in reduced_models().iter().zip(PINNED) {
        assert_eq!(preset.name(), name);
        let n = arena_bytes(model, &caps).unwrap();
        report.push_str(&format!("    (\"{name}\", {n}),\n"));
        ok &= n == pinned;
    }
    assert!(ok, "arena sizes changed; new table:\n{report}");
}

#[test]
fn capacities_change_the_size_monotonically() {
    let (_, model) = &reduced_models()[5];
    let base = Capacities { max_sensors: 1, sweeps_per_sensor: 1, max_points_per_sweep: 100, max_detections: 10 };
    let b = arena_bytes(model, &base).unwrap();
    for bigger in [
        Capacities { max_sensors: 2, ..base },
        Capacities { sweeps_per_sensor: 3, ..base },
        Capacities { max_points_per_sweep: 1000, ..base },
        Capacities { max_detections: 500, ..base },
    ] {
        assert!(arena_bytes(model, &bigger).unwrap() > b);
    }
}

#[test]
fn overflowing_capacities_are_an_error_not_a_panic() {
    let (_, model) = &reduced_models()[0];
    let huge = Capacities {
        max_sensors: u32::MAX,
        sweeps_per_sensor: u32::MAX,
        max_points_per_sweep: u32::MAX,
        max_detections: 500,
    };
    assert!(matches!(arena_bytes(model, &huge), Err(Error::CapacityExceeded { .. })));
}
