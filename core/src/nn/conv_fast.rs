//! The fast convolution (`k` = 1 or 3, stride 1 or 2) over f32 maps. Its 3×3 convs are tiled
//! here; its 1×1 convs, a matrix product with other needs, in `conv_pointwise.rs` (both behind
//! [`Fast`], with the same output targets [`Dst`]). A 3×3 tile is two vectors of `L` output
//! channels × `XC` = 4 output columns of one row: eight accumulators of `L` lanes, held in
//! SIMD registers for the whole sum over input channels and taps. `L` is the build's
//! [`LANES`]: 16 (one AVX-512 register; tiles of [`CO`] = 32 channels) where the build targets
//! `avx512f`, else 8 (16 channels; AVX2 under `x86-64-v3`: fixed-size arrays the compiler
//! vectorises); a layer's last channels short of a 32-channel tile take 8-lane tiles, so a
//! 48-channel conv computes no lanes of zero weights. One step is one tap of one input channel:
//! the tile's 2L weights (two vector loads from the staged weights), each of the 4 inputs
//! broadcast once (and shared by the taps of a row), 8 multiply-adds of `L` lanes ([`madd`];
//! with FMA in the target fused, [`FUSED`]). Six columns (twelve accumulators) spilled to the
//! stack and ran slower. Stride 2 costs what stride 1 does: inputs are broadcast, never
//! shuffled. Interior tiles read the input rows in place; edge tiles copy a zero-padded window.
//! Per output element the sum runs bias, then input channels, rows, columns, as the reference
//! kernel: the same bits where the steps are not fused, else the same to rounding (the shared
//! kernel suite tests both), and the same bits at either width. A call may compute a band of
//! output rows only ([`Fast::rows`], into a [`Band`]): that is how two threads share a block of
//! channels, each element still computed by the same code in the same order.

use core::ops::Range;

use crate::model::weights::Packed;
use crate::nn::conv::{out_size, Call, ConvKernel, ConvShape};
use crate::nn::conv_pointwise;
use crate::nn::fast_step::{fuses, handles, madd_lanes as madd, Dst, Flat, LANES};
use crate::num::Elem;

/// Output channels per tile at this build's width (two vectors of [`LANES`]): the block that
/// two threads split a layer's channels at (`dispatch.rs`).
pub const CO: usize = 2 * LANES;
/// Output columns per tile.
pub const XC: usize = 4;
/// Input channels whose weights are staged at a time at 8 lanes (on the stack: `CH · 9 · 16 ·
/// 4` = 36 KiB; 32 ran slower in `benches/conv.rs`); half as many at 16 lanes, the same bytes.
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
            (3, 1) => three::<T, D, 1, { XC + 2 }, LANES, { CH * 8 / LANES }>(c, layer, dst, rows),
            (3, 2) => three::<T, D, 2, { 2 * XC + 1 }, LANES, { CH * 8 / LANES }>(c, layer, dst, rows),
            (1, 1) => conv_pointwise::rows::<T, D, 1>(c, layer, dst, rows),
            (1, 2) => conv_pointwise::rows::<T, D, 2>(c, layer, dst, rows),
            _ => return false,
        }
        true
    }
}

/// Zeros for rows and columns outside the map.
static ZERO: [f32; 2 * XC + 1] = [0.0; 2 * XC + 1];

/// A 3×3 conv at stride `S` (`WIN` input columns per tile row): the whole tiles of 2W channels
/// at `W` lanes (the build's [`LANES`]; the tests run 16 in every build), `CW` = 8·[`CH`]/W input
/// channels staged at a time, the channels left over (fewer than 2W) at 8 lanes.
fn three<T: Elem, D: Dst, const S: usize, const WIN: usize, const W: usize, const CW: usize>(
    c: Call<'_>,
    layer: &Packed<'_, T>,
    dst: &mut D,
    rows: Range<usize>,
) {
    let c_out = layer.c_out;
    let wide = if W > 8 { c_out - c_out % (2 * W) } else { 0 };
    if wide > 0 {
        run::<T, D, 3, 9, S, WIN, W, CW>(c, layer, dst, rows.clone(), 0..wide);
    }
    if wide < c_out {
        run::<T, D, 3, 9, S, WIN, 8, CH>(c, layer, dst, rows, wide..c_out);
    }
}

/// `K`×`K` taps (`KK` = K²) at stride `S`; `WIN` = (XC − 1)·S + K input columns per tile row;
/// `L` lanes a vector. Output channels `cos` in blocks of 2L, the last one possibly partial
/// (its missing lanes computed on zero weights and dropped). Tiles `skip` leaves out get its
/// background.
///
/// Per block, the input channels go in chunks of `C`: their weights are first staged as
/// f32 `[ci][tap][co]` (the block's 2L weights of one tap side by side), then every tile sums
/// over the chunk. Between chunks a tile's partial sums wait in `out` (exact f32 values), so
/// each element still sums bias, then input channels, rows, columns in order.
///
/// Never inlined, as the 1×1 kernel: the staged weights (36 KiB) get a frame of their own, not
/// one beside the 1×1's panel in [`Fast::rows`] (every preset runs on a 64 KiB stack).
#[inline(never)]
fn run<
    T: Elem,
    D: Dst,
    const K: usize,
    const KK: usize,
    const S: usize,
    const WIN: usize,
    const L: usize,
    const C: usize,
>(
    c: Call<'_>,
    layer: &Packed<'_, T>,
    dst: &mut D,
    rows: Range<usize>,
    cos: Range<usize>,
) {
    // The staged weights' frame: 36 KiB at either width.
    const { assert!(C * KK * 2 * L * 4 <= 36 * 1024) };
    let Call { x, s, accumulate, relu, skip } = c;
    let ConvShape { h, w, .. } = s;
    let c_in = layer.c_in;
    let co_end = cos.end.min(layer.c_out);
    let p = K / 2;
    let (oh, ow) = (out_size(h, K, S), out_size(w, K, S));
    let per_out = c_in * KK;
    let fused = const { fuses(K, S) };
    let Some(zero) = ZERO.get(..WIN).and_then(|z| <&[f32; WIN]>::try_from(z).ok()) else { return };
    let mut staged = [[[[0.0f32; L]; 2]; KK]; C];
    for co0 in (cos.start.min(co_end)..co_end).step_by(2 * L) {
        // The last block may be partial: its missing channels get zero weights and are not stored.
        let nco = (2 * L).min(co_end - co0);
        for ci0 in (0..c_in).step_by(C) {
            let nci = C.min(c_in - ci0);
            for (ci, taps) in staged.iter_mut().enumerate().take(nci) {
                for (c, (half, lane)) in (0..2 * L).map(|c| (c / L, c % L)).enumerate() {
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
            let mut bias = [[0.0f32; L]; 2];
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
                    // acc[j][v][l]: column j, channel co0 + L·v + l.
                    let mut acc = [bias; XC];
                    for (c, (half, lane)) in
                        (0..if first && !accumulate { 0 } else { nco }).map(|c| (c / L, c % L)).enumerate()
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
                    for (c, (half, lane)) in (0..nco).map(|c| (c / L, c % L)).enumerate() {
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

/// The 3×3 conv as a build of `W` lanes computes it (whole 2W-channel tiles at `W` lanes, `CW`
/// input channels staged, the rest at 8 lanes), as a [`ConvKernel`] for the shared suite: every
/// build runs both widths (16 lanes as two 8-lane steps where the build has no AVX-512).
#[cfg(test)]
struct Three<const W: usize, const CW: usize>;

#[cfg(test)]
impl<const W: usize, const CW: usize> ConvKernel<f32> for Three<W, CW> {
    const NAME: &'static str = if W == 8 { "3×3 at 8 lanes" } else { "3×3 at 16 lanes and an 8-lane rest" };
    fn supports(s: ConvShape) -> bool {
        s.k == 3 && matches!(s.stride, 1 | 2)
    }
    fn exact(s: ConvShape) -> bool {
        !fuses(3, s.stride)
    }
    fn skips(_: ConvShape) -> bool {
        true
    }
    fn conv<T: Elem>(c: Call<'_>, layer: &Packed<'_, T>, out: &mut [f32]) -> bool {
        let mut dst = Flat { out, plane: c.s.out_cells() };
        match (c.s.k, c.s.stride) {
            (3, 1) => three::<T, _, 1, { XC + 2 }, W, CW>(c, layer, &mut dst, 0..usize::MAX),
            (3, 2) => three::<T, _, 2, { 2 * XC + 1 }, W, CW>(c, layer, &mut dst, 0..usize::MAX),
            _ => return false,
        }
        true
    }
}

#[cfg(test)]
crate::nn::conv::conv_kernel_tests!(three_8_lanes, Three<8, CH>, f32, f32);
#[cfg(test)]
crate::nn::conv::conv_kernel_tests!(three_16_lanes, Three<16, { CH / 2 }>, f32, f32);
#[cfg(test)]
crate::nn::conv::conv_kernel_tests!(three_16_lanes_f16, Three<16, { CH / 2 }>, f32, half::f16);

#[cfg(test)]
mod tests {
    use super::*;
    use crate::nn::conv::suite::same_bits;

    /// The vector width changes no bit: an 8-lane build's 3×3 conv, an AVX-512 build's and this
    /// build's fast kernel give the same outputs on every 3×3 shape of the suite, in every mode,
    /// with and without a mask.
    #[test]
    fn every_width_gives_the_same_bits() {
        let ran = same_bits::<Three<8, CH>, Three<16, { CH / 2 }>>(23);
        assert!(ran >= 15, "only {ran} 3×3 shapes");
        assert_eq!(same_bits::<Three<16, { CH / 2 }>, Fast>(29), ran);
    }
}
