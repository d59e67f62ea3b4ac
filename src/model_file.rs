//! Writing model files (`docs/model-format.md`): any set of named tensors plus a config, and
//! random-weight models of every preset (`kpbev model new`), so that everything can be tested
//! before trained models exist.

use std::collections::BTreeMap;
use std::f64::consts::PI;

use kpbev_core::internal::model::config::{Config, GridKind, Preset, Size, FORMAT_VERSION};
use kpbev_core::internal::model::weights::{for_each_tensor, LayerKind};
use kpbev_core::plan::Plan;
use kpbev_core::Error;

use crate::rng::Rng;

/// Storage dtype of a written file.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Dtype {
    F32,
    F16,
}

/// A named tensor: name, shape, values (row-major).
pub type Tensor = (String, Vec<usize>, Vec<f32>);

/// The config as the JSON text of the `kpbev.config` metadata.
pub fn config_json(cfg: &Config) -> String {
    let mut s = String::new();
    // Writing into a String cannot fail.
    let _ = kpbev_core::internal::model::write_json(cfg, &mut s);
    s
}

/// Serialises tensors (name → shape, values) and a config into a safetensors file.
/// Tensors are written in the given order.
pub fn write_model(cfg: &Config, tensors: &[Tensor], dtype: Dtype) -> Vec<u8> {
    let mut header = serde_json::Map::new();
    let mut meta = serde_json::Map::new();
    meta.insert("kpbev.format_version".into(), FORMAT_VERSION.to_string().into());
    meta.insert("kpbev.config".into(), config_json(cfg).into());
    header.insert("__metadata__".into(), serde_json::Value::Object(meta));
    let mut data = Vec::new();
    for (name, shape, values) in tensors {
        let begin = data.len();
        for v in values {
            match dtype {
                Dtype::F32 => data.extend_from_slice(&v.to_le_bytes()),
                Dtype::F16 => data.extend_from_slice(&half::f16::from_f32(*v).to_le_bytes()),
            }
        }
        let entry = serde_json::json!({
            "dtype": match dtype { Dtype::F32 => "F32", Dtype::F16 => "F16" },
            "shape": shape,
            "data_offsets": [begin, data.len()],
        });
        header.insert(name.clone(), entry);
    }
    let mut h = serde_json::to_vec(&serde_json::Value::Object(header)).unwrap_or_default();
    while !h.len().is_multiple_of(8) {
        h.push(b' ');
    }
    let mut out = Vec::with_capacity(8 + h.len() + data.len());
    out.extend_from_slice(&(h.len() as u64).to_le_bytes());
    out.extend_from_slice(&h);
    out.extend_from_slice(&data);
    out
}

/// `data/kernel-points-2d.json`: the repository's copy of `shared/reference/kernel-points-2d.json`
/// (SPEC §3), the one source of the kernel point tables here and in `train/` (a test checks the
/// copy against the reference file).
pub const KERNEL_TABLES_JSON: &str = include_str!("../data/kernel-points-2d.json");

/// The unit-radius 2D kernel disposition with `k` points from the table file (K = 7, 15, 19),
/// to be scaled by ρ and rotated per layer. `None` for a K the table does not have.
pub fn unit_kernel(k: usize) -> Option<Vec<[f64; 2]>> {
    let v: serde_json::Value = serde_json::from_str(KERNEL_TABLES_JSON).ok()?;
    let points = v.get("dispositions")?.get(k.to_string())?.as_array()?;
    let table: Option<Vec<[f64; 2]>> =
        points.iter().map(|p| Some([p.get(0)?.as_f64()?, p.get(1)?.as_f64()?])).collect();
    table.filter(|t| t.len() == k)
}

/// A model of `preset` on `grid` with deterministic random weights: He-normal weights,
/// BatchNorm statistics away from identity, and head biases that make it emit boxes (a score
/// prior of about 0.3 and car-sized boxes). Radii of each KPConv come from the config.
pub fn random_model(cfg: &Config, seed: u64) -> Result<Vec<Tensor>, Error> {
    let mut rng = Rng::new(seed);
    let mut radius = std::collections::VecDeque::new();
    // Radii of the KPConv layers in execution order.
    if let Some(p) = cfg.preprocess {
        for _ in 0..p.layers {
            radius.push_back(p.rho as f64);
        }
    }
    if cfg.renderer == kpbev_core::Renderer::Kpbev {
        for i in 0..cfg.num_scales() {
            radius.push_back(cfg.kpbev_radius(i).0 as f64);
        }
    }
    let plan = Plan::new(cfg)?;
    let layers: BTreeMap<String, _> = plan.layers().iter().map(|l| (l.prefix().as_str().to_string(), *l)).collect();
    let mut out = Vec::new();
    let mut err = None;
    for_each_tensor(&plan, &mut |name, shape| {
        let name = name.as_str().to_string();
        let numel: usize = shape.iter().product();
        let prefix = name.rsplit_once('.').map(|p| p.0).unwrap_or("");
        let prefix = prefix.strip_suffix(".bn").unwrap_or(prefix);
        let layer = layers.get(prefix).copied();
        let values: Vec<f32> = if name.ends_with(".kernel_points") {
            let rho = radius.pop_front().unwrap_or(1.0);
            let k = shape[0];
            let rot = rng.uniform(0.0, 2.0 * PI);
            let (c, s) = (rot.cos(), rot.sin());
            let Some(unit) = unit_kernel(k) else {
                err = Some(Error::UnsupportedModel {
                    what: kpbev_core::Name::new("kernel_points: no table for this K (7, 15, 19)"),
                });
                return Ok(());
            };
            unit.iter()
                .flat_map(|p| [((c * p[0] - s * p[1]) * rho) as f32, ((s * p[0] + c * p[1]) * rho) as f32])
                .collect()
        } else if name.ends_with(".bn.weight") {
            // The last BN of a residual branch starts small, so that depth does not blow up
            // the activations (the usual zero-init-residual practice, not quite zero).
            let last = match cfg.block {
                kpbev_core::Block::Basic => ".conv2.bn.weight",
                kpbev_core::Block::Bottleneck => ".conv3.bn.weight",
            };
            if name.starts_with("backbone.stages.") && name.ends_with(last) {
                (0..numel).map(|_| rng.uniform(0.1, 0.3) as f32).collect()
            } else {
                (0..numel).map(|_| rng.uniform(0.7, 1.3) as f32).collect()
            }
        } else if name.ends_with(".bn.bias") {
            (0..numel).map(|_| rng.uniform(-0.1, 0.2) as f32).collect()
        } else if name.ends_with(".bn.running_mean") {
            (0..numel).map(|_| rng.uniform(-0.2, 0.2) as f32).collect()
        } else if name.ends_with(".bn.running_var") {
            (0..numel).map(|_| rng.uniform(0.5, 2.0) as f32).collect()
        } else if name.ends_with(".cls.bias") {
            (0..numel).map(|_| -0.85).collect()
        } else if name.ends_with(".reg.bias") {
            vec![0.0; numel]
        } else {
            let Some(l) = layer else {
                err = Some(Error::InvalidModel {
                    fault: kpbev_core::ModelFault::MissingTensor,
                    tensor: kpbev_core::Name::new(&name),
                });
                return Ok(());
            };
            let fan_in = match l.kind {
                LayerKind::ConvBn { k, .. } => l.c_in * k * k,
                LayerKind::ConvBias => l.c_in * 9,
                LayerKind::LinearBn => l.c_in,
                // KPConv sums over neighbours and kernel points: keep its output scale moderate.
                LayerKind::KpConvBn { kernel_points } => l.c_in * kernel_points,
            };
            let mut std = (2.0 / fan_in.max(1) as f64).sqrt();
            match l.kind {
                LayerKind::ConvBias => std *= 0.1,
                // A KPConv sums over tens of neighbours.
                LayerKind::KpConvBn { .. } => std *= 0.1,
                _ => {}
            }
            (0..numel).map(|_| (rng.normal() * std) as f32).collect()
        };
        out.push((name, shape.to_vec(), values));
        Ok(())
    })?;
    match err {
        Some(e) => Err(e),
        None => Ok(out),
    }
}

/// The config of a preset with the regression statistics a random model uses: boxes of about
/// 1.8 × 4.5 m.
pub fn preset_config(preset: Preset, grid: GridKind, size: Size) -> Config {
    let mut cfg = Config::preset(preset, grid, size);
    // Rough input statistics of each dataset, so that random layers see unit-scale features.
    (cfg.feature_mean, cfg.feature_std) = match grid {
        GridKind::Astyx => ([30.0, 0.0, 0.0, 50.0, 0.0], [20.0, 12.0, 4.0, 10.0, 1.0]),
        GridKind::Nuscenes => ([0.0, 0.0, 0.0, 5.0, 0.15], [30.0, 30.0, 4.0, 10.0, 0.1]),
    };
    for g in cfg.groups.iter_mut() {
        g.reg_mean = [1.0, 0.0, 0.0, 0.0, 1.8f32.ln(), 4.5f32.ln()];
        g.reg_std = [0.5, 0.5, 0.5, 0.5, 0.2, 0.2];
    }
    cfg
}

/// `kpbev model new`: the file of a random-weight model.
pub fn new_random_model(cfg: &Config, seed: u64, dtype: Dtype) -> Result<Vec<u8>, Error> {
    Ok(write_model(cfg, &random_model(cfg, seed)?, dtype))
}
