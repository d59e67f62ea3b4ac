//! The unit tests' random boxes (`post/iou.rs`, `post/nms.rs`):
//! splitmix64, the generator the host crate's `src/rng.rs` uses for random models. The conv
//! suite's maps and weights come from its own `suite::uniform`.

/// splitmix64 from a seed.
pub(crate) struct Rng(pub(crate) u64);

impl Rng {
    /// The next 64 random bits.
    pub(crate) fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    /// Uniform in `[0, 1)` at the precision of `F` (f32 or f64: 24 or 53 random bits).
    pub(crate) fn unit<F: Unit>(&mut self) -> F {
        F::from_high_bits(self.next_u64())
    }

    /// Uniform in `[lo, hi)`.
    pub(crate) fn range<F: Unit>(&mut self, lo: F, hi: F) -> F {
        let u: F = self.unit();
        lo.lerp(hi, u)
    }

    /// Uniform in `0 .. n` (`n` > 0; modulo bias is irrelevant to the tests).
    pub(crate) fn below(&mut self, n: u64) -> u64 {
        self.next_u64() % n
    }
}

/// A float [`Rng`] draws.
pub(crate) trait Unit: Copy {
    /// `[0, 1)` from the high bits of `bits`.
    fn from_high_bits(bits: u64) -> Self;
    /// `self + (hi − self) · u`.
    fn lerp(self, hi: Self, u: Self) -> Self;
}

impl Unit for f32 {
    fn from_high_bits(bits: u64) -> f32 {
        (bits >> 40) as f32 / (1u32 << 24) as f32
    }
    fn lerp(self, hi: f32, u: f32) -> f32 {
        self + (hi - self) * u
    }
}

impl Unit for f64 {
    fn from_high_bits(bits: u64) -> f64 {
        (bits >> 11) as f64 / (1u64 << 53) as f64
    }
    fn lerp(self, hi: f64, u: f64) -> f64 {
        self + (hi - self) * u
    }
}
