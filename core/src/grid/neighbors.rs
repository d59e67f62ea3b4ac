//! Bounded radius-neighbour search (SPEC 3): all points within ρ of a query (‖x_i − q‖ ≤ ρ,
//! compared as squared f32 distances), at most `max_neighbors` of them, the nearest, ties by
//! lower point index; the kept indices are returned in increasing index order.
//!
//! The points are bucketed once per radius into square cells of side ρ (open-addressing
//! table + a stable counting sort), so a query visits only the 3 × 3 cells around it.

use crate::error::prefix_mut;
use crate::grid::hash::{CellTable, EMPTY};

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

/// The table key of cell `(cx, cy)`: 32 bits of each, so cells 2^32 apart share a key (their
/// points are then candidates of each other's queries, which the distance test rejects). The
/// one cell whose bits are the table's reserved key (`(-1, -1)` modulo 2^32: e.g. saturated
/// cells of a tiny radius) shares the key of `(2^31, 2^31)` instead: a cell outside its 3 × 3
/// neighbourhood, so that no query visits one bucket twice.
#[inline]
fn key(cx: i64, cy: i64) -> u64 {
    let k = (((cy as u64) & 0xFFFF_FFFF) << 32) | ((cx as u64) & 0xFFFF_FFFF);
    if k == EMPTY {
        0x8000_0000_8000_0000
    } else {
        k
    }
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
                // Wrapping: `bin` saturates far-out cells to i64::MAX and `key` keeps 32 bits of
                // each, so the sum is wanted modulo 2^32 anyway (exact, no overflow panic).
                let Some(b) = self.table.get(key(cx.wrapping_add(dx), cy.wrapping_add(dy))) else { continue };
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
