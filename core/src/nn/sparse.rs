//! Exact sparse execution. A radar BEV grid is a few per cent occupied, and every cell of a
//! conv's output whose window reads only background cells (and no zero padding, unless the
//! background is zero) holds the same per-channel value, which depends only on the weights.
//! So every map carries a mask of the cells that may differ from its background vector; a
//! conv marks its output mask by dilating the input mask over its window, computes the
//! background once (bias, then input channels and taps, the kernels' own order), and the
//! kernels compute only the tiles that touch the mask and fill the rest with the background.
//! Every cell of every map is written either way, so any cell can still be computed densely,
//! and the result is the dense one (the background is summed in the same order as a cell).

use crate::model::weights::Packed;
pub use crate::nn::conv::Skip;
use crate::nn::conv::{out_size, Call, ConvShape};
use crate::nn::dispatch::conv2d_par;
use crate::nn::fast_step::{fused_madd, fuses};
use crate::num::Elem;
use crate::par::Fork;

/// An activation map `[c, h, w]` with its activity.
pub struct Map<'b> {
    pub x: &'b mut [f32],
    /// One byte per cell of the plane, nonzero where the cell may differ from `bg`.
    pub mask: &'b mut [u8],
    /// Per channel, the value of every cell whose mask is 0.
    pub bg: &'b mut [f32],
}

/// The background of a rendered grid: zeros (`View::bg` of the grids).
pub static ZERO_BG: [f32; crate::model::config::MAX_CHANNELS as usize] =
    [0.0; crate::model::config::MAX_CHANNELS as usize];

/// A read-only map (an input of a conv); `I` is the grids' storage type.
#[derive(Clone, Copy)]
pub struct View<'a, I = f32> {
    pub x: &'a [I],
    pub mask: &'a [u8],
    pub bg: &'a [f32],
}

impl Map<'_> {
    /// The map as a conv input.
    pub fn view(&self) -> View<'_> {
        View { x: self.x, mask: self.mask, bg: self.bg }
    }
}

/// How the CNN runs: the host's fork (or none) and whether background tiles are skipped.
/// Dense runs never read or write the masks.
#[derive(Clone, Copy)]
pub struct Exec<'f> {
    pub fork: Option<&'f dyn Fork>,
    pub sparse: bool,
}

impl Exec<'_> {
    /// One thread, every cell computed.
    pub const DENSE: Exec<'static> = Exec { fork: None, sparse: false };
}

/// A conv layer on maps: `dst (+)= conv(src)`, optional ReLU, as [`conv2d_par`] (on the
/// kernel `nn::dispatch` picks; [`Skip`] lives in `nn::conv`, re-exported here). Sparse, it
/// first marks `dst`'s mask (the old marks kept when accumulating) and background, then
/// computes only tiles that touch the mask (all of them once most cells are active). A map
/// whose mask or background is shorter than its cells or channels is computed densely and
/// marked all active (a missing mark reads as active), so a short buffer costs speed, never
/// correctness.
pub fn conv<I: Elem, T: Elem>(
    src: View<'_, I>,
    s: ConvShape,
    layer: &Packed<'_, T>,
    dst: &mut Map<'_>,
    accumulate: bool,
    relu: bool,
    ex: Exec<'_>,
) {
    let cells = out_size(s.h, s.k, s.stride) * out_size(s.w, s.k, s.stride);
    let fits = src.bg.len() >= layer.c_in && dst.bg.len() >= layer.c_out && dst.mask.len() >= cells;
    if !ex.sparse || !fits {
        conv2d_par(Call::dense(src.x, s, accumulate, relu), layer, dst.x, ex.fork);
        if ex.sparse {
            dst.mask.fill(1);
        }
        return;
    }
    let border = src.bg.iter().take(layer.c_in).any(|&v| v != 0.0);
    let active = dilate(src.mask, s, border, dst.mask, accumulate);
    // The fast kernel's 3×3 convs may fuse their multiply-adds; the background follows suit.
    let fused = I::as_f32(src.x).is_some() && fuses(s.k, s.stride);
    background(layer, s.k * s.k, src.bg, dst.bg, accumulate, relu, fused);
    // Mostly active: the mask checks would only cost.
    let skip = (active * 4 < cells * 3).then_some(Skip { mask: &*dst.mask, bg: &*dst.bg });
    conv2d_par(Call { skip, ..Call::dense(src.x, s, accumulate, relu) }, layer, dst.x, ex.fork);
}

/// Marks output cell (oy, ox) when a tap of its window reads a marked input cell (or one past
/// the end of `src`), or the zero padding while `border` (the input background is not zero);
/// with `accumulate` the old marks stay. Returns the number of marked output cells.
pub fn dilate(src: &[u8], s: ConvShape, border: bool, dst: &mut [u8], accumulate: bool) -> usize {
    let ConvShape { h, w, k, stride } = s;
    let p = k / 2;
    let (oh, ow) = (out_size(h, k, stride), out_size(w, k, stride));
    let mut n = 0;
    for oy in 0..oh {
        let Some(row) = dst.get_mut(oy * ow..oy * ow + ow) else { break };
        for (ox, d) in row.iter_mut().enumerate() {
            let hit = (accumulate && *d != 0)
                || (0..k).any(|ky| {
                    let iy = (oy * stride + ky).wrapping_sub(p);
                    (0..k).any(|kx| {
                        let ix = (ox * stride + kx).wrapping_sub(p);
                        if iy < h && ix < w {
                            src.get(iy * w + ix).is_none_or(|&m| m != 0)
                        } else {
                            border
                        }
                    })
                });
            *d = hit as u8;
            n += hit as usize;
        }
    }
    n
}

/// `bg_out[co]` = the conv's output over a window of background inputs `bg_in`: bias (plus
/// the old background when accumulating), then `w · bg_in` over input channels and taps in
/// the kernels' order, each step rounded as the kernel rounds it (`fused`: one rounding, see
/// `fast_step::fuses`), then the optional ReLU.
pub fn background<T: Elem>(
    layer: &Packed<'_, T>,
    taps: usize,
    bg_in: &[f32],
    bg_out: &mut [f32],
    accumulate: bool,
    relu: bool,
    fused: bool,
) {
    let per_out = layer.c_in * taps;
    for (co, d) in bg_out.iter_mut().enumerate().take(layer.c_out) {
        let b = layer.bias.get(co).copied().unwrap_or(0.0);
        let mut acc = if accumulate { *d + b } else { b };
        let wrow = layer.w.get(co * per_out..co * per_out + per_out).unwrap_or(&[]);
        for (ci, wt) in wrow.chunks_exact(taps.max(1)).enumerate() {
            let v = bg_in.get(ci).copied().unwrap_or(0.0);
            for wv in wt {
                acc = if fused { fused_madd(acc, wv.to_f32(), v) } else { acc + wv.to_f32() * v };
            }
        }
        *d = if relu { acc.max(0.0) } else { acc };
    }
}

/// `dst[..len]` = `src[..len]` with its mask (`cells`) and the background of `channels`.
pub fn copy(src: View<'_>, len: usize, cells: usize, channels: usize, dst: &mut Map<'_>, ex: Exec<'_>) {
    match (dst.x.get_mut(..len), src.x.get(..len)) {
        (Some(d), Some(v)) => d.copy_from_slice(v),
        _ => debug_assert!(false, "sparse::copy: a map shorter than the plan's"),
    }
    if ex.sparse {
        match (dst.mask.get_mut(..cells), src.mask.get(..cells)) {
            (Some(d), Some(v)) if src.bg.len() >= channels && dst.bg.len() >= channels => {
                d.copy_from_slice(v);
                dst.bg.iter_mut().zip(src.bg.iter()).take(channels).for_each(|(d, v)| *d = *v);
            }
            _ => {
                debug_assert!(false, "sparse::copy: a mask or background shorter than the plan's");
                // Release builds: every cell computed, so the result stays exact.
                dst.mask.fill(1);
            }
        }
    }
}

/// Appends `g` (`[c, cells]`, e.g. the next scale's grid) as channels `at ..` of `dst`: its
/// marks join `dst`'s, its background is appended.
pub fn concat<I: Elem>(g: View<'_, I>, c: usize, cells: usize, at: usize, dst: &mut Map<'_>, ex: Exec<'_>) {
    match dst.x.get_mut(at * cells..(at + c) * cells) {
        Some(tail) => {
            for (d, v) in tail.iter_mut().zip(g.x.iter()) {
                *d = v.to_f32();
            }
        }
        None => debug_assert!(false, "sparse::concat: the map shorter than its channels"),
    }
    if ex.sparse {
        if g.mask.len() < cells || g.bg.len() < c || dst.bg.len() < at + c {
            debug_assert!(false, "sparse::concat: a mask or background shorter than the plan's");
            // Release builds: every cell computed, so the result stays exact.
            dst.mask.fill(1);
            return;
        }
        for (d, &m) in dst.mask.iter_mut().take(cells).zip(g.mask.iter()) {
            *d |= m;
        }
        for (d, v) in dst.bg.iter_mut().skip(at).zip(g.bg.iter()).take(c) {
            *d = *v;
        }
    }
}

/// Marks every cell where one of the `c` channels of `x` (`[c, cells]`) is not zero: the mask
/// of a map whose background is zero (a rendered grid).
pub fn mark_nonzero<I: Elem>(x: &[I], c: usize, cells: usize, mask: &mut [u8]) {
    let Some(mask) = mask.get_mut(..cells) else { return };
    mask.fill(0);
    for ch in 0..c {
        let Some(plane) = x.get(ch * cells..ch * cells + cells) else { break };
        for (m, v) in mask.iter_mut().zip(plane.iter()) {
            *m |= (v.to_f32() != 0.0) as u8;
        }
    }
}

#[cfg(test)]
mod tests {
    extern crate std;
    use super::*;
    use crate::nn::conv::ConvKernel;
    use crate::nn::dispatch::Auto;
    use std::vec;
    use std::vec::Vec;

    #[test]
    fn dilation_follows_the_window_and_the_border() {
        // One marked cell in the middle of a 7×7 map.
        let mut src = vec![0u8; 49];
        src[3 * 7 + 3] = 1;
        let mut dst = vec![0u8; 49];
        let s = ConvShape { h: 7, w: 7, k: 3, stride: 1 };
        assert_eq!(dilate(&src, s, false, &mut dst, false), 9);
        for y in 0..7 {
            for x in 0..7 {
                assert_eq!(dst[y * 7 + x] != 0, (2..=4).contains(&y) && (2..=4).contains(&x));
            }
        }
        // With a nonzero background the padding counts: the whole border ring joins.
        assert_eq!(dilate(&src, s, true, &mut dst, false), 9 + 24);
        // Stride 2 over 7 → 4: windows rows/cols 2oy−1 ..= 2oy+1; cell 3 is in windows 1 and 2.
        let mut d2 = vec![0u8; 16];
        assert_eq!(dilate(&src, ConvShape { h: 7, w: 7, k: 3, stride: 2 }, false, &mut d2, false), 4);
        assert_eq!(d2[4 + 1] + d2[4 + 2] + d2[8 + 1] + d2[8 + 2], 4);
        // 1×1 keeps the marks; accumulating keeps the old ones.
        let mut d1 = vec![0u8; 49];
        d1[0] = 1;
        assert_eq!(dilate(&src, ConvShape { h: 7, w: 7, k: 1, stride: 1 }, true, &mut d1, true), 2);
        assert_eq!(dilate(&src, ConvShape { h: 7, w: 7, k: 1, stride: 1 }, true, &mut d1, false), 1);
    }

    #[test]
    fn background_is_a_cell_of_background_inputs() {
        // A map that is its background everywhere: the dense conv's interior equals `background`.
        let (c_in, c_out, h, w) = (3, 5, 6, 6);
        let bg_in = [0.5f32, -1.25, 2.0];
        let x: Vec<f32> = (0..c_in * h * w).map(|i| bg_in[i / (h * w)]).collect();
        let wt: Vec<f32> = (0..c_out * c_in * 9).map(|i| ((i * 7) % 11) as f32 * 0.1 - 0.5).collect();
        let b: Vec<f32> = (0..c_out).map(|i| i as f32 * 0.3 - 0.6).collect();
        let layer = Packed { w: &wt, bias: &b, kernel_points: &[], c_in, c_out };
        let s = ConvShape { h, w, k: 3, stride: 1 };
        for (accumulate, relu) in [(false, false), (true, true)] {
            let old = 0.75f32;
            let mut out = vec![old; c_out * h * w];
            crate::nn::conv::Reference::conv(Call::dense(&x[..], s, accumulate, relu), &layer, &mut out);
            let mut bg = vec![old; c_out];
            background(&layer, 9, &bg_in, &mut bg, accumulate, relu, false);
            for co in 0..c_out {
                assert_eq!(out[co * h * w + 2 * w + 2], bg[co], "channel {co}");
            }
            // The fast kernel, fused or not as this build's is (`fuses`), and its background.
            let mut out = vec![old; c_out * h * w];
            crate::nn::conv_fast::Fast::conv(Call::dense(&x[..], s, accumulate, relu), &layer, &mut out);
            let mut bg = vec![old; c_out];
            background(&layer, 9, &bg_in, &mut bg, accumulate, relu, fuses(3, 1));
            for co in 0..c_out {
                assert_eq!(out[co * h * w + 2 * w + 2].to_bits(), bg[co].to_bits(), "fast, channel {co}");
            }
        }
    }

    #[test]
    fn skipped_tiles_get_the_background_and_the_rest_is_dense() {
        let (c_in, c_out, h, w) = (4, 19, 9, 21);
        let mut seed = 3u32;
        let mut rnd = || {
            seed = seed.wrapping_mul(1664525).wrapping_add(1013904223);
            (seed >> 8) as f32 / (1u32 << 24) as f32 - 0.5
        };
        let bg_in: Vec<f32> = (0..c_in).map(|_| rnd()).collect();
        let mut x: Vec<f32> = (0..c_in * h * w).map(|i| bg_in[i / (h * w)]).collect();
        let mut mask = vec![0u8; h * w];
        for &cell in &[4 * w + 10, 7 * w + 1] {
            mask[cell] = 1;
            for ch in 0..c_in {
                x[ch * h * w + cell] = rnd();
            }
        }
        let wt: Vec<f32> = (0..c_out * c_in * 9).map(|_| rnd()).collect();
        let b: Vec<f32> = (0..c_out).map(|_| rnd()).collect();
        let layer = Packed { w: &wt, bias: &b, kernel_points: &[], c_in, c_out };
        for stride in [1, 2] {
            let s = ConvShape { h, w, k: 3, stride };
            let n = c_out * out_size(h, 3, stride) * out_size(w, 3, stride);
            let mut dense = vec![0f32; n];
            Auto::conv(Call::dense(&x[..], s, false, true), &layer, &mut dense);
            let (mut out, mut m, mut bg) = (vec![f32::NAN; n], vec![0u8; h * w], vec![0f32; c_out]);
            let mut dst = Map { x: &mut out, mask: &mut m, bg: &mut bg };
            let src = View { x: &x, mask: &mask, bg: &bg_in };
            conv(src, s, &layer, &mut dst, false, true, Exec { fork: None, sparse: true });
            for (i, (a, d)) in out.iter().zip(dense.iter()).enumerate() {
                assert!((a - d).abs() <= 1e-6 * d.abs().max(1.0), "stride {stride} at {i}: {a} vs {d}");
            }
        }
    }

    #[test]
    fn unmarked_cells_are_not_read() {
        // A NaN the mask does not mark: dense spreads it, sparse never reads it (zero
        // background, so no padding band either), and every output cell is the background.
        let (c_in, c_out, h, w) = (2, 8, 16, 24);
        let mut x = vec![0f32; c_in * h * w];
        x[8 * w + 12] = f32::NAN;
        let mask = vec![0u8; h * w];
        let wt = vec![0.25f32; c_out * c_in * 9];
        let b: Vec<f32> = (0..c_out).map(|i| i as f32 - 3.0).collect();
        let layer = Packed { w: &wt, bias: &b, kernel_points: &[], c_in, c_out };
        let s = ConvShape { h, w, k: 3, stride: 1 };
        let mut dense = vec![0f32; c_out * h * w];
        Auto::conv(Call::dense(&x[..], s, false, false), &layer, &mut dense);
        assert!(dense.iter().any(|v| v.is_nan()));
        let (mut out, mut m, mut bg) = (vec![f32::NAN; c_out * h * w], vec![1u8; h * w], vec![0f32; c_out]);
        let mut dst = Map { x: &mut out, mask: &mut m, bg: &mut bg };
        conv(
            View { x: &x, mask: &mask, bg: &ZERO_BG },
            s,
            &layer,
            &mut dst,
            false,
            false,
            Exec { fork: None, sparse: true },
        );
        assert!(m.iter().all(|&v| v == 0));
        for (i, v) in out.iter().enumerate() {
            assert_eq!(*v, b[i / (h * w)], "cell {i}");
        }
    }

    #[test]
    fn short_masks_or_backgrounds_run_dense_and_mark_everything() {
        // A background shorter than the channels: no skipping (it would fill unknown values),
        // the dense result, and every output cell marked, so later convs skip nothing here.
        let (c_in, c_out, h, w) = (3, 16, 8, 12);
        let x: Vec<f32> = (0..c_in * h * w).map(|i| (i % 7) as f32 * 0.1).collect();
        let wt: Vec<f32> = (0..c_out * c_in * 9).map(|i| (i % 5) as f32 * 0.05 - 0.1).collect();
        let b = vec![0.5f32; c_out];
        let layer = Packed { w: &wt, bias: &b, kernel_points: &[], c_in, c_out };
        let s = ConvShape { h, w, k: 3, stride: 1 };
        let mut dense = vec![0f32; c_out * h * w];
        Auto::conv(Call::dense(&x[..], s, false, true), &layer, &mut dense);
        let mask = vec![0u8; h * w];
        for (src_bg, dst_bg, dst_cells) in
            [(&ZERO_BG[..1], c_out, h * w), (&ZERO_BG[..], c_out - 1, h * w), (&ZERO_BG[..], c_out, h * w - 1)]
        {
            let (mut out, mut m, mut bg) = (vec![f32::NAN; c_out * h * w], vec![0u8; dst_cells], vec![0f32; dst_bg]);
            let mut dst = Map { x: &mut out, mask: &mut m, bg: &mut bg };
            let src = View { x: &x, mask: &mask, bg: src_bg };
            conv(src, s, &layer, &mut dst, false, true, Exec { fork: None, sparse: true });
            assert_eq!(out, dense);
            assert!(m.iter().all(|&v| v == 1));
        }
        // A mask shorter than its map reads as active past its end.
        let mut d = vec![0u8; h * w];
        assert_eq!(dilate(&mask[..h * w - 1], s, false, &mut d, false), 4);
    }
}
