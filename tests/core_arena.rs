//! The arena contract: exactly `arena_bytes` at every start offset, an error at one byte less,
//! pinned sizes per preset (growth shows), the documented formula, and a pool whose buffers
//! alive at one step never overlap.

use crate::common::*;
use kpbev_core::internal::arena::Sizes;
use kpbev_core::internal::pool::{Buffer, Placement, DECODE, GRIDS, POINTS};
use kpbev_core::plan::{Input, Op, Plan, Slot};
use kpbev_core::{arena_bytes, Capacities, Detector, Error, WeightDtype};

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
    ("pointpillars-ss", 11884223),
    ("pointpillars-ms", 13202367),
    ("kppillars-ss", 43132607),
    ("kppillars-ms", 44499903),
    ("kpbev-ss", 22387775),
    ("kpbev-ms", 24496511),
    ("kppillarsbev-ss", 53636095),
    ("kppillarsbev-ms", 55794047),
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
    assert!(size <= 30 * 1024, "Detector is {size} bytes");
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
    ] {
        assert!(arena_bytes(model, &bigger).unwrap() > b, "{bigger:?}");
    }
    // Decoding's scratch grows with the boxes, but may fit memory the CNN no longer uses.
    assert!(arena_bytes(model, &Capacities { max_detections: 500, ..base }).unwrap() >= b);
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
    let decode = pad(cfg.num_classes as usize * hp * 8)
        + pad(cfg.pre_nms_top_k as usize * 5 * 4)
        + pad(caps.max_detections as usize * 4);
    // The pool's fixed buffers are what the formula says; its size is the placement's.
    let plan = Plan::new(cfg).unwrap();
    let place = placement(cfg, caps, f16);
    let bytes = |id: usize| place.placed()[id].bytes as usize;
    assert_eq!(bytes(POINTS), point_phase, "point scratch");
    assert_eq!(bytes(DECODE), decode, "decoding's scratch");
    for (i, &id) in GRIDS.iter().enumerate().take(scales) {
        assert_eq!(bytes(id), rc * plane(i) * e, "grid {i}");
    }
    // Every CNN slot's marks: a byte per cell (its mask) and a float per channel (its background).
    let marks: usize = Slot::ALL
        .iter()
        .map(|&slot| plan.slot(slot))
        .map(|m| if m.len == 0 { 0 } else { pad(m.cells) + pad(m.channels * 4) })
        .sum();
    let mut total = pad(s * r * 16 * 8) + pad(s * 3 * 8) + pad(s * r * p * 16) + pad(w * e) + pad(b * 4);
    for i in 0..scales {
        total += pad(plane(i));
    }
    total + marks + place.pool_bytes() + 63
}

fn placement(cfg: &kpbev_core::Config, caps: &Capacities, f16: bool) -> Placement {
    let dtype = if f16 { WeightDtype::F16 } else { WeightDtype::F32 };
    Sizes::new(cfg, &Plan::new(cfg).unwrap(), caps, dtype).unwrap().place
}

/// What op `k` reads and writes, and how many bytes of each from the start (a grid: 0, its
/// size is checked by the formula).
fn extents(op: &Op) -> [(Option<Slot>, usize); 2] {
    match *op {
        Op::Conv(c) => {
            let src = match c.src {
                Input::Grid(_) => (None, 0),
                Input::Slot(s) => (Some(s), 4 * c.c_in * c.h * c.w),
            };
            [src, (Some(c.dst), 4 * c.c_out * c.out_cells)]
        }
        Op::Copy { src, dst, channels, cells } => {
            [(Some(src), 4 * channels * cells), (Some(dst), 4 * channels * cells)]
        }
        Op::Concat { dst, at, channels, cells, .. } => [(None, 0), (Some(dst), 4 * (at + channels) * cells)],
        Op::Upsample { src, dst, channels, h, w } => {
            [(Some(src), 4 * channels * h * w), (Some(dst), 16 * channels * h * w)]
        }
        Op::Extract { src, from, dst, to, len } => [(Some(src), 4 * (from + len)), (Some(dst), 4 * (to + len))],
    }
}

#[test]
fn the_pool_keeps_live_buffers_apart() {
    let caps5 = Capacities { max_sensors: 5, sweeps_per_sensor: 5, max_points_per_sweep: 200, max_detections: 500 };
    for (p, _) in reduced_models() {
        for cfg in [
            reduced_config(*p),
            kpbev::model_file::preset_config(*p, kpbev_core::GridKind::Nuscenes, kpbev_core::Size::Paper),
            kpbev::model_file::preset_config(*p, kpbev_core::GridKind::Astyx, kpbev_core::Size::Compact),
        ] {
            for f16 in [false, true] {
                let place = placement(&cfg, &caps5, f16);
                let plan = Plan::new(&cfg).unwrap();
                let bufs = place.placed();
                let end = |b: &kpbev_core::internal::pool::Placed| b.start as usize + b.bytes as usize;
                // Any two buffers alive at a common step are disjoint, and all inside the pool.
                for (i, a) in bufs.iter().enumerate() {
                    assert_eq!(a.start % 64, 0);
                    assert!(end(a) <= place.pool_bytes());
                    for b in &bufs[i + 1..] {
                        let meet = a.first <= b.last && b.first <= a.last;
                        let apart = end(a) <= b.start as usize || end(b) <= a.start as usize;
                        assert!(!meet || a.bytes == 0 || b.bytes == 0 || apart, "{}: {a:?} and {b:?}", p.name());
                    }
                }
                // Every op's operands are alive at its step and hold what it touches; a grid it
                // reads is the grid of its scale.
                for (k, op) in plan.ops().iter().enumerate() {
                    let step = (k + 1) as u16;
                    let ids = place.operands(k).unwrap();
                    for ((slot, need), id) in extents(op).into_iter().zip(ids) {
                        let b = &bufs[id];
                        assert!(b.first <= step && step <= b.last, "{} op {k}: {b:?} not alive", p.name());
                        match slot {
                            Some(s) => assert_eq!(b.what, Buffer::Slot(s), "{} op {k}", p.name()),
                            None => assert!(matches!(b.what, Buffer::Grid(_)), "{} op {k}", p.name()),
                        }
                        assert!(b.bytes as usize >= need, "{} op {k}: {b:?} holds less than {need}", p.name());
                    }
                }
                // No placement can use less than the most bytes alive at one step.
                assert!(place.pool_bytes() >= place.peak_bytes());
            }
        }
    }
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
