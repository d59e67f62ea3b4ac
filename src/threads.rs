//! The host's side of the core's [`Fork`]: `join` runs one half on a scoped thread and the
//! other on the caller's, so a detector with `set_fork(&TwoThreads)` uses two cores for its
//! convs (`kpbev bench --threads 2`). Results are the same bits as on one thread.

use kpbev_core::Fork;

/// Two threads: the caller's and one scoped thread per `join`.
pub struct TwoThreads;

impl Fork for TwoThreads {
    fn join(&self, a: &mut (dyn FnMut() + Send), b: &mut (dyn FnMut() + Send)) {
        std::thread::scope(|s| {
            let h = s.spawn(a);
            b();
            // A panic in `a` is re-raised here, as if both had run on this thread.
            if let Err(e) = h.join() {
                std::panic::resume_unwind(e);
            }
        });
    }
}
