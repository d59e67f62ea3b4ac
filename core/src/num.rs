//! Storage element types: `f32`, or `half::f16` for the f16 path (f32 accumulation always).

use bytemuck::Pod;
use half::f16;

/// A number as stored in the arena (weights, point, anchor and grid features).
pub trait Elem: Pod + Default + Send + Sync + 'static {
    /// Widens to f32 for arithmetic.
    fn to_f32(self) -> f32;
    /// Rounds an f32 result for storage (round to nearest even for f16).
    fn from_f32(v: f32) -> Self;
    /// The grids as a backend sees them.
    fn grids(g: [&[Self]; 4]) -> crate::backbone::Grids<'_>;
    /// `x` itself when the type is f32 (the fast conv reads f32 maps in place).
    fn as_f32(x: &[Self]) -> Option<&[f32]>;
}

impl Elem for f32 {
    #[inline(always)]
    fn to_f32(self) -> f32 {
        self
    }
    #[inline(always)]
    fn from_f32(v: f32) -> Self {
        v
    }
    fn grids(g: [&[f32]; 4]) -> crate::backbone::Grids<'_> {
        crate::backbone::Grids::F32(g)
    }
    fn as_f32(x: &[f32]) -> Option<&[f32]> {
        Some(x)
    }
}

impl Elem for f16 {
    #[inline(always)]
    fn to_f32(self) -> f32 {
        f16::to_f32(self)
    }
    #[inline(always)]
    fn from_f32(v: f32) -> Self {
        f16::from_f32(v)
    }
    fn grids(g: [&[f16]; 4]) -> crate::backbone::Grids<'_> {
        crate::backbone::Grids::F16(g)
    }
    fn as_f32(_: &[f16]) -> Option<&[f32]> {
        None
    }
}
