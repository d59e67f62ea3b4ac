//! Call sequences decoded from bytes, for the `detector_calls` fuzz target and its regression
//! tests: `push_sweep` / `detect` / `reset` on a small real model with sensor ids, timestamps,
//! poses and points taken from the bytes (raw bit patterns included, so NaN, ∞ and non-unit
//! quaternions occur).

use kpbev_core::{arena_bytes, Capacities, Detection, Detector, Error, Pose, RadarPoint};

/// The committed tiny model of every layer kind (format version 1, f16).
pub const MODEL: &[u8] = include_bytes!("../tests/fixtures/model-v1.safetensors");

/// What each call returned: its error (`None` = OK) and, for `detect`, the boxes' bits.
pub type Outcome = Vec<(Option<Error>, Vec<[u32; 7]>)>;

struct Bytes<'a>(&'a [u8]);

impl Bytes<'_> {
    fn u8(&mut self) -> Option<u8> {
        let (&b, rest) = self.0.split_first()?;
        self.0 = rest;
        Some(b)
    }
    fn take<const N: usize>(&mut self) -> Option<[u8; N]> {
        if self.0.len() < N {
            return None;
        }
        let (a, rest) = self.0.split_at(N);
        self.0 = rest;
        a.try_into().ok()
    }
    fn f64(&mut self) -> Option<f64> {
        Some(f64::from_le_bytes(self.take::<8>()?))
    }
    fn pose(&mut self) -> Option<Pose> {
        match self.u8()? % 4 {
            // A valid pose: yaw and a translation from bytes.
            0 | 1 => {
                let yaw = (self.u8()? as f64 - 128.0) * 0.004;
                let t = self.take::<3>()?;
                Some(Pose {
                    translation: [(t[0] as f64 - 128.0) / 16.0, (t[1] as f64 - 128.0) / 16.0, t[2] as f64 / 64.0],
                    rotation: [(yaw / 2.0).cos(), 0.0, 0.0, (yaw / 2.0).sin()],
                })
            }
            2 => Some(Pose::IDENTITY),
            // Any bits: NaN, ∞, non-unit quaternions.
            _ => Some(Pose {
                translation: [self.f64()?, self.f64()?, self.f64()?],
                rotation: [self.f64()?, self.f64()?, self.f64()?, self.f64()?],
            }),
        }
    }
    fn point(&mut self, raw: bool) -> Option<RadarPoint> {
        if raw {
            let v = self.take::<16>()?;
            let f = |i: usize| f32::from_le_bytes([v[i], v[i + 1], v[i + 2], v[i + 3]]);
            Some(RadarPoint { x: f(0), y: f(4), v_r: f(8), rcs: f(12) })
        } else {
            let v = self.take::<4>()?;
            Some(RadarPoint {
                x: v[0] as f32 * 0.2,
                y: (v[1] as f32 - 128.0) * 0.2,
                v_r: (v[2] as f32 - 128.0) * 0.1,
                rcs: v[3] as f32 * 0.4,
            })
        }
    }
}

/// Bit patterns of detections (every field), for exact comparison.
pub fn bits(d: &[Detection]) -> Vec<[u32; 7]> {
    d.iter()
        .map(|d| {
            [
                d.x.to_bits(),
                d.y.to_bits(),
                d.yaw.to_bits(),
                d.length.to_bits(),
                d.width.to_bits(),
                d.score.to_bits(),
                d.class_id,
            ]
        })
        .collect()
}

/// Capacities of the decoded runs: 3 sensors (id 3 is unknown), 2 sweeps, 64 points.
pub const CAPS: Capacities =
    Capacities { max_sensors: 3, sweeps_per_sensor: 2, max_points_per_sweep: 64, max_detections: 50 };

/// Runs the calls `data` encodes (at most 64) on a fresh detector and returns what each gave.
pub fn run_calls(data: &[u8]) -> Outcome {
    let mut outcome = Vec::new();
    let Ok(n) = arena_bytes(MODEL, &CAPS) else { return outcome };
    let mut arena = vec![0u8; n];
    let Ok(mut det) = Detector::new(MODEL, &CAPS, &mut arena) else { return outcome };
    let mut out = vec![Detection::default(); CAPS.max_detections as usize];
    let mut b = Bytes(data);
    let mut t: u64 = 1_000_000;
    let mut pts = Vec::with_capacity(80);
    for _ in 0..64 {
        let Some(op) = b.u8() else { break };
        let Some(dt) = b.take::<2>() else { break };
        t = t.saturating_add_signed(i16::from_le_bytes(dt) as i64 * 10);
        match op % 5 {
            0..=2 => {
                let sensor = (op / 5) as u32 % 4;
                let (Some(s2e), Some(e2w), Some(count)) = (b.pose(), b.pose(), b.u8()) else { break };
                let raw = count & 0x80 != 0;
                pts.clear();
                for _ in 0..(count & 0x7F) {
                    match b.point(raw) {
                        Some(p) => pts.push(p),
                        None => break,
                    }
                }
                let r = det.push_sweep(sensor, t, &s2e, &e2w, &pts);
                outcome.push((r.err(), Vec::new()));
            }
            3 => {
                let Some(pose) = b.pose() else { break };
                // A short output slice now and then.
                let len = if op & 0x80 != 0 { out.len() - 1 } else { out.len() };
                match det.detect(t, &pose, &mut out[..len]) {
                    Ok(n) => outcome.push((None, bits(&out[..n]))),
                    Err(e) => outcome.push((Some(e), Vec::new())),
                }
            }
            _ => {
                det.reset().expect("reset of a working detector");
                outcome.push((None, Vec::new()));
            }
        }
    }
    outcome
}
