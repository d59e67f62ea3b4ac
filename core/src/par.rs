//! Running a frame's heavy loops on more than one core, without threads in the core: the host
//! hands in a [`Fork`] (on std: `kpbev::threads::TwoThreads`, one persistent worker); the convs
//! split their blocks of output channels in two halves that run at once, an odd block left over
//! by output rows (`nn::dispatch::conv2d_par`), and the point loops (KPConv preprocessing, KPBEV
//! rendering) their points or anchors ([`split_rows`]). Each output element is computed by
//! the same code in the same order as without a fork, so the results are the same bits.

/// Runs two pieces of work, possibly at the same time (the host's threads).
pub trait Fork: Sync {
    /// Runs `a` and `b` and returns when both are done.
    fn join(&self, a: &mut (dyn FnMut() + Send), b: &mut (dyn FnMut() + Send));
}

/// Multiply-adds below which a conv is not split (the fork's cost outweighs it).
pub const MIN_SPLIT_MACS: usize = 1 << 20;

/// Rows of per-point or per-anchor work below which a loop is not split.
pub const MIN_SPLIT_ROWS: usize = 64;

/// A loop body over a range of items, with its scratch and its rows of the output; returns a count.
pub type RowWork<'a, S, D> = dyn Fn(core::ops::Range<usize>, &mut S, &mut [D]) -> u32 + Sync + 'a;

/// Runs `work(range, scratch, rows)` over items `0 .. n`, item `i`'s output being the `per`
/// elements at `(i − range.start) · per` of `rows`: with `second` (the fork and the second
/// half's own scratch) in two halves at once, each on its own rows of `out`; otherwise all on
/// the calling thread with `first`. Each item runs the same code either way, so the results
/// are the same bits. Returns the sum of `work`'s counts.
pub fn split_rows<S: Send, D: Send>(
    n: usize,
    per: usize,
    first: &mut S,
    second: Option<(&dyn Fork, &mut S)>,
    out: &mut [D],
    work: &RowWork<'_, S, D>,
) -> u32 {
    let mid = n / 2;
    let split = match second {
        Some((f, s)) if n >= MIN_SPLIT_ROWS => out.split_at_mut_checked(mid * per).map(|o| (f, s, o)),
        _ => None,
    };
    let Some((f, s1, (o0, o1))) = split else { return work(0..n, first, out) };
    let (mut r0, mut r1) = (0, 0);
    f.join(&mut || r0 = work(0..mid, first, o0), &mut || r1 = work(mid..n, s1, o1));
    r0 + r1
}
