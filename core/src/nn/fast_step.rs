//! What the fast kernels share (`conv_fast.rs`: 3×3 convs, `conv_pointwise.rs`: 1×1): the
//! shapes they take, where a call writes ([`Dst`]: the whole output, or a band of rows when two
//! threads share a block of channels), and their multiply-add step, fused into one rounding
//! where the build targets FMA ([`FUSED`]; the sparse background then sums the same way).

/// Whether the fast kernels take a `k`×`k` conv at `stride`.
pub const fn handles(k: usize, stride: usize) -> bool {
    matches!((k, stride), (1 | 3, 1 | 2))
}

/// Eight lanes: one SIMD register.
type V = [f32; 8];

/// Where a kernel call writes: `cells(c, at, n)` is output channel `c`'s cells `at .. at + n`
/// (indices into the whole `oh × ow` plane), `None` for cells the call does not own.
pub trait Dst {
    fn cells(&mut self, c: usize, at: usize, n: usize) -> Option<&mut [f32]>;
}

/// The whole output `[c_out, oh, ow]`, `plane` = `oh · ow` cells a channel.
pub struct Flat<'a> {
    pub out: &'a mut [f32],
    pub plane: usize,
}

impl Dst for Flat<'_> {
    #[inline]
    fn cells(&mut self, c: usize, at: usize, n: usize) -> Option<&mut [f32]> {
        let o = c * self.plane + at;
        self.out.get_mut(o..o + n)
    }
}

/// A band of output rows of each channel: `rows[c]` holds channel `c`'s cells from `start` on.
pub struct Band<'b, 'a> {
    pub rows: &'b mut [&'a mut [f32]],
    pub start: usize,
}

impl Dst for Band<'_, '_> {
    #[inline]
    fn cells(&mut self, c: usize, at: usize, n: usize) -> Option<&mut [f32]> {
        let o = at.checked_sub(self.start)?;
        self.rows.get_mut(c)?.get_mut(o..o + n)
    }
}

/// `a[l] += w[l] · x`: one register times one broadcast value (weights times an input in the
/// 3×3 kernel, inputs times a weight in the 1×1 one: the same product). With `fused` (a conv
/// that [`fuses`]) one fused multiply-add (one rounding, as [`fused_madd`]); otherwise a
/// multiply and an add.
#[inline(always)]
pub(crate) fn madd(a: &mut V, w: &V, x: f32, fused: bool) {
    #[cfg(all(target_arch = "x86_64", target_feature = "fma"))]
    if fused {
        use safe_arch::{fused_mul_add_m256, m256, set_splat_m256};
        *a = fused_mul_add_m256(m256::from_array(*w), set_splat_m256(x), m256::from_array(*a)).to_array();
        return;
    }
    // Without FMA in the target nothing fuses (`FUSED` is false).
    #[cfg(not(all(target_arch = "x86_64", target_feature = "fma")))]
    let _ = fused;
    for (d, &wv) in a.iter_mut().zip(w.iter()) {
        *d += wv * x;
    }
}

/// Lanes of the fast kernels' vectors in this build (1×1 and 3×3, [`madd_lanes`]): one AVX-512 register (16)
/// where the build targets `avx512f` (e.g. `-C target-cpu=native` on a server x86, `x86-64-v4`),
/// else 8. LLVM keeps 8-lane arrays at 256 bits on these CPUs (their preferred width), so the
/// 512-bit FMA is only reached through the intrinsic. A lane's sum is the same at either width.
pub const LANES: usize = if cfg!(all(target_arch = "x86_64", target_feature = "avx512f")) { 16 } else { 8 };

/// [`madd`] over `L` lanes (a multiple of 8): one 512-bit fused multiply-add for 16 lanes where
/// the build has `avx512f` (which implies `fma`), else 8-lane steps. The same value in every
/// lane at every width.
#[inline(always)]
pub fn madd_lanes<const L: usize>(a: &mut [f32; L], w: &[f32; L], x: f32, fused: bool) {
    const { assert!(L.is_multiple_of(8)) };
    #[cfg(all(target_arch = "x86_64", target_feature = "avx512f"))]
    if fused {
        if let (Ok(a), Ok(w)) = (<&mut [f32; 16]>::try_from(&mut a[..]), <&[f32; 16]>::try_from(&w[..])) {
            use safe_arch::{fused_mul_add_m512, m512, set_splat_m512};
            *a = fused_mul_add_m512(m512::from_array(*w), set_splat_m512(x), m512::from_array(*a)).to_array();
            return;
        }
    }
    for (a, w) in a.as_chunks_mut::<8>().0.iter_mut().zip(w.as_chunks::<8>().0) {
        madd(a, w, x, fused);
    }
}

/// Whether this build's fast kernel fuses its multiply-adds (x86-64 with the `fma` target
/// feature, e.g. `-C target-cpu=native` or `x86-64-v3`).
pub const FUSED: bool = cfg!(all(target_arch = "x86_64", target_feature = "fma"));

/// Whether the fast kernels compute a `k`×`k` conv at `stride` with fused multiply-adds (the
/// sparse background must then be summed the same way).
pub const fn fuses(k: usize, stride: usize) -> bool {
    FUSED && handles(k, stride)
}

/// `acc + w · x` with one rounding: the fused kernel's step for one lane (the hardware
/// instruction where the build has it, else libm's correctly rounded `fmaf`, the same value).
#[inline]
pub fn fused_madd(acc: f32, w: f32, x: f32) -> f32 {
    #[cfg(all(target_arch = "x86_64", target_feature = "fma"))]
    {
        use safe_arch::{fused_mul_add_m128_s, m128};
        let r = fused_mul_add_m128_s(m128::from_array([w; 4]), m128::from_array([x; 4]), m128::from_array([acc; 4]));
        r.to_array()[0]
    }
    #[cfg(not(all(target_arch = "x86_64", target_feature = "fma")))]
    {
        libm::fmaf(w, x, acc)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// One rounding: where `acc + w · x` rounds twice and loses the low bits of the product,
    /// the fused step keeps them (and equals libm's correctly rounded `fmaf` in every build).
    #[test]
    fn fused_madd_rounds_once() {
        let e = f32::EPSILON;
        let (w, x, acc) = (1.0 + e, 1.0 - e, -1.0);
        // (1 + e)(1 − e) − 1 = −e²: lost by the separate multiply, kept by the fused step.
        assert_eq!(acc + w * x, 0.0);
        assert_eq!(fused_madd(acc, w, x), -e * e);
        for (a, b, c) in [(w, x, acc), (0.1, 0.2, 0.3), (-3.5e-3, 7.25, 1e-8), (1e30, 1e8, -1e38)] {
            assert_eq!(fused_madd(c, a, b).to_bits(), libm::fmaf(a, b, c).to_bits());
        }
        assert_eq!(fuses(3, 1), FUSED);
        assert_eq!(fuses(1, 2), FUSED);
        assert!(!fuses(3, 3) && !fuses(5, 1));
    }

    /// The 8- and 16-lane steps are the lane step in every lane, fused or not.
    #[test]
    fn every_width_is_the_lane_step() {
        fn check<const L: usize>(fused: bool) {
            let e = f32::EPSILON;
            let a0: [f32; L] = core::array::from_fn(|i| i as f32 * 0.1 - 0.7);
            let w: [f32; L] = core::array::from_fn(|i| 1.0 + e * i as f32);
            let x = 1.0 - e;
            let mut a = a0;
            madd_lanes(&mut a, &w, x, fused);
            for ((&got, &old), &wv) in a.iter().zip(&a0).zip(&w) {
                let want = if fused { fused_madd(old, wv, x) } else { old + wv * x };
                assert_eq!(got.to_bits(), want.to_bits());
            }
        }
        for fused in [false, FUSED] {
            check::<8>(fused);
            check::<16>(fused);
            check::<32>(fused);
        }
    }
}
