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
    // format has not drifted.
    let again = write_model(&tiny_config(), &random_model(&tiny_config(), 7).unwrap(), Dtype::F16);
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

/// SHA-256 (FIPS 180-4) of `data` as lowercase hex, to check the model cards.
fn sha256_hex(data: &[u8]) -> String {
    const K: [u32; 64] = [
        0x428a2f98, 0x71374491, 0xb5c0fbcf, 0xe9b5dba5, 0x3956c25b, 0x59f111f1, 0x923f82a4, 0xab1c5ed5, 0xd807aa98,
        0x12835b01, 0x243185be, 0x550c7dc3, 0x72be5d74, 0x80deb1fe, 0x9bdc06a7, 0xc19bf174, 0xe49b69c1, 0xefbe4786,
        0x0fc19dc6, 0x240ca1cc, 0x2de92c6f, 0x4a7484aa, 0x5cb0a9dc, 0x76f988da, 0x983e5152, 0xa831c66d, 0xb00327c8,
        0xbf597fc7, 0xc6e00bf3, 0xd5a79147, 0x06ca6351, 0x14292967, 0x27b70a85, 0x2e1b2138, 0x4d2c6dfc, 0x53380d13,
        0x650a7354, 0x766a0abb, 0x81c2c92e, 0x92722c85, 0xa2bfe8a1, 0xa81a664b, 0xc24b8b70, 0xc76c51a3, 0xd192e819,
        0xd6990624, 0xf40e3585, 0x106aa070, 0x19a4c116, 0x1e376c08, 0x2748774c, 0x34b0bcb5, 0x391c0cb3, 0x4ed8aa4a,
        0x5b9cca4f, 0x682e6ff3, 0x748f82ee, 0x78a5636f, 0x84c87814, 0x8cc70208, 0x90befffa, 0xa4506ceb, 0xbef9a3f7,
        0xc67178f2,
    ];
    let mut h: [u32; 8] =
        [0x6a09e667, 0xbb67ae85, 0x3c6ef372, 0xa54ff53a, 0x510e527f, 0x9b05688c, 0x1f83d9ab, 0x5be0cd19];
    let mut msg = data.to_vec();
    msg.push(0x80);
    while msg.len() % 64 != 56 {
        msg.push(0);
    }
    msg.extend_from_slice(&((data.len() as u64) * 8).to_be_bytes());
    for block in msg.chunks_exact(64) {
        let mut w = [0u32; 64];
        for (i, c) in block.chunks_exact(4).enumerate() {
            w[i] = u32::from_be_bytes([c[0], c[1], c[2], c[3]]);
        }
        for i in 16..64 {
            let s0 = w[i - 15].rotate_right(7) ^ w[i - 15].rotate_right(18) ^ (w[i - 15] >> 3);
            let s1 = w[i - 2].rotate_right(17) ^ w[i - 2].rotate_right(19) ^ (w[i - 2] >> 10);
            w[i] = w[i - 16].wrapping_add(s0).wrapping_add(w[i - 7]).wrapping_add(s1);
        }
        let mut v = h;
        for i in 0..64 {
            let s1 = v[4].rotate_right(6) ^ v[4].rotate_right(11) ^ v[4].rotate_right(25);
            let ch = (v[4] & v[5]) ^ (!v[4] & v[6]);
            let t1 = v[7].wrapping_add(s1).wrapping_add(ch).wrapping_add(K[i]).wrapping_add(w[i]);
            let s0 = v[0].rotate_right(2) ^ v[0].rotate_right(13) ^ v[0].rotate_right(22);
            let maj = (v[0] & v[1]) ^ (v[0] & v[2]) ^ (v[1] & v[2]);
            let t2 = s0.wrapping_add(maj);
            v = [t1.wrapping_add(t2), v[0], v[1], v[2], v[3].wrapping_add(t1), v[4], v[5], v[6]];
        }
        for (a, b) in h.iter_mut().zip(v) {
            *a = a.wrapping_add(b);
        }
    }
    h.iter().map(|x| format!("{x:08x}")).collect()
}
