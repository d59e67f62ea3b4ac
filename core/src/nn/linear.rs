//! A linear layer with folded BatchNorm and ReLU, on one vector, and the sum both it and a
//! KPConv end in: `out += Σ_j a_j · W_j` over rows `W_j` of `c_out` weights.
//!
//! Why rows of outputs (a Linear's weights are packed transposed, `[c_in, c_out]`:
//! `model::weights::pack`): one output at a time is a chain of dependent adds (an add's latency
//! per input, ~4,500 of them for a 71 → 64 layer), while a row at a time computes the outputs
//! side by side in vector registers. Each output still sums its bias, then its inputs in order,
//! a multiply and an add each (never fused): the same bits as one output at a time.

use crate::model::weights::Packed;
use crate::num::Elem;

/// Outputs [`sum_rows`] holds in registers at a time: 8 vectors of 8 lanes on an AVX build (of
/// its 16 registers), else 8 of 4.
const BLOCK: usize = if cfg!(target_feature = "avx") { 64 } else { 32 };

/// `out = ReLU(bias + W · input)` over `layer.c_out` outputs, `layer.w` in the packed
/// `[c_in, c_out]` layout; `input` holds at least `c_in` values.
#[inline]
pub fn linear_relu<T: Elem>(input: &[f32], layer: &Packed<'_, T>, out: &mut [f32]) {
    let Some(o) = out.get_mut(..layer.c_out) else {
        debug_assert!(false, "linear_relu: output shorter than the layer");
        return;
    };
    for (o, b) in o.iter_mut().zip(layer.bias) {
        *o = *b;
    }
    sum_rows::<T, false>(input.get(..layer.c_in).unwrap_or(input), layer.w, o);
    for v in o.iter_mut() {
        *v = v.max(0.0);
    }
}

/// `out[o] += Σ_j a[j] · w[j · out.len() + o]`, `j` in order, a multiply and then an add per
/// term; with `SKIP_ZEROS` the terms whose `a[j]` is 0 are left out (they add nothing). `w`
/// holds at least `a.len()` rows: a shorter one is a broken invariant (the plan sizes it), a
/// `debug_assert!`, and its missing rows are left out in release.
#[inline]
pub fn sum_rows<T: Elem, const SKIP_ZEROS: bool>(a: &[f32], w: &[T], out: &mut [f32]) {
    let c_out = out.len();
    debug_assert!(w.len() >= a.len() * c_out, "sum_rows: weights shorter than {} rows", a.len());
    let mut o0 = 0;
    // Whole blocks in registers, then the rest through memory.
    while let Some(block) = out.get_mut(o0..).and_then(|o| o.first_chunk_mut::<BLOCK>()) {
        let mut acc = *block;
        for (j, &aj) in a.iter().enumerate() {
            if SKIP_ZEROS && aj == 0.0 {
                continue;
            }
            let Some(row) = w.get(j * c_out + o0..).and_then(|r| r.first_chunk::<BLOCK>()) else { break };
            for (s, wv) in acc.iter_mut().zip(row) {
                *s += aj * wv.to_f32();
            }
        }
        *block = acc;
        o0 += BLOCK;
    }
    let Some(rest) = out.get_mut(o0..) else { return };
    for (j, &aj) in a.iter().enumerate() {
        if SKIP_ZEROS && aj == 0.0 {
            continue;
        }
        let Some(row) = w.get(j * c_out + o0..(j + 1) * c_out) else { break };
        for (s, wv) in rest.iter_mut().zip(row) {
            *s += aj * wv.to_f32();
        }
    }
}

#[cfg(test)]
mod tests {
    extern crate std;
    use super::{linear_relu, sum_rows, BLOCK};
    use crate::model::weights::Packed;
    use crate::nn::conv::suite::uniform;
    use std::vec::Vec;

    /// `n` values in [−1.85, 1.85) from `seed` (`suite::uniform`): they round differently in
    /// another order of the sum.
    fn values(n: usize, seed: u32) -> Vec<f32> {
        let mut u = uniform(seed);
        (0..n).map(|_| u() * 3.7).collect()
    }

    /// One output at a time, in the file's `[c_out, c_in]` layout: the loop this replaced.
    fn one_at_a_time(x: &[f32], w: &[f32], bias: &[f32], c_in: usize, skip: bool) -> Vec<f32> {
        (0..bias.len())
            .map(|o| {
                let mut s = bias[o];
                for i in 0..c_in {
                    if !(skip && x[i] == 0.0) {
                        s += w[o * c_in + i] * x[i];
                    }
                }
                s
            })
            .collect()
    }

    #[test]
    fn rows_of_outputs_give_the_bits_of_one_output_at_a_time() {
        // Whole blocks, a block and a rest, only a rest; inputs with zeros for the skip.
        for (c_in, c_out) in [(71, 64), (64, 64), (7, BLOCK + 3), (5, 9), (1, 1), (130, 2 * BLOCK)] {
            let mut x = values(c_in, 1);
            for v in x.iter_mut().step_by(3) {
                *v = 0.0;
            }
            let (w, bias) = (values(c_in * c_out, 2), values(c_out, 3));
            let wt: Vec<f32> = (0..c_in * c_out).map(|k| w[(k % c_out) * c_in + k / c_out]).collect();
            for skip in [false, true] {
                let mut out = bias.clone();
                if skip {
                    sum_rows::<f32, true>(&x, &wt, &mut out);
                } else {
                    sum_rows::<f32, false>(&x, &wt, &mut out);
                }
                let want = one_at_a_time(&x, &w, &bias, c_in, skip);
                let bits = |v: &[f32]| v.iter().map(|f| f.to_bits()).collect::<Vec<_>>();
                assert_eq!(bits(&out), bits(&want), "{c_in} -> {c_out}, skip {skip}");
            }
            let layer = Packed { w: &wt, bias: &bias, kernel_points: &[], c_in, c_out };
            let mut out = std::vec![0.0; c_out];
            linear_relu(&x, &layer, &mut out);
            let want: Vec<f32> = one_at_a_time(&x, &w, &bias, c_in, false).iter().map(|v| v.max(0.0)).collect();
            assert_eq!(out, want);
        }
    }
}
