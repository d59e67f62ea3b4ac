//! # kpbev (host side)
//!
//! The std tools around [`kpbev_core`]: writing model files (random-weight models for tests
//! and demos), reading datasets (Astyx HiRes2019), and the `kpbev` command line.

pub mod astyx;
pub mod canvas;
pub mod demo;
pub mod eval;
pub mod model_file;
pub mod pcd;
pub mod render;
pub mod results;
pub mod rng;

pub use kpbev_core as core;
