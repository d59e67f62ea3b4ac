//! The register-tiled stride-1 convolution: each output tile of `CO` channels × `XW` columns
//! is accumulated in fixed-size arrays over all input channels and kernel taps, then stored
//! once, so the inner loop is a fixed-length multiply-add the compiler turns into SIMD. Same
//! contract and summation order per output element as the reference kernel (bias first, then
//! input channels, rows, columns, unfused steps), so the same bits. In production it runs the
//! first stem conv of f16 models, whose input is the f16 grid (the fast kernel reads f32 only).

use crate::model::weights::Packed;
use crate::nn::conv::{out_size, Call, ConvKernel, ConvShape};
use crate::num::Elem;

/// Output channels per tile.
pub const CO: usize = 8;
/// Output columns per tile.
pub const XW: usize = 16;
/// Largest kernel the tiled path takes.
pub const MAX_K: usize = 3;

/// The register-tiled kernel: stride-1 `k`×`k` convs (`k ≤ MAX_K`, padding `k/2`) over f32 or
/// f16 inputs.
pub struct Tiled;

impl<I: Elem> ConvKernel<I> for Tiled {
    const NAME: &'static str = "tiled";
    #[inline]
    fn supports(s: ConvShape) -> bool {
        s.stride == 1 && s.k <= MAX_K
    }
    #[inline]
    fn exact(_: ConvShape) -> bool {
        true
    }
    #[inline]
    fn skips(_: ConvShape) -> bool {
        true
    }
    fn conv<T: Elem>(c: Call<'_, I>, layer: &Packed<'_, T>, out: &mut [f32]) -> bool {
        if !<Tiled as ConvKernel<I>>::supports(c.s) {
            return false;
        }
        tiled(c, layer, out);
        true
    }
}

/// [`Tiled`]'s body.
fn tiled<I: Elem, T: Elem>(c: Call<'_, I>, layer: &Packed<'_, T>, out: &mut [f32]) {
    let Call { x, s, accumulate, relu, skip } = c;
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

// In production the f16 grid with f16 weights; f32 is what the kernel computes elsewhere.
#[cfg(test)]
crate::nn::conv::conv_kernel_tests!(tiled_f16_grids, Tiled, half::f16, half::f16);
#[cfg(test)]
crate::nn::conv::conv_kernel_tests!(tiled_f32, Tiled, f32, f32);
