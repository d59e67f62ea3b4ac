//! The PIXOR-like backbone (SPEC 6): a stem of 3×3 convs at s0, then four residual stages,
//! each starting with a stride-2 unit; multi-scale models concatenate the rendered grid of
//! the next scale to each stage's output before the next stage.

use crate::error::Error;
use crate::model::config::{Block, Config, STAGES};
use crate::model::weights::WeightCursor;
use crate::nn::conv::{conv2d_par, ConvShape};
use crate::num::Elem;
use crate::par::Fork;

/// Activation buffers of the backbone, in the arena (f32).
pub struct BackboneBuffers<'b> {
    /// Stem ping-pong, `[stem_channels, H0·W0]` each.
    pub stem: [&'b mut [f32]; 2],
    /// Output of each stage `[stage_out(s) (+ render channels when the next stage concatenates), H·W]`.
    pub stage_out: [&'b mut [f32]; STAGES],
    /// Block scratch, each sized for the largest stage.
    pub t1: &'b mut [f32],
    pub t2: &'b mut [f32],
    pub x: [&'b mut [f32]; 2],
}

/// Rows and columns at scale `i` (cell `2^i·s0`).
pub fn dims(cfg: &Config, scale: usize) -> (usize, usize) {
    (cfg.grid.height(scale), cfg.grid.width(scale))
}

/// Runs stem and stages. `grids[i]` is the rendered `[render_channels, H_i·W_i]` map of scale i.
pub fn backbone<T: Elem>(
    cfg: &Config,
    grids: &[&[T]],
    wc: &mut WeightCursor<'_, T>,
    buf: &mut BackboneBuffers<'_>,
    par: Option<&dyn Fork>,
) -> Result<(), Error> {
    let rc = cfg.render_channels as usize;
    let sc = cfg.stem_channels as usize;
    let (h0, w0) = dims(cfg, 0);
    let g0 = grids.first().copied().unwrap_or(&[]);
    let [sa, sb] = &mut buf.stem;
    let shape = ConvShape { h: h0, w: w0, k: 3, stride: 1 };
    for l in 0..cfg.stem_convs as usize {
        let c_in = if l == 0 { rc } else { sc };
        let layer = wc.conv(c_in, sc, 3)?;
        match l {
            0 => conv2d_par(g0, shape, &layer, sa, false, true, par),
            _ if l % 2 == 1 => conv2d_par(sa, shape, &layer, sb, false, true, par),
            _ => conv2d_par(sb, shape, &layer, sa, false, true, par),
        }
    }
    let stem_out: &[f32] = if cfg.stem_convs % 2 == 1 { sa } else { sb };

    let BackboneBuffers { stage_out, t1, t2, x, .. } = buf;
    let [x0, x1] = x;
    for s in 0..STAGES {
        let (done, rest) = stage_out.split_at_mut(s);
        let Some(out) = rest.first_mut() else { break };
        let input: &[f32] = if s == 0 { stem_out } else { done.get(s - 1).map(|b| &**b).unwrap_or(&[]) };
        let (ih, iw) = dims(cfg, s);
        let (oh, ow) = dims(cfg, s + 1);
        let c_in0 = cfg.stage_in(s);
        let c_out = cfg.stage_out(s);
        let width = cfg.stage_widths.get(s).copied().unwrap_or(0) as usize;
        let blocks = cfg.stage_blocks.get(s).copied().unwrap_or(0) as usize;
        for b in 0..blocks {
            let (src, dst): (&[f32], &mut [f32]) = match (b, b + 1 == blocks) {
                (0, true) => (input, &mut **out),
                (0, false) => (input, &mut **x0),
                (_, true) => (if b % 2 == 1 { &**x0 } else { &**x1 }, &mut **out),
                (_, false) if b % 2 == 1 => (&**x0, &mut **x1),
                _ => (&**x1, &mut **x0),
            };
            let (c_in, h, w, stride) = if b == 0 { (c_in0, ih, iw, 2) } else { (c_out, oh, ow, 1) };
            if b == 0 {
                let ds = wc.conv(c_in, c_out, 1)?;
                conv2d_par(src, ConvShape { h, w, k: 1, stride: 2 }, &ds, dst, false, false, par);
            } else if let (Some(d), Some(sv)) = (dst.get_mut(..c_out * oh * ow), src.get(..c_out * oh * ow)) {
                d.copy_from_slice(sv);
            }
            match cfg.block {
                Block::Basic => {
                    let c1 = wc.conv(c_in, width, 3)?;
                    conv2d_par(src, ConvShape { h, w, k: 3, stride }, &c1, t1, false, true, par);
                    let c2 = wc.conv(width, width, 3)?;
                    conv2d_par(t1, ConvShape { h: oh, w: ow, k: 3, stride: 1 }, &c2, dst, true, true, par);
                }
                Block::Bottleneck => {
                    let c1 = wc.conv(c_in, width, 1)?;
                    conv2d_par(src, ConvShape { h, w, k: 1, stride: 1 }, &c1, t1, false, true, par);
                    let c2 = wc.conv(width, width, 3)?;
                    conv2d_par(t1, ConvShape { h, w, k: 3, stride }, &c2, t2, false, true, par);
                    let c3 = wc.conv(width, c_out, 1)?;
                    conv2d_par(t2, ConvShape { h: oh, w: ow, k: 1, stride: 1 }, &c3, dst, true, true, par);
                }
            }
        }
        // Multi-scale: append the grid of the next scale to this stage's output.
        if s + 1 < cfg.num_scales() {
            let g = grids.get(s + 1).copied().unwrap_or(&[]);
            let plane = oh * ow;
            if let Some(tail) = out.get_mut(c_out * plane..(c_out + rc) * plane) {
                for (d, v) in tail.iter_mut().zip(g.iter()) {
                    *d = v.to_f32();
                }
            }
        }
    }
    Ok(())
}
