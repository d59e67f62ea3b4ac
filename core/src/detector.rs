//! The `Detector`: owns the plan and calls the stages in data-flow order (DESIGN.md).

use core::cell::Cell;
use core::marker::PhantomData;

use half::f16;

pub use crate::arena::Capacities;
use crate::arena::{align_offset, carve_decode, carve_persistent, carve_points, Carver, Sizes};
use crate::backbone::Backbone;
use crate::error::{prefix_mut, Capacity, Error, InputFault};
use crate::frame::aggregate::aggregate;
use crate::frame::pose::Pose;
pub use crate::frame::sweeps::RadarPoint;
use crate::frame::sweeps::SweepStore;
use crate::grid::anchors::{build_anchors, Anchors};
use crate::grid::hash::CellTable;
use crate::grid::neighbors::RadiusIndex;
use crate::model::config::{Config, Renderer};
use crate::model::file::ModelFile;
use crate::model::plan::{Part, Plan, Section};
use crate::model::safetensors::SafeTensors;
use crate::model::weights::{pack, WeightCursor, WeightDtype, Weights};
use crate::nn::execute::execute;
use crate::nn::maps::Maps;
use crate::nn::sparse::Exec;
use crate::num::Elem;
use crate::point::kpconv::Rows;
use crate::point::preprocess::{preprocess, PreBuffers};
use crate::point::scratch::Second;
use crate::pool::{cast, CLS, DECODE, GRIDS, POINTS, REG};
use crate::post::decode::decode;
pub use crate::post::decode::Detection;
use crate::render::kpbev::{render_kpbev, KpbevBuffers, KpbevLayers};
use crate::render::pillars::render_pillars;
use crate::render::{mark, scatter};
use crate::stats::{FrameStats, StageTimes};

/// A monotonic clock the integrator hands in for per-stage timing (no std needed).
pub trait Clock: Sync {
    /// Nanoseconds since any fixed origin.
    fn now_ns(&self) -> u64;
}

/// Storage precision of a detector, from the model file's weight dtype.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Precision {
    /// f32 weights, grids and point features.
    F32,
    /// f16 storage, f32 accumulation (`docs/precision.md`).
    F16,
}

/// Exactly the bytes [`Detector::new`] needs for `model` and `caps`, at any alignment.
/// Validates the whole model file (same errors as `new`); checked arithmetic throughout, so an
/// oversized request on a 32-bit target is `CapacityExceeded { capacity: ArenaSize, .. }`.
pub fn arena_bytes(model: &[u8], caps: &Capacities) -> Result<usize, Error> {
    let p = ModelFile::parse(model)?;
    Sizes::new(&p.cfg, &Plan::new(&p.cfg)?, caps, p.dtype)?.arena_bytes()
}

/// The detector. Lives in the caller's arena; see the crate docs for the contract.
/// `Send` (it can move to another thread), not `Sync` (one thread uses it at a time).
pub struct Detector<'a> {
    cfg: Config,
    /// The network, as the layers and CNN ops every stage reads.
    plan: Plan,
    caps: Capacities,
    sizes: Sizes,
    precision: Precision,
    arena: &'a mut [u8],
    stats: FrameStats,
    times: StageTimes,
    clock: Option<&'a dyn Clock>,
    fork: Option<&'a dyn crate::par::Fork>,
    dense: bool,
    backbone: Option<&'a mut dyn Backbone>,
    /// The packed weights' id (`weights_id`).
    weights_id: u64,
    /// Whether the pool holds the head maps of the last `detect` that reached the heads (the
    /// point stages of a later one write over them: `head_maps`).
    heads: bool,
    _not_sync: PhantomData<Cell<()>>,
}

impl<'a> Detector<'a> {
    /// Validates `model`, plans the arena, folds BatchNorm and packs the weights into `arena`.
    /// `arena` must hold at least `arena_bytes(model, caps)` bytes; any alignment works.
    /// On error nothing is kept (the arena's contents are unspecified).
    pub fn new(model: &[u8], caps: &Capacities, arena: &'a mut [u8]) -> Result<Detector<'a>, Error> {
        let p = ModelFile::parse(model)?;
        let plan = Plan::new(&p.cfg)?;
        let sizes = Sizes::new(&p.cfg, &plan, caps, p.dtype)?;
        let needed = sizes.arena_bytes()?;
        let given = arena.len();
        if given < needed {
            return Err(Error::ArenaTooSmall { needed, given });
        }
        let off = align_offset(arena);
        // `needed` covers the worst alignment offset (63 bytes), so this cannot fail.
        let arena = arena.get_mut(off..off + sizes.total).ok_or_else(|| Error::internal("arena: alignment slack"))?;
        let precision = if p.dtype == WeightDtype::F16 { Precision::F16 } else { Precision::F32 };
        let mut det = Detector {
            cfg: p.cfg,
            plan,
            caps: *caps,
            sizes,
            precision,
            arena,
            stats: FrameStats::default(),
            times: StageTimes::default(),
            clock: None,
            fork: None,
            dense: false,
            backbone: None,
            weights_id: 0,
            heads: false,
            _not_sync: PhantomData,
        };
        match precision {
            Precision::F32 => det.init::<f32>(&p.st)?,
            Precision::F16 => det.init::<f16>(&p.st)?,
        }
        Ok(det)
    }

    fn init<T: Elem>(&mut self, st: &SafeTensors<'_>) -> Result<(), Error> {
        let mut c = Carver::new(&mut *self.arena);
        let per = carve_persistent::<T>(&mut c, &self.sizes)?;
        self.weights_id = pack(&self.cfg, &self.plan, st, per.weights, per.biases)?;
        per.sensors.fill(0);
        Ok(())
    }

    /// The validated config of the model.
    pub fn config(&self) -> &Config {
        &self.cfg
    }

    /// A 64-bit hash of the packed weights (BatchNorm folded): equal for detectors and
    /// backends built from one file, different for another file's weights (another seed, a
    /// retraining) even when the configs are equal. See [`Backbone::weights_id`].
    pub fn weights_id(&self) -> u64 {
        self.weights_id
    }

    /// The network's plan (layers and CNN ops) this detector runs.
    pub fn plan(&self) -> &Plan {
        &self.plan
    }

    /// The capacities fixed at init.
    pub fn capacities(&self) -> &Capacities {
        &self.caps
    }

    /// f32 or f16 storage.
    pub fn precision(&self) -> Precision {
        self.precision
    }

    /// The name of class `class_id`, if the model has it.
    pub fn class_name(&self, class_id: u32) -> Option<&str> {
        self.cfg.class_name(class_id)
    }

    /// Counts of the last `detect`.
    pub fn stats(&self) -> &FrameStats {
        &self.stats
    }

    /// Per-stage times of the last `detect` (all 0 without a clock).
    pub fn stage_times(&self) -> &StageTimes {
        &self.times
    }

    /// Sets the clock used for [`Detector::stage_times`].
    pub fn set_clock(&mut self, clock: &'a dyn Clock) {
        self.clock = Some(clock);
    }

    /// Lets the CPU convs split their work over the host's `fork` (two halves at once, same
    /// results to the bit); without it everything runs on the calling thread.
    pub fn set_fork(&mut self, fork: &'a dyn crate::par::Fork) {
        self.fork = Some(fork);
    }

    /// With `dense`, the CPU convs compute every cell; by default (false) they compute only the
    /// cells near occupied grid cells (and the map borders) and fill the rest with each map's
    /// background, the same result (`nn::sparse`).
    pub fn set_dense(&mut self, dense: bool) {
        self.dense = dense;
    }

    /// Runs backbone, FPN and heads on `backbone` instead of the CPU from the next `detect` on
    /// (see [`Backbone`]); the point stages stay on the CPU, in the arena.
    pub fn set_backbone(&mut self, backbone: &'a mut dyn Backbone) {
        self.backbone = Some(backbone);
    }

    /// Back to the built-in CPU backbone.
    pub fn clear_backbone(&mut self) {
        self.backbone = None;
    }

    /// Forgets every stored sweep; the weights stay. The next `detect` sees an empty frame.
    /// `Internal` only if the arena no longer carves as it did in `new` (a bug; then nothing
    /// was forgotten).
    pub fn reset(&mut self) -> Result<(), Error> {
        let mut c = Carver::new(&mut *self.arena);
        let per = carve_persistent::<u8>(&mut c, &self.sizes)?;
        per.sensors.fill(0);
        self.stats = FrameStats::default();
        self.times = StageTimes::default();
        Ok(())
    }

    fn store(&mut self) -> Result<SweepStore<'_>, Error> {
        let mut c = Carver::new(&mut *self.arena);
        let per = carve_persistent::<u8>(&mut c, &self.sizes)?;
        Ok(SweepStore {
            meta: per.meta,
            sensors: per.sensors,
            points: per.points,
            rings: self.sizes.rings,
            per_sweep: self.sizes.per_sweep,
        })
    }

    /// Stores one sweep of `sensor_id` (points in the sensor frame). Rejected, changing nothing:
    /// `UnknownSensor` (id ≥ max_sensors), `CapacityExceeded` (more than
    /// `max_points_per_sweep` points), `InvalidInput` (a NaN/∞ or non-unit pose), `OutOfOrder`
    /// (older than this sensor's newest sweep; an equal timestamp is accepted). Non-finite
    /// points are accepted here and dropped (and counted) by `detect`.
    pub fn push_sweep(
        &mut self,
        sensor_id: u32,
        timestamp_us: u64,
        sensor_to_ego: &Pose,
        ego_to_world: &Pose,
        points: &[RadarPoint],
    ) -> Result<(), Error> {
        if sensor_id >= self.caps.max_sensors {
            return Err(Error::UnknownSensor { sensor_id, max_sensors: self.caps.max_sensors });
        }
        if points.len() > self.sizes.per_sweep {
            return Err(Error::CapacityExceeded {
                capacity: Capacity::PointsPerSweep,
                limit: self.sizes.per_sweep as u64,
                requested: points.len() as u64,
            });
        }
        if !sensor_to_ego.is_valid() {
            return Err(Error::InvalidInput { fault: InputFault::SensorPose });
        }
        if !ego_to_world.is_valid() {
            return Err(Error::InvalidInput { fault: InputFault::EgoPose });
        }
        let mut store = self.store()?;
        let sensor = sensor_id as usize;
        if let Some(newest) = store.newest(sensor) {
            if timestamp_us < newest {
                return Err(Error::OutOfOrder { sensor_id, timestamp_us, newest_us: newest });
            }
        }
        store.push(sensor, timestamp_us, sensor_to_ego, ego_to_world, points);
        Ok(())
    }

    /// Runs the network on the frame at `timestamp_us` seen from `ego_to_world` (the
    /// reference pose) and writes the boxes, best first, to `out`; returns how many. `out`
    /// must hold `max_detections` boxes (else `OutputTooSmall`, nothing done). A pose that is
    /// NaN/∞ or non-unit is `InvalidInput`; a plugged-in backbone that holds another file's
    /// weights ([`Backbone::weights_id`]) or was built for another config
    /// ([`Backbone::built_for`]) is `UnsupportedModel`, nothing done. A frame without
    /// points gives 0 boxes. The sweeps
    /// stay stored (call `reset` to forget them). An error past these checks (`Internal`, or
    /// a plugged-in backbone's own) keeps the sweeps, stats and times, and leaves no
    /// `head_maps`.
    pub fn detect(&mut self, timestamp_us: u64, ego_to_world: &Pose, out: &mut [Detection]) -> Result<usize, Error> {
        if out.len() < self.sizes.max_detections {
            return Err(Error::OutputTooSmall { needed: self.sizes.max_detections, given: out.len() });
        }
        if !ego_to_world.is_valid() {
            return Err(Error::InvalidInput { fault: InputFault::EgoPose });
        }
        if let Some(b) = self.backbone.as_deref() {
            if b.weights_id().is_some_and(|id| id != self.weights_id) {
                return Err(Error::unsupported("the backbone holds another model file's weights"));
            }
            if b.built_for().is_some_and(|c| *c != self.cfg) {
                return Err(Error::unsupported("the backbone was built for another model"));
            }
        }
        match self.precision {
            Precision::F32 => self.run::<f32>(timestamp_us, ego_to_world, out),
            Precision::F16 => self.run::<f16>(timestamp_us, ego_to_world, out),
        }
    }

    fn run<T: Elem>(&mut self, t_ref: u64, pose: &Pose, out: &mut [Detection]) -> Result<usize, Error> {
        let cfg = self.cfg;
        let sizes = &self.sizes; // borrowed: it holds the placement (a few KiB)
        let plan = &self.plan;
        let clock = self.clock;
        let now = || clock.map_or(0, |c| c.now_ns());
        let mut stats = FrameStats::default();
        let mut times = StageTimes::default();
        let t0 = now();
        let mut c = Carver::new(&mut *self.arena);
        let per = carve_persistent::<T>(&mut c, sizes)?;
        let store = SweepStore {
            meta: per.meta,
            sensors: per.sensors,
            points: per.points,
            rings: sizes.rings,
            per_sweep: sizes.per_sweep,
        };
        let weights = Weights::new(&*per.weights, &*per.biases);
        let mut wc = WeightCursor::new(plan, weights);
        let mut grid_mask = per.grid_mask;
        let pool = per.pool;
        let place = &sizes.place;

        // Point stages: their scratch and the grids they render, side by side in the pool.
        {
            let [points, g0, g1, g2, g3] = place.split(&mut *pool, [POINTS, GRIDS[0], GRIDS[1], GRIDS[2], GRIDS[3]])?;
            let mut grids: [&mut [T]; 4] = [cast(g0)?, cast(g1)?, cast(g2)?, cast(g3)?];
            let mut pc = Carver::new(points);
            let mut pp = carve_points::<T>(&mut pc, sizes)?;
            let cp = sizes.point_channels;
            let n = aggregate(&store, sizes.sensors, &cfg, t_ref, pose, pp.pos, pp.feat, cp, &mut stats);
            let t1 = now();
            times.aggregation_ns = t1.saturating_sub(t0);
            if n == 0 {
                self.stats = stats;
                times.total_ns = now().saturating_sub(t0);
                self.times = times;
                return Ok(0);
            }
            // From here the point scratch writes over the last head maps.
            self.heads = false;
            let pos = &*pp.pos;
            let mut index_bufs = pp.index;
            let origin = [cfg.grid.x_min, cfg.grid.y_min];
            if let Some(pre) = cfg.preprocess {
                let index = RadiusIndex::build(index_bufs.reborrow(), pos, n, origin, pre.rho);
                let [first, other] = &mut pp.scratch;
                let buf = PreBuffers { ping: &mut *pp.ping, pong: &mut *pp.pong, scratch: first.reborrow() };
                let second = self.fork.map(|fork| Second { fork, scratch: other.reborrow() });
                stats.neighbor_lists_truncated += preprocess(&pre, &index, pos, n, pp.feat, cp, &mut wc, buf, second)?;
            }
            let t2 = now();
            times.preprocessing_ns = t2.saturating_sub(t1);
            let feat = Rows { data: &*pp.feat, stride: cp, offset: 0, channels: cp };
            let rc = cfg.render_channels as usize;
            for (i, (grid, mask)) in grids.iter_mut().zip(grid_mask.iter_mut()).enumerate().take(cfg.num_scales()) {
                let ts = now();
                grid.fill(T::default());
                let mut table = CellTable::new(&mut *pp.tab_keys, &mut *pp.tab_vals);
                let mut anchors = Anchors {
                    cell: &mut *pp.anchor_cell,
                    count: &mut *pp.anchor_count,
                    centroid: &mut *pp.anchor_centroid,
                    len: 0,
                };
                let pa = prefix_mut(pp.point_anchor, n, "detect: more points than the arena holds");
                build_anchors(&cfg.grid, i, pos, n, &mut table, &mut anchors, pa)?;
                if let Some(s) = stats.anchors.get_mut(i) {
                    *s = anchors.len as u32;
                }
                let pa = &*pa;
                let scale = i as u8;
                match cfg.renderer {
                    Renderer::PointPillars => {
                        let layer = wc.take(Part::PillarsLinear { scale }, cp + 4, rc)?;
                        let s = &mut pp.scratch[0];
                        render_pillars(&cfg.grid, i, pos, feat, &anchors, pa, &layer, s.input, s.out, pp.anchor_feat)?;
                    }
                    Renderer::Kpbev => {
                        let layers = KpbevLayers {
                            linear1: wc.take(Part::KpbevLinear1 { scale }, cp + 7, rc)?,
                            kpconv: wc.take(Part::KpbevKpConv { scale }, rc, rc)?,
                            linear2: wc.take(Part::KpbevLinear2 { scale }, rc, rc)?,
                        };
                        let (rho, rho_k) = cfg.kpbev_radius(i);
                        let index = RadiusIndex::build(index_bufs.reborrow(), pos, n, origin, rho);
                        let [first, other] = &mut pp.scratch;
                        let second = self.fork.map(|fork| Second { fork, scratch: other.reborrow() });
                        let buf = KpbevBuffers {
                            point_feat: &mut *pp.point_feat,
                            anchor_feat: &mut *pp.anchor_feat,
                            scratch: first.reborrow(),
                        };
                        stats.neighbor_lists_truncated +=
                            render_kpbev(&cfg.grid, i, rho_k, pos, feat, &anchors, pa, &index, &layers, buf, second);
                    }
                }
                scatter(&anchors, pp.anchor_feat, rc, grid);
                mark(&anchors, mask);
                if let Some(t) = times.rendering_ns.get_mut(i) {
                    *t = now().saturating_sub(ts);
                }
            }
        }

        // CNN stages.
        let tb = now();
        let th;
        if let Some(plugin) = self.backbone.as_deref_mut() {
            let [g0, g1, g2, g3, cls, reg] =
                place.split(&mut *pool, [GRIDS[0], GRIDS[1], GRIDS[2], GRIDS[3], CLS, REG])?;
            let g: [&[T]; 4] = [cast(g0)?, cast(g1)?, cast(g2)?, cast(g3)?];
            plugin.forward(&cfg, T::grids(g), cast(cls)?, cast(reg)?)?;
            th = now();
            times.backbone_ns = th.saturating_sub(tb);
        } else {
            let ex = Exec { fork: self.fork, sparse: !self.dense };
            let mut marks = per.marks;
            let [m0, m1, m2, m3] = &grid_mask;
            let mut maps = Maps { pool: &mut *pool, place, marks: &mut marks, grid_mask: [&**m0, &**m1, &**m2, &**m3] };
            for section in [Section::Backbone, Section::Fpn] {
                execute(plan, section, &weights, &mut maps, ex)?;
            }
            th = now();
            times.backbone_ns = th.saturating_sub(tb);
            execute(plan, Section::Heads, &weights, &mut maps, ex)?;
        }
        self.heads = true;
        let tn = now();
        times.heads_ns = tn.saturating_sub(th);
        let [cls, reg, dec] = place.split(&mut *pool, [CLS, REG, DECODE])?;
        let kept = decode(&cfg, cast(cls)?, cast(reg)?, carve_decode(&mut Carver::new(dec), sizes)?, out, &mut stats);
        let te = now();
        times.nms_ns = te.saturating_sub(tn);
        times.total_ns = te.saturating_sub(t0);
        self.stats = stats;
        self.times = times;
        Ok(kept)
    }

    /// The head maps of the last `detect` that reached the heads: classification logits
    /// `[num_classes, Hh, Wh]` and standardised regression `[groups · 6, Hh, Wh]`. None before
    /// the first such `detect`, and after one that failed past its checks (an `Internal` fault
    /// or a plugged-in backbone's error): its point stages reuse the maps' memory.
    pub fn head_maps(&mut self) -> Option<(&[f32], &[f32])> {
        if !self.heads {
            return None;
        }
        let sizes = &self.sizes; // borrowed: it holds the placement (a few KiB)
        let mut c = Carver::new(&mut *self.arena);
        let per = carve_persistent::<u8>(&mut c, sizes).ok()?;
        let [cls, reg] = sizes.place.split(per.pool, [CLS, REG]).ok()?;
        Some((&*cast(cls).ok()?, &*cast(reg).ok()?))
    }
}
