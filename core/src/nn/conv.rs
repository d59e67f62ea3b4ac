//! 2D convolution over `[C, H, W]` maps with folded BatchNorm (bias), optional accumulation
//! into the output (residual add) and ReLU. [`conv2d_reference`] is the oracle: a direct conv
//! written as row-wise multiply-adds. [`conv2d`] dispatches 1×1 and 3×3 convs at stride 1 or
//! 2 over f32 maps to the fast kernel of `conv_fast.rs`, other stride-1 convs (f16 grids) to
//! the register-tiled kernel of `conv_tiled.rs`, both tested against the oracle. Both can skip
//! background tiles (`sparse.rs`).

use crate::model::weights::Packed;
use crate::nn::conv_fast;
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

/// One conv call's input and options: what every kernel takes besides the layer and output.
#[derive(Clone, Copy)]
pub struct Call<'a, I = f32> {
    pub x: &'a [I],
    pub s: ConvShape,
    /// Add the output's old contents (the residual) instead of overwriting them.
    pub accumulate: bool,
    pub relu: bool,
    /// Background tiles to skip (`sparse.rs`), indexed by the call's output channels.
    pub skip: Option<Skip<'a>>,
}

impl<I> Call<'_, I> {
    /// The same call for the layer's output channels from `c` on (a split's second part).
    fn channels_from(self, c: usize) -> Self {
        Call { skip: self.skip.map(|k| k.from_channel(c)), ..self }
    }
}

/// [`conv2d`], split over the host's [`Fork`] when given and the conv is big enough. The fast
/// kernel's blocks of [`conv_fast::CO`] output channels go half to each thread; an odd block
/// left over is split by output rows, at the row that halves its active cells (all cells when
/// dense). Other kernels split the output channels at a block. Each element is computed by the
/// same kernel in the same order as unsplit, so the result is the same bits.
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
    let macs = layer.c_out * layer.c_in * s.k * s.k * oh * ow;
    let fork = fork.filter(|_| macs >= crate::par::MIN_SPLIT_MACS);
    let done = match (fork, I::as_f32(x)) {
        (Some(f), Some(x)) if conv_fast::supports(s.k, s.stride) => {
            split_fast(Call { x, s, accumulate, relu, skip }, layer, out, f)
        }
        (Some(f), _) => split_channels(Call { x, s, accumulate, relu, skip }, layer, out, f),
        _ => false,
    };
    if !done {
        conv2d_skip(x, s, layer, out, accumulate, relu, skip);
    }
}

/// Some output channels of a layer and their output.
type Part<'w, 'o, T> = (Packed<'w, T>, &'o mut [f32]);

/// `layer` (`kk` taps) and its output `out` (`plane` cells a channel) split at output channel
/// `c`: the channels before `c` and those from `c` on, or `None` if a buffer is too short.
fn split_at<'w, 'o, T: Elem>(
    layer: &Packed<'w, T>,
    kk: usize,
    out: &'o mut [f32],
    plane: usize,
    c: usize,
) -> Option<[Part<'w, 'o, T>; 2]> {
    if layer.w.len() < layer.c_out * layer.c_in * kk || layer.bias.len() < layer.c_out {
        return None;
    }
    let (wa, wb) = layer.w.split_at_checked(c * layer.c_in * kk)?;
    let (ba, bb) = layer.bias.split_at_checked(c)?;
    let (oa, ob) = out.split_at_mut_checked(c * plane)?;
    let rest = layer.c_out.checked_sub(c)?;
    let part = |w, bias, c_out| Packed { w, bias, kernel_points: &[], c_in: layer.c_in, c_out };
    Some([(part(wa, ba, c), oa), (part(wb, bb, rest), ob)])
}

/// The row where the active cells of `skip`'s mask (all cells without one) reach half.
fn balance_row(oh: usize, ow: usize, skip: Option<Skip<'_>>) -> usize {
    let Some(k) = skip else { return oh / 2 };
    let row = |y: usize| k.mask.get(y * ow..y * ow + ow).map_or(ow, |m| m.iter().filter(|&&v| v != 0).count());
    let total: usize = (0..oh).map(row).sum();
    let mut seen = 0;
    for y in 0..oh {
        seen += row(y);
        if 2 * seen >= total {
            return y + 1;
        }
    }
    oh / 2
}

/// The fast kernel on two threads (see [`conv2d_par`]); `false` (nothing written) if the
/// buffers are too short to split.
fn split_fast<T: Elem>(c: Call<'_>, layer: &Packed<'_, T>, out: &mut [f32], f: &dyn crate::par::Fork) -> bool {
    use conv_fast::{conv2d_fast_rows, Band, Flat, CO};
    let s = c.s;
    let (oh, ow) = (out_size(s.h, s.k, s.stride), out_size(s.w, s.k, s.stride));
    let (plane, c_out, kk) = (oh * ow, layer.c_out, s.k * s.k);
    if out.len() < c_out * plane {
        return false;
    }
    // Whole blocks for each thread: a = 0 .. pair, b = pair .. 2·pair; rows split the rest.
    let pair = c_out.div_ceil(CO) / 2 * CO;
    let b_end = (2 * pair).min(c_out);
    let Some([(lab, oab), (ls, os)]) = split_at(layer, kk, out, plane, b_end) else { return false };
    let Some([(la, oa), (lb, ob)]) = split_at(&lab, kk, oab, plane, pair) else { return false };
    let shared = ls.c_out;
    let m = if shared > 0 { balance_row(oh, ow, c.skip) } else { oh };
    let (mut top, mut bottom): ([&mut [f32]; CO], [&mut [f32]; CO]) = Default::default();
    for ((t, b), p) in top.iter_mut().zip(bottom.iter_mut()).zip(os.chunks_mut(plane)) {
        (*t, *b) = p.split_at_mut((m * ow).min(p.len()));
    }
    let (top, bottom) = (top.get_mut(..shared).unwrap_or_default(), bottom.get_mut(..shared).unwrap_or_default());
    let (cb, cs) = (c.channels_from(pair), c.channels_from(b_end));
    f.join(
        &mut || {
            conv2d_fast_rows(c, &la, &mut Flat { out: oa, plane }, 0..oh);
            conv2d_fast_rows(cs, &ls, &mut Band { rows: top, start: 0 }, 0..m);
        },
        &mut || {
            conv2d_fast_rows(cb, &lb, &mut Flat { out: ob, plane }, 0..oh);
            conv2d_fast_rows(cs, &ls, &mut Band { rows: bottom, start: m * ow }, m..oh);
        },
    );
    true
}

/// Any kernel on two threads, the output channels split at a block; `false` (nothing
/// written) if there is only one block or the buffers are too short.
fn split_channels<I: Elem, T: Elem>(
    c: Call<'_, I>,
    layer: &Packed<'_, T>,
    out: &mut [f32],
    f: &dyn crate::par::Fork,
) -> bool {
    let s = c.s;
    let plane = out_size(s.h, s.k, s.stride) * out_size(s.w, s.k, s.stride);
    let half = (layer.c_out / 2).div_ceil(conv_fast::CO) * conv_fast::CO;
    if half == 0 || half >= layer.c_out {
        return false;
    }
    let Some([(la, oa), (lb, ob)]) = split_at(layer, s.k * s.k, out, plane, half) else { return false };
    let cb = c.channels_from(half);
    f.join(&mut || conv2d_skip(c.x, s, &la, oa, c.accumulate, c.relu, c.skip), &mut || {
        conv2d_skip(cb.x, s, &lb, ob, cb.accumulate, cb.relu, cb.skip)
    });
    true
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
            if conv_fast::conv2d_fast(xf, s, layer, out, accumulate, relu, skip) {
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

    /// Pseudo-random values in [−0.5, 0.5) from `seed` (an LCG: the same values every run).
    fn uniform(seed: u32) -> impl FnMut() -> f32 {
        let mut s = seed;
        move || {
            s = s.wrapping_mul(1664525).wrapping_add(1013904223);
            (s >> 8) as f32 / (1u32 << 24) as f32 - 0.5
        }
    }

    #[test]
    fn matches_the_seven_loop_conv() {
        let mut rnd = uniform(7);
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

    /// Runs the two halves one after the other, `b` first (any order must give the same bits).
    struct Serial;
    impl crate::par::Fork for Serial {
        fn join(&self, a: &mut (dyn FnMut() + Send), b: &mut (dyn FnMut() + Send)) {
            b();
            a();
        }
    }

    /// Split over a fork, every conv shape writes every output cell exactly as unsplit: whole
    /// blocks per thread, an odd block split by rows (at the middle dense, at the half of the
    /// active cells sparse), a single block by rows only, the f16-input kernel by channels.
    #[test]
    fn split_over_a_fork_is_the_same_bits() {
        let mut rnd = uniform(11);
        for &(c_in, c_out, h, w, k, st) in &[
            (8, 48, 30, 40, 3, 1),
            (8, 14, 40, 40, 3, 1),
            (8, 32, 30, 40, 3, 1),
            (8, 40, 30, 40, 3, 2),
            (20, 64, 20, 24, 1, 1),
            (16, 80, 30, 30, 1, 2),
        ] {
            let (oh, ow) = (out_size(h, k, st), out_size(w, k, st));
            let x: Vec<f32> = (0..c_in * h * w).map(|_| rnd()).collect();
            let x16: Vec<half::f16> = x.iter().map(|&v| half::f16::from_f32(v)).collect();
            let wt: Vec<f32> = (0..c_out * c_in * k * k).map(|_| rnd()).collect();
            let b: Vec<f32> = (0..c_out).map(|_| rnd()).collect();
            let layer = Packed { w: &wt, bias: &b, kernel_points: &[], c_in, c_out };
            let s = ConvShape { h, w, k, stride: st };
            assert!(c_out * c_in * k * k * oh * ow >= crate::par::MIN_SPLIT_MACS / 8);
            // Active cells only in the first rows, so the sparse balance row is not the middle.
            let mask: Vec<u8> = (0..oh * ow).map(|i| u8::from(i < ow * (oh / 4) && i % 3 == 0)).collect();
            let bg: Vec<f32> = (0..c_out).map(|_| rnd()).collect();
            assert!(balance_row(oh, ow, Some(Skip { mask: &mask, bg: &bg })) <= oh / 4);
            for skip in [None, Some(Skip { mask: &mask, bg: &bg })] {
                for (accumulate, relu) in [(false, true), (true, false)] {
                    let old: Vec<f32> = (0..c_out * oh * ow).map(|_| rnd()).collect();
                    let (mut one, mut two) = (old.clone(), old.clone());
                    conv2d_skip(&x, s, &layer, &mut one, accumulate, relu, skip);
                    split_fast(Call { x: &x, s, accumulate, relu, skip }, &layer, &mut two, &Serial);
                    assert!(one.iter().zip(&two).all(|(a, b)| a.to_bits() == b.to_bits()), "{c_out} {h} {w} {k} {st}");
                    // Through the dispatcher with a fork, and the f16-input kernel's channel split.
                    let mut par = old.clone();
                    conv2d_par(&x, s, &layer, &mut par, accumulate, relu, Some(&Serial), skip);
                    assert!(one.iter().zip(&par).all(|(a, b)| a.to_bits() == b.to_bits()));
                    if st == 1 {
                        let (mut one, mut two) = (old.clone(), old.clone());
                        conv2d_skip(&x16, s, &layer, &mut one, accumulate, relu, skip);
                        let split =
                            split_channels(Call { x: &x16, s, accumulate, relu, skip }, &layer, &mut two, &Serial);
                        // One block (14 channels) is not split by channels.
                        assert_eq!(split, c_out > conv_fast::CO);
                        assert!(!split || one.iter().zip(&two).all(|(a, b)| a.to_bits() == b.to_bits()));
                    }
                }
            }
        }
        // Nothing to split: one block for the channel split, short buffers for either.
        let layer = Packed { w: &[0.5f32; 9 * 16], bias: &[0.0; 16], kernel_points: &[], c_in: 1, c_out: 16 };
        let s = ConvShape { h: 4, w: 4, k: 3, stride: 1 };
        let c = Call { x: &[0.0f32; 16], s, accumulate: false, relu: false, skip: None };
        assert!(!split_channels(c, &layer, &mut [0.0; 256], &Serial));
        let short = Packed { w: &[0.5f32; 9 * 8], bias: &[0.0; 16], kernel_points: &[], c_in: 1, c_out: 16 };
        assert!(!split_fast(c, &short, &mut [0.0; 256], &Serial));
        assert!(!split_fast(c, &layer, &mut [0.0; 100], &Serial));
    }
}
