//! Frame aggregation (SPEC 1): every sensor's sweeps inside the time window, moved into the
//! reference ego frame with full 3D transforms, cropped to the grid, with `dt` and normalised
//! features `[x, y, v_r, rcs, dt]`.

use crate::frame::pose::Pose;
use crate::frame::sweeps::{SweepStore, POINT_FLOATS};
use crate::model::config::{Config, RAW_FEATURES};
use crate::num::Elem;
use crate::stats::FrameStats;

/// Order of the frame's points: sensors by id, each sensor's sweeps newest first, each sweep's
/// points as pushed. Writes positions (`2 × n`, metres, reference ego frame) and features
/// (`n × stride`, the first 5 columns) and returns `n`.
#[allow(clippy::too_many_arguments)]
pub fn aggregate<T: Elem>(
    store: &SweepStore<'_>,
    sensors: usize,
    cfg: &Config,
    t_ref_us: u64,
    ego_to_world_ref: &Pose,
    pos: &mut [f32],
    feat: &mut [T],
    stride: usize,
    stats: &mut FrameStats,
) -> usize {
    let g = &cfg.grid;
    let world_to_ref = ego_to_world_ref.matrix().inverse();
    let oldest = t_ref_us.saturating_sub(cfg.max_age_us);
    let newest = t_ref_us.saturating_add(cfg.max_lead_us);
    let mut n = 0usize;
    for sensor in 0..sensors {
        for age in 0..store.count(sensor) {
            let Some(sw) = store.sweep(sensor, age) else { break };
            if sw.timestamp_us < oldest || sw.timestamp_us > newest {
                stats.sweeps_outside_window += 1;
                continue;
            }
            stats.sweeps_used += 1;
            let m = world_to_ref.compose(&sw.ego_to_world.matrix()).compose(&sw.sensor_to_ego.matrix());
            let dt = ((t_ref_us as i128 - sw.timestamp_us as i128) as f64 * 1e-6) as f32;
            for p in sw.points.chunks_exact(POINT_FLOATS) {
                stats.points_in += 1;
                let (x, y, v_r, rcs) = (p[0], p[1], p[2], p[3]);
                if !(x.is_finite() && y.is_finite() && v_r.is_finite() && rcs.is_finite()) {
                    stats.points_dropped_nonfinite += 1;
                    continue;
                }
                let q = m.apply([x as f64, y as f64, 0.0]);
                let (qx, qy) = (q[0] as f32, q[1] as f32);
                let inside = qx >= g.x_min && qx < g.x_max && qy >= g.y_min && qy < g.y_max;
                if !inside {
                    stats.points_dropped_outside_grid += 1;
                    continue;
                }
                // A finite value can still normalise to ∞ in the grid's precision (an f16 RCS
                // of 1e6): such a point is dropped like a NaN one, so no ∞ enters the network.
                let raw = [qx, qy, v_r, rcs, dt];
                let mut f = [T::default(); RAW_FEATURES];
                for (c, d) in f.iter_mut().enumerate() {
                    *d = T::from_f32((raw[c] - cfg.feature_mean[c]) / cfg.feature_std[c]);
                }
                if !f.iter().all(|v| v.to_f32().is_finite()) {
                    stats.points_dropped_nonfinite += 1;
                    continue;
                }
                let (Some(pd), Some(fd)) =
                    (pos.get_mut(2 * n..2 * n + 2), feat.get_mut(n * stride..n * stride + RAW_FEATURES))
                else {
                    // The arena holds every stored point: `sensors × rings × max_points_per_sweep`.
                    debug_assert!(false, "aggregate: more points than the frame arena holds");
                    break;
                };
                pd.copy_from_slice(&[qx, qy]);
                fd.copy_from_slice(&f);
                n += 1;
            }
        }
    }
    stats.points_used = n as u32;
    n
}
