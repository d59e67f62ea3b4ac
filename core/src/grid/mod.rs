//! Grid hashing, anchors and radius-neighbour search (SPEC 2, 3). Knows nothing of networks.

pub mod anchors;
pub mod hash;
pub mod neighbors;
