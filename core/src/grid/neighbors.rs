//! Bounded radius-neighbour search (SPEC 3): all points within ρ of a query (‖x_i − q‖ ≤ ρ,
//! compared as squared f32 distances), at most `max_neighbors` of them, the nearest, ties by
//! lower point index; the kept indices are returned in increasing index order.
//!
//! The points are bucketed once per radius into square cells of side ρ (open-addressing
//! table + a stable counting sort), so a query visits only the 3 × 3 cells around it.

use crate::error::prefix_mut;
use crate::grid::hash::CellTable;

/// Scratch for one index over `n` points, borrowed from the arena.
pub struct IndexBuffers<'b> {
    pub keys: &'b mut [u64],
    pub vals: &'b mut [u32],
    /// `n + 1` bucket starts.
    pub start: &'b mut [u32],
    /// `n`: per-bucket fill cursors.
    pub fill: &'b mut [u32],
    /// `n`: bucket of each point.
    pub bucket: &'b mut [u32],
    /// `n`: point indices grouped by bucket, increasing within a bucket.
    pub order: &'b mut [u32],
}

impl IndexBuffers<'_> {
    /// The same buffers, borrowed again: one index at a time (the preprocessing's, then each
    /// renderer's) is built in them.
    pub fn reborrow(&mut self) -> IndexBuffers<'_> {
        IndexBuffers {
            keys: &mut *self.keys,
            vals: &mut *self.vals,
            start: &mut *self.start,
            fill: &mut *self.fill,
            bucket: &mut *self.bucket,
            order: &mut *self.order,
        }
    }
}

/// A built index.
pub struct RadiusIndex<'b> {
    table: CellTable<'b>,
    start: &'b [u32],
    order: &'b [u32],
    origin: [f32; 2],
    radius: f32,
}

#[inline]
fn bin(v: f32, origin: f32, r: f32) -> i64 {
    libm::floorf((v - origin) / r) as i64
}

#[inline]
fn key(cx: i64, cy: i64) -> u64 {
    (((cy as u64) & 0xFFFF_FFFF) << 32) | ((cx as u64) & 0xFFFF_FFFF)
}

impl<'b> RadiusIndex<'b> {
    /// Buckets `n` points (`pos` = 2 × n) for searches of radius `radius` (> 0).
    pub fn build(buf: IndexBuffers<'b>, pos: &[f32], n: usize, origin: [f32; 2], radius: f32) -> RadiusIndex<'b> {
        let IndexBuffers { keys, vals, start, fill, bucket, order } = buf;
        let mut table = CellTable::new(keys, vals);
        let n = n.min(pos.len() / 2).min(fill.len()).min(bucket.len()).min(order.len());
        fill.iter_mut().take(n).for_each(|f| *f = 0);
        for (i, p) in pos.chunks_exact(2).take(n).enumerate() {
            let k = key(bin(p[0], origin[0], radius), bin(p[1], origin[1], radius));
            let b = match table.insert(k) {
                Some((b, _)) => b,
                // No `Result` on this path: the planned table holds a bucket per point.
                None => {
                    debug_assert!(false, "RadiusIndex::build: the cell table is full");
                    u32::MAX
                }
            };
            if let Some(d) = bucket.get_mut(i) {
                *d = b;
            }
            if let Some(f) = fill.get_mut(b as usize) {
                *f += 1;
            }
        }
        let buckets = table.len() as usize;
        let mut acc = 0u32;
        for b in 0..buckets.min(start.len().saturating_sub(1)) {
            if let Some(s) = start.get_mut(b) {
                *s = acc;
            }
            let c = fill.get(b).copied().unwrap_or(0);
            acc += c;
            if let Some(f) = fill.get_mut(b) {
                *f = 0;
            }
        }
        if let Some(s) = start.get_mut(buckets) {
            *s = acc;
        }
        for i in 0..n {
            let b = bucket.get(i).copied().unwrap_or(u32::MAX) as usize;
            let (Some(s), Some(f)) = (start.get(b).copied(), fill.get_mut(b)) else { continue };
            if let Some(o) = order.get_mut((s + *f) as usize) {
                *o = i as u32;
            }
            *f += 1;
        }
        RadiusIndex { table, start, order, origin, radius }
    }

    /// The neighbours of `q` within the index's radius: writes at most `out.len()` indices (the
    /// nearest; ties by lower index) in increasing index order into `out`, using `cand` (≥ n
    /// entries) as scratch. Returns `(count, truncated)`.
    pub fn query(&self, pos: &[f32], q: [f32; 2], cand: &mut [u64], out: &mut [u32]) -> (usize, bool) {
        let r2 = self.radius * self.radius;
        let cx = bin(q[0], self.origin[0], self.radius);
        let cy = bin(q[1], self.origin[1], self.radius);
        let mut m = 0usize;
        for dy in -1..=1i64 {
            for dx in -1..=1i64 {
                let Some(b) = self.table.get(key(cx + dx, cy + dy)) else { continue };
                let b = b as usize;
                let (Some(&s), Some(&e)) = (self.start.get(b), self.start.get(b + 1)) else { continue };
                let Some(members) = self.order.get(s as usize..e as usize) else { continue };
                for &i in members {
                    let Some(p) = pos.get(2 * i as usize..2 * i as usize + 2) else { continue };
                    let (ex, ey) = (p[0] - q[0], p[1] - q[1]);
                    let d2 = ex * ex + ey * ey;
                    if d2 <= r2 {
                        if let Some(c) = cand.get_mut(m) {
                            *c = ((d2.to_bits() as u64) << 32) | i as u64;
                            m += 1;
                        }
                    }
                }
            }
        }
        let cap = out.len();
        // `m` only grows where `cand[m]` exists.
        let cand = prefix_mut(cand, m, "RadiusIndex::query: more candidates than scratch");
        let truncated = m > cap;
        let kept = if truncated && cap > 0 {
            cand.select_nth_unstable(cap - 1);
            cap
        } else {
            m.min(cap)
        };
        for (o, c) in out.iter_mut().zip(cand.iter()).take(kept) {
            *o = (*c & 0xFFFF_FFFF) as u32;
        }
        if let Some(o) = out.get_mut(..kept) {
            o.sort_unstable();
        }
        (kept, truncated)
    }
}

#[cfg(test)]
mod tests {
    extern crate std;
    use super::*;
    use crate::test_rng::Rng;
    use std::vec;
    use std::vec::Vec;

    /// An index's buffers for `n` points and a cell table of `slots`, owned.
    struct Owned {
        keys: Vec<u64>,
        vals: Vec<u32>,
        start: Vec<u32>,
        fill: Vec<u32>,
        bucket: Vec<u32>,
        order: Vec<u32>,
    }

    impl Owned {
        fn new(slots: usize, n: usize) -> Self {
            let (keys, vals) = (vec![0; slots], vec![0; slots]);
            Owned { keys, vals, start: vec![0; n + 1], fill: vec![0; n], bucket: vec![0; n], order: vec![0; n] }
        }

        fn build(&mut self, pos: &[f32], n: usize, origin: [f32; 2], radius: f32) -> RadiusIndex<'_> {
            let Owned { keys, vals, start, fill, bucket, order } = self;
            RadiusIndex::build(IndexBuffers { keys, vals, start, fill, bucket, order }, pos, n, origin, radius)
        }
    }

    fn brute(pos: &[f32], q: [f32; 2], r: f32, cap: usize) -> Vec<u32> {
        let mut v: Vec<(u32, u32)> = pos
            .chunks_exact(2)
            .enumerate()
            .filter_map(|(i, p)| {
                let (ex, ey) = (p[0] - q[0], p[1] - q[1]);
                let d2 = ex * ex + ey * ey;
                (d2 <= r * r).then_some((d2.to_bits(), i as u32))
            })
            .collect();
        v.sort();
        v.truncate(cap);
        let mut idx: Vec<u32> = v.into_iter().map(|x| x.1).collect();
        idx.sort();
        idx
    }

    #[test]
    fn matches_brute_force_with_cap_and_ties() {
        let mut rng = Rng(0x1234_5678);
        for trial in 0..40 {
            let n = 50 + trial * 7;
            let mut pos = Vec::new();
            for i in 0..n {
                // Every fifth point duplicates an earlier one: exact distance ties.
                if i % 5 == 4 {
                    let (a, b) = (pos[2 * i - 2], pos[2 * i - 1]);
                    pos.push(a);
                    pos.push(b);
                } else {
                    pos.push(rng.range(-10.0, 10.0));
                    pos.push(rng.range(-10.0, 10.0));
                }
            }
            let r = 0.5 + (trial % 5) as f32;
            let cap = 1 + trial % 9;
            let mut bufs = Owned::new(1024, n);
            let idx = bufs.build(&pos, n, [-10.0, -10.0], r);
            let mut cand = vec![0u64; n];
            let mut out = vec![0u32; cap];
            for qi in 0..n {
                let q = [pos[2 * qi], pos[2 * qi + 1]];
                let (k, trunc) = idx.query(&pos, q, &mut cand, &mut out);
                let want = brute(&pos, q, r, cap);
                assert_eq!(&out[..k], &want[..], "trial {trial} query {qi}");
                let all = brute(&pos, q, r, usize::MAX).len();
                assert_eq!(trunc, all > cap);
            }
        }
    }

    /// The query at (0.5, 0.5) of an index over `pos` whose cell table has `slots` slots.
    fn build_with_table(slots: usize, pos: &[f32], n: usize) -> (usize, bool) {
        let mut bufs = Owned::new(slots, n);
        let idx = bufs.build(pos, n, [0.0, 0.0], 1.0);
        let (mut cand, mut out) = (vec![0u64; n], vec![0u32; n]);
        idx.query(pos, [0.5, 0.5], &mut cand, &mut out)
    }

    /// Points in 3 distinct cells, a table of 2 slots: more cells than the planned table can
    /// hold is a broken invariant.
    const THREE_CELLS: [f32; 6] = [0.5, 0.5, 5.5, 0.5, 9.5, 9.5];

    #[cfg(debug_assertions)]
    #[test]
    #[should_panic(expected = "RadiusIndex::build: the cell table is full")]
    fn a_full_table_fires_the_debug_assert() {
        build_with_table(2, &THREE_CELLS, 3);
    }

    #[cfg(not(debug_assertions))]
    #[test]
    fn a_full_table_drops_the_point_in_release() {
        // The point of the first cell is still found; the one left out of the table is not.
        assert_eq!(build_with_table(2, &THREE_CELLS, 3), (1, false));
    }
}
