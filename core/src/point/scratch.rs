//! The small per-thread scratch of the point loops (a KPConv's neighbour query and
//! accumulators, a Linear's input and output), so the loops can run as two halves at once
//! (`par::split_rows`), each half with its own.

use crate::par::Fork;

/// One thread's scratch of a point loop.
pub struct Scratch<'b, T> {
    pub input: &'b mut [f32],
    pub out: &'b mut [f32],
    pub cand: &'b mut [u64],
    pub nb: &'b mut [u32],
    pub acc: &'b mut [f32],
    pub kp_out: &'b mut [T],
}

impl<T> Scratch<'_, T> {
    /// The same buffers, borrowed again (one use per loop).
    pub fn reborrow(&mut self) -> Scratch<'_, T> {
        Scratch {
            input: &mut *self.input,
            out: &mut *self.out,
            cand: &mut *self.cand,
            nb: &mut *self.nb,
            acc: &mut *self.acc,
            kp_out: &mut *self.kp_out,
        }
    }
}

/// The host's fork and the second half's scratch: what a point loop needs to use two cores.
pub struct Second<'b, T> {
    pub fork: &'b dyn Fork,
    pub scratch: Scratch<'b, T>,
}
