//! The FPN (SPEC 6): top-down from stage 4 with 1×1 laterals (conv → BN); each step up is
//! nearest-neighbour ×2 upsampling followed by a 3×3 conv → BN → ReLU, added to the lateral
//! of the level below, down to the head stride.

use crate::error::Error;
use crate::model::config::{Config, STAGES};
use crate::model::weights::WeightCursor;
use crate::nn::backbone::dims;
use crate::nn::conv::{conv2d_par, ConvShape};
use crate::num::Elem;
use crate::par::Fork;

/// FPN buffers: one output per level `j` (`[F, H_{j+1}·W_{j+1}]`, unused below the head
/// stage) and the upsampling scratch.
pub struct FpnBuffers<'b> {
    pub level: [&'b mut [f32]; STAGES],
    pub up: &'b mut [f32],
}

/// `dst [c, 2h, 2w]` = nearest ×2 upsampling of `src [c, h, w]`.
pub fn upsample2(src: &[f32], c: usize, h: usize, w: usize, dst: &mut [f32]) {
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

/// Runs the FPN over the stage outputs; the result is `buf.level[head_stage]`.
pub fn fpn<T: Elem>(
    cfg: &Config,
    stages: &[&mut [f32]; STAGES],
    wc: &mut WeightCursor<'_, T>,
    buf: &mut FpnBuffers<'_>,
    par: Option<&dyn Fork>,
) -> Result<(), Error> {
    let f = cfg.fpn_channels as usize;
    let h = cfg.head_stage();
    let top = STAGES - 1;
    let (th, tw) = dims(cfg, top + 1);
    let lat = wc.conv(cfg.stage_out(top), f, 1)?;
    if let (Some(src), Some(dst)) = (stages.get(top), buf.level.get_mut(top)) {
        conv2d_par(src, ConvShape { h: th, w: tw, k: 1, stride: 1 }, &lat, dst, false, false, par);
    }
    for j in (h..top).rev() {
        let (ah, aw) = dims(cfg, j + 2);
        let (oh, ow) = dims(cfg, j + 1);
        let (lower, upper) = buf.level.split_at_mut(j + 1);
        let (Some(above), Some(dst)) = (upper.first(), lower.get_mut(j)) else { break };
        upsample2(above, f, ah, aw, buf.up);
        let up = wc.conv(f, f, 3)?;
        conv2d_par(&*buf.up, ConvShape { h: oh, w: ow, k: 3, stride: 1 }, &up, dst, false, true, par);
        let lat = wc.conv(cfg.stage_out(j), f, 1)?;
        if let Some(src) = stages.get(j) {
            conv2d_par(src, ConvShape { h: oh, w: ow, k: 1, stride: 1 }, &lat, dst, true, false, par);
        }
    }
    Ok(())
}
