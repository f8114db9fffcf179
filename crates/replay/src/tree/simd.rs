//! The SIMD versions of the sum tree's per-group kernels (AVX-512F, and AVX2 with FMA
//! for CPUs without AVX-512), and the `target_feature` entry points that run a whole
//! update or descent with them. Every kernel gives the bits of its portable version in
//! [`super`] (`SumOp::combine`, `select`), so results do not depend on the CPU; the
//! dispatch (runtime feature detection) stays in [`super`].
//!
//! Everything here is x86_64 only.

// Unsafe code here: the AVX-512 and AVX2+FMA tree select (intrinsics).
#![allow(unsafe_code)]

use super::{Group, K, KTree, Op, SumTree, pick};

/// [`SumOp::combine`] in one register, in the same pairwise order (adjacent pairs, then
/// pairs of pairs, then halves), so equal bit for bit.
///
/// # Safety
/// The CPU supports AVX-512F.
#[target_feature(enable = "avx512f")]
#[inline]
pub(super) unsafe fn sum_avx512(g: &Group) -> f64 {
    use std::arch::x86_64::{
        _mm512_add_pd, _mm512_cvtsd_f64, _mm512_load_pd, _mm512_permute_pd, _mm512_permutex_pd,
        _mm512_shuffle_f64x2,
    };
    // SAFETY: `Group` is 64-byte aligned and holds 8 f64.
    let v = unsafe { _mm512_load_pd(g.0.as_ptr()) };
    let a = _mm512_add_pd(v, _mm512_permute_pd::<0b0101_0101>(v)); // lane 2i: g[2i] + g[2i+1]
    let b = _mm512_add_pd(a, _mm512_permutex_pd::<0b0100_1110>(a)); // lane 4i: pairs of pairs
    let c = _mm512_add_pd(b, _mm512_shuffle_f64x2::<0b0100_1110>(b, b)); // lane 0: halves
    _mm512_cvtsd_f64(c)
}

impl<O: Op> KTree<O> {
    /// [`set_many`](Self::set_many) of a sum tree with AVX-512.
    ///
    /// # Safety
    /// The CPU supports AVX-512F.
    #[target_feature(enable = "avx512f")]
    pub(super) unsafe fn set_many_avx512(&mut self, slots: &[usize], vals: &[f64]) {
        // SAFETY: the caller guarantees AVX-512F.
        self.update(slots, vals, |g| unsafe { sum_avx512(g) });
    }
}

impl SumTree {
    /// The level-by-level descent of [`find_many`](Self::find_many) with AVX2 and FMA.
    ///
    /// # Safety
    /// The CPU supports AVX2 and FMA.
    #[target_feature(enable = "avx2,fma")]
    pub(super) unsafe fn descend_avx2(
        &self,
        us: &mut [f64],
        out: &mut [usize],
        found: impl FnMut(usize),
    ) {
        // SAFETY: the caller guarantees AVX2 and FMA.
        self.descend(us, out, |g, u| unsafe { select_avx2(g, u) }, found);
    }

    /// The level-by-level descent of [`find_many`](Self::find_many) with AVX-512.
    ///
    /// # Safety
    /// The CPU supports AVX-512F.
    #[target_feature(enable = "avx512f")]
    pub(super) unsafe fn descend_avx512(
        &self,
        us: &mut [f64],
        out: &mut [usize],
        found: impl FnMut(usize),
    ) {
        // SAFETY: the caller guarantees AVX-512F.
        self.descend(us, out, |g, u| unsafe { select_avx512(g, u) }, found);
    }

    /// [`find`](Self::find)'s descent with AVX2 and FMA.
    ///
    /// # Safety
    /// The CPU supports AVX2 and FMA.
    #[target_feature(enable = "avx2,fma")]
    pub(super) unsafe fn descend_one_avx2(&self, u: f64) -> usize {
        // SAFETY: the caller guarantees AVX2 and FMA.
        self.descend_one(u, |g, u| unsafe { select_avx2(g, u) })
    }

    /// [`find`](Self::find)'s descent with AVX-512.
    ///
    /// # Safety
    /// The CPU supports AVX-512F.
    #[target_feature(enable = "avx512f")]
    pub(super) unsafe fn descend_one_avx512(&self, u: f64) -> usize {
        // SAFETY: the caller guarantees AVX-512F.
        self.descend_one(u, |g, u| unsafe { select_avx512(g, u) })
    }
}

/// Eight zeros then eight ones: the window starting at `8 - j` has ones in lanes `j..8`.
const SCAN_MASKS: [f64; 2 * K] = [
    0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0,
];

/// [`select`] with AVX-512F. Lane c forms `P_c` by adding `s_1, …, s_c` in turn to
/// `s_0`: step j is one fused multiply-add `P + M_j · s_j` with `s_j` broadcast from
/// memory and `M_j` a constant 0/1 vector (1 in lanes `j..8`). `1 · s + P` rounds as
/// `s + P` does and `0 · s + P` is `P` (but for the sign of a zero sum, which changes no
/// comparison and no `u - P`), so the sums are bit for bit the sequential ones. This
/// scan needs no shuffle: a log-step scan needed three, plus a positivity test, and the
/// shuffle port was the bottleneck (~12 cycles a select). Masked adds would do the same
/// arithmetic, but the compiler turns them back into shuffles and blends.
///
/// # Safety
/// The CPU supports AVX-512F.
#[target_feature(enable = "avx512f")]
#[inline]
pub(super) unsafe fn select_avx512(grp: &Group, u: f64) -> (usize, f64) {
    use std::arch::x86_64::{
        _CMP_LT_OQ, _mm512_cmp_pd_mask, _mm512_fmadd_pd, _mm512_loadu_pd, _mm512_set1_pd,
        _mm512_storeu_pd,
    };
    let g = &grp.0;
    let mut p = _mm512_set1_pd(g[0]);
    for (j, &v) in g.iter().enumerate().skip(1) {
        // SAFETY: `MASKS[8 - j..16 - j]` is 8 f64 in bounds (j in 1..8).
        let m = unsafe { _mm512_loadu_pd(SCAN_MASKS[K - j..].as_ptr()) };
        p = _mm512_fmadd_pd(m, _mm512_set1_pd(v), p);
    }
    let above = _mm512_cmp_pd_mask::<_CMP_LT_OQ>(_mm512_set1_pd(u), p);
    let chosen = (u32::from(above) | 1 << K).trailing_zeros() as usize;
    // sums[c + 1] = P_c and sums[0] = 0, so P_{chosen-1} is sums[chosen].
    let mut sums = [0.0f64; K + 1];
    // SAFETY: `sums[1..]` holds 8 f64; the store is unaligned.
    unsafe { _mm512_storeu_pd(sums[1..].as_mut_ptr(), p) };
    pick(g, chosen, u, sums[chosen])
}

/// Whether [`select_avx2`] can run: AVX2 and FMA (CPUs without AVX-512, such as AMD
/// before Zen 4).
#[inline]
pub(super) fn has_avx2_fma() -> bool {
    std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma")
}

/// [`select`] with AVX2 and FMA: [`select_avx512`]'s arithmetic in two 4-lane halves.
/// The low half forms `P_0..P_3` with three masked FMAs; the high half forms `P_4..P_7`
/// by adding `s_1, s_2, s_3` to `s_0` in all its lanes (so it holds `P_3` bit for bit),
/// then four masked FMAs. The two scans are independent (no shuffle; one cross-lane
/// shuffle comes after, in the lane maximum that gives `P_{chosen-1}`), and every lane adds the same values in the same order as the portable scan, so the results are
/// bit for bit equal. On an AVX2-only AMD EPYC, `find_many` of 64 queries took
/// 1.8–3.0 µs against 2.4–4.1 µs with the portable scan in a 1000-leaf tree (all in
/// cache), and 3.4–6.3 µs against 4.6–8.7 µs at 10^6 leaves (three interleaved runs).
///
/// # Safety
/// The CPU supports AVX2 and FMA.
#[target_feature(enable = "avx2,fma")]
#[inline]
pub(super) unsafe fn select_avx2(grp: &Group, u: f64) -> (usize, f64) {
    use std::arch::x86_64::{
        _CMP_LT_OQ, _mm256_add_pd, _mm256_andnot_pd, _mm256_cmp_pd, _mm256_cvtsd_f64,
        _mm256_fmadd_pd, _mm256_loadu_pd, _mm256_max_pd, _mm256_movemask_pd, _mm256_permute_pd,
        _mm256_permute2f128_pd, _mm256_set1_pd,
    };
    let g = &grp.0;
    let mut lo = _mm256_set1_pd(g[0]);
    let mut hi = lo;
    // Index loops with constant bounds (unrolled): `enumerate().skip()` became a call.
    for j in 1..4 {
        let v = _mm256_set1_pd(g[j]);
        // SAFETY: `MASKS[8 - j..12 - j]` is 4 f64 in bounds (j in 1..4); ones in lanes j..4.
        let m = unsafe { _mm256_loadu_pd(SCAN_MASKS[K - j..].as_ptr()) };
        lo = _mm256_fmadd_pd(m, v, lo);
        hi = _mm256_add_pd(hi, v);
    }
    for j in 4..K {
        let v = _mm256_set1_pd(g[j]);
        // SAFETY: `MASKS[12 - j..16 - j]` is 4 f64 in bounds (j in 4..8); ones in high
        // lanes j - 4..4, that is in children j..8.
        let m = unsafe { _mm256_loadu_pd(SCAN_MASKS[K + 4 - j..].as_ptr()) };
        hi = _mm256_fmadd_pd(m, v, hi);
    }
    let uv = _mm256_set1_pd(u);
    let (above_lo, above_hi) = (
        _mm256_cmp_pd::<_CMP_LT_OQ>(uv, lo),
        _mm256_cmp_pd::<_CMP_LT_OQ>(uv, hi),
    );
    let bits = _mm256_movemask_pd(above_lo) | _mm256_movemask_pd(above_hi) << 4;
    let chosen = (bits.cast_unsigned() | 1 << K).trailing_zeros() as usize;
    // P_{chosen-1} is the largest P_c <= u (P is non-decreasing; +0 when none is),
    // taken as a lane maximum instead of a store and a read back at a variable index.
    let passed = _mm256_max_pd(
        _mm256_andnot_pd(above_lo, lo),
        _mm256_andnot_pd(above_hi, hi),
    );
    let m = _mm256_max_pd(passed, _mm256_permute2f128_pd::<1>(passed, passed));
    let m = _mm256_max_pd(m, _mm256_permute_pd::<0b0101>(m));
    pick(g, chosen, u, _mm256_cvtsd_f64(m))
}
