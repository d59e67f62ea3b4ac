//! The `kpbev.config` JSON (see `docs/model-format.md`): [`parse`] reads it into a [`Config`]
//! and [`write_json`] writes one back in the same layout. Parsing checks types and ranges
//! only; the caller runs [`Config::validate`] for the semantic checks.
//!
//! Required: `grid` (all five fields), `scales`, `renderer`, `classes`, `groups` (each with
//! `classes`), and `kpbev` (both fields) when the renderer is `"kpbev"`. Every other field is
//! optional, with the defaults of the doc; `null` means "absent" only for `kpbev` and
//! `preprocess`. Unknown fields are ignored.

use core::fmt::{self, Write};

use crate::error::{Error, ModelFault, Name};
use crate::model::config::{
    Block, Config, GridKind, Group, Preprocess, Preset, Renderer, Size, MAX_CLASSES, MAX_GROUPS, RAW_FEATURES,
    REG_OUTPUTS, STAGES,
};
use crate::model::json::{JsonKind, JsonValue};

/// Longest class or preset name, in bytes: the one name limit of the core.
const MAX_NAME: usize = crate::error::MAX_NAME_BYTES;

const DEFAULT_GROUP: Group =
    Group { first_class: 0, num_classes: 0, reg_mean: [0.0; REG_OUTPUTS], reg_std: [1.0; REG_OUTPUTS] };

fn bad(field: &str) -> Error {
    Error::model(ModelFault::BadConfig, field)
}

fn bad_name(field: Name) -> Error {
    Error::InvalidModel { fault: ModelFault::BadConfig, tensor: field }
}

fn as_f32(v: JsonValue<'_>, path: &str) -> Result<f32, Error> {
    v.as_f32().ok_or_else(|| bad(path))
}

fn as_u32(v: JsonValue<'_>, path: &str) -> Result<u32, Error> {
    v.as_u64().and_then(|x| u32::try_from(x).ok()).ok_or_else(|| bad(path))
}

fn as_u64(v: JsonValue<'_>, path: &str) -> Result<u64, Error> {
    v.as_u64().ok_or_else(|| bad(path))
}

fn as_f32s<const N: usize>(v: JsonValue<'_>, path: &str) -> Result<[f32; N], Error> {
    if v.kind() != JsonKind::Array || v.len() != N {
        return Err(bad(path));
    }
    let mut out = [0.0; N];
    for (i, o) in out.iter_mut().enumerate() {
        *o = v.index(i).and_then(|x| x.as_f32()).ok_or_else(|| bad(path))?;
    }
    Ok(out)
}

fn as_u32s<const N: usize>(v: JsonValue<'_>, path: &str) -> Result<[u32; N], Error> {
    if v.kind() != JsonKind::Array || v.len() != N {
        return Err(bad(path));
    }
    let mut out = [0; N];
    for (i, o) in out.iter_mut().enumerate() {
        *o = as_u32(v.index(i).ok_or_else(|| bad(path))?, path)?;
    }
    Ok(out)
}

/// A string of at most [`MAX_NAME`] bytes.
fn as_name(v: JsonValue<'_>, path: &str) -> Result<Name, Error> {
    let mut buf = [0u8; MAX_NAME];
    let n = v.copy_str(&mut buf).ok_or_else(|| bad(path))?;
    let s = core::str::from_utf8(buf.get(..n).unwrap_or(&[])).map_err(|_| bad(path))?;
    Ok(Name::new(s))
}

/// Field `key` of `obj` read by `read`, or `default` if absent (or `obj` is absent).
fn opt<'a, T>(
    obj: Option<JsonValue<'a>>,
    key: &str,
    path: &str,
    default: T,
    read: fn(JsonValue<'a>, &str) -> Result<T, Error>,
) -> Result<T, Error> {
    match obj.and_then(|o| o.get(key)) {
        None => Ok(default),
        Some(v) => read(v, path),
    }
}

/// Field `key` of `obj` read by `read`; `BadConfig(path)` if absent.
fn req<'a, T>(
    obj: JsonValue<'a>,
    key: &str,
    path: &str,
    read: fn(JsonValue<'a>, &str) -> Result<T, Error>,
) -> Result<T, Error> {
    read(obj.get(key).ok_or_else(|| bad(path))?, path)
}

/// An optional sub-object: absent is `None`, anything but an object is an error.
fn section<'a>(root: &JsonValue<'a>, key: &str) -> Result<Option<JsonValue<'a>>, Error> {
    match root.get(key) {
        None => Ok(None),
        Some(v) if v.kind() == JsonKind::Object => Ok(Some(v)),
        Some(_) => Err(bad(key)),
    }
}

/// An optional sub-object that may also be `null`.
fn nullable<'a>(root: &JsonValue<'a>, key: &str) -> Result<Option<JsonValue<'a>>, Error> {
    match root.get(key) {
        Some(v) if v.is_null() => Ok(None),
        _ => section(root, key),
    }
}

fn indexed(base: &str, i: usize, field: &str) -> Name {
    let mut n = Name::new(base);
    n.push("[");
    n.push_u32(i as u32);
    n.push("]");
    n.push(field);
    n
}

impl Config {
    /// Reads the config from the `kpbev.config` JSON object (see `docs/model-format.md`):
    /// `parse`. Defined here, not in `config.rs`, so that the config does not import its
    /// JSON reader (which imports the config).
    pub fn from_json(root: &JsonValue<'_>) -> Result<Config, Error> {
        parse(root)
    }
}

/// Reads the config object (see the module doc for what is required).
pub(crate) fn parse(root: &JsonValue<'_>) -> Result<Config, Error> {
    if root.kind() != JsonKind::Object {
        return Err(bad("kpbev.config"));
    }
    let mut cfg = Config::preset(Preset::PointPillarsSs, GridKind::Astyx, Size::Paper);
    cfg.groups = [DEFAULT_GROUP; MAX_GROUPS];
    cfg.class_names = [Name::EMPTY; MAX_CLASSES];
    cfg.preset = opt(Some(*root), "preset", "preset", Name::EMPTY, as_name)?;

    let grid = section(root, "grid")?.ok_or_else(|| bad("grid"))?;
    cfg.grid.x_min = req(grid, "x_min", "grid.x_min", as_f32)?;
    cfg.grid.x_max = req(grid, "x_max", "grid.x_max", as_f32)?;
    cfg.grid.y_min = req(grid, "y_min", "grid.y_min", as_f32)?;
    cfg.grid.y_max = req(grid, "y_max", "grid.y_max", as_f32)?;
    cfg.grid.cell = req(grid, "cell", "grid.cell", as_f32)?;
    cfg.scales = req(*root, "scales", "scales", as_u32)?;

    let renderer = root.get("renderer").ok_or_else(|| bad("renderer"))?;
    cfg.renderer = if renderer.str_eq("pointpillars") {
        Renderer::PointPillars
    } else if renderer.str_eq("kpbev") {
        Renderer::Kpbev
    } else {
        return Err(bad("renderer"));
    };
    let r = Some(*root);
    cfg.render_channels = opt(r, "render_channels", "render_channels", cfg.render_channels, as_u32)?;
    match nullable(root, "kpbev")? {
        Some(k) => {
            cfg.kpbev_rho = req(k, "rho", "kpbev.rho", as_f32)?;
            cfg.kpbev_rho_k = req(k, "rho_k", "kpbev.rho_k", as_f32)?;
        }
        None if cfg.renderer == Renderer::Kpbev => return Err(bad("kpbev")),
        None => {}
    }
    cfg.preprocess = match nullable(root, "preprocess")? {
        None => None,
        Some(p) => {
            let p = Some(p);
            Some(Preprocess {
                layers: opt(p, "layers", "preprocess.layers", 3, as_u32)?,
                channels: opt(p, "channels", "preprocess.channels", 64, as_u32)?,
                rho: opt(p, "rho", "preprocess.rho", 2.5, as_f32)?,
                rho_k: opt(p, "rho_k", "preprocess.rho_k", 1.0, as_f32)?,
            })
        }
    };
    cfg.kernel_points = opt(r, "kernel_points", "kernel_points", cfg.kernel_points, as_u32)?;
    cfg.max_neighbors = opt(r, "max_neighbors", "max_neighbors", cfg.max_neighbors, as_u32)?;
    cfg.feature_mean = opt(r, "feature_mean", "feature_mean", cfg.feature_mean, as_f32s::<RAW_FEATURES>)?;
    cfg.feature_std = opt(r, "feature_std", "feature_std", cfg.feature_std, as_f32s::<RAW_FEATURES>)?;
    cfg.max_age_us = opt(r, "max_age_us", "max_age_us", cfg.max_age_us, as_u64)?;
    cfg.max_lead_us = opt(r, "max_lead_us", "max_lead_us", cfg.max_lead_us, as_u64)?;
    cfg.bn_eps = opt(r, "bn_eps", "bn_eps", cfg.bn_eps, as_f32)?;

    let b = section(root, "backbone")?;
    if let Some(block) = b.and_then(|b| b.get("block")) {
        cfg.block = if block.str_eq("basic") {
            Block::Basic
        } else if block.str_eq("bottleneck") {
            Block::Bottleneck
        } else {
            return Err(bad("backbone.block"));
        };
    }
    cfg.stem_convs = opt(b, "stem_convs", "backbone.stem_convs", cfg.stem_convs, as_u32)?;
    cfg.stem_channels = opt(b, "stem_channels", "backbone.stem_channels", cfg.stem_channels, as_u32)?;
    cfg.stage_blocks = opt(b, "blocks", "backbone.blocks", cfg.stage_blocks, as_u32s::<STAGES>)?;
    cfg.stage_widths = opt(b, "widths", "backbone.widths", cfg.stage_widths, as_u32s::<STAGES>)?;

    let f = section(root, "fpn")?;
    cfg.fpn_channels = opt(f, "channels", "fpn.channels", cfg.fpn_channels, as_u32)?;
    let stride = opt(f, "head_stride", "fpn.head_stride", 1u32 << cfg.head_stride_log2, as_u32)?;
    cfg.head_stride_log2 = match stride {
        2 => 1,
        4 => 2,
        8 => 3,
        16 => 4,
        _ => return Err(bad("fpn.head_stride")),
    };
    let h = section(root, "head")?;
    cfg.head_channels = opt(h, "channels", "head.channels", cfg.head_channels, as_u32)?;
    cfg.head_convs = opt(h, "convs", "head.convs", cfg.head_convs, as_u32)?;

    let classes = root.get("classes").filter(|c| c.kind() == JsonKind::Array).ok_or_else(|| bad("classes"))?;
    let n = classes.len();
    if n > MAX_CLASSES {
        return Err(Error::unsupported("more classes than MAX_CLASSES"));
    }
    for (i, slot) in cfg.class_names.iter_mut().enumerate().take(n) {
        *slot = as_name(classes.index(i).ok_or_else(|| bad("classes"))?, "classes")?;
    }
    cfg.num_classes = n as u32;

    let groups = root.get("groups").filter(|g| g.kind() == JsonKind::Array).ok_or_else(|| bad("groups"))?;
    let n = groups.len();
    if n > MAX_GROUPS {
        return Err(Error::unsupported("more class groups than MAX_GROUPS"));
    }
    let mut first = 0u32;
    for (i, slot) in cfg.groups.iter_mut().enumerate().take(n) {
        let g = groups
            .index(i)
            .filter(|g| g.kind() == JsonKind::Object)
            .ok_or_else(|| bad_name(indexed("groups", i, "")))?;
        let num = g.get("classes").and_then(|c| c.as_u64()).and_then(|c| u32::try_from(c).ok());
        let num = num.ok_or_else(|| bad_name(indexed("groups", i, ".classes")))?;
        let g = Some(g);
        let mean = opt(g, "reg_mean", "", DEFAULT_GROUP.reg_mean, as_f32s::<REG_OUTPUTS>);
        let std = opt(g, "reg_std", "", DEFAULT_GROUP.reg_std, as_f32s::<REG_OUTPUTS>);
        *slot = Group {
            first_class: first,
            num_classes: num,
            reg_mean: mean.map_err(|_| bad_name(indexed("groups", i, ".reg_mean")))?,
            reg_std: std.map_err(|_| bad_name(indexed("groups", i, ".reg_std")))?,
        };
        first = first.checked_add(num).ok_or_else(|| bad_name(indexed("groups", i, ".classes")))?;
    }
    cfg.num_groups = n as u32;

    cfg.score_threshold = opt(r, "score_threshold", "score_threshold", cfg.score_threshold, as_f32)?;
    cfg.nms_iou = opt(r, "nms_iou", "nms_iou", cfg.nms_iou, as_f32)?;
    cfg.pre_nms_top_k = opt(r, "pre_nms_top_k", "pre_nms_top_k", cfg.pre_nms_top_k, as_u32)?;
    Ok(cfg)
}

/// A JSON string literal.
fn string<W: Write>(out: &mut W, s: &str) -> fmt::Result {
    out.write_char('"')?;
    for c in s.chars() {
        match c {
            '"' => out.write_str("\\\"")?,
            '\\' => out.write_str("\\\\")?,
            c if (c as u32) < 0x20 => write!(out, "\\u{:04x}", c as u32)?,
            c => out.write_char(c)?,
        }
    }
    out.write_char('"')
}

/// An `f32` in its shortest text that reads back exactly; `Err` for NaN or infinity.
fn num<W: Write>(out: &mut W, v: f32) -> fmt::Result {
    if !v.is_finite() {
        return Err(fmt::Error);
    }
    write!(out, "{v:?}")
}

fn nums<W: Write>(out: &mut W, vs: &[f32]) -> fmt::Result {
    out.write_char('[')?;
    for (i, &v) in vs.iter().enumerate() {
        if i > 0 {
            out.write_str(", ")?;
        }
        num(out, v)?;
    }
    out.write_char(']')
}

fn ints<W: Write>(out: &mut W, vs: &[u32]) -> fmt::Result {
    out.write_char('[')?;
    for (i, v) in vs.iter().enumerate() {
        if i > 0 {
            out.write_str(", ")?;
        }
        write!(out, "{v}")?;
    }
    out.write_char(']')
}

/// Writes `cfg` as the `kpbev.config` JSON (every field, the layout of `docs/model-format.md`)
/// such that `parse` gives back an identical `Config`. `Err` if `cfg` holds a NaN or an
/// infinity or a head stride beyond `u32` (a validated config holds neither).
pub fn write_json<W: Write>(cfg: &Config, out: &mut W) -> fmt::Result {
    out.write_str("{\"preset\": ")?;
    string(out, cfg.preset.as_str())?;
    let g = &cfg.grid;
    out.write_str(", \"grid\": {\"x_min\": ")?;
    num(out, g.x_min)?;
    out.write_str(", \"x_max\": ")?;
    num(out, g.x_max)?;
    out.write_str(", \"y_min\": ")?;
    num(out, g.y_min)?;
    out.write_str(", \"y_max\": ")?;
    num(out, g.y_max)?;
    out.write_str(", \"cell\": ")?;
    num(out, g.cell)?;
    let renderer = match cfg.renderer {
        Renderer::PointPillars => "pointpillars",
        Renderer::Kpbev => "kpbev",
    };
    write!(out, "}},\n \"scales\": {}, \"renderer\": \"{renderer}\"", cfg.scales)?;
    write!(out, ", \"render_channels\": {}, \"kpbev\": {{\"rho\": ", cfg.render_channels)?;
    num(out, cfg.kpbev_rho)?;
    out.write_str(", \"rho_k\": ")?;
    num(out, cfg.kpbev_rho_k)?;
    out.write_str("},\n \"preprocess\": ")?;
    match cfg.preprocess {
        None => out.write_str("null")?,
        Some(p) => {
            write!(out, "{{\"layers\": {}, \"channels\": {}, \"rho\": ", p.layers, p.channels)?;
            num(out, p.rho)?;
            out.write_str(", \"rho_k\": ")?;
            num(out, p.rho_k)?;
            out.write_char('}')?;
        }
    }
    write!(out, ",\n \"kernel_points\": {}, \"max_neighbors\": {}", cfg.kernel_points, cfg.max_neighbors)?;
    out.write_str(",\n \"feature_mean\": ")?;
    nums(out, &cfg.feature_mean)?;
    out.write_str(", \"feature_std\": ")?;
    nums(out, &cfg.feature_std)?;
    write!(out, ",\n \"max_age_us\": {}, \"max_lead_us\": {}, \"bn_eps\": ", cfg.max_age_us, cfg.max_lead_us)?;
    num(out, cfg.bn_eps)?;
    let block = match cfg.block {
        Block::Basic => "basic",
        Block::Bottleneck => "bottleneck",
    };
    write!(out, ",\n \"backbone\": {{\"block\": \"{block}\", \"stem_convs\": {}", cfg.stem_convs)?;
    write!(out, ", \"stem_channels\": {}, \"blocks\": ", cfg.stem_channels)?;
    ints(out, &cfg.stage_blocks)?;
    out.write_str(", \"widths\": ")?;
    ints(out, &cfg.stage_widths)?;
    let stride = 1u32.checked_shl(cfg.head_stride_log2).ok_or(fmt::Error)?;
    write!(out, "}},\n \"fpn\": {{\"channels\": {}, \"head_stride\": {stride}}}", cfg.fpn_channels)?;
    write!(out, ",\n \"head\": {{\"channels\": {}, \"convs\": {}}}", cfg.head_channels, cfg.head_convs)?;
    out.write_str(",\n \"classes\": [")?;
    let names = cfg.class_names.get(..cfg.num_classes as usize).unwrap_or(&cfg.class_names);
    for (i, n) in names.iter().enumerate() {
        if i > 0 {
            out.write_str(", ")?;
        }
        string(out, n.as_str())?;
    }
    out.write_str("],\n \"groups\": [")?;
    for (i, grp) in cfg.groups().iter().enumerate() {
        if i > 0 {
            out.write_str(",")?;
        }
        write!(out, "\n  {{\"classes\": {}, \"reg_mean\": ", grp.num_classes)?;
        nums(out, &grp.reg_mean)?;
        out.write_str(", \"reg_std\": ")?;
        nums(out, &grp.reg_std)?;
        out.write_char('}')?;
    }
    out.write_str("],\n \"score_threshold\": ")?;
    num(out, cfg.score_threshold)?;
    out.write_str(", \"nms_iou\": ")?;
    num(out, cfg.nms_iou)?;
    write!(out, ", \"pre_nms_top_k\": {}}}", cfg.pre_nms_top_k)
}

#[cfg(test)]
mod tests {
    extern crate std;
    use super::*;
    use crate::model::json::JsonDoc;
    use std::format;
    use std::string::String;

    fn json(cfg: &Config) -> String {
        let mut s = String::new();
        write_json(cfg, &mut s).unwrap();
        s
    }

    fn parse_str(s: &str) -> Result<Config, Error> {
        let root = JsonDoc::new(s.as_bytes(), false).root().expect("valid JSON");
        parse(&root)
    }

    /// `s` as the inside of a JSON string literal (how the safetensors metadata holds it).
    fn escape(s: &str) -> String {
        let mut lit = String::new();
        string(&mut lit, s).unwrap();
        lit[1..lit.len() - 1].into()
    }

    fn field(name: &str) -> Error {
        Error::InvalidModel { fault: ModelFault::BadConfig, tensor: Name::new(name) }
    }

    fn nuscenes() -> String {
        json(&Config::preset(Preset::KpPillarsBevMs, GridKind::Nuscenes, Size::Paper))
    }

    #[test]
    fn round_trips_every_preset() {
        for p in Preset::ALL {
            for g in [GridKind::Nuscenes, GridKind::Astyx] {
                for s in [Size::Paper, Size::Compact] {
                    let cfg = Config::preset(p, g, s);
                    cfg.validate().unwrap();
                    let text = json(&cfg);
                    let back = parse_str(&text).unwrap();
                    assert_eq!(back, cfg, "{text}");
                    back.validate().unwrap();
                    // The same text escaped inside a string literal, as in the model file.
                    let esc = escape(&text);
                    let root = JsonDoc::new(esc.as_bytes(), true).root().unwrap();
                    assert_eq!(parse(&root).unwrap(), cfg);
                }
            }
        }
    }

    #[test]
    fn round_trips_odd_values() {
        let mut cfg = Config::preset(Preset::KpbevSs, GridKind::Nuscenes, Size::Compact);
        cfg.grid.cell = 0.1;
        cfg.bn_eps = 1e-5;
        cfg.kpbev_rho = 1.0 / 3.0;
        cfg.kpbev_rho_k = f32::MIN_POSITIVE;
        cfg.feature_mean = [-0.0, 1e-7, 123456.79, -3.4028235e38, 0.3];
        cfg.feature_std = [f32::EPSILON, 1e30, 7.0, 0.1 + 0.2, 1.0e-45];
        cfg.max_age_us = u64::MAX;
        cfg.groups[0].reg_mean = [0.1, -0.2, 1.5, 2.25, -1e-3, 9.999999];
        cfg.class_names[1] = Name::new("quote\" back\\slash \u{1} ü");
        cfg.preset = Name::new("custom");
        cfg.head_stride_log2 = 4;
        let back = parse_str(&json(&cfg)).unwrap();
        assert_eq!(back, cfg);
        assert_eq!(back.feature_mean[0].to_bits(), (-0.0f32).to_bits());
        let mut nan = cfg;
        nan.bn_eps = f32::NAN;
        assert!(write_json(&nan, &mut String::new()).is_err());
        nan.bn_eps = f32::INFINITY;
        assert!(write_json(&nan, &mut String::new()).is_err());
    }

    #[test]
    fn reads_the_documented_example_and_defaults() {
        let doc = r#"{
          "preset": "kppillarsbev-ms",
          "grid": {"x_min": -60.0, "x_max": 60.0, "y_min": -60.0, "y_max": 60.0, "cell": 0.5},
          "scales": 4, "renderer": "kpbev", "render_channels": 64,
          "kpbev": {"rho": 2.5, "rho_k": 1.0},
          "preprocess": {"layers": 3, "channels": 64, "rho": 2.5, "rho_k": 1.0},
          "kernel_points": 15, "max_neighbors": 64,
          "feature_mean": [0, 0, 0, 0, 0], "feature_std": [1, 1, 1, 1, 1],
          "max_age_us": 500000, "max_lead_us": 100000, "bn_eps": 0.001,
          "backbone": {"block": "bottleneck", "stem_convs": 2, "stem_channels": 32,
                       "blocks": [3, 6, 6, 3], "widths": [24, 48, 64, 96]},
          "fpn": {"channels": 128, "head_stride": 4},
          "head": {"channels": 96, "convs": 4},
          "classes": ["car", "truck", "bus", "trailer", "construction_vehicle",
                      "pedestrian", "bicycle", "motorcycle", "barrier", "traffic_cone"],
          "groups": [
            {"classes": 1, "reg_mean": [0, 0, 0, 0, 0, 0], "reg_std": [1, 1, 1, 1, 1, 1]},
            {"classes": 4}, {"classes": 3}, {"classes": 2, "unknown": [1, {"x": null}]}
          ],
          "score_threshold": 0.05, "nms_iou": 0.1, "pre_nms_top_k": 1000, "future_field": "ignored"
        }"#;
        let cfg = parse_str(doc).unwrap();
        assert_eq!(cfg, Config::preset(Preset::KpPillarsBevMs, GridKind::Nuscenes, Size::Paper));
        assert_eq!(cfg.groups()[3].first_class, 8);
        // Only the required fields: the doc's defaults.
        let min = r#"{"grid": {"x_min": 0, "x_max": 96, "y_min": -48, "y_max": 48, "cell": 0.5},
            "scales": 1, "renderer": "pointpillars", "classes": ["car"], "groups": [{"classes": 1}]}"#;
        let cfg = parse_str(min).unwrap();
        let mut want = Config::preset(Preset::PointPillarsSs, GridKind::Astyx, Size::Paper);
        want.preset = Name::EMPTY;
        assert_eq!(cfg, want);
        cfg.validate().unwrap();
        // null kpbev / preprocess for PointPillars.
        let nulls = min.replace("\"scales\"", "\"kpbev\": null, \"preprocess\": null, \"scales\"");
        assert_eq!(parse_str(&nulls).unwrap(), want);
        // Preprocess fields default individually.
        let pre = min.replace("\"scales\"", "\"preprocess\": {\"layers\": 2}, \"scales\"");
        let p = parse_str(&pre).unwrap().preprocess.unwrap();
        assert_eq!(p, Preprocess { layers: 2, channels: 64, rho: 2.5, rho_k: 1.0 });
    }

    #[test]
    fn malformed_configs_name_the_field() {
        let base = nuscenes();
        assert!(parse_str(&base).is_ok());
        let cases: &[(&str, &str, &str)] = &[
            ("\"scales\": 4", "\"scales\": 4294967296", "scales"),
            ("\"scales\": 4", "\"scales\": -1", "scales"),
            ("\"scales\": 4", "\"scales\": 4.0", "scales"),
            ("\"scales\": 4", "\"scale\": 4", "scales"),
            ("\"renderer\": \"kpbev\"", "\"renderer\": \"KPBEV\"", "renderer"),
            ("\"renderer\": \"kpbev\"", "\"renderer\": 1", "renderer"),
            ("\"renderer\": \"kpbev\"", "\"renderers\": \"kpbev\"", "renderer"),
            ("\"head_stride\": 4", "\"head_stride\": 3", "fpn.head_stride"),
            ("\"head_stride\": 4", "\"head_stride\": 32", "fpn.head_stride"),
            ("\"head_stride\": 4", "\"head_stride\": 18446744073709551616", "fpn.head_stride"),
            ("\"block\": \"bottleneck\"", "\"block\": \"resnet\"", "backbone.block"),
            ("\"blocks\": [3, 6, 6, 3]", "\"blocks\": [3, 6, 6]", "backbone.blocks"),
            ("\"blocks\": [3, 6, 6, 3]", "\"blocks\": [3, 6, 6, 3.5]", "backbone.blocks"),
            ("\"widths\": [24, 48, 64, 96]", "\"widths\": {}", "backbone.widths"),
            ("\"cell\": 0.5", "\"cell\": \"0.5\"", "grid.cell"),
            ("\"cell\": 0.5", "\"cel\": 0.5", "grid.cell"),
            ("\"x_min\": -60.0", "\"x_min\": 1e39", "grid.x_min"),
            ("\"bn_eps\": 0.001", "\"bn_eps\": null", "bn_eps"),
            ("\"max_age_us\": 500000", "\"max_age_us\": 18446744073709551616", "max_age_us"),
            ("\"feature_mean\": [0.0, 0.0, 0.0, 0.0, 0.0]", "\"feature_mean\": [0, 0, 0, 0]", "feature_mean"),
            ("\"feature_std\": [1.0, 1.0, 1.0, 1.0, 1.0]", "\"feature_std\": [1, 1, 1, 1, \"1\"]", "feature_std"),
            ("\"kpbev\": {", "\"kpbev\": null, \"x\": {", "kpbev"),
            ("\"kpbev\": {\"rho\"", "\"kpbev\": {\"rhoo\"", "kpbev.rho"),
            ("\"preprocess\": {", "\"preprocess\": 1, \"x\": {", "preprocess"),
            ("\"layers\": 3", "\"layers\": -3", "preprocess.layers"),
            ("\"fpn\": {", "\"fpn\": [], \"x\": {", "fpn"),
            ("\"head\": {", "\"head\": 1, \"x\": {", "head"),
            ("\"backbone\": {", "\"backbone\": \"x\", \"y\": {", "backbone"),
            ("\"grid\": {", "\"grid\": [], \"x\": {", "grid"),
            ("\"grid\": {", "\"x\": {", "grid"),
            ("\"preset\": \"kppillarsbev-ms\"", "\"preset\": 3", "preset"),
            ("\"car\"", "\"0123456789012345678901234567890123456789012345678901234567890123\"", "classes"),
            ("\"car\"", "7", "classes"),
            ("\"classes\": [\"car\"", "\"classes\": {}, \"x\": [\"car\"", "classes"),
            ("{\"classes\": 4,", "{\"classes\": -4,", "groups[1].classes"),
            ("{\"classes\": 4,", "{\"class\": 4,", "groups[1].classes"),
            ("{\"classes\": 4,", "{\"classes\": 4294967295,", "groups[1].classes"),
            ("{\"classes\": 3,", "{\"classes\": 4294967295,", "groups[2].classes"),
            ("\"reg_std\": [1.0, 1.0, 1.0, 1.0, 1.0, 1.0]}],", "\"reg_std\": [1]}],", "groups[3].reg_std"),
            ("\"reg_mean\": [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]", "\"reg_mean\": 0", "groups[0].reg_mean"),
            ("\"groups\": [", "\"groups\": [1, ", "groups[0]"),
            ("\"groups\": [", "\"x\": [", "groups"),
            ("\"score_threshold\": 0.05", "\"score_threshold\": true", "score_threshold"),
            ("\"nms_iou\": 0.1", "\"nms_iou\": [0.1]", "nms_iou"),
            ("\"pre_nms_top_k\": 1000", "\"pre_nms_top_k\": 1e3", "pre_nms_top_k"),
            ("\"kernel_points\": 15", "\"kernel_points\": \"15\"", "kernel_points"),
            ("\"max_neighbors\": 64", "\"max_neighbors\": 64.5", "max_neighbors"),
            ("\"render_channels\": 64", "\"render_channels\": -64", "render_channels"),
        ];
        for &(from, to, name) in cases {
            assert!(base.contains(from), "{from}");
            let text = base.replacen(from, to, 1);
            assert_eq!(parse_str(&text).err(), Some(field(name)), "{to}");
        }
        // A 63-byte class name is fine.
        let text = base.replacen("\"car\"", &format!("\"{}\"", "c".repeat(63)), 1);
        assert_eq!(parse_str(&text).unwrap().class_name(0).unwrap().len(), 63);
        // Not an object.
        let root = JsonDoc::new(b"[1]", false).root().unwrap();
        assert_eq!(parse(&root).err(), Some(field("kpbev.config")));
        // The JSON parses but validate() catches the semantics.
        let text = base.replacen("\"scales\": 4", "\"scales\": 2", 1);
        assert_eq!(parse_str(&text).unwrap().validate().err(), Some(field("scales")));
    }

    #[test]
    fn class_groups_that_overflow_u32_are_rejected() {
        // A hand-built config (public fields): group sizes that wrap to the class count.
        let mut cfg = parse_str(&nuscenes()).unwrap();
        let g = cfg.groups[0];
        cfg.groups[0] = Group { first_class: 0, num_classes: u32::MAX, ..g };
        cfg.groups[1] = Group { first_class: u32::MAX, num_classes: cfg.num_classes + 1, ..g };
        cfg.num_groups = 2;
        assert_eq!(cfg.validate().err(), Some(field("groups")));
    }

    #[test]
    fn too_many_groups_or_classes_is_unsupported() {
        let base = nuscenes();
        let classes: std::vec::Vec<String> = (0..17).map(|i| format!("\"c{i}\"")).collect();
        let text = base.replacen("\"classes\": [\"car\"", &format!("\"classes\": [{}, \"car\"", classes.join(", ")), 1);
        assert!(matches!(parse_str(&text), Err(Error::UnsupportedModel { .. })));
        let groups = "{\"classes\": 1}, ".repeat(5);
        let text = base.replacen("\"groups\": [", &format!("\"groups\": [{groups}"), 1);
        assert!(matches!(parse_str(&text), Err(Error::UnsupportedModel { .. })));
        // Exactly the limits parse.
        let classes: std::vec::Vec<String> = (0..6).map(|i| format!("\"c{i}\"")).collect();
        let text = base.replacen("\"classes\": [\"car\"", &format!("\"classes\": [{}, \"car\"", classes.join(", ")), 1);
        let groups = "{\"classes\": 1}, {\"classes\": 1}, {\"classes\": 1}, {\"classes\": 3}, ";
        let text = text.replacen("\"groups\": [", &format!("\"groups\": [{groups}"), 1);
        let cfg = parse_str(&text).unwrap();
        assert_eq!((cfg.num_classes, cfg.num_groups), (16, 8));
        cfg.validate().unwrap();
    }
}
