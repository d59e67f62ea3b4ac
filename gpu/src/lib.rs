//! `kpbev-gpu`: the backbone, FPN and heads of a kpbev model as wgpu compute shaders.
//!
//! The core stays `no_std` and runs every CPU stage (aggregation, preprocessing, rendering,
//! decoding, NMS) in its arena; this crate plugs in through `kpbev_core::Backbone`:
//!
//! ```no_run
//! # fn main() -> Result<(), kpbev_gpu::GpuError> {
//! # let model: Vec<u8> = Vec::new();
//! let caps = kpbev_core::Capacities { max_sensors: 5, sweeps_per_sensor: 5, max_points_per_sweep: 128, max_detections: 500 };
//! let mut gpu = kpbev_gpu::WgpuBackbone::new(&model)?; // WGPU_BACKEND, WGPU_ADAPTER_NAME
//! let mut arena = vec![0u8; kpbev_core::arena_bytes(&model, &caps)?];
//! let mut det = kpbev_core::Detector::new(&model, &caps, &mut arena)?;
//! det.set_backbone(&mut gpu);
//! # Ok(()) }
//! ```
//!
//! Weights are folded once (the core's `pack`) and uploaded at init; activations live in
//! the buffers of [`plan`] (the CPU arena's buffers, planned by lifetime); a frame is one
//! command buffer and one readback. No atomics: two runs give the same bits.

#![forbid(unsafe_code)]

pub mod adapter;
pub mod backbone;
pub mod error;
pub mod plan;

pub use adapter::{describe, select_adapter};
pub use backbone::{GpuPrecision, GpuTimes, WgpuBackbone};
pub use error::GpuError;
