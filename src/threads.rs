//! The host's side of the core's [`Fork`]: `join` runs one half on a persistent worker thread
//! (a one-thread rayon pool) and the other on the caller's, so a detector with
//! `set_fork(&two)` uses two cores for its convs and point loops (`kpbev bench --threads 2`).
//! Results are the same bits as on one thread. The worker lives as long as the `TwoThreads`:
//! a thread spawned per `join` (the first version, 5b9a407) made the smaller convs no faster
//! on two threads than on one in `benches/conv.rs`, and a two-worker pool's `join` from outside
//! the pool often ran both halves on one worker while the other slept. Here the caller never
//! waits to start its half, and the injected job wakes the worker.

use kpbev_core::Fork;

/// The caller's thread and one persistent worker.
pub struct TwoThreads {
    pool: rayon::ThreadPool,
}

impl TwoThreads {
    /// Starts the worker; fails only if the OS refuses a thread.
    pub fn new() -> Result<Self, String> {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(1)
            .thread_name(|_| "kpbev-fork".into())
            .build()
            .map_err(|e| format!("starting the worker thread: {e}"))?;
        Ok(TwoThreads { pool })
    }
}

impl Fork for TwoThreads {
    fn join(&self, a: &mut (dyn FnMut() + Send), b: &mut (dyn FnMut() + Send)) {
        // `a` on the worker, `b` here; returns when both are done. A panic in either half is
        // re-raised here, as if both had run on this thread.
        self.pool.in_place_scope(|s| {
            s.spawn(|_| a());
            b();
        });
    }
}
