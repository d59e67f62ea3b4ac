//! The fast kernel's 1×1 convs (stride 1 or 2) over f32 maps, as a matrix product whose vector
//! lanes are output cells. A tile is [`V`] = 3 vectors of `L` consecutive output cells (two or one
//! at a line's end) × a group of output channels ([`group_shape`]): 12 accumulators held in
//! registers over the input channels (8 in a line's end tiles), more than the 8 that cover the
//! FMA latency of two pipes. One step is one input channel: the tile's input vectors loaded, each
//! channel's weight broadcast once, a multiply-add per accumulator. `L` is the build's [`LANES`]
//! (16 where it targets AVX-512, else 8: 24- or 48-cell tiles); the tests run both widths in every
//! build, and they give the same bits.
//!
//! Why not the 3×3 tiling of `conv_fast.rs` (16 channels × 4 cells, the inputs broadcast): a 1×1
//! has one tap per input channel, so that tile reads 4 cells of every input plane per step and
//! transposes its results into the `[c, cells]` output; on large maps (the paper backbone's
//! bottlenecks) it ran below the reference kernel in `benches/conv.rs`. Here:
//! - at stride 1 the cells of a band of rows are one line (cell i of every input plane makes
//!   cell i of the output), so narrow maps (24 or 12 cells wide) fill whole tiles;
//! - a tile's inputs ([`CH`] = 128 input channels at a time: most 1×1s in one chunk) are packed
//!   once into a 12 KiB panel (24 KiB with AVX-512) on the stack and serve every output channel
//!   from L1, a group at a time;
//! - f32 weights are read in place (a channel's are one row of the `[co][ci]` layer); f16 ones
//!   are widened for a block of [`CO`] channels at a time into 8 KiB of stack, and a tile then
//!   serves that block;
//! - rows go in bands of about [`BAND_CELLS`] cells, so that a band's inputs and the partial
//!   sums of its output stay in cache across chunks of input channels.
//!
//! Per output element the sum runs bias (after the old value when accumulating), then input
//! channels in order, as the reference kernel: the same bits, or on a build that fuses
//! ([`fuses`]) the same to rounding. Between chunks of input channels the partial sums wait in
//! the output (exact f32 values), so chunking changes no bit.

use core::ops::Range;

use crate::model::weights::Packed;
use crate::nn::conv::{out_size, Call, Skip};
use crate::nn::fast_step::{fuses, madd_lanes as madd, Dst, LANES};
use crate::num::Elem;

/// Output channels per block (whole groups of every tile shape: [`group_shape`]).
pub const CO: usize = 16;
/// Input channels a packed tile holds (`CH · V · L · 4` bytes on the stack: 12 KiB, 24 with
/// AVX-512), and whose f16 weights are widened at a time (8 KiB). 128 rather than 64: a
/// chunk's start and store of the partial sums cost as much as a short chunk's sums (1.0–1.6×
/// faster at 8 lanes with the vectorised start, `docs/benchmarks.md`); 16 and 32 were slower.
pub const CH: usize = 128;
/// Output cells a band of rows holds at least (its inputs and partial sums stay in cache while
/// the chunks of input channels pass).
pub const BAND_CELLS: usize = 256;

/// The weights of a channel the block lacks.
const ZEROS: [f32; CH] = [0.0; CH];

/// Vectors of cells a whole tile has: 4 channels × 3 vectors = 12 accumulators of AVX2's 16
/// registers (the other 4: the step's inputs and a broadcast weight), or of AVX-512's 32. With
/// two vectors (8 accumulators) the 1×1 rows of `benches/conv.rs` ran at 33–67 % of the peak on
/// Zen 3 (`docs/benchmarks.md`).
pub const V: usize = 3;

/// A tile's inputs, one input channel a row: up to `V · L` cells as `V` vectors.
type Panel<const L: usize> = [[[f32; L]; V]; CH];

/// A 1×1 conv at stride `S` (1 or 2) for output rows `rows` (clipped to the map), written
/// through `dst`, with this build's vector width ([`LANES`]); cells `c.skip` marks inactive get
/// its background (whole inactive tiles are not computed).
pub fn rows<T: Elem, D: Dst, const S: usize>(c: Call<'_>, layer: &Packed<'_, T>, dst: &mut D, rows: Range<usize>) {
    rows_at::<T, D, S, LANES>(c, layer, dst, rows);
}

/// [`rows`] with vectors of `L` lanes (8 or 16: the same bits at either width). Never inlined:
/// its panel and staged weights (up to 32 KiB) get a frame of their own, not one beside the 3×3
/// kernel's in the caller (`tests/core_threads.rs` runs every preset on a 64 KiB stack).
#[inline(never)]
pub fn rows_at<T: Elem, D: Dst, const S: usize, const L: usize>(
    c: Call<'_>,
    layer: &Packed<'_, T>,
    dst: &mut D,
    rows: Range<usize>,
) {
    let Call { x, s, accumulate, relu, skip } = c;
    let (h, w) = (s.h, s.w);
    let (c_in, c_out) = (layer.c_in, layer.c_out);
    let (oh, ow) = (out_size(h, 1, S), out_size(w, 1, S));
    let band = BAND_CELLS.div_ceil(ow.max(1));
    let plane = (h * w).max(1);
    let end = rows.end.min(oh);
    let mut staged = [[0.0f32; CH]; CO];
    let mut panel = [[[0.0f32; L]; V]; CH];
    // The weights are read in place when they are f32 (a channel's weights are one row of the
    // `[co][ci]` layer), else a block's are widened into `staged` first. A packed tile serves
    // every output channel in the first case, one block in the second.
    let own = T::as_f32(layer.w);
    let span = if own.is_some() { c_out.max(1) } else { CO };
    for y0 in (rows.start..end).step_by(band) {
        let y1 = (y0 + band).min(end);
        for cb in (0..c_out).step_by(span) {
            let cb_end = (cb + span).min(c_out);
            for ci0 in (0..c_in).step_by(CH) {
                let nci = CH.min(c_in - ci0);
                if own.is_none() {
                    for (c, d) in staged.iter_mut().enumerate().take(cb_end - cb) {
                        let src = layer.w.get((cb + c) * c_in + ci0..).unwrap_or(&[]);
                        for (v, &s) in d.iter_mut().zip(src).take(nci) {
                            *v = s.to_f32();
                        }
                    }
                }
                let (first, last) = (ci0 == 0, ci0 + nci >= c_in);
                // The band's cells as lines of consecutive output cells: at stride 1 the whole
                // band is one line (a 1×1 at stride 1 maps cell i of every input plane to cell i of
                // the output: rows do not matter), at stride 2 every output row is one.
                let lines = if S == 1 { 1 } else { y1 - y0 };
                for l in 0..lines {
                    let (at0, len, from) =
                        if S == 1 { (y0 * ow, (y1 - y0) * ow, y0 * w) } else { ((y0 + l) * ow, ow, (y0 + l) * w * S) };
                    let mut i = 0;
                    while i < len {
                        // Whole tiles, then for the rest of the line one of two vectors, one of
                        // a vector, and a padded one.
                        let n = tile_cells::<L>(len - i);
                        let (at, base) = (at0 + i, ci0 * plane + from + i * S);
                        i += n;
                        if let Some(k) = skip {
                            if k.inactive(at, n) {
                                if first {
                                    for c in cb..cb_end {
                                        if let Some(o) = dst.cells(c, at, n) {
                                            o.fill(k.bg.get(c).copied().unwrap_or(0.0));
                                        }
                                    }
                                }
                                continue;
                            }
                        }
                        pack::<S, L>(&mut panel, x.get(base..).unwrap_or(&[]), plane, nci, n);
                        for co0 in (cb..cb_end).step_by(CO) {
                            // The last block may be partial: its missing channels get zero
                            // weights and are not stored.
                            let nco = CO.min(cb_end - co0);
                            let weights = core::array::from_fn(|c| {
                                let row = match own {
                                    Some(w) => w.get((co0 + c) * c_in + ci0..),
                                    None => staged.get(c).map(|r| &r[..]),
                                };
                                row.filter(|_| c < nco)
                                    .and_then(|r| r.get(..nci))
                                    .unwrap_or(ZEROS.get(..nci).unwrap_or(&[]))
                            });
                            let chunk = Chunk { weights, skip, first, last };
                            tile(&chunk, &Tile { at, n, co0, nco }, &panel, accumulate, relu, layer, dst);
                        }
                    }
                }
            }
        }
    }
}

/// The cells of the next tile when `rest` cells of a line are left: a whole tile (`V · L`), else
/// two vectors, one, or the padded rest ([`group_shape`] has a group for each).
#[inline(always)]
fn tile_cells<const L: usize>(rest: usize) -> usize {
    if rest >= V * L {
        V * L
    } else if rest >= 2 * L {
        2 * L
    } else {
        rest.min(L)
    }
}

/// The tile's inputs of its `nci` input channels (planes of `plane` cells from `x` on) into
/// `panel`: `n` cells at stride `S`, zeros after them up to a whole vector (the vectors after
/// those are not read). Whole vectors are a plain copy at stride 1 and the first of each of `L`
/// pairs of values at stride 2.
#[inline(always)]
fn pack<const S: usize, const L: usize>(panel: &mut Panel<L>, x: &[f32], plane: usize, nci: usize, n: usize) {
    let whole = n / L;
    for (p, row) in panel.iter_mut().zip(x.chunks(plane)).take(nci) {
        if n.is_multiple_of(L) && copy_vectors::<S, L>(p, row, whole) {
            continue;
        }
        for (j, v) in p.as_flattened_mut().iter_mut().enumerate().take(L * n.div_ceil(L)) {
            *v = if j < n { row.get(j * S).copied().unwrap_or(0.0) } else { 0.0 };
        }
    }
}

/// The first `m` vectors of `p` from `row` at stride `S` (pairs of input cells at stride 2: an
/// output cell reads the first of each); false (and `p` partly written) where `row` is shorter.
#[inline(always)]
fn copy_vectors<const S: usize, const L: usize>(p: &mut [[f32; L]; V], row: &[f32], m: usize) -> bool {
    for (v, d) in p.iter_mut().enumerate().take(m) {
        let from = row.get(v * L * S..).unwrap_or(&[]);
        let got = if S == 1 {
            from.first_chunk::<L>().copied()
        } else {
            from.as_chunks::<2>().0.first_chunk::<L>().map(|a| a.map(|v| v[0]))
        };
        match got {
            Some(a) => *d = a,
            None => return false,
        }
    }
    true
}

/// One tile over one chunk, a group of channels at a time ([`group_shape`]).
#[inline(always)]
fn tile<T: Elem, D: Dst, const L: usize>(
    chunk: &Chunk<'_>,
    tile: &Tile,
    panel: &Panel<L>,
    accumulate: bool,
    relu: bool,
    layer: &Packed<'_, T>,
    dst: &mut D,
) {
    let mut acc = [[0.0f32; L]; 12];
    let (mr, nv) = group_shape::<L>(tile.n);
    for g in 0..tile.nco.div_ceil(mr) {
        let r0 = g * mr;
        let group = Group { r0, channels: mr, lanes: nv * L };
        start(chunk, tile, &group, acc.as_flattened_mut(), accumulate, layer, dst);
        let w = chunk.weights.get(r0..).unwrap_or(&[]);
        // A group starts at a multiple of its size inside the 16 channels of a block.
        let done = match (mr, nv) {
            (4, 3) => w.first_chunk::<4>().map(|w| sums4x3(panel, w, &mut acc)),
            (4, 2) => acc.first_chunk_mut::<8>().zip(w.first_chunk::<4>()).map(|(a, w)| sums4x2(panel, w, a)),
            (8, 1) => acc.first_chunk_mut::<8>().zip(w.first_chunk::<8>()).map(|(a, w)| sums8x1(panel, w, a)),
            _ => None,
        };
        debug_assert!(done.is_some(), "1×1 group at {r0} of a {}-cell tile", tile.n);
        store(chunk, tile, &group, acc.as_flattened(), relu, dst);
    }
}

/// A group of 4 channels over two vectors of cells (their weight rows `w`, one value an input
/// channel; accumulators channel after channel): per input channel two vectors of inputs, each
/// channel's weight broadcast, eight multiply-adds.
#[inline(always)]
fn sums4x2<const L: usize>(panel: &Panel<L>, w: &[&[f32]; 4], acc: &mut [[f32; L]; 8]) {
    let [mut a0, mut b0, mut a1, mut b1, mut a2, mut b2, mut a3, mut b3] = *acc;
    let [r0, r1, r2, r3] = *w;
    let steps = panel.iter().zip(r0).zip(r1).zip(r2).zip(r3);
    for (((([xa, xb, _], &w0), &w1), &w2), &w3) in steps {
        madd(&mut a0, xa, w0, FUSE);
        madd(&mut b0, xb, w0, FUSE);
        madd(&mut a1, xa, w1, FUSE);
        madd(&mut b1, xb, w1, FUSE);
        madd(&mut a2, xa, w2, FUSE);
        madd(&mut b2, xb, w2, FUSE);
        madd(&mut a3, xa, w3, FUSE);
        madd(&mut b3, xb, w3, FUSE);
    }
    *acc = [a0, b0, a1, b1, a2, b2, a3, b3];
}

/// A group of 8 channels over one vector of cells: one vector of inputs, eight weights.
#[inline(always)]
fn sums8x1<const L: usize>(panel: &Panel<L>, w: &[&[f32]; 8], acc: &mut [[f32; L]; 8]) {
    let [mut a0, mut a1, mut a2, mut a3, mut a4, mut a5, mut a6, mut a7] = *acc;
    let [r0, r1, r2, r3, r4, r5, r6, r7] = *w;
    let steps = panel.iter().zip(r0).zip(r1).zip(r2).zip(r3).zip(r4).zip(r5).zip(r6).zip(r7);
    for (((((((([xa, ..], &w0), &w1), &w2), &w3), &w4), &w5), &w6), &w7) in steps {
        madd(&mut a0, xa, w0, FUSE);
        madd(&mut a1, xa, w1, FUSE);
        madd(&mut a2, xa, w2, FUSE);
        madd(&mut a3, xa, w3, FUSE);
        madd(&mut a4, xa, w4, FUSE);
        madd(&mut a5, xa, w5, FUSE);
        madd(&mut a6, xa, w6, FUSE);
        madd(&mut a7, xa, w7, FUSE);
    }
    *acc = [a0, a1, a2, a3, a4, a5, a6, a7];
}

/// A group of 4 channels over three vectors of cells (the whole tile): per input channel three
/// vectors of inputs, each channel's weight broadcast, twelve multiply-adds.
#[inline(always)]
fn sums4x3<const L: usize>(panel: &Panel<L>, w: &[&[f32]; 4], acc: &mut [[f32; L]; 12]) {
    let [mut a0, mut b0, mut c0, mut a1, mut b1, mut c1, mut a2, mut b2, mut c2, mut a3, mut b3, mut c3] = *acc;
    let [r0, r1, r2, r3] = *w;
    let steps = panel.iter().zip(r0).zip(r1).zip(r2).zip(r3);
    for (((([xa, xb, xc], &w0), &w1), &w2), &w3) in steps {
        madd(&mut a0, xa, w0, FUSE);
        madd(&mut b0, xb, w0, FUSE);
        madd(&mut c0, xc, w0, FUSE);
        madd(&mut a1, xa, w1, FUSE);
        madd(&mut b1, xb, w1, FUSE);
        madd(&mut c1, xc, w1, FUSE);
        madd(&mut a2, xa, w2, FUSE);
        madd(&mut b2, xb, w2, FUSE);
        madd(&mut c2, xc, w2, FUSE);
        madd(&mut a3, xa, w3, FUSE);
        madd(&mut b3, xb, w3, FUSE);
        madd(&mut c3, xc, w3, FUSE);
    }
    *acc = [a0, b0, c0, a1, b1, c1, a2, b2, c2, a3, b3, c3];
}

/// Whether this build fuses the 1×1 steps ([`fuses`]).
const FUSE: bool = fuses(1, 1);

/// Channels per group of a tile of `n` cells ([`tile_cells`]), and vectors per channel: a whole
/// tile takes 4 channels × 3 vectors (12 accumulators), a two-vector one 4 × 2 and a one-vector
/// one 8 × 1 (8 each). Each divides the 16 channels of a block.
#[inline(always)]
fn group_shape<const L: usize>(n: usize) -> (usize, usize) {
    if n == V * L {
        (4, V)
    } else if n == 2 * L {
        (4, 2)
    } else {
        (8, 1)
    }
}

/// A group's start: the bias (after the old value when accumulating) on the first chunk, the
/// output's partial sums after it, into the accumulators' `lanes` ([`Group`]); lanes of
/// missing channels are zeroed.
#[inline(always)]
fn start<T: Elem, D: Dst>(
    chunk: &Chunk<'_>,
    tile: &Tile,
    group: &Group,
    lanes: &mut [f32],
    accumulate: bool,
    layer: &Packed<'_, T>,
    dst: &mut D,
) {
    let Group { r0, channels: mr, lanes: per } = *group;
    for r in 0..mr {
        let c = tile.co0 + r0 + r;
        let own = lanes.get_mut(r * per..(r + 1) * per).unwrap_or_default();
        if r0 + r >= tile.nco {
            own.fill(0.0);
            continue;
        }
        let b = layer.bias.get(c).copied().unwrap_or(0.0);
        // Whole-slice loops (they vectorise). Lanes past the cells the output has are never
        // stored: whatever they hold.
        own.fill(if chunk.first { b } else { 0.0 });
        if chunk.first && !accumulate {
            continue;
        }
        if let Some(old) = dst.cells(c, tile.at, tile.n) {
            if chunk.first {
                for (v, &o) in own.iter_mut().zip(old.iter()) {
                    *v = o + b;
                }
            } else {
                for (v, &o) in own.iter_mut().zip(old.iter()) {
                    *v = o;
                }
            }
        }
    }
}

/// A group's sums into the output (ReLU after the last chunk).
#[inline(always)]
fn store<D: Dst>(chunk: &Chunk<'_>, tile: &Tile, group: &Group, lanes: &[f32], relu: bool, dst: &mut D) {
    let Group { r0, channels: mr, lanes: per } = *group;
    for r in 0..mr.min(tile.nco.saturating_sub(r0)) {
        let own = lanes.get(r * per..(r + 1) * per).unwrap_or_default();
        let c = tile.co0 + r0 + r;
        // After the last chunk a cell the mask marks inactive gets the background, as a whole
        // inactive tile does: each cell's value is then the same whichever tile it falls in (a
        // line's tiles cross rows, and a call's first row moves them).
        let mask = chunk
            .skip
            .filter(|_| chunk.last)
            .and_then(|k| Some((k.mask.get(tile.at..tile.at + tile.n)?, k.bg.get(c).copied().unwrap_or(0.0))));
        if let Some(o) = dst.cells(c, tile.at, tile.n) {
            for (d, &v) in o.iter_mut().zip(own) {
                *d = if relu && chunk.last { v.max(0.0) } else { v };
            }
            if let Some((m, bg)) = mask {
                for (d, _) in o.iter_mut().zip(m).filter(|(_, &a)| a == 0) {
                    *d = bg;
                }
            }
        }
    }
}

/// One chunk of input channels: each block channel's weights of them, and whether it
/// is the first (the sum starts from the bias) and the last (ReLU applies, inactive cells get the
/// background).
struct Chunk<'a> {
    weights: [&'a [f32]; CO],
    skip: Option<Skip<'a>>,
    first: bool,
    last: bool,
}

/// A tile: output cells `at .. at + n` of one row, the block's channels `co0 .. co0 + nco`.
struct Tile {
    at: usize,
    n: usize,
    co0: usize,
    nco: usize,
}

/// A group of a tile's block: channels `r0 .. r0 + channels` of it, `lanes` accumulator lanes a
/// channel (its vectors side by side), the channels one after the other.
struct Group {
    r0: usize,
    channels: usize,
    lanes: usize,
}

/// The 1×1 kernel at `L` lanes as a [`ConvKernel`](crate::nn::conv::ConvKernel) for the shared
/// suite: the build's own width also runs in `conv_fast.rs`'s suites, this runs 8 and 16 in every
/// build (16 lanes as two 8-lane steps where the build has no AVX-512).
#[cfg(test)]
struct Pointwise<const L: usize>;

#[cfg(test)]
impl<const L: usize> crate::nn::conv::ConvKernel<f32> for Pointwise<L> {
    const NAME: &'static str = "pointwise";
    fn supports(s: crate::nn::conv::ConvShape) -> bool {
        s.k == 1 && matches!(s.stride, 1 | 2)
    }
    fn exact(s: crate::nn::conv::ConvShape) -> bool {
        !fuses(1, s.stride)
    }
    fn skips(_: crate::nn::conv::ConvShape) -> bool {
        true
    }
    fn conv<T: Elem>(c: Call<'_>, layer: &Packed<'_, T>, out: &mut [f32]) -> bool {
        let mut dst = crate::nn::fast_step::Flat { out, plane: c.s.out_cells() };
        match (c.s.k, c.s.stride) {
            (1, 1) => rows_at::<T, _, 1, L>(c, layer, &mut dst, 0..usize::MAX),
            (1, 2) => rows_at::<T, _, 2, L>(c, layer, &mut dst, 0..usize::MAX),
            _ => return false,
        }
        true
    }
}

#[cfg(test)]
crate::nn::conv::conv_kernel_tests!(pointwise_8_lanes, Pointwise<8>, f32, f32);
#[cfg(test)]
crate::nn::conv::conv_kernel_tests!(pointwise_16_lanes, Pointwise<16>, f32, f32);
#[cfg(test)]
crate::nn::conv::conv_kernel_tests!(pointwise_16_lanes_f16, Pointwise<16>, f32, half::f16);

#[cfg(test)]
mod tests {
    use super::*;
    use crate::nn::conv::suite::same_bits;

    /// The vector width changes no bit: 8 and 16 lanes give the same outputs on every 1×1 shape
    /// of the suite, in every mode, with and without a mask.
    #[test]
    fn both_widths_give_the_same_bits() {
        let ran = same_bits::<Pointwise<8>, Pointwise<16>>(17);
        assert!(ran >= 8, "only {ran} 1×1 shapes");
    }
}
