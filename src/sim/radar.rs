//! A Continental ARS 408-like radar: returns on the visible contour of each object with a
//! range-dependent expected count, polar position noise, ego-motion-compensated radial
//! velocity, stationary clutter from roadside structures, false alarms and multipath ghosts,
//! and the cluster state fields (dyn_prop, ambig_state, invalid_state, pdh0) of the real files.

use std::f64::consts::PI;

use super::actors::{Actor, Class};
use super::trajectory::State;
use crate::pcd::PcdPoint;
use crate::rng::Rng;

/// The most clusters one sweep carries (the largest count in the real nuScenes files).
pub const MAX_POINTS: usize = 125;

/// A stationary reflector of the scene (pole, guard-rail post, building corner).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Landmark {
    pub pos: [f64; 2],
    pub rcs: f64,
}

/// One simulated return: the file record and what produced it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Return {
    pub point: PcdPoint,
    /// Index of the actor it lies on (None for clutter, false alarms and ghosts).
    pub actor: Option<usize>,
}

/// The sensor at the time of a sweep: its world pose and the world velocity of its origin.
#[derive(Clone, Copy, Debug)]
pub struct SensorState {
    pub pos: [f64; 2],
    pub yaw: f64,
    pub vel: [f64; 2],
}

impl SensorState {
    fn sensor_coords(self, p: [f64; 2]) -> [f64; 2] {
        let (s, c) = self.yaw.sin_cos();
        let d = [p[0] - self.pos[0], p[1] - self.pos[1]];
        [c * d[0] + s * d[1], -s * d[0] + c * d[1]]
    }

    fn world_dir(self, u: [f64; 2]) -> [f64; 2] {
        let (s, c) = self.yaw.sin_cos();
        [c * u[0] - s * u[1], s * u[0] + c * u[1]]
    }
}

/// Whether a sensor-frame position is inside the field of view: the near beam (±60°, 70 m) or
/// the far beam (±9°, 200 m).
pub fn in_fov(p: [f64; 2]) -> bool {
    let r = (p[0] * p[0] + p[1] * p[1]).sqrt();
    let az = p[1].atan2(p[0]).abs();
    (r <= 70.0 && az <= 60f64.to_radians()) || (r <= 200.0 && az <= 9f64.to_radians())
}

fn poisson(rng: &mut Rng, lambda: f64) -> usize {
    let l = (-lambda).exp();
    let mut k = 0;
    let mut p = rng.unit();
    while p > l && k < 64 {
        k += 1;
        p *= rng.unit();
    }
    k
}

fn pick<T: Copy>(rng: &mut Rng, xs: &[T]) -> T {
    xs[((rng.unit() * xs.len() as f64) as usize).min(xs.len() - 1)]
}

/// The measured quantities of one return before it becomes a record.
struct Meas {
    /// Sensor-frame position (noisy).
    p: [f64; 2],
    /// Ego-motion-compensated radial velocity (m/s, positive receding).
    v_comp: f64,
    /// Radial velocity relative to the sensor.
    v_rel: f64,
    rcs: f64,
}

fn record(m: &Meas, id: i16, dyn_prop: i8, ambig: i8, invalid: i8, pdh0: i8) -> PcdPoint {
    let r = (m.p[0] * m.p[0] + m.p[1] * m.p[1]).sqrt().max(1e-6);
    let u = [m.p[0] / r, m.p[1] / r];
    let rms = |base: f64, per_m: f64| (base + per_m * r).round().clamp(0.0, 31.0) as i8;
    PcdPoint {
        x: m.p[0] as f32,
        y: m.p[1] as f32,
        z: 0.0,
        dyn_prop,
        id,
        rcs: m.rcs as f32,
        vx: (m.v_rel * u[0]) as f32,
        vy: (m.v_rel * u[1]) as f32,
        vx_comp: (m.v_comp * u[0]) as f32,
        vy_comp: (m.v_comp * u[1]) as f32,
        is_quality_valid: 1,
        ambig_state: ambig,
        x_rms: rms(3.0, 0.08),
        y_rms: rms(3.0, 0.12),
        invalid_state: invalid,
        pdh0,
        vx_rms: rms(3.0, 0.02),
        vy_rms: rms(3.0, 0.02),
    }
}

/// Measures a world point `w` moving with world velocity `v`: noisy polar position, radial
/// velocities along the measured line of sight.
fn measure(rng: &mut Rng, sensor: &SensorState, w: [f64; 2], v: [f64; 2], rcs: f64) -> Meas {
    let p = sensor.sensor_coords(w);
    let r = (p[0] * p[0] + p[1] * p[1]).sqrt();
    let az = p[1].atan2(p[0]);
    let r = r + 0.12 * rng.normal() + 0.002 * r * rng.normal();
    let az = az + 0.3f64.to_radians() * rng.normal();
    let p = [r * az.cos(), r * az.sin()];
    let u = sensor.world_dir([az.cos(), az.sin()]);
    let v_comp = v[0] * u[0] + v[1] * u[1] + 0.08 * rng.normal();
    let v_rel = v_comp - (sensor.vel[0] * u[0] + sensor.vel[1] * u[1]);
    Meas { p, v_comp, v_rel, rcs }
}

/// The state fields of a return on a real object: dyn_prop from its motion, mostly
/// unambiguous and valid.
fn object_states(rng: &mut Rng, speed: f64, v_comp: f64) -> (i8, i8, i8) {
    let dyn_prop = if speed > 0.5 {
        if v_comp.abs() < 0.3 * speed {
            6
        } else if v_comp < 0.0 {
            2
        } else {
            0
        }
    } else {
        pick(rng, &[1, 1, 1, 1, 3, 7])
    };
    let ambig = if rng.unit() < 0.03 {
        1
    } else if dyn_prop == 3 || (speed <= 0.5 && rng.unit() < 0.15) {
        4
    } else {
        3
    };
    let invalid = if rng.unit() < 0.08 { pick(rng, &[1, 4, 8, 9, 11, 16]) } else { 0 };
    (dyn_prop, ambig, invalid)
}

/// A return before it becomes a record: measurement, actor, (dyn_prop, ambig, invalid, pdh0).
type Pending = (Meas, Option<usize>, (i8, i8, i8, i8));

/// The corners of an actor's BEV box in world coordinates, counter-clockwise.
pub fn corners(state: &State, size: [f64; 3]) -> [[f64; 2]; 4] {
    let (hw, hl) = (size[0] / 2.0, size[1] / 2.0);
    [state.point([hl, hw]), state.point([-hl, hw]), state.point([-hl, -hw]), state.point([hl, -hw])]
}

/// Whether the segment from `a` to `b` passes through the BEV box of `state` / `size` (slab
/// test in the box frame, the box shrunk by 5 cm so that grazing rays pass).
pub fn segment_hits_box(a: [f64; 2], b: [f64; 2], state: &State, size: [f64; 3]) -> bool {
    let (s, c) = state.yaw.sin_cos();
    let local = |p: [f64; 2]| {
        let d = [p[0] - state.pos[0], p[1] - state.pos[1]];
        [c * d[0] + s * d[1], -s * d[0] + c * d[1]]
    };
    let (p, q) = (local(a), local(b));
    let half = [size[1] / 2.0 - 0.05, size[0] / 2.0 - 0.05];
    let (mut t0, mut t1) = (0.0f64, 1.0f64);
    for k in 0..2 {
        let d = q[k] - p[k];
        if d.abs() < 1e-12 {
            if p[k].abs() > half[k] {
                return false;
            }
        } else {
            let (mut ta, mut tb) = ((-half[k] - p[k]) / d, (half[k] - p[k]) / d);
            if ta > tb {
                std::mem::swap(&mut ta, &mut tb);
            }
            t0 = t0.max(ta);
            t1 = t1.min(tb);
            if t0 > t1 {
                return false;
            }
        }
    }
    true
}

/// Whether the line of sight to world point `w` is blocked by an actor other than `skip`
/// (radar sees a little under and around vehicles: 10 % of blocked returns survive).
fn occluded(
    rng: &mut Rng,
    sensor: &SensorState,
    w: [f64; 2],
    skip: Option<usize>,
    near: &[usize],
    actors: &[Actor],
    states: &[State],
) -> bool {
    let hit =
        near.iter().filter(|&&j| Some(j) != skip).any(|&j| segment_hits_box(sensor.pos, w, &states[j], actors[j].size));
    hit && rng.unit() < 0.9
}

/// Simulates one sweep. `actors[i]` pairs with `states[i]` (at the sweep's time).
pub fn sweep(
    rng: &mut Rng,
    sensor: &SensorState,
    actors: &[Actor],
    states: &[State],
    landmarks: &[Landmark],
) -> Vec<Return> {
    let mut out: Vec<Pending> = Vec::new();
    // Actors that can block a line of sight: those within 100 m.
    let near: Vec<usize> = (0..actors.len())
        .filter(|&j| {
            let d = [states[j].pos[0] - sensor.pos[0], states[j].pos[1] - sensor.pos[1]];
            d[0].hypot(d[1]) < 100.0
        })
        .collect();
    for (i, (a, st)) in actors.iter().zip(states).enumerate() {
        let c = sensor.sensor_coords(st.pos);
        let r = (c[0] * c[0] + c[1] * c[1]).sqrt();
        if !in_fov(c) || r < 1.0 {
            continue;
        }
        // Visible edges: those whose outward side faces the sensor.
        let k = corners(st, a.size);
        let mut edges = Vec::new();
        let mut total = 0.0;
        for e in 0..4 {
            let (p, q) = (k[e], k[(e + 1) % 4]);
            let d = [q[0] - p[0], q[1] - p[1]];
            let n = [d[1], -d[0]]; // outward for a counter-clockwise polygon
            let m = [(p[0] + q[0]) / 2.0 - sensor.pos[0], (p[1] + q[1]) / 2.0 - sensor.pos[1]];
            if n[0] * m[0] + n[1] * m[1] < 0.0 {
                let len = (d[0] * d[0] + d[1] * d[1]).sqrt();
                total += len;
                edges.push((p, d, len));
            }
        }
        if edges.is_empty() {
            continue;
        }
        let (base, scale) = match a.class {
            Class::Car => (3.5, 15.0),
            Class::Truck => (6.0, 15.0),
            Class::Pedestrian => (0.7, 10.0),
        };
        let lambda = base * (scale / r).min(1.6) + 0.15;
        let speed = (st.vel[0] * st.vel[0] + st.vel[1] * st.vel[1]).sqrt();
        for _ in 0..poisson(rng, lambda) {
            let mut u = rng.unit() * total;
            let mut w = edges[0].0;
            for &(p, d, len) in &edges {
                if u <= len {
                    w = [p[0] + d[0] * u / len, p[1] + d[1] * u / len];
                    break;
                }
                u -= len;
            }
            if occluded(rng, sensor, w, Some(i), &near, actors, states) {
                continue;
            }
            let offset = [w[0] - st.pos[0], w[1] - st.pos[1]];
            let (s, c) = st.yaw.sin_cos();
            let v = st.point_velocity([c * offset[0] + s * offset[1], -s * offset[0] + c * offset[1]]);
            let rcs = a.class.rcs_mean() + 4.0 * rng.normal();
            let m = measure(rng, sensor, w, v, rcs);
            let (dp, am, inv) = object_states(rng, speed, m.v_comp);
            // Multipath: a double bounce between object and ego appears at twice the range
            // with twice the radial velocity, weaker.
            if a.class != Class::Pedestrian && rng.unit() < 0.06 {
                let g = Meas {
                    p: [2.0 * m.p[0], 2.0 * m.p[1]],
                    v_comp: 2.0 * m.v_comp,
                    v_rel: 2.0 * m.v_rel,
                    rcs: m.rcs - 10.0 + 2.0 * rng.normal(),
                };
                let inv_g = if rng.unit() < 0.5 { 6 } else { 0 };
                let pdh0 = pick(rng, &[2, 3, 4, 5]);
                if in_fov(g.p) {
                    out.push((g, None, (dp, am, inv_g, pdh0)));
                }
            }
            out.push((m, Some(i), (dp, am, inv, 1)));
        }
    }
    for l in landmarks {
        let c = sensor.sensor_coords(l.pos);
        let r = (c[0] * c[0] + c[1] * c[1]).sqrt();
        if !in_fov(c) || !(1.0..=100.0).contains(&r) || rng.unit() > 0.9 * (50.0 / r).min(1.0) {
            continue;
        }
        if occluded(rng, sensor, l.pos, None, &near, actors, states) {
            continue;
        }
        let rcs = l.rcs + 3.0 * rng.normal();
        let m = measure(rng, sensor, l.pos, [0.0, 0.0], rcs);
        let dp = pick(rng, &[1, 1, 1, 3, 3, 7]);
        let am = if dp == 3 || rng.unit() < 0.2 { 4 } else { 3 };
        let inv = if rng.unit() < 0.1 { pick(rng, &[1, 3, 4, 8, 13]) } else { 0 };
        out.push((m, None, (dp, am, inv, 1)));
    }
    // False alarms anywhere in the beam: at least one, so no sweep is empty (the devkit
    // cannot read a file with zero points).
    let n_false = poisson(rng, 6.0).max(1);
    for _ in 0..n_false {
        let r = rng.uniform(1.5, 80.0);
        let az = rng.uniform(-PI / 3.0, PI / 3.0);
        let p = [r * az.cos(), r * az.sin()];
        let v_comp = 1.5 * rng.normal();
        let u = sensor.world_dir([az.cos(), az.sin()]);
        let v_rel = v_comp - (sensor.vel[0] * u[0] + sensor.vel[1] * u[1]);
        let m = Meas { p, v_comp, v_rel, rcs: -8.0 + 4.0 * rng.normal() };
        let dp = pick(rng, &[0, 1, 2, 3, 4, 5, 6, 7]);
        let am = pick(rng, &[0, 1, 2, 3, 3, 3, 4]);
        let inv = if rng.unit() < 0.5 { pick(rng, &[1, 2, 3, 5, 6, 7, 14]) } else { 0 };
        out.push((m, None, (dp, am, inv, pick(rng, &[3, 4, 5, 6, 7]))));
    }
    // The sensor reports the nearest clusters first and at most MAX_POINTS of them.
    out.sort_by(|a, b| {
        let ra = a.0.p[0].hypot(a.0.p[1]);
        let rb = b.0.p[0].hypot(b.0.p[1]);
        ra.total_cmp(&rb)
    });
    out.truncate(MAX_POINTS);
    out.iter()
        .enumerate()
        .map(|(id, (m, actor, (dp, am, inv, pdh0)))| Return {
            point: record(m, id as i16, *dp, *am, *inv, *pdh0),
            actor: *actor,
        })
        .collect()
}
