//! The fast kernel's 1×1 convs (stride 1 or 2) over f32 maps, as a matrix product whose vector
//! lanes are output cells. A tile is [`NR`] = 16 consecutive output cells of one row (two 8-wide
//! vectors; 8 cells at a row's end) × 4 output channels (8 for an 8-cell tile): eight
//! accumulators held in registers over the input channels. One step is one input channel: the
//! tile's inputs (two vector loads, read in place at stride 1; a packed copy at stride 2 and at
//! the end of a row), each channel's weight broadcast once, eight multiply-adds of 8 lanes.
//!
//! Why not the 3×3 tiling of `conv_fast.rs` (16 channels × 4 cells, the inputs broadcast): a 1×1
//! has one tap per input channel, so that tile reads 4 cells of every input plane per step and
//! transposes its results into the `[c, cells]` output; on large maps (the paper backbone's
//! bottlenecks) it ran below the reference kernel in `benches/conv.rs`. Here every input line is used whole, results
//! are stored as vectors, and a tile's inputs serve the four 4-channel groups of a 16-channel
//! block from L1. Rows go in bands of about [`BAND_CELLS`] cells, each band through every block,
//! so that a band's inputs stay in cache while the weights of a block are staged (as f32
//! `[ci][co]`, [`CH`] input channels at a time) once a band.
//!
//! Per output element the sum runs bias (after the old value when accumulating), then input
//! channels in order, as the reference kernel: the same bits, or on a build that fuses
//! ([`fuses`]) the same to rounding. Between chunks of input channels the partial sums wait in
//! the output (exact f32 values), so chunking changes no bit.

use core::ops::Range;

use crate::model::weights::Packed;
use crate::nn::conv::{out_size, Call};
use crate::nn::fast_step::{fuses, madd, Dst};
use crate::num::Elem;

/// Output cells per tile (two 8-wide vectors).
pub const NR: usize = 16;
/// Output channels per block (four groups of 4 for a 16-cell tile).
pub const CO: usize = 16;
/// Input channels whose weights are staged at a time (`CH · CO · 4` = 4 KiB on the stack, and
/// as much for the packed inputs).
pub const CH: usize = 64;
/// Output cells a band of rows holds at least (a band's staging of the weights is amortised
/// over its tiles).
pub const BAND_CELLS: usize = 256;

/// Eight lanes: one SIMD register.
type V = [f32; 8];

/// A 1×1 conv at stride `S` (1 or 2) for output rows `rows` (clipped to the map), written
/// through `dst`; tiles `c.skip` marks inactive get its background.
pub fn rows<T: Elem, D: Dst, const S: usize>(c: Call<'_>, layer: &Packed<'_, T>, dst: &mut D, rows: Range<usize>) {
    let Call { x, s, accumulate, relu, skip } = c;
    let (h, w) = (s.h, s.w);
    let (c_in, c_out) = (layer.c_in, layer.c_out);
    let (oh, ow) = (out_size(h, 1, S), out_size(w, 1, S));
    let band = BAND_CELLS.div_ceil(ow.max(1));
    let plane = (h * w).max(1);
    let end = rows.end.min(oh);
    let mut staged = [[0.0f32; CO]; CH];
    let mut panel = [[0.0f32; NR]; CH];
    for y0 in (rows.start..end).step_by(band) {
        for co0 in (0..c_out).step_by(CO) {
            // The last block may be partial: its missing channels get zero weights, not stored.
            let nco = CO.min(c_out - co0);
            for ci0 in (0..c_in).step_by(CH) {
                let nci = CH.min(c_in - ci0);
                for (ci, d) in staged.iter_mut().enumerate().take(nci) {
                    for (c, v) in d.iter_mut().enumerate() {
                        let at = (co0 + c) * c_in + ci0 + ci;
                        *v = if c < nco { layer.w.get(at).map_or(0.0, |v| v.to_f32()) } else { 0.0 };
                    }
                }
                let chunk = Chunk { staged: &staged, first: ci0 == 0, last: ci0 + nci >= c_in };
                for oy in y0..(y0 + band).min(end) {
                    let mut ox0 = 0;
                    while ox0 < ow {
                        // 16-cell tiles, then one of 8 and a padded one for the rest of the row.
                        let n = (ow - ox0).min(NR);
                        let n = if n == NR || n < 8 { n } else { 8 };
                        let (at, base) = (oy * ow + ox0, ci0 * plane + (oy * w + ox0) * S);
                        let t = Tile { at, n, co0, nco };
                        ox0 += n;
                        if let Some(k) = skip {
                            if k.inactive(at, n) {
                                if chunk.first {
                                    for c in co0..co0 + nco {
                                        if let Some(o) = dst.cells(c, at, n) {
                                            o.fill(k.bg.get(c).copied().unwrap_or(0.0));
                                        }
                                    }
                                }
                                continue;
                            }
                        }
                        // The tile's inputs of input channel ci0 + i: in place at stride 1 (whole
                        // vectors), else packed into `panel` first (stride 2, a row's end).
                        if S == 1 && (n == NR || n == 8) {
                            let planes = x.get(base..).unwrap_or(&[]).chunks(plane).take(nci);
                            tile(&chunk, &t, planes, accumulate, relu, layer, dst);
                        } else {
                            for (p, row) in panel.iter_mut().zip(x.get(base..).unwrap_or(&[]).chunks(plane)).take(nci) {
                                for (j, v) in p.iter_mut().enumerate() {
                                    *v = if j < n { row.get(j * S).copied().unwrap_or(0.0) } else { 0.0 };
                                }
                            }
                            let planes = panel.iter().map(|p| &p[..]).take(nci);
                            tile(&chunk, &t, planes, accumulate, relu, layer, dst);
                        }
                    }
                }
            }
        }
    }
}

/// One tile over one chunk: groups of 4 channels × 16 cells, or 8 channels × 8 cells.
#[inline(always)]
fn tile<'x, T: Elem, D: Dst>(
    chunk: &Chunk<'_>,
    tile: &Tile,
    planes: impl Iterator<Item = &'x [f32]> + Clone,
    accumulate: bool,
    relu: bool,
    layer: &Packed<'_, T>,
    dst: &mut D,
) {
    let mut acc = [[[0.0f32; 8]; 2]; 4];
    let mut r0 = 0;
    while r0 < tile.nco {
        if tile.n == NR {
            start(chunk, tile, r0, &mut acc, accumulate, layer, dst);
            let [[mut a0, mut b0], [mut a1, mut b1], [mut a2, mut b2], [mut a3, mut b3]] = acc;
            for (xs, wv) in planes.clone().zip(chunk.staged.iter()) {
                let (Some(xa), Some(xb), Some(&[w0, w1, w2, w3])) = (
                    xs.first_chunk::<8>(),
                    xs.get(8..).and_then(|v| v.first_chunk::<8>()),
                    wv.get(r0..).and_then(|v| v.first_chunk::<4>()),
                ) else {
                    continue;
                };
                madd(&mut a0, xa, w0, FUSE);
                madd(&mut b0, xb, w0, FUSE);
                madd(&mut a1, xa, w1, FUSE);
                madd(&mut b1, xb, w1, FUSE);
                madd(&mut a2, xa, w2, FUSE);
                madd(&mut b2, xb, w2, FUSE);
                madd(&mut a3, xa, w3, FUSE);
                madd(&mut b3, xb, w3, FUSE);
            }
            acc = [[a0, b0], [a1, b1], [a2, b2], [a3, b3]];
            store(chunk, tile, r0, &acc, relu, dst);
            r0 += 4;
        } else {
            start(chunk, tile, r0, &mut acc, accumulate, layer, dst);
            let [[mut a0, mut a1], [mut a2, mut a3], [mut a4, mut a5], [mut a6, mut a7]] = acc;
            for (xs, wv) in planes.clone().zip(chunk.staged.iter()) {
                let (Some(xa), Some(&[w0, w1, w2, w3, w4, w5, w6, w7])) =
                    (xs.first_chunk::<8>(), wv.get(r0..).and_then(|v| v.first_chunk::<8>()))
                else {
                    continue;
                };
                madd(&mut a0, xa, w0, FUSE);
                madd(&mut a1, xa, w1, FUSE);
                madd(&mut a2, xa, w2, FUSE);
                madd(&mut a3, xa, w3, FUSE);
                madd(&mut a4, xa, w4, FUSE);
                madd(&mut a5, xa, w5, FUSE);
                madd(&mut a6, xa, w6, FUSE);
                madd(&mut a7, xa, w7, FUSE);
            }
            acc = [[a0, a1], [a2, a3], [a4, a5], [a6, a7]];
            store(chunk, tile, r0, &acc, relu, dst);
            r0 += 8;
        }
    }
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
        if let Some(o) = dst.cells(tile.co0 + r0 + r, tile.at, tile.n) {
            for (d, &v) in o.iter_mut().zip(own) {
                *d = if relu && chunk.last { v.max(0.0) } else { v };
            }
        }
    }
}

/// One chunk of input channels: their staged weights (`[ci][co]` of the block), and whether it
/// is the first (the sum starts from the bias) and the last (ReLU applies).
struct Chunk<'a> {
    staged: &'a [[f32; CO]; CH],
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
