//! Tests of the C API, called from Rust through the same `extern "C"` functions that C links
//! (one binary; modules inside). Real data comes from `../shared/datasets`; tests that need it
//! print why they skip when it is absent, and fail instead when `CI` is set
//! (`tests/datasets.rs`).

// Tests are host code: std paths are the natural ones here (the lint guards the library).
#![allow(clippy::std_instead_of_core)]

mod api;
mod common;
mod header;
mod layout;
mod status;
