//! `x^y` for priorities, computed a batch at a time and bit-identical on every CPU.
//!
//! A priority update computes p = (|δ| + ε)^α for every row of a batch. With `f64::powf`
//! those 64 calls took about 1.2 µs of the 3.8 µs `per_update64_1e6`, because each is a
//! scalar library call. Here the power is `exp(y · ln x)` written with nothing but
//! IEEE `+ − × ÷`, bit operations and selects, so that one loop compiles to SIMD code
//! (AVX-512 or AVX2 where the CPU has it, SSE2 otherwise) and every lane, and every
//! CPU, rounds identically. No fused multiply-add is used on purpose: a fused and an
//! unfused build would round differently, and replay must give the same bits on every
//! machine for one seed.
//!
//! Accuracy: the logarithm and the exponential are each within about 1 ulp; the product
//! t = y · ln x rounds once more, which costs |t| · 2^−53 relative. So the result is
//! within (|t| + 4) · 2^−52 of the exact power (tested against `f64::powf`), i.e. within
//! 2e-15 relative for every priority of a TD error below 1e6 (|t| ≤ 8.3 at α = 0.6,
//! ε = 1e-6). `x^0 = 1` and `x^1 = x` are exact.

// Unsafe code here: batched SIMD priority powers (target_feature functions and intrinsics).
#![allow(unsafe_code)]
// The helpers are `inline(always)` so that the SIMD copies of the loop get their own
// vectorized bodies rather than calls to a scalar version.
#![allow(clippy::inline_always)]

/// ln 2 with its low 21 mantissa bits zero, so that `k · LN2_HI` is exact for |k| < 2^22.
const LN2_HI: f64 = f64::from_bits(0x3fe6_2e42_fee0_0000);
/// ln 2 − `LN2_HI`, rounded.
const LN2_LO: f64 = f64::from_bits(0x3dea_39ef_3579_3c76);
/// 1 / ln 2, rounded.
const INV_LN2: f64 = std::f64::consts::LOG2_E;
/// 1.5 · 2^52: adding it rounds a number below 2^51 in magnitude to an integer, which
/// then sits in the low bits of the sum's representation.
const MAGIC: f64 = 6_755_399_441_055_744.0;
/// The bits of √½: a mantissa in [√½, √2) keeps |s| ≤ 0.1716 below.
const SQRT_HALF_BITS: u64 = 0x3fe6_a09e_667f_3bcd;
/// 2^54, to bring subnormal inputs into the normal range.
const TWO_54: f64 = 18_014_398_509_481_984.0;

/// 2 / (2n + 1) for n = 9 down to 1: the series of 2·atanh(s) / s − 2 in w = s².
const ATANH_2: [f64; 9] = [
    2.0 / 19.0,
    2.0 / 17.0,
    2.0 / 15.0,
    2.0 / 13.0,
    2.0 / 11.0,
    2.0 / 9.0,
    2.0 / 7.0,
    2.0 / 5.0,
    2.0 / 3.0,
];

/// 1 / n! for n = 13 down to 0.
const EXP_TAYLOR: [f64; 14] = [
    1.0 / 6_227_020_800.0,
    1.0 / 479_001_600.0,
    1.0 / 39_916_800.0,
    1.0 / 3_628_800.0,
    1.0 / 362_880.0,
    1.0 / 40_320.0,
    1.0 / 5040.0,
    1.0 / 720.0,
    1.0 / 120.0,
    1.0 / 24.0,
    1.0 / 6.0,
    1.0 / 2.0,
    1.0,
    1.0,
];

/// The polynomial with coefficients `c` (highest degree first) at `v`, by Horner's rule,
/// unfused: `(…(c0·v + c1)·v + …)·v + c_last`.
#[inline(always)]
fn horner<const N: usize>(c: &[f64; N], v: f64) -> f64 {
    c.iter().fold(0.0, |acc, &ci| acc * v + ci)
}

/// x^y for `x ≥ 0` and `y ≥ 0`, both finite: 0^0 = 1, 0^y = 0, overflow gives +∞ and
/// underflow 0 or a subnormal. Exactly the bits of [`pow_in_place`].
pub(crate) fn pow(x: f64, y: f64) -> f64 {
    if y == 1.0 { x } else { pow_lane(x, y) }
}

/// Replaces every `x` of `xs` by `x^y`, with the domain and the bits of [`pow`].
pub(crate) fn pow_in_place(xs: &mut [f64], y: f64) {
    if y == 1.0 {
        return;
    }
    #[cfg(target_arch = "x86_64")]
    {
        if is_x86_feature_detected!("avx512f") {
            // SAFETY: the CPU supports AVX-512F, checked just above.
            unsafe { pow_avx512(xs, y) };
            return;
        }
        if is_x86_feature_detected!("avx2") {
            // SAFETY: the CPU supports AVX2, checked just above.
            unsafe { pow_avx2(xs, y) };
            return;
        }
    }
    pow_loop(xs, y);
}

/// The loop of [`pow_in_place`] compiled for AVX-512 (8 lanes).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
unsafe fn pow_avx512(xs: &mut [f64], y: f64) {
    pow_loop(xs, y);
}

/// The loop of [`pow_in_place`] compiled for AVX2 (4 lanes).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn pow_avx2(xs: &mut [f64], y: f64) {
    pow_loop(xs, y);
}

#[inline(always)]
fn pow_loop(xs: &mut [f64], y: f64) {
    for x in xs {
        *x = pow_lane(*x, y);
    }
}

/// One lane: `exp(y · ln x)` with the edge cases selected, not branched on.
#[inline(always)]
fn pow_lane(x: f64, y: f64) -> f64 {
    let p = exp(y * ln(x));
    if x == 0.0 {
        if y == 0.0 { 1.0 } else { 0.0 }
    } else {
        p
    }
}

/// `k` (|k| < 2^51) as an `f64`, through `MAGIC`, which vectorizes on every x86 level.
#[inline(always)]
fn int_to_f64(k: i64) -> f64 {
    f64::from_bits(MAGIC.to_bits().wrapping_add_signed(k)) - MAGIC
}

/// ln x for finite x > 0 (any value for x = 0, which the caller replaces).
#[inline(always)]
fn ln(x: f64) -> f64 {
    // x = 2^k · z with z in [√½, √2); subnormals are scaled up by 2^54 first.
    let sub = x < f64::MIN_POSITIVE;
    let bits = if sub { x * TWO_54 } else { x }.to_bits();
    let shifted = bits.wrapping_sub(SQRT_HALF_BITS).cast_signed();
    let k = (shifted >> 52) - if sub { 54 } else { 0 };
    let z = f64::from_bits(bits.wrapping_sub((shifted >> 52).cast_unsigned() << 52));
    // ln z = ln(1 + f) = 2·atanh(s) with s = f / (2 + f), |s| ≤ 0.1716. Writing the
    // series as 2s + s·R(s²) and 2s = f − s·f gives f − s·(f − R): f is exact (Sterbenz)
    // and the correction is below 0.18·|f|, so its rounding hardly shows.
    let f = z - 1.0;
    let s = f / (2.0 + f);
    let w = s * s;
    // R = Σ_{n=1..9} 2·w^n / (2n + 1); the first omitted term is w^10 / 21 < 2.3e-17 of s.
    let r = w * horner(&ATANH_2, w);
    let kf = int_to_f64(k);
    kf * LN2_HI + (kf * LN2_LO + (f - s * (f - r)))
}

/// e^t for any t that is not NaN: +∞ above ln(f64::MAX), 0 below the subnormal range.
#[inline(always)]
fn exp(t: f64) -> f64 {
    // Clamped so that j below stays within [-1077, 1025]: the results at the clamps are
    // already +∞ and 0.
    let t = t.clamp(-746.0, 710.0);
    // t = j·ln 2 + r with j the nearest integer to t / ln 2 and |r| ≤ 0.347; both
    // subtractions are exact (j·LN2_HI is, and Sterbenz's lemma covers the first).
    let v = t * INV_LN2 + MAGIC;
    let j = v.to_bits().wrapping_sub(MAGIC.to_bits()).cast_signed();
    let jf = v - MAGIC;
    let r = (t - jf * LN2_HI) - jf * LN2_LO;
    // Taylor to r^13: the first omitted term is r^14 / 14! < 4.2e-18.
    let p = horner(&EXP_TAYLOR, r);
    // p · 2^j in two exact halves, so that 2^j itself never needs to be subnormal or
    // infinite: only the last product rounds (to a subnormal, to 0 or to +∞).
    let j1 = j >> 1;
    p * two_to(j1) * two_to(j - j1)
}

/// 2^e for e in [-1022, 1023].
#[inline(always)]
fn two_to(e: i64) -> f64 {
    f64::from_bits((e + 1023).cast_unsigned() << 52)
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    /// The bound of the module docs: (|y · ln x| + 4) · 2^−52 relative to `f64::powf`
    /// (glibc's, within 1 ulp), plus one subnormal step for results below the normal
    /// range.
    fn assert_close(x: f64, y: f64) {
        let got = pow(x, y);
        let want = x.powf(y);
        let t = (y * x.ln()).abs();
        let tol = want * (t + 4.0) * f64::EPSILON + 2.0 * f64::from_bits(1);
        assert!(
            got == want || (got - want).abs() <= tol,
            "{x:e}^{y}: got {got:e}, powf {want:e}, diff {:e} > {tol:e}",
            (got - want).abs()
        );
    }

    #[test]
    fn exact_cases() {
        for x in [0.0, 1e-300, 0.5, 1.0, 3.0, 1e300, f64::from_bits(1)] {
            assert_eq!(pow(x, 0.0).to_bits(), 1f64.to_bits(), "{x}^0");
            assert_eq!(pow(x, 1.0).to_bits(), x.to_bits(), "{x}^1");
        }
        for y in [0.0, 0.4, 0.6, 1.0, 2.5] {
            assert_eq!(pow(1.0, y), 1.0, "1^{y}");
        }
        assert_eq!(pow(0.0, 0.6), 0.0);
        assert_eq!(pow(1e300, 2.0), f64::INFINITY);
        assert_eq!(pow(1.5e154, 2.0), f64::INFINITY);
        assert_eq!(pow(1e-300, 3.0), 0.0);
        assert_eq!(pow(4.0, 0.5), 2.0);
    }

    #[test]
    fn near_the_ends_of_the_range() {
        for (x, y) in [
            (f64::from_bits(1), 0.5),
            (f64::from_bits(1), 1e-3),
            (f64::MIN_POSITIVE, 0.999),
            (f64::MIN_POSITIVE / 3.0, 0.7),
            (f64::MAX, 0.999),
            (1e-154, 2.0),
            (1e-160, 2.0), // subnormal result
            (1.3e154, 2.0),
            (0.999_999_999, 7e8),
        ] {
            assert_close(x, y);
        }
    }

    #[test]
    fn priorities_of_f32_td_errors() {
        // Every f32 exponent, a few mantissas each, at the PER exponents.
        for e in -149..128 {
            for m in [1.0, 1.1, 1.37, 1.5, 1.99] {
                let td = (m * 2f64.powi(e)) as f32;
                for (alpha, eps) in [(0.6, 1e-6), (0.5, 0.0), (0.7, 0.01), (0.4, 1e-2)] {
                    assert_close(f64::from(td).abs() + eps, alpha);
                }
            }
        }
    }

    /// All dispatch paths give the bits of the scalar `pow`.
    #[test]
    fn batch_matches_scalar_bit_for_bit() {
        let xs: Vec<f64> = (0..203)
            .map(|i| match i % 4 {
                0 => f64::from(i) * 0.37,
                1 => 1.0 / f64::from(i + 1),
                2 => 2f64.powi(i - 100) * 1.3,
                _ => f64::from_bits(3 * i as u64),
            })
            .collect();
        for y in [0.0, 0.4, 0.6, 1.0, 1.7] {
            let want: Vec<u64> = xs.iter().map(|&x| pow(x, y).to_bits()).collect();
            let mut a = xs.clone();
            pow_in_place(&mut a, y);
            assert_eq!(a.iter().map(|v| v.to_bits()).collect::<Vec<_>>(), want);
            let mut b = xs.clone();
            pow_loop(&mut b, y);
            if y != 1.0 {
                assert_eq!(b.iter().map(|v| v.to_bits()).collect::<Vec<_>>(), want);
            }
            #[cfg(target_arch = "x86_64")]
            for (ok, f) in [
                (
                    is_x86_feature_detected!("avx512f"),
                    pow_avx512 as unsafe fn(&mut [f64], f64),
                ),
                (is_x86_feature_detected!("avx2"), pow_avx2),
            ] {
                if ok && y != 1.0 {
                    let mut c = xs.clone();
                    // SAFETY: the feature was detected.
                    unsafe { f(&mut c, y) };
                    assert_eq!(c.iter().map(|v| v.to_bits()).collect::<Vec<_>>(), want);
                }
            }
        }
    }

    proptest! {
        #[test]
        fn within_bound_of_powf(e in -1074.0f64..1023.0, m in 1.0f64..2.0, y in 0.0f64..1.0) {
            assert_close(m * e.exp2(), y);
        }

        #[test]
        fn within_bound_for_larger_exponents(x in 1e-12f64..1e12, y in 1.0f64..20.0) {
            assert_close(x, y);
        }
    }
}
