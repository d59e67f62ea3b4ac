//! The register-tiled stride-1 convolution: each output tile of `CO` channels × `XW` columns
//! is accumulated in fixed-size arrays over all input channels and kernel taps, then stored
//! once, so the inner loop is a fixed-length multiply-add the compiler turns into SIMD. Same
//! contract and summation order per output element as `conv2d_reference` (bias first, then
//! input channels, rows, columns), so results agree to rounding.

use crate::model::weights::Packed;
use crate::nn::conv::{out_size, ConvShape};
use crate::nn::sparse::Skip;
use crate::num::Elem;

/// Output channels per tile.
pub const CO: usize = 8;
/// Output columns per tile.
pub const XW: usize = 16;
/// Largest kernel the tiled path takes.
pub const MAX_K: usize = 3;

/// Stride-1 `k`×`k` conv (`k ≤ 3`) with padding `k/2`; see `conv2d_skip`.
pub fn conv2d_tiled<I: Elem, T: Elem>(
    x: &[I],
    s: ConvShape,
    layer: &Packed<'_, T>,
    out: &mut [f32],
    accumulate: bool,
    relu: bool,
    skip: Option<Skip<'_>>,
) {
    let ConvShape { h, w, k, .. } = s;
    let (c_in, c_out) = (layer.c_in, layer.c_out);
    let p = k / 2;
    let (oh, ow) = (out_size(h, k, 1), out_size(w, k, 1));
    let plane = oh * ow;
    let kk = k * k;
    let mut co0 = 0;
    while co0 < c_out {
        let nco = CO.min(c_out - co0);
        for oy in 0..oh {
            let mut ox0 = 0;
            while ox0 < ow {
                let nx = XW.min(ow - ox0);
                if let Some(k) = skip.filter(|k| k.inactive(oy * ow + ox0, nx)) {
                    k.fill(out, plane, oy * ow + ox0, nx, co0, nco);
                    ox0 += XW;
                    continue;
                }
                let mut acc = [[0.0f32; XW]; CO];
                for (c, a) in acc.iter_mut().enumerate().take(nco) {
                    let b = layer.bias.get(co0 + c).copied().unwrap_or(0.0);
                    let base = (co0 + c) * plane + oy * ow + ox0;
                    if accumulate {
                        if let Some(o) = out.get(base..base + nx) {
                            for (d, v) in a.iter_mut().zip(o.iter()) {
                                *d = *v + b;
                            }
                        }
                    } else {
                        a.iter_mut().for_each(|d| *d = b);
                    }
                }
                for ci in 0..c_in {
                    let Some(xin) = x.get(ci * h * w..(ci + 1) * h * w) else { break };
                    for ky in 0..k {
                        let iy = oy + ky;
                        if iy < p || iy - p >= h {
                            continue;
                        }
                        let Some(row) = xin.get((iy - p) * w..(iy - p) * w + w) else { continue };
                        // Input columns ox0 − p .. ox0 − p + XW + k − 1, zero outside the map.
                        let mut inp = [0.0f32; XW + MAX_K - 1];
                        let start = ox0 as isize - p as isize;
                        if start >= 0 && start as usize + XW + k - 1 <= w {
                            if let Some(src) = row.get(start as usize..start as usize + XW + k - 1) {
                                for (d, v) in inp.iter_mut().zip(src.iter()) {
                                    *d = v.to_f32();
                                }
                            }
                        } else {
                            for (t, d) in inp.iter_mut().enumerate().take(XW + k - 1) {
                                let ix = start + t as isize;
                                if ix >= 0 {
                                    if let Some(v) = row.get(ix as usize) {
                                        *d = v.to_f32();
                                    }
                                }
                            }
                        }
                        for kx in 0..k {
                            let Some(win) = inp.get(kx..kx + XW) else { continue };
                            let mut xs = [0.0f32; XW];
                            xs.copy_from_slice(win);
                            for (c, a) in acc.iter_mut().enumerate().take(nco) {
                                let wi = ((co0 + c) * c_in + ci) * kk + ky * k + kx;
                                let wv = layer.w.get(wi).copied().unwrap_or_default().to_f32();
                                for j in 0..XW {
                                    a[j] += wv * xs[j];
                                }
                            }
                        }
                    }
                }
                for (c, a) in acc.iter().enumerate().take(nco) {
                    let base = (co0 + c) * plane + oy * ow + ox0;
                    if let Some(o) = out.get_mut(base..base + nx) {
                        for (d, v) in o.iter_mut().zip(a.iter()) {
                            *d = if relu { v.max(0.0) } else { *v };
                        }
                    }
                }
                ox0 += XW;
            }
        }
        co0 += CO;
    }
}

#[cfg(test)]
mod tests {
    extern crate std;
    use super::*;
    use crate::nn::conv::conv2d_reference;
    use std::vec::Vec;

    #[test]
    fn matches_the_reference_kernel() {
        let mut seed = 99u32;
        let mut rnd = || {
            seed = seed.wrapping_mul(1664525).wrapping_add(1013904223);
            (seed >> 8) as f32 / (1u32 << 24) as f32 - 0.5
        };
        for &(c_in, c_out, h, w, k) in &[
            (3, 4, 8, 8, 3),
            (5, 17, 9, 37, 3),
            (4, 9, 6, 16, 1),
            (2, 8, 1, 1, 3),
            (7, 3, 20, 15, 1),
            (1, 1, 2, 33, 3),
            (16, 24, 12, 48, 3),
        ] {
            let x: Vec<f32> = (0..c_in * h * w).map(|_| rnd()).collect();
            let wt: Vec<f32> = (0..c_out * c_in * k * k).map(|_| rnd()).collect();
            let b: Vec<f32> = (0..c_out).map(|_| rnd()).collect();
            let layer = Packed { w: &wt, bias: &b, kernel_points: &[], c_in, c_out };
            let s = ConvShape { h, w, k, stride: 1 };
            for (accumulate, relu) in [(false, false), (true, true), (false, true)] {
                let old: Vec<f32> = (0..c_out * h * w).map(|_| rnd()).collect();
                let (mut a, mut r) = (old.clone(), old.clone());
                conv2d_tiled(&x, s, &layer, &mut a, accumulate, relu, None);
                conv2d_reference(&x, s, &layer, &mut r, accumulate, relu);
                for (u, v) in a.iter().zip(r.iter()) {
                    assert!((u - v).abs() <= 1e-5 * v.abs().max(1.0), "{u} vs {v} ({c_in} {c_out} {h} {w} {k})");
                }
            }
        }
    }
}
