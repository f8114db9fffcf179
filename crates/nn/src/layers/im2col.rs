//! Unfolding an image into convolution columns (im2col) and folding them back (col2im), with
//! the phase split that makes strided, unpadded unfolding a plain copy, compiled for AVX2 when
//! the CPU has it. Used by [`super::Conv2d`].

// Unsafe code here: the AVX2 unfold/fold kernels (target_feature functions).
#![allow(unsafe_code)]

#[derive(Clone, Copy)]
pub(super) struct ConvGeom {
    pub(super) c: usize,
    pub(super) h: usize,
    pub(super) w: usize,
    pub(super) kh: usize,
    pub(super) kw: usize,
    pub(super) s: usize,
    pub(super) p: usize,
    pub(super) oh: usize,
    pub(super) ow: usize,
}

impl ConvGeom {
    pub(super) fn ckk(&self) -> usize {
        self.c * self.kh * self.kw
    }
    pub(super) fn ohw(&self) -> usize {
        self.oh * self.ow
    }
}

/// `d[x] = src[x * S]` for every `x` (`src` holds at least `(d.len() - 1) * S + 1` values).
/// A constant stride lets the compiler vectorize and drop the iterator state of `step_by`.
#[allow(clippy::inline_always)] // inlined into the AVX2 copies of `unfold` and `fold`
#[inline(always)]
fn gather<const S: usize>(d: &mut [f32], src: &[f32]) {
    if S == 1 {
        for (v, &a) in d.iter_mut().zip(src) {
            *v = a;
        }
    } else {
        for (v, c) in d.iter_mut().zip(src.chunks(S)) {
            *v = c[0];
        }
    }
}

/// `d[x * S] += s[x]` for every `x` (`d` holds at least `(s.len() - 1) * S + 1` values).
#[allow(clippy::inline_always)] // inlined into the AVX2 copies of `unfold` and `fold`
#[inline(always)]
fn scatter_add<const S: usize>(d: &mut [f32], s: &[f32]) {
    if S == 1 {
        for (a, &b) in d.iter_mut().zip(s) {
            *a += b;
        }
    } else {
        for (c, &b) in d.chunks_mut(S).zip(s) {
            c[0] += b;
        }
    }
}

/// Unfolds one image `[c, h, w]` into the first `oh*ow` columns of `cols`, a row-major
/// `[c*kh*kw, ld]` matrix (`ld >= oh*ow`; `cols` may end right after the last row's `oh*ow`
/// values). `Conv2d` uses `ld = oh*ow`; a wider `ld` would place images side by side.
#[allow(clippy::inline_always)] // inlined into the AVX2 copies of `unfold` and `fold`
#[inline(always)]
fn im2col(x: &[f32], g: ConvGeom, cols: &mut [f32], ld: usize) {
    let ohw = g.ohw();
    let mut row = 0;
    for c in 0..g.c {
        let plane = &x[c * g.h * g.w..(c + 1) * g.h * g.w];
        for i in 0..g.kh {
            for j in 0..g.kw {
                let dst = &mut cols[row * ld..row * ld + ohw];
                for oy in 0..g.oh {
                    let iy = (oy * g.s + i) as isize - g.p as isize;
                    let d = &mut dst[oy * g.ow..(oy + 1) * g.ow];
                    if iy < 0 || iy >= g.h as isize {
                        d.fill(0.0);
                        continue;
                    }
                    let src = &plane[iy as usize * g.w..(iy as usize + 1) * g.w];
                    if g.p == 0 {
                        // No padding: every tap is inside the image, no bounds tests.
                        match g.s {
                            1 => copy_short(d, &src[j..j + g.ow]),
                            2 => gather::<2>(d, &src[j..]),
                            3 => gather::<3>(d, &src[j..]),
                            4 => gather::<4>(d, &src[j..]),
                            s => {
                                for (v, &a) in d.iter_mut().zip(src[j..].iter().step_by(s)) {
                                    *v = a;
                                }
                            }
                        }
                    } else {
                        for (ox, v) in d.iter_mut().enumerate() {
                            let ix = (ox * g.s + j) as isize - g.p as isize;
                            *v = if ix < 0 || ix >= g.w as isize {
                                0.0
                            } else {
                                src[ix as usize]
                            };
                        }
                    }
                }
                row += 1;
            }
        }
    }
}

/// Folds the first `oh*ow` columns of `cols` (row-major `[c*kh*kw, ld]`, as in [`im2col`]) back,
/// adding into `dx: [c, h, w]`.
#[allow(clippy::inline_always)] // inlined into the AVX2 copies of `unfold` and `fold`
#[inline(always)]
fn col2im(cols: &[f32], g: ConvGeom, dx: &mut [f32], ld: usize) {
    let ohw = g.ohw();
    let mut row = 0;
    for c in 0..g.c {
        let plane = &mut dx[c * g.h * g.w..(c + 1) * g.h * g.w];
        for i in 0..g.kh {
            for j in 0..g.kw {
                let src = &cols[row * ld..row * ld + ohw];
                for oy in 0..g.oh {
                    let iy = (oy * g.s + i) as isize - g.p as isize;
                    if iy < 0 || iy >= g.h as isize {
                        continue;
                    }
                    let d = &mut plane[iy as usize * g.w..(iy as usize + 1) * g.w];
                    let s = &src[oy * g.ow..(oy + 1) * g.ow];
                    if g.p == 0 {
                        match g.s {
                            1 => scatter_add::<1>(&mut d[j..], s),
                            2 => scatter_add::<2>(&mut d[j..], s),
                            3 => scatter_add::<3>(&mut d[j..], s),
                            4 => scatter_add::<4>(&mut d[j..], s),
                            st => {
                                for (a, &b) in d[j..].iter_mut().step_by(st).zip(s) {
                                    *a += b;
                                }
                            }
                        }
                    } else {
                        for (ox, &v) in s.iter().enumerate() {
                            let ix = (ox * g.s + j) as isize - g.p as isize;
                            if ix >= 0 && (ix as usize) < g.w {
                                d[ix as usize] += v;
                            }
                        }
                    }
                }
                row += 1;
            }
        }
    }
}

/// Strided, unpadded convolutions unfold from a *phase-split* copy of the image: every input row
/// `x[c, y, :]` is stored as its `s` decimated phases `x[c, y, r], x[c, y, r + s], ...` (`r <
/// s`), each padded to `wq = ceil(w / s)` values. A tap `(i, j)` of output row `oy` then reads
/// `ow` *contiguous* values of phase `j % s` starting at `j / s`, so unfolding is a plain copy
/// instead of a strided gather (the split itself gathers only the input once, `kh·kw / s²` times
/// less data than the unfolded matrix).
#[derive(Clone, Copy)]
pub(super) struct Phases {
    /// Values per phase.
    wq: usize,
    /// Values per phase-split row (`s * wq`).
    wp: usize,
}

impl Phases {
    pub(super) fn new(g: ConvGeom) -> Option<Self> {
        (g.p == 0 && g.s > 1).then(|| {
            let wq = g.w.div_ceil(g.s);
            Self { wq, wp: wq * g.s }
        })
    }

    /// Values of the phase-split copy of one image.
    pub(super) fn len(self, g: ConvGeom) -> usize {
        g.c * g.h * self.wp
    }
}

/// `d.copy_from_slice(s)` for short rows (an unfolded row is 15–40 values), inlined: a call to
/// `memmove` per row cost more than the copy. Lengths must agree.
#[allow(clippy::inline_always)] // inlined into the AVX2 copies of `unfold` and `fold`
#[inline(always)]
fn copy_short(d: &mut [f32], s: &[f32]) {
    debug_assert_eq!(d.len(), s.len());
    let n = d.len();
    if n < 8 {
        for (a, &b) in d.iter_mut().zip(s) {
            *a = b;
        }
        return;
    }
    let mut dc = d.chunks_exact_mut(8);
    for (a, b) in (&mut dc).zip(s.chunks_exact(8)) {
        let b: &[f32; 8] = b.try_into().expect("chunk of 8");
        let a: &mut [f32; 8] = a.try_into().expect("chunk of 8");
        *a = *b;
    }
    if !dc.into_remainder().is_empty() {
        // The last 8 values, overlapping the chunks already copied.
        let b: &[f32; 8] = s[n - 8..].try_into().expect("8 values");
        let a: &mut [f32; 8] = (&mut d[n - 8..]).try_into().expect("8 values");
        *a = *b;
    }
}

/// `d[x] = s[x]` for `x < d.len()`, strided source `src[x * S]`, generic stride.
#[allow(clippy::inline_always)] // inlined into the AVX2 copies of `unfold` and `fold`
#[inline(always)]
fn gather_dyn(d: &mut [f32], src: &[f32], s: usize) {
    match s {
        1 => gather::<1>(d, src),
        2 => gather::<2>(d, src),
        3 => gather::<3>(d, src),
        4 => gather::<4>(d, src),
        s => {
            for (v, &a) in d.iter_mut().zip(src.iter().step_by(s)) {
                *v = a;
            }
        }
    }
}

/// `d[x * S] = s[x]` for `x < s.len()`.
#[allow(clippy::inline_always)] // inlined into the AVX2 copies of `unfold` and `fold`
#[inline(always)]
fn scatter<const S: usize>(d: &mut [f32], s: &[f32]) {
    for (c, &b) in d.chunks_mut(S).zip(s) {
        c[0] = b;
    }
}

/// Splits one image `[c, h, w]` into its phases (see [`Phases`]). Slots past the end of a
/// phase are left as they are: nothing reads them.
#[allow(clippy::inline_always)] // inlined into the AVX2 copies of `unfold` and `fold`
#[inline(always)]
pub(super) fn split_phases(x: &[f32], g: ConvGeom, ph: Phases, out: &mut [f32]) {
    for (src, dst) in x.chunks_exact(g.w).zip(out.chunks_exact_mut(ph.wp)) {
        for r in 0..g.s {
            // Phases past the row's end (a stride wider than the image) are empty.
            let cnt = g.w.saturating_sub(r).div_ceil(g.s);
            if cnt == 0 {
                break;
            }
            gather_dyn(&mut dst[r * ph.wq..r * ph.wq + cnt], &src[r..], g.s);
        }
    }
}

/// The inverse of [`split_phases`]: writes every value of `dx: [c, h, w]`.
#[allow(clippy::inline_always)] // inlined into the AVX2 copies of `unfold` and `fold`
#[inline(always)]
fn merge_phases(ph_buf: &[f32], g: ConvGeom, ph: Phases, dx: &mut [f32]) {
    for (dst, src) in dx.chunks_exact_mut(g.w).zip(ph_buf.chunks_exact(ph.wp)) {
        for r in 0..g.s {
            // Phases past the row's end (a stride wider than the image) are empty.
            let cnt = g.w.saturating_sub(r).div_ceil(g.s);
            if cnt == 0 {
                break;
            }
            let sv = &src[r * ph.wq..r * ph.wq + cnt];
            let d = &mut dst[r..];
            match g.s {
                2 => scatter::<2>(d, sv),
                3 => scatter::<3>(d, sv),
                4 => scatter::<4>(d, sv),
                s => {
                    for (a, &b) in d.iter_mut().step_by(s).zip(sv) {
                        *a = b;
                    }
                }
            }
        }
    }
}

/// [`im2col`] (with `ld = oh*ow`) from the phase split of an unpadded image.
#[allow(clippy::inline_always)] // inlined into the AVX2 copies of `unfold` and `fold`
#[inline(always)]
fn im2col_phased(ph_buf: &[f32], g: ConvGeom, ph: Phases, cols: &mut [f32]) {
    let (ow, ohw) = (g.ow, g.ohw());
    let mut rows = cols.chunks_exact_mut(ohw);
    for c in 0..g.c {
        for i in 0..g.kh {
            for j in 0..g.kw {
                let dst = rows.next().expect("cols has c*kh*kw rows");
                let off = (j % g.s) * ph.wq + j / g.s;
                for (oy, d) in dst.chunks_exact_mut(ow).enumerate() {
                    let at = (c * g.h + oy * g.s + i) * ph.wp + off;
                    copy_short(d, &ph_buf[at..at + ow]);
                }
            }
        }
    }
}

/// [`col2im`] (with `ld = oh*ow`) into the phase split of an unpadded image gradient.
#[allow(clippy::inline_always)] // inlined into the AVX2 copies of `unfold` and `fold`
#[inline(always)]
fn col2im_phased(cols: &[f32], g: ConvGeom, ph: Phases, ph_buf: &mut [f32]) {
    let (ow, ohw) = (g.ow, g.ohw());
    let mut rows = cols.chunks_exact(ohw);
    for c in 0..g.c {
        for i in 0..g.kh {
            for j in 0..g.kw {
                let src = rows.next().expect("cols has c*kh*kw rows");
                let off = (j % g.s) * ph.wq + j / g.s;
                for (oy, sv) in src.chunks_exact(ow).enumerate() {
                    let at = (c * g.h + oy * g.s + i) * ph.wp + off;
                    for (a, &b) in ph_buf[at..at + ow].iter_mut().zip(sv) {
                        *a += b;
                    }
                }
            }
        }
    }
}

/// Runs `$body` compiled for AVX2 when the CPU has it (the copies and adds of unfolding and
/// folding move 15–40-value rows: 32-byte instead of 16-byte moves), for the baseline otherwise.
/// The helpers the body calls are `#[inline(always)]` so that they are compiled for AVX2 too.
macro_rules! with_avx2 {
    ($name:ident, fn($($arg:ident: $ty:ty),*) $body:block) => {{
        #[cfg(target_arch = "x86_64")]
        #[target_feature(enable = "avx2")]
        fn $name($($arg: $ty),*) $body
        #[cfg(target_arch = "x86_64")]
        {
            if std::arch::is_x86_feature_detected!("avx2") {
                // SAFETY: the CPU supports AVX2, checked just above; the function is otherwise
                // safe code.
                unsafe { $name($($arg),*) };
                return;
            }
        }
        $body
    }};
}

/// Unfolds one image from its source: the phase split if `ph`, the image itself otherwise.
pub(super) fn unfold(src: &[f32], g: ConvGeom, ph: Option<Phases>, cols: &mut [f32]) {
    with_avx2!(unfold_avx2, fn(src: &[f32], g: ConvGeom, ph: Option<Phases>, cols: &mut [f32]) {
        match ph {
            Some(ph) => im2col_phased(src, g, ph, cols),
            None => im2col(src, g, cols, g.ohw()),
        }
    });
}

/// The adjoint of [`unfold`] for one image: `dx = col2im(dcols)`, through the phase split
/// `pbuf` if `ph` (then every value of `dx` is written), adding into `dx` otherwise.
pub(super) fn fold(
    dcols: &[f32],
    g: ConvGeom,
    ph: Option<Phases>,
    pbuf: &mut [f32],
    dx: &mut [f32],
) {
    with_avx2!(fold_avx2, fn(dcols: &[f32], g: ConvGeom, ph: Option<Phases>, pbuf: &mut [f32], dx: &mut [f32]) {
        match ph {
            Some(ph) => {
                pbuf.fill(0.0);
                col2im_phased(dcols, g, ph, pbuf);
                merge_phases(pbuf, g, ph, dx);
            }
            None => col2im(dcols, g, dx, g.ohw()),
        }
    });
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn naive_tap(g: ConvGeom, c: usize, i: usize, j: usize, oy: usize, ox: usize) -> Option<usize> {
        let iy = (oy * g.s + i) as isize - g.p as isize;
        let ix = (ox * g.s + j) as isize - g.p as isize;
        (iy >= 0 && ix >= 0 && (iy as usize) < g.h && (ix as usize) < g.w)
            .then(|| (c * g.h + iy as usize) * g.w + ix as usize)
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(256))]

        /// im2col and col2im (its adjoint) agree with the definition for strides 1..=5 (the
        /// specialized constant-stride loops and the generic one), with and without padding.
        #[test]
        fn im2col_col2im_match_naive(
            c in 1usize..3, kh in 1usize..5, kw in 1usize..5, s in 1usize..6, p in 0usize..3,
            extra_h in 0usize..12, extra_w in 0usize..12, seed in any::<u32>(),
        ) {
            let (h, w) = ((kh + extra_h).saturating_sub(2 * p).max(1), (kw + extra_w).saturating_sub(2 * p).max(1));
            prop_assume!(h + 2 * p >= kh && w + 2 * p >= kw);
            let (oh, ow) = ((h + 2 * p - kh) / s + 1, (w + 2 * p - kw) / s + 1);
            let g = ConvGeom { c, h, w, kh, kw, s, p, oh, ow };
            let val = |i: usize| ((i as u32 ^ seed).wrapping_mul(2654435761) >> 20) as f32;
            let x: Vec<f32> = (0..c * h * w).map(val).collect();
            let mut cols = vec![f32::NAN; g.ckk() * g.ohw()];
            im2col(&x, g, &mut cols, g.ohw());
            let cv: Vec<f32> = (0..cols.len()).map(|i| val(i + 7)).collect();
            let mut dx = vec![0.0f32; x.len()];
            col2im(&cv, g, &mut dx, g.ohw());
            let mut want_dx = vec![0.0f32; x.len()];
            for ci in 0..c {
                for i in 0..kh {
                    for j in 0..kw {
                        let row = (ci * kh + i) * kw + j;
                        for oy in 0..oh {
                            for ox in 0..ow {
                                let at = row * g.ohw() + oy * ow + ox;
                                let tap = naive_tap(g, ci, i, j, oy, ox);
                                prop_assert_eq!(cols[at], tap.map_or(0.0, |t| x[t]));
                                if let Some(t) = tap {
                                    want_dx[t] += cv[at];
                                }
                            }
                        }
                    }
                }
            }
            prop_assert_eq!(dx, want_dx);
        }

        /// The phase split and its inverse are exact inverses on every stride and width.
        #[test]
        fn phase_split_round_trips(c in 1usize..3, h in 1usize..5, w in 1usize..20, s in 2usize..6, seed in any::<u32>()) {
            let g = ConvGeom { c, h, w, kh: 1, kw: 1, s, p: 0, oh: (h - 1) / s + 1, ow: (w - 1) / s + 1 };
            let ph = Phases::new(g).unwrap();
            let x: Vec<f32> = (0..c * h * w).map(|i| ((i as u32 ^ seed).wrapping_mul(2654435761) >> 20) as f32).collect();
            let mut buf = vec![f32::NAN; ph.len(g)];
            split_phases(&x, g, ph, &mut buf);
            let mut back = vec![f32::NAN; x.len()];
            merge_phases(&buf, g, ph, &mut back);
            prop_assert_eq!(back, x);
        }
    }
}
