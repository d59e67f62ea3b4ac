//! Point-wise networks: rigid 2D KPConv (SPEC 3) and the optional preprocessing (SPEC 4).

pub mod kpconv;
pub mod preprocess;
pub mod scratch;
