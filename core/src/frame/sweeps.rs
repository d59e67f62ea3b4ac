//! Per-sensor sweep rings: the last `sweeps_per_sensor` sweeps of every sensor, in the arena.

use crate::frame::pose::Pose;

/// u64 words of one sweep's metadata: timestamp, point count, two poses of 7 f64 each.
pub const META_WORDS: usize = 16;
/// u64 words of one sensor's ring state: stored sweeps, next slot, newest timestamp.
pub const SENSOR_WORDS: usize = 3;
/// f32 values per stored point: x, y, v_r, rcs.
pub const POINT_FLOATS: usize = 4;

/// One radar return in the sensor frame: position (m), ego-motion compensated radial velocity
/// (m/s, positive = receding) and RCS (dBsm or the sensor's magnitude).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
#[repr(C)]
pub struct RadarPoint {
    /// Position x (m, sensor frame).
    pub x: f32,
    /// Position y (m, sensor frame).
    pub y: f32,
    /// Ego-motion compensated radial velocity (m/s, positive = receding).
    pub v_r: f32,
    /// Radar cross-section (dBsm or the sensor's magnitude).
    pub rcs: f32,
}

/// The rings of all sensors, borrowed from the arena.
pub struct SweepStore<'b> {
    /// Per ring slot: timestamp, point count and both poses (`META_WORDS` words).
    pub meta: &'b mut [u64],
    /// Per sensor: its ring's state (`SENSOR_WORDS` words).
    pub sensors: &'b mut [u64],
    /// Per ring slot: `per_sweep` points of `POINT_FLOATS` values.
    pub points: &'b mut [f32],
    /// Sweeps kept per sensor.
    pub rings: usize,
    /// Most points a sweep holds.
    pub per_sweep: usize,
}

/// One stored sweep.
pub struct SweepView<'s> {
    /// When it was taken.
    pub timestamp_us: u64,
    /// The sensor's mounting.
    pub sensor_to_ego: Pose,
    /// The ego pose at `timestamp_us`.
    pub ego_to_world: Pose,
    /// `n × [x, y, v_r, rcs]` in the sensor frame.
    pub points: &'s [f32],
}

fn put_pose(dst: &mut [u64], p: &Pose) {
    for (d, v) in dst.iter_mut().zip(p.translation.iter().chain(p.rotation.iter())) {
        *d = v.to_bits();
    }
}

fn get_pose(src: &[u64]) -> Pose {
    let mut v = [0.0f64; 7];
    for (d, s) in v.iter_mut().zip(src.iter()) {
        *d = f64::from_bits(*s);
    }
    Pose { translation: [v[0], v[1], v[2]], rotation: [v[3], v[4], v[5], v[6]] }
}

impl SweepStore<'_> {
    /// Stored sweeps of `sensor` and its newest timestamp (None before its first sweep).
    pub fn newest(&self, sensor: usize) -> Option<u64> {
        let s = self.sensors.get(sensor * SENSOR_WORDS..sensor * SENSOR_WORDS + SENSOR_WORDS)?;
        if s.first().copied().unwrap_or(0) == 0 {
            None
        } else {
            s.get(2).copied()
        }
    }

    /// Number of stored sweeps of `sensor`.
    pub fn count(&self, sensor: usize) -> usize {
        self.sensors.get(sensor * SENSOR_WORDS).copied().unwrap_or(0) as usize
    }

    /// Stores a sweep of `sensor`, replacing its oldest when the ring is full. The caller has
    /// validated everything (sensor id, point count, poses, order), so this cannot fail: a
    /// sensor or a sweep beyond the planned rings is a broken invariant (a `debug_assert!` in
    /// debug builds; in release the sweep is not stored).
    pub fn push(&mut self, sensor: usize, timestamp_us: u64, s2e: &Pose, e2w: &Pose, pts: &[RadarPoint]) {
        debug_assert!(pts.len() <= self.per_sweep, "SweepStore::push: more points than a ring slot holds");
        let base = sensor * SENSOR_WORDS;
        let Some(st) = self.sensors.get_mut(base..base + SENSOR_WORDS) else {
            debug_assert!(false, "SweepStore::push: sensor {sensor} beyond the planned rings");
            return;
        };
        let count = st[0] as usize;
        let next = st[1] as usize % self.rings.max(1);
        st[0] = (count + 1).min(self.rings) as u64;
        st[1] = ((next + 1) % self.rings.max(1)) as u64;
        st[2] = timestamp_us;
        let slot = sensor * self.rings + next;
        if let Some(m) = self.meta.get_mut(slot * META_WORDS..slot * META_WORDS + META_WORDS) {
            m[0] = timestamp_us;
            m[1] = pts.len() as u64;
            put_pose(&mut m[2..9], s2e);
            put_pose(&mut m[9..16], e2w);
        } else {
            debug_assert!(false, "SweepStore::push: metadata shorter than the planned rings");
        }
        let stride = self.per_sweep * POINT_FLOATS;
        if let Some(dst) = self.points.get_mut(slot * stride..slot * stride + stride) {
            for (d, p) in dst.chunks_exact_mut(POINT_FLOATS).zip(pts.iter()) {
                d.copy_from_slice(&[p.x, p.y, p.v_r, p.rcs]);
            }
        } else {
            debug_assert!(false, "SweepStore::push: point store shorter than the planned rings");
        }
    }

    /// The sweep of `sensor` that is `age` sweeps older than its newest (0 = newest).
    pub fn sweep(&self, sensor: usize, age: usize) -> Option<SweepView<'_>> {
        let count = self.count(sensor);
        if age >= count || self.rings == 0 {
            return None;
        }
        let next = self.sensors.get(sensor * SENSOR_WORDS + 1).copied()? as usize;
        let idx = (next + self.rings - 1 - age % self.rings) % self.rings;
        let slot = sensor * self.rings + idx;
        let m = self.meta.get(slot * META_WORDS..slot * META_WORDS + META_WORDS)?;
        let n = (m[1] as usize).min(self.per_sweep);
        let stride = self.per_sweep * POINT_FLOATS;
        let points = self.points.get(slot * stride..slot * stride + n * POINT_FLOATS)?;
        Some(SweepView {
            timestamp_us: m[0],
            sensor_to_ego: get_pose(&m[2..9]),
            ego_to_world: get_pose(&m[9..16]),
            points,
        })
    }

    /// Forgets every sweep of every sensor.
    pub fn clear(&mut self) {
        self.sensors.fill(0);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// One sensor's rings (2 sweeps of 2 points); pushes to `sensor`, returns the store's words.
    fn push_to(sensor: usize, points: usize) -> ([u64; SENSOR_WORDS], usize) {
        let (mut meta, mut sensors, mut store) = ([0u64; 2 * META_WORDS], [0u64; SENSOR_WORDS], [0.0f32; 16]);
        let mut s = SweepStore { meta: &mut meta, sensors: &mut sensors, points: &mut store, rings: 2, per_sweep: 2 };
        let pts = [RadarPoint { x: 1.0, y: 2.0, v_r: 0.0, rcs: 3.0 }; 3];
        s.push(sensor, 10, &Pose::IDENTITY, &Pose::IDENTITY, &pts[..points]);
        let n = s.sweep(0, 0).map_or(0, |v| v.points.len() / POINT_FLOATS);
        (sensors, n)
    }

    #[test]
    fn a_valid_push_is_stored() {
        assert_eq!(push_to(0, 2), ([1, 1, 10], 2));
    }

    #[cfg(debug_assertions)]
    #[test]
    #[should_panic(expected = "SweepStore::push: sensor 1 beyond the planned rings")]
    fn a_sensor_beyond_the_rings_fires_the_debug_assert() {
        push_to(1, 1);
    }

    #[cfg(debug_assertions)]
    #[test]
    #[should_panic(expected = "SweepStore::push: more points than a ring slot holds")]
    fn more_points_than_a_slot_fire_the_debug_assert() {
        push_to(0, 3);
    }

    #[cfg(not(debug_assertions))]
    #[test]
    fn a_broken_push_changes_nothing_or_is_cut_in_release() {
        assert_eq!(push_to(1, 1), ([0; SENSOR_WORDS], 0));
        assert_eq!(push_to(0, 3), ([1, 1, 10], 2));
    }
}
