//! Matrix products: faer for batched GEMM, a hand-written SIMD matrix-vector kernel for batch 1.

use std::cell::Cell;

use faer::mat::{MatMut, MatRef};
use faer::{Accum, Par};

/// How many threads a matrix product may use.
///
/// The default is [`Parallelism::Sequential`], because training runs are usually parallel across
/// seeds or environments already. The setting is per thread ([`set_parallelism`]), so two training
/// runs on two threads never fight over it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Parallelism {
    /// One thread (faer's `Par::Seq`).
    #[default]
    Sequential,
    /// Up to this many threads of the global rayon pool (0 means all of them).
    Rayon(usize),
}

thread_local! {
    static PARALLELISM: Cell<Parallelism> = const { Cell::new(Parallelism::Sequential) };
}

/// Sets the parallelism of every matrix product run on the calling thread from now on.
pub fn set_parallelism(par: Parallelism) {
    PARALLELISM.with(|p| p.set(par));
}

/// The parallelism of matrix products on the calling thread.
pub fn parallelism() -> Parallelism {
    PARALLELISM.with(Cell::get)
}

fn faer_par() -> Par {
    match parallelism() {
        Parallelism::Sequential => Par::Seq,
        Parallelism::Rayon(n) => Par::rayon(n),
    }
}

/// `c = alpha * op(a) * op(b) (+ c if accumulate)`, all row-major.
///
/// `op(a)` is `m x k`: `a` is stored as `m x k` if `!ta`, or as `k x m` if `ta`.
/// `op(b)` is `k x n`: `b` is stored as `k x n` if `!tb`, or as `n x k` if `tb`.
/// Callers guarantee the slice lengths.
#[allow(clippy::fn_params_excessive_bools)]
pub(crate) fn gemm(
    m: usize,
    n: usize,
    k: usize,
    a: &[f32],
    ta: bool,
    b: &[f32],
    tb: bool,
    c: &mut [f32],
    accumulate: bool,
    alpha: f32,
) {
    debug_assert_eq!(a.len(), m * k);
    debug_assert_eq!(b.len(), k * n);
    debug_assert_eq!(c.len(), m * n);
    if m == 0 || n == 0 {
        return;
    }
    if k == 0 {
        if !accumulate {
            c.fill(0.0);
        }
        return;
    }
    let a_ref = if ta {
        MatRef::from_row_major_slice(a, k, m).transpose()
    } else {
        MatRef::from_row_major_slice(a, m, k)
    };
    let b_ref = if tb {
        MatRef::from_row_major_slice(b, n, k).transpose()
    } else {
        MatRef::from_row_major_slice(b, k, n)
    };
    let c_mut = MatMut::from_row_major_slice_mut(c, m, n);
    let beta = if accumulate {
        Accum::Add
    } else {
        Accum::Replace
    };
    faer::linalg::matmul::matmul(c_mut, beta, a_ref, b_ref, alpha, faer_par());
}

/// `y[o] = bias[o] + sum_i w[o, i] * x[i]` with `w` row-major `[y.len(), x.len()]`.
///
/// This is the batch-1 path: faer is tuned for large blocks and reaches only ~1.5 GFLOP/s on a
/// vector, while contiguous rows and wide dot products stream the weights at memory speed.
pub(crate) fn matvec(w: &[f32], x: &[f32], bias: Option<&[f32]>, y: &mut [f32]) {
    debug_assert_eq!(w.len(), x.len() * y.len());
    #[cfg(target_arch = "x86_64")]
    {
        if std::arch::is_x86_feature_detected!("avx512f") {
            // SAFETY: the CPU supports AVX-512F, checked just above.
            unsafe { matvec_avx512(w, x, bias, y) };
            return;
        }
        if std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma")
        {
            // SAFETY: the CPU supports AVX2 and FMA, checked just above.
            unsafe { matvec_avx2(w, x, bias, y) };
            return;
        }
    }
    matvec_body::<false>(w, x, bias, y);
}

/// `y[o] = bias[o] + w[o, :] · x` for every row `o`; 8 rows share each load of `x`, and the
/// last partial chunk of 16 uses masked loads (no scalar tail).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,avx2,fma")]
fn matvec_avx512(w: &[f32], x: &[f32], bias: Option<&[f32]>, y: &mut [f32]) {
    use std::arch::x86_64::{
        __m512, __mmask16, _mm512_fmadd_ps, _mm512_loadu_ps, _mm512_maskz_loadu_ps,
        _mm512_reduce_add_ps, _mm512_setzero_ps,
    };
    const R: usize = 8;
    let n = x.len();
    let rows = y.len();
    let body = n / 16 * 16;
    let rem = n - body;
    let mask: __mmask16 = ((1u32 << rem) - 1) as u16;
    let xp = x.as_ptr();
    let wp = w.as_ptr();
    let mut o = 0;
    while o < rows {
        let nr = (rows - o).min(R);
        let mut acc: [__m512; R] = [_mm512_setzero_ps(); R];
        let mut i = 0;
        while i < body {
            // SAFETY: i + 16 <= body <= n and o + r < rows, so every load is inside x (len n)
            // and w (len rows * n).
            unsafe {
                let xv = _mm512_loadu_ps(xp.add(i));
                for (r, a) in acc.iter_mut().enumerate().take(nr) {
                    *a = _mm512_fmadd_ps(_mm512_loadu_ps(wp.add((o + r) * n + i)), xv, *a);
                }
            }
            i += 16;
        }
        if rem > 0 {
            // SAFETY: the mask enables only the `rem` lanes at body..n, all inside the slices;
            // masked-off lanes are not read.
            unsafe {
                let xv = _mm512_maskz_loadu_ps(mask, xp.add(body));
                for (r, a) in acc.iter_mut().enumerate().take(nr) {
                    let wv = _mm512_maskz_loadu_ps(mask, wp.add((o + r) * n + body));
                    *a = _mm512_fmadd_ps(wv, xv, *a);
                }
            }
        }
        for (r, a) in acc.iter().enumerate().take(nr) {
            y[o + r] = _mm512_reduce_add_ps(*a) + bias.map_or(0.0, |b| b[o + r]);
        }
        o += nr;
    }
}

/// AVX2 + FMA version of [`matvec_avx512`].
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
fn matvec_avx2(w: &[f32], x: &[f32], bias: Option<&[f32]>, y: &mut [f32]) {
    use std::arch::x86_64::{
        __m256, _mm_add_ps, _mm_add_ss, _mm_cvtss_f32, _mm_movehdup_ps, _mm_movehl_ps,
        _mm256_castps256_ps128, _mm256_extractf128_ps, _mm256_fmadd_ps, _mm256_loadu_ps,
        _mm256_setzero_ps,
    };
    #[inline]
    #[target_feature(enable = "avx2,fma")]
    fn hsum(v: __m256) -> f32 {
        let lo = _mm256_castps256_ps128(v);
        let hi = _mm256_extractf128_ps::<1>(v);
        let s = _mm_add_ps(lo, hi);
        let s = _mm_add_ps(s, _mm_movehl_ps(s, s));
        _mm_cvtss_f32(_mm_add_ss(s, _mm_movehdup_ps(s)))
    }
    let n = x.len();
    let rows = y.len();
    let body = n / 8 * 8;
    let xp = x.as_ptr();
    let wp = w.as_ptr();
    let tail = |o: usize, s: f32| -> f32 {
        let mut s = s;
        for i in body..n {
            s = w[o * n + i].mul_add(x[i], s);
        }
        s + bias.map_or(0.0, |b| b[o])
    };
    let mut o = 0;
    while o + 4 <= rows {
        let mut acc: [__m256; 4] = [_mm256_setzero_ps(); 4];
        let mut i = 0;
        while i < body {
            // SAFETY: i + 8 <= body <= n and o + r < rows: all loads in bounds.
            unsafe {
                let xv = _mm256_loadu_ps(xp.add(i));
                for (r, a) in acc.iter_mut().enumerate() {
                    *a = _mm256_fmadd_ps(_mm256_loadu_ps(wp.add((o + r) * n + i)), xv, *a);
                }
            }
            i += 8;
        }
        for (r, a) in acc.iter().enumerate() {
            y[o + r] = tail(o + r, hsum(*a));
        }
        o += 4;
    }
    while o < rows {
        let mut a = _mm256_setzero_ps();
        let mut i = 0;
        while i < body {
            // SAFETY: as above.
            unsafe {
                a = _mm256_fmadd_ps(
                    _mm256_loadu_ps(wp.add(o * n + i)),
                    _mm256_loadu_ps(xp.add(i)),
                    a,
                );
            }
            i += 8;
        }
        y[o] = tail(o, hsum(a));
        o += 1;
    }
}

const LANES: usize = 16;

#[allow(clippy::inline_always)] // must inline into the target_feature wrappers
#[inline(always)]
fn fmadd<const FMA: bool>(a: f32, b: f32, c: f32) -> f32 {
    if FMA { a.mul_add(b, c) } else { a * b + c }
}

#[allow(clippy::inline_always)] // must inline into the target_feature wrappers
#[inline(always)]
fn hsum(a: &[f32; LANES]) -> f32 {
    // Pairwise tree: vectorizes and keeps the rounding error small.
    let mut h = [0.0f32; LANES / 2];
    for l in 0..LANES / 2 {
        h[l] = a[l] + a[l + LANES / 2];
    }
    let mut q = [0.0f32; LANES / 4];
    for l in 0..LANES / 4 {
        q[l] = h[l] + h[l + LANES / 4];
    }
    (q[0] + q[2]) + (q[1] + q[3])
}

#[allow(clippy::inline_always)] // must inline into the target_feature wrappers
#[inline(always)]
fn lane_fma<const FMA: bool>(acc: &mut [f32; LANES], w: &[f32; LANES], x: &[f32; LANES]) {
    for l in 0..LANES {
        acc[l] = fmadd::<FMA>(w[l], x[l], acc[l]);
    }
}

#[allow(clippy::inline_always)] // must inline into the target_feature wrappers
#[inline(always)]
fn matvec_body<const FMA: bool>(w: &[f32], x: &[f32], bias: Option<&[f32]>, y: &mut [f32]) {
    let n = x.len();
    let rows = y.len();
    let body = n / LANES * LANES;
    let (xb, xt) = x.split_at(body);
    let mut o = 0;
    while o + 4 <= rows {
        let r = &w[o * n..(o + 4) * n];
        let (w0, r) = r.split_at(n);
        let (w1, r) = r.split_at(n);
        let (w2, w3) = r.split_at(n);
        let mut a = [[0.0f32; LANES]; 4];
        for ((((xs, r0), r1), r2), r3) in xb
            .chunks_exact(LANES)
            .zip(w0.chunks_exact(LANES))
            .zip(w1.chunks_exact(LANES))
            .zip(w2.chunks_exact(LANES))
            .zip(w3.chunks_exact(LANES))
        {
            let xs: &[f32; LANES] = xs.try_into().unwrap_or(&[0.0; LANES]);
            lane_fma::<FMA>(&mut a[0], r0.try_into().unwrap_or(&[0.0; LANES]), xs);
            lane_fma::<FMA>(&mut a[1], r1.try_into().unwrap_or(&[0.0; LANES]), xs);
            lane_fma::<FMA>(&mut a[2], r2.try_into().unwrap_or(&[0.0; LANES]), xs);
            lane_fma::<FMA>(&mut a[3], r3.try_into().unwrap_or(&[0.0; LANES]), xs);
        }
        let mut s = [hsum(&a[0]), hsum(&a[1]), hsum(&a[2]), hsum(&a[3])];
        for (i, &xv) in xt.iter().enumerate() {
            s[0] = fmadd::<FMA>(w0[body + i], xv, s[0]);
            s[1] = fmadd::<FMA>(w1[body + i], xv, s[1]);
            s[2] = fmadd::<FMA>(w2[body + i], xv, s[2]);
            s[3] = fmadd::<FMA>(w3[body + i], xv, s[3]);
        }
        for j in 0..4 {
            y[o + j] = s[j] + bias.map_or(0.0, |b| b[o + j]);
        }
        o += 4;
    }
    while o < rows {
        let w0 = &w[o * n..(o + 1) * n];
        let mut a = [0.0f32; LANES];
        for (xs, r0) in xb.chunks_exact(LANES).zip(w0.chunks_exact(LANES)) {
            lane_fma::<FMA>(
                &mut a,
                r0.try_into().unwrap_or(&[0.0; LANES]),
                xs.try_into().unwrap_or(&[0.0; LANES]),
            );
        }
        let mut s = hsum(&a);
        for (i, &xv) in xt.iter().enumerate() {
            s = fmadd::<FMA>(w0[body + i], xv, s);
        }
        y[o] = s + bias.map_or(0.0, |b| b[o]);
        o += 1;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn matvec_matches_naive() {
        for (rows, n) in [(1, 1), (3, 17), (4, 16), (7, 33), (300, 400), (5, 0)] {
            let w: Vec<f32> = (0..rows * n)
                .map(|i| ((i * 37 % 101) as f32 - 50.0) / 50.0)
                .collect();
            let x: Vec<f32> = (0..n)
                .map(|i| ((i * 13 % 29) as f32 - 14.0) / 14.0)
                .collect();
            let b: Vec<f32> = (0..rows).map(|i| i as f32 * 0.1).collect();
            let mut y = vec![0.0; rows];
            matvec(&w, &x, Some(&b), &mut y);
            for o in 0..rows {
                let r: f64 = b[o] as f64
                    + (0..n)
                        .map(|i| w[o * n + i] as f64 * x[i] as f64)
                        .sum::<f64>();
                assert!(
                    (y[o] as f64 - r).abs() < 1e-4 * (1.0 + r.abs()),
                    "{rows}x{n}"
                );
            }
        }
    }
}
