//! The CPU executor of the plan's CNN (backbone, FPN, heads; SPEC 6): one loop over the ops,
//! each on the maps of its operands (`nn::maps`: the pool's buffers placed by lifetime). What
//! runs, in which order, on which buffers, is the plan's; this file only says how each kind
//! of op runs on the CPU.

use crate::error::Error;
use crate::model::plan::{Op, Plan, Section};
use crate::model::weights::Weights;
use crate::nn::conv::ConvShape;
use crate::nn::maps::{Maps, Source};
use crate::nn::sparse::{concat, conv, copy, Exec, Map, View};
use crate::nn::upsample::upsample_map;
use crate::num::Elem;

/// Runs one section of `plan` with the packed `weights` on `maps` (grids of type `T`).
/// `Internal` if an op and the plan or the maps disagree (a bug, never the caller's input).
pub fn execute<T: Elem>(
    plan: &Plan,
    section: Section,
    weights: &Weights<'_, T>,
    maps: &mut Maps<'_, '_>,
    ex: Exec<'_>,
) -> Result<(), Error> {
    let first = plan.section_range(section).start;
    for (k, op) in plan.section(section).iter().enumerate() {
        let k = first + k;
        match *op {
            Op::Conv(c) => {
                let layer = weights.conv(plan, &c)?;
                let shape = ConvShape { h: c.h, w: c.w, k: c.k, stride: c.stride };
                match maps.operands::<T>(k)? {
                    (Source::Grid(g), mut dst) => conv(g, shape, &layer, &mut dst, c.accumulate, c.relu, ex),
                    (Source::Slot(s), mut dst) => conv(s, shape, &layer, &mut dst, c.accumulate, c.relu, ex),
                }
            }
            Op::Copy { channels, cells, .. } => {
                let (s, mut d) = slot_pair::<T>(maps, k)?;
                copy(s, channels * cells, cells, channels, &mut d, ex);
            }
            Op::Concat { at, channels, cells, .. } => match maps.operands::<T>(k)? {
                (Source::Grid(g), mut d) => concat(g, channels, cells, at, &mut d, ex),
                _ => return Err(Error::internal("execute: a concat reads no grid")),
            },
            Op::Upsample { channels, h, w, .. } => {
                let (s, mut d) = slot_pair::<T>(maps, k)?;
                upsample_map(s, channels, h, w, &mut d, ex);
            }
            Op::Extract { from, to, len, .. } => {
                let (s, d) = slot_pair::<T>(maps, k)?;
                match (s.x.get(from..from + len), d.x.get_mut(to..to + len)) {
                    (Some(s), Some(d)) => d.copy_from_slice(s),
                    _ => return Err(Error::internal("execute: an extract outside its maps")),
                }
            }
        }
    }
    Ok(())
}

/// The maps of op `k` when it reads a slot.
fn slot_pair<'m, T: Elem>(maps: &'m mut Maps<'_, '_>, k: usize) -> Result<(View<'m>, Map<'m>), Error> {
    match maps.operands::<T>(k)? {
        (Source::Slot(s), d) => Ok((s, d)),
        _ => Err(Error::internal("execute: an op reads a grid where the plan says a slot")),
    }
}
