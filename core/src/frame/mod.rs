//! From sweeps to a frame: poses, per-sensor sweep rings, aggregation (SPEC 1).

pub mod aggregate;
pub mod pose;
pub mod sweeps;
pub mod worst_case;
