//! # kpbev (Python)
//!
//! The Python package of the deployable core: `kpbev.Detector` wraps [`kpbev_core::Detector`]
//! (the same code the C API and the CLI run, so the same inputs give the same bits), plus the
//! host crate's dataset readers (Astyx HiRes2019, nuScenes radar PCDs) and its nuScenes
//! detection metric, so that a notebook can run and score a model without the CLI.
//!
//! - Ownership: the core's `Detector<'a>` borrows its arena mutably. [`detector::Owned`] keeps
//!   the heap arena and the detector that borrows it in one struct with `ouroboros` (the
//!   arena is boxed, so it never moves, and is dropped after the detector); this crate writes
//!   no `unsafe` of its own. The C API does the same by hand (`ffi/src/handle.rs`).
//! - Threads: `detect` releases the GIL (`Python::detach`, PyO3's new name of
//!   `allow_threads`). A detector sits behind a `Mutex`, so two Python threads that share one
//!   take turns, and detectors of different threads run in parallel.
//! - Errors: `kpbev.Error` and one subclass per core `Error` variant, with the core's message
//!   (its `Display`) and the C status code as the class attribute `status`.

use pyo3::prelude::*;

mod convert;
mod data;
mod detector;
mod errors;
mod metric;

/// The module `kpbev`.
#[pymodule(name = "kpbev")]
fn kpbev_module(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    errors::register(m)?;
    m.add("DETECTION_DTYPE", convert::detection_dtype(m.py())?)?;
    m.add("ASTYX_EXTENT", kpbev::astyx::EXTENT)?;
    m.add_class::<detector::PyDetector>()?;
    m.add_function(wrap_pyfunction!(detector::arena_bytes, m)?)?;
    m.add_function(wrap_pyfunction!(data::random_model, m)?)?;
    m.add_function(wrap_pyfunction!(data::read_astyx, m)?)?;
    m.add_function(wrap_pyfunction!(data::astyx_ground_truth, m)?)?;
    m.add_function(wrap_pyfunction!(data::read_nuscenes_pcd, m)?)?;
    m.add_function(wrap_pyfunction!(metric::results_boxes, m)?)?;
    m.add_function(wrap_pyfunction!(metric::evaluate, m)?)?;
    Ok(())
}
