//! Hand-worked cases (issue 3, item 5): each stage on a case small enough to compute by hand,
//! written once as data in `tests/hand/*.json` (with its derivation) and checked here against
//! the core and in `train/tests/test_hand.py` against the PyTorch reference.

use std::path::PathBuf;

use kpbev_core::internal::grid::anchors::{build_anchors, Anchors};
use kpbev_core::internal::grid::hash::{slots_for, CellTable};
use kpbev_core::internal::grid::neighbors::RadiusIndex;
use kpbev_core::internal::model::config::Grid;
use kpbev_core::internal::model::weights::Packed;
use kpbev_core::internal::nn::conv::{Call, ConvKernel, ConvShape};
use kpbev_core::internal::nn::dispatch::Auto;
use kpbev_core::internal::point::kpconv::{kpconv_at, Rows};
use kpbev_core::internal::post::decode::{decode, DecodeBuffers};
use kpbev_core::internal::post::iou::{rotated_iou, BevBox};
use kpbev_core::internal::post::nms::{nms, Candidate};
use kpbev_core::internal::render::kpbev::{render_kpbev, KpbevBuffers, KpbevLayers};
use kpbev_core::internal::render::pillars::render_pillars;
use kpbev_core::{Config, Detection, FrameStats, GridKind, Preset, Size};
use serde_json::Value;

const TOL: f32 = 1e-5;

fn case(name: &str) -> Value {
    let p = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/hand").join(name);
    serde_json::from_str(&std::fs::read_to_string(&p).unwrap_or_else(|e| panic!("{}: {e}", p.display()))).unwrap()
}

/// All numbers of a (nested) JSON array, flattened in order.
fn flat(v: &Value) -> Vec<f32> {
    match v {
        Value::Array(a) => a.iter().flat_map(flat).collect(),
        Value::Number(n) => vec![n.as_f64().unwrap() as f32],
        Value::Bool(b) => vec![*b as u8 as f32],
        _ => panic!("not a number: {v}"),
    }
}

fn close(got: &[f32], want: &[f32], what: &str) {
    assert_eq!(got.len(), want.len(), "{what}: length");
    for (i, (g, w)) in got.iter().zip(want.iter()).enumerate() {
        assert!((g - w).abs() <= TOL, "{what}[{i}]: {g} vs hand-worked {w} (all: {got:?})");
    }
}

fn grid(v: &Value) -> Grid {
    let f = |k: &str| v[k].as_f64().unwrap() as f32;
    Grid { x_min: f("x_min"), x_max: f("x_max"), y_min: f("y_min"), y_max: f("y_max"), cell: f("cell") }
}

/// A radius index over `pos` (the buffers are leaked: tests only).
fn index(pos: &[f32], radius: f32) -> RadiusIndex<'static> {
    let n = pos.len() / 2;
    let bufs = Box::leak(Box::new(crate::common::IndexBufs::new(n)));
    RadiusIndex::build(bufs.buffers(), pos, n, [-100.0, -100.0], radius)
}

#[test]
fn hand_kpconv_and_neighbours() {
    let c = case("kpconv.json");
    let pos = flat(&c["points"]);
    let feat = flat(&c["features"]);
    let q = flat(&c["query"]);
    let q = [q[0], q[1]];
    let idx = index(&pos, c["radius"].as_f64().unwrap() as f32);
    let cap = c["cap"].as_u64().unwrap() as usize;
    let mut cand = vec![0u64; pos.len() / 2];
    let mut nb = vec![0u32; cap];
    let (k, _) = idx.query(&pos, q, &mut cand, &mut nb);
    let want_nb: Vec<u32> = flat(&c["expected_neighbors"]).iter().map(|&v| v as u32).collect();
    assert_eq!(&nb[..k], &want_nb[..], "neighbours");
    let kp = flat(&c["kernel_points"]);
    let w = flat(&c["weight_k_cin_cout"]);
    let bias = flat(&c["bias"]);
    let (c_in, c_out) = (2, 2);
    let layer = Packed { w: &w, bias: &bias, kernel_points: &kp, c_in, c_out };
    let mut acc = vec![0f32; (kp.len() / 2) * c_in + c_out];
    let mut out = vec![0f32; c_out];
    let rows = Rows { data: &feat, stride: c_in, offset: 0, channels: c_in };
    kpconv_at(q, &nb[..k], &pos, rows, &layer, c["rho_k"].as_f64().unwrap() as f32, &mut acc, &mut out);
    close(&out, &flat(&c["expected"]), "kpconv");
}

/// Anchors of a hand case at scale 0: (cells, counts, centroids, point anchors).
fn anchors_of(g: &Grid, pos: &[f32]) -> (Vec<u32>, Vec<u32>, Vec<f32>, Vec<u32>) {
    let n = pos.len() / 2;
    let s = slots_for(n);
    let (mut k, mut v) = (vec![0u64; s], vec![0u32; s]);
    let mut table = CellTable::new(&mut k, &mut v);
    let (mut cell, mut count, mut centroid) = (vec![0u32; n], vec![0u32; n], vec![0f32; 2 * n]);
    let mut a = Anchors { cell: &mut cell, count: &mut count, centroid: &mut centroid, len: 0 };
    let mut pa = vec![0u32; n];
    build_anchors(g, 0, pos, n, &mut table, &mut a, &mut pa).expect("anchors");
    let len = a.len;
    (cell[..len].to_vec(), count[..len].to_vec(), centroid[..2 * len].to_vec(), pa)
}

/// A Linear's `[c_out, c_in]` weights as the core packs them: `[c_in, c_out]`.
fn linear_packed(w: &[f32], c_out: usize) -> Vec<f32> {
    let c_in = w.len() / c_out;
    (0..w.len()).map(|i| w[(i % c_out) * c_in + i / c_out]).collect()
}

#[test]
fn hand_pillars_renderer() {
    let c = case("pillars.json");
    let g = grid(&c["grid"]);
    let pos = flat(&c["points"]);
    let feat = flat(&c["features"]);
    let (cells, counts, centroids, pa) = anchors_of(&g, &pos);
    let want_cells: Vec<u32> = flat(&c["expected_cells"]).iter().map(|&v| v as u32).collect();
    assert_eq!(cells, want_cells);
    let want_counts: Vec<u32> = flat(&c["expected_counts"]).iter().map(|&v| v as u32).collect();
    assert_eq!(counts, want_counts);
    close(&centroids, &flat(&c["expected_centroids"]), "centroids");
    let (mut cell, mut count, mut centroid) = (cells.clone(), counts.clone(), centroids.clone());
    let anchors = Anchors { cell: &mut cell, count: &mut count, centroid: &mut centroid, len: cells.len() };
    let bias = flat(&c["bias"]);
    let c_out = bias.len();
    let w = linear_packed(&flat(&c["weight"]), c_out);
    let layer = Packed { w: &w, bias: &bias, kernel_points: &[], c_in: 5, c_out };
    let mut input = vec![0f32; 8];
    let mut out = vec![0f32; c_out];
    let mut rows = vec![0f32; cells.len() * c_out];
    let f = Rows { data: &feat, stride: 1, offset: 0, channels: 1 };
    render_pillars(&g, 0, &pos, f, &anchors, &pa, &layer, &mut input, &mut out, &mut rows).expect("render_pillars");
    close(&rows, &flat(&c["expected_rows"]), "pillars rows");
}

#[test]
fn hand_kpbev_renderer() {
    let c = case("kpbev.json");
    let g = grid(&c["grid"]);
    let pos = flat(&c["points"]);
    let feat = flat(&c["features"]);
    let (cells, counts, centroids, pa) = anchors_of(&g, &pos);
    let want_cells: Vec<u32> = flat(&c["expected_cells"]).iter().map(|&v| v as u32).collect();
    assert_eq!(cells, want_cells);
    let (mut cell, mut count, mut centroid) = (cells.clone(), counts, centroids);
    let anchors = Anchors { cell: &mut cell, count: &mut count, centroid: &mut centroid, len: cells.len() };
    let (l1, kw, l2, kp) = (
        linear_packed(&flat(&c["linear1"]), 2),
        flat(&c["kpconv_k_cin_cout"]),
        linear_packed(&flat(&c["linear2"]), 1),
        flat(&c["kernel_points"]),
    );
    let (z2, z1) = ([0f32; 2], [0f32; 1]);
    let layers = KpbevLayers {
        linear1: Packed { w: &l1, bias: &z2, kernel_points: &[], c_in: 8, c_out: 2 },
        kpconv: Packed { w: &kw, bias: &z1, kernel_points: &kp, c_in: 2, c_out: 1 },
        linear2: Packed { w: &l2, bias: &z1, kernel_points: &[], c_in: 1, c_out: 1 },
    };
    let n = pos.len() / 2;
    let idx = index(&pos, c["rho"].as_f64().unwrap() as f32);
    let mnb = c["max_neighbors"].as_u64().unwrap() as usize;
    let (mut point_feat, mut anchor_feat) = (vec![0f32; n * 2], vec![0f32; cells.len()]);
    let mut sb = crate::common::ScratchBufs::new(8, 2, n, mnb, 16);
    let f = Rows { data: &feat, stride: 1, offset: 0, channels: 1 };
    let buf = KpbevBuffers { point_feat: &mut point_feat, anchor_feat: &mut anchor_feat, scratch: sb.scratch() };
    render_kpbev(&g, 0, c["rho_k"].as_f64().unwrap() as f32, &pos, f, &anchors, &pa, &idx, &layers, buf, None);
    close(&point_feat, &flat(&c["expected_point_features"]), "kpbev point features");
    close(&anchor_feat, &flat(&c["expected_rows"]), "kpbev rows");
}

#[test]
fn hand_conv() {
    let c = case("conv.json");
    let x = flat(&c["input"]);
    let k = flat(&c["kernel"]);
    for (key, stride, side) in [("stride1", 1, 3), ("stride2", 2, 2)] {
        let s = &c[key];
        let bias = [s["bias"].as_f64().unwrap() as f32];
        let layer = Packed { w: &k, bias: &bias, kernel_points: &[], c_in: 1, c_out: 1 };
        let mut out = vec![0f32; side * side];
        let shape = ConvShape { h: 3, w: 3, k: 3, stride };
        assert!(Auto::conv(Call::dense(&x[..], shape, false, s["relu"].as_bool().unwrap()), &layer, &mut out));
        close(&out, &flat(&s["expected"]), key);
    }
}

#[test]
fn hand_decode() {
    let c = case("decode.json");
    let mut cfg = Config::preset(Preset::PointPillarsSs, GridKind::Astyx, Size::Compact);
    cfg.grid = grid(&c["grid"]);
    cfg.head_stride_log2 = (c["head_stride"].as_u64().unwrap() as u32).trailing_zeros();
    let (mean, std) = (flat(&c["reg_mean"]), flat(&c["reg_std"]));
    cfg.groups[0].reg_mean.copy_from_slice(&mean);
    cfg.groups[0].reg_std.copy_from_slice(&std);
    cfg.score_threshold = c["score_threshold"].as_f64().unwrap() as f32;
    cfg.nms_iou = c["nms_iou"].as_f64().unwrap() as f32;
    let (cls, reg) = (flat(&c["cls"]), flat(&c["reg"]));
    let (mut keys, mut boxes, mut keep) = (vec![0u64; cls.len()], vec![0f32; 5 * 1000], vec![0u32; 500]);
    let mut out = vec![Detection::default(); 500];
    let mut stats = FrameStats::default();
    let buf = DecodeBuffers { keys: &mut keys, boxes: &mut boxes, keep: &mut keep };
    let n = decode(&cfg, &cls, &reg, buf, &mut out, &mut stats);
    let got: Vec<f32> =
        out[..n].iter().flat_map(|d| [d.x, d.y, d.yaw, d.length, d.width, d.score, d.class_id as f32]).collect();
    close(&got, &flat(&c["expected_xy_yaw_length_width_score_class"]), "decoded boxes");
}

#[test]
fn hand_nms() {
    let c = case("nms.json");
    let b = flat(&c["boxes"]);
    let classes = flat(&c["classes"]);
    let bev: Vec<BevBox> =
        b.chunks_exact(5).map(|v| BevBox { x: v[0], y: v[1], yaw: v[2], length: v[3], width: v[4] }).collect();
    for p in c["expected_iou_pairs"].as_array().unwrap() {
        let p = flat(p);
        let iou = rotated_iou(&bev[p[0] as usize], &bev[p[1] as usize]);
        assert!((iou - p[2]).abs() <= TOL, "iou({}, {}) = {iou}, hand-worked {}", p[0], p[1], p[2]);
    }
    let n = bev.len();
    let cands: Vec<Candidate> = bev
        .iter()
        .zip(classes.iter())
        .enumerate()
        .map(|(i, (bb, &cl))| Candidate { bev: *bb, score: 1.0 - 0.1 * i as f32, class_id: cl as u32, cell: i as u32 })
        .collect();
    let mut keep = vec![0u32; n];
    let k = nms(&cands, c["iou_threshold"].as_f64().unwrap() as f32, &mut keep);
    let want: Vec<u32> = flat(&c["expected_keep"]).iter().map(|&v| v as u32).collect();
    assert_eq!(&keep[..k], &want[..]);
}
