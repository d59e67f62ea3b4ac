//! Grid renderers (SPEC 5): PointPillars and KPBEV, one per scale with its own weights.

pub mod kpbev;
pub mod pillars;

use crate::grid::anchors::Anchors;
use crate::num::Elem;

/// Marks the anchors' cells in `mask` (one byte per cell, cleared first): where the grid that
/// [`scatter`] wrote may be nonzero.
pub fn mark(anchors: &Anchors<'_>, mask: &mut [u8]) {
    mask.fill(0);
    for &cell in anchors.cell.iter().take(anchors.len) {
        if let Some(m) = mask.get_mut(cell as usize) {
            *m = 1;
        }
    }
}

/// Writes anchor `a`'s features (`rows`, `c` per anchor) to its cell of the `[c, H·W]` map.
pub fn scatter<T: Elem>(anchors: &Anchors<'_>, rows: &[T], c: usize, map: &mut [T]) {
    let hw = map.len() / c.max(1);
    for (a, &cell) in anchors.cell.iter().enumerate().take(anchors.len) {
        let Some(src) = rows.get(a * c..a * c + c) else {
            debug_assert!(false, "scatter: anchor features shorter than anchors x c");
            break;
        };
        for (ch, v) in src.iter().enumerate() {
            let Some(d) = map.get_mut(ch * hw + cell as usize) else {
                debug_assert!(false, "scatter: anchor cell {cell} beyond the map");
                break;
            };
            *d = *v;
        }
    }
}
