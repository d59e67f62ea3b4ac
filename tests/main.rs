//! Integration tests of kpbev (one binary; modules inside). Real data comes from
//! `../shared/datasets`; tests that need it print why they skip when it is absent, and fail
//! instead when `CI` is set (`datasets.rs`, through `common`).

mod alloc_count;
mod cli;
mod common;
mod core_api;
mod core_arena;
mod core_bad_input;
mod core_determinism;
mod core_f16;
mod core_sparse;
mod core_stages;
mod core_threads;
mod core_zero_heap;
mod eval_devkit;
mod fuzz_regressions;
mod golden_parity;
#[cfg(feature = "gpu")]
mod gpu_backend;
mod hand_cases;
mod model_format;
mod neighbors;
mod nuscenes_reader;
mod properties;
mod sim;
mod vod_reader;
mod worst_case;
