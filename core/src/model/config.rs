//! The network configuration carried in the model file's `kpbev.config` metadata (JSON), and
//! the eight presets of SPEC 10. A `Config` is plain data of fixed size: parsing it allocates
//! nothing and copies class names into fixed buffers, so the model bytes may be freed later.

use crate::error::{Error, ModelFault, Name};

/// Most scales a model may render (SPEC 2: one or four).
pub const MAX_SCALES: usize = 4;
/// Residual stages of the backbone (SPEC 6).
pub const STAGES: usize = 4;
/// Most class groups (heads).
pub const MAX_GROUPS: usize = 8;
/// Most classes over all groups.
pub const MAX_CLASSES: usize = 16;
/// Most kernel points of one KPConv.
pub const MAX_KERNEL_POINTS: usize = 32;
/// Point features before normalisation: `[x, y, v_r, rcs, dt]` (SPEC 1).
pub const RAW_FEATURES: usize = 5;
/// Regression outputs per head cell: `[cos θ, sin θ, dx, dy, log w, log l]` (SPEC 6).
pub const REG_OUTPUTS: usize = 6;
/// The model-file format version this build writes and reads.
pub const FORMAT_VERSION: u32 = 1;
/// The nuScenes limit on boxes per sample (SPEC 7).
pub const MAX_DETECTIONS_LIMIT: u32 = 500;
/// Most blocks in one backbone stage, and most head tower convs.
pub const MAX_BLOCKS: usize = 16;
/// Widest layer (channels) the core accepts.
pub const MAX_CHANNELS: u32 = 1024;

/// How the points of a scale become a BEV grid (SPEC 5).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Renderer {
    /// PointPillars: per-point Linear → BN → ReLU, max over the cell.
    PointPillars,
    /// KPBEV: per-point Linear, KPConv at every anchor, Linear.
    Kpbev,
}

/// Residual unit of the backbone (SPEC 6).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Block {
    /// Two 3×3 convs (ResNet-18 style), output width = stage width.
    Basic,
    /// 1×1 → 3×3 → 1×1 (expansion 4), output width = 4 × stage width (the paper's preset).
    Bottleneck,
}

/// The grid extent and base cell (SPEC 2).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Grid {
    /// Extent along x (m, ego frame): `x_min .. x_max`.
    pub x_min: f32,
    /// See `x_min`.
    pub x_max: f32,
    /// Extent along y (m): `y_min .. y_max`.
    pub y_min: f32,
    /// See `y_min`.
    pub y_max: f32,
    /// Base cell size `s0` in metres.
    pub cell: f32,
}

impl Grid {
    /// Columns (x) at scale `i` (cell `2^i·s0`); 0 for a scale past the word size.
    pub fn width(&self, scale: usize) -> usize {
        shr(cells(self.x_max - self.x_min, self.cell), scale)
    }
    /// Rows (y) at scale `i`; 0 for a scale past the word size.
    pub fn height(&self, scale: usize) -> usize {
        shr(cells(self.y_max - self.y_min, self.cell), scale)
    }
    /// Cell size at scale `i` in metres.
    pub fn cell_at(&self, scale: usize) -> f32 {
        self.cell * pow2(scale)
    }
}

/// `n >> scale`, 0 where the shift is as wide as the word or wider (no overflow panic).
fn shr(n: usize, scale: usize) -> usize {
    u32::try_from(scale).ok().and_then(|s| n.checked_shr(s)).unwrap_or(0)
}

/// `2^scale` as an f32 (∞ from scale 32 on, where no grid has cells left).
fn pow2(scale: usize) -> f32 {
    u32::try_from(scale).ok().and_then(|s| 1u32.checked_shl(s)).map_or(f32::INFINITY, |v| v as f32)
}

fn cells(extent: f32, cell: f32) -> usize {
    libm::roundf(extent / cell) as usize
}

/// The optional KPConv preprocessing (SPEC 4).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Preprocess {
    /// KPConv layers (3 in the paper).
    pub layers: u32,
    /// Output channels of each (64).
    pub channels: u32,
    /// Neighbourhood radius ρ (m).
    pub rho: f32,
    /// Kernel-point influence radius ρ_k (m).
    pub rho_k: f32,
}

/// One head: a contiguous range of class ids.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Group {
    /// The first class id of the head.
    pub first_class: u32,
    /// Its classes: `first_class .. first_class + num_classes`.
    pub num_classes: u32,
    /// Regression statistics: target = (raw − mean) / std was trained; decode undoes it.
    pub reg_mean: [f32; REG_OUTPUTS],
    /// See `reg_mean`.
    pub reg_std: [f32; REG_OUTPUTS],
}

/// Everything the model file says about the network, parsed and validated.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Config {
    /// The preset's name (SPEC 10), e.g. `kppillarsbev-ms`.
    pub preset: Name,
    /// Extent and base cell.
    pub grid: Grid,
    /// 1 (single-scale) or 4 (multi-scale).
    pub scales: u32,
    /// PointPillars or KPBEV.
    pub renderer: Renderer,
    /// Channels of every renderer output (64 in the paper).
    pub render_channels: u32,
    /// KPBEV radius ρ_0 and kernel influence ρ_k,0 at scale 0; scale i uses 2^i times both.
    pub kpbev_rho: f32,
    /// See `kpbev_rho`.
    pub kpbev_rho_k: f32,
    /// The KPConv preprocessing, if any.
    pub preprocess: Option<Preprocess>,
    /// Kernel points K of every KPConv.
    pub kernel_points: u32,
    /// Neighbour cap of every radius search: the nearest ones, ties by lower index.
    pub max_neighbors: u32,
    /// Normalisation of the raw point features `(x, y, RCS, v_r, Δt)`: `(f − mean) / std`.
    pub feature_mean: [f32; RAW_FEATURES],
    /// See `feature_mean`.
    pub feature_std: [f32; RAW_FEATURES],
    /// Sweeps older than `t_ref − max_age_us` or newer than `t_ref + max_lead_us` are left out.
    pub max_age_us: u64,
    /// See `max_age_us`.
    pub max_lead_us: u64,
    /// BatchNorm's ε (folded at init).
    pub bn_eps: f32,
    /// Basic or bottleneck residual blocks.
    pub block: Block,
    /// 3×3 convs of the stem at scale 0.
    pub stem_convs: u32,
    /// Their output channels.
    pub stem_channels: u32,
    /// Residual blocks of each stage.
    pub stage_blocks: [u32; STAGES],
    /// Inner width of each stage's blocks (a bottleneck's output is 4×).
    pub stage_widths: [u32; STAGES],
    /// Channels of every FPN level.
    pub fpn_channels: u32,
    /// log2 of the head stride in base cells (1..=4; 2 = 4·s0).
    pub head_stride_log2: u32,
    /// Channels of each head's tower convs.
    pub head_channels: u32,
    /// 3×3 convs in each head's tower.
    pub head_convs: u32,
    /// Heads (class groups) in use: `groups[..num_groups]`.
    pub num_groups: u32,
    /// The heads.
    pub groups: [Group; MAX_GROUPS],
    /// Classes in use: `class_names[..num_classes]`.
    pub num_classes: u32,
    /// The class names, by id.
    pub class_names: [Name; MAX_CLASSES],
    /// Candidates need `sigmoid(logit) ≥ score_threshold` (SPEC 7).
    pub score_threshold: f32,
    /// NMS drops a box overlapping a better one of its class by more than this BEV IoU.
    pub nms_iou: f32,
    /// Candidates kept for decoding and NMS, best first.
    pub pre_nms_top_k: u32,
}

/// The eight systems of SPEC 10.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Preset {
    /// PointPillars renderer, one scale.
    PointPillarsSs,
    /// PointPillars renderer, four scales.
    PointPillarsMs,
    /// KPConv preprocessing + PointPillars, one scale.
    KpPillarsSs,
    /// KPConv preprocessing + PointPillars, four scales.
    KpPillarsMs,
    /// KPBEV renderer, one scale.
    KpbevSs,
    /// KPBEV renderer, four scales.
    KpbevMs,
    /// KPConv preprocessing + KPBEV, one scale.
    KpPillarsBevSs,
    /// KPConv preprocessing + KPBEV, four scales (the paper's best).
    KpPillarsBevMs,
}

impl Preset {
    /// All eight, in the order of the paper's table.
    pub const ALL: [Preset; 8] = [
        Preset::PointPillarsSs,
        Preset::PointPillarsMs,
        Preset::KpPillarsSs,
        Preset::KpPillarsMs,
        Preset::KpbevSs,
        Preset::KpbevMs,
        Preset::KpPillarsBevSs,
        Preset::KpPillarsBevMs,
    ];

    /// The preset's name, e.g. `kppillarsbev-ms`.
    pub fn name(self) -> &'static str {
        match self {
            Preset::PointPillarsSs => "pointpillars-ss",
            Preset::PointPillarsMs => "pointpillars-ms",
            Preset::KpPillarsSs => "kppillars-ss",
            Preset::KpPillarsMs => "kppillars-ms",
            Preset::KpbevSs => "kpbev-ss",
            Preset::KpbevMs => "kpbev-ms",
            Preset::KpPillarsBevSs => "kppillarsbev-ss",
            Preset::KpPillarsBevMs => "kppillarsbev-ms",
        }
    }

    /// Looks a preset up by name.
    pub fn from_name(name: &str) -> Option<Preset> {
        Preset::ALL.iter().copied().find(|p| p.name() == name)
    }

    fn multi_scale(self) -> bool {
        matches!(self, Preset::PointPillarsMs | Preset::KpPillarsMs | Preset::KpbevMs | Preset::KpPillarsBevMs)
    }
    fn preprocess(self) -> bool {
        matches!(self, Preset::KpPillarsSs | Preset::KpPillarsMs | Preset::KpPillarsBevSs | Preset::KpPillarsBevMs)
    }
    fn renderer(self) -> Renderer {
        match self {
            Preset::KpbevSs | Preset::KpbevMs | Preset::KpPillarsBevSs | Preset::KpPillarsBevMs => Renderer::Kpbev,
            _ => Renderer::PointPillars,
        }
    }
    /// ρ_k,0 of the KPBEV renderer: 0.6 m for KPBEV, 1 m for KPPillarsBEV (SPEC 10).
    fn kpbev_rho_k(self) -> f32 {
        match self {
            Preset::KpPillarsBevSs | Preset::KpPillarsBevMs => 1.0,
            _ => 0.6,
        }
    }
}

/// Which grid of SPEC 2 a preset is built on.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum GridKind {
    /// −60..60 m both ways, 0.5 m: 240 × 240.
    Nuscenes,
    /// x 0..96 m, y −48..48 m, 0.5 m: 192 × 192.
    Astyx,
}

/// The backbone size of a preset.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Size {
    /// The paper's PIXOR-like backbone: bottlenecks [3, 6, 6, 3], widths [24, 48, 64, 96].
    Paper,
    /// Basic blocks [1, 1, 1, 1], widths [32, 48, 64, 96], a 2-conv 64-channel head: for
    /// CPU training, tests and small targets.
    Compact,
}

impl Config {
    /// The config of a preset on a grid (SPEC 10), with identity statistics.
    pub fn preset(preset: Preset, grid: GridKind, size: Size) -> Config {
        let (grid, groups, names): (Grid, &[u32], &[&str]) = match grid {
            GridKind::Nuscenes => (
                Grid { x_min: -60.0, x_max: 60.0, y_min: -60.0, y_max: 60.0, cell: 0.5 },
                &[1, 4, 3, 2],
                &[
                    "car",
                    "truck",
                    "bus",
                    "trailer",
                    "construction_vehicle",
                    "pedestrian",
                    "bicycle",
                    "motorcycle",
                    "barrier",
                    "traffic_cone",
                ],
            ),
            GridKind::Astyx => (Grid { x_min: 0.0, x_max: 96.0, y_min: -48.0, y_max: 48.0, cell: 0.5 }, &[1], &["car"]),
        };
        let mut cfg = Config {
            preset: Name::new(preset.name()),
            grid,
            scales: if preset.multi_scale() { 4 } else { 1 },
            renderer: preset.renderer(),
            render_channels: 64,
            kpbev_rho: 2.5 * preset.kpbev_rho_k(),
            kpbev_rho_k: preset.kpbev_rho_k(),
            preprocess: if preset.preprocess() {
                Some(Preprocess { layers: 3, channels: 64, rho: 2.5, rho_k: 1.0 })
            } else {
                None
            },
            kernel_points: 15,
            max_neighbors: 64,
            feature_mean: [0.0; RAW_FEATURES],
            feature_std: [1.0; RAW_FEATURES],
            max_age_us: 500_000,
            max_lead_us: 100_000,
            bn_eps: 1e-3,
            block: Block::Bottleneck,
            stem_convs: 2,
            stem_channels: 32,
            stage_blocks: [3, 6, 6, 3],
            stage_widths: [24, 48, 64, 96],
            fpn_channels: 128,
            head_stride_log2: 2,
            head_channels: 96,
            head_convs: 4,
            num_groups: 0,
            groups: [Group {
                first_class: 0,
                num_classes: 0,
                reg_mean: [0.0; REG_OUTPUTS],
                reg_std: [1.0; REG_OUTPUTS],
            }; MAX_GROUPS],
            num_classes: 0,
            class_names: [Name::EMPTY; MAX_CLASSES],
            score_threshold: 0.05,
            nms_iou: 0.1,
            pre_nms_top_k: 1000,
        };
        if size == Size::Compact {
            cfg.block = Block::Basic;
            cfg.stem_convs = 1;
            cfg.stem_channels = 32;
            cfg.stage_blocks = [1, 1, 1, 1];
            cfg.stage_widths = [32, 48, 64, 96];
            cfg.fpn_channels = 64;
            cfg.head_channels = 64;
            cfg.head_convs = 2;
        }
        let mut class = 0u32;
        for (g, &n) in groups.iter().enumerate() {
            if let Some(slot) = cfg.groups.get_mut(g) {
                slot.first_class = class;
                slot.num_classes = n;
            }
            class += n;
        }
        cfg.num_groups = groups.len() as u32;
        for (i, n) in names.iter().enumerate() {
            if let Some(slot) = cfg.class_names.get_mut(i) {
                *slot = Name::new(n);
            }
        }
        cfg.num_classes = names.len() as u32;
        cfg
    }

    /// Number of scales as a `usize`.
    pub fn num_scales(&self) -> usize {
        self.scales as usize
    }

    /// The active class groups.
    pub fn groups(&self) -> &[Group] {
        self.groups.get(..self.num_groups as usize).unwrap_or(&[])
    }

    /// The name of class `id`.
    pub fn class_name(&self, id: u32) -> Option<&str> {
        if id >= self.num_classes {
            return None;
        }
        self.class_names.get(id as usize).map(|n| n.as_str())
    }

    /// Channels of the per-point features that reach the renderers: 5, or 5 + preprocess.
    pub fn point_channels(&self) -> usize {
        RAW_FEATURES + self.preprocess.map_or(0, |p| p.channels as usize)
    }

    /// Output channels of backbone stage `s` (0-based).
    pub fn stage_out(&self, s: usize) -> usize {
        let w = self.stage_widths.get(s).copied().unwrap_or(0) as usize;
        match self.block {
            Block::Basic => w,
            Block::Bottleneck => w.saturating_mul(4),
        }
    }

    /// Input channels of backbone stage `s`: the stem, or the previous stage, plus the
    /// rendered grid at that scale when multi-scale.
    pub fn stage_in(&self, s: usize) -> usize {
        if s == 0 {
            self.stem_channels as usize
        } else if s < self.num_scales() {
            self.stage_out(s - 1) + self.render_channels as usize
        } else {
            self.stage_out(s - 1)
        }
    }

    /// The backbone stage whose output is at the head stride (0-based).
    pub fn head_stage(&self) -> usize {
        (self.head_stride_log2 as usize).saturating_sub(1)
    }

    /// The KPBEV radius ρ_i and influence ρ_k,i at scale `i` (adaptive radius, SPEC 5).
    pub fn kpbev_radius(&self, scale: usize) -> (f32, f32) {
        let f = pow2(scale);
        (self.kpbev_rho * f, self.kpbev_rho_k * f)
    }

    /// Checks every invariant the kernels rely on, so the hot path runs check-free.
    pub fn validate(&self) -> Result<(), Error> {
        let bad = |field: &str| Err(Error::model(ModelFault::BadConfig, field));
        let g = &self.grid;
        let finite = [g.x_min, g.x_max, g.y_min, g.y_max, g.cell].iter().all(|v| v.is_finite());
        if !finite || g.cell <= 0.0 || g.x_max <= g.x_min || g.y_max <= g.y_min {
            return bad("grid");
        }
        let block = 16.0 * g.cell;
        for extent in [g.x_max - g.x_min, g.y_max - g.y_min] {
            let n = extent / block;
            if libm::fabsf(n - libm::roundf(n)) > 1e-4 || n < 1.0 {
                return bad("grid: extent not divisible by 16·cell");
            }
            if extent / g.cell > 8192.0 {
                return Err(Error::unsupported("grid larger than 8192 cells a side"));
            }
        }
        if self.scales != 1 && self.scales != 4 {
            return bad("scales");
        }
        let ch_ok = |c: u32| (1..=MAX_CHANNELS).contains(&c);
        if !ch_ok(self.render_channels) {
            return bad("render_channels");
        }
        if self.kernel_points == 0 || self.kernel_points as usize > MAX_KERNEL_POINTS {
            return bad("kernel_points");
        }
        if self.max_neighbors == 0 || self.max_neighbors > 4096 {
            return bad("max_neighbors");
        }
        let pos = |v: f32| v.is_finite() && v > 0.0;
        // A KPConv influence radius: its reciprocal (the kernels' `1 / ρ_k`) finite too, and
        // finite at the coarsest scale (the adaptive radius doubles a scale).
        let influence = |v: f32| pos(v) && pos(1.0 / v) && pos(v * pow2(MAX_SCALES - 1));
        if self.renderer == Renderer::Kpbev && !(pos(self.kpbev_rho) && influence(self.kpbev_rho_k)) {
            return bad("kpbev_rho");
        }
        if let Some(p) = self.preprocess {
            if p.layers == 0 || p.layers > 8 || !ch_ok(p.channels) || !pos(p.rho) || !influence(p.rho_k) {
                return bad("preprocess");
            }
        }
        if self.feature_mean.iter().any(|v| !v.is_finite()) || !self.feature_std.iter().all(|&v| pos(v)) {
            return bad("feature_mean/feature_std");
        }
        if !(pos(self.bn_eps)) {
            return bad("bn_eps");
        }
        if self.stem_convs == 0 || self.stem_convs > 4 || !ch_ok(self.stem_channels) {
            return bad("backbone.stem");
        }
        for s in 0..STAGES {
            let n = self.stage_blocks.get(s).copied().unwrap_or(0);
            let w = self.stage_widths.get(s).copied().unwrap_or(0);
            if n == 0 || n as usize > MAX_BLOCKS || !ch_ok(w) || self.stage_out(s) as u32 > MAX_CHANNELS {
                return bad("backbone.blocks/widths");
            }
        }
        if !ch_ok(self.fpn_channels) || !(1..=4).contains(&self.head_stride_log2) {
            return bad("fpn");
        }
        if !ch_ok(self.head_channels) || self.head_convs as usize > MAX_BLOCKS {
            return bad("head");
        }
        if self.num_groups == 0 || self.num_groups as usize > MAX_GROUPS {
            return bad("groups");
        }
        if self.num_classes == 0 || self.num_classes as usize > MAX_CLASSES {
            return bad("classes");
        }
        let mut next = 0;
        for grp in self.groups() {
            if grp.first_class != next || grp.num_classes == 0 {
                return bad("groups");
            }
            let Some(n) = next.checked_add(grp.num_classes) else { return bad("groups") };
            next = n;
            if grp.reg_mean.iter().any(|v| !v.is_finite()) || !grp.reg_std.iter().all(|&v| pos(v)) {
                return bad("reg_mean/reg_std");
            }
        }
        if next != self.num_classes {
            return bad("groups");
        }
        if !(self.score_threshold.is_finite() && (0.0..=1.0).contains(&self.score_threshold)) {
            return bad("score_threshold");
        }
        if !(self.nms_iou.is_finite() && (0.0..=1.0).contains(&self.nms_iou)) {
            return bad("nms_iou");
        }
        if self.pre_nms_top_k == 0 || self.pre_nms_top_k > 100_000 {
            return bad("pre_nms_top_k");
        }
        Ok(())
    }
}
