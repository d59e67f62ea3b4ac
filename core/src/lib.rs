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
//! - A broken internal invariant (a bug of the core, never of the input) stops a debug build at
//!   a `debug_assert!` and is [`Error::Internal`] in release where the call returns a `Result`.
//!
//! `SPEC.md` (shared with the project) is the definition of what is computed; the network's
//! shape is written once, in its [`plan`], which every stage reads (`docs/architecture.md`).
//! The (private) modules are named after SPEC's stages and follow the data flow: `frame` →
//! `grid` → `point` → `render` → `nn` → `post`, called in order by [`Detector`].
#![no_std]
#![forbid(unsafe_code)]
#![deny(missing_docs)]
#![warn(unreachable_pub)]

#[allow(missing_docs)] // internal (see `internal` below): documented where it helps
mod arena;
mod backbone;
mod detector;
mod error;
mod frame;
#[allow(missing_docs)] // internal (see `internal` below): documented where it helps
mod grid;
mod model;
#[allow(missing_docs)] // internal (see `internal` below): documented where it helps
mod nn;
#[allow(missing_docs)] // internal (see `internal` below): documented where it helps
mod num;
mod par;
#[allow(missing_docs)] // internal (see `internal` below): documented where it helps
mod point;
mod pool;
mod post;
#[allow(missing_docs)] // internal (see `internal` below): documented where it helps
mod render;
mod stats;
#[cfg(test)]
mod test_rng;

pub use backbone::{Backbone, Grids};
pub use detector::arena_bytes;
pub use detector::{Capacities, Clock, Detection, Detector, Precision, RadarPoint};
pub use error::{Capacity, Error, InputFault, ModelFault, Name, MAX_NAME_BYTES};
pub use frame::pose::Pose;
pub use model::config::{
    Block, Config, Grid, GridKind, Group, Preprocess, Preset, Renderer, Size, MAX_DETECTIONS_LIMIT,
};
pub use model::{ModelFile, WeightDtype, WeightSizes};
pub use par::Fork;
pub use stats::{FrameStats, StageTimes};

/// The network's plan (`docs/architecture.md`): its layers and its CNN as ops over named
/// slots, built from a [`Config`]. What another [`Backbone`] reads to run the CNN.
pub mod plan {
    pub use crate::model::plan::*;
}

/// The frame that fills every capacity, one sweep at a time into the caller's buffer: what a
/// worst-case latency bound is measured on ([`worst_case::sweep`]).
pub mod worst_case {
    pub use crate::frame::worst_case::{sweep, Layout, FRAME_US};
}

/// The stages, kernels and buffers behind the API, for the project's own benches, tests,
/// host tools and backends. Not a stable API: anything here may change in any release.
#[doc(hidden)]
pub mod internal {
    #[allow(missing_docs)]
    pub mod arena {
        pub use crate::arena::*;
    }
    #[allow(missing_docs)]
    pub mod backbone {
        pub use crate::backbone::*;
    }
    #[allow(missing_docs)]
    pub mod detector {
        pub use crate::detector::*;
    }
    #[allow(missing_docs)]
    pub mod error {
        pub use crate::error::*;
    }
    #[allow(missing_docs)]
    pub mod frame {
        pub use crate::frame::*;
    }
    #[allow(missing_docs)]
    pub mod grid {
        pub use crate::grid::*;
    }
    #[allow(missing_docs)]
    pub mod model {
        pub use crate::model::*;
    }
    #[allow(missing_docs)]
    pub mod nn {
        pub use crate::nn::*;
    }
    #[allow(missing_docs)]
    pub mod num {
        pub use crate::num::*;
    }
    #[allow(missing_docs)]
    pub mod par {
        pub use crate::par::*;
    }
    #[allow(missing_docs)]
    pub mod point {
        pub use crate::point::*;
    }
    #[allow(missing_docs)]
    pub mod pool {
        pub use crate::pool::*;
    }
    #[allow(missing_docs)]
    pub mod post {
        pub use crate::post::*;
    }
    #[allow(missing_docs)]
    pub mod render {
        pub use crate::render::*;
    }
    #[allow(missing_docs)]
    pub mod stats {
        pub use crate::stats::*;
    }
}
