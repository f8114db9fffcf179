//! Matrix products: faer for batched GEMM, a hand-written SIMD matrix-vector kernel for batch 1.

// Unsafe code here: AVX2/AVX-512 matrix kernels (target_feature functions and intrinsics).
#![allow(unsafe_code)]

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
    /// Two threads for pairs of independent passes ([`crate::join2`]: a twin-critic
    /// learner's two critics), each pass's matrix products on one thread. For small networks,
    /// whose products are too short to split across a pool, and bitwise the same results as
    /// [`Parallelism::Sequential`].
    Pair,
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

/// Runs `f` with [`Parallelism::Sequential`] on the calling thread, restoring the previous
/// setting afterwards (also when `f` panics): the per-chunk work of a batch-parallel layer,
/// or of a learner that runs two networks on two threads.
pub fn sequentially<R>(f: impl FnOnce() -> R) -> R {
    struct Restore(Parallelism);
    impl Drop for Restore {
        fn drop(&mut self) {
            set_parallelism(self.0);
        }
    }
    let _restore = Restore(parallelism());
    set_parallelism(Parallelism::Sequential);
    f()
}

fn faer_par() -> Par {
    match parallelism() {
        Parallelism::Sequential | Parallelism::Pair => Par::Seq,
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
#[cfg(test)]
pub(crate) fn matvec(w: &[f32], x: &[f32], bias: Option<&[f32]>, y: &mut [f32]) {
    matvec_act(w, x, bias, y, false);
}

/// `y[o] = bias[o] + sum_i w[o, i] * x[i]` with `w` row-major `[y.len(), x.len()]`, then
/// `y = max(y, 0)` if `relu` (fused into the stores on the AVX-512 path, so a Linear + ReLU pair
/// costs no second pass over `y`).
///
/// This is the batch-1 path: faer is tuned for large blocks and reaches only ~1.5 GFLOP/s on a
/// vector, while contiguous rows and wide dot products stream the weights at memory speed.
pub(crate) fn matvec_act(w: &[f32], x: &[f32], bias: Option<&[f32]>, y: &mut [f32], relu: bool) {
    debug_assert_eq!(w.len(), x.len() * y.len());
    #[cfg(target_arch = "x86_64")]
    {
        if std::arch::is_x86_feature_detected!("avx512f") {
            // SAFETY: the CPU supports AVX-512F, checked just above.
            unsafe { matvec_avx512(w, x, bias, y, relu) };
            return;
        }
        if std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma")
        {
            // SAFETY: the CPU supports AVX2 and FMA, checked just above.
            unsafe { matvec_avx2(w, x, bias, y) };
            relu_slice(y, relu);
            return;
        }
    }
    matvec_body::<false>(w, x, bias, y);
    relu_slice(y, relu);
}

/// `y = max(y, 0)` if `relu` (as [`Activation::Relu`](crate::Activation::Relu) computes it).
fn relu_slice(y: &mut [f32], relu: bool) {
    if relu {
        for v in y {
            *v = v.max(0.0);
        }
    }
}

/// `y[o] = bias[o] + w[o, :] · x` for every row `o`, AVX-512.
///
/// Short rows whose length is `16 P / Q` for a small period (`n` = 12, 20, 24, 28, 36, 40, 44,
/// 56, 72, 88) go through [`short_rows_avx512`] in groups of 16 rows; everything else (and the
/// groups at the ends of `w` it cannot read safely) through [`rows_avx512`]: rows in blocks of
/// 8 (then 4, then 1) that share each load of `x`, one accumulator per row. Each row is walked in
/// 16-lane chunks that start `shift` elements *before* the row: when the row length is a multiple
/// of 16 every row has the same alignment, and `shift` is chosen so that every weight load is
/// 64-byte aligned (a misaligned stream of zmm loads splits every load over two cache lines and
/// costs ~40% of the L2 bandwidth this kernel lives on). The first and last chunks are masked
/// loads, so no lane outside `w` or `x` is read and there is no scalar tail. Eight row sums are
/// reduced together by a transpose-add tree.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,avx2,fma")]
fn matvec_avx512(w: &[f32], x: &[f32], bias: Option<&[f32]>, y: &mut [f32], relu: bool) {
    let n = x.len();
    let rows = y.len();
    if n == 0 {
        for (o, v) in y.iter_mut().enumerate() {
            *v = bias.map_or(0.0, |b| b[o]);
        }
        relu_slice(y, relu);
        return;
    }
    let shift = if n.is_multiple_of(16) {
        (w.as_ptr() as usize / 4) % 16
    } else {
        0
    };
    let span = Span::new(shift, n);
    let (lo, hi) = short_rows_dispatch(w, x, bias, y, relu).unwrap_or((rows, rows));
    // SAFETY: 0..lo and hi..rows are row ranges of `y`; `span` covers 0..n.
    unsafe {
        rows_range_avx512(w, x, bias, y, span, 0, lo, relu);
        rows_range_avx512(w, x, bias, y, span, hi, rows, relu);
    }
}

/// Rows `from..to` with [`rows_avx512`].
///
/// # Safety
/// The CPU supports AVX-512F; `from <= to <= y.len()`, `w.len() == y.len() * x.len()`,
/// `x.len() > 0`, and `span == Span::new(shift, x.len())` with `shift < 16`.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,avx2,fma")]
unsafe fn rows_range_avx512(
    w: &[f32],
    x: &[f32],
    bias: Option<&[f32]>,
    y: &mut [f32],
    span: Span,
    from: usize,
    to: usize,
    relu: bool,
) {
    let mut o = from;
    while o + 8 <= to {
        // SAFETY: rows o..o + 8 are inside `w` (len rows * n) and `y`; `span` covers 0..n.
        unsafe { rows_avx512::<8>(w, x, bias, y, o, span, relu) };
        o += 8;
    }
    if o + 4 <= to {
        // SAFETY: as above, rows o..o + 4.
        unsafe { rows_avx512::<4>(w, x, bias, y, o, span, relu) };
        o += 4;
    }
    while o < to {
        // SAFETY: as above, row o.
        unsafe { rows_avx512::<1>(w, x, bias, y, o, span, relu) };
        o += 1;
    }
}

/// Runs the short-row kernel on the 16-row groups it can take; returns the row range it did.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,avx2,fma")]
fn short_rows_dispatch(
    w: &[f32],
    x: &[f32],
    bias: Option<&[f32]>,
    y: &mut [f32],
    relu: bool,
) -> Option<(usize, usize)> {
    let n = x.len();
    let s = (w.as_ptr() as usize / 4) % 16;
    // Groups g with rows 16g..16g + 16 whose reads (from 16g n - s to (16g + 16) n + 16 - s when
    // s > 0) stay inside `w`.
    let g0 = usize::from(s > 0);
    let tail = if s > 0 { 16 - s } else { 0 };
    let mut g1 = y.len() / 16;
    while g1 > g0 && (16 * g1) * n + tail > w.len() {
        g1 -= 1;
    }
    if g1 <= g0 {
        return None;
    }
    macro_rules! go {
        ($p:literal, $q:literal) => {
            match s {
                // SAFETY: n == 16 P / Q, the pointer shift is S, groups g0..g1 read inside `w`.
                0 => unsafe { short_rows_avx512::<$p, $q, 0>(w, x, bias, y, g0, g1, relu) },
                // SAFETY: as above, with S = 4.
                4 => unsafe { short_rows_avx512::<$p, $q, 4>(w, x, bias, y, g0, g1, relu) },
                // SAFETY: as above, with S = 8.
                8 => unsafe { short_rows_avx512::<$p, $q, 8>(w, x, bias, y, g0, g1, relu) },
                // SAFETY: as above, with S = 12.
                12 => unsafe { short_rows_avx512::<$p, $q, 12>(w, x, bias, y, g0, g1, relu) },
                _ => return None,
            }
        };
    }
    match n {
        12 => go!(3, 4),
        20 => go!(5, 4),
        28 => go!(7, 4),
        36 => go!(9, 4),
        44 => go!(11, 4),
        24 => go!(3, 2),
        40 => go!(5, 2),
        56 => go!(7, 2),
        72 => go!(9, 2),
        88 => go!(11, 2),
        _ => return None,
    }
    Some((16 * g0, 16 * g1))
}

/// Lanes of vector `j` (elements `16j..16j + 16` counted from the aligned base) inside `lo..hi`.
const fn lane_mask(j: usize, lo: usize, hi: usize) -> u16 {
    let a = lo.saturating_sub(16 * j);
    let b = if hi < 16 * j + 16 { hi - 16 * j } else { 16 };
    if b <= a || hi <= 16 * j {
        return 0;
    }
    let hi_bits: u32 = if b >= 16 { 0xffff } else { (1u32 << b) - 1 };
    let lo_bits: u32 = (1u32 << a) - 1;
    (hi_bits & !lo_bits) as u16
}

/// `v[l] = t[l ^ (1 << L)]`.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
#[inline]
fn swap_lanes<const L: u32>(t: std::arch::x86_64::__m512) -> std::arch::x86_64::__m512 {
    use std::arch::x86_64::{_mm512_permute_ps, _mm512_shuffle_f32x4};
    match L {
        0 => _mm512_permute_ps::<0b10_11_00_01>(t),
        1 => _mm512_permute_ps::<0b01_00_11_10>(t),
        2 => _mm512_shuffle_f32x4::<0b10_11_00_01>(t, t),
        _ => _mm512_shuffle_f32x4::<0b01_00_11_10>(t, t),
    }
}

/// Lanes with bit `L` clear: `a[l] + a[l ^ bit]`; set: `b[l] + b[l ^ bit]`.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
#[inline]
fn merge_lanes<const L: u32>(
    a: std::arch::x86_64::__m512,
    b: std::arch::x86_64::__m512,
) -> std::arch::x86_64::__m512 {
    use std::arch::x86_64::{_mm512_add_ps, _mm512_mask_blend_ps};
    let m: u16 = match L {
        0 => 0xaaaa,
        1 => 0xcccc,
        2 => 0xf0f0,
        _ => 0xff00,
    };
    let u = _mm512_mask_blend_ps(m, a, b);
    let t = _mm512_mask_blend_ps(m, b, a);
    _mm512_add_ps(u, swap_lanes::<L>(t))
}

/// `v` rotated so that lane `c` holds lane `(c + rot) mod 16`.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
#[inline]
fn canonical_lanes(v: std::arch::x86_64::__m512, rot: usize) -> std::arch::x86_64::__m512 {
    use std::arch::x86_64::{_mm512_permutexvar_ps, _mm512_set_epi32};
    if rot.is_multiple_of(16) {
        return v;
    }
    let r = (rot % 16) as i32;
    let i = |c: i32| (c + r) & 15;
    let idx = _mm512_set_epi32(
        i(15),
        i(14),
        i(13),
        i(12),
        i(11),
        i(10),
        i(9),
        i(8),
        i(7),
        i(6),
        i(5),
        i(4),
        i(3),
        i(2),
        i(1),
        i(0),
    );
    _mm512_permutexvar_ps(idx, v)
}

/// The sum of the 16 lanes in the order of the merge trees ([`merge_lanes`] 0 to 3: lanes
/// `l ^ 1`, then `l ^ 2`, `l ^ 4`, `l ^ 8`), so that a row sums the same however it is reduced.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
#[inline]
fn hsum_pairwise(v: std::arch::x86_64::__m512) -> f32 {
    use std::arch::x86_64::{_mm512_add_ps, _mm512_cvtss_f32};
    let v = _mm512_add_ps(v, swap_lanes::<0>(v));
    let v = _mm512_add_ps(v, swap_lanes::<1>(v));
    let v = _mm512_add_ps(v, swap_lanes::<2>(v));
    let v = _mm512_add_ps(v, swap_lanes::<3>(v));
    _mm512_cvtss_f32(v)
}

/// Short rows, `n = 16 P / Q` (`Q` rows fill exactly `P` zmm vectors), 16 rows per group.
///
/// Misaligned per-row chunks are what make short rows slow (every row starts at another lane, so
/// most loads split over two cache lines, and each row needs its own reduction). Here the weights
/// are read as one flat stream of 64-byte-aligned vectors (the group is `n` vectors, and the
/// pointer is `S` floats past a 64-byte boundary), multiplied by an `x` pattern of period `P`
/// vectors built once per call (lane `l` of vector `j` is `x[(16j + l - S) mod n]`), and each row
/// collects its lanes with masked multiply-adds. The 16 row vectors of a group are reduced
/// together by a blend/swap/add tree ([`merge_lanes`]) into one vector of 16 sums, stored with
/// the bias in one go. All indices are compile-time constants (`P`, `Q`, `S` and the unrolled
/// row/vector loops), so the masks fold and everything stays in registers.
///
/// # Safety
/// AVX-512F; `x.len() == 16 P / Q`, `w` starts `S` floats after a 64-byte boundary, and for every
/// group `g` in `g0..g1`, rows `16g..16g + 16` exist in `y` and floats `16g n - S` to
/// `(16g + 16) n + 16 - S` (when `S > 0`, else `(16g + 16) n`) lie in `w`.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,avx2,fma")]
#[allow(unused_assignments)] // the unrolled merge tree writes l1..l3 in some expansions only
unsafe fn short_rows_avx512<const P: usize, const Q: usize, const S: usize>(
    w: &[f32],
    x: &[f32],
    bias: Option<&[f32]>,
    y: &mut [f32],
    g0: usize,
    g1: usize,
    relu: bool,
) {
    use std::arch::x86_64::{
        __m512, _mm512_add_ps, _mm512_fmadd_ps, _mm512_loadu_ps, _mm512_mask3_fmadd_ps,
        _mm512_max_ps, _mm512_setzero_ps, _mm512_storeu_ps,
    };
    const MAXV: usize = 13;
    let n = 16 * P / Q;
    debug_assert_eq!(x.len(), n);
    assert!(P < MAXV && Q.is_power_of_two() && Q <= 16 && n <= 96 && x.len() == n);
    // x pattern: lane l of vector j is x[(16j + l - S) mod n].
    let mut xs = [0.0f32; 16 * MAXV];
    let len = 16 * (P + 1);
    let mut f = 0;
    let mut src = (16 * n - S) % n;
    while f < len {
        let c = (n - src).min(len - f);
        xs[f..f + c].copy_from_slice(&x[src..src + c]);
        f += c;
        src = 0;
    }
    // SAFETY: xs holds 16 * MAXV floats.
    let xv: [__m512; MAXV] =
        std::array::from_fn(|j| unsafe { _mm512_loadu_ps(xs.as_ptr().add(16 * j)) });
    let period = 16 * P; // floats per Q rows
    // Unrolled by hand (a macro over literals): every index below is a constant, so the x
    // pattern, the weight vectors and the merge tree stay in registers.
    macro_rules! unroll {
        ($v:ident in [$($lit:literal),*] $body:block) => { $( { let $v: usize = $lit; $body } )* };
    }
    for g in g0..g1 {
        let base = w.as_ptr().wrapping_add(16 * g * n).wrapping_sub(S);
        let (mut l0, mut l1, mut l2, mut l3) = (
            _mm512_setzero_ps(),
            _mm512_setzero_ps(),
            _mm512_setzero_ps(),
            _mm512_setzero_ps(),
        );
        unroll!(k in [0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15] {
            let (per, r) = (k / Q, k % Q);
            let pb = base.wrapping_add(per * period);
            let lo = S + r * n;
            let hi = lo + n;
            let j0 = lo / 16;
            let j1 = (hi - 1) / 16;
            // SAFETY: vector j of this period lies inside `w` whenever some lane of it is in
            // the row (caller's contract); no other vector is loaded.
            let ld = |j: usize| unsafe { _mm512_loadu_ps(pb.add(16 * j)) };
            let m0 = lane_mask(j0, lo, hi);
            // fma onto +0, as the per-row kernel (so that zero products give the same zeros).
            let zero = _mm512_setzero_ps();
            let mut acc = if m0 == 0xffff {
                _mm512_fmadd_ps(ld(j0), xv[j0], zero)
            } else {
                _mm512_mask3_fmadd_ps(ld(j0), xv[j0], zero, m0)
            };
            unroll!(t in [1, 2, 3, 4, 5, 6] {
                let j = j0 + t;
                if j <= j1 {
                    let m = lane_mask(j, lo, hi);
                    acc = if m == 0xffff {
                        _mm512_fmadd_ps(ld(j), xv[j], acc)
                    } else {
                        _mm512_mask3_fmadd_ps(ld(j), xv[j], acc, m)
                    };
                }
            });
            // Element e of this row sits in lane (S + k n + e) mod 16: rotate so that lane c
            // holds class c, as the per-row kernel does, so both give the same bits.
            let acc = canonical_lanes(acc, (S + k * n) % 16);
            // Binary-counter merge tree over the 16 rows of the group.
            if k.is_multiple_of(2) {
                l0 = acc;
            } else {
                let v = merge_lanes::<0>(l0, acc);
                if (k >> 1).is_multiple_of(2) {
                    l1 = v;
                } else {
                    let v = merge_lanes::<1>(l1, v);
                    if (k >> 2).is_multiple_of(2) {
                        l2 = v;
                    } else {
                        let v = merge_lanes::<2>(l2, v);
                        if (k >> 3).is_multiple_of(2) {
                            l3 = v;
                        } else {
                            l0 = merge_lanes::<3>(l3, v);
                        }
                    }
                }
            }
        });
        // After 16 rows the full result is in l0 (written by the last merge).
        let mut out = l0;
        let o = 16 * g;
        if let Some(b) = bias {
            // SAFETY: rows o..o + 16 exist, so does b[o..o + 16].
            out = _mm512_add_ps(out, unsafe { _mm512_loadu_ps(b[o..o + 16].as_ptr()) });
        }
        if relu {
            out = _mm512_max_ps(out, _mm512_setzero_ps());
        }
        // SAFETY: rows o..o + 16 exist in `y`.
        unsafe { _mm512_storeu_ps(y[o..o + 16].as_mut_ptr(), out) };
    }
}

/// How a row of `n` elements is cut into 16-lane chunks that start `shift` elements early.
#[cfg(target_arch = "x86_64")]
#[derive(Clone, Copy)]
struct Span {
    shift: usize,
    /// Number of chunks (at least 1 when `n > 0`).
    chunks: usize,
    /// Lanes of the first chunk that lie in the row.
    head: u16,
    /// Lanes of the last chunk that lie in the row (equal to `head` if there is one chunk).
    tail: u16,
}

#[cfg(target_arch = "x86_64")]
impl Span {
    fn new(shift: usize, n: usize) -> Self {
        let len = shift + n;
        let chunks = len.div_ceil(16);
        let upto = |k: usize| -> u32 { if k >= 16 { 0xffff } else { (1u32 << k) - 1 } };
        let head = (upto(len) & !upto(shift)) as u16;
        let tail = if chunks == 1 {
            head
        } else {
            upto(len - 16 * (chunks - 1)) as u16
        };
        Self {
            shift,
            chunks,
            head,
            tail,
        }
    }
}

/// `R` rows starting at `o` (see [`matvec_avx512`]).
///
/// # Safety
/// The CPU supports AVX-512F; `o + R <= y.len()`, `w.len() == y.len() * x.len()`, `x.len() > 0`,
/// and `span == Span::new(shift, x.len())` with `shift < 16`.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,avx2,fma")]
#[inline]
unsafe fn rows_avx512<const R: usize>(
    w: &[f32],
    x: &[f32],
    bias: Option<&[f32]>,
    y: &mut [f32],
    o: usize,
    span: Span,
    relu: bool,
) {
    use std::arch::x86_64::{
        __m512, _MM_HINT_T0, _mm_prefetch, _mm512_fmadd_ps, _mm512_loadu_ps, _mm512_maskz_loadu_ps,
        _mm512_setzero_ps,
    };
    let n = x.len();
    // Chunk c of row r covers elements 16c - shift .. 16c - shift + 16 of the row. The base
    // pointers may point before the slices; they are only dereferenced through masked loads
    // (head) or at offsets inside the slices.
    let xb = x.as_ptr().wrapping_sub(span.shift);
    let wb = w.as_ptr().wrapping_add(o * n).wrapping_sub(span.shift);
    let mut acc: [__m512; R] = [_mm512_setzero_ps(); R];
    // SAFETY: for all loads below, lane l of chunk c is element 16c + l - shift of the row; the
    // head/tail masks enable exactly the lanes with 0 <= 16c + l - shift < n, masked-off lanes are
    // not accessed, and middle chunks (0 < c < chunks - 1) lie entirely inside the row. Row
    // o + r < y.len() is inside `w` (len y.len() * n); the CPU check is the caller's.
    unsafe {
        let xv = _mm512_maskz_loadu_ps(span.head, xb);
        for (r, a) in acc.iter_mut().enumerate() {
            let wv = _mm512_maskz_loadu_ps(span.head, wb.wrapping_add(r * n));
            *a = _mm512_fmadd_ps(wv, xv, *a);
        }
        if span.chunks > 1 {
            let last = 16 * (span.chunks - 1);
            let mut i = 16;
            // Software prefetch of the next block, R lines per chunk step, in address order
            // (the 8 row streams of a block start 8 new hardware-prefetch streams at every block
            // boundary; measured ~1-3% on the 400 -> 300 actor layer, within the noise of the
            // shared machine but won 5 of 7 alternating runs). Prefetches do not fault, so the
            // lines past the end of `w` on the last block are harmless.
            let nb = wb.wrapping_add(R * n);
            while i < last {
                if R == 8 {
                    for r in 0..R {
                        _mm_prefetch::<_MM_HINT_T0>(nb.wrapping_add((i / 16 * R + r) * 16).cast());
                    }
                }
                let xv = _mm512_loadu_ps(xb.wrapping_add(i));
                for (r, a) in acc.iter_mut().enumerate() {
                    *a = _mm512_fmadd_ps(_mm512_loadu_ps(wb.wrapping_add(r * n + i)), xv, *a);
                }
                i += 16;
            }
            let xv = _mm512_maskz_loadu_ps(span.tail, xb.wrapping_add(last));
            for (r, a) in acc.iter_mut().enumerate() {
                let wv = _mm512_maskz_loadu_ps(span.tail, wb.wrapping_add(r * n + last));
                *a = _mm512_fmadd_ps(wv, xv, *a);
            }
        }
    }
    // Lane l holds the elements of class (l - shift) mod 16; they are rotated so that lane c holds
    // class c, whatever the pointer's alignment (results must not depend on where the allocator
    // put `w`). For 8-row blocks with a shift that is a multiple of 4 (16-byte aligned
    // allocations) the rotation commutes with the first two merge levels and is done after them,
    // on 2 vectors instead of 8.
    let late = R.is_multiple_of(8) && span.shift.is_multiple_of(4);
    if span.shift != 0 && !late {
        for a in &mut acc {
            *a = canonical_lanes(*a, span.shift);
        }
    }
    let rot = if late { span.shift } else { 0 };
    if R.is_multiple_of(8) {
        for g in 0..R / 8 {
            let out: &mut [f32; 8] = (&mut y[o + 8 * g..o + 8 * g + 8])
                .try_into()
                .unwrap_or_else(|_| unreachable!());
            hsum8_avx512(
                std::array::from_fn(|r| acc[8 * g + r]),
                rot,
                bias.map(|b| &b[o + 8 * g..o + 8 * g + 8]),
                out,
                relu,
            );
        }
    } else {
        for (r, a) in acc.iter().enumerate() {
            let v = hsum_pairwise(*a) + bias.map_or(0.0, |b| b[o + r]);
            // As `vmaxps(v, 0)` in the 8- and 16-row paths (0 for v <= 0 or NaN).
            y[o + r] = if !relu || v > 0.0 { v } else { 0.0 };
        }
    }
}

/// `out[r] = bias[r] + sum of the 16 lanes of acc[r]` for 8 accumulators at once
/// (transpose-add tree).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,avx2,fma")]
#[inline]
#[allow(clippy::large_types_passed_by_value)] // inlined; by value keeps the accumulators in registers
fn hsum8_avx512(
    acc: [std::arch::x86_64::__m512; 8],
    rot: usize,
    bias: Option<&[f32]>,
    out: &mut [f32; 8],
    relu: bool,
) {
    use std::arch::x86_64::{
        _mm256_add_ps, _mm256_castpd_ps, _mm256_loadu_ps, _mm256_max_ps, _mm256_setzero_ps,
        _mm256_storeu_ps, _mm512_castps_pd, _mm512_castps512_ps256, _mm512_extractf64x4_pd,
    };
    // Three blend/swap/add levels leave row r's partial sums in lanes r and r + 8.
    let m01 = merge_lanes::<0>(acc[0], acc[1]);
    let m23 = merge_lanes::<0>(acc[2], acc[3]);
    let m45 = merge_lanes::<0>(acc[4], acc[5]);
    let m67 = merge_lanes::<0>(acc[6], acc[7]);
    // A rotation by a multiple of 4 commutes with the two levels above (lane pairs l ^ 1, l ^ 2
    // stay pairs), so a caller may leave it to here (`rot`, 0 if already canonical).
    debug_assert!(rot.is_multiple_of(4));
    let q0 = canonical_lanes(merge_lanes::<1>(m01, m23), rot);
    let q1 = canonical_lanes(merge_lanes::<1>(m45, m67), rot);
    let o = merge_lanes::<2>(q0, q1);
    let s = _mm256_add_ps(
        _mm512_castps512_ps256(o),
        _mm256_castpd_ps(_mm512_extractf64x4_pd::<1>(_mm512_castps_pd(o))),
    );
    let s = match bias {
        Some(b) => {
            assert!(b.len() >= 8);
            // SAFETY: `b` holds at least 8 floats (asserted).
            _mm256_add_ps(s, unsafe { _mm256_loadu_ps(b.as_ptr()) })
        }
        None => s,
    };
    let s = if relu {
        _mm256_max_ps(s, _mm256_setzero_ps())
    } else {
        s
    };
    // SAFETY: `out` holds 8 floats.
    unsafe { _mm256_storeu_ps(out.as_mut_ptr(), s) };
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
    use proptest::prelude::*;

    type Kernel = fn(&[f32], &[f32], Option<&[f32]>, &mut [f32], bool);

    /// Every matvec kernel this CPU can run, by name, with the ReLU flag (the kernels without a
    /// fused ReLU get it as a pass afterwards, as `matvec_act` does).
    fn kernels() -> Vec<(&'static str, Kernel)> {
        let mut k: Vec<(&'static str, Kernel)> = vec![
            ("dispatch", matvec_act),
            ("dispatch-then-relu", |w, x, b, y, relu| {
                matvec(w, x, b, y);
                relu_slice(y, relu);
            }),
            ("portable", |w, x, b, y, relu| {
                matvec_body::<false>(w, x, b, y);
                relu_slice(y, relu);
            }),
        ];
        #[cfg(target_arch = "x86_64")]
        {
            if std::arch::is_x86_feature_detected!("avx512f") {
                // SAFETY: AVX-512F is present (checked just above).
                k.push(("avx512", |w, x, b, y, relu| unsafe {
                    matvec_avx512(w, x, b, y, relu);
                }));
            }
            if std::arch::is_x86_feature_detected!("avx2")
                && std::arch::is_x86_feature_detected!("fma")
            {
                // SAFETY: AVX2 and FMA are present (checked just above).
                k.push(("avx2", |w, x, b, y, relu| {
                    // SAFETY: AVX2 and FMA are present (checked just above).
                    unsafe { matvec_avx2(w, x, b, y) };
                    relu_slice(y, relu);
                }));
            }
        }
        k
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(256))]

        /// All kernels agree with a naive f64 loop for random shapes (lengths that are not
        /// multiples of the SIMD width, 0/1-sized edges) and random slice alignments (the
        /// AVX-512 kernel picks its chunk shift from the weight pointer).
        #[test]
        fn matvec_kernels_match_naive(
            rows in prop_oneof![0usize..40, 0usize..70],
            n in prop_oneof![
                0usize..4,
                0usize..70,
                Just(16usize),
                Just(32),
                Just(400),
                Just(36),
                Just(300),
                Just(17),
                Just(1),
            ],
            w_off in 0usize..16,
            x_off in 0usize..16,
            with_bias in any::<bool>(),
            relu in any::<bool>(),
            seed in any::<u32>(),
        ) {
            let val = |i: usize, salt: u32| -> f32 {
                let h = (i as u32 ^ salt).wrapping_mul(2654435761).wrapping_add(seed);
                ((h >> 8) % 2001) as f32 / 1000.0 - 1.0
            };
            let wbuf: Vec<f32> = (0..w_off + rows * n).map(|i| val(i, 1)).collect();
            let xbuf: Vec<f32> = (0..x_off + n).map(|i| val(i, 2)).collect();
            let (w, x) = (&wbuf[w_off..], &xbuf[x_off..]);
            let b: Vec<f32> = (0..rows).map(|i| val(i, 3)).collect();
            let bias = with_bias.then_some(&b[..]);
            for (name, k) in kernels() {
                let mut y = vec![f32::NAN; rows];
                k(w, x, bias, &mut y, relu);
                for o in 0..rows {
                    let r = bias.map_or(0.0, |b| b[o] as f64)
                        + (0..n).map(|i| w[o * n + i] as f64 * x[i] as f64).sum::<f64>();
                    let r = if relu { r.max(0.0) } else { r };
                    prop_assert!(
                        (y[o] as f64 - r).abs() < 1e-5 * (1.0 + n as f64),
                        "{name}: rows {rows} n {n} offsets {w_off}/{x_off} row {o}: {} vs {r}",
                        y[o]
                    );
                }
            }
        }
    }

    /// The short-row kernel (n = 36 and the other `16 P / Q` shapes it takes) against a naive
    /// f64 loop at every pointer alignment, for row counts around its 16-row groups (the groups
    /// it cannot read safely go through the per-row kernel).
    #[test]
    fn short_rows_match_naive() {
        for n in [12usize, 20, 24, 28, 36, 40, 44, 56, 72, 88] {
            for rows in [1usize, 15, 16, 17, 31, 32, 33, 47, 48, 49, 64, 100, 400] {
                for w_off in 0..16 {
                    let wbuf: Vec<f32> = (0..w_off + rows * n + 16)
                        .map(|i| ((i * 37 % 101) as f32 - 50.0) / 50.0)
                        .collect();
                    let x: Vec<f32> = (0..n)
                        .map(|i| ((i * 13 % 29) as f32 - 14.0) / 14.0)
                        .collect();
                    let b: Vec<f32> = (0..rows).map(|i| i as f32 * 0.1 - 3.0).collect();
                    // Shift the slice so that every pointer alignment is seen.
                    let a = (wbuf.as_ptr() as usize / 4) % 16;
                    let start = (16 - a + w_off) % 16;
                    let w = &wbuf[start..start + rows * n];
                    for (name, k) in kernels() {
                        for (bias, relu) in
                            [(None, false), (Some(&b[..]), false), (Some(&b[..]), true)]
                        {
                            let mut y = vec![f32::NAN; rows];
                            k(w, &x, bias, &mut y, relu);
                            for o in 0..rows {
                                let r = bias.map_or(0.0, |b| f64::from(b[o]))
                                    + (0..n)
                                        .map(|i| f64::from(w[o * n + i]) * f64::from(x[i]))
                                        .sum::<f64>();
                                let r = if relu { r.max(0.0) } else { r };
                                assert!(
                                    (f64::from(y[o]) - r).abs() < 1e-4 * (1.0 + r.abs()),
                                    "{name}: {rows}x{n} shift {w_off} row {o}: {} vs {r}",
                                    y[o]
                                );
                            }
                        }
                    }
                }
            }
        }
    }

    /// The same weights and input give bit-identical outputs wherever the weights sit in memory:
    /// a run's result must not depend on what the allocator returned (determinism across runs).
    #[test]
    fn matvec_is_independent_of_alignment() {
        for n in [3usize, 12, 16, 17, 36, 64, 88, 300, 400] {
            for rows in [1usize, 4, 9, 16, 17, 33, 64, 100] {
                let vals: Vec<f32> = (0..rows * n)
                    .map(|i| ((i * 37 % 101) as f32 - 50.0) / 49.0 + (i as f32) * 1e-3)
                    .collect();
                let x: Vec<f32> = (0..n)
                    .map(|i| ((i * 13 % 29) as f32 - 14.0) / 13.0)
                    .collect();
                let b: Vec<f32> = (0..rows).map(|i| i as f32 * 0.1 - 3.0).collect();
                let mut first: Option<Vec<u32>> = None;
                for off in 0..16 {
                    let mut buf = vec![0.0f32; rows * n + 32];
                    let a = (buf.as_ptr() as usize / 4) % 16;
                    let start = (16 - a + off) % 16;
                    buf[start..start + rows * n].copy_from_slice(&vals);
                    let w = &buf[start..start + rows * n];
                    let mut y = vec![f32::NAN; rows];
                    matvec_act(w, &x, Some(&b), &mut y, false);
                    let bits: Vec<u32> = y.iter().map(|v| v.to_bits()).collect();
                    match &first {
                        None => first = Some(bits),
                        Some(f) => assert_eq!(f, &bits, "{rows}x{n}: offset {off} differs"),
                    }
                }
            }
        }
    }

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
