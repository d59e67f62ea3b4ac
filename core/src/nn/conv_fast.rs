//! The fast convolution (`k` = 1 or 3, stride 1 or 2) over f32 maps. A tile is `CO` = 16 output
//! channels × `XC` = 4 output columns of one row: eight accumulators of 8 channels, held in
//! SIMD registers for the whole sum over input channels and taps. One step is one tap of one
//! input channel: the tile's 16 weights (two vector loads from the staged weights), each of the
//! 4 inputs broadcast once (and shared by the taps of a row), 8 multiply-adds of 8 lanes (AVX2
//! under `-C target-cpu=native` / `x86-64-v3`: fixed-size arrays the compiler vectorises; with
//! FMA in the target the 3×3 steps are fused multiply-adds, [`FUSED`]). Six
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
use crate::num::Elem;

/// Output channels per tile (two 8-wide vectors).
pub const CO: usize = 16;
/// Output columns per tile.
pub const XC: usize = 4;
/// Input channels whose weights are staged at a time (on the stack: `CH · 9 · CO · 4` = 36 KiB; 32 ran slower in `benches/conv.rs`).
pub const CH: usize = 64;

/// Eight lanes: one SIMD register.
type V = [f32; 8];

/// Where a kernel call writes: `cells(c, at, n)` is output channel `c`'s cells `at .. at + n`
/// (indices into the whole `oh × ow` plane), `None` for cells the call does not own.
pub trait Dst {
    fn cells(&mut self, c: usize, at: usize, n: usize) -> Option<&mut [f32]>;
}

/// The whole output `[c_out, oh, ow]`, `plane` = `oh · ow` cells a channel.
pub struct Flat<'a> {
    pub out: &'a mut [f32],
    pub plane: usize,
}

impl Dst for Flat<'_> {
    #[inline]
    fn cells(&mut self, c: usize, at: usize, n: usize) -> Option<&mut [f32]> {
        let o = c * self.plane + at;
        self.out.get_mut(o..o + n)
    }
}

/// A band of output rows of each channel: `rows[c]` holds channel `c`'s cells from `start` on.
pub struct Band<'b, 'a> {
    pub rows: &'b mut [&'a mut [f32]],
    pub start: usize,
}

impl Dst for Band<'_, '_> {
    #[inline]
    fn cells(&mut self, c: usize, at: usize, n: usize) -> Option<&mut [f32]> {
        let o = at.checked_sub(self.start)?;
        self.rows.get_mut(c)?.get_mut(o..o + n)
    }
}

/// The fast kernel: 1×1 and 3×3 convs at stride 1 or 2 over f32 maps (f32 or f16 weights).
pub struct Fast;

/// Whether the fast kernel handles a `k`×`k` conv at `stride`.
fn handles(k: usize, stride: usize) -> bool {
    matches!((k, stride), (1 | 3, 1 | 2))
}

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
            (1, 1) => run::<T, D, 1, 1, 1, XC>(c, layer, dst, rows),
            (3, 2) => run::<T, D, 3, 9, 2, { 2 * XC + 1 }>(c, layer, dst, rows),
            (1, 2) => run::<T, D, 1, 1, 2, { 2 * XC - 1 }>(c, layer, dst, rows),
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
                    // 1×1 interior tile: its WIN inputs of each input plane are read in place, one
                    // plane after the other (no window copy, no tap loop).
                    let pointwise = K == 1 && interior;
                    if pointwise {
                        let planes = x.get(ci0 * h * w + base..).unwrap_or(&[]).chunks((h * w).max(1));
                        for (row, taps) in planes.zip(staged.iter()).take(nci) {
                            let (Some(win), Some([wa, wb])) = (row.first_chunk::<WIN>(), taps.first()) else {
                                continue;
                            };
                            let xv = |j: usize| win.get(j * S).copied().unwrap_or(0.0);
                            let (x0v, x1v, x2v, x3v) = (xv(0), xv(1), xv(2), xv(3));
                            fma::<K>(&mut a0, wa, x0v);
                            fma::<K>(&mut b0, wb, x0v);
                            fma::<K>(&mut a1, wa, x1v);
                            fma::<K>(&mut b1, wb, x1v);
                            fma::<K>(&mut a2, wa, x2v);
                            fma::<K>(&mut b2, wb, x2v);
                            fma::<K>(&mut a3, wa, x3v);
                            fma::<K>(&mut b3, wb, x3v);
                        }
                    }
                    for (ci, taps) in staged.iter().enumerate().take(if pointwise { 0 } else { nci }) {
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
                                // written out as in the 1×1 path above: one helper taking the
                                // accumulators by reference made the stride-2 conv slower (`benches/conv.rs`).
                                let xv = |j: usize| win.get(j * S + kx).copied().unwrap_or(0.0);
                                let (x0v, x1v, x2v, x3v) = (xv(0), xv(1), xv(2), xv(3));
                                fma::<K>(&mut a0, wa, x0v);
                                fma::<K>(&mut b0, wb, x0v);
                                fma::<K>(&mut a1, wa, x1v);
                                fma::<K>(&mut b1, wb, x1v);
                                fma::<K>(&mut a2, wa, x2v);
                                fma::<K>(&mut b2, wb, x2v);
                                fma::<K>(&mut a3, wa, x3v);
                                fma::<K>(&mut b3, wb, x3v);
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

/// `a[l] += w[l] · x` over one register: 8 channels of one output column. For 3×3 convs on an
/// x86-64 build with FMA ([`FUSED`]) one fused multiply-add (one rounding, as [`fused_madd`]);
/// otherwise a multiply and an add. 1×1 convs keep the separate pair: fused, their one-tap
/// inner loop ran slower in `benches/conv.rs`.
#[inline(always)]
fn fma<const K: usize>(a: &mut V, w: &V, x: f32) {
    #[cfg(all(target_arch = "x86_64", target_feature = "fma"))]
    if K == 3 {
        use safe_arch::{fused_mul_add_m256, m256, set_splat_m256};
        *a = fused_mul_add_m256(m256::from_array(*w), set_splat_m256(x), m256::from_array(*a)).to_array();
        return;
    }
    for (d, &wv) in a.iter_mut().zip(w.iter()) {
        *d += wv * x;
    }
}

/// Whether this build's fast kernel fuses the multiply-adds of its 3×3 convs (x86-64 with the
/// `fma` target feature, e.g. `-C target-cpu=native` or `x86-64-v3`).
pub const FUSED: bool = cfg!(all(target_arch = "x86_64", target_feature = "fma"));

/// Whether [`Fast`] computes a `k`×`k` conv at `stride` with fused multiply-adds (the sparse
/// background must then be summed the same way).
pub fn fuses(k: usize, stride: usize) -> bool {
    FUSED && k == 3 && handles(k, stride)
}

/// `acc + w · x` with one rounding: the fused kernel's step for one lane (the hardware
/// instruction where the build has it, else libm's correctly rounded `fmaf`, the same value).
#[inline]
pub fn fused_madd(acc: f32, w: f32, x: f32) -> f32 {
    #[cfg(all(target_arch = "x86_64", target_feature = "fma"))]
    {
        use safe_arch::{fused_mul_add_m128_s, m128};
        let r = fused_mul_add_m128_s(m128::from_array([w; 4]), m128::from_array([x; 4]), m128::from_array([acc; 4]));
        r.to_array()[0]
    }
    #[cfg(not(all(target_arch = "x86_64", target_feature = "fma")))]
    {
        libm::fmaf(w, x, acc)
    }
}

#[cfg(test)]
crate::nn::conv::conv_kernel_tests!(fast_f32_weights, Fast, f32, f32);
#[cfg(test)]
crate::nn::conv::conv_kernel_tests!(fast_f16_weights, Fast, f32, half::f16);

#[cfg(test)]
mod tests {
    use super::*;

    /// One rounding: where `acc + w · x` rounds twice and loses the low bits of the product,
    /// the fused step keeps them (and equals libm's correctly rounded `fmaf` in every build).
    #[test]
    fn fused_madd_rounds_once() {
        let e = f32::EPSILON;
        let (w, x, acc) = (1.0 + e, 1.0 - e, -1.0);
        // (1 + e)(1 − e) − 1 = −e²: lost by the separate multiply, kept by the fused step.
        assert_eq!(acc + w * x, 0.0);
        assert_eq!(fused_madd(acc, w, x), -e * e);
        for (a, b, c) in [(w, x, acc), (0.1, 0.2, 0.3), (-3.5e-3, 7.25, 1e-8), (1e30, 1e8, -1e38)] {
            assert_eq!(fused_madd(c, a, b).to_bits(), libm::fmaf(a, b, c).to_bits());
        }
        assert_eq!(fuses(3, 1), FUSED);
        assert!(!fuses(1, 1) && !fuses(3, 3));
    }
}
