//! The core's radius index (`core/src/grid/neighbors.rs`) against a brute-force search, and
//! its broken-invariant path, on buffers from `common::IndexBufs`.

use kpbev::rng::Rng;
use kpbev_core::internal::grid::neighbors::RadiusIndex;

use crate::common::IndexBufs;

/// Every point within `r` of `q`, the nearest `cap` (ties by lower index), in index order.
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

/// Builds the index of `pos` (cells of `r` from `origin`) and checks every point's query, with
/// room for `cap` neighbours, against [`brute`]: the list and whether it was truncated.
fn check_every_query(pos: &[f32], origin: [f32; 2], r: f32, cap: usize, what: &str) {
    let n = pos.len() / 2;
    let mut bufs = IndexBufs::new(n);
    let idx = RadiusIndex::build(bufs.buffers(), pos, n, origin, r);
    let (mut cand, mut out) = (vec![0u64; n], vec![0u32; cap]);
    for qi in 0..n {
        let q = [pos[2 * qi], pos[2 * qi + 1]];
        let (k, trunc) = idx.query(pos, q, &mut cand, &mut out);
        assert_eq!(&out[..k], &brute(pos, q, r, cap)[..], "{what}, query {qi}");
        assert_eq!(trunc, brute(pos, q, r, usize::MAX).len() > cap, "{what}, query {qi}");
    }
}

#[test]
fn matches_brute_force_with_cap_and_ties() {
    let mut rng = Rng::new(0x1234_5678);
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
                pos.push(rng.uniform(-10.0, 10.0) as f32);
                pos.push(rng.uniform(-10.0, 10.0) as f32);
            }
        }
        let r = 0.5 + (trial % 5) as f32;
        check_every_query(&pos, [-10.0, -10.0], r, 1 + trial % 9, &format!("trial {trial}"));
    }
}

#[test]
fn a_point_at_exactly_the_radius_is_a_neighbour() {
    // An integer lattice: many points lie at exactly 1, 2 or sqrt(2) from a lattice query.
    let pos: Vec<f32> = (0..49).flat_map(|i| [(i % 7) as f32, (i / 7) as f32]).collect();
    for (r, cap) in [(1.0, 64), (2.0, 64), (2.0, 6), (2f32.sqrt(), 64)] {
        check_every_query(&pos, [0.0, 0.0], r, cap, &format!("r {r} cap {cap}"));
    }
}

#[test]
fn a_radius_too_small_for_the_cells_saturates_without_overflow() {
    // With r = 1e-20 every cell index saturates to ±i64::MAX: the 3 × 3 cells around a query
    // wrap to the far side (no overflow in debug builds) and alias other points' cells, which
    // the distance test then rejects.
    let pos = [1.0f32, 1.0, 1.0, 1.0, -3.0, 2.0, 50.0, -40.0, -7.0, -7.0];
    check_every_query(&pos, [0.0, 0.0], 1e-20, 8, "r 1e-20");
    // The twin points find each other.
    assert_eq!(brute(&pos, [1.0, 1.0], 1e-20, 8), [0, 1]);
}

/// The query at (0.5, 0.5) of an index over `pos` whose cell table has `slots` slots.
fn build_with_table(slots: usize, pos: &[f32], n: usize) -> (usize, bool) {
    let mut bufs = IndexBufs::with_slots(slots, n);
    let idx = RadiusIndex::build(bufs.buffers(), pos, n, [0.0, 0.0], 1.0);
    let (mut cand, mut out) = (vec![0u64; n], vec![0u32; n]);
    idx.query(pos, [0.5, 0.5], &mut cand, &mut out)
}

/// Points in 3 distinct cells, a table of 2 slots: more cells than the planned table can hold
/// is a broken invariant.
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
