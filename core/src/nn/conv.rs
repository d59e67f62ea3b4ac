//! 2D convolution over `[C, H, W]` maps with folded BatchNorm (bias), optional accumulation
//! into the output (residual add) and ReLU: what every conv kernel computes. A kernel is a
//! [`ConvKernel`]: it takes one [`Call`] (input, shape, options, the tiles it may skip), the
//! packed layer and the output. [`Reference`] is the oracle, a direct conv written as row-wise
//! multiply-adds; the fast kernel (`conv_fast.rs`, 1×1 and 3×3 at stride 1 or 2 over f32 maps, its 1×1 convs in `conv_pointwise.rs`)
//! and the register-tiled one (`conv_tiled.rs`, stride 1, f16 grids) sit beside it, and
//! `dispatch.rs` picks one per call. One test suite (`conv_kernel_tests!`) runs every kernel
//! against the reference on the inputs it gets in production.
//!
//! This file imports no other kernel: the kernels import it, the dispatcher imports them.

use crate::model::weights::Packed;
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

impl ConvShape {
    /// Cells of one output channel: `out_size(h) · out_size(w)`.
    #[inline]
    pub fn out_cells(&self) -> usize {
        out_size(self.h, self.k, self.stride) * out_size(self.w, self.k, self.stride)
    }
}

/// What a kernel may skip: tiles of output cells that are all inactive get the background
/// (`sparse.rs` marks the mask and computes the background).
#[derive(Clone, Copy)]
pub struct Skip<'a> {
    pub mask: &'a [u8],
    pub bg: &'a [f32],
}

impl Skip<'_> {
    /// Whether output cells `at .. at + n` are all inactive.
    #[inline]
    pub fn inactive(&self, at: usize, n: usize) -> bool {
        self.mask.get(at..at + n).is_some_and(|m| m.iter().all(|&v| v == 0))
    }

    /// Writes the background of channels `co0 .. co0 + nco` into output cells `at .. at + n`
    /// (`plane` cells a channel).
    #[inline]
    pub fn fill(&self, out: &mut [f32], plane: usize, at: usize, n: usize, co0: usize, nco: usize) {
        for c in co0..co0 + nco {
            let b = self.bg.get(c).copied().unwrap_or(0.0);
            if let Some(o) = out.get_mut(c * plane + at..c * plane + at + n) {
                o.fill(b);
            }
        }
    }

    /// The same skip for the output channels from `c` on (a split conv's second half).
    pub fn from_channel(self, c: usize) -> Self {
        Skip { mask: self.mask, bg: self.bg.get(c..).unwrap_or(&[]) }
    }
}

/// One conv call's input and options: what every kernel takes besides the layer and output.
/// `x` is `[c_in, h, w]` (`I`: f32 maps, or the f16 grids), the output `[c_out, oh, ow]`.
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

impl<'a, I: Elem> Call<'a, I> {
    /// A dense call (no skip): `out (+)= conv(x)`, then the optional ReLU.
    pub fn dense(x: &'a [I], s: ConvShape, accumulate: bool, relu: bool) -> Self {
        Call { x, s, accumulate, relu, skip: None }
    }

    /// The same call for the layer's output channels from `c` on (a split's second part).
    pub fn channels_from(self, c: usize) -> Self {
        Call { skip: self.skip.map(|k| k.from_channel(c)), ..self }
    }

    /// The same call over the input as f32, when `I` is f32 (the fast kernel reads f32 maps
    /// in place); `None` for f16 grids.
    #[inline]
    pub fn as_f32(self) -> Option<Call<'a, f32>> {
        let x = I::as_f32(self.x)?;
        Some(Call { x, s: self.s, accumulate: self.accumulate, relu: self.relu, skip: self.skip })
    }
}

/// A conv kernel over inputs of `I`: `out (+)= conv(c.x)` with `layer`, then the optional ReLU.
///
/// Contract, for every kernel: with `c.accumulate` the old contents of `out` are added (the
/// residual), otherwise overwritten; the output is `[layer.c_out, oh, ow]` with
/// `oh = out_size(h, k, stride)`. Per output element the sum runs bias (after the old value
/// when accumulating), then input channels, kernel rows, kernel columns, each step `acc + w·x`
/// in f32, so a kernel whose steps round as the reference's ([`ConvKernel::exact`]) gives the
/// reference's bits on finite inputs (up to the sign of a zero: the reference skips zero
/// weights and the zero padding, others add them). A kernel that skips ([`ConvKernel::skips`])
/// writes `c.skip`'s background into output tiles whose cells are all inactive (tiles of its
/// own size: which cells those are is the kernel's business) and computes every other tile
/// densely. Buffers shorter than the shape says never panic: the cells that do not fit are
/// left alone (the result is then unspecified, not undefined).
pub trait ConvKernel<I: Elem> {
    /// The kernel's name (tests, benches).
    const NAME: &'static str;
    /// Whether the kernel computes convs of shape `s`.
    fn supports(s: ConvShape) -> bool;
    /// Whether its result for shape `s` is the reference's bits (same order and rounding of
    /// every step); otherwise it agrees to rounding (the fused multiply-adds of the fast kernel).
    fn exact(s: ConvShape) -> bool;
    /// Whether it honours `Call::skip` for shape `s` (the reference computes every cell).
    fn skips(s: ConvShape) -> bool;
    /// Runs the call; `false` (nothing written) when it does not support `c.s`.
    fn conv<T: Elem>(c: Call<'_, I>, layer: &Packed<'_, T>, out: &mut [f32]) -> bool;
}

/// The reference kernel: every `k`×`k` conv at every stride, over f32 or f16 inputs; the oracle
/// of the others. It ignores `Call::skip` and computes every cell.
pub struct Reference;

impl<I: Elem> ConvKernel<I> for Reference {
    const NAME: &'static str = "reference";
    fn supports(_: ConvShape) -> bool {
        true
    }
    fn exact(_: ConvShape) -> bool {
        true
    }
    fn skips(_: ConvShape) -> bool {
        false
    }
    fn conv<T: Elem>(c: Call<'_, I>, layer: &Packed<'_, T>, out: &mut [f32]) -> bool {
        reference(c.x, c.s, layer, out, c.accumulate, c.relu);
        true
    }
}

/// The reference kernel's body: every output cell, the skip ignored (the call's fields as
/// parameters, the signature the loops had before [`Call`]).
fn reference<I: Elem, T: Elem>(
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

/// Instantiates the shared kernel test suite ([`suite`]) as module `$name`: kernel `$k` over
/// inputs `$i` and weights `$t` (tract's `test_mmm_kernel_f32!`). Invoke it beside each kernel,
/// once for every pair of element types the kernel gets in production.
#[cfg(test)]
macro_rules! conv_kernel_tests {
    ($name:ident, $k:ty, $i:ty, $t:ty) => {
        #[cfg(test)]
        mod $name {
            #[allow(unused_imports)]
            use super::*;
            use $crate::nn::conv::suite;

            #[test]
            fn matches_the_reference() {
                suite::matches_the_reference::<$k, $i, $t>();
            }

            #[test]
            fn skips_only_background_tiles() {
                suite::skips_only_background_tiles::<$k, $i, $t>();
            }

            #[test]
            fn short_buffers_never_panic() {
                suite::short_buffers_never_panic::<$k, $i, $t>();
            }
        }
    };
}
#[cfg(test)]
pub(crate) use conv_kernel_tests;

/// The test suite every [`ConvKernel`] runs ([`conv_kernel_tests!`]): on the shapes of the
/// presets' convs (their channel counts, maps cut to a few tiles) and the edges of the tilings,
/// the kernel against [`Reference`] on the same call, to the bit where [`ConvKernel::exact`]
/// says so, else within [`suite::TOLERANCE`] (relative, at least 1 absolute).
#[cfg(test)]
pub(crate) mod suite {
    extern crate std;
    use super::*;
    use std::vec;
    use std::vec::Vec;

    /// The tolerance of a kernel that is not [`ConvKernel::exact`]: `|got − want| ≤ TOLERANCE ·
    /// max(|want|, 1)` (the fused multiply-adds round once where the reference rounds twice).
    pub(crate) const TOLERANCE: f32 = 1e-5;

    /// `(c_in, c_out, h, w, k, stride)`.
    pub(crate) type Shape = (usize, usize, usize, usize, usize, usize);

    /// The convs of the presets (`Config::preset`: 64 render channels, stems of 32, bottleneck
    /// stages of widths 24 .. 96 with 4× outputs, compact basic stages 32 .. 96, multi-scale
    /// stage inputs with the next grid's 64 channels appended, FPN of 128 or 64, heads of 96 or
    /// 64 and the classification + regression conv of `classes + 6`), on maps of a few tiles
    /// with interior and edge tiles, then the edges of the tilings.
    pub(crate) const SHAPES: &[Shape] = &[
        (64, 32, 12, 37, 3, 1),  // stem conv 0 (the rendered grid, f16 in f16 models)
        (32, 32, 11, 21, 3, 1),  // stem conv 1
        (32, 96, 12, 37, 1, 2),  // stage 0 downsample (1×1, stride 2)
        (32, 24, 12, 37, 1, 1),  // bottleneck c1
        (24, 24, 12, 37, 3, 2),  // bottleneck c2 at stride 2
        (24, 96, 6, 19, 1, 1),   // bottleneck c3 (accumulates the residual)
        (160, 48, 8, 22, 1, 1),  // multi-scale stage 1 input (96 + 64 channels)
        (96, 48, 10, 21, 3, 2),  // compact stage 1 c1 (32 + 64 channels, stride 2)
        (48, 48, 5, 11, 3, 1),   // compact c2
        (384, 128, 3, 5, 1, 1),  // FPN lateral of the last stage
        (128, 128, 6, 10, 3, 1), // FPN up conv
        (128, 96, 6, 10, 3, 1),  // head tower
        (96, 10, 6, 10, 3, 1),   // classification + regression (4 classes + 6)
        (64, 7, 6, 11, 3, 1),    // compact head, one class + 6
        // Tiling edges: maps of one cell, under one tile, partial channel blocks, input
        // channels past one staged chunk (64) and not a multiple of it.
        (2, 8, 1, 1, 3, 1),
        (1, 1, 2, 33, 3, 1),
        (3, 5, 2, 3, 3, 2),
        (5, 17, 9, 37, 3, 1),
        (4, 9, 6, 16, 1, 1),
        (2, 9, 7, 17, 1, 2),
        (131, 16, 4, 13, 3, 1),
        (1, 8, 1, 1, 3, 2),
        (7, 3, 20, 15, 1, 1),
        (6, 5, 3, 18, 3, 1),
        (37, 48, 9, 20, 3, 1),
        (40, 32, 10, 18, 3, 2),
        (33, 25, 6, 10, 1, 1),
        (64, 16, 5, 9, 1, 2),
        (20, 24, 4, 67, 1, 2), // a stride-2 1×1 row of two 16-lane vectors and more
        // Shapes only the reference takes.
        (3, 4, 7, 9, 5, 1),
        (2, 3, 9, 8, 3, 3),
    ];

    /// Pseudo-random values in [−0.5, 0.5) from `seed` (an LCG: the same values every run).
    pub(crate) fn uniform(seed: u32) -> impl FnMut() -> f32 {
        let mut s = seed;
        move || {
            s = s.wrapping_mul(1664525).wrapping_add(1013904223);
            (s >> 8) as f32 / (1u32 << 24) as f32 - 0.5
        }
    }

    /// Whether a kernel's `got` passes for the reference's `want`.
    pub(crate) fn agrees(got: f32, want: f32, exact: bool) -> bool {
        if exact {
            got.to_bits() == want.to_bits()
        } else {
            (got - want).abs() <= TOLERANCE * want.abs().max(1.0)
        }
    }

    /// One shape's input (in `I`), weights (in `T`) and biases.
    pub(crate) struct Case<I, T> {
        pub s: ConvShape,
        pub x: Vec<I>,
        pub w: Vec<T>,
        pub b: Vec<f32>,
        pub c_in: usize,
        pub c_out: usize,
    }

    impl<I: Elem, T: Elem> Case<I, T> {
        pub(crate) fn new(&(c_in, c_out, h, w, k, stride): &Shape, rnd: &mut impl FnMut() -> f32) -> Self {
            let x = (0..c_in * h * w).map(|_| I::from_f32(rnd())).collect();
            let wt = (0..c_out * c_in * k * k).map(|_| T::from_f32(rnd())).collect();
            let b = (0..c_out).map(|_| rnd()).collect();
            Case { s: ConvShape { h, w, k, stride }, x, w: wt, b, c_in, c_out }
        }
        pub(crate) fn layer(&self) -> Packed<'_, T> {
            Packed { w: &self.w, bias: &self.b, kernel_points: &[], c_in: self.c_in, c_out: self.c_out }
        }
        pub(crate) fn out_len(&self) -> usize {
            self.c_out * self.s.out_cells()
        }
    }

    const MODES: [(bool, bool); 4] = [(false, false), (false, true), (true, false), (true, true)];

    /// `K` equals the reference on every shape it supports (bits where exact), in every mode
    /// (overwrite / accumulate × ReLU or not); on the others it writes nothing and says so.
    pub(crate) fn matches_the_reference<K: ConvKernel<I>, I: Elem, T: Elem>() {
        let mut rnd = uniform(5);
        let mut ran = 0;
        for shape in SHAPES {
            let case = Case::<I, T>::new(shape, &mut rnd);
            let (s, layer) = (case.s, case.layer());
            for (accumulate, relu) in MODES {
                let old: Vec<f32> = (0..case.out_len()).map(|_| rnd()).collect();
                let (mut got, mut want) = (old.clone(), old.clone());
                let c = Call::dense(&case.x, s, accumulate, relu);
                if !K::supports(s) {
                    assert!(!K::conv(c, &layer, &mut got), "{}: ran {shape:?}", K::NAME);
                    assert!(got.iter().zip(&old).all(|(a, b)| a.to_bits() == b.to_bits()));
                    continue;
                }
                assert!(K::conv(c, &layer, &mut got), "{}: refused {shape:?}", K::NAME);
                assert!(Reference::conv(c, &layer, &mut want));
                let exact = K::exact(s);
                for (i, (&g, &r)) in got.iter().zip(&want).enumerate() {
                    assert!(
                        agrees(g, r, exact),
                        "{}: {g} vs {r} at {i} of {shape:?} (accumulate {accumulate}, relu {relu}, exact {exact})",
                        K::NAME
                    );
                }
            }
            ran += usize::from(K::supports(s));
        }
        assert!(ran >= 4, "{}: only {ran} shapes", K::NAME);
    }

    /// With a skip, every cell the mask marks is the reference's, every other one the
    /// reference's or the background; an all-background mask gives the background everywhere
    /// (a kernel that does not skip: the reference's result).
    pub(crate) fn skips_only_background_tiles<K: ConvKernel<I>, I: Elem, T: Elem>() {
        let mut rnd = uniform(9);
        for shape in SHAPES {
            let case = Case::<I, T>::new(shape, &mut rnd);
            let (s, layer) = (case.s, case.layer());
            if !K::supports(s) {
                continue;
            }
            let (oh, plane) = (out_size(s.h, s.k, s.stride), s.out_cells());
            let ow = plane / oh.max(1);
            // Active cells in the top half only, so that whole tiles below are background.
            let mask: Vec<u8> = (0..plane).map(|i| u8::from(i < ow * oh.div_ceil(2) && i % 7 == 3)).collect();
            let none = vec![0u8; plane];
            let bg: Vec<f32> = (0..case.c_out).map(|_| rnd()).collect();
            for (accumulate, relu) in MODES {
                let old: Vec<f32> = (0..case.out_len()).map(|_| rnd()).collect();
                let mut want = old.clone();
                assert!(Reference::conv(Call::dense(&case.x, s, accumulate, relu), &layer, &mut want));
                let exact = K::exact(s);
                for m in [&mask, &none] {
                    let mut got = old.clone();
                    let c = Call { skip: Some(Skip { mask: m, bg: &bg }), ..Call::dense(&case.x, s, accumulate, relu) };
                    assert!(K::conv(c, &layer, &mut got));
                    for (i, (&g, &r)) in got.iter().zip(&want).enumerate() {
                        let (cell, b) = (i % plane, bg[i / plane]);
                        let ok = if !K::skips(s) {
                            agrees(g, r, exact)
                        } else if core::ptr::eq(m, &none) {
                            g.to_bits() == b.to_bits()
                        } else if m[cell] != 0 {
                            agrees(g, r, exact)
                        } else {
                            g.to_bits() == b.to_bits() || agrees(g, r, exact)
                        };
                        assert!(ok, "{}: {g} at {i} of {shape:?} (reference {r}, background {b})", K::NAME);
                    }
                }
            }
        }
    }

    /// Two kernels that compute the same sums in the same order (e.g. one kernel at two vector
    /// widths) give the same bits on every shape of the suite both take (f32 maps and weights),
    /// overwriting and accumulating with ReLU, with and without a mask; returns how many shapes
    /// ran.
    pub(crate) fn same_bits<A: ConvKernel<f32>, B: ConvKernel<f32>>(seed: u32) -> usize {
        let mut rnd = uniform(seed);
        let mut ran = 0;
        for shape in SHAPES {
            let case = Case::<f32, f32>::new(shape, &mut rnd);
            let (s, layer) = (case.s, case.layer());
            if !(A::supports(s) && B::supports(s)) {
                continue;
            }
            let mask: Vec<u8> = (0..s.out_cells()).map(|i| u8::from(i % 5 != 1)).collect();
            let bg: Vec<f32> = (0..case.c_out).map(|_| rnd()).collect();
            for (accumulate, relu) in [(false, false), (true, true)] {
                for skip in [None, Some(Skip { mask: &mask, bg: &bg })] {
                    let old: Vec<f32> = (0..case.out_len()).map(|_| rnd()).collect();
                    let (mut a, mut b) = (old.clone(), old);
                    let c = Call { skip, ..Call::dense(&case.x, s, accumulate, relu) };
                    assert!(A::conv(c, &layer, &mut a) && B::conv(c, &layer, &mut b));
                    let same = a.iter().zip(&b).all(|(x, y)| x.to_bits() == y.to_bits());
                    assert!(
                        same,
                        "{shape:?}: {} and {} differ (accumulate {accumulate}, mask {})",
                        A::NAME,
                        B::NAME,
                        skip.is_some()
                    );
                }
            }
            ran += 1;
        }
        ran
    }

    /// Inputs, weights, biases, outputs and masks shorter than the shape says: no panic.
    pub(crate) fn short_buffers_never_panic<K: ConvKernel<I>, I: Elem, T: Elem>() {
        let mut rnd = uniform(13);
        for shape in SHAPES.iter().skip(14) {
            let case = Case::<I, T>::new(shape, &mut rnd);
            let s = case.s;
            let mask = vec![1u8; s.out_cells() / 2];
            let bg = vec![0.5f32; case.c_out / 2];
            for cut in [0, 1, 3] {
                let x = &case.x[..case.x.len().saturating_sub(cut * 5)];
                let w = &case.w[..case.w.len().saturating_sub(cut)];
                let b = &case.b[..case.b.len().saturating_sub(cut)];
                let layer = Packed { w, bias: b, kernel_points: &[], c_in: case.c_in, c_out: case.c_out };
                let mut out = vec![0.0f32; case.out_len().saturating_sub(cut * 3)];
                for skip in [None, Some(Skip { mask: &mask, bg: &bg })] {
                    let _ = K::conv(Call { x, s, accumulate: true, relu: true, skip }, &layer, &mut out);
                    let _ = K::conv(Call { x, s, accumulate: false, relu: false, skip }, &layer, &mut []);
                }
            }
        }
    }
}
#[cfg(test)]
conv_kernel_tests!(reference_f32, Reference, f32, f32);
#[cfg(test)]
conv_kernel_tests!(reference_f16, Reference, half::f16, half::f16);

#[cfg(test)]
mod tests {
    extern crate std;
    use super::*;
    use std::vec;
    use std::vec::Vec;

    /// The literal 7-loop convolution.
    fn naive(x: &[f32], layer: &Packed<'_, f32>, shape: ConvShape) -> Vec<f32> {
        let ConvShape { h, w, k, stride: s } = shape;
        let (c_in, c_out, wt, b) = (layer.c_in, layer.c_out, layer.w, layer.bias);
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

    use suite::uniform;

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
            let shape = ConvShape { h, w, k, stride: s };
            let want = naive(&x, &layer, shape);
            let mut got = vec![0.0; want.len()];
            assert!(Reference::conv(Call::dense(&x, shape, false, false), &layer, &mut got));
            for (a, b) in got.iter().zip(want.iter()) {
                assert!((a - b).abs() < 1e-5, "{a} vs {b} for {c_in} {c_out} {h} {w} {k} {s}");
            }
            // Accumulate + ReLU: out = relu(old + conv).
            let old: Vec<f32> = (0..want.len()).map(|_| rnd()).collect();
            let mut acc = old.clone();
            assert!(Reference::conv(Call::dense(&x, shape, true, true), &layer, &mut acc));
            for i in 0..want.len() {
                assert!((acc[i] - (old[i] + want[i]).max(0.0)).abs() < 1e-5);
            }
        }
    }
}
