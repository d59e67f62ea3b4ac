//! Rigid 2D KPConv (SPEC 3): `f_q = Σ_{i ∈ N(q)} Σ_k h_k(x_i − q) · (f_i W_k)` with
//! `h_k(y) = max(0, 1 − ‖y − x_k‖ / ρ_k)`, a plain sum, then the folded BatchNorm and ReLU.

use crate::model::weights::Packed;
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
    /// Row `i`, or an empty slice when out of range.
    #[inline]
    pub fn row(&self, i: usize) -> &'a [T] {
        let b = i * self.stride + self.offset;
        self.data.get(b..b + self.channels).unwrap_or(&[])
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
    wacc.fill(0.0);
    let inv = 1.0 / rho_k;
    // Kernel points farther than this (squared, with margin for rounding) have h <= 0 for sure:
    // skipping their square root changes no result (libm's sqrtf is a scalar, non-VEX sqrtss
    // whose false dependency stalls AVX builds; most kernel points are out of reach).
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
            let h = 1.0 - libm::sqrtf(d2) * inv;
            if h <= 0.0 {
                continue;
            }
            if let Some(a) = wacc.get_mut(kk * c_in..kk * c_in + c_in) {
                for (a, v) in a.iter_mut().zip(f.iter()) {
                    *a += h * v.to_f32();
                }
            }
        }
    }
    let o = match oacc.get_mut(..c_out) {
        Some(o) => o,
        None => return,
    };
    for (o, b) in o.iter_mut().zip(layer.bias.iter()) {
        *o = *b;
    }
    for (j, &a) in wacc.iter().enumerate() {
        if a == 0.0 {
            continue;
        }
        if let Some(w) = layer.w.get(j * c_out..j * c_out + c_out) {
            for (o, w) in o.iter_mut().zip(w.iter()) {
                *o += a * w.to_f32();
            }
        }
    }
    for (d, v) in out.iter_mut().zip(o.iter()) {
        *d = T::from_f32(v.max(0.0));
    }
}
