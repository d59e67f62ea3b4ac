//! The heads (SPEC 6), one per class group: a tower of 3×3 conv → BN → ReLU, then a 3×3
//! classification conv (logits, one per class of the group) and a 3×3 regression conv
//! (6 standardised outputs per cell).

use crate::error::Error;
use crate::model::config::{Config, REG_OUTPUTS};
use crate::model::weights::WeightCursor;
use crate::nn::backbone::dims;
use crate::nn::conv::{conv2d_par, ConvShape};
use crate::num::Elem;
use crate::par::Fork;

/// Head buffers: tower ping-pong, and the head maps every backend writes.
pub struct HeadBuffers<'b> {
    pub tower: [&'b mut [f32]; 2],
    /// `[num_classes, Hh·Wh]` classification logits, classes in id order.
    pub cls: &'b mut [f32],
    /// `[num_groups · 6, Hh·Wh]` raw (standardised) regression outputs.
    pub reg: &'b mut [f32],
}

/// Runs every head on the FPN output `x` (`[fpn_channels, Hh·Wh]`).
pub fn heads<T: Elem>(
    cfg: &Config,
    x: &[f32],
    wc: &mut WeightCursor<'_, T>,
    buf: &mut HeadBuffers<'_>,
    par: Option<&dyn Fork>,
) -> Result<(), Error> {
    let (hh, hw) = dims(cfg, cfg.head_stride_log2 as usize);
    let plane = hh * hw;
    let shape = ConvShape { h: hh, w: hw, k: 3, stride: 1 };
    let hc = cfg.head_channels as usize;
    let f = cfg.fpn_channels as usize;
    let [ta, tb] = &mut buf.tower;
    for (g, grp) in cfg.groups().iter().enumerate() {
        let mut cur = 0usize; // 0: x, 1: ta, 2: tb
        for t in 0..cfg.head_convs as usize {
            let c_in = if t == 0 { f } else { hc };
            let layer = wc.conv(c_in, hc, 3)?;
            if cur == 1 {
                conv2d_par(ta, shape, &layer, tb, false, true, par);
                cur = 2;
            } else if cur == 2 {
                conv2d_par(tb, shape, &layer, ta, false, true, par);
                cur = 1;
            } else {
                conv2d_par(x, shape, &layer, ta, false, true, par);
                cur = 1;
            }
        }
        let (src, c_in): (&[f32], usize) = match cur {
            1 => (&**ta, hc),
            2 => (&**tb, hc),
            _ => (x, f),
        };
        let n = grp.num_classes as usize;
        let first = grp.first_class as usize;
        let cls = wc.conv(c_in, n, 3)?;
        if let Some(dst) = buf.cls.get_mut(first * plane..(first + n) * plane) {
            conv2d_par(src, shape, &cls, dst, false, false, par);
        }
        let reg = wc.conv(c_in, REG_OUTPUTS, 3)?;
        if let Some(dst) = buf.reg.get_mut(g * REG_OUTPUTS * plane..(g + 1) * REG_OUTPUTS * plane) {
            conv2d_par(src, shape, &reg, dst, false, false, par);
        }
    }
    Ok(())
}
