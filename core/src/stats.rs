//! What the last `detect` did: counts for the caller's monitoring, and per-stage times.

use crate::model::config::MAX_SCALES;

/// Counts of the last frame. Every drop and truncation the core makes is counted here.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct FrameStats {
    /// Sweeps inside the time window of the frame.
    pub sweeps_used: u32,
    /// Stored sweeps left out as too old or too new.
    pub sweeps_outside_window: u32,
    /// Points of the used sweeps, before any drop.
    pub points_in: u32,
    /// Points that reached the network.
    pub points_used: u32,
    /// Points dropped for a NaN or infinite value (raw, or a normalised feature that
    /// overflows the grid's precision).
    pub points_dropped_nonfinite: u32,
    /// Points dropped for lying outside the grid extent (in the reference ego frame).
    pub points_dropped_outside_grid: u32,
    /// Anchors (non-empty cells) per scale.
    pub anchors: [u32; MAX_SCALES],
    /// Radius searches whose neighbour list hit `max_neighbors` and kept only the nearest.
    pub neighbor_lists_truncated: u32,
    /// Head cells × classes with a score at or above the threshold.
    pub boxes_above_threshold: u32,
    /// Boxes entering NMS: the top-k cut's candidates whose decoded box is finite.
    pub boxes_before_nms: u32,
    /// Boxes written to the caller's slice.
    pub boxes_after_nms: u32,
}

/// Nanoseconds per stage of the last `detect`, read from the caller's [`crate::Clock`];
/// all zero without a clock.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct StageTimes {
    /// Gathering the sweeps into the frame (poses, Δt, crop).
    pub aggregation_ns: u64,
    /// The KPConv preprocessing (0 without it).
    pub preprocessing_ns: u64,
    /// Anchors and renderer, per scale.
    pub rendering_ns: [u64; MAX_SCALES],
    /// Backbone and FPN (or the whole plugged-in backbone).
    pub backbone_ns: u64,
    /// The detection heads (0 with a plugged-in backbone).
    pub heads_ns: u64,
    /// Decoding and NMS.
    pub nms_ns: u64,
    /// The whole `detect`.
    pub total_ns: u64,
}
