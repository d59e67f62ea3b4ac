//! The fast convolution (`k` = 1 or 3, stride 1 or 2) over f32 maps. Its 3×3 convs are tiled
//! here; its 1×1 convs, a matrix product with other needs, in `conv_pointwise.rs` (both behind
//! [`Fast`], with the same output targets [`Dst`]). A 3×3 tile is `CO` = 16 output
//! channels × `XC` = 4 output columns of one row: eight accumulators of 8 channels, held in
//! SIMD registers for the whole sum over input channels and taps. One step is one tap of one
//! input channel: the tile's 16 weights (two vector loads from the staged weights), each of the
//! 4 inputs broadcast once (and shared by the taps of a row), 8 multiply-adds of 8 lanes (AVX2
//! under `-C target-cpu=native` / `x86-64-v3`: fixed-size arrays the compiler vectorises; with
//! FMA in the target the steps are fused multiply-adds, [`FUSED`]). Six
//! columns (twelve accumulators) spilled to the stack and ran slower. Stride 2 costs what stride 1 does:
//! inputs are broadcast, never shuffled. Interior tiles read the input rows in place; edge tiles
//! copy a zero-padded window. Per output element the sum runs bias, then input channels, rows,
//! columns, as the reference kernel: the same bits where the steps are not fused, else the same
//! to rounding (the shared kernel suite tests both). A call may compute a band of output rows
//! only ([`Fast::rows`], into a [`Band`]): that is how two threads share a block of channels,
//! each element still computed by the same code in the same order.

use core::ops::Range;

use crate::model::weights::Packed;
use crate::nn::conv::{out_size, Call, ConvKernel, ConvShape};
use crate::nn::conv_pointwise;
use crate::nn::fast_step::{fuses, handles, madd, Dst, Flat};
use crate::num::Elem;

/// Output channels per tile (two 8-wide vectors).
pub const CO: usize = 16;
/// Output columns per tile.
pub const XC: usize = 4;
/// Input channels whose weights are staged at a time (on the stack: `CH · 9 · CO · 4` = 36 KiB; 32 ran slower in `benches/conv.rs`).
pub const CH: usize = 64;

/// The fast kernel: 1×1 and 3×3 convs at stride 1 or 2 over f32 maps (f32 or f16 weights).
pub struct Fast;

impl ConvKernel<f32> for Fast {
    const NAME: &'static str = "fast";
    #[inline]
    fn supports(s: ConvShape) -> bool {
        handles(s.k, s.stride)
    }
    #[inline]
    fn exact(s: ConvShape) -> bool {
        !fuses(s.k, s.stride)
    }
    #[inline]
    fn skips(_: ConvShape) -> bool {
        true
    }
    fn conv<T: Elem>(c: Call<'_>, layer: &Packed<'_, T>, out: &mut [f32]) -> bool {
        let plane = c.s.out_cells();
        Fast::rows(c, layer, &mut Flat { out, plane }, 0..usize::MAX)
    }
}

impl Fast {
    /// [`Fast`]'s conv for output rows `rows` only (clipped to the map), written through `dst`;
    /// `false` (nothing written) for a shape it does not support.
    pub fn rows<T: Elem, D: Dst>(c: Call<'_>, layer: &Packed<'_, T>, dst: &mut D, rows: Range<usize>) -> bool {
        match (c.s.k, c.s.stride) {
            (3, 1) => run::<T, D, 3, 9, 1, { XC + 2 }>(c, layer, dst, rows),
            (3, 2) => run::<T, D, 3, 9, 2, { 2 * XC + 1 }>(c, layer, dst, rows),
            (1, 1) => conv_pointwise::rows::<T, D, 1>(c, layer, dst, rows),
            (1, 2) => conv_pointwise::rows::<T, D, 2>(c, layer, dst, rows),
            _ => return false,
        }
        true
    }
}

/// Zeros for rows and columns outside the map.
static ZERO: [f32; 2 * XC + 1] = [0.0; 2 * XC + 1];

/// `K`×`K` taps (`KK` = K²) at stride `S`; `WIN` = (XC − 1)·S + K input columns per tile row.
/// Blocks of `CO` output channels, the last one possibly partial (`c_out mod CO` channels,
/// the rest of its lanes computed on zero weights and dropped). Tiles `skip` leaves out get its
/// background.
///
/// Per block, the input channels go in chunks of [`CH`]: their weights are first staged as
/// f32 `[ci][tap][co]` (the block's 16 weights of one tap side by side), then every tile sums
/// over the chunk. Between chunks a tile's partial sums wait in `out` (exact f32 values), so
/// each element still sums bias, then input channels, rows, columns in order.
///
/// Never inlined, as the 1×1 kernel: the staged weights (36 KiB) get a frame of their own, not
/// one beside the 1×1's panel in [`Fast::rows`] (every preset runs on a 64 KiB stack).
#[inline(never)]
fn run<T: Elem, D: Dst, const K: usize, const KK: usize, const S: usize, const WIN: usize>(
    c: Call<'_>,
    layer: &Packed<'_, T>,
    dst: &mut D,
    rows: Range<usize>,
) {
    let Call { x, s, accumulate, relu, skip } = c;
    let ConvShape { h, w, .. } = s;
    let (c_in, c_out) = (layer.c_in, layer.c_out);
    let p = K / 2;
    let (oh, ow) = (out_size(h, K, S), out_size(w, K, S));
    let per_out = c_in * KK;
    let fused = const { fuses(K, S) };
    let Some(zero) = ZERO.get(..WIN).and_then(|z| <&[f32; WIN]>::try_from(z).ok()) else { return };
    let mut staged = [[[[0.0f32; 8]; 2]; KK]; CH];
    for co0 in (0..c_out).step_by(CO) {
        // The last block may be partial: its missing channels get zero weights and are not stored.
        let nco = CO.min(c_out - co0);
        for ci0 in (0..c_in).step_by(CH) {
            let nci = CH.min(c_in - ci0);
            for (ci, taps) in staged.iter_mut().enumerate().take(nci) {
                for (c, (half, lane)) in (0..CO).map(|c| (c / 8, c % 8)).enumerate() {
                    let at = (co0 + c) * per_out + (ci0 + ci) * KK;
                    let row = if c < nco { layer.w.get(at..at + KK).unwrap_or(&[]) } else { &[] };
                    for (t, d) in taps.iter_mut().enumerate() {
                        if let Some(v) = d.get_mut(half).and_then(|v| v.get_mut(lane)) {
                            *v = row.get(t).map_or(0.0, |v| v.to_f32());
                        }
                    }
                }
            }
            let (first, last) = (ci0 == 0, ci0 + nci >= c_in);
            // The block's biases as two registers (a fresh tile starts from them).
            let mut bias = [[0.0f32; 8]; 2];
            for (c, d) in bias.iter_mut().flatten().enumerate().take(nco) {
                *d = layer.bias.get(co0 + c).copied().unwrap_or(0.0);
            }
            for oy in rows.start..rows.end.min(oh) {
                for ox0 in (0..ow).step_by(XC) {
                    let nx = XC.min(ow - ox0);
                    let at = oy * ow + ox0;
                    if let Some(k) = skip {
                        if k.inactive(at, nx) {
                            if first {
                                for c in co0..co0 + nco {
                                    if let Some(o) = dst.cells(c, at, nx) {
                                        o.fill(k.bg.get(c).copied().unwrap_or(0.0));
                                    }
                                }
                            }
                            continue;
                        }
                    }
                    // acc[j][v][l]: column j, channel co0 + 8v + l.
                    let mut acc = [bias; XC];
                    for (c, (half, lane)) in
                        (0..if first && !accumulate { 0 } else { nco }).map(|c| (c / 8, c % 8)).enumerate()
                    {
                        let b = layer.bias.get(co0 + c).copied().unwrap_or(0.0);
                        let old = dst.cells(co0 + c, at, nx).map_or(&[][..], |v| &*v);
                        for (j, col) in acc.iter_mut().enumerate() {
                            let o = old.get(j).copied().unwrap_or(0.0);
                            let v = if !first {
                                o
                            } else if accumulate {
                                o + b
                            } else {
                                b
                            };
                            if let Some(d) = col.get_mut(half).and_then(|v| v.get_mut(lane)) {
                                *d = v;
                            }
                        }
                    }
                    // Interior tile: its K input rows and the columns ox0·S − p .. + WIN are all in
                    // the map, so each window is read in place at `base + ci·h·w + ky·w`.
                    let (x0, y0) = (ox0 * S, oy * S);
                    let interior = x0 >= p && x0 - p + WIN <= w && y0 >= p && y0 - p + K <= h;
                    let base = if interior { (y0 - p) * w + x0 - p } else { 0 };
                    // Eight named accumulators (one register each), so nothing is kept in memory.
                    let [[mut a0, mut b0], [mut a1, mut b1], [mut a2, mut b2], [mut a3, mut b3]] = acc;
                    let mut pad = [[0.0f32; WIN]; K];
                    for (ci, taps) in staged.iter().enumerate().take(nci) {
                        let cb = (ci0 + ci) * h * w;
                        if !interior {
                            // The K input rows of this output row, zeros outside the map.
                            for (ky, d) in pad.iter_mut().enumerate() {
                                let iy = (y0 + ky).wrapping_sub(p);
                                let l = if iy < h { x.get(cb + iy * w..cb + iy * w + w).unwrap_or(&[]) } else { &[] };
                                for (t, v) in d.iter_mut().enumerate() {
                                    *v = l.get((x0 + t).wrapping_sub(p)).copied().unwrap_or(0.0);
                                }
                            }
                        }
                        for ky in 0..K {
                            let win: &[f32; WIN] = if interior {
                                let o = cb + base + ky * w;
                                x.get(o..o + WIN).and_then(|v| v.try_into().ok()).unwrap_or(zero)
                            } else {
                                pad.get(ky).unwrap_or(zero)
                            };
                            for kx in 0..K {
                                let Some([wa, wb]) = taps.get(ky * K + kx) else { continue };
                                // Output column j reads window column j·S + kx. The 8 steps are
                                // written out: one helper taking the accumulators by reference
                                // made the stride-2 conv slower (`benches/conv.rs`).
                                let xv = |j: usize| win.get(j * S + kx).copied().unwrap_or(0.0);
                                let (x0v, x1v, x2v, x3v) = (xv(0), xv(1), xv(2), xv(3));
                                madd(&mut a0, wa, x0v, fused);
                                madd(&mut b0, wb, x0v, fused);
                                madd(&mut a1, wa, x1v, fused);
                                madd(&mut b1, wb, x1v, fused);
                                madd(&mut a2, wa, x2v, fused);
                                madd(&mut b2, wb, x2v, fused);
                                madd(&mut a3, wa, x3v, fused);
                                madd(&mut b3, wb, x3v, fused);
                            }
                        }
                    }
                    let acc = [[a0, b0], [a1, b1], [a2, b2], [a3, b3]];
                    for (c, (half, lane)) in (0..nco).map(|c| (c / 8, c % 8)).enumerate() {
                        let mut o = dst.cells(co0 + c, at, nx);
                        if let Some(o) = o.as_deref_mut().and_then(|o| o.first_chunk_mut::<XC>()) {
                            // A whole tile: one 4-wide store.
                            let v = |j: usize| {
                                acc.get(j).and_then(|c| c.get(half)).and_then(|v| v.get(lane)).copied().unwrap_or(0.0)
                            };
                            let t = [v(0), v(1), v(2), v(3)];
                            *o = if relu && last { t.map(|v| v.max(0.0)) } else { t };
                        } else if let Some(o) = o {
                            for (d, col) in o.iter_mut().zip(acc.iter()) {
                                let v = col.get(half).and_then(|v| v.get(lane)).copied().unwrap_or(0.0);
                                *d = if relu && last { v.max(0.0) } else { v };
                            }
                        }
                    }
                }
            }
        }
    }
}

#[cfg(test)]
crate::nn::conv::conv_kernel_tests!(fast_f32_weights, Fast, f32, f32);
#[cfg(test)]
crate::nn::conv::conv_kernel_tests!(fast_f16_weights, Fast, f32, half::f16);
