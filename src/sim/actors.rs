//! The other road users: cars and trucks in the lanes beside and opposite the ego (each lane
//! at its own constant speed, so vehicles keep their spacing), parked cars at the kerb, and
//! pedestrians walking along the sidewalks or crossing the road.

use std::f64::consts::{FRAC_PI_2, PI};

use super::trajectory::{Road, State};
use crate::rng::Rng;

/// What an actor is.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Class {
    Car,
    Truck,
    Pedestrian,
}

impl Class {
    /// The nuScenes category.
    pub fn category(self) -> &'static str {
        match self {
            Class::Car => "vehicle.car",
            Class::Truck => "vehicle.truck",
            Class::Pedestrian => "human.pedestrian.adult",
        }
    }

    /// Mean RCS (dBsm) of one return.
    pub fn rcs_mean(self) -> f64 {
        match self {
            Class::Car => 6.0,
            Class::Truck => 14.0,
            Class::Pedestrian => -6.0,
        }
    }

    fn random_size(self, rng: &mut Rng) -> [f64; 3] {
        match self {
            Class::Car => [rng.uniform(1.75, 2.05), rng.uniform(4.1, 4.9), rng.uniform(1.45, 1.75)],
            Class::Truck => [rng.uniform(2.3, 2.6), rng.uniform(6.5, 10.0), rng.uniform(2.8, 3.6)],
            Class::Pedestrian => [rng.uniform(0.55, 0.75), rng.uniform(0.55, 0.8), rng.uniform(1.55, 1.9)],
        }
    }
}

/// How an actor moves (`s` is arc length along the road, `lateral` metres left of its centre).
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Motion {
    /// Along a lane at constant speed (`forward = false`: against the road's direction).
    Lane { lateral: f64, s0: f64, speed: f64, forward: bool },
    /// Standing still, at an angle `yaw_off` to the road.
    Parked { s: f64, lateral: f64, yaw_off: f64 },
    /// Walking across the road at `s`, from `lat0` to `-lat0`, starting at time `t0`.
    Crossing { s: f64, lat0: f64, speed: f64, t0: f64 },
}

/// One actor of a scene.
#[derive(Clone, Debug, PartialEq)]
pub struct Actor {
    pub class: Class,
    /// `[w, l, h]` (m).
    pub size: [f64; 3],
    pub motion: Motion,
}

impl Actor {
    fn pose(&self, road: &Road, t: f64) -> ([f64; 2], f64) {
        match self.motion {
            Motion::Lane { lateral, s0, speed, forward } => {
                let s = if forward { s0 + speed * t } else { s0 - speed * t };
                let (p, h) = road.point(s, lateral);
                (p, if forward { h } else { wrap(h + PI) })
            }
            Motion::Parked { s, lateral, yaw_off } => {
                let (p, h) = road.point(s, lateral);
                (p, wrap(h + yaw_off))
            }
            Motion::Crossing { s, lat0, speed, t0 } => {
                let walked = (speed * (t - t0)).clamp(0.0, 2.0 * lat0.abs());
                let lat = lat0 - lat0.signum() * walked;
                let (p, h) = road.point(s, lat);
                (p, wrap(h - lat0.signum() * FRAC_PI_2))
            }
        }
    }

    /// Centre, heading and their rates at scene time `t` (rates by a centred difference).
    pub fn state(&self, road: &Road, t: f64) -> State {
        const H: f64 = 1e-3;
        let (pos, yaw) = self.pose(road, t);
        let (p1, y1) = self.pose(road, t + H);
        let (p0, y0) = self.pose(road, t - H);
        State {
            pos,
            yaw,
            vel: [(p1[0] - p0[0]) / (2.0 * H), (p1[1] - p0[1]) / (2.0 * H)],
            yaw_rate: wrap(y1 - y0) / (2.0 * H),
        }
    }

    /// Whether the actor moves at all during the scene.
    pub fn is_parked(&self) -> bool {
        matches!(self.motion, Motion::Parked { .. })
    }
}

/// `a` wrapped into (−π, π].
pub fn wrap(a: f64) -> f64 {
    let mut a = a % (2.0 * PI);
    if a <= -PI {
        a += 2.0 * PI;
    } else if a > PI {
        a -= 2.0 * PI;
    }
    a
}

/// A random population around the ego's path from s = `s_from` to `s_to` (m of road), over a
/// scene of `duration` seconds. Right-hand traffic: the ego drives the lane at lateral 0, a
/// same-direction lane at −3.5 m, two oncoming lanes at +3.5 and +7 m, parking at −6.5 m and
/// sidewalks at −9 m and +10.5 m.
pub fn populate(rng: &mut Rng, s_from: f64, s_to: f64, ego_speed: f64, duration: f64) -> Vec<Actor> {
    let mut out = Vec::new();
    let lanes = [(-3.5, true), (3.5, false), (7.0, false)];
    for (lateral, forward) in lanes {
        let speed = if forward { (ego_speed + rng.uniform(-3.0, 3.0)).max(2.0) } else { rng.uniform(5.0, 13.0) };
        // Vehicles start spread so that the lane is populated where the ego drives.
        let travel = speed * duration;
        let (lo, hi) = if forward { (s_from - travel, s_to) } else { (s_from, s_to + travel) };
        let mut s = lo + rng.uniform(0.0, 30.0);
        while s < hi {
            let class = if rng.unit() < 0.15 { Class::Truck } else { Class::Car };
            let size = class.random_size(rng);
            out.push(Actor { class, size, motion: Motion::Lane { lateral, s0: s, speed, forward } });
            s += size[1] + rng.uniform(12.0, 60.0);
        }
    }
    let mut s = s_from + rng.uniform(0.0, 10.0);
    while s < s_to {
        if rng.unit() < 0.5 {
            let size = Class::Car.random_size(rng);
            let yaw_off = rng.uniform(-0.05, 0.05);
            out.push(Actor { class: Class::Car, size, motion: Motion::Parked { s, lateral: -6.5, yaw_off } });
            s += size[1] + rng.uniform(1.0, 4.0);
        } else {
            s += rng.uniform(4.0, 20.0);
        }
    }
    for lateral in [-9.0, 10.5] {
        let mut s = s_from + rng.uniform(0.0, 20.0);
        while s < s_to {
            let size = Class::Pedestrian.random_size(rng);
            let speed = rng.uniform(0.0, 1.6);
            let forward = rng.unit() < 0.5;
            let lat = lateral + rng.uniform(-0.8, 0.8);
            out.push(Actor {
                class: Class::Pedestrian,
                size,
                motion: Motion::Lane { lateral: lat, s0: s, speed, forward },
            });
            s += rng.uniform(8.0, 40.0);
        }
    }
    let crossings = (rng.unit() * 4.0) as usize;
    for _ in 0..crossings {
        let size = Class::Pedestrian.random_size(rng);
        let s = rng.uniform(s_from + 20.0, s_to);
        let lat0 = if rng.unit() < 0.5 { -9.0 } else { 10.5 };
        let motion = Motion::Crossing { s, lat0, speed: rng.uniform(1.0, 1.6), t0: rng.uniform(0.0, duration) };
        out.push(Actor { class: Class::Pedestrian, size, motion });
    }
    out
}
