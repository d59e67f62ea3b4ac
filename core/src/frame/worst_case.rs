//! The frame that fills every capacity, for a latency bound an integrator can budget with
//! instead of a median (`kpbev bench --worst-case`, the C bench and soak).
//!
//! Every sensor, every sweep of its ring, every point of a sweep, all inside the time window
//! and the grid, each point in a cell of its own (so every point is an anchor at scale 0 and as
//! many cells as possible are occupied at every scale). Two layouts, because the stages' worst
//! cases pull apart: [`Layout::Spread`] puts the points evenly over the whole grid (every tile
//! of every conv active: the sparse CNN computes everything), [`Layout::Packed`] one a cell in a
//! square block (every radius search finds the most neighbours: full KPConv lists). Sensors sit
//! at the ego origin (identity poses), so sensor and ego coordinates are the same.
//!
//! Written once here, without allocation, so that the Rust bench and the C API build the same
//! points: a caller asks for one sweep at a time into its own buffer.

use crate::detector::{Capacities, RadarPoint};
use crate::error::{Capacity, Error};
use crate::model::config::Config;

/// How the points of a worst-case frame lie.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Layout {
    /// Evenly over the whole grid, one a cell (every cell once there are as many points).
    Spread,
    /// One a cell in a square block at the grid's centre.
    Packed,
}

impl Layout {
    /// Both, in report order.
    pub const ALL: [Layout; 2] = [Layout::Spread, Layout::Packed];

    /// What a report calls it.
    pub fn describe(self) -> &'static str {
        match self {
            Layout::Spread => "spread: one point a cell, evenly over the grid (every conv tile active)",
            Layout::Packed => "packed: one point a cell in a square block (full neighbour lists)",
        }
    }
}

/// The frame's time (µs): the newest sweeps carry it, so `detect` at this time sees them all.
pub const FRAME_US: u64 = 1_000_000;

/// Writes sweep `sweep` (0 = the oldest, up to `sweeps_per_sensor − 1` = the newest, taken at
/// [`FRAME_US`]) of sensor `sensor` of the worst-case frame of `layout` to
/// `out[..max_points_per_sweep]` and returns its timestamp (µs). Push the sweeps oldest first
/// (every sensor's sweep 0, then every sensor's sweep 1, …) with identity poses, then detect at
/// [`FRAME_US`]. The sweeps are spaced evenly inside the config's `max_age_us`.
///
/// Errors, writing nothing: `UnknownSensor` (`sensor ≥ max_sensors`), `CapacityExceeded` with
/// `SweepsPerSensor` (`sweep ≥ sweeps_per_sensor`), `OutputTooSmall` (`out` shorter than
/// `max_points_per_sweep`).
pub fn sweep(
    cfg: &Config,
    caps: &Capacities,
    layout: Layout,
    sweep: u32,
    sensor: u32,
    out: &mut [RadarPoint],
) -> Result<u64, Error> {
    let (s, r, p) = (caps.max_sensors as usize, caps.sweeps_per_sensor as usize, caps.max_points_per_sweep as usize);
    if sensor >= caps.max_sensors {
        return Err(Error::UnknownSensor { sensor_id: sensor, max_sensors: caps.max_sensors });
    }
    if sweep >= caps.sweeps_per_sensor {
        return Err(Error::CapacityExceeded {
            capacity: Capacity::SweepsPerSensor,
            limit: caps.sweeps_per_sensor as u64,
            requested: sweep as u64 + 1,
        });
    }
    let Some(out) = out.get_mut(..p) else {
        return Err(Error::OutputTooSmall { needed: p, given: out.len() });
    };
    let g = &cfg.grid;
    let (w, h) = (g.width(0).max(1), g.height(0).max(1));
    let cells = w.saturating_mul(h);
    // Points of the whole frame, and the first of this sweep (sweep-major, then sensor).
    let n = s.saturating_mul(r).saturating_mul(p).max(1);
    let first = (sweep as usize).saturating_mul(s).saturating_add(sensor as usize).saturating_mul(p);
    let side = ceil_sqrt(n).clamp(1, w);
    let (x0, y0) = ((w - side) / 2, h.saturating_sub(n.div_ceil(side)) / 2);
    for (j, d) in out.iter_mut().enumerate() {
        let i = first.saturating_add(j);
        let (cx, cy) = match layout {
            _ if n >= cells => (i % cells % w, i % cells / w),
            Layout::Spread => {
                let c = (i as u128 * cells as u128 / n as u128) as usize;
                (c % w, c / w)
            }
            Layout::Packed => (x0 + i % side, y0.saturating_add(i / side).min(h - 1)),
        };
        // Inside the cell, off its centre by a deterministic quarter cell at most.
        let jx = ((i.wrapping_mul(7919)) % 101) as f32 / 100.0 - 0.5;
        let jy = ((i.wrapping_mul(104_729)) % 103) as f32 / 102.0 - 0.5;
        *d = RadarPoint {
            x: g.x_min + (cx as f32 + 0.5 + 0.5 * jx) * g.cell,
            y: g.y_min + (cy as f32 + 0.5 + 0.5 * jy) * g.cell,
            v_r: (i % 21) as f32 - 10.0,
            rcs: (i % 13) as f32,
        };
    }
    let step = cfg.max_age_us / r.max(1) as u64;
    Ok(FRAME_US.saturating_sub((r - 1 - sweep as usize) as u64 * step))
}

/// The smallest `s` with `s² ≥ n`.
fn ceil_sqrt(n: usize) -> usize {
    let s = n.isqrt();
    if s.saturating_mul(s) < n {
        s + 1
    } else {
        s
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ceil_sqrt_is_the_smallest_root_not_below() {
        for n in 0..2000usize {
            let s = ceil_sqrt(n);
            assert!(s * s >= n && (s == 0 || (s - 1) * (s - 1) < n), "{n}: {s}");
        }
        assert_eq!(ceil_sqrt(usize::MAX), 1 << (usize::BITS / 2));
    }
}
