//! Golden parity (issue 3, item 6): the PyTorch reference (`train/kpbev_train/golden.py`) wrote,
//! for each of the eight presets (compact backbone, reduced Astyx grid, random weights rounded
//! to f16, one real Astyx frame), the model file and every stage's output to `tests/golden/`.
//! Here the core runs the same model on the same input, end to end and stage by stage (each
//! stage fed the reference's input, so that a fault shows in the stage that has it):
//! f32 max abs error <= 1e-4 * max(1, |ref|), same box count, centres within 1e-3 m, scores
//! within 1e-4; with the f16 weights (the f16 path) head maps within 1e-2 * max(1, |ref|).

use std::collections::HashMap;
use std::path::PathBuf;

use kpbev::model_file::{write_model, Dtype, Tensor};
use kpbev_core::internal::arena::{align_offset, carve_marks, Carver};
use kpbev_core::internal::frame::aggregate::aggregate;
use kpbev_core::internal::frame::sweeps::{SweepStore, META_WORDS, SENSOR_WORDS};
use kpbev_core::internal::grid::anchors::{build_anchors, Anchors};
use kpbev_core::internal::grid::hash::{slots_for, CellTable};
use kpbev_core::internal::grid::neighbors::RadiusIndex;
use kpbev_core::internal::model::config::STAGES;
use kpbev_core::internal::model::safetensors::SafeTensors;
use kpbev_core::internal::model::weights::{pack, weight_sizes, WeightCursor, Weights};
use kpbev_core::internal::nn::execute::execute;
use kpbev_core::internal::nn::maps::Maps;
use kpbev_core::internal::nn::sparse::{mark_nonzero, Exec};
use kpbev_core::internal::point::kpconv::Rows;
use kpbev_core::internal::point::preprocess::{preprocess, PreBuffers};
use kpbev_core::internal::pool::{cast, Buffer, Extents, Placement, Sharing, GRIDS};
use kpbev_core::internal::post::decode::{decode, DecodeBuffers};
use kpbev_core::internal::render::kpbev::{render_kpbev, KpbevBuffers, KpbevLayers};
use kpbev_core::internal::render::pillars::render_pillars;
use kpbev_core::plan::{dims, Part, Plan, Section, Slot, SlotSize, SLOTS};
use kpbev_core::{Capacities, Config, Detection, FrameStats, Pose, RadarPoint, Renderer};

use crate::common;

const PRESETS: [&str; 8] = [
    "pointpillars-ss",
    "pointpillars-ms",
    "kppillars-ss",
    "kppillars-ms",
    "kpbev-ss",
    "kpbev-ms",
    "kppillarsbev-ss",
    "kppillarsbev-ms",
];

fn golden_dir() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/golden")
}

/// A safetensors file read independently of the core's parser: name -> (shape, f32 values),
/// in file order, plus the metadata.
struct File {
    tensors: Vec<(String, Vec<usize>, Vec<f32>)>,
    meta: serde_json::Map<String, serde_json::Value>,
}

impl File {
    fn read(path: &std::path::Path) -> File {
        let bytes = std::fs::read(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        let n = u64::from_le_bytes(bytes[..8].try_into().unwrap()) as usize;
        let header: serde_json::Map<String, serde_json::Value> = serde_json::from_slice(&bytes[8..8 + n]).unwrap();
        let base = 8 + n;
        let mut tensors = Vec::new();
        let mut meta = serde_json::Map::new();
        for (k, v) in &header {
            if k == "__metadata__" {
                meta = v.as_object().cloned().unwrap_or_default();
                continue;
            }
            let shape: Vec<usize> =
                v["shape"].as_array().unwrap().iter().map(|d| d.as_u64().unwrap() as usize).collect();
            let off: Vec<usize> =
                v["data_offsets"].as_array().unwrap().iter().map(|d| d.as_u64().unwrap() as usize).collect();
            let raw = &bytes[base + off[0]..base + off[1]];
            let values: Vec<f32> = match v["dtype"].as_str().unwrap() {
                "F32" => raw.chunks_exact(4).map(|c| f32::from_le_bytes(c.try_into().unwrap())).collect(),
                "F16" => {
                    raw.chunks_exact(2).map(|c| half::f16::from_le_bytes(c.try_into().unwrap()).to_f32()).collect()
                }
                d => panic!("{k}: dtype {d}"),
            };
            tensors.push((k.clone(), shape, values));
        }
        // serde_json's map is sorted by name; file order is by offset.
        tensors.sort_by_key(|(k, _, _)| header[k]["data_offsets"][0].as_u64().unwrap());
        File { tensors, meta }
    }

    fn map(&self) -> HashMap<&str, &[f32]> {
        self.tensors.iter().map(|(k, _, v)| (k.as_str(), v.as_slice())).collect()
    }
}

/// Max abs error and max scaled error `|a - r| / max(1, |r|)` of `got` against `want`.
#[derive(Default, Clone, Copy)]
struct Err {
    abs: f64,
    scaled: f64,
}

fn compare(got: &[f32], want: &[f32]) -> Err {
    assert_eq!(got.len(), want.len(), "length");
    let mut e = Err::default();
    for (&g, &w) in got.iter().zip(want.iter()) {
        let d = (g as f64 - w as f64).abs();
        let d = if d.is_nan() { f64::INFINITY } else { d };
        e.abs = e.abs.max(d);
        e.scaled = e.scaled.max(d / (w as f64).abs().max(1.0));
    }
    e
}

struct Report {
    preset: &'static str,
    rows: Vec<(String, Err, f64)>,
    failures: Vec<String>,
}

impl Report {
    fn check(&mut self, stage: &str, got: &[f32], want: &[f32], tol: f64) {
        let e = compare(got, want);
        if e.scaled > tol {
            self.failures.push(format!(
                "{} {stage}: max scaled error {:.3e} > {tol:e} (max abs {:.3e})",
                self.preset, e.scaled, e.abs
            ));
        }
        self.rows.push((stage.to_string(), e, tol));
    }
    fn fail(&mut self, what: String) {
        self.failures.push(format!("{} {what}", self.preset));
    }
}

fn f32_model(cfg: &Config, f: &File) -> Vec<u8> {
    let tensors: Vec<Tensor> = f.tensors.iter().map(|(k, s, v)| (k.clone(), s.clone(), v.clone())).collect();
    write_model(cfg, &tensors, Dtype::F32)
}

fn boxes_of(d: &[Detection]) -> Vec<f32> {
    d.iter().flat_map(|d| [d.x, d.y, d.yaw, d.length, d.width, d.score, d.class_id as f32]).collect()
}

/// Boxes: same count, same classes, centres within 1e-3 m, scores within 1e-4, sizes within 1e-3
/// relative, yaw within 1e-3 rad (mod 2π). Boxes are ranked by score, so two whose scores are
/// equal in one implementation and an ulp apart in the other may swap places: each box matches
/// the first unmatched reference box within the score tolerance that agrees in everything else.
fn check_boxes(r: &mut Report, what: &str, got: &[f32], want: &[f32]) {
    let (ng, nw) = (got.len() / 7, want.len() / 7);
    if ng != nw {
        r.fail(format!("{what}: {ng} boxes, reference {nw}"));
    }
    // centre, score, size, yaw differences of a box and a reference box.
    let diff = |g: &[f32], w: &[f32]| {
        let centre = ((g[0] - w[0]) as f64).hypot((g[1] - w[1]) as f64);
        let score = ((g[5] - w[5]) as f64).abs();
        let size = (((g[3] - w[3]) / w[3]) as f64).abs().max((((g[4] - w[4]) / w[4]) as f64).abs());
        let dyaw = (g[2] as f64 - w[2] as f64).rem_euclid(std::f64::consts::TAU);
        [centre, score, size, dyaw.min(std::f64::consts::TAU - dyaw)]
    };
    let ok = |d: [f64; 4], g: &[f32], w: &[f32]| {
        d[0] <= 1e-3 && d[1] <= 1e-4 && d[2] <= 1e-3 && d[3] <= 1e-3 && g[6] == w[6]
    };
    let reference: Vec<&[f32]> = want.chunks_exact(7).collect();
    let mut used = vec![false; reference.len()];
    let mut worst = [0.0f64; 4];
    for (i, g) in got.chunks_exact(7).enumerate() {
        let found = (0..reference.len())
            .filter(|&j| !used[j] && ((g[5] - reference[j][5]) as f64).abs() <= 1e-4)
            .find(|&j| ok(diff(g, reference[j]), g, reference[j]));
        let Some(j) = found else {
            let w = reference.get(i).copied().unwrap_or(&[]);
            r.fail(format!("{what}: box {i} {g:?} vs reference {w:?}"));
            break;
        };
        used[j] = true;
        let d = diff(g, reference[j]);
        worst = [worst[0].max(d[0]), worst[1].max(d[1]), worst[2].max(d[2]), worst[3].max(d[3])];
    }
    r.rows.push((format!("{what} ({ng} boxes; centre/score/size/yaw)"), Err { abs: worst[0], scaled: worst[1] }, 0.0));
    r.rows.push((format!("{what} sizes, yaw"), Err { abs: worst[2], scaled: worst[3] }, 0.0));
}

fn caps() -> Capacities {
    Capacities { max_sensors: 1, sweeps_per_sensor: 1, max_points_per_sweep: 10_000, max_detections: 500 }
}

/// End to end through `Detector`: head maps and boxes.
fn end_to_end(r: &mut Report, model: &[u8], g: &HashMap<&str, &[f32]>, pts: &[RadarPoint], f16: bool) {
    let caps = caps();
    let mut det = common::detector(model, &caps);
    det.push_sweep(0, 0, &Pose::IDENTITY, &Pose::IDENTITY, pts).expect("push_sweep");
    let mut out = common::out_buf(&caps);
    let n = det.detect(0, &Pose::IDENTITY, &mut out).expect("detect");
    let got = boxes_of(&out[..n]);
    let (cls, reg) = det.head_maps().expect("head maps");
    let (cls, reg) = (cls[..g["heads.cls"].len()].to_vec(), reg[..g["heads.reg"].len()].to_vec());
    if f16 {
        r.check("f16 detect: heads.cls", &cls, g["heads.cls"], 1e-2);
        r.check("f16 detect: heads.reg", &reg, g["heads.reg"], 1e-2);
    } else {
        r.check("detect: heads.cls", &cls, g["heads.cls"], 1e-4);
        r.check("detect: heads.reg", &reg, g["heads.reg"], 1e-4);
        check_boxes(r, "detect: boxes", &got, g["boxes"]);
        if n < 20 {
            r.fail(format!("only {n} boxes (the golden frame must give at least 20)"));
        }
    }
}

/// Every stage through the core's public stage functions, each fed the reference's input.
fn stage_by_stage(r: &mut Report, cfg: &Config, model: &[u8], g: &HashMap<&str, &[f32]>, pts: &[RadarPoint]) {
    let st = SafeTensors::parse(model).expect("parse");
    let plan = Plan::new(cfg).expect("plan");
    let sizes = weight_sizes(&plan).expect("sizes");
    let (mut w, mut b) = (vec![0f32; sizes.weights], vec![0f32; sizes.biases]);
    pack(cfg, &plan, &st, &mut w, &mut b).expect("pack");
    let mut wc = WeightCursor::new(&plan, Weights::new(&w, &b));

    // Aggregation (the frame is the dataset's: it is not stored in the golden files).
    let per_sweep = pts.len();
    let (mut meta, mut sens, mut store_pts) =
        (vec![0u64; META_WORDS], vec![0u64; SENSOR_WORDS], vec![0f32; 4 * per_sweep]);
    let mut store = SweepStore { meta: &mut meta, sensors: &mut sens, points: &mut store_pts, rings: 1, per_sweep };
    store.push(0, 0, &Pose::IDENTITY, &Pose::IDENTITY, pts);
    let (mut pos, mut feat5) = (vec![0f32; 2 * per_sweep], vec![0f32; 5 * per_sweep]);
    let mut stats = FrameStats::default();
    let n = aggregate(&store, 1, cfg, 0, &Pose::IDENTITY, &mut pos, &mut feat5, 5, &mut stats);
    pos.truncate(2 * n);
    feat5.truncate(5 * n);

    // Preprocessing, on the reference's normalised features.
    let cp = cfg.point_channels();
    let k = cfg.kernel_points as usize;
    let mnb = cfg.max_neighbors as usize;
    let slots = slots_for(n);
    let mut feat = vec![0f32; n * cp];
    for (i, row) in feat5.chunks_exact(5).enumerate() {
        feat[i * cp..i * cp + 5].copy_from_slice(row);
    }
    let mut index_bufs = common::IndexBufs::new(n);
    let origin = [cfg.grid.x_min, cfg.grid.y_min];
    let rc = cfg.render_channels as usize;
    // One scratch for preprocessing (which needs only its neighbour query and accumulators)
    // and the renderers.
    let mut sb = common::ScratchBufs::new((cp + 7).max(rc), rc, n, mnb, k * cp.max(rc).max(64) + 1024);
    if let Some(pre) = cfg.preprocess {
        let index = RadiusIndex::build(index_bufs.buffers(), &pos, n, origin, pre.rho);
        let c = pre.channels as usize;
        let (mut ping, mut pong) = (vec![0f32; n * c], vec![0f32; n * c]);
        let buf = PreBuffers { ping: &mut ping, pong: &mut pong, scratch: sb.scratch() };
        preprocess(&pre, &index, &pos, n, &mut feat, cp, &mut wc, buf, None).expect("preprocess");
        r.check("preprocess", &feat, g["points.out"], 1e-4);
    }

    // Anchors and renderers, on the reference's point features (or the raw ones without
    // preprocessing).
    let feat = match g.get("points.out") {
        Some(v) => v.to_vec(),
        None => feat,
    };
    let rows = Rows { data: &feat, stride: cp, offset: 0, channels: cp };
    let mut grids: Vec<Vec<f32>> = Vec::new();
    for i in 0..cfg.num_scales() {
        let (mut tk, mut tv) = (vec![0u64; slots], vec![0u32; slots]);
        let mut table = CellTable::new(&mut tk, &mut tv);
        let (mut cell, mut count, mut centroid) = (vec![0u32; n], vec![0u32; n], vec![0f32; 2 * n]);
        let mut anchors = Anchors { cell: &mut cell, count: &mut count, centroid: &mut centroid, len: 0 };
        let mut pa = vec![0u32; n];
        build_anchors(&cfg.grid, i, &pos, n, &mut table, &mut anchors, &mut pa).expect("anchors");
        let a = anchors.len;
        let want_cells = g[format!("anchors.{i}.cell").as_str()];
        let cells: Vec<f32> = anchors.cell[..a].iter().map(|&c| c as f32).collect();
        if cells != want_cells {
            r.fail(format!("anchors.{i}: cells differ ({a} vs {} anchors)", want_cells.len()));
            return;
        }
        let counts: Vec<f32> = anchors.count[..a].iter().map(|&c| c as f32).collect();
        r.check(&format!("anchors.{i}.count"), &counts, g[format!("anchors.{i}.count").as_str()], 0.0);
        r.check(
            &format!("anchors.{i}.centroid"),
            &anchors.centroid[..2 * a],
            g[format!("anchors.{i}.centroid").as_str()],
            1e-4,
        );
        let mut anchor_feat = vec![0f32; a * rc];
        match cfg.renderer {
            Renderer::PointPillars => {
                let layer = wc.take(Part::PillarsLinear { scale: i as u8 }, cp + 4, rc).expect("linear");
                let s = sb.scratch();
                render_pillars(&cfg.grid, i, &pos, rows, &anchors, &pa, &layer, s.input, s.out, &mut anchor_feat)
                    .expect("render_pillars");
            }
            Renderer::Kpbev => {
                let layers = KpbevLayers {
                    linear1: wc.take(Part::KpbevLinear1 { scale: i as u8 }, cp + 7, rc).expect("linear1"),
                    kpconv: wc.take(Part::KpbevKpConv { scale: i as u8 }, rc, rc).expect("kpconv"),
                    linear2: wc.take(Part::KpbevLinear2 { scale: i as u8 }, rc, rc).expect("linear2"),
                };
                let (rho, rho_k) = cfg.kpbev_radius(i);
                let index = RadiusIndex::build(index_bufs.buffers(), &pos, n, origin, rho);
                let mut point_feat = vec![0f32; n * rc];
                let buf =
                    KpbevBuffers { point_feat: &mut point_feat, anchor_feat: &mut anchor_feat, scratch: sb.scratch() };
                render_kpbev(&cfg.grid, i, rho_k, &pos, rows, &anchors, &pa, &index, &layers, buf, None);
            }
        }
        let want = g[format!("render.{i}").as_str()];
        r.check(&format!("render.{i}"), &anchor_feat, want, 1e-4);
        // The reference grid: its anchor rows scattered (empty cells 0).
        let (h, w) = (cfg.grid.height(i), cfg.grid.width(i));
        let mut grid = vec![0f32; rc * h * w];
        for (row, &c) in want.chunks_exact(rc).zip(want_cells.iter()) {
            for (ch, v) in row.iter().enumerate() {
                grid[ch * h * w + c as usize] = *v;
            }
        }
        grids.push(grid);
    }

    // The CNN through the plan's executor, section by section, each fed the reference's input:
    // the backbone on the reference's grids (sparse, masks from the grids' nonzero cells, so
    // the golden files also check the sparse path), the FPN on the reference's stage outputs
    // and the heads on the reference's FPN output (both dense).
    let weights = Weights::new(&w, &b);
    let slots: [SlotSize; SLOTS] = std::array::from_fn(|i| plan.slot(Slot::ALL[i]));
    // Every buffer its own bytes (no sharing), so a slot can still be read after its section.
    let mut grid_bytes = [0; 4];
    for (gb, g) in grid_bytes.iter_mut().zip(&grids) {
        *gb = g.len() * 4;
    }
    let ext = Extents { points: 0, grids: grid_bytes, decode: 0, heads: [slots[0].len * 4, slots[1].len * 4] };
    let place = Placement::new(&plan, &ext, Sharing::None).expect("placement");
    let mut dry = Carver::dry();
    carve_marks(&mut dry, &slots).expect("carve");
    let mut raw = vec![0u8; dry.used() + place.pool_bytes() + 64];
    let off = align_offset(&raw);
    let mut carver = Carver::new(&mut raw[off..]);
    let mut marks = carve_marks(&mut carver, &slots).expect("carve");
    let pool = carver.take::<u8>(place.pool_bytes()).expect("carve");
    for (g, &id) in grids.iter().zip(GRIDS.iter()) {
        let [x] = place.split(&mut *pool, [id]).expect("grid");
        cast::<f32>(x).expect("grid").copy_from_slice(g);
    }
    let masks: Vec<Vec<u8>> = (0..grids.len())
        .map(|i| {
            let (h, w) = dims(cfg, i);
            let mut m = vec![0u8; h * w];
            mark_nonzero(&grids[i], rc, h * w, &mut m);
            m
        })
        .collect();
    let grid_mask: [&[u8]; 4] = std::array::from_fn(|i| masks.get(i).map_or(&[][..], |m| m.as_slice()));
    let mut maps = Maps { pool, place: &place, marks: &mut marks, grid_mask };
    // The interval of `slot` that the ops before `section` left (the last one opened by then).
    let before = |section: Section, slot: Slot| {
        let step = plan.section_range(section).start as u16;
        let p = place.placed();
        (0..p.len()).rev().find(|&i| p[i].what == Buffer::Slot(slot) && p[i].first <= step).expect("slot used")
    };
    let sparse = Exec { fork: None, sparse: true };
    execute(&plan, Section::Backbone, &weights, &mut maps, sparse).expect("backbone");
    for s in 0..STAGES {
        let (h, w) = dims(cfg, s + 1);
        let len = cfg.stage_out(s) * h * w;
        let name = format!("backbone.stage.{s}");
        let x = maps.values(before(Section::Fpn, Slot::StageOut(s as u8))).expect("stage output");
        r.check(&name, &x[..len], g[name.as_str()], 1e-4);
        x[..len].copy_from_slice(g[name.as_str()]);
    }
    execute(&plan, Section::Fpn, &weights, &mut maps, Exec::DENSE).expect("fpn");
    let hs = cfg.head_stage();
    for j in hs..STAGES {
        let name = format!("fpn.level.{j}");
        let x = maps.values(before(Section::Heads, Slot::Level(j as u8))).expect("fpn level");
        r.check(&name, &x[..g[name.as_str()].len()], g[name.as_str()], 1e-4);
    }
    let top = format!("fpn.level.{hs}");
    let x = maps.values(before(Section::Heads, Slot::Level(hs as u8))).expect("fpn level");
    x[..g[top.as_str()].len()].copy_from_slice(g[top.as_str()]);
    execute(&plan, Section::Heads, &weights, &mut maps, Exec::DENSE).expect("heads");
    let (hh, hw) = dims(cfg, cfg.head_stride_log2 as usize);
    let plane = hh * hw;
    let nc = cfg.num_classes as usize;
    let cls = maps.values(kpbev_core::internal::pool::CLS).expect("cls");
    r.check("heads.cls", &cls[..g["heads.cls"].len()], g["heads.cls"], 1e-4);
    let reg = maps.values(kpbev_core::internal::pool::REG).expect("reg");
    r.check("heads.reg", &reg[..g["heads.reg"].len()], g["heads.reg"], 1e-4);

    // Decoding and NMS, on the reference's head maps.
    let mut keys = vec![0u64; nc * plane];
    let mut boxes = vec![0f32; 5 * cfg.pre_nms_top_k as usize];
    let mut keep = vec![0u32; 500];
    let mut out = vec![Detection::default(); 500];
    let mut stats = FrameStats::default();
    let kept = decode(
        cfg,
        g["heads.cls"],
        g["heads.reg"],
        DecodeBuffers { keys: &mut keys, boxes: &mut boxes, keep: &mut keep },
        &mut out,
        &mut stats,
    );
    check_boxes(r, "decode", &boxes_of(&out[..kept]), g["boxes"]);
}

#[test]
fn golden_parity_all_presets() {
    // The golden frame's points are the dataset's (not stored in tests/golden).
    let Some(root) = common::astyx_root() else { return };
    let dir = golden_dir();
    let index: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("index.json")).expect("tests/golden/index.json"))
            .expect("index.json");
    let mut failures = Vec::new();
    let mut table = String::new();
    for preset in PRESETS {
        let model16 = std::fs::read(dir.join(format!("{preset}.model.safetensors"))).expect("model");
        let mf = File::read(&dir.join(format!("{preset}.model.safetensors")));
        let sf = File::read(&dir.join(format!("{preset}.stages.safetensors")));
        let g = sf.map();
        let idx: serde_json::Value = serde_json::from_str(sf.meta["golden.index"].as_str().unwrap()).unwrap();
        assert_eq!(idx["preset"], preset);
        assert!(idx["boxes"].as_u64().unwrap() >= 20, "{preset}: golden frame with fewer than 20 boxes");
        let cfg = *common::detector(&model16, &caps()).config();
        let model32 = f32_model(&cfg, &mf);
        let mut r = Report { preset, rows: Vec::new(), failures: Vec::new() };

        // The input is the dataset's frame as the Rust reader parses it.
        let frame = index["frame"].as_u64().unwrap() as u32;
        let pts = kpbev::astyx::read_points(&root, frame).expect("astyx");
        end_to_end(&mut r, &model32, &g, &pts, false);
        end_to_end(&mut r, &model16, &g, &pts, true);
        stage_by_stage(&mut r, &cfg, &model32, &g, &pts);
        for (stage, e, tol) in &r.rows {
            table.push_str(&format!(
                "{preset:16} {stage:52} abs {:.2e} scaled {:.2e} (tol {tol:.0e})\n",
                e.abs, e.scaled
            ));
        }
        failures.extend(r.failures);
    }
    println!("{table}");
    assert!(failures.is_empty(), "golden parity failures:\n{}\n\n{table}", failures.join("\n"));
}
