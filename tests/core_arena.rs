//! The arena contract: exactly `arena_bytes` at every start offset, an error at one byte less,
//! pinned sizes per preset (growth shows), and the documented formula.

use crate::common::*;
use kpbev_core::plan::{Plan, Slot};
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
    ("pointpillars-ss", 11862719),
    ("pointpillars-ms", 13180095),
    ("kppillars-ss", 43111103),
    ("kppillars-ms", 44477631),
    ("kpbev-ss", 22366271),
    ("kpbev-ms", 24474239),
    ("kppillarsbev-ss", 53614591),
    ("kppillarsbev-ms", 55771775),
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

/// The detector value holds the network's plan in fixed lists (docs/safety.md, "Stack").
#[test]
fn the_detector_value_is_small() {
    let size = std::mem::size_of::<Detector<'static>>();
    assert!(size <= 26 * 1024, "Detector is {size} bytes");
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

/// `docs/safety.md`'s formula of `arena_bytes`, computed here from the config alone.
fn formula(cfg: &kpbev_core::Config, caps: &Capacities, f16: bool) -> usize {
    let pad = |b: usize| b.div_ceil(64) * 64;
    let e = if f16 { 2 } else { 4 };
    let (s, r, p) = (caps.max_sensors as usize, caps.sweeps_per_sensor as usize, caps.max_points_per_sweep as usize);
    let n = s * r * p;
    let g = &cfg.grid;
    let plane = |i: usize| g.width(i) * g.height(i);
    let rc = cfg.render_channels as usize;
    let scales = cfg.num_scales();
    // Weights: every `.weight` tensor; biases: one per output channel (+ 2 per kernel point).
    let (mut w, mut b) = (0usize, 0usize);
    kpbev_core::internal::model::for_each_tensor(&Plan::new(cfg).unwrap(), &mut |name, shape| {
        let name = name.as_str();
        if name.ends_with(".weight") && !name.ends_with(".bn.weight") {
            w += shape.iter().product::<usize>();
        }
        if name.ends_with(".bn.bias") || name.ends_with(".cls.bias") || name.ends_with(".reg.bias") {
            b += shape[0];
        }
        if name.ends_with(".kernel_points") {
            b += shape[0] * shape[1];
        }
        Ok(())
    })
    .unwrap();
    let slots = |k: usize| (2 * k).max(16).next_power_of_two();
    let cp = cfg.point_channels();
    let pre = cfg.preprocess.map_or(0, |p| p.channels as usize);
    let a0 = n.min(plane(0));
    let cmax = rc.max(pre).max(5);
    let k = cfg.kernel_points as usize;
    let kp = cfg.renderer == kpbev_core::Renderer::Kpbev;
    let point_phase = [
        2 * n * 4,
        n * cp * e,
        n * 4,
        slots(n) * 8,
        slots(n) * 4,
        (n + 1) * 4,
        n * 4,
        n * 4,
        n * 4,
        n * 8,
        cfg.max_neighbors as usize * 4,
        (k * cmax + cmax) * 4,
        n * pre * e,
        n * pre * e,
        slots(a0) * 8,
        slots(a0) * 4,
        a0 * 4,
        a0 * 4,
        2 * a0 * 4,
        if kp { n * rc * e } else { 0 },
        a0 * rc * e,
        (cp + 7).max(rc) * 4,
        rc * 4,
        rc * e,
        // The second thread's scratch: input, output, candidates, neighbours, accumulators.
        (cp + 7).max(rc) * 4,
        rc * 4,
        n * 8,
        cfg.max_neighbors as usize * 4,
        (k * cmax + cmax) * 4,
        rc * e,
    ]
    .iter()
    .map(|&x| pad(x))
    .sum::<usize>();
    let hp = plane(cfg.head_stride_log2 as usize);
    // Every CNN map is a slot of the plan, as large as its largest use there: values, a byte per
    // cell (its mask) and a float per channel (its background).
    let plan = Plan::new(cfg).unwrap();
    let mut cnn_bytes: usize = Slot::ALL
        .iter()
        .map(|&slot| plan.slot(slot))
        .map(|m| if m.len == 0 { 0 } else { pad(m.len * 4) + pad(m.cells) + pad(m.channels * 4) })
        .sum();
    cnn_bytes += pad(cfg.num_classes as usize * hp * 8)
        + pad(cfg.pre_nms_top_k as usize * 5 * 4)
        + pad(caps.max_detections as usize * 4);
    let mut total = pad(s * r * 16 * 8) + pad(s * 3 * 8) + pad(s * r * p * 16) + pad(w * e) + pad(b * 4);
    for i in 0..scales {
        total += pad(rc * plane(i) * e) + pad(plane(i));
    }
    total + point_phase.max(cnn_bytes) + 63
}

#[test]
fn arena_bytes_equals_the_documented_formula() {
    for (p, _) in reduced_models() {
        for dtype in [kpbev::model_file::Dtype::F32, kpbev::model_file::Dtype::F16] {
            for caps in [
                caps(1),
                caps(3),
                Capacities { max_sensors: 5, sweeps_per_sensor: 5, max_points_per_sweep: 125, max_detections: 500 },
            ] {
                for cfg in [
                    reduced_config(*p),
                    kpbev::model_file::preset_config(*p, kpbev_core::GridKind::Nuscenes, kpbev_core::Size::Paper),
                ] {
                    let m = model(&cfg, 2, dtype);
                    let f16 = dtype == kpbev::model_file::Dtype::F16;
                    assert_eq!(
                        arena_bytes(&m, &caps).unwrap(),
                        formula(&cfg, &caps, f16),
                        "{} {dtype:?} {caps:?}",
                        p.name()
                    );
                }
            }
        }
    }
}
