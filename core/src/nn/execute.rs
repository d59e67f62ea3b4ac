//! The CPU executor of the plan's CNN (backbone, FPN, heads; SPEC 6): one loop over the ops,
//! each on the arena's maps of its slots. What runs, in which order, on which buffers, is the
//! plan's; this file only says how each kind of op runs on the CPU.

use crate::error::Error;
use crate::model::plan::{Input, Op, Plan, Slot, SLOTS};
use crate::model::weights::Weights;
use crate::nn::conv::ConvShape;
use crate::nn::sparse::{concat, conv, copy, Exec, Map, View};
use crate::nn::upsample::upsample_map;
use crate::num::Elem;

/// Runs `ops` (a section of `plan`) with the packed `weights`, reading the rendered `grids`
/// (scale i at `grids[i]`, background zero) and the `maps` of the slots, in [`Slot::ALL`] order.
/// `Internal` if an op and the plan or the maps disagree (a bug, never the caller's input).
pub fn execute<T: Elem>(
    plan: &Plan,
    ops: &[Op],
    weights: &Weights<'_, T>,
    grids: &[View<'_, T>],
    maps: &mut [Map<'_>; SLOTS],
    ex: Exec<'_>,
) -> Result<(), Error> {
    for op in ops {
        match *op {
            Op::Conv(c) => {
                let layer = weights.conv(plan, &c)?;
                let shape = ConvShape { h: c.h, w: c.w, k: c.k, stride: c.stride };
                match c.src {
                    Input::Grid(i) => {
                        let g = grid(grids, i)?;
                        conv(g, shape, &layer, slot(maps, c.dst)?, c.accumulate, c.relu, ex);
                    }
                    Input::Slot(s) => {
                        let (src, dst) = pair(maps, s, c.dst)?;
                        conv(src.view(), shape, &layer, dst, c.accumulate, c.relu, ex);
                    }
                }
            }
            Op::Copy { src, dst, channels, cells } => {
                let (src, dst) = pair(maps, src, dst)?;
                copy(src.view(), channels * cells, cells, channels, dst, ex);
            }
            Op::Concat { scale, dst, at, channels, cells } => {
                concat(grid(grids, scale)?, channels, cells, at, slot(maps, dst)?, ex);
            }
            Op::Upsample { src, dst, channels, h, w } => {
                let (src, dst) = pair(maps, src, dst)?;
                upsample_map(src, channels, h, w, dst, ex);
            }
            Op::Extract { src, from, dst, to, len } => {
                let (src, dst) = pair(maps, src, dst)?;
                match (src.x.get(from..from + len), dst.x.get_mut(to..to + len)) {
                    (Some(s), Some(d)) => d.copy_from_slice(s),
                    _ => return Err(Error::internal("execute: an extract outside its maps")),
                }
            }
        }
    }
    Ok(())
}

fn grid<'g, T: Elem>(grids: &[View<'g, T>], scale: u8) -> Result<View<'g, T>, Error> {
    grids.get(scale as usize).copied().ok_or_else(|| Error::internal("execute: an op reads a missing grid"))
}

fn slot<'m, 'b>(maps: &'m mut [Map<'b>; SLOTS], s: Slot) -> Result<&'m mut Map<'b>, Error> {
    maps.get_mut(s.index()).ok_or_else(|| Error::internal("execute: a slot outside the maps"))
}

/// The map of `src` to read and the map of `dst` to write (two different slots).
fn pair<'m, 'b>(maps: &'m mut [Map<'b>; SLOTS], src: Slot, dst: Slot) -> Result<(&'m Map<'b>, &'m mut Map<'b>), Error> {
    let (i, j) = (src.index(), dst.index());
    let bad = || Error::internal("execute: an op reads and writes the same slot");
    if i < j {
        let (lo, hi) = maps.split_at_mut(j);
        Ok((lo.get(i).ok_or_else(bad)?, hi.first_mut().ok_or_else(bad)?))
    } else if j < i {
        let (lo, hi) = maps.split_at_mut(i);
        let (d, s) = (lo.get_mut(j).ok_or_else(bad)?, hi.first().ok_or_else(bad)?);
        Ok((s, d))
    } else {
        Err(bad())
    }
}
