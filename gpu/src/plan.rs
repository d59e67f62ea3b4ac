//! The CNN of a config (backbone, FPN, heads; SPEC 6) as GPU operations over buffers: a
//! reading of the core's plan (`kpbev_core::plan::Plan`), which alone spells out the network.
//! Each core op becomes a dispatch or a copy on the buffer of its slot; the multi-scale grid
//! concatenations become uploads into the tails of the stage outputs.

use kpbev_core::plan::{Input, Op as CoreOp, Plan as CorePlan, Slot, SLOTS};
use kpbev_core::{Config, Error};

/// An activation buffer (f32) of the plan: the rendered grid of scale 0, or a core slot.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Buf {
    /// The rendered grid of scale 0.
    Grid0,
    /// A slot of the core's plan.
    Slot(Slot),
}

/// Number of buffers: the grid, then every slot.
pub const BUFFERS: usize = 1 + SLOTS;

impl Buf {
    /// Index of the buffer in [`Plan::sizes`]: the grid first, then the slots in `Slot::ALL` order.
    pub fn index(self) -> usize {
        match self {
            Buf::Grid0 => 0,
            Buf::Slot(s) => 1 + s.index(),
        }
    }
}

/// A place in a buffer (offset in f32 elements).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct At {
    pub buf: Buf,
    pub off: usize,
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
    /// `dst (+)= conv(src)`, then ReLU; `h`×`w` is the input size; `macs` its multiply-adds
    /// (the core plan's count).
    Conv {
        layer: LayerRef,
        src: At,
        dst: At,
        h: usize,
        w: usize,
        stride: usize,
        accumulate: bool,
        relu: bool,
        macs: u64,
    },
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
            Op::Conv { macs, .. } => macs,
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
    /// Elements of each buffer, by [`Buf::index`] (at least 1, so every buffer can be bound).
    pub sizes: [usize; BUFFERS],
    /// Grid of scale i goes to `grids[i]`.
    pub grids: [Option<GridSlot>; 4],
    /// Classification map `[num_classes, Hh·Wh]` and regression map lengths.
    pub cls_len: usize,
    pub reg_len: usize,
}

fn at(buf: Buf, off: usize) -> At {
    At { buf, off }
}

/// Plans the CNN of `cfg` for the GPU, from the core's plan.
pub fn plan(cfg: &Config) -> Result<Plan, Error> {
    let core = CorePlan::new(cfg)?;
    let mut sizes = [1usize; BUFFERS];
    let (h0, w0) = kpbev_core::plan::dims(cfg, 0);
    let grid0 = cfg.render_channels as usize * h0 * w0;
    sizes[Buf::Grid0.index()] = grid0.max(1);
    for slot in Slot::ALL {
        if let Some(n) = sizes.get_mut(Buf::Slot(slot).index()) {
            *n = core.slot(slot).len.max(1);
        }
    }
    let mut grids = [None; 4];
    grids[0] = Some(GridSlot { dst: at(Buf::Grid0, 0), len: grid0 });
    let mut ops = Vec::with_capacity(core.ops().len());
    for op in core.ops() {
        match *op {
            CoreOp::Conv(c) => {
                let first =
                    core.layers().get(c.layer).ok_or_else(|| Error::internal("gpu plan: a conv without its layer"))?;
                let src = match c.src {
                    Input::Grid(0) => at(Buf::Grid0, 0),
                    Input::Slot(s) => at(Buf::Slot(s), 0),
                    Input::Grid(_) => return Err(Error::internal("gpu plan: a conv reads a grid of scale > 0")),
                };
                let layer = LayerRef { w_off: first.w_off, b_off: first.b_off, c_in: c.c_in, c_out: c.c_out, k: c.k };
                ops.push(Op::Conv {
                    layer,
                    src,
                    dst: at(Buf::Slot(c.dst), 0),
                    h: c.h,
                    w: c.w,
                    stride: c.stride,
                    accumulate: c.accumulate,
                    relu: c.relu,
                    macs: op.macs(),
                });
            }
            CoreOp::Copy { src, dst, channels, cells } => {
                ops.push(Op::Copy { src: at(Buf::Slot(src), 0), dst: at(Buf::Slot(dst), 0), len: channels * cells });
            }
            CoreOp::Concat { scale, dst, at: channel, channels, cells } => {
                let slot =
                    grids.get_mut(scale as usize).ok_or_else(|| Error::internal("gpu plan: a grid past scale 3"))?;
                *slot = Some(GridSlot { dst: at(Buf::Slot(dst), channel * cells), len: channels * cells });
            }
            CoreOp::Upsample { src, dst, channels, h, w } => {
                ops.push(Op::Upsample { src: at(Buf::Slot(src), 0), dst: at(Buf::Slot(dst), 0), c: channels, h, w });
            }
            CoreOp::Extract { src, from, dst, to, len } => {
                ops.push(Op::Copy { src: at(Buf::Slot(src), from), dst: at(Buf::Slot(dst), to), len });
            }
        }
    }
    let cls_len = core.slot(Slot::Cls).len;
    let reg_len = core.slot(Slot::Reg).len;
    Ok(Plan { ops, sizes, grids, cls_len, reg_len })
}
