//! The CNN's maps during a frame: the values of the rendered grids and of every slot interval
//! in the pool (placed by lifetime, `pool.rs`), and each slot's mask and background beside
//! it. An op borrows exactly its input and its output, which the placement keeps apart.

use crate::error::Error;
use crate::model::config::MAX_SCALES;
use crate::model::plan::{Input, SLOTS};
use crate::nn::sparse::{Map, View, ZERO_BG};
use crate::num::Elem;
use crate::pool::{cast, Buffer, Placement};

/// A slot's sparse-execution marks: a byte a cell (nonzero where the cell may differ from the
/// background) and the background, a float a channel. Sized by the slot's largest use.
pub struct Marks<'b> {
    /// One byte per cell of the slot's largest plane.
    pub mask: &'b mut [u8],
    /// One float per channel of the slot's largest use.
    pub bg: &'b mut [f32],
}

/// What an op reads.
pub enum Source<'a, T> {
    /// A rendered grid (background zero).
    Grid(View<'a, T>),
    /// A slot.
    Slot(View<'a>),
}

/// The grids, slots and marks of one frame; see the module docs.
pub struct Maps<'a, 'b> {
    /// The pool (the arena's frame region).
    pub pool: &'a mut [u8],
    /// Where each buffer lies in it.
    pub place: &'a Placement,
    /// Every slot's marks, in [`crate::model::plan::Slot::ALL`] order.
    pub marks: &'a mut [Marks<'b>; SLOTS],
    /// Each grid's occupancy mask.
    pub grid_mask: [&'a [u8]; MAX_SCALES],
}

impl Maps<'_, '_> {
    /// What op `k` of the plan reads (a grid of type `T` or a slot) and the map of the slot it
    /// writes, as the placement recorded them from the op. `Internal` if the placement does
    /// not hold them (a bug).
    pub fn operands<T: Elem>(&mut self, k: usize) -> Result<(Source<'_, T>, Map<'_>), Error> {
        let [a, b] = self.place.operands(k)?;
        let what = |id: usize| self.place.placed().get(id).map(|p| p.what);
        let (src, dst) = match (what(a), what(b)) {
            (Some(Buffer::Grid(g)), Some(Buffer::Slot(d))) => (Input::Grid(g), d),
            (Some(Buffer::Slot(s)), Some(Buffer::Slot(d))) => (Input::Slot(s), d),
            _ => return Err(Error::internal("maps: an op's operands are not a grid or slot and a slot")),
        };
        let [sx, dx] = self.place.split(self.pool, [a, b])?;
        let missing = || Error::internal("maps: a slot outside the marks");
        let (source, dmarks) = match src {
            Input::Grid(g) => {
                let past = || Error::internal("maps: a grid past the scales");
                let view =
                    View { x: cast::<T>(sx)?, mask: self.grid_mask.get(g as usize).ok_or_else(past)?, bg: &ZERO_BG };
                (Source::Grid(view), self.marks.get_mut(dst.index()).ok_or_else(missing)?)
            }
            Input::Slot(s) => {
                let (sm, dm) = pair(self.marks, s.index(), dst.index())?;
                (Source::Slot(View { x: cast::<f32>(sx)?, mask: sm.mask, bg: sm.bg }), dm)
            }
        };
        Ok((source, Map { x: cast::<f32>(dx)?, mask: dmarks.mask, bg: dmarks.bg }))
    }

    /// The values of buffer `id` of the placement (a slot interval or a head map).
    pub fn values(&mut self, id: usize) -> Result<&mut [f32], Error> {
        let [x] = self.place.split(self.pool, [id])?;
        cast(x)
    }
}

/// The marks of slot `i` to read and of slot `j` to write (two different slots).
fn pair<'m, 'b>(
    marks: &'m mut [Marks<'b>; SLOTS],
    i: usize,
    j: usize,
) -> Result<(&'m Marks<'b>, &'m mut Marks<'b>), Error> {
    let bad = || Error::internal("maps: an op reads and writes the same slot");
    if i < j {
        let (lo, hi) = marks.split_at_mut(j);
        Ok((lo.get(i).ok_or_else(bad)?, hi.first_mut().ok_or_else(bad)?))
    } else if j < i {
        let (lo, hi) = marks.split_at_mut(i);
        let (d, s) = (lo.get_mut(j).ok_or_else(bad)?, hi.first().ok_or_else(bad)?);
        Ok((s, d))
    } else {
        Err(bad())
    }
}
