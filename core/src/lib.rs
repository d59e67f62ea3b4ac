//! # kpbev-core
//!
//! The multi-scale KPPillarsBEV family of radar object detectors (Köhler et al. 2023) as a
//! `no_std`, allocation-free inference core.
//!
//! The contract, in prose:
//! - [`arena_bytes`] says exactly how many bytes a [`Detector`] needs for a model file and
//!   [`Capacities`]; [`Detector::new`] takes one byte slice of at least that size, at any
//!   alignment, validates the whole model, folds BatchNorm and packs the weights into it. The
//!   model bytes may be dropped afterwards. Nothing is ever allocated on the heap.
//! - [`Detector::push_sweep`] stores one radar sweep of one sensor in that sensor's ring;
//!   [`Detector::detect`] aggregates the frame (SPEC 1), renders the BEV grids, runs the
//!   backbone, FPN and heads, decodes and NMS-filters the boxes into the caller's slice.
//! - Every rejected call returns a typed [`Error`] and leaves the detector as it was.
//! - Every loop is bounded by a capacity; the same inputs give bit-identical outputs on the same
//!   build, whatever the arena's address.
//!
//! `SPEC.md` (shared with the project) is the definition of what is computed; the modules are
//! named after its stages and follow the data flow: `frame` → `grid` → `point` → `render` →
//! `nn` → `post`, called in order by [`Detector`].
#![no_std]
#![forbid(unsafe_code)]
#![allow(missing_docs)]

pub mod arena;
pub mod backbone;
pub mod detector;
pub mod error;
pub mod frame;
pub mod grid;
pub mod model;
pub mod nn;
pub mod num;
pub mod par;
pub mod point;
pub mod post;
pub mod render;
pub mod stats;

pub use backbone::{Backbone, Grids};
pub use detector::arena_bytes;
pub use detector::{Capacities, Clock, Detection, Detector, Precision, RadarPoint};
pub use error::{Capacity, Error, InputFault, ModelFault, Name};
pub use frame::pose::Pose;
pub use model::config::{Block, Config, GridKind, Preset, Renderer, Size};
pub use par::Fork;
pub use stats::{FrameStats, StageTimes};
