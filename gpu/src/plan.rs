//! The CNN of a config (backbone, FPN, heads; SPEC 6) as a list of GPU operations over named
//! activation buffers. It walks the network exactly as `core/src/nn/{backbone,fpn,head}.rs`
//! do, buffer for buffer (the CPU's arena plan is already planned by lifetime), and takes the
//! layers in the order of `for_each_layer`, so the packed weights line up. Any mismatch of
//! widths with that order is an error, never a silent shift.

use kpbev_core::model::config::{Block, Config, REG_OUTPUTS, STAGES};
use kpbev_core::model::{for_each_layer, LayerKind};
use kpbev_core::nn::conv::out_size;
use kpbev_core::{Error, ModelFault};

/// An activation buffer (f32) of the plan.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Buf {
    /// The rendered grid of scale 0.
    Grid0,
    Stem(usize),
    StageOut(usize),
    T1,
    T2,
    X(usize),
    Level(usize),
    Up,
    Tower(usize),
    Cls,
    Reg,
}

/// Every buffer, in a fixed order (the index of a buffer in [`Plan::sizes`]).
pub const BUFFERS: [Buf; 20] = [
    Buf::Grid0,
    Buf::Stem(0),
    Buf::Stem(1),
    Buf::StageOut(0),
    Buf::StageOut(1),
    Buf::StageOut(2),
    Buf::StageOut(3),
    Buf::T1,
    Buf::T2,
    Buf::X(0),
    Buf::X(1),
    Buf::Level(0),
    Buf::Level(1),
    Buf::Level(2),
    Buf::Level(3),
    Buf::Up,
    Buf::Tower(0),
    Buf::Tower(1),
    Buf::Cls,
    Buf::Reg,
];

impl Buf {
    /// Index into [`BUFFERS`] (every `Buf` the plan uses is listed there).
    pub fn index(self) -> usize {
        BUFFERS.iter().position(|b| *b == self).unwrap_or(0)
    }
}

/// A place in a buffer (offset in f32 elements).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct At {
    pub buf: Buf,
    pub off: usize,
}

fn at(buf: Buf) -> At {
    At { buf, off: 0 }
}

/// One layer's place in the packed stores.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct LayerRef {
    pub w_off: usize,
    pub b_off: usize,
    pub c_in: usize,
    pub c_out: usize,
    pub k: usize,
}

/// One GPU operation.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Op {
    /// `dst (+)= conv(src)`, then ReLU; `h`×`w` is the input size.
    Conv { layer: LayerRef, src: At, dst: At, h: usize, w: usize, stride: usize, accumulate: bool, relu: bool },
    /// `dst [c, 2h, 2w]` = nearest ×2 of `src [c, h, w]`.
    Upsample { src: At, dst: At, c: usize, h: usize, w: usize },
    /// `len` elements copied (the residual of a block after its first).
    Copy { src: At, dst: At, len: usize },
}

impl Op {
    /// A short name for per-dispatch timings.
    pub fn kind(&self) -> &'static str {
        match self {
            Op::Conv { layer, stride: 2, .. } if layer.k == 3 => "conv3x3/s2",
            Op::Conv { layer, stride: 2, .. } if layer.k == 1 => "conv1x1/s2",
            Op::Conv { layer, .. } if layer.k == 3 => "conv3x3",
            Op::Conv { .. } => "conv1x1",
            Op::Upsample { .. } => "upsample",
            Op::Copy { .. } => "copy",
        }
    }

    /// Multiply-adds of a conv (0 for the others).
    pub fn macs(&self) -> u64 {
        match *self {
            Op::Conv { layer, h, w, stride, .. } => {
                let (oh, ow) = (out_size(h, layer.k, stride), out_size(w, layer.k, stride));
                (oh * ow * layer.c_out * layer.c_in * layer.k * layer.k) as u64
            }
            _ => 0,
        }
    }
}

/// Where the rendered grid of scale `i ≥ 1` goes: the tail of the previous stage's output.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct GridSlot {
    pub dst: At,
    pub len: usize,
}

/// The plan: operations in execution order, every buffer's size, and the grid uploads.
#[derive(Clone, Debug)]
pub struct Plan {
    pub ops: Vec<Op>,
    /// Elements of each buffer of [`BUFFERS`] (at least 1, so every buffer can be bound).
    pub sizes: [usize; BUFFERS.len()],
    /// Grid of scale i goes to `grids[i]`.
    pub grids: [Option<GridSlot>; 4],
    /// Classification map `[num_classes, Hh·Wh]` and regression map lengths.
    pub cls_len: usize,
    pub reg_len: usize,
}

fn bad(what: &str) -> Error {
    Error::InvalidModel { fault: ModelFault::BadShape, tensor: kpbev_core::Name::new(what) }
}

/// Hands out the CNN layers (stem onwards) in `for_each_layer` order.
struct Layers {
    list: Vec<LayerRef>,
    next: usize,
}

impl Layers {
    fn new(cfg: &Config) -> Result<Layers, Error> {
        let (mut wo, mut bo) = (0usize, 0usize);
        let mut list = Vec::new();
        for_each_layer(cfg, &mut |l| {
            let k = match l.kind {
                LayerKind::ConvBn { k, .. } => Some(k),
                LayerKind::ConvBias => Some(3),
                _ => None,
            };
            if let Some(k) = k {
                list.push(LayerRef { w_off: wo, b_off: bo, c_in: l.c_in, c_out: l.c_out, k });
            }
            wo += l.weight_len();
            bo += l.bias_len();
            Ok(())
        })?;
        Ok(Layers { list, next: 0 })
    }

    fn conv(&mut self, c_in: usize, c_out: usize, k: usize) -> Result<LayerRef, Error> {
        let l = *self.list.get(self.next).ok_or_else(|| bad("gpu plan: fewer layers than the network"))?;
        if (l.c_in, l.c_out, l.k) != (c_in, c_out, k) {
            return Err(bad("gpu plan: layer widths differ from the layer order"));
        }
        self.next += 1;
        Ok(l)
    }
}

struct Builder {
    ops: Vec<Op>,
    sizes: [usize; BUFFERS.len()],
}

impl Builder {
    fn need(&mut self, a: At, len: usize) {
        if let Some(s) = self.sizes.get_mut(a.buf.index()) {
            *s = (*s).max(a.off + len);
        }
    }

    #[allow(clippy::too_many_arguments)]
    fn conv(&mut self, layer: LayerRef, src: At, dst: At, h: usize, w: usize, stride: usize, acc: bool, relu: bool) {
        let (oh, ow) = (out_size(h, layer.k, stride), out_size(w, layer.k, stride));
        self.need(src, layer.c_in * h * w);
        self.need(dst, layer.c_out * oh * ow);
        self.ops.push(Op::Conv { layer, src, dst, h, w, stride, accumulate: acc, relu });
    }
}

fn dims(cfg: &Config, scale: usize) -> (usize, usize) {
    (cfg.grid.height(scale), cfg.grid.width(scale))
}

/// Plans the CNN of `cfg`.
pub fn plan(cfg: &Config) -> Result<Plan, Error> {
    let mut ls = Layers::new(cfg)?;
    let mut b = Builder { ops: Vec::new(), sizes: [1; BUFFERS.len()] };
    let rc = cfg.render_channels as usize;
    let sc = cfg.stem_channels as usize;
    let mut grids = [None; 4];

    // Stem.
    let (h0, w0) = dims(cfg, 0);
    b.need(at(Buf::Grid0), rc * h0 * w0);
    let mut cur = at(Buf::Grid0);
    for l in 0..cfg.stem_convs as usize {
        let c_in = if l == 0 { rc } else { sc };
        let layer = ls.conv(c_in, sc, 3)?;
        let dst = at(Buf::Stem(l % 2));
        b.conv(layer, cur, dst, h0, w0, 1, false, true);
        cur = dst;
    }

    // Stages.
    for s in 0..STAGES {
        let (ih, iw) = dims(cfg, s);
        let (oh, ow) = dims(cfg, s + 1);
        let c_in0 = cfg.stage_in(s);
        let c_out = cfg.stage_out(s);
        let width = cfg.stage_widths.get(s).copied().unwrap_or(0) as usize;
        let blocks = cfg.stage_blocks.get(s).copied().unwrap_or(0) as usize;
        let out = at(Buf::StageOut(s));
        let input = cur;
        for blk in 0..blocks {
            let last = blk + 1 == blocks;
            let src = if blk == 0 { input } else { at(Buf::X((blk + 1) % 2)) };
            let dst = if last { out } else { at(Buf::X(blk % 2)) };
            let (c_in, h, w, stride) = if blk == 0 { (c_in0, ih, iw, 2) } else { (c_out, oh, ow, 1) };
            if blk == 0 {
                let ds = ls.conv(c_in, c_out, 1)?;
                b.conv(ds, src, dst, h, w, 2, false, false);
            } else {
                b.need(dst, c_out * oh * ow);
                b.ops.push(Op::Copy { src, dst, len: c_out * oh * ow });
            }
            match cfg.block {
                Block::Basic => {
                    let c1 = ls.conv(c_in, width, 3)?;
                    b.conv(c1, src, at(Buf::T1), h, w, stride, false, true);
                    let c2 = ls.conv(width, width, 3)?;
                    b.conv(c2, at(Buf::T1), dst, oh, ow, 1, true, true);
                }
                Block::Bottleneck => {
                    let c1 = ls.conv(c_in, width, 1)?;
                    b.conv(c1, src, at(Buf::T1), h, w, 1, false, true);
                    let c2 = ls.conv(width, width, 3)?;
                    b.conv(c2, at(Buf::T1), at(Buf::T2), h, w, stride, false, true);
                    let c3 = ls.conv(width, c_out, 1)?;
                    b.conv(c3, at(Buf::T2), dst, oh, ow, 1, true, true);
                }
            }
        }
        if s + 1 < cfg.num_scales() {
            let plane = oh * ow;
            let dst = At { buf: Buf::StageOut(s), off: c_out * plane };
            b.need(dst, rc * plane);
            if let Some(g) = grids.get_mut(s + 1) {
                *g = Some(GridSlot { dst, len: rc * plane });
            }
        }
        cur = out;
    }

    // FPN.
    let f = cfg.fpn_channels as usize;
    let hs = cfg.head_stage();
    let top = STAGES - 1;
    let (th, tw) = dims(cfg, top + 1);
    let lat = ls.conv(cfg.stage_out(top), f, 1)?;
    b.conv(lat, at(Buf::StageOut(top)), at(Buf::Level(top)), th, tw, 1, false, false);
    for j in (hs..top).rev() {
        let (ah, aw) = dims(cfg, j + 2);
        let (oh, ow) = dims(cfg, j + 1);
        b.need(at(Buf::Up), f * 4 * ah * aw);
        b.ops.push(Op::Upsample { src: at(Buf::Level(j + 1)), dst: at(Buf::Up), c: f, h: ah, w: aw });
        let up = ls.conv(f, f, 3)?;
        b.conv(up, at(Buf::Up), at(Buf::Level(j)), oh, ow, 1, false, true);
        let lat = ls.conv(cfg.stage_out(j), f, 1)?;
        b.conv(lat, at(Buf::StageOut(j)), at(Buf::Level(j)), oh, ow, 1, true, false);
    }

    // Heads.
    let (hh, hw) = dims(cfg, cfg.head_stride_log2 as usize);
    let plane = hh * hw;
    let hc = cfg.head_channels as usize;
    let x = at(Buf::Level(hs));
    for (g, grp) in cfg.groups().iter().enumerate() {
        let mut src = x;
        let mut c_in = f;
        for t in 0..cfg.head_convs as usize {
            let layer = ls.conv(c_in, hc, 3)?;
            let dst = at(Buf::Tower(t % 2));
            b.conv(layer, src, dst, hh, hw, 1, false, true);
            src = dst;
            c_in = hc;
        }
        let n = grp.num_classes as usize;
        let cls = ls.conv(c_in, n, 3)?;
        b.conv(cls, src, At { buf: Buf::Cls, off: grp.first_class as usize * plane }, hh, hw, 1, false, false);
        let reg = ls.conv(c_in, REG_OUTPUTS, 3)?;
        b.conv(reg, src, At { buf: Buf::Reg, off: g * REG_OUTPUTS * plane }, hh, hw, 1, false, false);
    }
    if ls.next != ls.list.len() {
        return Err(bad("gpu plan: more layers than the network"));
    }
    let cls_len = cfg.num_classes as usize * plane;
    let reg_len = cfg.groups().len() * REG_OUTPUTS * plane;
    b.need(at(Buf::Cls), cls_len);
    b.need(at(Buf::Reg), reg_len);
    grids[0] = Some(GridSlot { dst: at(Buf::Grid0), len: rc * h0 * w0 });
    Ok(Plan { ops: b.ops, sizes: b.sizes, grids, cls_len, reg_len })
}
