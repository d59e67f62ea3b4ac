//! Which kernel runs a conv, and on how many threads. [`Auto`] picks one kernel per call from
//! the input's element type and the shape alone: the fast kernel (`conv_fast.rs`) for 1×1 and
//! 3×3 convs at stride 1 or 2 over f32 maps, the register-tiled one (`conv_tiled.rs`) for the
//! other stride-1 convs up to 3×3 (the f16 grids), the reference (`conv.rs`) for the rest.
//! [`conv2d_par`] splits a call over the host's [`Fork`]; each element is still computed by the
//! kernel [`Auto`] picks, in the same order, so the result is the same bits.

use crate::model::weights::Packed;
use crate::nn::conv::{out_size, Call, ConvKernel, ConvShape, Reference, Skip};
use crate::nn::conv_fast::{Fast, CO};
use crate::nn::conv_tiled::Tiled;
use crate::nn::fast_step::{Band, Flat};
use crate::num::Elem;
use crate::par::Fork;

/// A kernel [`Auto`] can pick.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Pick {
    Fast,
    Tiled,
    Reference,
}

/// The kernel that runs a conv of shape `s` over inputs of `I`: [`Fast`] where the input is f32
/// and it supports the shape, else [`Tiled`] where it does, else [`Reference`].
#[inline]
pub fn pick<I: Elem>(s: ConvShape) -> Pick {
    if I::as_f32(&[]).is_some() && Fast::supports(s) {
        Pick::Fast
    } else if <Tiled as ConvKernel<I>>::supports(s) {
        Pick::Tiled
    } else {
        Pick::Reference
    }
}

/// The dispatching kernel: every shape, the kernel [`pick`] names (what the CNN runs).
pub struct Auto;

impl<I: Elem> ConvKernel<I> for Auto {
    const NAME: &'static str = "auto";
    fn supports(_: ConvShape) -> bool {
        true
    }
    fn exact(s: ConvShape) -> bool {
        match pick::<I>(s) {
            Pick::Fast => Fast::exact(s),
            Pick::Tiled => <Tiled as ConvKernel<I>>::exact(s),
            Pick::Reference => true,
        }
    }
    fn skips(s: ConvShape) -> bool {
        pick::<I>(s) != Pick::Reference
    }
    #[inline]
    fn conv<T: Elem>(c: Call<'_, I>, layer: &Packed<'_, T>, out: &mut [f32]) -> bool {
        if let Some(cf) = c.as_f32() {
            if Fast::conv(cf, layer, out) {
                return true;
            }
        }
        Tiled::conv(c, layer, out) || Reference::conv(c, layer, out)
    }
}

/// [`Auto`]'s conv, split over the host's `fork` when given and the conv is big enough. The
/// fast kernel's whole tiles of [`CO`] output channels go half to each thread; an odd tile and
/// the channels short of a tile are split by output rows, at the row that halves their active
/// cells (all cells when dense). Other kernels split the output channels at a multiple of
/// [`CHANNEL_SPLIT`]. Each element is computed by the same
/// kernel in the same order as unsplit, so the result is the same bits.
pub fn conv2d_par<I: Elem, T: Elem>(c: Call<'_, I>, layer: &Packed<'_, T>, out: &mut [f32], fork: Option<&dyn Fork>) {
    let s = c.s;
    let macs = layer.c_out * layer.c_in * s.k * s.k * s.out_cells();
    let fork = fork.filter(|_| macs >= crate::par::MIN_SPLIT_MACS);
    let done = match (fork, c.as_f32()) {
        (Some(f), Some(cf)) if Fast::supports(s) => split_fast(cf, layer, out, f),
        (Some(f), _) => split_channels(c, layer, out, f),
        _ => false,
    };
    if !done {
        Auto::conv(c, layer, out);
    }
}

/// Where kernels other than the fast one split a layer's output channels between threads: a
/// multiple of their blocks (8 channels in `conv_tiled.rs`).
pub const CHANNEL_SPLIT: usize = 16;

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
fn split_fast<T: Elem>(c: Call<'_>, layer: &Packed<'_, T>, out: &mut [f32], f: &dyn Fork) -> bool {
    let s = c.s;
    let (oh, ow) = (out_size(s.h, s.k, s.stride), out_size(s.w, s.k, s.stride));
    let (plane, c_out, kk) = (oh * ow, layer.c_out, s.k * s.k);
    if out.len() < c_out * plane {
        return false;
    }
    // Whole tiles for each thread: a = 0 .. pair, b = pair .. 2·pair; rows split the rest (an
    // odd tile and a partial one: fewer than 2·CO channels).
    let pair = c_out / CO / 2 * CO;
    let b_end = 2 * pair;
    let Some([(lab, oab), (ls, os)]) = split_at(layer, kk, out, plane, b_end) else { return false };
    let Some([(la, oa), (lb, ob)]) = split_at(&lab, kk, oab, plane, pair) else { return false };
    let shared = ls.c_out;
    let m = if shared > 0 { balance_row(oh, ow, c.skip) } else { oh };
    let mut top: [&mut [f32]; 2 * CO] = core::array::from_fn(|_| Default::default());
    let mut bottom: [&mut [f32]; 2 * CO] = core::array::from_fn(|_| Default::default());
    for ((t, b), p) in top.iter_mut().zip(bottom.iter_mut()).zip(os.chunks_mut(plane)) {
        (*t, *b) = p.split_at_mut((m * ow).min(p.len()));
    }
    let (top, bottom) = (top.get_mut(..shared).unwrap_or_default(), bottom.get_mut(..shared).unwrap_or_default());
    let (cb, cs) = (c.channels_from(pair), c.channels_from(b_end));
    f.join(
        &mut || {
            Fast::rows(c, &la, &mut Flat { out: oa, plane }, 0..oh);
            Fast::rows(cs, &ls, &mut Band { rows: top, start: 0 }, 0..m);
        },
        &mut || {
            Fast::rows(cb, &lb, &mut Flat { out: ob, plane }, 0..oh);
            Fast::rows(cs, &ls, &mut Band { rows: bottom, start: m * ow }, m..oh);
        },
    );
    true
}

/// Any kernel on two threads, the output channels split at a block; `false` (nothing
/// written) if there is only one block or the buffers are too short.
fn split_channels<I: Elem, T: Elem>(c: Call<'_, I>, layer: &Packed<'_, T>, out: &mut [f32], f: &dyn Fork) -> bool {
    let s = c.s;
    let plane = out_size(s.h, s.k, s.stride) * out_size(s.w, s.k, s.stride);
    let half = (layer.c_out / 2).div_ceil(CHANNEL_SPLIT) * CHANNEL_SPLIT;
    if half == 0 || half >= layer.c_out {
        return false;
    }
    let Some([(la, oa), (lb, ob)]) = split_at(layer, s.k * s.k, out, plane, half) else { return false };
    let cb = c.channels_from(half);
    f.join(
        &mut || {
            Auto::conv(c, &la, oa);
        },
        &mut || {
            Auto::conv(cb, &lb, ob);
        },
    );
    true
}

#[cfg(test)]
crate::nn::conv::conv_kernel_tests!(auto_f32, Auto, f32, f32);
#[cfg(test)]
crate::nn::conv::conv_kernel_tests!(auto_f32_maps_f16_weights, Auto, f32, half::f16);
#[cfg(test)]
crate::nn::conv::conv_kernel_tests!(auto_f16, Auto, half::f16, half::f16);

#[cfg(test)]
mod tests {
    extern crate std;
    use super::*;
    use crate::nn::conv::suite::uniform;
    use std::vec::Vec;

    /// The kernel each conv of the network gets: f32 maps take the fast kernel for 1×1 and 3×3
    /// at stride 1 and 2; the f16 grid (the first stem conv of f16 models) the tiled one.
    #[test]
    fn picks_by_element_type_and_shape() {
        let s = |k, stride| ConvShape { h: 8, w: 8, k, stride };
        for (k, stride, f32_maps, f16_grids) in [
            (3, 1, Pick::Fast, Pick::Tiled),
            (1, 1, Pick::Fast, Pick::Tiled),
            (3, 2, Pick::Fast, Pick::Reference),
            (1, 2, Pick::Fast, Pick::Reference),
            (2, 1, Pick::Tiled, Pick::Tiled),
            (5, 1, Pick::Reference, Pick::Reference),
            (3, 3, Pick::Reference, Pick::Reference),
        ] {
            assert_eq!(pick::<f32>(s(k, stride)), f32_maps, "f32 {k} {stride}");
            assert_eq!(pick::<half::f16>(s(k, stride)), f16_grids, "f16 {k} {stride}");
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
            // A 1×1 at stride 1 whose odd block is split by rows: its lines of cells cross rows.
            (20, 48, 20, 25, 1, 1),
            (16, 80, 30, 30, 1, 2),
            // An odd whole tile of 32 channels (AVX-512) beside a partial one, split by rows.
            (8, 120, 20, 24, 3, 1),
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
                    let c = Call { x: &x[..], s, accumulate, relu, skip };
                    Auto::conv(c, &layer, &mut one);
                    split_fast(c, &layer, &mut two, &Serial);
                    assert!(one.iter().zip(&two).all(|(a, b)| a.to_bits() == b.to_bits()), "{c_out} {h} {w} {k} {st}");
                    // Through the dispatcher with a fork, and the f16-input kernel's channel split.
                    let mut par = old.clone();
                    conv2d_par(c, &layer, &mut par, Some(&Serial));
                    assert!(one.iter().zip(&par).all(|(a, b)| a.to_bits() == b.to_bits()));
                    if st == 1 {
                        let (mut one, mut two) = (old.clone(), old.clone());
                        let c16 = Call { x: &x16[..], s, accumulate, relu, skip };
                        Auto::conv(c16, &layer, &mut one);
                        let split = split_channels(c16, &layer, &mut two, &Serial);
                        // One block (14 channels) is not split by channels.
                        assert_eq!(split, c_out > CHANNEL_SPLIT);
                        let mut par = old.clone();
                        conv2d_par(c16, &layer, &mut par, Some(&Serial));
                        assert!(one.iter().zip(&par).all(|(a, b)| a.to_bits() == b.to_bits()));
                        assert!(!split || one.iter().zip(&two).all(|(a, b)| a.to_bits() == b.to_bits()));
                    }
                }
            }
        }
        // Nothing to split: one block for the channel split, short buffers for either.
        let layer = Packed { w: &[0.5f32; 9 * 16], bias: &[0.0; 16], kernel_points: &[], c_in: 1, c_out: 16 };
        let s = ConvShape { h: 4, w: 4, k: 3, stride: 1 };
        let c = Call::dense(&[0.0f32; 16], s, false, false);
        assert!(!split_channels(c, &layer, &mut [0.0; 256], &Serial));
        let short = Packed { w: &[0.5f32; 9 * 8], bias: &[0.0; 16], kernel_points: &[], c_in: 1, c_out: 16 };
        assert!(!split_fast(c, &short, &mut [0.0; 256], &Serial));
        assert!(!split_fast(c, &layer, &mut [0.0; 100], &Serial));
    }
}
