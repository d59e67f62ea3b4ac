//! A radar scene simulator that writes a synthetic dataset in the nuScenes v1.0-mini layout:
//! `DIR/v1.0-mini/*.json` (all 13 tables), `DIR/samples|sweeps/RADAR_*/*.pcd` (the real
//! files' exact PCD layout), empty `DIR/samples/LIDAR_TOP/*.pcd.bin` for the keyframes and
//! `DIR/maps/*.png`. Scenes take the official v1.0-mini names (scene-0061, scene-0103, ...), so
//! the devkit's `mini_train` / `mini_val` splits and `DetectionEval` work on it.
//!
//! The world: a gently curving road ([`trajectory`]) that the ego drives with a varying
//! speed; cars and trucks in the neighbouring and oncoming lanes, parked cars and pedestrians
//! on the sidewalks or crossing ([`actors`]); five radars at the nuScenes mountings, 13 Hz each
//! with their own phase, returns on object contours with range-dependent density, noise,
//! stationary clutter, false alarms and multipath ghosts, ego-motion-compensated radial
//! velocity ([`radar`]); 2 Hz keyframes (LIDAR_TOP timestamps), each radar's keyframe the
//! sweep nearest to it; annotations within 60 m with `num_lidar_pts` from a range model and
//! `num_radar_pts` = the object's returns in the five radar keyframe sweeps that pass the
//! devkit's default filters. Everything is a pure function of `(scenes, seed)`.

pub mod actors;
pub mod radar;
pub mod trajectory;
pub mod writer;

use std::collections::BTreeMap;
use std::path::Path;

use crate::nuscenes::boxes::{from_yaw, mul, normalised};
use crate::nuscenes::tables::{
    CalibratedSensor, EgoPose, Instance, Log, Map, Sample, SampleAnnotation, SampleData, Scene, Sensor, Tables,
};
use crate::nuscenes::{MINI_SCENES, RADAR_CHANNELS};
use crate::rng::Rng;
use actors::Class;
use radar::{Landmark, SensorState};
use trajectory::{Ego, Road};
use writer::{name_token, Tokens};

/// Radar mountings (sensor → ego): translation (m) and yaw (degrees), close to the
/// calibrated_sensor values of the real nuScenes vehicles.
pub const RADAR_MOUNTS: [([f64; 3], f64); 5] = [
    ([3.412, 0.0, 0.5], 0.5),
    ([2.422, 0.8, 0.78], 88.8),
    ([2.422, -0.8, 0.77], -89.9),
    ([-0.562, 0.628, 0.53], 174.5),
    ([-0.562, -0.618, 0.53], -176.4),
];

/// LIDAR_TOP mounting: translation and rotation (about 90° of yaw with a slight tilt, as the
/// real one).
pub const LIDAR_MOUNT: ([f64; 3], [f64; 4]) = ([0.943713, 0.0, 1.84023], [0.708_34, 0.004, -0.002, 0.705_872]);

/// Radar cycle (µs): 13 Hz.
pub const RADAR_PERIOD_US: f64 = 1e6 / 13.0;
/// Keyframe period (µs): 2 Hz.
pub const KEYFRAME_PERIOD_US: u64 = 500_000;

/// What to simulate.
#[derive(Clone, Debug, PartialEq)]
pub struct SimConfig {
    /// Number of scenes, 1..=10 (named as the v1.0-mini scenes, in their table order).
    pub scenes: usize,
    pub seed: u64,
    /// Scene length (s); the real scenes are about 20 s.
    pub duration_s: f64,
}

impl SimConfig {
    pub fn new(scenes: usize, seed: u64) -> SimConfig {
        SimConfig { scenes, seed, duration_s: 20.0 }
    }
}

/// Counts of what was written.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct Summary {
    pub scenes: usize,
    pub samples: usize,
    pub radar_files: usize,
    pub annotations: usize,
    pub radar_points: usize,
}

/// Writes `scenes` simulated scenes (seed `seed`) under `out` (see the module docs).
pub fn simulate(out: &Path, scenes: usize, seed: u64) -> Result<(), String> {
    simulate_with(out, &SimConfig::new(scenes, seed)).map(|_| ())
}

const LOCATIONS: [&str; 4] =
    ["singapore-onenorth", "boston-seaport", "singapore-queenstown", "singapore-hollandvillage"];

/// [`simulate`] with every setting.
pub fn simulate_with(out: &Path, cfg: &SimConfig) -> Result<Summary, String> {
    if cfg.scenes == 0 || cfg.scenes > MINI_SCENES.len() {
        return Err(format!("--scenes must be 1..={} (the v1.0-mini scene names)", MINI_SCENES.len()));
    }
    if !(cfg.duration_s >= 1.0 && cfg.duration_s <= 60.0) {
        return Err(format!("scene duration {} s is outside 1..60 s", cfg.duration_s));
    }
    let mut t = Tables {
        category: writer::categories(),
        attribute: writer::attributes(),
        visibility: writer::visibilities(),
        ..Tables::default()
    };
    let channels: Vec<&str> = RADAR_CHANNELS.iter().copied().chain(["LIDAR_TOP"]).collect();
    for ch in &channels {
        let modality = if ch.starts_with("RADAR") { "radar" } else { "lidar" };
        t.sensor.push(Sensor { token: name_token(ch), channel: ch.to_string(), modality: modality.into() });
    }
    let mut tokens = Tokens::new(cfg.seed);
    let mut summary = Summary { scenes: cfg.scenes, ..Summary::default() };
    let mut maps: BTreeMap<&str, Vec<String>> = BTreeMap::new();
    for (i, name) in MINI_SCENES.iter().take(cfg.scenes).enumerate() {
        let location = LOCATIONS[i % LOCATIONS.len()];
        let log_token = tokens.next_token();
        maps.entry(location).or_default().push(log_token.clone());
        let logfile = format!("sim{:03}-2026-01-01-00-00-00+0000", i);
        t.log.push(Log {
            token: log_token.clone(),
            logfile: logfile.clone(),
            vehicle: "sim0".into(),
            date_captured: "2026-01-01".into(),
            location: location.into(),
        });
        let mut rng = Rng::new(cfg.seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) ^ (i as u64 + 1));
        scene(out, cfg, name, &log_token, &logfile, &mut rng, &mut tokens, &mut t, &mut summary, i)?;
    }
    for (location, logs) in maps {
        let token = name_token(location);
        let filename = format!("maps/{token}.png");
        writer::write(out, &filename, &writer::map_png()?)?;
        t.map.push(Map { category: "semantic_prior".into(), token, filename, log_tokens: logs });
    }
    t.save(&out.join("v1.0-mini"))?;
    Ok(summary)
}

/// Per-channel calibration of one log: the nominal mounting with a small per-log offset.
fn calibrations(rng: &mut Rng, tokens: &mut Tokens) -> Vec<(CalibratedSensor, [f64; 2], f64)> {
    let mut out = Vec::new();
    for (c, (tr, yaw_deg)) in RADAR_MOUNTS.iter().enumerate() {
        let tr = [tr[0] + 0.01 * rng.normal(), tr[1] + 0.01 * rng.normal(), tr[2]];
        let yaw = (yaw_deg + 0.2 * rng.normal()).to_radians();
        let cs = CalibratedSensor {
            token: tokens.next_token(),
            sensor_token: name_token(RADAR_CHANNELS[c]),
            translation: tr,
            rotation: from_yaw(yaw),
            camera_intrinsic: Vec::new(),
        };
        out.push((cs, [tr[0], tr[1]], yaw));
    }
    let (tr, q) = LIDAR_MOUNT;
    let q = normalised(mul(from_yaw(0.002 * rng.normal()), q));
    out.push((
        CalibratedSensor {
            token: tokens.next_token(),
            sensor_token: name_token("LIDAR_TOP"),
            translation: tr,
            rotation: q,
            camera_intrinsic: Vec::new(),
        },
        [tr[0], tr[1]],
        0.0,
    ));
    out
}

/// A lidar point count for an object at range `r` (a solid-angle model), 0 when occluded.
fn lidar_points(rng: &mut Rng, size: [f64; 3], r: f64) -> i64 {
    if rng.unit() < 0.05 {
        return 0;
    }
    let area = size[2] * size[0].max(size[1]);
    (9000.0 * area / r.max(2.0).powi(2) * rng.uniform(0.5, 1.0)).floor() as i64
}

fn jitter(rng: &mut Rng, us: f64) -> i64 {
    (rng.uniform(-us, us)).round() as i64
}

/// The timestamp (µs) of a radar's `j`-th sweep: `t0 + phase + j` periods, plus `jitter`, never
/// before the scene's start `t0` (a phase under the jitter would otherwise put the first sweep
/// before it, and the scene's times are measured from `t0`).
fn sweep_time(t0: u64, phase: f64, j: usize, jitter: i64) -> u64 {
    let t = (t0 as f64 + phase + j as f64 * RADAR_PERIOD_US).round() as i64 + jitter;
    t.max(t0 as i64) as u64
}

#[allow(clippy::too_many_arguments)]
fn scene(
    out: &Path,
    cfg: &SimConfig,
    name: &str,
    log_token: &str,
    logfile: &str,
    rng: &mut Rng,
    tokens: &mut Tokens,
    t: &mut Tables,
    summary: &mut Summary,
    index: usize,
) -> Result<(), String> {
    let duration = cfg.duration_s;
    let origin = [rng.uniform(300.0, 1800.0), rng.uniform(300.0, 1800.0)];
    let yaw0 = rng.uniform(-std::f64::consts::PI, std::f64::consts::PI);
    let ego = Ego::random(rng);
    let s_end = ego.distance(duration);
    let road = Road::random(rng, origin, yaw0, -600.0, s_end + 600.0);
    let actors = actors::populate(rng, -150.0, s_end + 150.0, ego.v0, duration);
    let mut landmarks = Vec::new();
    let mut s = -250.0;
    while s < s_end + 250.0 {
        // Kerb-side posts and guard rails close to the road, buildings further out.
        for lateral in
            [rng.uniform(-12.5, -11.0), rng.uniform(12.5, 14.0), rng.uniform(-30.0, -15.0), rng.uniform(16.0, 35.0)]
        {
            if rng.unit() < 0.6 {
                landmarks.push(Landmark { pos: road.point(s, lateral).0, rcs: rng.uniform(-2.0, 12.0) });
            }
        }
        s += rng.uniform(0.8, 2.0);
    }
    let cals = calibrations(rng, tokens);
    t.calibrated_sensor.extend(cals.iter().map(|c| c.0.clone()));

    // Timing: keyframes (LIDAR_TOP) at 2 Hz from 0.4 s, radars at 13 Hz with their own phase.
    let t0: u64 = 1_533_000_000_000_000 + index as u64 * 1_000_000_000;
    let n_samples = ((duration * 1e6 - 400_000.0) / KEYFRAME_PERIOD_US as f64).floor() as usize + 1;
    let lidar_ts: Vec<u64> = (0..n_samples)
        .map(|k| (t0 as i64 + 400_000 + (KEYFRAME_PERIOD_US * k as u64) as i64 + jitter(rng, 1500.0)) as u64)
        .collect();
    let sample_tokens: Vec<String> = (0..n_samples).map(|_| tokens.next_token()).collect();
    let scene_token = tokens.next_token();
    for k in 0..n_samples {
        t.sample.push(Sample {
            token: sample_tokens[k].clone(),
            timestamp: lidar_ts[k],
            prev: if k > 0 { sample_tokens[k - 1].clone() } else { String::new() },
            next: sample_tokens.get(k + 1).cloned().unwrap_or_default(),
            scene_token: scene_token.clone(),
        });
    }
    t.scene.push(Scene {
        token: scene_token.clone(),
        log_token: log_token.to_string(),
        nbr_samples: n_samples as u32,
        first_sample_token: sample_tokens[0].clone(),
        last_sample_token: sample_tokens[n_samples - 1].clone(),
        name: name.to_string(),
        description: format!("Simulated radar scene (kpbev sim, seed {}), ego {:.1} m/s", cfg.seed, ego.v0),
    });

    let ego_pose = |t: &mut Tables, tokens: &mut Tokens, ts: u64| -> String {
        let st = ego.state(&road, (ts - t0) as f64 * 1e-6);
        let token = tokens.next_token();
        t.ego_pose.push(EgoPose {
            token: token.clone(),
            timestamp: ts,
            rotation: from_yaw(st.yaw),
            translation: [st.pos[0], st.pos[1], 0.0],
        });
        token
    };

    // radar_counts[k][actor]: default-filtered returns of the actor in sample k's radar keyframes.
    let mut radar_counts = vec![vec![0i64; actors.len()]; n_samples];
    for (c, channel) in RADAR_CHANNELS.iter().enumerate() {
        let phase = rng.uniform(0.0, RADAR_PERIOD_US);
        let mut ts: Vec<u64> = Vec::new();
        let last = lidar_ts[n_samples - 1] + 60_000;
        for j in 0.. {
            let tj = sweep_time(t0, phase, j, jitter(rng, 400.0));
            if tj > last {
                break;
            }
            ts.push(tj);
        }
        // Each keyframe's radar sweep: the one nearest to the LIDAR_TOP keyframe.
        let key: Vec<usize> =
            lidar_ts.iter().map(|&tl| (0..ts.len()).min_by_key(|&j| ts[j].abs_diff(tl)).unwrap_or(0)).collect();
        ts.truncate(key[n_samples - 1] + 1);
        let sd_tokens: Vec<String> = ts.iter().map(|_| tokens.next_token()).collect();
        let (cs, mount, mount_yaw) = &cals[c];
        let mut next_key = 0;
        for (j, &tj) in ts.iter().enumerate() {
            while key[next_key] < j {
                next_key += 1;
            }
            let is_key = key[next_key] == j;
            let time = (tj - t0) as f64 * 1e-6;
            let st = ego.state(&road, time);
            let sensor = SensorState { pos: st.point(*mount), yaw: st.yaw + mount_yaw, vel: st.point_velocity(*mount) };
            let states: Vec<_> = actors.iter().map(|a| a.state(&road, time)).collect();
            let returns = radar::sweep(rng, &sensor, &actors, &states, &landmarks);
            if is_key {
                for r in &returns {
                    if let (Some(a), true) = (r.actor, r.point.passes_default_filters()) {
                        radar_counts[next_key][a] += 1;
                    }
                }
            }
            let points: Vec<_> = returns.iter().map(|r| r.point).collect();
            summary.radar_points += points.len();
            summary.radar_files += 1;
            let dir = if is_key { "samples" } else { "sweeps" };
            let filename = format!("{dir}/{channel}/{logfile}__{channel}__{tj}.pcd");
            writer::write(out, &filename, &writer::pcd_bytes(&points))?;
            let ep = ego_pose(t, tokens, tj);
            t.sample_data.push(SampleData {
                token: sd_tokens[j].clone(),
                sample_token: sample_tokens[next_key].clone(),
                ego_pose_token: ep,
                calibrated_sensor_token: cs.token.clone(),
                timestamp: tj,
                fileformat: "pcd".into(),
                is_key_frame: is_key,
                height: 0,
                width: 0,
                filename,
                prev: if j > 0 { sd_tokens[j - 1].clone() } else { String::new() },
                next: sd_tokens.get(j + 1).cloned().unwrap_or_default(),
            });
        }
    }

    // LIDAR_TOP keyframes (empty point clouds) and the annotations.
    let lidar_cs = &cals[5].0;
    let lidar_tokens: Vec<String> = (0..n_samples).map(|_| tokens.next_token()).collect();
    let mut per_actor: Vec<Vec<usize>> = vec![Vec::new(); actors.len()];
    let first_ann = t.sample_annotation.len();
    for k in 0..n_samples {
        let tl = lidar_ts[k];
        let filename = format!("samples/LIDAR_TOP/{logfile}__LIDAR_TOP__{tl}.pcd.bin");
        writer::write(out, &filename, &[])?;
        let ep = ego_pose(t, tokens, tl);
        t.sample_data.push(SampleData {
            token: lidar_tokens[k].clone(),
            sample_token: sample_tokens[k].clone(),
            ego_pose_token: ep,
            calibrated_sensor_token: lidar_cs.token.clone(),
            timestamp: tl,
            fileformat: "pcd".into(),
            is_key_frame: true,
            height: 0,
            width: 0,
            filename,
            prev: if k > 0 { lidar_tokens[k - 1].clone() } else { String::new() },
            next: lidar_tokens.get(k + 1).cloned().unwrap_or_default(),
        });
        let time = (tl - t0) as f64 * 1e-6;
        let es = ego.state(&road, time);
        for (a, actor) in actors.iter().enumerate() {
            let st = actor.state(&road, time);
            let r = ((st.pos[0] - es.pos[0]).powi(2) + (st.pos[1] - es.pos[1]).powi(2)).sqrt();
            if r > 60.0 {
                continue;
            }
            let num_lidar_pts = lidar_points(rng, actor.size, r);
            let visibility = match num_lidar_pts {
                n if n > 100 => "4",
                n if n > 30 => "3",
                n if n > 5 => "2",
                _ => "1",
            };
            let speed = st.vel[0].hypot(st.vel[1]);
            let attribute = match actor.class {
                Class::Pedestrian if speed > 0.3 => "pedestrian.moving",
                Class::Pedestrian => "pedestrian.standing",
                _ if actor.is_parked() => "vehicle.parked",
                _ if speed > 0.5 => "vehicle.moving",
                _ => "vehicle.stopped",
            };
            per_actor[a].push(t.sample_annotation.len());
            t.sample_annotation.push(SampleAnnotation {
                token: tokens.next_token(),
                sample_token: sample_tokens[k].clone(),
                instance_token: String::new(),
                visibility_token: visibility.into(),
                attribute_tokens: vec![name_token(attribute)],
                translation: [st.pos[0], st.pos[1], actor.size[2] / 2.0],
                size: actor.size,
                rotation: from_yaw(st.yaw),
                prev: String::new(),
                next: String::new(),
                num_lidar_pts,
                num_radar_pts: radar_counts[k][a],
            });
        }
    }
    for (a, anns) in per_actor.iter().enumerate() {
        if anns.is_empty() {
            continue;
        }
        let instance = tokens.next_token();
        for (n, &i) in anns.iter().enumerate() {
            let prev = if n > 0 { t.sample_annotation[anns[n - 1]].token.clone() } else { String::new() };
            let next = anns.get(n + 1).map(|&j| t.sample_annotation[j].token.clone()).unwrap_or_default();
            let rec = &mut t.sample_annotation[i];
            rec.instance_token = instance.clone();
            rec.prev = prev;
            rec.next = next;
        }
        t.instance.push(Instance {
            token: instance,
            category_token: name_token(actors[a].class.category()),
            nbr_annotations: anns.len() as u32,
            first_annotation_token: t.sample_annotation[anns[0]].token.clone(),
            last_annotation_token: t.sample_annotation[*anns.last().unwrap_or(&anns[0])].token.clone(),
        });
    }
    summary.samples += n_samples;
    summary.annotations += t.sample_annotation.len() - first_ann;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn no_sweep_before_the_scene_starts() {
        let t0 = 1_533_000_000_000_000;
        // A phase under the jitter's reach: the first sweep would fall 200 µs before t0.
        assert_eq!(sweep_time(t0, 100.0, 0, -300), t0);
        assert_eq!(sweep_time(t0, 100.0, 0, 300), t0 + 400);
        assert_eq!(sweep_time(t0, 100.0, 1, -300), t0 + 76_723);
    }
}
