//! The host's side of the core's [`Fork`]: a persistent pool of two worker threads (rayon)
//! whose `join` runs the two halves at once, so a detector with `set_fork(&two)` uses two cores
//! for its convs and point loops (`kpbev bench --threads 2`). Results are the same bits as on
//! one thread. The workers live as long as the `TwoThreads`: a thread spawned per `join` (the
//! first version) cost 50–300 µs per conv on this VM and often started on the caller's core,
//! which made the smaller convs no faster on two threads than on one.

use kpbev_core::Fork;

/// Two persistent worker threads.
pub struct TwoThreads {
    pool: rayon::ThreadPool,
}

impl TwoThreads {
    /// Starts the two workers; fails only if the OS refuses a thread.
    pub fn new() -> Result<Self, String> {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(1)
            .thread_name(|i| format!("kpbev-fork-{i}"))
            .build()
            .map_err(|e| format!("starting the two worker threads: {e}"))?;
        Ok(TwoThreads { pool })
    }
}

impl Fork for TwoThreads {
    fn join(&self, a: &mut (dyn FnMut() + Send), b: &mut (dyn FnMut() + Send)) {
        // A panic in either half is re-raised here, as if both had run on this thread.
        self.pool.in_place_scope(|s| {
            s.spawn(|_| a());
            b();
        });
    }
}
