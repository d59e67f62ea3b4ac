//! The CNN after rendering (SPEC 6): the conv kernels and the executor of the plan's CNN ops
//! (backbone, FPN, heads). Knows nothing of points.

pub mod conv;
pub mod conv_fast;
pub mod conv_pointwise;
pub mod conv_tiled;
pub mod dispatch;
pub mod execute;
pub mod fast_step;
pub mod linear;
pub mod maps;
pub mod sparse;
pub mod upsample;
