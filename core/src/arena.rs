//! The memory plan: every buffer's size from the config and capacities, carved from the
//! caller's arena in one fixed order. The same carving code runs "dry" to compute
//! [`arena_bytes`], so the size and the layout cannot disagree.
//!
//! Layout: `[persistent | frame grids | phase]`. Persistent: sweep rings, packed weights.
//! The phase region is shared by lifetime: the point stages (aggregation → rendering) use it
//! first, then the CNN (backbone → FPN → heads → decoding) reuses it; only the rendered grids
//! live across both. Every region is padded to 64 bytes and the arena is aligned to 64 inside
//! the caller's slice, so `arena_bytes` includes 63 bytes of slack and works at any address.

use bytemuck::Pod;

use crate::error::{Capacity, Error};
use crate::frame::sweeps::{META_WORDS, POINT_FLOATS, SENSOR_WORDS};
use crate::grid::hash::slots_for;
use crate::model::config::{Config, MAX_DETECTIONS_LIMIT, MAX_SCALES, RAW_FEATURES, REG_OUTPUTS, STAGES};
use crate::model::weights::{weight_sizes, WeightDtype};
use crate::nn::backbone::BackboneBuffers;
use crate::nn::fpn::FpnBuffers;
use crate::nn::head::HeadBuffers;
use crate::nn::sparse::Map;
use crate::point::scratch::Scratch;
use crate::post::decode::DecodeBuffers;

/// Alignment of every region.
pub const ALIGN: usize = 64;

/// What the caller fixes at init.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[repr(C)]
pub struct Capacities {
    /// Sensors, with ids `0 .. max_sensors`.
    pub max_sensors: u32,
    /// Sweeps kept per sensor (SPEC 1: 5).
    pub sweeps_per_sensor: u32,
    /// Most points one `push_sweep` may carry.
    pub max_points_per_sweep: u32,
    /// Most boxes one `detect` returns (1 ..= 500); `detect`'s output slice must be this long.
    pub max_detections: u32,
}

/// Every size the plan needs, derived once from config and capacities with checked arithmetic.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Sizes {
    pub sensors: usize,
    pub rings: usize,
    pub per_sweep: usize,
    pub max_detections: usize,
    /// Most points of a frame: sensors × sweeps × points per sweep.
    pub points: usize,
    pub point_channels: usize,
    pub pre_channels: usize,
    pub anchors: [usize; MAX_SCALES],
    pub grid_len: [usize; MAX_SCALES],
    /// Cells of the plane at each scale 0 ..= 4 (scales past the model's: 0).
    pub cells: [usize; STAGES + 1],
    /// Background entries each map keeps: its most channels.
    pub map_channels: usize,
    pub index_slots: usize,
    pub max_neighbors: usize,
    pub acc_len: usize,
    pub weights: usize,
    pub biases: usize,
    pub f16: bool,
    pub kpbev: bool,
    pub render_channels: usize,
    pub stem_len: usize,
    pub stage_len: [usize; STAGES],
    pub t1_len: usize,
    pub t2_len: usize,
    pub x_len: usize,
    pub level_len: [usize; STAGES],
    pub up_len: usize,
    pub tower_len: usize,
    pub cls_len: usize,
    pub reg_len: usize,
    /// Cells of the head maps.
    pub head_cells: usize,
    pub cand_len: usize,
    pub top_k: usize,
    /// Bytes of the phase region: the larger of the two phases.
    pub phase_bytes: usize,
    /// Bytes of the whole plan, without the alignment slack.
    pub total: usize,
}

fn mul(a: usize, b: usize) -> Result<usize, Error> {
    a.checked_mul(b).ok_or_else(Error::overflow)
}

fn add(a: usize, b: usize) -> Result<usize, Error> {
    a.checked_add(b).ok_or_else(Error::overflow)
}

impl Sizes {
    /// Checks the capacities and derives every size.
    pub fn new(cfg: &Config, caps: &Capacities, dtype: WeightDtype) -> Result<Sizes, Error> {
        let zero = |capacity, v: u32| Err(Error::CapacityExceeded { capacity, limit: 0, requested: v as u64 });
        if caps.max_sensors == 0 {
            return zero(Capacity::Sensors, 0);
        }
        if caps.sweeps_per_sensor == 0 {
            return zero(Capacity::SweepsPerSensor, 0);
        }
        if caps.max_points_per_sweep == 0 {
            return zero(Capacity::PointsPerSweep, 0);
        }
        if caps.max_detections == 0 || caps.max_detections > MAX_DETECTIONS_LIMIT {
            return Err(Error::CapacityExceeded {
                capacity: Capacity::Detections,
                limit: MAX_DETECTIONS_LIMIT as u64,
                requested: caps.max_detections as u64,
            });
        }
        let sensors = caps.max_sensors as usize;
        let rings = caps.sweeps_per_sensor as usize;
        let per_sweep = caps.max_points_per_sweep as usize;
        let points = mul(mul(sensors, rings)?, per_sweep)?;
        if points > u32::MAX as usize / 2 {
            return Err(Error::overflow());
        }
        let rc = cfg.render_channels as usize;
        let g = &cfg.grid;
        let mut anchors = [0; MAX_SCALES];
        let mut grid_len = [0; MAX_SCALES];
        for i in 0..cfg.num_scales() {
            let cells = mul(g.width(i), g.height(i))?;
            anchors[i] = points.min(cells);
            grid_len[i] = mul(rc, cells)?;
        }
        let pre_channels = cfg.preprocess.map_or(0, |p| p.channels as usize);
        let k = cfg.kernel_points as usize;
        let c_in_max = rc.max(pre_channels).max(RAW_FEATURES);
        let acc_len = add(mul(k, c_in_max)?, c_in_max)?;
        let ws = weight_sizes(cfg)?;

        let plane = |s: usize| mul(g.width(s), g.height(s));
        let mut cells = [0; STAGES + 1];
        for (s, c) in cells.iter_mut().enumerate() {
            *c = plane(s)?;
        }
        let stem_len = mul(cfg.stem_channels as usize, plane(0)?)?;
        let mut stage_len = [0; STAGES];
        let (mut t1_len, mut t2_len, mut x_len) = (0, 0, 0);
        for (s, len) in stage_len.iter_mut().enumerate() {
            let concat = if s + 1 < cfg.num_scales() { rc } else { 0 };
            *len = mul(cfg.stage_out(s) + concat, plane(s + 1)?)?;
            let w = cfg.stage_widths[s] as usize;
            t1_len = t1_len.max(mul(w, plane(s)?)?);
            t2_len = t2_len.max(mul(w, plane(s + 1)?)?);
            x_len = x_len.max(mul(cfg.stage_out(s), plane(s + 1)?)?);
        }
        let f = cfg.fpn_channels as usize;
        let mut level_len = [0; STAGES];
        let mut up_len = 0;
        for (j, l) in level_len.iter_mut().enumerate().skip(cfg.head_stage()) {
            *l = mul(f, plane(j + 1)?)?;
            up_len = up_len.max(*l);
        }
        let hp = plane(cfg.head_stride_log2 as usize)?;
        // A tower buffer also takes a group's fused classification + regression conv.
        let head_out = cfg.groups().iter().map(|g| g.num_classes as usize + REG_OUTPUTS).max().unwrap_or(0);
        let tower_len = mul((cfg.head_channels as usize).max(head_out), hp)?;
        let cls_len = mul(cfg.num_classes as usize, hp)?;
        let reg_len = mul(cfg.num_groups as usize * REG_OUTPUTS, hp)?;
        let widest = (0..STAGES).map(|s| (cfg.stage_out(s) + rc).max(cfg.stage_widths[s] as usize)).max();
        let map_channels = [
            widest.unwrap_or(0),
            cfg.stem_channels as usize,
            f,
            cfg.head_channels as usize,
            head_out,
            cfg.num_classes as usize,
            cfg.num_groups as usize * REG_OUTPUTS,
        ]
        .into_iter()
        .max()
        .unwrap_or(0);
        let mut s = Sizes {
            sensors,
            rings,
            per_sweep,
            max_detections: caps.max_detections as usize,
            points,
            point_channels: cfg.point_channels(),
            pre_channels,
            anchors,
            grid_len,
            cells,
            map_channels,
            index_slots: slots_for(points),
            max_neighbors: cfg.max_neighbors as usize,
            acc_len,
            weights: ws.weights,
            biases: ws.biases,
            f16: dtype == WeightDtype::F16,
            kpbev: cfg.renderer == crate::model::config::Renderer::Kpbev,
            render_channels: rc,
            stem_len,
            stage_len,
            t1_len,
            t2_len,
            x_len,
            level_len,
            up_len,
            tower_len,
            cls_len,
            reg_len,
            head_cells: hp,
            cand_len: cls_len,
            top_k: cfg.pre_nms_top_k as usize,
            phase_bytes: 0,
            total: 0,
        };
        let a = if s.f16 { point_phase_bytes::<half::f16>(&s)? } else { point_phase_bytes::<f32>(&s)? };
        let mut c = Carver::dry();
        carve_cnn(&mut c, &s)?;
        s.phase_bytes = a.max(c.used());
        let mut c = Carver::dry();
        if s.f16 {
            carve_persistent::<half::f16>(&mut c, &s)?;
        } else {
            carve_persistent::<f32>(&mut c, &s)?;
        }
        s.total = c.used();
        Ok(s)
    }

    /// Bytes the caller must provide: the plan plus alignment slack.
    pub fn arena_bytes(&self) -> Result<usize, Error> {
        add(self.total, ALIGN - 1)
    }
}

/// Cuts typed, 64-byte aligned regions off the front of a byte slice, or (dry) only counts them.
pub struct Carver<'b> {
    rest: Option<&'b mut [u8]>,
    used: usize,
}

impl<'b> Carver<'b> {
    /// Counts sizes only; every `take` returns an empty slice.
    pub fn dry() -> Carver<'b> {
        Carver { rest: None, used: 0 }
    }

    /// Carves from `buf`, whose start must be 64-byte aligned.
    pub fn new(buf: &'b mut [u8]) -> Carver<'b> {
        Carver { rest: Some(buf), used: 0 }
    }

    /// Bytes taken so far, padding included.
    pub fn used(&self) -> usize {
        self.used
    }

    /// The next region of `n` elements of `T`.
    pub fn take<T: Pod>(&mut self, n: usize) -> Result<&'b mut [T], Error> {
        let bytes = mul(n, core::mem::size_of::<T>())?;
        let padded = add(bytes, ALIGN - 1)? / ALIGN * ALIGN;
        self.used = add(self.used, padded)?;
        let Some(rest) = self.rest.take() else { return Ok(&mut []) };
        if rest.len() < padded {
            return Err(Error::ArenaTooSmall { needed: self.used, given: self.used - padded + rest.len() });
        }
        let (head, tail) = rest.split_at_mut(padded);
        self.rest = Some(tail);
        let region = head.get_mut(..bytes).unwrap_or(&mut []);
        if region.is_empty() {
            return Ok(&mut []);
        }
        bytemuck::try_cast_slice_mut(region).map_err(|_| Error::ArenaTooSmall { needed: self.used, given: 0 })
    }
}

/// Aligns the caller's arena to [`ALIGN`]: the offset of the first aligned byte.
pub fn align_offset(arena: &[u8]) -> usize {
    let addr = arena.as_ptr() as usize;
    (ALIGN - addr % ALIGN) % ALIGN
}

/// The regions that live as long as the detector, and the phase region.
pub struct Persistent<'b, T> {
    pub meta: &'b mut [u64],
    pub sensors: &'b mut [u64],
    pub points: &'b mut [f32],
    pub weights: &'b mut [T],
    pub biases: &'b mut [f32],
    pub grids: [&'b mut [T]; MAX_SCALES],
    /// Per scale, one byte per cell: nonzero where the grid may be nonzero (sparse execution).
    pub grid_mask: [&'b mut [u8]; MAX_SCALES],
    pub phase: &'b mut [u8],
}

/// Carves the persistent regions (same order every time). The `T` regions (weights, grids)
/// are sized by the model's precision, so a caller that only needs the sweep rings may pass
/// `T = u8` and gets the same layout.
pub fn carve_persistent<'b, T: Pod>(c: &mut Carver<'b>, s: &Sizes) -> Result<Persistent<'b, T>, Error> {
    let slots = mul(s.sensors, s.rings)?;
    let elem = if s.f16 { 2 } else { 4 };
    let typed = |c: &mut Carver<'b>, n: usize| -> Result<&'b mut [T], Error> {
        let raw = c.take::<u8>(mul(n, elem)?)?;
        if raw.is_empty() {
            return Ok(&mut []);
        }
        bytemuck::try_cast_slice_mut(raw).map_err(|_| Error::ArenaTooSmall { needed: 0, given: 0 })
    };
    let meta = c.take(mul(slots, META_WORDS)?)?;
    let sensors = c.take(mul(s.sensors, SENSOR_WORDS)?)?;
    let points = c.take(mul(mul(slots, s.per_sweep)?, POINT_FLOATS)?)?;
    let weights = typed(c, s.weights)?;
    let biases = c.take(s.biases)?;
    let grids =
        [typed(c, s.grid_len[0])?, typed(c, s.grid_len[1])?, typed(c, s.grid_len[2])?, typed(c, s.grid_len[3])?];
    let cells = |i: usize| if s.grid_len[i] > 0 { s.cells[i] } else { 0 };
    let grid_mask = [c.take(cells(0))?, c.take(cells(1))?, c.take(cells(2))?, c.take(cells(3))?];
    let phase = c.take(s.phase_bytes)?;
    Ok(Persistent { meta, sensors, points, weights, biases, grids, grid_mask, phase })
}

/// Buffers of the point stages: aggregation, preprocessing, anchors, renderers.
pub struct PointPhase<'b, T> {
    pub pos: &'b mut [f32],
    pub feat: &'b mut [T],
    pub point_anchor: &'b mut [u32],
    pub idx_keys: &'b mut [u64],
    pub idx_vals: &'b mut [u32],
    pub idx_start: &'b mut [u32],
    pub idx_fill: &'b mut [u32],
    pub idx_bucket: &'b mut [u32],
    pub idx_order: &'b mut [u32],
    pub ping: &'b mut [T],
    pub pong: &'b mut [T],
    pub tab_keys: &'b mut [u64],
    pub tab_vals: &'b mut [u32],
    pub anchor_cell: &'b mut [u32],
    pub anchor_count: &'b mut [u32],
    pub anchor_centroid: &'b mut [f32],
    pub point_feat: &'b mut [T],
    pub anchor_feat: &'b mut [T],
    /// The point loops' scratch: the calling thread's, and the second half's when they run on
    /// two threads.
    pub scratch: [Scratch<'b, T>; 2],
}

/// Carves the point-stage buffers from the phase region.
pub fn carve_points<'b, T: Pod>(c: &mut Carver<'b>, s: &Sizes) -> Result<PointPhase<'b, T>, Error> {
    let n = s.points;
    let rc = s.render_channels;
    let a0 = s.anchors[0];
    let slots = slots_for(a0);
    Ok(PointPhase {
        pos: c.take(mul(2, n)?)?,
        feat: c.take(mul(n, s.point_channels)?)?,
        point_anchor: c.take(n)?,
        idx_keys: c.take(s.index_slots)?,
        idx_vals: c.take(s.index_slots)?,
        idx_start: c.take(add(n, 1)?)?,
        idx_fill: c.take(n)?,
        idx_bucket: c.take(n)?,
        idx_order: c.take(n)?,
        ping: c.take(mul(n, s.pre_channels)?)?,
        pong: c.take(mul(n, s.pre_channels)?)?,
        tab_keys: c.take(slots)?,
        tab_vals: c.take(slots)?,
        anchor_cell: c.take(a0)?,
        anchor_count: c.take(a0)?,
        anchor_centroid: c.take(mul(2, a0)?)?,
        point_feat: c.take(if s.kpbev { mul(n, rc)? } else { 0 })?,
        anchor_feat: c.take(mul(a0, rc)?)?,
        scratch: [scratch(c, s)?, scratch(c, s)?],
    })
}

/// One thread's scratch of the point loops.
fn scratch<'b, T: Pod>(c: &mut Carver<'b>, s: &Sizes) -> Result<Scratch<'b, T>, Error> {
    Ok(Scratch {
        input: c.take(add(s.point_channels, 7)?.max(s.render_channels))?,
        out: c.take(s.render_channels)?,
        cand: c.take(s.points)?,
        nb: c.take(s.max_neighbors)?,
        acc: c.take(s.acc_len)?,
        kp_out: c.take(s.render_channels)?,
    })
}

fn point_phase_bytes<T: Pod>(s: &Sizes) -> Result<usize, Error> {
    let mut c = Carver::dry();
    carve_points::<T>(&mut c, s)?;
    Ok(c.used())
}

/// Buffers of the CNN stages and decoding.
pub struct CnnPhase<'b> {
    pub backbone: BackboneBuffers<'b>,
    pub fpn: FpnBuffers<'b>,
    pub head: HeadBuffers<'b>,
    pub decode: DecodeBuffers<'b>,
}

/// A map of `len` values over `cells` cells, with its mask and background.
fn map<'b>(c: &mut Carver<'b>, s: &Sizes, len: usize, cells: usize) -> Result<Map<'b>, Error> {
    let cells = if len > 0 { cells } else { 0 };
    Ok(Map { x: c.take(len)?, mask: c.take(cells)?, bg: c.take(if len > 0 { s.map_channels } else { 0 })? })
}

/// Carves the CNN buffers from the phase region. The head maps come first after the backbone
/// buffers' fixed order, so `Detector::head_maps` can find them after `detect`.
pub fn carve_cnn<'b>(c: &mut Carver<'b>, s: &Sizes) -> Result<CnnPhase<'b>, Error> {
    let n = &s.cells;
    let hc = s.head_cells;
    let head = HeadBuffers {
        cls: map(c, s, s.cls_len, hc)?,
        reg: map(c, s, s.reg_len, hc)?,
        tower: [map(c, s, s.tower_len, hc)?, map(c, s, s.tower_len, hc)?],
    };
    let backbone = BackboneBuffers {
        stem: [map(c, s, s.stem_len, n[0])?, map(c, s, s.stem_len, n[0])?],
        stage_out: [
            map(c, s, s.stage_len[0], n[1])?,
            map(c, s, s.stage_len[1], n[2])?,
            map(c, s, s.stage_len[2], n[3])?,
            map(c, s, s.stage_len[3], n[4])?,
        ],
        // t1 holds a stride-1 bottleneck conv's output at a stage's input scale (0 at most).
        t1: map(c, s, s.t1_len, n[0])?,
        t2: map(c, s, s.t2_len, n[1])?,
        x: [map(c, s, s.x_len, n[1])?, map(c, s, s.x_len, n[1])?],
    };
    let fpn = FpnBuffers {
        level: [
            map(c, s, s.level_len[0], n[1])?,
            map(c, s, s.level_len[1], n[2])?,
            map(c, s, s.level_len[2], n[3])?,
            map(c, s, s.level_len[3], n[4])?,
        ],
        up: map(c, s, s.up_len, n[1])?,
    };
    let decode =
        DecodeBuffers { keys: c.take(s.cand_len)?, boxes: c.take(mul(s.top_k, 5)?)?, keep: c.take(s.max_detections)? };
    Ok(CnnPhase { backbone, fpn, head, decode })
}
