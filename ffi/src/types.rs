//! The `#[repr(C)]` structs of the C API and their conversions from and to the core's types.
//! Sizes and alignments are pinned on both sides: `_Static_assert`s in the header's trailer
//! (ffi/cbindgen.toml) and `tests/layout.rs`.

use core::ffi::c_char;

use kpbev_core::internal::model::config::{MAX_CLASSES, MAX_DETECTIONS_LIMIT, MAX_SCALES};
use kpbev_core::{Capacities, Config, Detection, FrameStats, Pose, Precision, RadarPoint, Renderer, StageTimes};

/// Bytes of every fixed name buffer: room for the longest name (63 bytes, the core's
/// `MAX_NAME_BYTES`) and its NUL, with spare bytes the layout keeps.
pub const KPBEV_NAME_CAPACITY: usize = 72;
/// Most scales a model renders: the length of the per-scale arrays.
pub const KPBEV_MAX_SCALES: usize = 4;
/// A layout of `kpbev_worst_case_sweep`: the points evenly over the whole grid, one a cell
/// (every conv tile active).
pub const KPBEV_LAYOUT_SPREAD: u32 = 0;
/// A layout of `kpbev_worst_case_sweep`: one point a cell in a square block at the grid's
/// centre (full neighbour lists).
pub const KPBEV_LAYOUT_PACKED: u32 = 1;
/// Most classes of a model.
pub const KPBEV_MAX_CLASSES: usize = 16;
/// Largest `max_detections` a detector accepts.
pub const KPBEV_MAX_DETECTIONS: u32 = 500;

// Every name the core holds fits, NUL-terminated.
const _: () = assert!(KPBEV_NAME_CAPACITY > kpbev_core::MAX_NAME_BYTES);
const _: () = assert!(KPBEV_MAX_SCALES == MAX_SCALES);
const _: () = assert!(KPBEV_MAX_CLASSES == MAX_CLASSES);
const _: () = assert!(KPBEV_MAX_DETECTIONS == MAX_DETECTIONS_LIMIT);

/// What the caller fixes at init.
#[allow(non_camel_case_types)]
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct kpbev_capacities {
    /// Sensors, with ids `0 .. max_sensors` (at least 1).
    pub max_sensors: u32,
    /// Sweeps kept per sensor (at least 1; 5 in the paper).
    pub sweeps_per_sensor: u32,
    /// Most points one `kpbev_push_sweep` may carry (at least 1).
    pub max_points_per_sweep: u32,
    /// Most boxes one `kpbev_detect` returns (1 ..= 500); its output array must be this long.
    pub max_detections: u32,
}

impl From<kpbev_capacities> for Capacities {
    fn from(c: kpbev_capacities) -> Capacities {
        Capacities {
            max_sensors: c.max_sensors,
            sweeps_per_sensor: c.sweeps_per_sensor,
            max_points_per_sweep: c.max_points_per_sweep,
            max_detections: c.max_detections,
        }
    }
}

impl From<Capacities> for kpbev_capacities {
    fn from(c: Capacities) -> kpbev_capacities {
        kpbev_capacities {
            max_sensors: c.max_sensors,
            sweeps_per_sensor: c.sweeps_per_sensor,
            max_points_per_sweep: c.max_points_per_sweep,
            max_detections: c.max_detections,
        }
    }
}

/// Rigid transform child → parent: translation (m) and unit quaternion `[w, x, y, z]`.
#[allow(non_camel_case_types)]
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct kpbev_pose {
    pub translation: [f64; 3],
    /// `w x y z`; its norm must be within 1e-3 of 1.
    pub rotation: [f64; 4],
}

impl From<kpbev_pose> for Pose {
    fn from(p: kpbev_pose) -> Pose {
        Pose { translation: p.translation, rotation: p.rotation }
    }
}

/// One radar return in the sensor frame: position (m), ego-motion compensated radial velocity
/// (m/s, positive = receding) and RCS (dBsm, or the sensor's magnitude).
#[allow(non_camel_case_types)]
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct kpbev_radar_point {
    pub x: f32,
    pub y: f32,
    pub v_r: f32,
    pub rcs: f32,
}

// `kpbev_push_sweep` reads the caller's array as the core's points in place: same layout.
const _: () = {
    use core::mem::{align_of, offset_of, size_of};
    assert!(size_of::<kpbev_radar_point>() == size_of::<RadarPoint>());
    assert!(align_of::<kpbev_radar_point>() == align_of::<RadarPoint>());
    assert!(offset_of!(kpbev_radar_point, x) == offset_of!(RadarPoint, x));
    assert!(offset_of!(kpbev_radar_point, y) == offset_of!(RadarPoint, y));
    assert!(offset_of!(kpbev_radar_point, v_r) == offset_of!(RadarPoint, v_r));
    assert!(offset_of!(kpbev_radar_point, rcs) == offset_of!(RadarPoint, rcs));
};

/// One detected object in the ego frame at the reference pose of `kpbev_detect`.
#[allow(non_camel_case_types)]
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct kpbev_detection {
    /// Box centre (m).
    pub x: f32,
    pub y: f32,
    /// Heading (rad, counter-clockwise from +x, in (−π, π]).
    pub yaw: f32,
    /// Extent along the heading and across it (m).
    pub length: f32,
    pub width: f32,
    /// Sigmoid confidence in [score_threshold, 1].
    pub score: f32,
    /// Index into the model's classes (`kpbev_class_name`).
    pub class_id: u32,
}

// `kpbev_detect` lets the core write the caller's array in place: same layout, field by field.
const _: () = {
    use core::mem::{align_of, offset_of, size_of};
    assert!(size_of::<kpbev_detection>() == 28 && size_of::<Detection>() == 28);
    assert!(align_of::<kpbev_detection>() == align_of::<Detection>());
    assert!(offset_of!(kpbev_detection, x) == offset_of!(Detection, x));
    assert!(offset_of!(kpbev_detection, y) == offset_of!(Detection, y));
    assert!(offset_of!(kpbev_detection, yaw) == offset_of!(Detection, yaw));
    assert!(offset_of!(kpbev_detection, length) == offset_of!(Detection, length));
    assert!(offset_of!(kpbev_detection, width) == offset_of!(Detection, width));
    assert!(offset_of!(kpbev_detection, score) == offset_of!(Detection, score));
    assert!(offset_of!(kpbev_detection, class_id) == offset_of!(Detection, class_id));
};

impl From<Detection> for kpbev_detection {
    fn from(d: Detection) -> kpbev_detection {
        kpbev_detection {
            x: d.x,
            y: d.y,
            yaw: d.yaw,
            length: d.length,
            width: d.width,
            score: d.score,
            class_id: d.class_id,
        }
    }
}

/// Counts of the last `kpbev_detect`: every drop and truncation the core makes is counted.
#[allow(non_camel_case_types)]
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct kpbev_frame_stats {
    /// Sweeps inside the frame's time window.
    pub sweeps_used: u32,
    /// Stored sweeps left out as too old or too new.
    pub sweeps_outside_window: u32,
    /// Points of the used sweeps, before any drop.
    pub points_in: u32,
    /// Points that reached the network.
    pub points_used: u32,
    /// Points dropped for a NaN or infinite value (raw, or a normalised feature that
    /// overflows an f16 model's precision).
    pub points_dropped_nonfinite: u32,
    /// Points dropped for lying outside the grid extent.
    pub points_dropped_outside_grid: u32,
    /// Anchors (non-empty cells) per scale; unused scales are 0.
    pub anchors: [u32; KPBEV_MAX_SCALES],
    /// Radius searches whose neighbour list hit the cap and kept only the nearest.
    pub neighbor_lists_truncated: u32,
    /// Head cells × classes with a score at or above the threshold.
    pub boxes_above_threshold: u32,
    /// Boxes entering NMS: the top-k cut's candidates whose decoded box is finite.
    pub boxes_before_nms: u32,
    /// Boxes written to the caller's array.
    pub boxes_after_nms: u32,
}

impl From<&FrameStats> for kpbev_frame_stats {
    fn from(s: &FrameStats) -> kpbev_frame_stats {
        kpbev_frame_stats {
            sweeps_used: s.sweeps_used,
            sweeps_outside_window: s.sweeps_outside_window,
            points_in: s.points_in,
            points_used: s.points_used,
            points_dropped_nonfinite: s.points_dropped_nonfinite,
            points_dropped_outside_grid: s.points_dropped_outside_grid,
            anchors: s.anchors,
            neighbor_lists_truncated: s.neighbor_lists_truncated,
            boxes_above_threshold: s.boxes_above_threshold,
            boxes_before_nms: s.boxes_before_nms,
            boxes_after_nms: s.boxes_after_nms,
        }
    }
}

/// Nanoseconds per stage of the last `kpbev_detect`, read from the clock of
/// `kpbev_set_clock`; all 0 without a clock.
#[allow(non_camel_case_types)]
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct kpbev_stage_times {
    /// Frame aggregation (transforms, dt, crop).
    pub aggregation_ns: u64,
    /// KPConv preprocessing (0 for presets without it).
    pub preprocessing_ns: u64,
    /// Renderer per scale (unused scales are 0).
    pub rendering_ns: [u64; KPBEV_MAX_SCALES],
    /// Backbone and FPN.
    pub backbone_ns: u64,
    /// Detection heads.
    pub heads_ns: u64,
    /// Decoding and NMS.
    pub nms_ns: u64,
    /// The whole `kpbev_detect`.
    pub total_ns: u64,
}

impl From<&StageTimes> for kpbev_stage_times {
    fn from(t: &StageTimes) -> kpbev_stage_times {
        kpbev_stage_times {
            aggregation_ns: t.aggregation_ns,
            preprocessing_ns: t.preprocessing_ns,
            rendering_ns: t.rendering_ns,
            backbone_ns: t.backbone_ns,
            heads_ns: t.heads_ns,
            nms_ns: t.nms_ns,
            total_ns: t.total_ns,
        }
    }
}

/// What a detector runs: the model's preset, grid and classes, and the capacities of init.
#[allow(non_camel_case_types)]
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct kpbev_model_info {
    /// Preset name from the model file, e.g. `kpbev-ms`; NUL-terminated.
    pub preset: [c_char; KPBEV_NAME_CAPACITY],
    /// `pointpillars` or `kpbev`; NUL-terminated.
    pub renderer: [c_char; 16],
    /// Grid extent `[x_min, x_max) × [y_min, y_max)` in the ego frame (m).
    pub x_min: f32,
    pub x_max: f32,
    pub y_min: f32,
    pub y_max: f32,
    /// Base cell size (m); scale i uses 2^i times it.
    pub cell: f32,
    /// Cells of the base grid along x and y.
    pub grid_width: u32,
    pub grid_height: u32,
    /// Scales rendered: 1 (single-scale) or 4 (multi-scale).
    pub scales: u32,
    /// KPConv preprocessing layers (0: none).
    pub preprocess_layers: u32,
    /// Classes; ids are `0 .. num_classes`.
    pub num_classes: u32,
    /// Storage bits of the weights: 32 (f32) or 16 (f16).
    pub weight_bits: u32,
    /// The capacities fixed at init.
    pub capacities: kpbev_capacities,
}

impl Default for kpbev_model_info {
    fn default() -> kpbev_model_info {
        kpbev_model_info {
            preset: [0; KPBEV_NAME_CAPACITY],
            renderer: [0; 16],
            x_min: 0.0,
            x_max: 0.0,
            y_min: 0.0,
            y_max: 0.0,
            cell: 0.0,
            grid_width: 0,
            grid_height: 0,
            scales: 0,
            preprocess_layers: 0,
            num_classes: 0,
            weight_bits: 0,
            capacities: kpbev_capacities::default(),
        }
    }
}

impl kpbev_model_info {
    /// The info of a detector's config, capacities and precision.
    pub fn new(cfg: &Config, caps: &Capacities, precision: Precision) -> kpbev_model_info {
        let mut info = kpbev_model_info::default();
        copy_name(&mut info.preset, cfg.preset.as_str());
        let renderer = match cfg.renderer {
            Renderer::PointPillars => "pointpillars",
            Renderer::Kpbev => "kpbev",
        };
        copy_name(&mut info.renderer, renderer);
        let g = &cfg.grid;
        info.x_min = g.x_min;
        info.x_max = g.x_max;
        info.y_min = g.y_min;
        info.y_max = g.y_max;
        info.cell = g.cell;
        info.grid_width = u32::try_from(g.width(0)).unwrap_or(u32::MAX);
        info.grid_height = u32::try_from(g.height(0)).unwrap_or(u32::MAX);
        info.scales = cfg.scales;
        info.preprocess_layers = cfg.preprocess.map_or(0, |p| p.layers);
        info.num_classes = cfg.num_classes;
        info.weight_bits = match precision {
            Precision::F32 => 32,
            Precision::F16 => 16,
        };
        info.capacities = (*caps).into();
        info
    }
}

/// Copies `s` into `dst` as a NUL-terminated C string: cut at the first NUL of `s` and at
/// `dst.len() - 1` bytes (a cut never splits a UTF-8 character); the rest is zeroed.
pub fn copy_name(dst: &mut [c_char], s: &str) {
    dst.fill(0);
    let room = dst.len().saturating_sub(1);
    let s = s.split('\0').next().unwrap_or("");
    let mut end = s.len().min(room);
    while !s.is_char_boundary(end) {
        end -= 1;
    }
    for (d, &b) in dst.iter_mut().zip(s.as_bytes().iter().take(end)) {
        *d = b as c_char;
    }
}
