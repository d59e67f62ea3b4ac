//! The pool: the part of the arena that a frame's working buffers share by lifetime.
//!
//! A frame runs in steps: step 0 is the point stages (aggregation → rendering), step `k + 1`
//! is op `k` of the plan's CNN, and the last step is decoding. Each buffer is alive over a
//! span of steps: the point stages' scratch at step 0, each rendered grid from step 0 to the
//! last op that reads it (at least the first), the head maps (`Slot::Cls`, `Slot::Reg`) from
//! the first op to the end (a backend plugin writes them while it reads the grids;
//! `Detector::head_maps` reads them after `detect`),
//! decoding's scratch at the last step, and every other slot of the plan once per *interval*:
//! from an op that overwrites it whole (a conv that does not accumulate, a copy, an upsample)
//! to the last op before the next such write, as large as the largest use in that interval.
//! A [`Placement`] gives every buffer an offset so that buffers alive at one step never
//! overlap: largest first, each at the lowest offset that fits beside those it meets (the
//! greedy-by-size planner of TFLite and MCUNet). It depends only on the plan and the sizes, so
//! `arena_bytes` and `Detector::new` compute the same one, once. Values only: each slot's mask
//! and background stay in their own region (`arena::Marks`), since they are small.

use bytemuck::Pod;

use crate::error::Error;
use crate::model::config::MAX_SCALES;
use crate::model::plan::{Input, Op, Plan, Slot, MAX_OPS, SLOTS};

/// Alignment of every buffer in the pool (the pool itself starts 64-byte aligned).
const ALIGN: usize = 64;

/// Most buffers a placement holds: the point scratch, decoding's scratch, the grids, and at
/// most one interval per slot plus one per op (each op starts at most one).
pub const MAX_BUFFERS: usize = 2 + MAX_SCALES + SLOTS + MAX_OPS;

/// Index of the point scratch in [`Placement::placed`].
pub const POINTS: usize = 0;
/// Index of decoding's scratch.
pub const DECODE: usize = 1;
/// Index of the classification map.
pub const CLS: usize = 2 + MAX_SCALES;
/// Index of the regression map.
pub const REG: usize = 3 + MAX_SCALES;

/// Indices of the grids, by scale.
pub const GRIDS: [usize; MAX_SCALES] = [2, 3, 4, 5];

/// What a buffer of the pool holds.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Buffer {
    /// The point stages' scratch (`arena::PointPhase`).
    Points,
    /// The rendered grid of a scale (the model's element type).
    Grid(u8),
    /// One interval of a CNN slot (f32 values).
    Slot(Slot),
    /// Decoding's keys, boxes and kept indices (`post::decode::DecodeBuffers`).
    Decode,
}

/// One placed buffer: what it holds, the steps it is alive (inclusive), where it lies.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Placed {
    /// What it holds.
    pub what: Buffer,
    /// First step alive.
    pub first: u16,
    /// Last step alive.
    pub last: u16,
    /// Byte offset in the pool (a multiple of 64).
    pub start: u32,
    /// Bytes (unpadded; the next 64-byte boundary is its end in the placement).
    pub bytes: u32,
}

impl Placed {
    const NONE: Placed = Placed { what: Buffer::Decode, first: 0, last: 0, start: 0, bytes: 0 };

    fn padded(&self) -> usize {
        (self.bytes as usize).div_ceil(ALIGN) * ALIGN
    }

    fn meets(&self, o: &Placed) -> bool {
        self.first <= o.last && o.first <= self.last
    }
}

/// What goes into a placement besides the plan: the bytes of the buffers that are not slots.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Extents {
    /// The point stages' scratch.
    pub points: usize,
    /// Each scale's grid (0 past the model's scales).
    pub grids: [usize; MAX_SCALES],
    /// Decoding's scratch.
    pub decode: usize,
    /// The head maps' f32 values (classification, regression).
    pub heads: [usize; 2],
}

/// Whether buffers alive at the same time may share memory with those that are not.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Sharing {
    /// By lifetime (what a detector uses).
    Lifetimes,
    /// Every buffer its own bytes (tests that read a slot after later ops ran).
    None,
}

/// Where every buffer of a frame lies in the pool; see the module docs.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Placement {
    bufs: [Placed; MAX_BUFFERS],
    n: usize,
    /// Per op: the buffer it reads (a grid or a slot interval) and the one it writes.
    operands: [[u16; 2]; MAX_OPS],
    /// The decoding step.
    last_step: u16,
    pool: usize,
    peak: usize,
}

fn too_many() -> Error {
    Error::internal("pool: more buffers than MAX_BUFFERS")
}

fn to_u32(v: usize) -> Result<u32, Error> {
    u32::try_from(v).map_err(|_| Error::overflow())
}

impl Placement {
    /// No buffers (a placeholder until [`Placement::new`]).
    pub const EMPTY: Placement = Placement {
        bufs: [Placed::NONE; MAX_BUFFERS],
        n: 0,
        operands: [[0; 2]; MAX_OPS],
        last_step: 0,
        pool: 0,
        peak: 0,
    };

    /// Places the buffers of one frame of `plan`. `CapacityExceeded { ArenaSize }` when a
    /// buffer or the pool passes 4 GiB (offsets are 32-bit, which keeps the detector small).
    pub fn new(plan: &Plan, ext: &Extents, sharing: Sharing) -> Result<Placement, Error> {
        let ops = plan.ops();
        let last_step = u16::try_from(ops.len() + 1).map_err(|_| too_many())?;
        let mut p = Placement { last_step, ..Placement::EMPTY };
        // The fixed buffers first, at the indices of `POINTS`, `DECODE`, `GRIDS`, `CLS`, `REG`.
        p.push(Buffer::Points, 0, 0, ext.points)?;
        p.push(Buffer::Decode, last_step, last_step, ext.decode)?;
        // The grids live into the CNN (a backend plugin reads them all while it writes the head
        // maps), the head maps from the CNN on: so the point scratch may share with the latter.
        for (i, &g) in ext.grids.iter().enumerate() {
            p.push(Buffer::Grid(i as u8), 0, 1, g)?;
        }
        p.push(Buffer::Slot(Slot::Cls), 1, last_step, ext.heads[0])?;
        p.push(Buffer::Slot(Slot::Reg), 1, last_step, ext.heads[1])?;
        // The interval each slot is in now (index into `bufs`), as the ops go by.
        let mut open = [None::<usize>; SLOTS];
        for (k, op) in ops.iter().enumerate() {
            let step = (k + 1) as u16;
            let [src, dst] = uses(op)?;
            let mut ids = [0u16; 2];
            for (id, u) in ids.iter_mut().zip([src, dst]) {
                *id = match u.what {
                    Input::Grid(g) => {
                        let past = || Error::internal("pool: a grid past the scales");
                        let i = *GRIDS.get(g as usize).ok_or_else(past)?;
                        let b = p.bufs.get_mut(i).ok_or_else(past)?;
                        b.last = b.last.max(step);
                        i as u16
                    }
                    Input::Slot(Slot::Cls) => CLS as u16,
                    Input::Slot(Slot::Reg) => REG as u16,
                    Input::Slot(s) => {
                        let bytes = u.values.checked_mul(4).ok_or_else(Error::overflow)?;
                        let cur =
                            open.get_mut(s.index()).ok_or_else(|| Error::internal("pool: a slot out of range"))?;
                        match *cur {
                            Some(i) if !u.overwrites => {
                                let b = p.bufs.get_mut(i).ok_or_else(too_many)?;
                                b.last = step;
                                b.bytes = b.bytes.max(to_u32(bytes)?);
                                i as u16
                            }
                            _ => {
                                let i = p.n;
                                p.push(Buffer::Slot(s), step, step, bytes)?;
                                *cur = Some(i);
                                i as u16
                            }
                        }
                    }
                };
            }
            *p.operands.get_mut(k).ok_or_else(too_many)? = ids;
        }
        p.place(sharing)?;
        Ok(p)
    }

    fn push(&mut self, what: Buffer, first: u16, last: u16, bytes: usize) -> Result<(), Error> {
        let b = self.bufs.get_mut(self.n).ok_or_else(too_many)?;
        *b = Placed { what, first, last, start: 0, bytes: to_u32(bytes)? };
        self.n += 1;
        Ok(())
    }

    /// Largest first, each at the lowest 64-byte offset clear of every placed buffer it meets.
    fn place(&mut self, sharing: Sharing) -> Result<(), Error> {
        let n = self.n;
        let mut order = [0u16; MAX_BUFFERS];
        for (i, o) in order.iter_mut().enumerate().take(n) {
            *o = i as u16;
        }
        let bufs = self.bufs;
        let key = |i: &u16| bufs.get(*i as usize).map_or(0, |b| b.padded());
        // Equal sizes keep their order of appearance.
        order.get_mut(..n).ok_or_else(too_many)?.sort_unstable_by_key(|i| (core::cmp::Reverse(key(i)), *i));
        let mut end = 0usize;
        for (done, &i) in order.iter().take(n).enumerate() {
            let me = *self.bufs.get(i as usize).ok_or_else(too_many)?;
            let size = me.padded();
            if size == 0 {
                continue;
            }
            let meets = |o: &Placed| o.padded() > 0 && (sharing == Sharing::None || o.meets(&me));
            let placed = order.iter().take(done).filter_map(|&j| self.bufs.get(j as usize));
            // Candidates: 0 and the end of every buffer it meets; the lowest clear one wins.
            let mut best = usize::MAX;
            for cand in
                core::iter::once(0).chain(placed.clone().filter(|o| meets(o)).map(|o| o.start as usize + o.padded()))
            {
                if cand >= best {
                    continue;
                }
                let clear = placed.clone().filter(|o| meets(o)).all(|o| {
                    let (s, e) = (o.start as usize, o.start as usize + o.padded());
                    cand + size <= s || e <= cand
                });
                if clear {
                    best = cand;
                }
            }
            let b = self.bufs.get_mut(i as usize).ok_or_else(too_many)?;
            b.start = to_u32(best)?;
            end = end.max(best.checked_add(size).ok_or_else(Error::overflow)?);
        }
        to_u32(end)?;
        self.pool = end;
        self.peak = (0..=self.last_step).map(|t| self.live(t).map(|b| b.padded()).sum()).max().unwrap_or(0);
        Ok(())
    }

    fn live(&self, step: u16) -> impl Iterator<Item = &Placed> {
        self.placed().iter().filter(move |b| b.first <= step && step <= b.last)
    }

    /// Every buffer, in order of appearance (point scratch, decoding, grids, head maps, then
    /// the slot intervals as the ops open them).
    pub fn placed(&self) -> &[Placed] {
        self.bufs.get(..self.n).unwrap_or_default()
    }

    /// Bytes of the pool.
    pub fn pool_bytes(&self) -> usize {
        self.pool
    }

    /// The most bytes alive at one step (64-byte padded): no placement can use less.
    pub fn peak_bytes(&self) -> usize {
        self.peak
    }

    /// The buffers op `k` of the plan reads and writes (indices into [`Placement::placed`]).
    pub fn operands(&self, k: usize) -> Result<[usize; 2], Error> {
        let [a, b] = *self.operands.get(k).ok_or_else(|| Error::internal("pool: an op past the plan"))?;
        Ok([a as usize, b as usize])
    }

    /// The buffers `ids` (indices into [`Placement::placed`]) as disjoint byte slices of
    /// `pool`, in the order asked. `Internal` if two of them overlap (the same buffer twice,
    /// or a placement bug) or one lies past `pool`.
    pub fn split<'p, const K: usize>(&self, pool: &'p mut [u8], ids: [usize; K]) -> Result<[&'p mut [u8]; K], Error> {
        let mut spans = [(0usize, 0usize, 0usize); K];
        for (k, (s, &id)) in spans.iter_mut().zip(ids.iter()).enumerate() {
            let b = self.placed().get(id).ok_or_else(|| Error::internal("pool: a buffer past the placement"))?;
            *s = (b.start as usize, b.bytes as usize, k);
        }
        spans.sort_unstable();
        let mut out: [&'p mut [u8]; K] = core::array::from_fn(|_| <&mut [u8]>::default());
        let mut rest = pool;
        let mut at = 0;
        for (start, bytes, k) in spans {
            if bytes == 0 {
                continue;
            }
            let skip = start.checked_sub(at).ok_or_else(|| Error::internal("pool: two buffers of one op overlap"))?;
            let r = core::mem::take(&mut rest);
            let (_, r) = r.split_at_mut_checked(skip).ok_or_else(|| Error::internal("pool: a buffer past the pool"))?;
            let (head, tail) =
                r.split_at_mut_checked(bytes).ok_or_else(|| Error::internal("pool: a buffer past the pool"))?;
            *out.get_mut(k).ok_or_else(|| Error::internal("pool: a split out of range"))? = head;
            rest = tail;
            at = start + bytes;
        }
        Ok(out)
    }
}

/// `bytes` as a slice of `T` (empty stays empty). `Internal` if misaligned or not whole
/// elements: every pool buffer starts 64-byte aligned and holds whole elements.
pub fn cast<T: Pod>(bytes: &mut [u8]) -> Result<&mut [T], Error> {
    if bytes.is_empty() {
        return Ok(&mut []);
    }
    bytemuck::try_cast_slice_mut(bytes).map_err(|_| Error::internal("pool: a buffer is misaligned"))
}

/// One operand of an op: what, how many f32 values of a slot it touches from the start (0
/// for a grid: its size is fixed), and whether the op overwrites it whole (its old values dead).
#[derive(Clone, Copy)]
struct Operand {
    what: Input,
    values: usize,
    overwrites: bool,
}

/// The source and the destination of `op`, with their extents.
fn uses(op: &Op) -> Result<[Operand; 2], Error> {
    let m = |a: usize, b: usize| a.checked_mul(b).ok_or_else(Error::overflow);
    let slot = |s: Slot, values: usize, overwrites: bool| Operand { what: Input::Slot(s), values, overwrites };
    Ok(match *op {
        Op::Conv(c) => {
            let src = match c.src {
                Input::Grid(g) => Operand { what: Input::Grid(g), values: 0, overwrites: false },
                Input::Slot(s) => slot(s, m(c.c_in, m(c.h, c.w)?)?, false),
            };
            [src, slot(c.dst, m(c.c_out, c.out_cells)?, !c.accumulate)]
        }
        Op::Copy { src, dst, channels, cells } => {
            let n = m(channels, cells)?;
            [slot(src, n, false), slot(dst, n, true)]
        }
        Op::Concat { scale, dst, at, channels, cells } => {
            let end = at.checked_add(channels).ok_or_else(Error::overflow)?;
            [Operand { what: Input::Grid(scale), values: 0, overwrites: false }, slot(dst, m(end, cells)?, false)]
        }
        Op::Upsample { src, dst, channels, h, w } => {
            let n = m(channels, m(h, w)?)?;
            [slot(src, n, false), slot(dst, m(n, 4)?, true)]
        }
        Op::Extract { src, from, dst, to, len } => {
            let e = |a: usize| a.checked_add(len).ok_or_else(Error::overflow);
            [slot(src, e(from)?, false), slot(dst, e(to)?, false)]
        }
    })
}

#[cfg(test)]
mod tests {
    extern crate std;
    use super::*;
    use crate::model::config::{Config, GridKind, Preset, Size};

    fn placement(sharing: Sharing) -> Placement {
        let cfg = Config::preset(Preset::KpPillarsBevMs, GridKind::Nuscenes, Size::Paper);
        let plan = Plan::new(&cfg).unwrap();
        let ext = Extents { points: 1000, grids: [4000, 1000, 256, 64], decode: 300, heads: [640, 1280] };
        Placement::new(&plan, &ext, sharing).unwrap()
    }

    #[test]
    fn without_sharing_every_buffer_has_its_own_bytes() {
        let p = placement(Sharing::None);
        let sum: usize = p.placed().iter().map(Placed::padded).sum();
        assert_eq!(p.pool_bytes(), sum);
        let s = placement(Sharing::Lifetimes);
        assert!(s.pool_bytes() < sum / 2, "{} of {sum}", s.pool_bytes());
        assert!(s.pool_bytes() >= s.peak_bytes());
    }

    #[test]
    fn split_gives_disjoint_buffers_in_the_order_asked() {
        let p = placement(Sharing::None);
        let mut pool = std::vec![0u8; p.pool_bytes()];
        let [reg, cls] = p.split(&mut pool, [REG, CLS]).unwrap();
        assert_eq!((reg.len(), cls.len()), (1280, 640));
        reg.fill(1);
        cls.fill(2);
    }

    #[cfg(debug_assertions)]
    #[test]
    #[should_panic(expected = "two buffers of one op overlap")]
    fn split_refuses_the_same_buffer_twice() {
        let p = placement(Sharing::None);
        let mut pool = std::vec![0u8; p.pool_bytes()];
        let _ = p.split(&mut pool, [CLS, CLS]);
    }

    #[cfg(not(debug_assertions))]
    #[test]
    fn split_refuses_the_same_buffer_twice() {
        let p = placement(Sharing::None);
        let mut pool = std::vec![0u8; p.pool_bytes()];
        assert!(matches!(p.split(&mut pool, [CLS, CLS]), Err(Error::Internal { .. })));
        assert!(matches!(p.split(&mut [0u8; 64], [CLS]), Err(Error::Internal { .. })));
    }
}
