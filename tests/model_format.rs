//! The model file across releases and byte alignments: every released format version loads,
//! an unknown version is `UnsupportedModel`, and model bytes work at any address.

use crate::common::*;
use kpbev::model_file::{random_model, write_model, Dtype};
use kpbev_core::{arena_bytes, Config, Detector, Error, Pose, Preset};

/// A tiny kppillarsbev-ms (every kind of layer, 8 channels) on the reduced grid: the
/// configuration of the committed fixture `tests/fixtures/model-v1.safetensors`.
pub fn tiny_config() -> Config {
    let mut cfg = reduced_config(Preset::KpPillarsBevMs);
    cfg.render_channels = 8;
    if let Some(p) = cfg.preprocess.as_mut() {
        p.channels = 8;
    }
    cfg.stem_channels = 8;
    cfg.stage_widths = [8, 8, 8, 8];
    cfg.fpn_channels = 8;
    cfg.head_channels = 8;
    cfg.head_convs = 1;
    cfg
}

const FIXTURE_V1: &[u8] = include_bytes!("fixtures/model-v1.safetensors");

#[test]
fn every_released_version_loads() {
    let Some(frames) = astyx_frames(0..1) else { return };
    let caps = caps(1);
    // Version 1, as released: written by this project's writer at format version 1.
    let mut det = detector(FIXTURE_V1, &caps);
    let mut out = out_buf(&caps);
    det.push_sweep(0, 0, &Pose::IDENTITY, &Pose::IDENTITY, &frames[0]).unwrap();
    let n = det.detect(0, &Pose::IDENTITY, &mut out).unwrap();
    assert!(n >= 20, "{n} boxes");
    // The fixture equals what today's writer makes of the same config and seed, so the
    // format has not drifted. Its kernel points are the table before it was read from
    // `data/kernel-points-2d.json` (points 11-14 of K = 15 differed): files keep the points they
    // were made with, so the comparison takes them from the fixture.
    let fixture = kpbev_core::internal::model::safetensors::SafeTensors::parse(FIXTURE_V1).unwrap();
    let mut tensors = random_model(&tiny_config(), 7).unwrap();
    let mut replaced = 0;
    for (name, _, values) in tensors.iter_mut().filter(|t| t.0.ends_with(".kernel_points")) {
        let old = fixture.tensor(name).unwrap();
        *values = (0..old.numel()).map(|i| old.get_f32(i).unwrap()).collect();
        replaced += 1;
    }
    assert_eq!(replaced, 7, "3 preprocessing layers + 4 KPBEV scales");
    let again = write_model(&tiny_config(), &tensors, Dtype::F16);
    assert_eq!(again, FIXTURE_V1, "the writer's output for format version 1 changed");
}

#[test]
fn unknown_version_is_unsupported() {
    let text = String::from_utf8_lossy(FIXTURE_V1).into_owned();
    let at = text.find("\"kpbev.format_version\":\"1\"").expect("version key");
    let mut m = FIXTURE_V1.to_vec();
    m[at + "\"kpbev.format_version\":\"".len()] = b'2';
    assert!(matches!(arena_bytes(&m, &caps(1)), Err(Error::UnsupportedModel { .. })));
}

#[test]
fn model_bytes_at_any_alignment() {
    let caps = caps(1);
    let need = arena_bytes(FIXTURE_V1, &caps).unwrap();
    let mut arena = vec![0u8; need];
    for off in 0..16 {
        let mut buf = vec![0u8; FIXTURE_V1.len() + off];
        buf[off..].copy_from_slice(FIXTURE_V1);
        assert_eq!(arena_bytes(&buf[off..], &caps).unwrap(), need);
        assert!(Detector::new(&buf[off..], &caps, &mut arena).is_ok(), "offset {off}");
    }
}

/// Regenerates the fixture: `KPBEV_WRITE_FIXTURE=1 cargo test model_format` (only when a new
/// format version is released; old fixtures stay).
#[test]
fn write_fixture_on_request() {
    if std::env::var("KPBEV_WRITE_FIXTURE").is_ok() {
        let m = write_model(&tiny_config(), &random_model(&tiny_config(), 7).unwrap(), Dtype::F16);
        std::fs::write(concat!(env!("CARGO_MANIFEST_DIR"), "/tests/fixtures/model-v1.safetensors"), m).unwrap();
    }
}

/// Every shipped model (`models/*.safetensors`) loads in the core, detects on a real frame, and
/// has its card in `models/README.md` with the file's size and SHA-256.
#[test]
fn every_shipped_model_loads_and_has_its_card() {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("models");
    let cards = std::fs::read_to_string(dir.join("README.md")).expect("models/README.md");
    let mut files: Vec<_> = std::fs::read_dir(&dir)
        .unwrap()
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|x| x == "safetensors"))
        .collect();
    files.sort();
    assert!(files.len() >= 2, "models/ holds {} model files", files.len());
    let frame = astyx_frames(330..331);
    for f in &files {
        let name = f.file_name().unwrap().to_str().unwrap();
        let bytes = std::fs::read(f).unwrap();
        let digest = sha256_hex(&bytes);
        let card = cards.split("\n## ").find(|c| c.starts_with(name)).unwrap_or_else(|| panic!("no card for {name}"));
        assert!(card.contains(&digest), "{name}: the card's SHA-256 is not {digest}");
        let caps = caps(1);
        let mut det = detector(&bytes, &caps);
        if let Some(fr) = &frame {
            let mut out = out_buf(&caps);
            det.push_sweep(0, 0, &Pose::IDENTITY, &Pose::IDENTITY, &fr[0]).unwrap();
            det.detect(0, &Pose::IDENTITY, &mut out).unwrap();
        }
    }
}

/// SHA-256 of `data` as lowercase hex, to check the model cards.
fn sha256_hex(data: &[u8]) -> String {
    use sha2::Digest;
    sha2::Sha256::digest(data).iter().map(|b| format!("{b:02x}")).collect()
}

/// The kernel point tables (SPEC §3) that `kpbev model new` scales and rotates are those of
/// `shared/reference/kernel-points-2d.json` itself, K = 7, 15 and 19 (1e-6); other K have none.
#[test]
fn kernel_tables_are_the_reference_file() {
    use kpbev::model_file::unit_kernel;
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../shared/reference/kernel-points-2d.json");
    let Some(text) = require(std::fs::read_to_string(&path).ok(), &path.display().to_string()) else { return };
    let reference: serde_json::Value = serde_json::from_str(&text).unwrap();
    for k in [7usize, 15, 19] {
        let want = reference["dispositions"][k.to_string()].as_array().unwrap();
        let got = unit_kernel(k).unwrap();
        assert_eq!(got.len(), want.len(), "K = {k}");
        for (i, (g, w)) in got.iter().zip(want).enumerate() {
            for d in 0..2 {
                let w = w[d].as_f64().unwrap();
                assert!((g[d] - w).abs() <= 1e-6, "K = {k}, point {i}, axis {d}: {} vs {w}", g[d]);
            }
        }
    }
    assert!(unit_kernel(9).is_none());
    // A random model's kernel points are the K = 15 table scaled by ρ and rotated: the same
    // radii, point by point.
    let cfg = reduced_config(Preset::KpbevSs);
    let tensors = random_model(&cfg, 3).unwrap();
    let (_, shape, pts) = tensors.iter().find(|t| t.0.ends_with(".kernel_points")).unwrap();
    assert_eq!(shape, &vec![15, 2]);
    let rho = f64::from(cfg.kpbev_radius(0).0);
    for (p, u) in pts.chunks(2).zip(unit_kernel(15).unwrap()) {
        let r = f64::from(p[0]).hypot(f64::from(p[1]));
        assert!((r - rho * u[0].hypot(u[1])).abs() < 1e-5, "{r}");
    }
}

/// Two layers of equal size but different shape swapped in a model file (each tensor carries
/// the other's name) are refused by name, at the first of them in layer order: the file is
/// checked tensor by tensor against the plan's names and shapes, not by counting floats. (Two
/// layers of equal shape swapped are just other weights: no file format can tell.)
#[test]
fn swapped_equal_sized_layers_name_the_tensor() {
    let numel = |t: &kpbev::model_file::Tensor| t.1.iter().product::<usize>();
    let mut tried = 0;
    for p in Preset::ALL {
        for size in [kpbev_core::Size::Compact, kpbev_core::Size::Paper] {
            let cfg = kpbev::model_file::preset_config(p, kpbev_core::GridKind::Astyx, size);
            let tensors = random_model(&cfg, 3).unwrap();
            let layers: Vec<usize> = (0..tensors.len())
                .filter(|&i| tensors[i].0.ends_with(".weight") && !tensors[i].0.ends_with(".bn.weight"))
                .collect();
            // The first pair of layers with as many weights and other shapes.
            let pair = layers.iter().enumerate().find_map(|(n, &i)| {
                let other = |j: &&usize| numel(&tensors[i]) == numel(&tensors[**j]) && tensors[i].1 != tensors[**j].1;
                layers[n + 1..].iter().find(other).map(|&j| (i, j))
            });
            let Some((i, j)) = pair else { continue };
            let mut swapped = tensors.clone();
            swapped[i].0.clone_from(&tensors[j].0);
            swapped[j].0.clone_from(&tensors[i].0);
            let m = write_model(&cfg, &swapped, Dtype::F32);
            let what = format!("{} {size:?}: {} <-> {}", p.name(), tensors[i].0, tensors[j].0);
            match arena_bytes(&m, &caps(1)) {
                Err(Error::InvalidModel { fault: kpbev_core::ModelFault::BadShape, tensor }) => {
                    assert_eq!(tensor.as_str(), tensors[i].0, "{what}")
                }
                other => panic!("{what}: {other:?}"),
            }
            tried += 1;
        }
    }
    assert!(tried >= 8, "only {tried} configurations have two equal-sized layers of other shapes");
}
