//! PointPillars renderer (SPEC 5): per point `[f_i ‖ x − x̄ ‖ y − ȳ ‖ x − x_p ‖ y − y_p]`
//! (x̄ the centroid of its cell's points, x_p the cell centre), Linear → BN → ReLU, then the
//! max over the real points of each cell. Empty cells stay 0.

use crate::error::Error;
use crate::grid::anchors::{anchor_of, Anchors};
use crate::model::config::Grid;
use crate::model::weights::Packed;
use crate::nn::linear::linear_relu;
use crate::num::Elem;
use crate::point::kpconv::Rows;

/// Renders one scale into per-anchor features `anchor_feat` (`anchors.len × c_out`). Scratch or
/// features shorter than the plan's sizes (a bug) are `Error::Internal`.
#[allow(clippy::too_many_arguments)]
pub fn render_pillars<T: Elem>(
    grid: &Grid,
    scale: usize,
    pos: &[f32],
    feat: Rows<'_, T>,
    anchors: &Anchors<'_>,
    point_anchor: &[u32],
    layer: &Packed<'_, T>,
    input: &mut [f32],
    out: &mut [f32],
    anchor_feat: &mut [T],
) -> Result<(), Error> {
    let c = layer.c_out;
    let cp = feat.channels;
    let w = grid.width(scale).max(1);
    anchor_feat
        .get_mut(..anchors.len * c)
        .ok_or_else(|| Error::internal("render_pillars: anchor features shorter than anchors x c"))?
        .fill(T::default());
    for (i, p) in pos.chunks_exact(2).enumerate().take(point_anchor.len()) {
        let a = point_anchor.get(i).copied().unwrap_or(u32::MAX) as usize;
        let (Some(&cell), Some(m)) = (anchors.cell.get(a), anchors.centroid.get(2 * a..2 * a + 2)) else {
            debug_assert!(false, "render_pillars: point {i} without its anchor");
            continue;
        };
        let centre = anchor_of(grid, scale, cell as usize % w, cell as usize / w);
        let inp = input
            .get_mut(..cp + 4)
            .ok_or_else(|| Error::internal("render_pillars: input scratch shorter than a point's features"))?;
        for (d, v) in inp.iter_mut().zip(feat.row(i).iter()) {
            *d = v.to_f32();
        }
        let extra = [p[0] - m[0], p[1] - m[1], p[0] - centre[0], p[1] - centre[1]];
        if let Some(e) = inp.get_mut(cp..cp + 4) {
            e.copy_from_slice(&extra);
        }
        linear_relu(inp, layer, out);
        let Some(dst) = anchor_feat.get_mut(a * c..a * c + c) else {
            debug_assert!(false, "render_pillars: anchor {a} beyond the anchor features");
            continue;
        };
        for (d, v) in dst.iter_mut().zip(out.iter()) {
            if *v > d.to_f32() {
                *d = T::from_f32(*v);
            }
        }
    }
    Ok(())
}
