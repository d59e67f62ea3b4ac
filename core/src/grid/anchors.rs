//! Anchors of one scale (SPEC 2, 5): the non-empty cells, in order of their first point, with
//! each cell's point count and centroid, and each point's anchor.

use crate::error::Error;
use crate::grid::hash::CellTable;
use crate::model::config::Grid;

/// The cell `(ix, iy)` of a position at a scale, clamped into the grid (a point that rounds onto
/// the far edge belongs to the last cell).
#[inline]
pub fn cell_of(grid: &Grid, scale: usize, x: f32, y: f32) -> (usize, usize) {
    let s = grid.cell_at(scale);
    let w = grid.width(scale);
    let h = grid.height(scale);
    let ix = libm::floorf((x - grid.x_min) / s);
    let iy = libm::floorf((y - grid.y_min) / s);
    let clamp = |v: f32, n: usize| if v <= 0.0 { 0 } else { (v as usize).min(n.saturating_sub(1)) };
    (clamp(ix, w), clamp(iy, h))
}

/// The anchor position (cell centre) of cell `(ix, iy)`.
#[inline]
pub fn anchor_of(grid: &Grid, scale: usize, ix: usize, iy: usize) -> [f32; 2] {
    let s = grid.cell_at(scale);
    [grid.x_min + (ix as f32 + 0.5) * s, grid.y_min + (iy as f32 + 0.5) * s]
}

/// The anchors of one scale, in arena slices sized for the most anchors possible.
pub struct Anchors<'b> {
    /// Linear cell index `iy · W + ix` of each anchor.
    pub cell: &'b mut [u32],
    /// Points in each anchor's cell.
    pub count: &'b mut [u32],
    /// Centroid `[x, y]` of each anchor's points.
    pub centroid: &'b mut [f32],
    /// Number of anchors.
    pub len: usize,
}

/// Finds the anchors of `n` points at `scale`: fills `anchors` and `point_anchor` (the anchor
/// index of every point). Bounded by `n` and the table size. A cell that does not fit the table
/// or the anchor buffers (impossible with the planned capacities) is `Error::Internal`.
pub fn build_anchors(
    grid: &Grid,
    scale: usize,
    pos: &[f32],
    n: usize,
    table: &mut CellTable<'_>,
    anchors: &mut Anchors<'_>,
    point_anchor: &mut [u32],
) -> Result<(), Error> {
    let w = grid.width(scale);
    let cap = anchors.cell.len().min(anchors.count.len()).min(anchors.centroid.len() / 2);
    let mut len = 0usize;
    for (i, p) in pos.chunks_exact(2).take(n).enumerate() {
        let (ix, iy) = cell_of(grid, scale, p[0], p[1]);
        let key = (iy * w + ix) as u64;
        let slot = match table.insert(key) {
            Some((id, true)) if (id as usize) < cap => {
                let a = id as usize;
                if let (Some(c), Some(k), Some(m)) =
                    (anchors.cell.get_mut(a), anchors.count.get_mut(a), anchors.centroid.get_mut(2 * a..2 * a + 2))
                {
                    *c = key as u32;
                    *k = 0;
                    m[0] = 0.0;
                    m[1] = 0.0;
                }
                len = a + 1;
                id
            }
            Some((id, false)) => id,
            // The planned table and anchor buffers hold every cell.
            _ => return Err(Error::internal("build_anchors: the cell table or the anchor buffers are full")),
        };
        if let Some(pa) = point_anchor.get_mut(i) {
            *pa = slot;
        }
        let a = slot as usize;
        if let (Some(k), Some(m)) = (anchors.count.get_mut(a), anchors.centroid.get_mut(2 * a..2 * a + 2)) {
            *k += 1;
            m[0] += p[0];
            m[1] += p[1];
        }
    }
    for a in 0..len {
        let k = anchors.count.get(a).copied().unwrap_or(1).max(1) as f32;
        if let Some(m) = anchors.centroid.get_mut(2 * a..2 * a + 2) {
            m[0] /= k;
            m[1] /= k;
        }
    }
    anchors.len = len;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Three points in three cells, anchor buffers for two: the planned buffers always hold
    /// every cell, so this is a broken invariant.
    fn three_cells_two_anchors() -> (Result<(), Error>, usize) {
        let grid = Grid { x_min: 0.0, x_max: 4.0, y_min: 0.0, y_max: 4.0, cell: 1.0 };
        let pos = [0.5, 0.5, 1.5, 0.5, 2.5, 0.5];
        let (mut keys, mut vals) = ([0u64; 16], [0u32; 16]);
        let mut table = CellTable::new(&mut keys, &mut vals);
        let (mut cell, mut count, mut centroid) = ([0u32; 2], [0u32; 2], [0.0f32; 4]);
        let mut anchors = Anchors { cell: &mut cell, count: &mut count, centroid: &mut centroid, len: 0 };
        let mut pa = [0u32; 3];
        let r = build_anchors(&grid, 0, &pos, 3, &mut table, &mut anchors, &mut pa);
        (r, anchors.len)
    }

    #[cfg(debug_assertions)]
    #[test]
    #[should_panic(expected = "build_anchors: the cell table or the anchor buffers are full")]
    fn too_few_anchor_slots_fire_the_debug_assert() {
        let _ = three_cells_two_anchors();
    }

    #[cfg(not(debug_assertions))]
    #[test]
    fn too_few_anchor_slots_are_an_internal_error_in_release() {
        let (r, _) = three_cells_two_anchors();
        assert!(matches!(r, Err(Error::Internal { .. })));
    }
}
