//! The road and the ego vehicle's motion along it. The road is a smooth curve given by its
//! curvature as a function of arc length (gentle urban bends), sampled every 0.5 m; the ego
//! drives its centre lane with a smoothly varying speed.

use std::f64::consts::PI;

use crate::rng::Rng;

/// Arc-length step of the sampled road (m).
const DS: f64 = 0.5;

/// A planar pose with its time derivatives (world frame).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct State {
    pub pos: [f64; 2],
    pub yaw: f64,
    /// Velocity of the origin (m/s).
    pub vel: [f64; 2],
    /// Yaw rate (rad/s).
    pub yaw_rate: f64,
}

impl State {
    /// A point fixed to the body at `offset` (body frame) in world coordinates.
    pub fn point(&self, offset: [f64; 2]) -> [f64; 2] {
        let (s, c) = self.yaw.sin_cos();
        [self.pos[0] + c * offset[0] - s * offset[1], self.pos[1] + s * offset[0] + c * offset[1]]
    }

    /// World velocity of a body-fixed point at `offset` (`v + ω × r`).
    pub fn point_velocity(&self, offset: [f64; 2]) -> [f64; 2] {
        let (s, c) = self.yaw.sin_cos();
        let r = [c * offset[0] - s * offset[1], s * offset[0] + c * offset[1]];
        [self.vel[0] - self.yaw_rate * r[1], self.vel[1] + self.yaw_rate * r[0]]
    }
}

/// A road centre line `(x, y, heading)` by arc length, from `s_min` to `s_max`.
#[derive(Clone, Debug)]
pub struct Road {
    s_min: f64,
    xs: Vec<[f64; 3]>,
    kappa: Vec<f64>,
}

impl Road {
    /// A random road through `origin` (at s = 0) with heading `yaw0` there.
    pub fn random(rng: &mut Rng, origin: [f64; 2], yaw0: f64, s_min: f64, s_max: f64) -> Road {
        // Curvature: a slow bend plus a shorter wiggle, at most ~1/80 m⁻¹.
        let a1 = rng.uniform(-1.0 / 120.0, 1.0 / 120.0);
        let l1 = rng.uniform(200.0, 500.0);
        let p1 = rng.uniform(0.0, 2.0 * PI);
        let a2 = rng.uniform(-1.0 / 400.0, 1.0 / 400.0);
        let l2 = rng.uniform(60.0, 120.0);
        let p2 = rng.uniform(0.0, 2.0 * PI);
        let kappa_at = |s: f64| a1 * (2.0 * PI * s / l1 + p1).sin() + a2 * (2.0 * PI * s / l2 + p2).sin();
        let n = ((s_max - s_min) / DS).ceil() as usize + 1;
        let i0 = ((-s_min) / DS).round() as usize;
        let mut xs = vec![[0.0; 3]; n];
        let kappa: Vec<f64> = (0..n).map(|i| kappa_at(s_min + i as f64 * DS)).collect();
        xs[i0] = [origin[0], origin[1], yaw0];
        // Midpoint integration forwards and backwards from s = 0.
        for i in i0 + 1..n {
            let [x, y, h] = xs[i - 1];
            let hm = h + 0.5 * DS * kappa[i - 1];
            xs[i] = [x + DS * hm.cos(), y + DS * hm.sin(), h + 0.5 * DS * (kappa[i - 1] + kappa[i])];
        }
        for i in (0..i0).rev() {
            let [x, y, h] = xs[i + 1];
            let hm = h - 0.5 * DS * kappa[i + 1];
            xs[i] = [x - DS * hm.cos(), y - DS * hm.sin(), h - 0.5 * DS * (kappa[i + 1] + kappa[i])];
        }
        Road { s_min, xs, kappa }
    }

    fn at(&self, s: f64) -> ([f64; 3], f64) {
        let u = ((s - self.s_min) / DS).clamp(0.0, (self.xs.len() - 1) as f64);
        let i = (u.floor() as usize).min(self.xs.len() - 2);
        let f = u - i as f64;
        let (a, b) = (self.xs[i], self.xs[i + 1]);
        let lerp = |k: usize| a[k] + f * (b[k] - a[k]);
        ([lerp(0), lerp(1), lerp(2)], self.kappa[i] + f * (self.kappa[i + 1] - self.kappa[i]))
    }

    /// The point at arc length `s`, `lateral` metres to the left, and the road heading there.
    pub fn point(&self, s: f64, lateral: f64) -> ([f64; 2], f64) {
        let ([x, y, h], _) = self.at(s);
        ([x - lateral * h.sin(), y + lateral * h.cos()], h)
    }

    /// The curvature at `s` (1/m, positive = turning left).
    pub fn curvature(&self, s: f64) -> f64 {
        self.at(s).1
    }
}

/// The ego's speed profile `v(t) = v0 + a sin(2πt/T + φ)` (never negative) and its integral.
#[derive(Clone, Copy, Debug)]
pub struct Ego {
    pub v0: f64,
    pub a: f64,
    pub period: f64,
    pub phase: f64,
}

impl Ego {
    /// A random profile: mean 3..13 m/s, varying by up to ±3 m/s over 8..20 s.
    pub fn random(rng: &mut Rng) -> Ego {
        let v0 = rng.uniform(3.0, 13.0);
        let a = rng.uniform(0.0, (v0 - 1.0).min(3.0));
        Ego { v0, a, period: rng.uniform(8.0, 20.0), phase: rng.uniform(0.0, 2.0 * PI) }
    }

    /// Speed at scene time `t` (s).
    pub fn speed(&self, t: f64) -> f64 {
        self.v0 + self.a * (2.0 * PI * t / self.period + self.phase).sin()
    }

    /// Distance driven since t = 0.
    pub fn distance(&self, t: f64) -> f64 {
        let w = 2.0 * PI / self.period;
        self.v0 * t - self.a / w * ((w * t + self.phase).cos() - self.phase.cos())
    }

    /// The ego's state at scene time `t` on `road`'s centre line.
    pub fn state(&self, road: &Road, t: f64) -> State {
        let s = self.distance(t);
        let (pos, yaw) = road.point(s, 0.0);
        let v = self.speed(t);
        State { pos, yaw, vel: [v * yaw.cos(), v * yaw.sin()], yaw_rate: v * road.curvature(s) }
    }
}
