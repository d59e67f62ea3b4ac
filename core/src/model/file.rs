//! A model file parsed and validated (format version, config, every tensor), before any
//! arena exists. The detector builds on it; another backend (the wgpu crate) uses it to pack
//! the same folded weights into its own memory.

use crate::error::{Error, ModelFault};
use crate::model::config::{Config, FORMAT_VERSION};
use crate::model::json::JsonDoc;
use crate::model::plan::Plan;
use crate::model::safetensors::SafeTensors;
use crate::model::weights::{check, pack, weight_sizes, WeightDtype, WeightSizes};
use crate::num::Elem;

/// A validated model file.
pub struct ModelFile<'m> {
    pub(crate) st: SafeTensors<'m>,
    pub(crate) cfg: Config,
    pub(crate) dtype: WeightDtype,
}

impl<'m> ModelFile<'m> {
    /// Parses and checks `model` (same errors as `Detector::new`).
    pub fn parse(model: &'m [u8]) -> Result<ModelFile<'m>, Error> {
        let st = SafeTensors::parse(model)?;
        let version =
            st.metadata("kpbev.format_version").ok_or(Error::model(ModelFault::BadConfig, "kpbev.format_version"))?;
        let v = version
            .root()
            .and_then(|_| parse_version(&version))
            .ok_or(Error::model(ModelFault::BadConfig, "kpbev.format_version"))?;
        if v != FORMAT_VERSION {
            return Err(Error::unsupported("kpbev.format_version"));
        }
        let doc = st.metadata("kpbev.config").ok_or(Error::model(ModelFault::BadConfig, "kpbev.config"))?;
        let root = doc.root().ok_or(Error::model(ModelFault::BadConfig, "kpbev.config"))?;
        let cfg = Config::from_json(&root)?;
        // `Plan::new` validates the config first.
        let dtype = check(&cfg, &Plan::new(&cfg)?, &st)?;
        Ok(ModelFile { st, cfg, dtype })
    }

    /// The network's config.
    pub fn config(&self) -> &Config {
        &self.cfg
    }

    /// The weight precision of the file.
    pub fn dtype(&self) -> WeightDtype {
        self.dtype
    }

    /// Sizes of the packed stores [`ModelFile::pack`] fills.
    pub fn weight_sizes(&self) -> Result<WeightSizes, Error> {
        weight_sizes(&Plan::new(&self.cfg)?)
    }

    /// Folds BatchNorm and packs every layer, in execution order, into `w` (weights, type `T`)
    /// and `b` (biases and kernel points), each at least [`ModelFile::weight_sizes`] long
    /// (else `OutputTooSmall`, nothing written).
    /// Returns the weights id ([`crate::Detector::weights_id`]: the same for this file in the
    /// detector and in a backend packing its own copy).
    pub fn pack<T: Elem>(&self, w: &mut [T], b: &mut [f32]) -> Result<u64, Error> {
        let plan = Plan::new(&self.cfg)?;
        let sizes = weight_sizes(&plan)?;
        for (needed, given) in [(sizes.weights, w.len()), (sizes.biases, b.len())] {
            if given < needed {
                return Err(Error::OutputTooSmall { needed, given });
            }
        }
        pack(&self.cfg, &plan, &self.st, w, b)
    }
}

/// The metadata value is a string like `"1"`: its escaped doc holds the digits themselves.
fn parse_version(doc: &JsonDoc<'_>) -> Option<u32> {
    doc.root()?.as_u64().and_then(|v| u32::try_from(v).ok())
}
