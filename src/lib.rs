//! # kpbev (host side)
//!
//! The std tools around [`kpbev_core`]: writing model files (random-weight models for tests
//! and demos), reading datasets (Astyx HiRes2019), and the `kpbev` command line.

pub mod arena;
pub mod astyx;
pub mod bench;
pub mod canvas;
pub mod demo;
pub mod eval;
pub mod fuzz_input;
pub mod model_file;
pub mod nuscenes;
pub mod nuscenes_run;
pub mod pcd;
pub mod peak;
pub mod progress;
pub mod render;
pub mod results;
pub mod rng;
pub mod sim;
pub mod threads;
pub mod vod;
pub mod worst_case;

pub use kpbev_core as core;
