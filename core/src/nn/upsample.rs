//! Nearest-neighbour ×2 upsampling (the FPN's step up, SPEC 6), of values and of a map's mask.

use crate::nn::sparse::{Exec, Map, View};

/// `dst [c, 2h, 2w]` = nearest ×2 upsampling of `src [c, h, w]` (activations, or a map's
/// one-channel mask). Rows that do not fit either slice are left out.
pub fn upsample2<T: Copy>(src: &[T], c: usize, h: usize, w: usize, dst: &mut [T]) {
    for ch in 0..c {
        for y in 0..2 * h {
            let Some(srow) = src.get((ch * h + y / 2) * w..(ch * h + y / 2) * w + w) else { return };
            let Some(drow) = dst.get_mut((ch * 2 * h + y) * 2 * w..(ch * 2 * h + y) * 2 * w + 2 * w) else { return };
            for (pair, v) in drow.chunks_exact_mut(2).zip(srow.iter()) {
                pair[0] = *v;
                pair[1] = *v;
            }
        }
    }
}

/// [`upsample2`] of a map: its mask too (sparse), the same background.
pub fn upsample_map(src: View<'_>, c: usize, h: usize, w: usize, dst: &mut Map<'_>, ex: Exec<'_>) {
    upsample2(src.x, c, h, w, dst.x);
    if ex.sparse {
        if src.mask.len() < h * w || dst.mask.len() < 4 * h * w || src.bg.len() < c || dst.bg.len() < c {
            debug_assert!(false, "upsample: a map's mask or background is shorter than the plan's");
            dst.mask.fill(1); // everything may differ: dense from here on, still the same result
            return;
        }
        upsample2(src.mask, 1, h, w, dst.mask);
        dst.bg.iter_mut().zip(src.bg.iter()).take(c).for_each(|(d, v)| *d = *v);
    }
}
