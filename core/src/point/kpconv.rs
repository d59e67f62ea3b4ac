//! Rigid 2D KPConv (SPEC 3): `f_q = Σ_{i ∈ N(q)} Σ_k h_k(x_i − q) · (f_i W_k)` with
//! `h_k(y) = max(0, 1 − ‖y − x_k‖ / ρ_k)`, a plain sum, then the folded BatchNorm and ReLU.

use crate::model::weights::Packed;
use crate::nn::linear::sum_rows;
use crate::num::Elem;

/// Input features: row `i` of a row-major matrix, columns `offset .. offset + channels`.
#[derive(Clone, Copy)]
pub struct Rows<'a, T> {
    pub data: &'a [T],
    pub stride: usize,
    pub offset: usize,
    pub channels: usize,
}

impl<'a, T: Elem> Rows<'a, T> {
    /// Row `i`. Every caller asks for a row of the matrix (a point or anchor index below its
    /// count): one beyond is a broken invariant, a `debug_assert!` in debug builds and an
    /// empty row in release (this hot path returns no `Result`).
    #[inline]
    pub fn row(&self, i: usize) -> &'a [T] {
        let b = i * self.stride + self.offset;
        match self.data.get(b..b + self.channels) {
            Some(r) => r,
            None => {
                debug_assert!(false, "Rows::row: row {i} beyond the matrix");
                &[]
            }
        }
    }
}

/// One KPConv output at query `q` over neighbours `nb` (indices into `pos` / `feat`):
/// writes `ReLU(bias + Σ …)` of `layer.c_out` channels into `out`. `acc` is scratch of at
/// least `K · c_in + c_out` f32.
#[allow(clippy::too_many_arguments)]
pub fn kpconv_at<T: Elem>(
    q: [f32; 2],
    nb: &[u32],
    pos: &[f32],
    feat: Rows<'_, T>,
    layer: &Packed<'_, T>,
    rho_k: f32,
    acc: &mut [f32],
    out: &mut [T],
) {
    let c_in = layer.c_in;
    let c_out = layer.c_out;
    let k = layer.kernel_points.len() / 2;
    let (wacc, oacc) = acc.split_at_mut((k * c_in).min(acc.len()));
    // The kernel points some neighbour reaches (bit kk; those from `MASKED` on count as
    // reached): only their rows of `wacc` are zeroed, summed and multiplied out.
    let mut reached = 0u64;
    let is_reached = |mask: u64, kk: usize| kk >= MASKED || mask & (1 << kk) != 0;
    wacc.get_mut(MASKED * c_in..).unwrap_or_default().fill(0.0);
    let inv = 1.0 / rho_k;
    // Kernel points farther than this (squared, with margin for rounding) have h <= 0 for sure:
    // skipping their square root changes no result (most kernel points are out of reach).
    let reach2 = rho_k * rho_k * 1.0001;
    for &i in nb {
        let Some(p) = pos.get(2 * i as usize..2 * i as usize + 2) else { continue };
        let (yx, yy) = (p[0] - q[0], p[1] - q[1]);
        let f = feat.row(i as usize);
        for (kk, kp) in layer.kernel_points.chunks_exact(2).enumerate() {
            let (ex, ey) = (yx - kp[0], yy - kp[1]);
            let d2 = ex * ex + ey * ey;
            if d2 > reach2 {
                continue;
            }
            let h = 1.0 - sqrt(d2) * inv;
            if h <= 0.0 {
                continue;
            }
            if let Some(a) = wacc.get_mut(kk * c_in..kk * c_in + c_in) {
                if !is_reached(reached, kk) {
                    a.fill(0.0);
                    reached |= 1 << kk;
                }
                for (a, v) in a.iter_mut().zip(f.iter()) {
                    *a += h * v.to_f32();
                }
            }
        }
    }
    let Some(o) = oacc.get_mut(..c_out) else {
        // No `Result` on this path: the planned scratch holds `K · c_in + c_out`.
        debug_assert!(false, "kpconv_at: accumulator scratch shorter than K x c_in + c_out");
        return;
    };
    // `bias + Σ_j wacc_j · W_j` over the rows of `c_out` weights, `j` in order; the rows of the
    // kernel points no neighbour reached and the zero values are left out (they add nothing).
    for (o, b) in o.iter_mut().zip(layer.bias.iter()) {
        *o = *b;
    }
    for (kk, a) in wacc.chunks_exact(c_in.max(1)).enumerate() {
        if is_reached(reached, kk) {
            sum_rows::<T, true>(a, layer.w.get(kk * c_in * c_out..).unwrap_or_default(), o);
        }
    }
    for (d, v) in out.iter_mut().zip(o.iter()) {
        *d = T::from_f32(v.max(0.0));
    }
}

/// Kernel points whose reach one word records (`MAX_KERNEL_POINTS` is 32).
const MASKED: usize = 64;

/// `√x` for `x ≥ 0` in plain arithmetic (an inverse-square-root estimate from the bits, three
/// Newton steps): within 2 ulp of the correctly rounded root (tested), and unlike libm's
/// `sqrtf` (a scalar `sqrtss` in inline asm, which the loop waited on: 29 % of a kpbev-ms frame
/// was this function) it pipelines: rendering of the shipped kpbev-ms 18.5 → 10.7 ms.
#[inline(always)]
fn sqrt(x: f32) -> f32 {
    let mut y = f32::from_bits(0x5f37_5a86u32.wrapping_sub(x.to_bits() >> 1));
    let hx = 0.5 * x;
    y *= 1.5 - hx * y * y;
    y *= 1.5 - hx * y * y;
    y *= 1.5 - hx * y * y;
    x * y
}

#[cfg(test)]
mod tests {
    extern crate std;
    use super::{kpconv_at, sqrt, Rows};
    use crate::model::weights::Packed;
    use crate::nn::conv::suite::uniform;
    use std::vec::Vec;

    /// `n` values in [lo, lo + span) from `seed` (`suite::uniform`).
    fn values(n: usize, seed: u32, lo: f32, span: f32) -> Vec<f32> {
        let mut u = uniform(seed);
        (0..n).map(|_| lo + span * (u() + 0.5)).collect()
    }

    /// The loop this replaced: every kernel point's row zeroed, one neighbour at a time over
    /// every kernel point, then every nonzero value of the `K · c_in` rows times its weights.
    #[allow(clippy::too_many_arguments)]
    fn every_row(
        q: [f32; 2],
        nb: &[u32],
        pos: &[f32],
        f: &[f32],
        c_in: usize,
        w: &[f32],
        b: &[f32],
        kp: &[f32],
        rho_k: f32,
    ) -> Vec<f32> {
        let (k, c_out) = (kp.len() / 2, b.len());
        let mut acc = std::vec![0.0f32; k * c_in];
        for &i in nb {
            let i = i as usize;
            let (yx, yy) = (pos[2 * i] - q[0], pos[2 * i + 1] - q[1]);
            for kk in 0..k {
                let (ex, ey) = (yx - kp[2 * kk], yy - kp[2 * kk + 1]);
                let d2 = ex * ex + ey * ey;
                let h = 1.0 - sqrt(d2) * (1.0 / rho_k);
                if d2 <= rho_k * rho_k * 1.0001 && h > 0.0 {
                    for c in 0..c_in {
                        acc[kk * c_in + c] += h * f[i * c_in + c];
                    }
                }
            }
        }
        let mut o = b.to_vec();
        for (j, &a) in acc.iter().enumerate().filter(|(_, &a)| a != 0.0) {
            for c in 0..c_out {
                o[c] += a * w[j * c_out + c];
            }
        }
        o.iter().map(|v| v.max(0.0)).collect()
    }

    #[test]
    fn reached_rows_only_give_the_bits_of_every_row() {
        let kp = values(30, 7, -0.9, 1.8);
        for (c_in, c_out, n) in [(64, 64, 40), (5, 64, 12), (70, 9, 3), (64, 64, 0)] {
            let pos = values(2 * n, 1, -2.0, 4.0);
            // ReLU'd features: about a third are zero.
            let f: Vec<f32> = values(n * c_in, 2, -0.5, 1.5).iter().map(|v| v.max(0.0)).collect();
            let (w, b) = (values(15 * c_in * c_out, 3, -1.0, 2.0), values(c_out, 4, -0.2, 0.4));
            let nb: Vec<u32> = (0..n as u32).rev().collect();
            let layer = Packed { w: &w, bias: &b, kernel_points: &kp, c_in, c_out };
            let rows = Rows { data: &f, stride: c_in, offset: 0, channels: c_in };
            let (mut acc, mut out) = (std::vec![1.0f32; 15 * c_in + c_out], std::vec![0.0f32; c_out]);
            kpconv_at([0.1, -0.2], &nb, &pos, rows, &layer, 0.8, &mut acc, &mut out);
            let want = every_row([0.1, -0.2], &nb, &pos, &f, c_in, &w, &b, &kp, 0.8);
            let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
            assert_eq!(bits(&out), bits(&want), "{c_in} -> {c_out}, {n} neighbours");
        }
    }

    #[test]
    fn rows_are_the_matrix_rows() {
        let data = [0.0f32, 1.0, 2.0, 3.0, 4.0, 5.0];
        let rows = Rows { data: &data, stride: 3, offset: 1, channels: 2 };
        assert_eq!(rows.row(0), &[1.0, 2.0]);
        assert_eq!(rows.row(1), &[4.0, 5.0]);
    }

    #[cfg(debug_assertions)]
    #[test]
    #[should_panic(expected = "Rows::row: row 2 beyond the matrix")]
    fn a_row_beyond_the_matrix_fires_the_debug_assert() {
        let data = [0.0f32; 6];
        let _ = Rows { data: &data, stride: 3, offset: 0, channels: 3 }.row(2);
    }

    #[cfg(not(debug_assertions))]
    #[test]
    fn a_row_beyond_the_matrix_is_empty_in_release() {
        let data = [0.0f32; 6];
        assert!(Rows { data: &data, stride: 3, offset: 0, channels: 3 }.row(2).is_empty());
    }

    #[test]
    fn sqrt_is_within_two_ulp_of_libm() {
        // Squared distances of real use (0 ..= 10^4 m²), dense near 0, plus exact squares.
        let mut worst = 0u32;
        for i in 0..200_000u32 {
            let x = (i as f32 * 1e-3).powi(2) * 0.25 + i as f32 * 1e-6;
            let (a, b) = (sqrt(x), libm::sqrtf(x));
            worst = worst.max(a.to_bits().abs_diff(b.to_bits()));
        }
        assert!(worst <= 2, "{worst} ulp");
        assert_eq!(sqrt(0.0), 0.0);
        for v in [1.0f32, 4.0, 9.0, 0.25, 1e-12, 1e6] {
            assert!((sqrt(v) - libm::sqrtf(v)).abs() <= 2.5e-7 * libm::sqrtf(v), "{v}");
        }
    }
}
