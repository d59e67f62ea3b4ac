//! The plug-in point for another backend of the CNN (backbone + FPN + heads), e.g. the wgpu
//! crate. The CPU stages (aggregation, rendering) always run in the arena; a plugged-in
//! backbone receives the rendered grids and writes the head maps, which the core decodes.
//! It gets its weights itself at its own init (`model::weights::pack` gives the folded
//! weights in execution order), so the trait carries only activations.

use half::f16;

use crate::error::Error;
use crate::model::config::{Config, MAX_SCALES};

/// The rendered grids, `[render_channels, H_i, W_i]` per scale (empty beyond `scales`), in
/// the model's storage precision.
#[derive(Clone, Copy)]
pub enum Grids<'g> {
    /// An f32 model's grids.
    F32([&'g [f32]; MAX_SCALES]),
    /// An f16 model's grids.
    F16([&'g [f16]; MAX_SCALES]),
}

/// Backbone + FPN + heads on another device.
pub trait Backbone: Send {
    /// Writes the classification logits `cls` (`[num_classes, Hh, Wh]`) and the standardised
    /// regression `reg` (`[groups · 6, Hh, Wh]`) for `grids`. An error is returned by
    /// `Detector::detect` unchanged; the sweeps stay stored.
    fn forward(&mut self, cfg: &Config, grids: Grids<'_>, cls: &mut [f32], reg: &mut [f32]) -> Result<(), Error>;

    /// The [`crate::Detector::weights_id`] of the model file whose weights this backbone holds,
    /// for a backbone with its own copy: `detect` refuses one whose id is not the detector's
    /// (`UnsupportedModel`, nothing changed), so another file's weights with the same config
    /// never run in its place. `None` (the default): not checked.
    fn weights_id(&self) -> Option<u64> {
        None
    }

    /// The config this backbone was built for, for one that only runs that model: `detect`
    /// refuses a detector of another config before any stage runs (`UnsupportedModel`,
    /// nothing changed), where `forward` would find out only after the point stages. `None`
    /// (the default): `forward` accepts any config it is given.
    fn built_for(&self) -> Option<&Config> {
        None
    }
}
