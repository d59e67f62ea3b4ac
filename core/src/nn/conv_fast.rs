//! The fast convolution (`k` = 1 or 3, stride 1 or 2) over f32 maps: each tile of `CO` output
//! channels × `XW` output columns of one row lives in `CO · XW / 8` SIMD registers for the whole
//! sum over input channels and taps, so the inner step is `CO` broadcast weights times `XW`
//! inputs (contiguous at stride 1, every other one at stride 2), fixed-size arrays the compiler turns into 8-wide multiply-adds (AVX2 under
//! `-C target-cpu=native` / `x86-64-v3`). Interior tiles read the input rows in place; only edge
//! tiles copy a zero-padded window. Per output element the sum runs bias, then input channels,
//! rows, columns, as `conv2d_reference`, so the two agree to rounding (tested).

use crate::model::weights::Packed;
use crate::nn::conv::{out_size, ConvShape};
use crate::nn::sparse::Skip;
use crate::num::Elem;

/// Output channels per tile.
pub const CO: usize = 8;
/// Output columns per tile (one 8-wide vector).
pub const XW: usize = 8;

/// Conv for `k` = 1 or 3 at stride 1 or 2 (others: `false`, nothing written); see `conv2d`.
pub fn conv2d_fast<T: Elem>(
    x: &[f32],
    s: ConvShape,
    layer: &Packed<'_, T>,
    out: &mut [f32],
    accumulate: bool,
    relu: bool,
    skip: Option<Skip<'_>>,
) -> bool {
    match (s.k, s.stride) {
        (3, 1) => run::<T, 3, 9, 1, { XW + 2 }>(x, s, layer, out, accumulate, relu, skip),
        (1, 1) => run::<T, 1, 1, 1, XW>(x, s, layer, out, accumulate, relu, skip),
        (3, 2) => run::<T, 3, 9, 2, { 2 * XW + 1 }>(x, s, layer, out, accumulate, relu, skip),
        (1, 2) => run::<T, 1, 1, 2, { 2 * XW - 1 }>(x, s, layer, out, accumulate, relu, skip),
        _ => return false,
    }
    true
}

/// The `KK` taps of input channel `ci` in each of the block's `CO` weight rows.
#[inline(always)]
fn taps<'w, T, const KK: usize>(rows: &[&'w [T]; CO], ci: usize) -> Option<[&'w [T; KK]; CO]> {
    let at = |r: &'w [T]| -> Option<&'w [T; KK]> { r.get(ci * KK..ci * KK + KK)?.try_into().ok() };
    let first = at(rows.first()?)?;
    let mut out = [first; CO];
    for (d, r) in out.iter_mut().zip(rows.iter()) {
        *d = at(r)?;
    }
    Some(out)
}

/// Zeros for rows and columns outside the map.
static ZERO: [f32; 2 * XW + 1] = [0.0; 2 * XW + 1];

/// `K`×`K` taps (`KK` = K²) at stride `S`; `WIN` = (XW − 1)·S + K input columns per tile row.
/// Full blocks of `CO` output channels here; the last `c_out mod CO` channels go to the
/// reference kernel (stride 2) or the tiled one (stride 1). Tiles `skip` leaves out get its
/// background.
fn run<T: Elem, const K: usize, const KK: usize, const S: usize, const WIN: usize>(
    x: &[f32],
    s: ConvShape,
    layer: &Packed<'_, T>,
    out: &mut [f32],
    accumulate: bool,
    relu: bool,
    skip: Option<Skip<'_>>,
) {
    let ConvShape { h, w, .. } = s;
    let (c_in, c_out) = (layer.c_in, layer.c_out);
    let p = K / 2;
    let (oh, ow) = (out_size(h, K, S), out_size(w, K, S));
    let plane = oh * ow;
    let per_out = c_in * KK;
    let full = c_out / CO * CO;
    let Some(zero) = ZERO.get(..WIN).and_then(|z| <&[f32; WIN]>::try_from(z).ok()) else { return };
    for co0 in (0..full).step_by(CO) {
        let row = |c: usize| layer.w.get((co0 + c) * per_out..(co0 + c + 1) * per_out).unwrap_or(&[]);
        let rows: [&[T]; CO] = core::array::from_fn(row);
        for oy in 0..oh {
            for ox0 in (0..ow).step_by(XW) {
                let nx = XW.min(ow - ox0);
                if skip.is_some_and(|k| k.fill(out, plane, oy * ow + ox0, nx, co0, CO)) {
                    continue;
                }
                let mut acc = [[0.0f32; XW]; CO];
                for (c, a) in acc.iter_mut().enumerate() {
                    let b = layer.bias.get(co0 + c).copied().unwrap_or(0.0);
                    let base = (co0 + c) * plane + oy * ow + ox0;
                    match out.get(base..base + nx) {
                        Some(o) if accumulate => a.iter_mut().zip(o).for_each(|(d, v)| *d = *v + b),
                        _ => a.iter_mut().for_each(|d| *d = b),
                    }
                }
                // Interior tile: every input column ox0·S − p .. ox0·S − p + WIN is in the row.
                let x0 = ox0 * S;
                let interior = x0 >= p && x0 - p + WIN <= w;
                // Eight named accumulators (one register each), so nothing is kept in memory.
                let [mut a0, mut a1, mut a2, mut a3, mut a4, mut a5, mut a6, mut a7] = acc;
                let mut pad = [[0.0f32; WIN]; K];
                for ci in 0..c_in {
                    let (Some(xin), Some(tw)) = (x.get(ci * h * w..(ci + 1) * h * w), taps::<T, KK>(&rows, ci)) else {
                        break;
                    };
                    // The K input rows of this output row (zeros outside the map).
                    let line = |ky: usize| -> Option<&[f32]> {
                        let iy = (oy * S + ky).checked_sub(p).filter(|&iy| iy < h)?;
                        xin.get(iy * w..(iy + 1) * w)
                    };
                    if !interior {
                        for (ky, d) in pad.iter_mut().enumerate() {
                            let l = line(ky).unwrap_or(&[]);
                            for (t, v) in d.iter_mut().enumerate() {
                                *v = l.get((x0 + t).wrapping_sub(p)).copied().unwrap_or(0.0);
                            }
                        }
                    }
                    for ky in 0..K {
                        let win: &[f32; WIN] = if interior {
                            line(ky)
                                .and_then(|l| l.get(x0 - p..x0 - p + WIN))
                                .and_then(|v| v.try_into().ok())
                                .unwrap_or(zero)
                        } else {
                            pad.get(ky).unwrap_or(zero)
                        };
                        for kx in 0..K {
                            // Output column j reads window column j·S + kx.
                            let xs: [f32; XW] = core::array::from_fn(|j| win.get(j * S + kx).copied().unwrap_or(0.0));
                            let xs = &xs;
                            let t = ky * K + kx;
                            let [w0, w1, w2, w3, w4, w5, w6, w7] = tw;
                            fma(&mut a0, w0[t].to_f32(), xs);
                            fma(&mut a1, w1[t].to_f32(), xs);
                            fma(&mut a2, w2[t].to_f32(), xs);
                            fma(&mut a3, w3[t].to_f32(), xs);
                            fma(&mut a4, w4[t].to_f32(), xs);
                            fma(&mut a5, w5[t].to_f32(), xs);
                            fma(&mut a6, w6[t].to_f32(), xs);
                            fma(&mut a7, w7[t].to_f32(), xs);
                        }
                    }
                }
                for (c, a) in [a0, a1, a2, a3, a4, a5, a6, a7].iter().enumerate() {
                    let base = (co0 + c) * plane + oy * ow + ox0;
                    if let Some(o) = out.get_mut(base..base + nx) {
                        for (d, v) in o.iter_mut().zip(a.iter()) {
                            *d = if relu { v.max(0.0) } else { *v };
                        }
                    }
                }
            }
        }
    }
    if full < c_out {
        let rest = Packed {
            w: layer.w.get(full * per_out..).unwrap_or(&[]),
            bias: layer.bias.get(full..).unwrap_or(&[]),
            kernel_points: &[],
            c_in,
            c_out: c_out - full,
        };
        if let Some(o) = out.get_mut(full * plane..) {
            if S == 1 {
                let skip = skip.map(|k| k.from_channel(full));
                crate::nn::conv_tiled::conv2d_tiled(x, s, &rest, o, accumulate, relu, skip);
            } else {
                crate::nn::conv::conv2d_reference(x, s, &rest, o, accumulate, relu);
            }
        }
    }
}

/// `a[j] += wv · xs[j]` over one tile row: `XW` lanes, one 8-wide vector.
#[inline(always)]
fn fma(a: &mut [f32; XW], wv: f32, xs: &[f32; XW]) {
    for (d, &xv) in a.iter_mut().zip(xs.iter()) {
        *d += wv * xv;
    }
}

#[cfg(test)]
mod tests {
    extern crate std;
    use super::*;
    use crate::nn::conv::conv2d_reference;
    use half::f16;
    use std::vec::Vec;

    #[test]
    fn matches_the_reference_kernel() {
        let mut seed = 5u32;
        let mut rnd = || {
            seed = seed.wrapping_mul(1664525).wrapping_add(1013904223);
            (seed >> 8) as f32 / (1u32 << 24) as f32 - 0.5
        };
        for &(c_in, c_out, h, w, k, st) in &[
            (3, 4, 8, 8, 3, 1),
            (5, 17, 9, 37, 3, 1),
            (4, 9, 6, 16, 1, 1),
            (2, 8, 1, 1, 3, 1),
            (7, 3, 20, 15, 1, 1),
            (1, 1, 2, 33, 3, 1),
            (16, 24, 12, 48, 3, 1),
            (6, 5, 3, 18, 3, 1),
            (3, 2, 4, 17, 1, 1),
            (5, 16, 16, 48, 3, 2),
            (3, 11, 9, 35, 3, 2),
            (4, 8, 10, 34, 1, 2),
            (2, 9, 7, 17, 1, 2),
            (1, 8, 1, 1, 3, 2),
        ] {
            let x: Vec<f32> = (0..c_in * h * w).map(|_| rnd()).collect();
            let wt: Vec<f32> = (0..c_out * c_in * k * k).map(|_| rnd()).collect();
            let w16: Vec<f16> = wt.iter().map(|&v| f16::from_f32(v)).collect();
            let b: Vec<f32> = (0..c_out).map(|_| rnd()).collect();
            let l32 = Packed { w: &wt, bias: &b, kernel_points: &[], c_in, c_out };
            let l16 = Packed { w: &w16, bias: &b, kernel_points: &[], c_in, c_out };
            let s = ConvShape { h, w, k, stride: st };
            let n_out = c_out * out_size(h, k, st) * out_size(w, k, st);
            for (accumulate, relu) in [(false, false), (true, true), (false, true), (true, false)] {
                let old: Vec<f32> = (0..n_out).map(|_| rnd()).collect();
                let (mut a, mut r) = (old.clone(), old.clone());
                assert!(conv2d_fast(&x, s, &l32, &mut a, accumulate, relu, None));
                conv2d_reference(&x, s, &l32, &mut r, accumulate, relu);
                for (u, v) in a.iter().zip(r.iter()) {
                    assert!((u - v).abs() <= 1e-5 * v.abs().max(1.0), "{u} vs {v} ({c_in} {c_out} {h} {w} {k} {st})");
                }
                let (mut a, mut r) = (old.clone(), old.clone());
                assert!(conv2d_fast(&x, s, &l16, &mut a, accumulate, relu, None));
                conv2d_reference(&x, s, &l16, &mut r, accumulate, relu);
                for (u, v) in a.iter().zip(r.iter()) {
                    assert!((u - v).abs() <= 1e-5 * v.abs().max(1.0), "f16 weights: {u} vs {v}");
                }
            }
        }
        let layer = Packed::<f32> { w: &[], bias: &[], kernel_points: &[], c_in: 1, c_out: 1 };
        assert!(!conv2d_fast(
            &[0.0; 25],
            ConvShape { h: 5, w: 5, k: 5, stride: 1 },
            &layer,
            &mut [0.0; 25],
            false,
            false,
            None
        ));
    }
}
