//! The FPN (SPEC 6): top-down from stage 4 with 1×1 laterals (conv → BN); each step up is
//! nearest-neighbour ×2 upsampling followed by a 3×3 conv → BN → ReLU, added to the lateral
//! of the level below, down to the head stride.

use crate::error::Error;
use crate::model::config::{Config, STAGES};
use crate::model::weights::WeightCursor;
use crate::nn::backbone::dims;
use crate::nn::conv::ConvShape;
use crate::nn::sparse::{conv, Exec, Map};
use crate::num::Elem;

/// FPN maps: one output per level `j` (`[F, H_{j+1}·W_{j+1}]`, unused below the head
/// stage) and the upsampling scratch.
pub struct FpnBuffers<'b> {
    pub level: [Map<'b>; STAGES],
    pub up: Map<'b>,
}

/// `dst [c, 2h, 2w]` = nearest ×2 upsampling of `src [c, h, w]` (activations, or a map's
/// one-channel mask).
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
fn upsample_map(src: &Map<'_>, c: usize, h: usize, w: usize, dst: &mut Map<'_>, ex: Exec<'_>) {
    upsample2(src.x, c, h, w, dst.x);
    if ex.sparse {
        if src.mask.len() < h * w || dst.mask.len() < 4 * h * w || src.bg.len() < c || dst.bg.len() < c {
            dst.mask.fill(1); // short buffers: everything may differ (see `sparse::conv`)
            return;
        }
        upsample2(src.mask, 1, h, w, dst.mask);
        dst.bg.iter_mut().zip(src.bg.iter()).take(c).for_each(|(d, v)| *d = *v);
    }
}

/// Runs the FPN over the stage outputs; the result is `buf.level[head_stage]`.
pub fn fpn<T: Elem>(
    cfg: &Config,
    stages: &[Map<'_>; STAGES],
    wc: &mut WeightCursor<'_, T>,
    buf: &mut FpnBuffers<'_>,
    ex: Exec<'_>,
) -> Result<(), Error> {
    let f = cfg.fpn_channels as usize;
    let h = cfg.head_stage();
    let top = STAGES - 1;
    let (th, tw) = dims(cfg, top + 1);
    let lat = wc.conv(cfg.stage_out(top), f, 1)?;
    if let (Some(src), Some(dst)) = (stages.get(top), buf.level.get_mut(top)) {
        conv(src.view(), ConvShape { h: th, w: tw, k: 1, stride: 1 }, &lat, dst, false, false, ex);
    }
    for j in (h..top).rev() {
        let (ah, aw) = dims(cfg, j + 2);
        let (oh, ow) = dims(cfg, j + 1);
        let (lower, upper) = buf.level.split_at_mut(j + 1);
        let (Some(above), Some(dst)) = (upper.first(), lower.get_mut(j)) else { break };
        upsample_map(above, f, ah, aw, &mut buf.up, ex);
        let up = wc.conv(f, f, 3)?;
        conv(buf.up.view(), ConvShape { h: oh, w: ow, k: 3, stride: 1 }, &up, dst, false, true, ex);
        let lat = wc.conv(cfg.stage_out(j), f, 1)?;
        if let Some(src) = stages.get(j) {
            conv(src.view(), ConvShape { h: oh, w: ow, k: 1, stride: 1 }, &lat, dst, true, false, ex);
        }
    }
    Ok(())
}
