//! KPBEV renderer (SPEC 5): per point `[f_i ‖ x_i − x_a ‖ x_i − x_c ‖ x_c ‖ n]` → Linear → BN
//! → ReLU; a KPConv at every anchor over all points within ρ_i → BN → ReLU; Linear → BN →
//! ReLU; one-to-one onto the grid. Positions are metres in the reference ego frame.

use crate::error::{prefix, prefix_mut};
use crate::grid::anchors::{anchor_of, Anchors};
use crate::grid::neighbors::RadiusIndex;
use crate::model::config::Grid;
use crate::model::weights::Packed;
use crate::nn::linear::linear_relu;
use crate::num::Elem;
use crate::par::split_rows;
use crate::point::kpconv::{kpconv_at, Rows};
use crate::point::scratch::{Scratch, Second};

/// The three layers of one scale.
pub struct KpbevLayers<'w, T> {
    pub linear1: Packed<'w, T>,
    pub kpconv: Packed<'w, T>,
    pub linear2: Packed<'w, T>,
}

/// Scratch of one KPBEV scale.
pub struct KpbevBuffers<'b, T> {
    /// `n × c` per-point features after Linear 1.
    pub point_feat: &'b mut [T],
    /// `anchors × c` outputs of Linear 2.
    pub anchor_feat: &'b mut [T],
    /// The calling thread's scratch (a second thread brings its own, `Second`).
    pub scratch: Scratch<'b, T>,
}

/// Renders one scale into per-anchor features; returns the number of truncated neighbour lists.
/// With `second`, the point loop and the anchor loop each run as two halves at once.
#[allow(clippy::too_many_arguments)]
pub fn render_kpbev<T: Elem>(
    grid: &Grid,
    scale: usize,
    rho_k: f32,
    pos: &[f32],
    feat: Rows<'_, T>,
    anchors: &Anchors<'_>,
    point_anchor: &[u32],
    index: &RadiusIndex<'_>,
    layers: &KpbevLayers<'_, T>,
    buf: KpbevBuffers<'_, T>,
    second: Option<Second<'_, T>>,
) -> u32 {
    let KpbevBuffers { point_feat, anchor_feat, scratch: mut first } = buf;
    let (fork, mut other) = match second {
        Some(s) => (Some(s.fork), Some(s.scratch)),
        None => (None, None),
    };
    let c = layers.linear1.c_out;
    let cp = feat.channels;
    let w = grid.width(scale).max(1);
    let n = point_anchor.len();
    // Per point: [f ‖ x − x_a ‖ x − x_c ‖ x_c ‖ n] → Linear 1.
    let points = |r: core::ops::Range<usize>, sc: &mut Scratch<'_, T>, rows: &mut [T]| -> u32 {
        let start = r.start;
        for i in r {
            let a = point_anchor.get(i).copied().unwrap_or(u32::MAX) as usize;
            let (Some(p), Some(&cell), Some(m), Some(&cnt)) = (
                pos.get(2 * i..2 * i + 2),
                anchors.cell.get(a),
                anchors.centroid.get(2 * a..2 * a + 2),
                anchors.count.get(a),
            ) else {
                continue;
            };
            let xa = anchor_of(grid, scale, cell as usize % w, cell as usize / w);
            let Some(inp) = sc.input.get_mut(..cp + 7) else {
                debug_assert!(false, "render_kpbev: input scratch shorter than a point's features");
                return 0;
            };
            for (d, v) in inp.iter_mut().zip(feat.row(i).iter()) {
                *d = v.to_f32();
            }
            let extra = [p[0] - xa[0], p[1] - xa[1], p[0] - m[0], p[1] - m[1], m[0], m[1], cnt as f32];
            if let Some(e) = inp.get_mut(cp..cp + 7) {
                e.copy_from_slice(&extra);
            }
            linear_relu(inp, &layers.linear1, sc.out);
            let j = i - start;
            if let Some(dst) = rows.get_mut(j * c..j * c + c) {
                for (d, v) in dst.iter_mut().zip(sc.out.iter()) {
                    *d = T::from_f32(*v);
                }
            }
        }
        0
    };
    // This path returns no `Result`: the planned buffers hold every point's and anchor's row.
    let pf_rows = prefix_mut(point_feat, n * c, "render_kpbev: point features shorter than n x c");
    split_rows(n, c, &mut first, fork.zip(other.as_mut()), pf_rows, &points);
    let pf = Rows { data: &*point_feat, stride: c, offset: 0, channels: c };
    let c2 = layers.linear2.c_out;
    // Per anchor: KPConv over the points within ρ → Linear 2.
    let anchor_rows = |r: core::ops::Range<usize>, sc: &mut Scratch<'_, T>, rows: &mut [T]| -> u32 {
        let start = r.start;
        let mut truncated = 0;
        for a in r {
            let Some(&cell) = anchors.cell.get(a) else { break };
            let q = anchor_of(grid, scale, cell as usize % w, cell as usize / w);
            let (k, trunc) = index.query(pos, q, sc.cand, sc.nb);
            truncated += trunc as u32;
            let nb = prefix(sc.nb, k, "RadiusIndex::query: count beyond its output");
            kpconv_at(q, nb, pos, pf, &layers.kpconv, rho_k, sc.acc, sc.kp_out);
            let Some(inp) = sc.input.get_mut(..c) else {
                debug_assert!(false, "render_kpbev: input scratch shorter than an anchor's features");
                break;
            };
            for (d, v) in inp.iter_mut().zip(sc.kp_out.iter()) {
                *d = v.to_f32();
            }
            linear_relu(inp, &layers.linear2, sc.out);
            let j = a - start;
            if let Some(dst) = rows.get_mut(j * c2..j * c2 + c2) {
                for (d, v) in dst.iter_mut().zip(sc.out.iter()) {
                    *d = T::from_f32(*v);
                }
            }
        }
        truncated
    };
    let len = anchors.len.min(anchors.cell.len());
    let af_rows = prefix_mut(anchor_feat, len * c2, "render_kpbev: anchor features shorter than anchors x c");
    split_rows(len, c2, &mut first, fork.zip(other.as_mut()), af_rows, &anchor_rows)
}
