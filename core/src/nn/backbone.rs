//! The PIXOR-like backbone (SPEC 6): a stem of 3×3 convs at s0, then four residual stages,
//! each starting with a stride-2 unit; multi-scale models concatenate the rendered grid of
//! the next scale to each stage's output before the next stage.

use crate::error::Error;
use crate::model::config::{Block, Config, STAGES};
use crate::model::weights::WeightCursor;
use crate::nn::conv::ConvShape;
use crate::nn::sparse::{concat, conv, copy, Exec, Map, View};
use crate::num::Elem;

/// Activation maps of the backbone, in the arena (f32).
pub struct BackboneBuffers<'b> {
    /// Stem ping-pong, `[stem_channels, H0·W0]` each.
    pub stem: [Map<'b>; 2],
    /// Output of each stage `[stage_out(s) (+ render channels when the next stage concatenates), H·W]`.
    pub stage_out: [Map<'b>; STAGES],
    /// Block scratch, each sized for the largest stage.
    pub t1: Map<'b>,
    pub t2: Map<'b>,
    pub x: [Map<'b>; 2],
}

/// Rows and columns at scale `i` (cell `2^i·s0`).
pub fn dims(cfg: &Config, scale: usize) -> (usize, usize) {
    (cfg.grid.height(scale), cfg.grid.width(scale))
}

/// Runs stem and stages. `grids[i]` is the rendered `[render_channels, H_i·W_i]` map of scale
/// i (background zero; its mask marks the occupied cells when `ex.sparse`).
pub fn backbone<T: Elem>(
    cfg: &Config,
    grids: &[View<'_, T>],
    wc: &mut WeightCursor<'_, T>,
    buf: &mut BackboneBuffers<'_>,
    ex: Exec<'_>,
) -> Result<(), Error> {
    let rc = cfg.render_channels as usize;
    let sc = cfg.stem_channels as usize;
    let (h0, w0) = dims(cfg, 0);
    let empty = View { x: &[], mask: &[], bg: &[] };
    let g0 = grids.first().copied().unwrap_or(View { x: &[], mask: &[], bg: &[] });
    let [sa, sb] = &mut buf.stem;
    let shape = ConvShape { h: h0, w: w0, k: 3, stride: 1 };
    for l in 0..cfg.stem_convs as usize {
        let c_in = if l == 0 { rc } else { sc };
        let layer = wc.conv(c_in, sc, 3)?;
        match l {
            0 => conv(g0, shape, &layer, sa, false, true, ex),
            _ if l % 2 == 1 => conv(sa.view(), shape, &layer, sb, false, true, ex),
            _ => conv(sb.view(), shape, &layer, sa, false, true, ex),
        }
    }
    let stem_out: &Map<'_> = if cfg.stem_convs % 2 == 1 { sa } else { sb };

    let BackboneBuffers { stage_out, t1, t2, x, .. } = buf;
    let [x0, x1] = x;
    for s in 0..STAGES {
        let (done, rest) = stage_out.split_at_mut(s);
        let Some(out) = rest.first_mut() else { break };
        let input = if s == 0 { stem_out.view() } else { done.get(s - 1).map_or(empty, |b| b.view()) };
        let (ih, iw) = dims(cfg, s);
        let (oh, ow) = dims(cfg, s + 1);
        let c_in0 = cfg.stage_in(s);
        let c_out = cfg.stage_out(s);
        let width = cfg.stage_widths.get(s).copied().unwrap_or(0) as usize;
        let blocks = cfg.stage_blocks.get(s).copied().unwrap_or(0) as usize;
        for b in 0..blocks {
            let (src, dst): (View<'_>, &mut Map<'_>) = match (b, b + 1 == blocks) {
                (0, true) => (input, &mut *out),
                (0, false) => (input, &mut *x0),
                (_, true) => (if b % 2 == 1 { x0.view() } else { x1.view() }, &mut *out),
                (_, false) if b % 2 == 1 => (x0.view(), &mut *x1),
                _ => (x1.view(), &mut *x0),
            };
            let (c_in, h, w, stride) = if b == 0 { (c_in0, ih, iw, 2) } else { (c_out, oh, ow, 1) };
            if b == 0 {
                let ds = wc.conv(c_in, c_out, 1)?;
                conv(src, ConvShape { h, w, k: 1, stride: 2 }, &ds, dst, false, false, ex);
            } else {
                copy(src, c_out * oh * ow, oh * ow, c_out, dst, ex);
            }
            match cfg.block {
                Block::Basic => {
                    let c1 = wc.conv(c_in, width, 3)?;
                    conv(src, ConvShape { h, w, k: 3, stride }, &c1, t1, false, true, ex);
                    let c2 = wc.conv(width, width, 3)?;
                    conv(t1.view(), ConvShape { h: oh, w: ow, k: 3, stride: 1 }, &c2, dst, true, true, ex);
                }
                Block::Bottleneck => {
                    let c1 = wc.conv(c_in, width, 1)?;
                    conv(src, ConvShape { h, w, k: 1, stride: 1 }, &c1, t1, false, true, ex);
                    let c2 = wc.conv(width, width, 3)?;
                    conv(t1.view(), ConvShape { h, w, k: 3, stride }, &c2, t2, false, true, ex);
                    let c3 = wc.conv(width, c_out, 1)?;
                    conv(t2.view(), ConvShape { h: oh, w: ow, k: 1, stride: 1 }, &c3, dst, true, true, ex);
                }
            }
        }
        // Multi-scale: append the grid of the next scale to this stage's output.
        if s + 1 < cfg.num_scales() {
            let g = grids.get(s + 1).copied().unwrap_or(View { x: &[], mask: &[], bg: &[] });
            concat(g, rc, oh * ow, c_out, out, ex);
        }
    }
    Ok(())
}
