//! The network's plan: the one place that spells out its topology (SPEC 4–6). Built once from
//! a [`Config`] into fixed-capacity lists (no heap), and read by everything else:
//! - [`Plan::layers`]: every weighted layer in execution order, with its tensor names, shapes
//!   and place in the packed stores: the model-file check, the packing and the loaders
//!   (`model::weights`), the tensor list of `docs/model-format.md` and the host writers;
//! - [`Plan::ops`]: the CNN (backbone, FPN, heads) as a list of operations over named activation
//!   slots: the CPU executor (`nn::execute`), the wgpu backend, the bench's FLOP count;
//! - [`Plan::slot`]: each slot's largest extent, from which the arena carves the CNN's maps.
//!
//! Behaviour as data: a new layer kind or backbone changes this builder, and every reader
//! follows; nothing else walks the network.

use core::ops::Range;

use crate::error::{prefix, Error, Name};
use crate::model::config::{Block, Config, Renderer, RAW_FEATURES, REG_OUTPUTS, STAGES};

/// Most layers a plan holds: the largest preset (paper-size kppillarsbev-ms on nuScenes) has
/// 104; a config that needs more is `UnsupportedModel`. The plan lives inside the `Detector`
/// value, so this bounds its size (docs/safety.md).
pub const MAX_LAYERS: usize = 160;
/// Most CNN operations a plan holds (the largest preset has 112; same reasoning as [`MAX_LAYERS`]).
pub const MAX_OPS: usize = 160;
/// Most tensors one layer has in a model file: a KPConv layer's kernel points, weight and four
/// BatchNorm tensors (`weights::for_each_tensor`, whose test checks it).
pub const TENSORS_PER_LAYER: usize = 6;

/// What a layer is.
// The fields are named in each variant's doc.
#[allow(missing_docs)]
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum LayerKind {
    /// `k`×`k` conv (no bias) → BatchNorm, folded; stride 1 or 2, padding `k/2`.
    ConvBn { k: usize, stride: usize },
    /// 3×3 conv with a bias and no BatchNorm (the classification and regression outputs).
    ConvBias,
    /// Linear (no bias) → BatchNorm, folded.
    LinearBn,
    /// Rigid KPConv with `kernel_points` points (no bias) → BatchNorm, folded.
    KpConvBn { kernel_points: usize },
}

/// Which layer of the network, by the names of the paper's stages (and of the model file).
// The fields are named in each variant's doc.
#[allow(missing_docs)]
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Part {
    /// `preprocess.{layer}`: a KPConv layer of the point preprocessing (SPEC 3).
    Preprocess { layer: u8 },
    /// `render.{scale}.linear`: the PointPillars renderer (SPEC 4).
    PillarsLinear { scale: u8 },
    /// `render.{scale}.linear1`: the KPBEV renderer's first linear layer (SPEC 5).
    KpbevLinear1 { scale: u8 },
    /// `render.{scale}.kpconv`: the KPBEV renderer's KPConv.
    KpbevKpConv { scale: u8 },
    /// `render.{scale}.linear2`: the KPBEV renderer's second linear layer.
    KpbevLinear2 { scale: u8 },
    /// `backbone.stem.{conv}` (SPEC 6).
    Stem { conv: u8 },
    /// `backbone.stages.{stage}.blocks.{block}.downsample`: the strided 1×1 shortcut of a
    /// stage's first block.
    Downsample { stage: u8, block: u8 },
    /// `backbone.stages.{stage}.blocks.{block}.conv{conv}` (conv 1..=3).
    BlockConv { stage: u8, block: u8, conv: u8 },
    /// `fpn.lateral.{level}`.
    Lateral { level: u8 },
    /// `fpn.up.{level}`.
    Up { level: u8 },
    /// `heads.{group}.tower.{conv}`.
    Tower { group: u8, conv: u8 },
    /// `heads.{group}.cls`.
    Cls { group: u8 },
    /// `heads.{group}.reg`.
    Reg { group: u8 },
}

impl Part {
    /// The tensor-name prefix of the layer in the model file (e.g. `backbone.stem.0`).
    pub fn prefix(&self) -> Name {
        let mut n = Name::EMPTY;
        let num = |n: &mut Name, v: u8| n.push_u32(v as u32);
        match *self {
            Part::Preprocess { layer } => {
                n.push("preprocess.");
                num(&mut n, layer);
            }
            Part::PillarsLinear { scale }
            | Part::KpbevLinear1 { scale }
            | Part::KpbevKpConv { scale }
            | Part::KpbevLinear2 { scale } => {
                n.push("render.");
                num(&mut n, scale);
                n.push(match self {
                    Part::PillarsLinear { .. } => ".linear",
                    Part::KpbevLinear1 { .. } => ".linear1",
                    Part::KpbevKpConv { .. } => ".kpconv",
                    _ => ".linear2",
                });
            }
            Part::Stem { conv } => {
                n.push("backbone.stem.");
                num(&mut n, conv);
            }
            Part::Downsample { stage, block } | Part::BlockConv { stage, block, .. } => {
                n.push("backbone.stages.");
                num(&mut n, stage);
                n.push(".blocks.");
                num(&mut n, block);
                match *self {
                    Part::BlockConv { conv, .. } => {
                        n.push(".conv");
                        num(&mut n, conv);
                    }
                    _ => n.push(".downsample"),
                }
            }
            Part::Lateral { level } => {
                n.push("fpn.lateral.");
                num(&mut n, level);
            }
            Part::Up { level } => {
                n.push("fpn.up.");
                num(&mut n, level);
            }
            Part::Tower { group, conv } => {
                n.push("heads.");
                num(&mut n, group);
                n.push(".tower.");
                num(&mut n, conv);
            }
            Part::Cls { group } | Part::Reg { group } => {
                n.push("heads.");
                num(&mut n, group);
                n.push(if matches!(self, Part::Cls { .. }) { ".cls" } else { ".reg" });
            }
        }
        n
    }
}

/// One weighted layer: which, what, its widths and its place in the packed stores.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Layer {
    /// Which layer (its tensor names).
    pub part: Part,
    /// What it computes.
    pub kind: LayerKind,
    /// Input channels.
    pub c_in: usize,
    /// Output channels.
    pub c_out: usize,
    /// Offset of its weights in the weight store (elements of the model's type).
    pub w_off: usize,
    /// Offset of its bias (then kernel points) in the f32 store.
    pub b_off: usize,
}

impl Layer {
    /// Elements this layer takes in the packed weight store.
    pub fn weight_len(&self) -> usize {
        match self.kind {
            LayerKind::ConvBn { k, .. } => self.c_out * self.c_in * k * k,
            LayerKind::ConvBias => self.c_out * self.c_in * 9,
            LayerKind::LinearBn => self.c_out * self.c_in,
            LayerKind::KpConvBn { kernel_points } => kernel_points * self.c_in * self.c_out,
        }
    }

    /// Elements this layer takes in the f32 store: the (folded) bias, then kernel points.
    pub fn bias_len(&self) -> usize {
        match self.kind {
            LayerKind::KpConvBn { kernel_points } => self.c_out + 2 * kernel_points,
            _ => self.c_out,
        }
    }

    /// Kernel points of a KPConv (0 for the others).
    pub fn kernel_points(&self) -> usize {
        match self.kind {
            LayerKind::KpConvBn { kernel_points } => kernel_points,
            _ => 0,
        }
    }

    /// Side of a conv's window (1 for linear layers and KPConvs).
    pub fn window(&self) -> usize {
        match self.kind {
            LayerKind::ConvBn { k, .. } => k,
            LayerKind::ConvBias => 3,
            _ => 1,
        }
    }

    /// The tensor-name prefix (e.g. `backbone.stem.0`).
    pub fn prefix(&self) -> Name {
        self.part.prefix()
    }
}

/// An activation map the CNN writes (f32, `[channels, cells]`, with its sparse-execution mask
/// and background on the CPU). The arena carves them in [`Slot::ALL`] order.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Slot {
    /// Classification logits `[num_classes, Hh·Wh]`, classes in id order.
    Cls,
    /// Standardised regression outputs `[num_groups · 6, Hh·Wh]`.
    Reg,
    /// Head tower ping-pong (the free one also takes a group's fused cls + reg conv).
    Tower(u8),
    /// Stem ping-pong at scale 0.
    Stem(u8),
    /// Output of backbone stage s (plus the next scale's grid, multi-scale).
    StageOut(u8),
    /// A block's first conv output.
    T1,
    /// A bottleneck block's second conv output.
    T2,
    /// Block outputs inside a stage (ping-pong).
    X(u8),
    /// FPN level j: `[fpn_channels, H_{j+1}·W_{j+1}]`.
    Level(u8),
    /// The FPN's upsampled map.
    Up,
}

/// Number of slots.
pub const SLOTS: usize = 19;

impl Slot {
    /// Every slot, in carving order (the head maps first, so a detector finds them after `detect`).
    pub const ALL: [Slot; SLOTS] = [
        Slot::Cls,
        Slot::Reg,
        Slot::Tower(0),
        Slot::Tower(1),
        Slot::Stem(0),
        Slot::Stem(1),
        Slot::StageOut(0),
        Slot::StageOut(1),
        Slot::StageOut(2),
        Slot::StageOut(3),
        Slot::T1,
        Slot::T2,
        Slot::X(0),
        Slot::X(1),
        Slot::Level(0),
        Slot::Level(1),
        Slot::Level(2),
        Slot::Level(3),
        Slot::Up,
    ];

    /// Index into [`Slot::ALL`]; `SLOTS` (out of range) for a slot the plan never makes.
    pub fn index(self) -> usize {
        match self {
            Slot::Cls => 0,
            Slot::Reg => 1,
            Slot::Tower(i) if i < 2 => 2 + i as usize,
            Slot::Stem(i) if i < 2 => 4 + i as usize,
            Slot::StageOut(s) if (s as usize) < STAGES => 6 + s as usize,
            Slot::T1 => 10,
            Slot::T2 => 11,
            Slot::X(i) if i < 2 => 12 + i as usize,
            Slot::Level(j) if (j as usize) < STAGES => 14 + j as usize,
            Slot::Up => 18,
            _ => SLOTS,
        }
    }
}

/// Where a conv reads from: a rendered grid (the model's storage type, background zero) or a slot.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Input {
    /// The rendered grid of a scale.
    Grid(u8),
    /// An activation slot.
    Slot(Slot),
}

/// A conv operation: `dst (+)= conv(src)`, then optional ReLU. `layers` consecutive layers of
/// the plan from `layer` on, all reading `src`, run as one conv whose output channels are theirs
/// in order (the heads' classification and regression convs: one conv of `n + 6` channels).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ConvOp {
    /// Index of the first layer in [`Plan::layers`].
    pub layer: usize,
    /// How many consecutive layers (1, or 2 for a head's fused cls + reg).
    pub layers: usize,
    /// Input map.
    pub src: Input,
    /// Output slot (written from channel 0).
    pub dst: Slot,
    /// Input channels.
    pub c_in: usize,
    /// Output channels (of all `layers`).
    pub c_out: usize,
    /// Input rows.
    pub h: usize,
    /// Input columns.
    pub w: usize,
    /// Window side (1 or 3); padding `k/2`.
    pub k: usize,
    /// Stride (1 or 2).
    pub stride: usize,
    /// Output cells (`out_h · out_w`).
    pub out_cells: usize,
    /// Add to `dst` (a residual or lateral) instead of overwriting it.
    pub accumulate: bool,
    /// ReLU after the (accumulated) sum.
    pub relu: bool,
}

/// One CNN operation.
// The fields are named in each variant's doc.
#[allow(missing_docs)]
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Op {
    /// A conv.
    Conv(ConvOp),
    /// `dst` = `src`, a whole map of `channels × cells` (values; on the CPU also its mask and
    /// background): the identity shortcut of a residual block.
    Copy { src: Slot, dst: Slot, channels: usize, cells: usize },
    /// The rendered grid of `scale` (`channels × cells`) into channels `at ..` of `dst`: the
    /// multi-scale concatenation after a backbone stage.
    Concat { scale: u8, dst: Slot, at: usize, channels: usize, cells: usize },
    /// `dst [channels, 2h, 2w]` = nearest ×2 upsampling of `src [channels, h, w]` (FPN).
    Upsample { src: Slot, dst: Slot, channels: usize, h: usize, w: usize },
    /// Values only: `len` elements of `src` from element `from` to `dst` at element `to`
    /// (a head group's classification and regression outputs into the head maps).
    Extract { src: Slot, from: usize, dst: Slot, to: usize, len: usize },
}

impl Op {
    /// Multiply-adds of a conv (0 for the others; saturating).
    pub fn macs(&self) -> u64 {
        match self {
            Op::Conv(c) => {
                [c.c_out, c.c_in, c.k, c.k].iter().fold(c.out_cells as u64, |m, &f| m.saturating_mul(f as u64))
            }
            _ => 0,
        }
    }

    /// A short name for per-op timings.
    pub fn kind(&self) -> &'static str {
        match self {
            Op::Conv(c) => match (c.k, c.stride) {
                (3, 2) => "conv3x3/s2",
                (1, 2) => "conv1x1/s2",
                (3, _) => "conv3x3",
                _ => "conv1x1",
            },
            Op::Copy { .. } => "copy",
            Op::Concat { .. } => "concat",
            Op::Upsample { .. } => "upsample",
            Op::Extract { .. } => "extract",
        }
    }
}

/// The largest extent of a slot over the plan: values, cells of the largest plane, and
/// channels (its background vector).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct SlotSize {
    /// f32 values.
    pub len: usize,
    /// Cells of the largest plane it holds (its mask).
    pub cells: usize,
    /// Most channels it holds.
    pub channels: usize,
}

/// The parts of the CNN, as ranges of [`Plan::ops`] (timed apart; the golden test feeds each
/// its reference input).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Section {
    /// Stem and residual stages.
    Backbone,
    /// The feature pyramid.
    Fpn,
    /// The detection heads.
    Heads,
}

/// The plan of one config. See the module docs.
#[derive(Clone, Debug)]
pub struct Plan {
    layers: [Layer; MAX_LAYERS],
    n_layers: usize,
    ops: [Op; MAX_OPS],
    n_ops: usize,
    slots: [SlotSize; SLOTS],
    /// Start of the FPN's and of the heads' ops.
    fpn_at: usize,
    heads_at: usize,
    /// Index of the first CNN layer (the stem's first conv).
    cnn_layer: usize,
    weights: usize,
    biases: usize,
}

const NO_LAYER: Layer =
    Layer { part: Part::Stem { conv: 0 }, kind: LayerKind::LinearBn, c_in: 0, c_out: 0, w_off: 0, b_off: 0 };
const NO_OP: Op = Op::Copy { src: Slot::Cls, dst: Slot::Cls, channels: 0, cells: 0 };

/// What a conv does with its sum: store it or add it to the output, with or without ReLU.
#[derive(Clone, Copy)]
enum Then {
    Store,
    Relu,
    Add,
    AddRelu,
}

fn too_big(what: &str) -> Error {
    Error::UnsupportedModel { what: Name::new(what) }
}

fn add(a: usize, b: usize) -> Result<usize, Error> {
    a.checked_add(b).ok_or_else(Error::overflow)
}

fn mul(a: usize, b: usize) -> Result<usize, Error> {
    a.checked_mul(b).ok_or_else(Error::overflow)
}

impl Plan {
    /// Builds the plan of `cfg`. `InvalidModel { BadConfig }` when `cfg` fails
    /// [`Config::validate`] (a hand-built config reaches here unchecked); `UnsupportedModel`
    /// when it needs more than [`MAX_LAYERS`] layers or [`MAX_OPS`] ops;
    /// `CapacityExceeded { ArenaSize }` when a size overflows `usize`.
    pub fn new(cfg: &Config) -> Result<Plan, Error> {
        cfg.validate()?;
        let mut p = Plan {
            layers: [NO_LAYER; MAX_LAYERS],
            n_layers: 0,
            ops: [NO_OP; MAX_OPS],
            n_ops: 0,
            slots: [SlotSize::default(); SLOTS],
            fpn_at: 0,
            heads_at: 0,
            cnn_layer: 0,
            weights: 0,
            biases: 0,
        };
        p.add_point_layers(cfg)?;
        p.cnn_layer = p.n_layers;
        p.backbone(cfg)?;
        p.fpn_at = p.n_ops;
        p.fpn(cfg)?;
        p.heads_at = p.n_ops;
        p.heads(cfg)?;
        Ok(p)
    }

    /// Every weighted layer, in execution order (the order of the packed stores).
    pub fn layers(&self) -> &[Layer] {
        prefix(&self.layers, self.n_layers, "plan: more layers than its capacity")
    }

    /// The layers of the point stages (preprocessing, renderers), in execution order.
    pub fn point_layers(&self) -> &[Layer] {
        prefix(&self.layers, self.cnn_layer, "plan: more layers than its capacity")
    }

    /// The CNN's operations, in execution order.
    pub fn ops(&self) -> &[Op] {
        prefix(&self.ops, self.n_ops, "plan: more ops than its capacity")
    }

    /// The indices in [`Plan::ops`] of one section of the CNN.
    pub fn section_range(&self, s: Section) -> Range<usize> {
        match s {
            Section::Backbone => 0..self.fpn_at,
            Section::Fpn => self.fpn_at..self.heads_at,
            Section::Heads => self.heads_at..self.n_ops,
        }
    }

    /// The ops of one section of the CNN.
    pub fn section(&self, s: Section) -> &[Op] {
        let r = self.section_range(s);
        let ops = self.ops();
        debug_assert!(r.start <= r.end && r.end <= ops.len(), "plan: a section outside the ops");
        ops.get(r).unwrap_or_default()
    }

    /// The largest extent of `slot` (all zero for a slot this network never uses).
    pub fn slot(&self, slot: Slot) -> SlotSize {
        self.slots.get(slot.index()).copied().unwrap_or_default()
    }

    /// Elements of the packed weight store (the model's type).
    pub fn weight_len(&self) -> usize {
        self.weights
    }

    /// Elements of the packed f32 store (biases, kernel points).
    pub fn bias_len(&self) -> usize {
        self.biases
    }

    /// Multiply-adds of one forward pass of the CNN, every cell computed (saturating).
    pub fn macs(&self) -> u64 {
        self.ops().iter().fold(0u64, |m, op| m.saturating_add(op.macs()))
    }

    fn layer(&mut self, part: Part, kind: LayerKind, c_in: usize, c_out: usize) -> Result<usize, Error> {
        let l = Layer { part, kind, c_in, c_out, w_off: self.weights, b_off: self.biases };
        // Checked here, so that `weight_len` and `bias_len` never overflow later.
        let taps = match kind {
            LayerKind::ConvBn { k, .. } => k * k,
            LayerKind::ConvBias => 9,
            LayerKind::LinearBn => 1,
            LayerKind::KpConvBn { kernel_points } => kernel_points,
        };
        self.weights = add(self.weights, mul(mul(c_out, c_in)?, taps)?)?;
        self.biases = add(self.biases, add(c_out, 2 * l.kernel_points())?)?;
        let i = self.n_layers;
        *self.layers.get_mut(i).ok_or_else(|| too_big("network: more layers than MAX_LAYERS"))? = l;
        self.n_layers += 1;
        Ok(i)
    }

    fn op(&mut self, op: Op) -> Result<(), Error> {
        let slot = self.ops.get_mut(self.n_ops).ok_or_else(|| too_big("network: more ops than MAX_OPS"))?;
        *slot = op;
        self.n_ops += 1;
        Ok(())
    }

    /// Records that `slot` holds `channels` channels from channel `at` over `cells` cells.
    fn need(&mut self, slot: Slot, at: usize, channels: usize, cells: usize) -> Result<(), Error> {
        let end = add(at, channels)?;
        let len = mul(end, cells)?;
        // Every slot a validated config makes is in `Slot::ALL`.
        debug_assert!(slot.index() < SLOTS, "slot {slot:?} is not in Slot::ALL");
        let s = self.slots.get_mut(slot.index()).ok_or_else(|| too_big("network: slot out of range"))?;
        s.len = s.len.max(len);
        s.cells = s.cells.max(cells);
        s.channels = s.channels.max(end);
        Ok(())
    }

    /// A conv op of `layers` (just added; several only for a head's fused cls + reg) from
    /// `src` at `d_in` rows × columns into `dst` at `d_out`.
    fn conv(
        &mut self,
        layers: Range<usize>,
        src: Input,
        dst: Slot,
        d_in: (usize, usize),
        d_out: (usize, usize),
        then: Then,
    ) -> Result<(), Error> {
        let first = *self.layers().get(layers.start).ok_or_else(|| too_big("network: layer out of range"))?;
        let group = self.layers().get(layers.clone()).ok_or_else(|| too_big("network: layer out of range"))?;
        let c_out = group.iter().map(|l| l.c_out).sum::<usize>();
        let stride = match first.kind {
            LayerKind::ConvBn { stride, .. } => stride,
            _ => 1,
        };
        let out_cells = mul(d_out.0, d_out.1)?;
        if let Input::Slot(s) = src {
            self.need(s, 0, first.c_in, mul(d_in.0, d_in.1)?)?;
        }
        self.need(dst, 0, c_out, out_cells)?;
        self.op(Op::Conv(ConvOp {
            layer: layers.start,
            layers: layers.len(),
            src,
            dst,
            c_in: first.c_in,
            c_out,
            h: d_in.0,
            w: d_in.1,
            k: first.window(),
            stride,
            out_cells,
            accumulate: matches!(then, Then::Add | Then::AddRelu),
            relu: matches!(then, Then::Relu | Then::AddRelu),
        }))
    }

    fn add_point_layers(&mut self, cfg: &Config) -> Result<(), Error> {
        let k = cfg.kernel_points as usize;
        let rc = cfg.render_channels as usize;
        if let Some(pre) = cfg.preprocess {
            let mut c_in = RAW_FEATURES;
            for l in 0..pre.layers as u8 {
                self.layer(
                    Part::Preprocess { layer: l },
                    LayerKind::KpConvBn { kernel_points: k },
                    c_in,
                    pre.channels as usize,
                )?;
                c_in = pre.channels as usize;
            }
        }
        let cp = cfg.point_channels();
        for i in 0..cfg.num_scales() as u8 {
            match cfg.renderer {
                Renderer::PointPillars => {
                    self.layer(Part::PillarsLinear { scale: i }, LayerKind::LinearBn, cp + 4, rc)?;
                }
                Renderer::Kpbev => {
                    self.layer(Part::KpbevLinear1 { scale: i }, LayerKind::LinearBn, cp + 7, rc)?;
                    self.layer(Part::KpbevKpConv { scale: i }, LayerKind::KpConvBn { kernel_points: k }, rc, rc)?;
                    self.layer(Part::KpbevLinear2 { scale: i }, LayerKind::LinearBn, rc, rc)?;
                }
            }
        }
        Ok(())
    }

    /// The stem at scale 0, then four residual stages, each starting with a stride-2 block;
    /// multi-scale models append the next scale's grid to each stage's output (SPEC 6).
    fn backbone(&mut self, cfg: &Config) -> Result<(), Error> {
        let rc = cfg.render_channels as usize;
        let sc = cfg.stem_channels as usize;
        let d0 = dims(cfg, 0);
        let mut cur = Input::Grid(0);
        for l in 0..cfg.stem_convs as u8 {
            let c_in = if l == 0 { rc } else { sc };
            let i = self.layer(Part::Stem { conv: l }, LayerKind::ConvBn { k: 3, stride: 1 }, c_in, sc)?;
            let dst = Slot::Stem(l % 2);
            self.conv(i..i + 1, cur, dst, d0, d0, Then::Relu)?;
            cur = Input::Slot(dst);
        }
        for s in 0..STAGES {
            let st = s as u8;
            let (din, dout) = (dims(cfg, s), dims(cfg, s + 1));
            let c_out = cfg.stage_out(s);
            let width = cfg.stage_widths.get(s).copied().unwrap_or(0) as usize;
            let blocks = cfg.stage_blocks.get(s).copied().unwrap_or(0) as usize;
            let out = Slot::StageOut(st);
            let input = cur;
            for b in 0..blocks {
                let bk = b as u8;
                let src = if b == 0 { input } else { Input::Slot(Slot::X(((b + 1) % 2) as u8)) };
                let dst = if b + 1 == blocks { out } else { Slot::X((b % 2) as u8) };
                let (c_in, d, stride) = if b == 0 { (cfg.stage_in(s), din, 2) } else { (c_out, dout, 1) };
                if b == 0 {
                    let ds = self.layer(
                        Part::Downsample { stage: st, block: bk },
                        LayerKind::ConvBn { k: 1, stride: 2 },
                        c_in,
                        c_out,
                    )?;
                    self.conv(ds..ds + 1, src, dst, d, dout, Then::Store)?;
                } else if let Input::Slot(from) = src {
                    let cells = mul(dout.0, dout.1)?;
                    self.need(from, 0, c_out, cells)?;
                    self.need(dst, 0, c_out, cells)?;
                    self.op(Op::Copy { src: from, dst, channels: c_out, cells })?;
                }
                let conv = |n: u8| Part::BlockConv { stage: st, block: bk, conv: n };
                match cfg.block {
                    Block::Basic => {
                        let c1 = self.layer(conv(1), LayerKind::ConvBn { k: 3, stride }, c_in, width)?;
                        self.conv(c1..c1 + 1, src, Slot::T1, d, dout, Then::Relu)?;
                        let c2 = self.layer(conv(2), LayerKind::ConvBn { k: 3, stride: 1 }, width, width)?;
                        self.conv(c2..c2 + 1, Input::Slot(Slot::T1), dst, dout, dout, Then::AddRelu)?;
                    }
                    Block::Bottleneck => {
                        let c1 = self.layer(conv(1), LayerKind::ConvBn { k: 1, stride: 1 }, c_in, width)?;
                        self.conv(c1..c1 + 1, src, Slot::T1, d, d, Then::Relu)?;
                        let c2 = self.layer(conv(2), LayerKind::ConvBn { k: 3, stride }, width, width)?;
                        self.conv(c2..c2 + 1, Input::Slot(Slot::T1), Slot::T2, d, dout, Then::Relu)?;
                        let c3 = self.layer(conv(3), LayerKind::ConvBn { k: 1, stride: 1 }, width, c_out)?;
                        self.conv(c3..c3 + 1, Input::Slot(Slot::T2), dst, dout, dout, Then::AddRelu)?;
                    }
                }
            }
            if s + 1 < cfg.num_scales() {
                let cells = mul(dout.0, dout.1)?;
                self.need(out, c_out, rc, cells)?;
                self.op(Op::Concat { scale: st + 1, dst: out, at: c_out, channels: rc, cells })?;
            }
            cur = Input::Slot(out);
        }
        Ok(())
    }

    /// Top-down from stage 4 with 1×1 laterals; each step up is ×2 upsampling, a 3×3 conv,
    /// and the lateral of the level below added, down to the head stride (SPEC 6).
    fn fpn(&mut self, cfg: &Config) -> Result<(), Error> {
        let f = cfg.fpn_channels as usize;
        let top = STAGES - 1;
        let lat = self.layer(
            Part::Lateral { level: top as u8 },
            LayerKind::ConvBn { k: 1, stride: 1 },
            cfg.stage_out(top),
            f,
        )?;
        let d = dims(cfg, top + 1);
        self.conv(lat..lat + 1, Input::Slot(Slot::StageOut(top as u8)), Slot::Level(top as u8), d, d, Then::Store)?;
        for j in (cfg.head_stage()..top).rev() {
            let (above, here) = (dims(cfg, j + 2), dims(cfg, j + 1));
            let lv = j as u8;
            self.need(Slot::Level(lv + 1), 0, f, mul(above.0, above.1)?)?;
            self.need(Slot::Up, 0, f, mul(here.0, here.1)?)?;
            self.op(Op::Upsample { src: Slot::Level(lv + 1), dst: Slot::Up, channels: f, h: above.0, w: above.1 })?;
            let up = self.layer(Part::Up { level: lv }, LayerKind::ConvBn { k: 3, stride: 1 }, f, f)?;
            self.conv(up..up + 1, Input::Slot(Slot::Up), Slot::Level(lv), here, here, Then::Relu)?;
            let lat =
                self.layer(Part::Lateral { level: lv }, LayerKind::ConvBn { k: 1, stride: 1 }, cfg.stage_out(j), f)?;
            self.conv(lat..lat + 1, Input::Slot(Slot::StageOut(lv)), Slot::Level(lv), here, here, Then::Add)?;
        }
        Ok(())
    }

    /// One head per class group: a tower of 3×3 convs, then the classification and regression
    /// convs, run as one conv of `n + 6` channels into the free tower slot and extracted into
    /// the head maps (SPEC 6).
    fn heads(&mut self, cfg: &Config) -> Result<(), Error> {
        let d = dims(cfg, cfg.head_stride_log2 as usize);
        let plane = mul(d.0, d.1)?;
        let (f, hc) = (cfg.fpn_channels as usize, cfg.head_channels as usize);
        let x = Input::Slot(Slot::Level(cfg.head_stage() as u8));
        for (g, grp) in cfg.groups().iter().enumerate() {
            let gi = g as u8;
            let mut src = x;
            let mut c_in = f;
            for t in 0..cfg.head_convs as u8 {
                let l =
                    self.layer(Part::Tower { group: gi, conv: t }, LayerKind::ConvBn { k: 3, stride: 1 }, c_in, hc)?;
                let dst = Slot::Tower(t % 2);
                self.conv(l..l + 1, src, dst, d, d, Then::Relu)?;
                src = Input::Slot(dst);
                c_in = hc;
            }
            let free = match src {
                Input::Slot(Slot::Tower(0)) => Slot::Tower(1),
                _ => Slot::Tower(0),
            };
            let n = grp.num_classes as usize;
            let cls = self.layer(Part::Cls { group: gi }, LayerKind::ConvBias, c_in, n)?;
            self.layer(Part::Reg { group: gi }, LayerKind::ConvBias, c_in, REG_OUTPUTS)?;
            self.conv(cls..cls + 2, src, free, d, d, Then::Store)?;
            let first = grp.first_class as usize;
            self.need(Slot::Cls, first, n, plane)?;
            self.op(Op::Extract { src: free, from: 0, dst: Slot::Cls, to: mul(first, plane)?, len: mul(n, plane)? })?;
            self.need(Slot::Reg, g * REG_OUTPUTS, REG_OUTPUTS, plane)?;
            self.op(Op::Extract {
                src: free,
                from: mul(n, plane)?,
                dst: Slot::Reg,
                to: mul(g * REG_OUTPUTS, plane)?,
                len: mul(REG_OUTPUTS, plane)?,
            })?;
        }
        // Every class and group has a place in the head maps, even a network without them.
        self.need(Slot::Cls, 0, cfg.num_classes as usize, plane)?;
        self.need(Slot::Reg, 0, cfg.groups().len() * REG_OUTPUTS, plane)
    }
}

/// Rows and columns of the plane at scale `s` (cell `2^s · s0`).
pub fn dims(cfg: &Config, s: usize) -> (usize, usize) {
    (cfg.grid.height(s), cfg.grid.width(s))
}

#[cfg(test)]
mod tests {
    extern crate std;
    use super::*;
    use crate::model::config::{GridKind, Preset, Size};
    use std::string::String;
    use std::vec::Vec;

    fn every_config() -> impl Iterator<Item = Config> {
        Preset::ALL.into_iter().flat_map(|p| {
            [Size::Paper, Size::Compact]
                .into_iter()
                .flat_map(move |s| [GridKind::Nuscenes, GridKind::Astyx].map(|g| Config::preset(p, g, s)))
        })
    }

    #[test]
    fn slots_are_listed_in_index_order_head_maps_first() {
        for (i, s) in Slot::ALL.iter().enumerate() {
            assert_eq!(s.index(), i);
        }
        assert_eq!((Slot::Cls.index(), Slot::Reg.index()), (0, 1));
    }

    #[test]
    fn layers_tile_the_packed_stores_in_order() {
        for cfg in every_config() {
            let p = Plan::new(&cfg).unwrap();
            let (mut w, mut b) = (0, 0);
            for l in p.layers() {
                assert_eq!((l.w_off, l.b_off), (w, b), "{:?}", l.part);
                w += l.weight_len();
                b += l.bias_len();
            }
            assert_eq!((p.weight_len(), p.bias_len()), (w, b));
        }
    }

    /// The CNN ops use every CNN layer exactly once, in layer order, and read only slots that an
    /// earlier op wrote (or a grid): the order of the weights and of the execution agree.
    #[test]
    fn ops_consume_the_cnn_layers_in_order_and_read_only_written_slots() {
        for cfg in every_config() {
            let p = Plan::new(&cfg).unwrap();
            let mut next = p.point_layers().len();
            let mut written = [false; SLOTS];
            let read_ok = |s: Slot, w: &[bool; SLOTS]| assert!(w[s.index()], "{s:?} read before written");
            for op in p.ops() {
                match *op {
                    Op::Conv(c) => {
                        assert_eq!(c.layer, next);
                        next += c.layers;
                        if let Input::Slot(s) = c.src {
                            read_ok(s, &written);
                        }
                        if c.accumulate {
                            read_ok(c.dst, &written);
                        }
                        written[c.dst.index()] = true;
                    }
                    Op::Copy { src, dst, .. } | Op::Upsample { src, dst, .. } | Op::Extract { src, dst, .. } => {
                        read_ok(src, &written);
                        written[dst.index()] = true;
                    }
                    Op::Concat { dst, .. } => read_ok(dst, &written),
                }
            }
            assert_eq!(next, p.layers().len(), "{:?}: layers left over", cfg.preset);
            let sections: usize =
                [Section::Backbone, Section::Fpn, Section::Heads].map(|s| p.section(s).len()).iter().sum();
            assert_eq!(sections, p.ops().len());
        }
    }

    #[test]
    fn names_follow_the_model_format() {
        let cfg = Config::preset(Preset::KpPillarsBevMs, GridKind::Astyx, Size::Compact);
        let p = Plan::new(&cfg).unwrap();
        let names: Vec<String> = p.layers().iter().map(|l| String::from(l.prefix().as_str())).collect();
        for want in [
            "preprocess.0",
            "render.3.linear1",
            "render.3.kpconv",
            "render.3.linear2",
            "backbone.stem.0",
            "backbone.stages.0.blocks.0.downsample",
            "backbone.stages.3.blocks.0.conv2",
            "fpn.lateral.3",
            "fpn.up.1",
            "heads.0.tower.1",
            "heads.0.cls",
            "heads.0.reg",
        ] {
            assert!(names.iter().any(|n| n == want), "{want} missing from {names:?}");
        }
        assert_eq!(names.first().map(String::as_str), Some("preprocess.0"));
        assert_eq!(names.last().map(String::as_str), Some("heads.0.reg"));
    }

    /// The largest preset fits the plan's capacities with room to spare, and a config past
    /// them is refused as unsupported, not truncated.
    #[test]
    fn capacities_hold_every_preset_and_refuse_more() {
        let most = every_config().map(|c| Plan::new(&c).unwrap()).map(|p| (p.layers().len(), p.ops().len()));
        let (layers, ops) = most.fold((0, 0), |a, b| (a.0.max(b.0), a.1.max(b.1)));
        assert!(layers <= MAX_LAYERS * 3 / 4 && ops <= MAX_OPS * 3 / 4, "{layers} layers, {ops} ops");
        let mut big = Config::preset(Preset::KpPillarsBevMs, GridKind::Nuscenes, Size::Paper);
        big.stage_blocks = [16; STAGES];
        assert!(matches!(Plan::new(&big), Err(Error::UnsupportedModel { .. })));
    }

    #[test]
    fn macs_count_every_conv_once() {
        let cfg = Config::preset(Preset::PointPillarsSs, GridKind::Astyx, Size::Compact);
        let p = Plan::new(&cfg).unwrap();
        let (h, w) = dims(&cfg, 0);
        let first = p.ops().first().map(Op::macs).unwrap();
        // The stem's first conv: 3×3, render → stem channels, every cell of scale 0.
        assert_eq!(first, (h * w * 9 * cfg.render_channels as usize * cfg.stem_channels as usize) as u64);
        assert!(p.macs() > first);
    }
}
