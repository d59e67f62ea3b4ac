//! The CNN after rendering (SPEC 6): conv kernels, backbone, FPN, heads. Knows nothing of points.

pub mod backbone;
pub mod conv;
pub mod conv_fast;
pub mod conv_tiled;
pub mod fpn;
pub mod head;
pub mod linear;
pub mod sparse;
