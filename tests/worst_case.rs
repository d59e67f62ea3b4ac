//! The worst-case frames (`kpbev::worst_case`, `kpbev bench --worst-case`) fill what they
//! claim to fill: every point used, every point an anchor at scale 0, every cell of the coarser
//! scales occupied where there are points enough, full neighbour lists when packed, and the
//! crafted head maps keep `max_detections` boxes; the bench report carries the bound.

use crate::common::*;
use kpbev::worst_case::{decode_worst, frame, Layout};
use kpbev_core::{Capacities, Pose};

#[test]
fn worst_case_frames_fill_the_capacities() {
    // 2 sensors × 2 sweeps × 1200 points = 4800 points on the reduced 96 × 96 grid.
    let caps = Capacities { max_sensors: 2, sweeps_per_sensor: 2, max_points_per_sweep: 1200, max_detections: 300 };
    let n = 4800u32;
    for (preset, model) in reduced_models() {
        let mut det = detector(model, &caps);
        let cfg = *det.config();
        let mut out = out_buf(&caps);
        for layout in Layout::ALL {
            let f = frame(&cfg, &caps, layout);
            assert_eq!(f.sweeps.len(), 4);
            det.reset().unwrap();
            for s in &f.sweeps {
                assert_eq!(s.points.len(), 1200);
                det.push_sweep(s.sensor, s.timestamp_us, &s.sensor_to_ego(), &Pose::IDENTITY, &s.radar_points())
                    .unwrap();
            }
            det.detect(f.timestamp_us, &Pose::IDENTITY, &mut out).unwrap();
            let st = *det.stats();
            let name = format!("{} {layout:?}", preset.name());
            assert_eq!((st.sweeps_used, st.points_in, st.points_used), (4, n, n), "{name}");
            assert_eq!(st.anchors[0], n, "{name}: every point in a cell of its own");
            for i in 1..cfg.num_scales() {
                let cells = (cfg.grid.width(i) * cfg.grid.height(i)) as u32;
                if layout == Layout::Spread {
                    // 4800 points over 96 × 96 cells: every 2 × 2 block and coarser has one.
                    assert_eq!(st.anchors[i], cells, "{name}: scale {i}");
                } else {
                    assert!(st.anchors[i] < cells && st.anchors[i] >= n >> (2 * i), "{name}: scale {i}");
                }
            }
            if layout == Layout::Packed && cfg.preprocess.is_some() {
                // ρ = 2.5 m over 0.5 m cells holds ~78 cells: most searches hit max_neighbors.
                assert!(st.neighbor_lists_truncated >= n / 2, "{name}: {} truncated", st.neighbor_lists_truncated);
            }
        }
        let d = decode_worst(&cfg, &caps, 2);
        let plane = cfg.grid.width(cfg.head_stride_log2 as usize) * cfg.grid.height(cfg.head_stride_log2 as usize);
        assert_eq!(d.candidates as usize, cfg.num_classes as usize * plane, "{}", preset.name());
        assert_eq!(d.before_nms, cfg.pre_nms_top_k.min(d.candidates), "{}", preset.name());
        assert_eq!(d.kept, caps.max_detections.min(d.before_nms), "{}", preset.name());
        assert_eq!(d.ms.len(), 2);
    }
}

#[test]
fn the_worst_case_report_has_both_frames_and_the_bound() {
    let caps = Capacities { max_sensors: 1, sweeps_per_sensor: 2, max_points_per_sweep: 500, max_detections: 100 };
    let (preset, model) = &reduced_models()[5];
    // The typical frame: the packed worst case at half the points (any frame would do).
    let half = Capacities { max_points_per_sweep: 250, ..caps };
    let typical = frame(&reduced_config(*preset), &half, Layout::Packed);
    let input = kpbev::bench::Input { frames: vec![typical], caps };
    let o = kpbev::bench::Options {
        repeat: 1,
        backend: kpbev::bench::Backend::Cpu,
        two_threads: false,
        dense: false,
        worst_case: true,
    };
    let r = kpbev::bench::bench(model, &input, o).unwrap();
    assert!(r.starts_with("1 frames"), "{r}");
    assert!(r.contains("worst case, spread") && r.contains("worst case, packed"), "{r}");
    assert!(r.contains("100 kept"), "{r}");
    let bound: f64 = r
        .lines()
        .find_map(|l| l.strip_prefix("worst-case bound (one thread, sparse): "))
        .and_then(|l| l.split(' ').next())
        .and_then(|v| v.parse().ok())
        .expect("bound line");
    assert!(bound > 0.0, "{r}");
}
