//! The model file: safetensors reader, config, weight checks and packing.

pub mod config;
pub(crate) mod config_json;
pub mod file;
#[allow(missing_docs)] // internal readers of the file format
pub mod json;
pub mod plan;
#[allow(missing_docs)]
pub mod safetensors;
pub mod weights;

pub use config_json::write_json;
pub use file::ModelFile;
pub use plan::Plan;
pub use weights::{for_each_tensor, Layer, LayerKind, WeightDtype, WeightSizes};
