//! The heads (SPEC 6), one per class group: a tower of 3×3 conv → BN → ReLU, then a 3×3
//! classification conv (logits, one per class of the group) and a 3×3 regression conv
//! (6 standardised outputs per cell).

use crate::error::Error;
use crate::model::config::{Config, REG_OUTPUTS};
use crate::model::weights::WeightCursor;
use crate::nn::backbone::dims;
use crate::nn::conv::ConvShape;
use crate::nn::sparse::{conv, Exec, Map, View};
use crate::num::Elem;

/// Head maps: tower ping-pong, and the head maps every backend writes.
pub struct HeadBuffers<'b> {
    /// Each `[max(head_channels, n + 6), Hh·Wh]` for the largest group's `n` classes: the free
    /// one also takes a group's fused classification + regression output.
    pub tower: [Map<'b>; 2],
    /// `[num_classes, Hh·Wh]` classification logits, classes in id order.
    pub cls: Map<'b>,
    /// `[num_groups · 6, Hh·Wh]` raw (standardised) regression outputs.
    pub reg: Map<'b>,
}

/// Runs every head on the FPN output `x` (`[fpn_channels, Hh·Wh]`).
pub fn heads<T: Elem>(
    cfg: &Config,
    x: View<'_>,
    wc: &mut WeightCursor<'_, T>,
    buf: &mut HeadBuffers<'_>,
    ex: Exec<'_>,
) -> Result<(), Error> {
    let (hh, hw) = dims(cfg, cfg.head_stride_log2 as usize);
    let plane = hh * hw;
    let shape = ConvShape { h: hh, w: hw, k: 3, stride: 1 };
    let hc = cfg.head_channels as usize;
    let f = cfg.fpn_channels as usize;
    for (g, grp) in cfg.groups().iter().enumerate() {
        let [ta, tb] = &mut buf.tower;
        let mut cur = 0usize; // 0: x, 1: ta, 2: tb
        for t in 0..cfg.head_convs as usize {
            let c_in = if t == 0 { f } else { hc };
            let layer = wc.conv(c_in, hc, 3)?;
            if cur == 1 {
                conv(ta.view(), shape, &layer, tb, false, true, ex);
                cur = 2;
            } else if cur == 2 {
                conv(tb.view(), shape, &layer, ta, false, true, ex);
                cur = 1;
            } else {
                conv(x, shape, &layer, ta, false, true, ex);
                cur = 1;
            }
        }
        let n = grp.num_classes as usize;
        let first = grp.first_class as usize;
        // The classification and regression convs read the same map and their weights are
        // consecutive: one conv of n + 6 channels into the free tower buffer, then copied out
        // (one block of the fast kernel instead of two thin convs).
        let [ta, tb] = &mut buf.tower;
        let (src, c_in, free) = match cur {
            1 => (ta.view(), hc, tb),
            2 => (tb.view(), hc, ta),
            _ => (x, f, ta),
        };
        let both = n + REG_OUTPUTS;
        let layer = wc.conv(c_in, both, 3)?;
        conv(src, shape, &layer, free, false, false, ex);
        let (c, r) = (free.x.get(..n * plane), free.x.get(n * plane..both * plane));
        if let (Some(d), Some(v)) = (buf.cls.x.get_mut(first * plane..(first + n) * plane), c) {
            d.copy_from_slice(v);
        }
        if let (Some(d), Some(v)) = (buf.reg.x.get_mut(g * REG_OUTPUTS * plane..(g + 1) * REG_OUTPUTS * plane), r) {
            d.copy_from_slice(v);
        }
    }
    Ok(())
}
