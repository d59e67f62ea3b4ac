//! The fast kernel's 1×1 convs (stride 1 or 2) over f32 maps, as a matrix product whose vector
//! lanes are output cells. A tile is [`NR`] = 16 consecutive output cells (two 8-wide vectors; 8
//! at a line's end) × 4 output channels (8 for an 8-cell tile): eight accumulators held in
//! registers over the input channels. One step is one input channel: two vector loads of the
//! tile's inputs, each channel's weight broadcast once, eight multiply-adds of 8 lanes.
//!
//! Why not the 3×3 tiling of `conv_fast.rs` (16 channels × 4 cells, the inputs broadcast): a 1×1
//! has one tap per input channel, so that tile reads 4 cells of every input plane per step and
//! transposes its results into the `[c, cells]` output; on large maps (the paper backbone's
//! bottlenecks) it ran below the reference kernel in `benches/conv.rs`. Here:
//! - at stride 1 the cells of a band of rows are one line (cell i of every input plane makes
//!   cell i of the output), so narrow maps (24 or 12 cells wide) fill whole 16-cell tiles;
//! - a tile's inputs ([`CH`] input channels at a time) are packed once into a 4 KiB panel on
//!   the stack and serve every output channel from L1, 4 (or 8) at a time;
//! - f32 weights are read in place (a channel's are one row of the `[co][ci]` layer); f16 ones
//!   are widened for a block of [`CO`] channels at a time into 4 KiB of stack, and a tile then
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
use crate::nn::fast_step::{fuses, madd, Dst};
use crate::num::Elem;

/// Output cells per tile (two 8-wide vectors).
pub const NR: usize = 16;
/// Output channels per block (four groups of 4 for a 16-cell tile).
pub const CO: usize = 16;
/// Input channels a packed tile holds (`CH · NR · 4` = 4 KiB on the stack), and whose f16
/// weights are widened at a time (as much again).
pub const CH: usize = 64;
/// Output cells a band of rows holds at least (its inputs and partial sums stay in cache while
/// the chunks of input channels pass).
pub const BAND_CELLS: usize = 256;

/// The weights of a channel the block lacks.
const ZEROS: [f32; CH] = [0.0; CH];

/// Eight lanes: one SIMD register.
type V = [f32; 8];

/// A tile's inputs, one input channel a row: [`NR`] cells as two vectors.
type Panel = [[V; 2]; CH];

/// A 1×1 conv at stride `S` (1 or 2) for output rows `rows` (clipped to the map), written
/// through `dst`; cells `c.skip` marks inactive get its background (whole inactive tiles are not
/// computed).
pub fn rows<T: Elem, D: Dst, const S: usize>(c: Call<'_>, layer: &Packed<'_, T>, dst: &mut D, rows: Range<usize>) {
    let Call { x, s, accumulate, relu, skip } = c;
    let (h, w) = (s.h, s.w);
    let (c_in, c_out) = (layer.c_in, layer.c_out);
    let (oh, ow) = (out_size(h, 1, S), out_size(w, 1, S));
    let band = BAND_CELLS.div_ceil(ow.max(1));
    let plane = (h * w).max(1);
    let end = rows.end.min(oh);
    let mut staged = [[0.0f32; CH]; CO];
    let mut panel = [[[0.0f32; 8]; 2]; CH];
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
                        // 16-cell tiles, then one of 8 and a padded one for the rest of the line.
                        let n = (len - i).min(NR);
                        let n = if n == NR || n < 8 { n } else { 8 };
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
                        pack::<S>(&mut panel, x.get(base..).unwrap_or(&[]), plane, nci, n);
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

/// The tile's inputs of its `nci` input channels (planes of `plane` cells from `x` on) into
/// `panel`: `n` cells at stride `S`, zeros after them. A whole tile is a plain copy at stride 1
/// and every other value of 31 at stride 2.
#[inline(always)]
fn pack<const S: usize>(panel: &mut Panel, x: &[f32], plane: usize, nci: usize, n: usize) {
    for (p, row) in panel.iter_mut().zip(x.chunks(plane)).take(nci) {
        let lanes = p.as_flattened_mut();
        if n == NR {
            if S == 1 {
                if let Some(src) = row.first_chunk::<NR>() {
                    lanes.copy_from_slice(src);
                    continue;
                }
            } else if let Some(src) = row.first_chunk::<{ 2 * NR - 1 }>() {
                for (v, &s) in lanes.iter_mut().zip(src.iter().step_by(2)) {
                    *v = s;
                }
                continue;
            }
        }
        for (j, v) in lanes.iter_mut().enumerate() {
            *v = if j < n { row.get(j * S).copied().unwrap_or(0.0) } else { 0.0 };
        }
    }
}

/// One tile over one chunk: groups of 4 channels × 16 cells, or 8 channels × 8 cells.
#[inline(always)]
fn tile<T: Elem, D: Dst>(
    chunk: &Chunk<'_>,
    tile: &Tile,
    panel: &Panel,
    accumulate: bool,
    relu: bool,
    layer: &Packed<'_, T>,
    dst: &mut D,
) {
    let mut acc = [[[0.0f32; 8]; 2]; 4];
    let (mr, _) = group_shape(tile.n);
    for g in 0..tile.nco.div_ceil(mr) {
        let r0 = g * mr;
        start(chunk, tile, r0, &mut acc, accumulate, layer, dst);
        let w = chunk.weights.get(r0..).unwrap_or(&[]);
        match (tile.n == NR, w.first_chunk::<4>(), w.first_chunk::<8>()) {
            (true, Some(w), _) => sums16(panel, w, &mut acc),
            (false, _, Some(w)) => sums8(panel, w, &mut acc),
            // A group starts at a multiple of its size inside the 16 channels of a block.
            _ => debug_assert!(false, "1×1 group at {r0} of a {}-cell tile", tile.n),
        }
        store(chunk, tile, r0, &acc, relu, dst);
    }
}

/// A group of 4 channels over 16 cells (their weight rows `w`, one value an input channel): per
/// input channel two vectors of inputs, each channel's weight broadcast, eight multiply-adds.
#[inline(always)]
fn sums16(panel: &Panel, w: &[&[f32]; 4], acc: &mut [[V; 2]; 4]) {
    let [[mut a0, mut b0], [mut a1, mut b1], [mut a2, mut b2], [mut a3, mut b3]] = *acc;
    let [r0, r1, r2, r3] = *w;
    let steps = panel.iter().zip(r0).zip(r1).zip(r2).zip(r3);
    for (((([xa, xb], &w0), &w1), &w2), &w3) in steps {
        madd(&mut a0, xa, w0, FUSE);
        madd(&mut b0, xb, w0, FUSE);
        madd(&mut a1, xa, w1, FUSE);
        madd(&mut b1, xb, w1, FUSE);
        madd(&mut a2, xa, w2, FUSE);
        madd(&mut b2, xb, w2, FUSE);
        madd(&mut a3, xa, w3, FUSE);
        madd(&mut b3, xb, w3, FUSE);
    }
    *acc = [[a0, b0], [a1, b1], [a2, b2], [a3, b3]];
}

/// A group of 8 channels over 8 cells: one vector of inputs, eight weights.
#[inline(always)]
fn sums8(panel: &Panel, w: &[&[f32]; 8], acc: &mut [[V; 2]; 4]) {
    let [[mut a0, mut a1], [mut a2, mut a3], [mut a4, mut a5], [mut a6, mut a7]] = *acc;
    let [r0, r1, r2, r3, r4, r5, r6, r7] = *w;
    let steps = panel.iter().zip(r0).zip(r1).zip(r2).zip(r3).zip(r4).zip(r5).zip(r6).zip(r7);
    for (((((((([xa, _], &w0), &w1), &w2), &w3), &w4), &w5), &w6), &w7) in steps {
        madd(&mut a0, xa, w0, FUSE);
        madd(&mut a1, xa, w1, FUSE);
        madd(&mut a2, xa, w2, FUSE);
        madd(&mut a3, xa, w3, FUSE);
        madd(&mut a4, xa, w4, FUSE);
        madd(&mut a5, xa, w5, FUSE);
        madd(&mut a6, xa, w6, FUSE);
        madd(&mut a7, xa, w7, FUSE);
    }
    *acc = [[a0, a1], [a2, a3], [a4, a5], [a6, a7]];
}

/// Whether this build fuses the 1×1 steps ([`fuses`]).
const FUSE: bool = fuses(1, 1);

/// Channels per group of a tile of `n` cells, and vectors per channel.
#[inline(always)]
fn group_shape(n: usize) -> (usize, usize) {
    if n == NR {
        (4, 2)
    } else {
        (8, 1)
    }
}

/// A group's start: the bias (after the old value when accumulating) on the first chunk, the
/// output's partial sums after it. `acc` holds the group's channels one after the other, each
/// as many lanes as the tile's vectors ([`group_shape`]); lanes of missing channels are zeroed.
#[inline(always)]
fn start<T: Elem, D: Dst>(
    chunk: &Chunk<'_>,
    tile: &Tile,
    r0: usize,
    acc: &mut [[V; 2]; 4],
    accumulate: bool,
    layer: &Packed<'_, T>,
    dst: &mut D,
) {
    let (mr, nv) = group_shape(tile.n);
    let lanes = acc.as_flattened_mut().as_flattened_mut();
    for r in 0..mr {
        let c = tile.co0 + r0 + r;
        let own = lanes.get_mut(r * nv * 8..(r + 1) * nv * 8).unwrap_or_default();
        if r0 + r >= tile.nco {
            own.fill(0.0);
            continue;
        }
        let b = layer.bias.get(c).copied().unwrap_or(0.0);
        let old = if chunk.first && !accumulate { None } else { dst.cells(c, tile.at, tile.n) };
        for (j, v) in own.iter_mut().enumerate() {
            let o = old.as_deref().and_then(|o| o.get(j)).copied().unwrap_or(0.0);
            *v = if !chunk.first {
                o
            } else if accumulate {
                o + b
            } else {
                b
            };
        }
    }
}

/// A group's sums into the output (ReLU after the last chunk).
#[inline(always)]
fn store<D: Dst>(chunk: &Chunk<'_>, tile: &Tile, r0: usize, acc: &[[V; 2]; 4], relu: bool, dst: &mut D) {
    let (mr, nv) = group_shape(tile.n);
    let lanes = acc.as_flattened().as_flattened();
    for r in 0..mr.min(tile.nco.saturating_sub(r0)) {
        let own = lanes.get(r * nv * 8..(r + 1) * nv * 8).unwrap_or_default();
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
