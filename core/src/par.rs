//! Running a frame's heavy loops on more than one core, without threads in the core: the host
//! hands in a [`Fork`] (e.g. `std::thread::scope` on the host side), and the convs split their
//! output channels in two halves that run at once. Each output element is computed by the same
//! kernel in the same order as without a fork, so the results are the same bits.

/// Runs two pieces of work, possibly at the same time (the host's threads).
pub trait Fork: Sync {
    /// Runs `a` and `b` and returns when both are done.
    fn join(&self, a: &mut (dyn FnMut() + Send), b: &mut (dyn FnMut() + Send));
}

/// Multiply-adds below which a conv is not split (the fork's cost outweighs it).
pub const MIN_SPLIT_MACS: usize = 1 << 20;
