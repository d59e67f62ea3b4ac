//! The memory plan: every buffer's size from the config, the network's [`Plan`] and the
//! capacities, carved from the caller's arena in one fixed order. The same carving code runs
//! "dry" to compute [`arena_bytes`], so the size and the layout cannot disagree.
//!
//! Layout: `[persistent | marks | pool]`. Persistent: sweep rings, packed weights, the grids'
//! occupancy masks. Marks: each CNN slot's mask and background (small). The pool holds what a
//! frame works on, shared by lifetime (`pool.rs`): the point stages' scratch, the rendered
//! grids, every interval of every CNN slot, the head maps and decoding's scratch, each placed
//! so that buffers alive at one step never overlap. Every region is padded to 64 bytes and the
//! arena is aligned to 64 inside the caller's slice, so `arena_bytes` includes 63 bytes of
//! slack and works at any address.

use bytemuck::Pod;

use crate::error::{Capacity, Error};
use crate::frame::sweeps::{META_WORDS, POINT_FLOATS, SENSOR_WORDS};
use crate::grid::hash::slots_for;
use crate::grid::neighbors::IndexBuffers;
use crate::model::config::{Config, MAX_DETECTIONS_LIMIT, MAX_SCALES, RAW_FEATURES, STAGES};
use crate::model::plan::{Plan, Slot, SlotSize, SLOTS};
use crate::model::weights::WeightDtype;
use crate::nn::maps::Marks;
use crate::point::scratch::Scratch;
use crate::pool::{cast, Extents, Placement, Sharing};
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
    /// Most boxes one `detect` returns (1 ..= [`MAX_DETECTIONS_LIMIT`]); `detect`'s output slice
    /// must be this long.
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
    pub index_slots: usize,
    pub max_neighbors: usize,
    pub acc_len: usize,
    pub weights: usize,
    pub biases: usize,
    pub f16: bool,
    pub kpbev: bool,
    pub render_channels: usize,
    /// The CNN's slots, in [`Slot::ALL`] order: their largest extents (the marks' sizes).
    pub slots: [SlotSize; SLOTS],
    /// Cells of the head maps.
    pub head_cells: usize,
    pub cand_len: usize,
    pub top_k: usize,
    /// Where a frame's buffers lie in the pool.
    pub place: Placement,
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
    /// Checks the capacities and derives every size (`plan` is `cfg`'s).
    pub fn new(cfg: &Config, plan: &Plan, caps: &Capacities, dtype: WeightDtype) -> Result<Sizes, Error> {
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

        let plane = |s: usize| mul(g.width(s), g.height(s));
        let mut cells = [0; STAGES + 1];
        for (s, c) in cells.iter_mut().enumerate() {
            *c = plane(s)?;
        }
        let mut slots = [SlotSize::default(); SLOTS];
        for (size, slot) in slots.iter_mut().zip(Slot::ALL) {
            *size = plan.slot(slot);
        }
        let hp = plane(cfg.head_stride_log2 as usize)?;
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
            index_slots: slots_for(points),
            max_neighbors: cfg.max_neighbors as usize,
            acc_len,
            weights: plan.weight_len(),
            biases: plan.bias_len(),
            f16: dtype == WeightDtype::F16,
            kpbev: cfg.renderer == crate::model::config::Renderer::Kpbev,
            render_channels: rc,
            slots,
            head_cells: hp,
            cand_len: mul(cfg.num_classes as usize, hp)?,
            top_k: cfg.pre_nms_top_k as usize,
            place: Placement::EMPTY,
            total: 0,
        };
        s.place = Placement::new(plan, &extents(&s)?, Sharing::Lifetimes)?;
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

/// The bytes of the pool's buffers that are not CNN slots.
fn extents(s: &Sizes) -> Result<Extents, Error> {
    let points = if s.f16 { point_phase_bytes::<half::f16>(s)? } else { point_phase_bytes::<f32>(s)? };
    let elem = if s.f16 { 2 } else { 4 };
    let mut grids = [0; MAX_SCALES];
    for (g, &len) in grids.iter_mut().zip(s.grid_len.iter()) {
        *g = mul(len, elem)?;
    }
    let mut c = Carver::dry();
    carve_decode(&mut c, s)?;
    let head = |slot: Slot| mul(s.slots.get(slot.index()).map_or(0, |z| z.len), 4);
    Ok(Extents { points, grids, decode: c.used(), heads: [head(Slot::Cls)?, head(Slot::Reg)?] })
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
        let region = head.get_mut(..bytes).ok_or_else(|| Error::internal("arena: padding shorter than its region"))?;
        if region.is_empty() {
            return Ok(&mut []);
        }
        // Every region starts 64-byte aligned and holds whole elements: a failed cast is a bug.
        bytemuck::try_cast_slice_mut(region).map_err(|_| Error::internal("arena: a region is misaligned"))
    }
}

/// Aligns the caller's arena to [`ALIGN`]: the offset of the first aligned byte.
pub fn align_offset(arena: &[u8]) -> usize {
    let addr = arena.as_ptr() as usize;
    (ALIGN - addr % ALIGN) % ALIGN
}

/// The regions that live as long as the detector, the slots' marks, and the pool.
pub struct Persistent<'b, T> {
    pub meta: &'b mut [u64],
    pub sensors: &'b mut [u64],
    pub points: &'b mut [f32],
    pub weights: &'b mut [T],
    pub biases: &'b mut [f32],
    /// Per scale, one byte per cell: nonzero where the grid may be nonzero (sparse execution).
    pub grid_mask: [&'b mut [u8]; MAX_SCALES],
    /// Each CNN slot's mask and background, in [`Slot::ALL`] order.
    pub marks: [Marks<'b>; SLOTS],
    /// The frame's buffers, placed by `Sizes::place`.
    pub pool: &'b mut [u8],
}

/// Carves the persistent regions (same order every time). The `T` region (weights) is sized
/// by the model's precision, so a caller that only needs the sweep rings may pass `T = u8`
/// and gets the same layout.
pub fn carve_persistent<'b, T: Pod>(c: &mut Carver<'b>, s: &Sizes) -> Result<Persistent<'b, T>, Error> {
    let slots = mul(s.sensors, s.rings)?;
    let elem = if s.f16 { 2 } else { 4 };
    let typed = |c: &mut Carver<'b>, n: usize| -> Result<&'b mut [T], Error> { cast(c.take::<u8>(mul(n, elem)?)?) };
    let meta = c.take(mul(slots, META_WORDS)?)?;
    let sensors = c.take(mul(s.sensors, SENSOR_WORDS)?)?;
    let points = c.take(mul(mul(slots, s.per_sweep)?, POINT_FLOATS)?)?;
    let weights = typed(c, s.weights)?;
    let biases = c.take(s.biases)?;
    let cells = |i: usize| if s.grid_len[i] > 0 { s.cells[i] } else { 0 };
    let grid_mask = [c.take(cells(0))?, c.take(cells(1))?, c.take(cells(2))?, c.take(cells(3))?];
    let marks = carve_marks(c, &s.slots)?;
    let pool = c.take(s.place.pool_bytes())?;
    Ok(Persistent { meta, sensors, points, weights, biases, grid_mask, marks, pool })
}

/// Buffers of the point stages: aggregation, preprocessing, anchors, renderers.
pub struct PointPhase<'b, T> {
    pub pos: &'b mut [f32],
    pub feat: &'b mut [T],
    pub point_anchor: &'b mut [u32],
    /// The radius index's scratch (preprocessing's, then each KPBEV renderer's).
    pub index: IndexBuffers<'b>,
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

/// Carves the point-stage buffers from their buffer of the pool.
pub fn carve_points<'b, T: Pod>(c: &mut Carver<'b>, s: &Sizes) -> Result<PointPhase<'b, T>, Error> {
    let n = s.points;
    let rc = s.render_channels;
    let a0 = s.anchors[0];
    let slots = slots_for(a0);
    Ok(PointPhase {
        pos: c.take(mul(2, n)?)?,
        feat: c.take(mul(n, s.point_channels)?)?,
        point_anchor: c.take(n)?,
        index: IndexBuffers {
            keys: c.take(s.index_slots)?,
            vals: c.take(s.index_slots)?,
            start: c.take(add(n, 1)?)?,
            fill: c.take(n)?,
            bucket: c.take(n)?,
            order: c.take(n)?,
        },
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

/// Carves decoding's keys, boxes and kept indices from their buffer of the pool.
pub fn carve_decode<'b>(c: &mut Carver<'b>, s: &Sizes) -> Result<DecodeBuffers<'b>, Error> {
    Ok(DecodeBuffers { keys: c.take(s.cand_len)?, boxes: c.take(mul(s.top_k, 5)?)?, keep: c.take(s.max_detections)? })
}

/// Carves every slot's marks, in [`Slot::ALL`] order (nothing for a slot the network never uses).
pub fn carve_marks<'b>(c: &mut Carver<'b>, slots: &[SlotSize; SLOTS]) -> Result<[Marks<'b>; SLOTS], Error> {
    let mut marks: [Marks<'b>; SLOTS] = core::array::from_fn(|_| Marks { mask: &mut [], bg: &mut [] });
    for (m, size) in marks.iter_mut().zip(slots) {
        let used = size.len > 0;
        *m = Marks {
            mask: c.take(if used { size.cells } else { 0 })?,
            bg: c.take(if used { size.channels } else { 0 })?,
        };
    }
    Ok(marks)
}
