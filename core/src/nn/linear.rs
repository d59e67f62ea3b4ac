//! A linear layer with folded BatchNorm and ReLU, on one vector (weights `[c_out, c_in]`).

use crate::model::weights::Packed;
use crate::num::Elem;

/// `out = ReLU(bias + W · input)` over `layer.c_out` outputs.
#[inline]
pub fn linear_relu<T: Elem>(input: &[f32], layer: &Packed<'_, T>, out: &mut [f32]) {
    let c_in = layer.c_in;
    for (o, (row, b)) in out.iter_mut().zip(layer.w.chunks_exact(c_in.max(1)).zip(layer.bias.iter())) {
        let mut s = *b;
        for (w, x) in row.iter().zip(input.iter()) {
            s += w.to_f32() * x;
        }
        *o = s.max(0.0);
    }
}
