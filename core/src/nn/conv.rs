//! 2D convolution over `[C, H, W]` maps with folded BatchNorm (bias), optional accumulation
//! into the output (residual add) and ReLU. [`conv2d_reference`] is the oracle: a direct conv
//! written as row-wise multiply-adds. [`conv2d`] dispatches 1×1 and 3×3 convs at stride 1 or
//! 2 over f32 maps to the fast kernel of `conv_fast.rs`, other stride-1 convs (f16 grids) to
//! the register-tiled kernel of `conv_tiled.rs`, both tested against the oracle. Both can skip
//! background tiles (`sparse.rs`).

use crate::model::weights::Packed;
use crate::nn::sparse::Skip;
use crate::num::Elem;

/// Output size of a `k`×`k` conv with padding `k/2` and `stride` over `n` inputs.
#[inline]
pub fn out_size(n: usize, k: usize, stride: usize) -> usize {
    let p = k / 2;
    (n + 2 * p).saturating_sub(k) / stride.max(1) + 1
}

/// Shape of one conv call.
#[derive(Clone, Copy, Debug)]
pub struct ConvShape {
    pub h: usize,
    pub w: usize,
    pub k: usize,
    pub stride: usize,
}

/// [`conv2d`], split over the host's [`Fork`] when given and the conv is big enough: the
/// output channels in two halves (the first a multiple of the fast kernel's block), each half
/// the same kernel and order as unsplit, so the result is the same bits.
#[allow(clippy::too_many_arguments)]
pub fn conv2d_par<I: Elem, T: Elem>(
    x: &[I],
    s: ConvShape,
    layer: &Packed<'_, T>,
    out: &mut [f32],
    accumulate: bool,
    relu: bool,
    fork: Option<&dyn crate::par::Fork>,
    skip: Option<Skip<'_>>,
) {
    let (oh, ow) = (out_size(s.h, s.k, s.stride), out_size(s.w, s.k, s.stride));
    let per_out = layer.c_in * s.k * s.k;
    let macs = layer.c_out * per_out * oh * ow;
    let block = crate::nn::conv_fast::CO;
    let half = (layer.c_out / 2).div_ceil(block) * block;
    let split = match fork {
        Some(f) if macs >= crate::par::MIN_SPLIT_MACS && half > 0 && half < layer.c_out => {
            match (layer.w.split_at_checked(half * per_out), layer.bias.split_at_checked(half)) {
                (Some(w), Some(b)) => out.split_at_mut_checked(half * oh * ow).map(|o| (f, w, b, o)),
                _ => None,
            }
        }
        _ => None,
    };
    let Some((f, (wa, wb), (ba, bb), (oa, ob))) = split else {
        conv2d_skip(x, s, layer, out, accumulate, relu, skip);
        return;
    };
    let la = Packed { w: wa, bias: ba, kernel_points: &[], c_in: layer.c_in, c_out: half };
    let lb = Packed { w: wb, bias: bb, kernel_points: &[], c_in: layer.c_in, c_out: layer.c_out - half };
    let sb = skip.map(|k| k.from_channel(half));
    f.join(&mut || conv2d_skip(x, s, &la, oa, accumulate, relu, skip), &mut || {
        conv2d_skip(x, s, &lb, ob, accumulate, relu, sb)
    });
}

/// `out (+)= conv(x)` then optional ReLU. `x` is `[c_in, h, w]`, `out` `[c_out, oh, ow]`.
/// With `accumulate`, the old contents of `out` are added (the residual); otherwise overwritten.
pub fn conv2d<I: Elem, T: Elem>(
    x: &[I],
    s: ConvShape,
    layer: &Packed<'_, T>,
    out: &mut [f32],
    accumulate: bool,
    relu: bool,
) {
    conv2d_skip(x, s, layer, out, accumulate, relu, None);
}

/// [`conv2d`] that writes `skip`'s background into output tiles its mask leaves out (the
/// fast and tiled kernels; the reference computes every cell).
pub fn conv2d_skip<I: Elem, T: Elem>(
    x: &[I],
    s: ConvShape,
    layer: &Packed<'_, T>,
    out: &mut [f32],
    accumulate: bool,
    relu: bool,
    skip: Option<Skip<'_>>,
) {
    if s.stride <= 2 {
        if let Some(xf) = I::as_f32(x) {
            if crate::nn::conv_fast::conv2d_fast(xf, s, layer, out, accumulate, relu, skip) {
                return;
            }
        }
    }
    if s.stride == 1 && s.k <= crate::nn::conv_tiled::MAX_K {
        crate::nn::conv_tiled::conv2d_tiled(x, s, layer, out, accumulate, relu, skip);
    } else {
        conv2d_reference(x, s, layer, out, accumulate, relu);
    }
}

/// The reference kernel (same contract as [`conv2d`]).
pub fn conv2d_reference<I: Elem, T: Elem>(
    x: &[I],
    s: ConvShape,
    layer: &Packed<'_, T>,
    out: &mut [f32],
    accumulate: bool,
    relu: bool,
) {
    let ConvShape { h, w, k, stride } = s;
    let (c_in, c_out) = (layer.c_in, layer.c_out);
    let p = k / 2;
    let oh = out_size(h, k, stride);
    let ow = out_size(w, k, stride);
    let plane = oh * ow;
    for co in 0..c_out {
        let Some(o) = out.get_mut(co * plane..co * plane + plane) else { return };
        let b = layer.bias.get(co).copied().unwrap_or(0.0);
        if accumulate {
            o.iter_mut().for_each(|v| *v += b);
        } else {
            o.fill(b);
        }
        for ci in 0..c_in {
            let Some(xin) = x.get(ci * h * w..(ci + 1) * h * w) else { break };
            let wbase = (co * c_in + ci) * k * k;
            for ky in 0..k {
                for kx in 0..k {
                    let wv = layer.w.get(wbase + ky * k + kx).copied().unwrap_or_default().to_f32();
                    if wv == 0.0 {
                        continue;
                    }
                    // Output columns whose input column ox·stride + kx − p lies in 0..w.
                    let lo = if kx >= p { 0 } else { (p - kx).div_ceil(stride) };
                    let hi = if w + p > kx { ((w + p - kx - 1) / stride + 1).min(ow) } else { 0 };
                    if lo >= hi {
                        continue;
                    }
                    for oy in 0..oh {
                        let iy = oy * stride + ky;
                        if iy < p || iy - p >= h {
                            continue;
                        }
                        let row = (iy - p) * w;
                        let x0 = row + lo * stride + kx - p;
                        let (Some(orow), Some(xrow)) = (o.get_mut(oy * ow + lo..oy * ow + hi), xin.get(x0..)) else {
                            continue;
                        };
                        if stride == 1 {
                            for (ov, xv) in orow.iter_mut().zip(xrow.iter()) {
                                *ov += wv * xv.to_f32();
                            }
                        } else {
                            for (ov, xv) in orow.iter_mut().zip(xrow.iter().step_by(stride)) {
                                *ov += wv * xv.to_f32();
                            }
                        }
                    }
                }
            }
        }
        if relu {
            o.iter_mut().for_each(|v| *v = v.max(0.0));
        }
    }
}

#[cfg(test)]
mod tests {
    extern crate std;
    use super::*;
    use std::vec;
    use std::vec::Vec;

    /// The literal 7-loop convolution.
    #[allow(clippy::too_many_arguments)]
    fn naive(
        x: &[f32],
        c_in: usize,
        h: usize,
        w: usize,
        wt: &[f32],
        b: &[f32],
        c_out: usize,
        k: usize,
        s: usize,
    ) -> Vec<f32> {
        let p = k as isize / 2;
        let (oh, ow) = (out_size(h, k, s), out_size(w, k, s));
        let mut out = vec![0.0; c_out * oh * ow];
        for co in 0..c_out {
            for oy in 0..oh {
                for ox in 0..ow {
                    let mut acc = b[co];
                    for ci in 0..c_in {
                        for ky in 0..k {
                            for kx in 0..k {
                                let iy = (oy * s + ky) as isize - p;
                                let ix = (ox * s + kx) as isize - p;
                                if iy >= 0 && ix >= 0 && (iy as usize) < h && (ix as usize) < w {
                                    acc += wt[((co * c_in + ci) * k + ky) * k + kx]
                                        * x[(ci * h + iy as usize) * w + ix as usize];
                                }
                            }
                        }
                    }
                    out[(co * oh + oy) * ow + ox] = acc;
                }
            }
        }
        out
    }

    #[test]
    fn matches_the_seven_loop_conv() {
        let mut seed = 7u32;
        let mut rnd = || {
            seed = seed.wrapping_mul(1664525).wrapping_add(1013904223);
            (seed >> 8) as f32 / (1u32 << 24) as f32 - 0.5
        };
        for &(c_in, c_out, h, w, k, s) in &[
            (3, 4, 8, 8, 3, 1),
            (2, 5, 9, 7, 3, 2),
            (4, 3, 6, 10, 1, 1),
            (5, 2, 8, 6, 1, 2),
            (1, 1, 1, 1, 3, 1),
            (2, 3, 2, 3, 3, 2),
        ] {
            let x: Vec<f32> = (0..c_in * h * w).map(|_| rnd()).collect();
            let wt: Vec<f32> = (0..c_out * c_in * k * k).map(|_| rnd()).collect();
            let b: Vec<f32> = (0..c_out).map(|_| rnd()).collect();
            let layer = Packed { w: &wt, bias: &b, kernel_points: &[], c_in, c_out };
            let want = naive(&x, c_in, h, w, &wt, &b, c_out, k, s);
            let mut got = vec![0.0; want.len()];
            conv2d_reference(&x, ConvShape { h, w, k, stride: s }, &layer, &mut got, false, false);
            for (a, b) in got.iter().zip(want.iter()) {
                assert!((a - b).abs() < 1e-5, "{a} vs {b} for {c_in} {c_out} {h} {w} {k} {s}");
            }
            // Accumulate + ReLU: out = relu(old + conv).
            let old: Vec<f32> = (0..want.len()).map(|_| rnd()).collect();
            let mut acc = old.clone();
            conv2d_reference(&x, ConvShape { h, w, k, stride: s }, &layer, &mut acc, true, true);
            for i in 0..want.len() {
                assert!((acc[i] - (old[i] + want[i]).max(0.0)).abs() < 1e-5);
            }
        }
    }
}
