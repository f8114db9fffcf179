//! Layers with explicit `forward` (caching what `backward` needs) and `backward` (accumulating
//! parameter gradients, returning the input gradient).

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use crate::error::{NnError, Result, shape_err};
use crate::init::{Init, init_params};
use crate::linalg::{gemm, matvec_act};
use crate::params::{Param, Parameters};
use crate::tensor::Tensor;

/// Batches below this size take the matrix-vector path instead of faer.
const MATVEC_MAX_BATCH: usize = 4;

/// `out[b, :] = bias + w · x[b, :]` for `x: [batch, in]`, `w: [out, in]`, `out: [batch, out]`,
/// followed by a ReLU if `relu` (fused into the matrix-vector kernel's stores for small batches).
#[allow(clippy::too_many_arguments)]
pub(crate) fn linear_apply(
    x: &[f32],
    batch: usize,
    w: &[f32],
    bias: Option<&[f32]>,
    n_in: usize,
    n_out: usize,
    out: &mut [f32],
    relu: bool,
) {
    if batch < MATVEC_MAX_BATCH {
        for b in 0..batch {
            matvec_act(
                w,
                &x[b * n_in..(b + 1) * n_in],
                bias,
                &mut out[b * n_out..(b + 1) * n_out],
                relu,
            );
        }
        return;
    }
    match bias {
        Some(bias) => {
            for r in out.chunks_exact_mut(n_out.max(1)) {
                r.copy_from_slice(bias);
            }
        }
        None => out.fill(0.0),
    }
    gemm(batch, n_out, n_in, x, false, w, true, out, true, 1.0);
    if relu {
        Activation::Relu.apply_slice(out);
    }
}

/// A fully connected layer `y = x Wᵀ + b`, with `W: [out, in]` and `b: [out]` (PyTorch's layout).
/// Input `[batch, in]`, output `[batch, out]`.
#[derive(Debug, Clone, PartialEq)]
pub struct Linear {
    /// `[out_features, in_features]`.
    pub weight: Param,
    /// `[out_features]`.
    pub bias: Param,
    input: Tensor,
    cached: bool,
}

impl Linear {
    /// A layer with PyTorch's default init ([`Init::UniformFanIn`]), seeded.
    pub fn new(in_features: usize, out_features: usize, seed: u64) -> Self {
        Self::with_init(in_features, out_features, Init::UniformFanIn, seed)
    }

    /// A layer with the given init, seeded.
    pub fn with_init(in_features: usize, out_features: usize, init: Init, seed: u64) -> Self {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        Self::with_rng(in_features, out_features, init, &mut rng)
    }

    pub(crate) fn with_rng(
        in_features: usize,
        out_features: usize,
        init: Init,
        rng: &mut ChaCha8Rng,
    ) -> Self {
        let mut w = Tensor::zeros(&[out_features, in_features]);
        let mut b = Tensor::zeros(&[out_features]);
        init_params(init, &mut w, &mut b, rng);
        Self {
            weight: Param::new(w),
            bias: Param::new(b),
            input: Tensor::default(),
            cached: false,
        }
    }

    /// Number of inputs.
    pub fn in_features(&self) -> usize {
        self.weight.value.cols()
    }

    /// Number of outputs.
    pub fn out_features(&self) -> usize {
        self.weight.value.rows()
    }

    fn check_input(&self, x: &Tensor) -> Result<usize> {
        if x.ndim() != 2 || x.cols() != self.in_features() {
            return Err(shape_err(
                format!("Linear({}->{})", self.in_features(), self.out_features()),
                &[x.rows(), self.in_features()],
                x.shape(),
            ));
        }
        Ok(x.rows())
    }

    fn apply(&self, x: &Tensor) -> Result<Tensor> {
        let b = self.check_input(x)?;
        // Overwritten entirely by `linear_apply`.
        let mut out = Tensor::dirty_pooled(&[b, self.out_features()]);
        linear_apply(
            x.data(),
            b,
            self.weight.value.data(),
            Some(self.bias.value.data()),
            self.in_features(),
            self.out_features(),
            out.data_mut(),
            false,
        );
        Ok(out)
    }

    /// Forward pass; caches the input for [`Linear::backward`].
    pub fn forward(&mut self, x: &Tensor) -> Result<Tensor> {
        let out = self.apply(x)?;
        self.input.assign(x);
        self.cached = true;
        Ok(out)
    }

    /// Backward pass: accumulates `dW += gᵀ x`, `db += Σ_batch g` and returns `dx = g W`.
    pub fn backward(&mut self, grad_out: &Tensor) -> Result<Tensor> {
        self.backward_opt(grad_out, true, true)
            .map(Option::unwrap_or_default)
    }

    pub(crate) fn backward_opt(
        &mut self,
        g: &Tensor,
        need_input: bool,
        need_params: bool,
    ) -> Result<Option<Tensor>> {
        if !self.cached {
            return Err(NnError::NoForwardCache {
                layer: "Linear".into(),
            });
        }
        let (n_in, n_out, b) = (self.in_features(), self.out_features(), self.input.rows());
        if g.shape() != [b, n_out] {
            return Err(shape_err("Linear backward", &[b, n_out], g.shape()));
        }
        if need_params {
            gemm(
                n_out,
                n_in,
                b,
                g.data(),
                true,
                self.input.data(),
                false,
                self.weight.grad.data_mut(),
                true,
                1.0,
            );
            let db = self.bias.grad.data_mut();
            for r in g.data().chunks_exact(n_out.max(1)) {
                for (d, &v) in db.iter_mut().zip(r) {
                    *d += v;
                }
            }
        }
        if !need_input {
            return Ok(None);
        }
        // Overwritten entirely by the (non-accumulating) product.
        let mut dx = Tensor::dirty_pooled(&[b, n_in]);
        gemm(
            b,
            n_in,
            n_out,
            g.data(),
            false,
            self.weight.value.data(),
            false,
            dx.data_mut(),
            false,
            1.0,
        );
        Ok(Some(dx))
    }

    /// Re-initializes weight and bias.
    pub fn reinit(&mut self, init: Init, seed: u64) {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        init_params(init, &mut self.weight.value, &mut self.bias.value, &mut rng);
    }

    fn jvp(
        &self,
        x: &Tensor,
        dx: &Tensor,
        dp: Option<(&[f32], &[f32])>,
    ) -> Result<(Tensor, Tensor)> {
        let y = self.apply(x)?;
        let (b, n_in, n_out) = (x.rows(), self.in_features(), self.out_features());
        let mut dy = Tensor::zeros(&[b, n_out]);
        if let Some((dw, db)) = dp {
            for r in dy.data_mut().chunks_exact_mut(n_out.max(1)) {
                r.copy_from_slice(db);
            }
            gemm(
                b,
                n_out,
                n_in,
                x.data(),
                false,
                dw,
                true,
                dy.data_mut(),
                true,
                1.0,
            );
        }
        gemm(
            b,
            n_out,
            n_in,
            dx.data(),
            false,
            self.weight.value.data(),
            true,
            dy.data_mut(),
            true,
            1.0,
        );
        Ok((y, dy))
    }
}

/// A 2-d convolution (cross-correlation, as `torch.nn.Conv2d`) with stride and zero padding.
/// Input `[batch, in_channels, h, w]`, weight `[out_channels, in_channels, kh, kw]`, bias
/// `[out_channels]`, output `[batch, out_channels, oh, ow]` with `oh = (h + 2p - kh) / s + 1`.
/// Implemented as im2col + one GEMM per image (see `Conv2d::apply` for why not one per batch).
#[derive(Debug, Clone, PartialEq)]
pub struct Conv2d {
    /// `[out_channels, in_channels, kh, kw]`.
    pub weight: Param,
    /// `[out_channels]`.
    pub bias: Param,
    stride: usize,
    padding: usize,
    /// One image's unfolded matrix (scratch), then every cached image's unfolding source
    /// (see `Conv2d::apply`).
    cols: Vec<f32>,
    in_shape: Vec<usize>,
    cached: bool,
}

#[derive(Clone, Copy)]
struct ConvGeom {
    c: usize,
    h: usize,
    w: usize,
    kh: usize,
    kw: usize,
    s: usize,
    p: usize,
    oh: usize,
    ow: usize,
}

impl ConvGeom {
    fn ckk(&self) -> usize {
        self.c * self.kh * self.kw
    }
    fn ohw(&self) -> usize {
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
struct Phases {
    /// Values per phase.
    wq: usize,
    /// Values per phase-split row (`s * wq`).
    wp: usize,
}

impl Phases {
    fn new(g: ConvGeom) -> Option<Self> {
        (g.p == 0 && g.s > 1).then(|| {
            let wq = g.w.div_ceil(g.s);
            Self { wq, wp: wq * g.s }
        })
    }

    /// Values of the phase-split copy of one image.
    fn len(self, g: ConvGeom) -> usize {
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
fn split_phases(x: &[f32], g: ConvGeom, ph: Phases, out: &mut [f32]) {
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
fn unfold(src: &[f32], g: ConvGeom, ph: Option<Phases>, cols: &mut [f32]) {
    with_avx2!(unfold_avx2, fn(src: &[f32], g: ConvGeom, ph: Option<Phases>, cols: &mut [f32]) {
        match ph {
            Some(ph) => im2col_phased(src, g, ph, cols),
            None => im2col(src, g, cols, g.ohw()),
        }
    });
}

/// The adjoint of [`unfold`] for one image: `dx = col2im(dcols)`, through the phase split
/// `pbuf` if `ph` (then every value of `dx` is written), adding into `dx` otherwise.
fn fold(dcols: &[f32], g: ConvGeom, ph: Option<Phases>, pbuf: &mut [f32], dx: &mut [f32]) {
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

/// Sum of `xs` in 16 interleaved partial sums, in a fixed order (a single running sum is a
/// dependency chain of one add latency per value; the bias gradient of conv1 at batch 32 sums
/// 1.3 M values).
#[inline]
fn sum_wide(xs: &[f32]) -> f32 {
    let mut acc = [0.0f32; 16];
    let mut it = xs.chunks_exact(16);
    for c in &mut it {
        for (a, &v) in acc.iter_mut().zip(c) {
            *a += v;
        }
    }
    for (a, &v) in acc.iter_mut().zip(it.remainder()) {
        *a += v;
    }
    acc.iter().sum()
}

impl Conv2d {
    /// A convolution with PyTorch's default init, seeded. `kernel` is square; see
    /// [`Conv2d::with_init`] for the general form.
    pub fn new(
        in_channels: usize,
        out_channels: usize,
        kernel: usize,
        stride: usize,
        padding: usize,
        seed: u64,
    ) -> Result<Self> {
        Self::with_init(
            in_channels,
            out_channels,
            (kernel, kernel),
            stride,
            padding,
            Init::UniformFanIn,
            seed,
        )
    }

    /// A convolution with a `(kh, kw)` kernel and the given init. Errors on a zero size or
    /// stride.
    pub fn with_init(
        in_channels: usize,
        out_channels: usize,
        kernel: (usize, usize),
        stride: usize,
        padding: usize,
        init: Init,
        seed: u64,
    ) -> Result<Self> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        Self::with_rng(
            in_channels,
            out_channels,
            kernel,
            stride,
            padding,
            init,
            &mut rng,
        )
    }

    pub(crate) fn with_rng(
        in_channels: usize,
        out_channels: usize,
        kernel: (usize, usize),
        stride: usize,
        padding: usize,
        init: Init,
        rng: &mut ChaCha8Rng,
    ) -> Result<Self> {
        if in_channels == 0 || out_channels == 0 || kernel.0 == 0 || kernel.1 == 0 || stride == 0 {
            return Err(NnError::InvalidArgument(format!(
                "Conv2d: channels {in_channels}->{out_channels}, kernel {kernel:?} and stride \
                 {stride} must all be positive"
            )));
        }
        let mut w = Tensor::zeros(&[out_channels, in_channels, kernel.0, kernel.1]);
        let mut b = Tensor::zeros(&[out_channels]);
        init_params(init, &mut w, &mut b, rng);
        Ok(Self {
            weight: Param::new(w),
            bias: Param::new(b),
            stride,
            padding,
            cols: Vec::new(),
            in_shape: Vec::new(),
            cached: false,
        })
    }

    /// Input channels.
    pub fn in_channels(&self) -> usize {
        self.weight.value.shape()[1]
    }

    /// Output channels.
    pub fn out_channels(&self) -> usize {
        self.weight.value.shape()[0]
    }

    /// `(kh, kw)`.
    pub fn kernel(&self) -> (usize, usize) {
        (self.weight.value.shape()[2], self.weight.value.shape()[3])
    }

    /// Stride (both axes).
    pub fn stride(&self) -> usize {
        self.stride
    }

    /// Zero padding (both axes).
    pub fn padding(&self) -> usize {
        self.padding
    }

    /// Output `(oh, ow)` for an input of `(h, w)`, or an error if the kernel does not fit.
    pub fn output_size(&self, h: usize, w: usize) -> Result<(usize, usize)> {
        let (kh, kw) = self.kernel();
        let (hp, wp) = (h + 2 * self.padding, w + 2 * self.padding);
        if hp < kh || wp < kw {
            return Err(NnError::InvalidArgument(format!(
                "Conv2d: input {h}x{w} with padding {} is smaller than the kernel {kh}x{kw}",
                self.padding
            )));
        }
        Ok(((hp - kh) / self.stride + 1, (wp - kw) / self.stride + 1))
    }

    fn geom(&self, shape: &[usize]) -> Result<ConvGeom> {
        if shape.len() != 4 || shape[1] != self.in_channels() {
            return Err(shape_err(
                format!("Conv2d({}->{})", self.in_channels(), self.out_channels()),
                &[
                    shape.first().copied().unwrap_or(1),
                    self.in_channels(),
                    shape.get(2).copied().unwrap_or(0),
                    shape.get(3).copied().unwrap_or(0),
                ],
                shape,
            ));
        }
        let (kh, kw) = self.kernel();
        let (oh, ow) = self.output_size(shape[2], shape[3])?;
        Ok(ConvGeom {
            c: shape[1],
            h: shape[2],
            w: shape[3],
            kh,
            kw,
            s: self.stride,
            p: self.padding,
            oh,
            ow,
        })
    }

    /// `out = conv(x, w) + bias`, one image at a time: unfold into a one-image scratch matrix
    /// `[c*kh*kw, oh*ow]` at the front of `cols` (it stays in L2 for the GEMM that reads it),
    /// then one GEMM into the output.
    ///
    /// If `keep`, the *source* of every image's unfolding is left after the scratch in `cols`
    /// (batch-major, [`Conv2d::src_len`] values each) for the backward pass, which unfolds again
    /// instead of keeping the unfolded matrices of the whole batch (`kh·kw / s²` times larger: 46
    /// MB for the 150×150 Nature CNN at batch 32, written to and read back from memory). The
    /// source is the phase split for strided unpadded convolutions (see [`Phases`]), a copy of
    /// the image otherwise.
    ///
    /// Per-image GEMMs were measured against one GEMM over the whole batch (`[c*kh*kw,
    /// batch*oh*ow]` columns): faer ran the per-image products of the 150×150 Nature CNN at
    /// ~100–125 GFLOP/s and the batched ones at ~65, so the batch is not folded in.
    fn apply(
        &self,
        x: &[f32],
        shape: &[usize],
        w: &[f32],
        bias: Option<&[f32]>,
        cols: &mut Vec<f32>,
        keep: bool,
        out: &mut [f32],
    ) -> Result<()> {
        let g = self.geom(shape)?;
        let (b, oc, ckk, ohw) = (shape[0], self.out_channels(), g.ckk(), g.ohw());
        let per = ckk * ohw;
        let ph = Phases::new(g);
        let src_per = Self::src_len(g);
        let src_len = match (keep, ph) {
            (true, _) => b * src_per,
            (false, Some(_)) => src_per,
            (false, None) => 0,
        };
        let need = per + src_len;
        if cols.len() < need {
            cols.resize(need, 0.0);
        }
        let (cm, sbuf) = cols.split_at_mut(per);
        let in_per = g.c * g.h * g.w;
        for n in 0..b {
            let xn = &x[n * in_per..(n + 1) * in_per];
            // Without a phase split, inference unfolds straight from the input.
            let src: &[f32] = if keep || ph.is_some() {
                let at = if keep { n * src_per } else { 0 };
                let sn = &mut sbuf[at..at + src_per];
                match ph {
                    Some(ph) => split_phases(xn, g, ph, sn),
                    None => sn.copy_from_slice(xn),
                }
                sn
            } else {
                xn
            };
            unfold(src, g, ph, cm);
            let o = &mut out[n * oc * ohw..(n + 1) * oc * ohw];
            match bias {
                Some(bias) => {
                    for (r, &bv) in o.chunks_exact_mut(ohw).zip(bias) {
                        r.fill(bv);
                    }
                }
                None => o.fill(0.0),
            }
            gemm(oc, ohw, ckk, w, false, cm, false, o, true, 1.0);
        }
        Ok(())
    }

    /// Values of the cached unfolding source of one image (see [`Conv2d::apply`]).
    fn src_len(g: ConvGeom) -> usize {
        Phases::new(g).map_or(g.c * g.h * g.w, |ph| ph.len(g))
    }

    fn out_shape(&self, shape: &[usize]) -> Result<Vec<usize>> {
        let g = self.geom(shape)?;
        Ok(vec![shape[0], self.out_channels(), g.oh, g.ow])
    }

    /// Forward pass; caches the unfolded input for [`Conv2d::backward`].
    pub fn forward(&mut self, x: &Tensor) -> Result<Tensor> {
        // Overwritten entirely by `apply`.
        let mut out = Tensor::dirty_pooled(&self.out_shape(x.shape())?);
        let mut cols = std::mem::take(&mut self.cols);
        let r = self.apply(
            x.data(),
            x.shape(),
            self.weight.value.data(),
            Some(self.bias.value.data()),
            &mut cols,
            true,
            out.data_mut(),
        );
        self.cols = cols;
        r?;
        self.in_shape.clear();
        self.in_shape.extend_from_slice(x.shape());
        self.cached = true;
        Ok(out)
    }

    /// Backward pass: accumulates weight and bias gradients and returns the input gradient.
    pub fn backward(&mut self, grad_out: &Tensor) -> Result<Tensor> {
        self.backward_opt(grad_out, true, true)
            .map(Option::unwrap_or_default)
    }

    pub(crate) fn backward_opt(
        &mut self,
        gout: &Tensor,
        need_input: bool,
        need_params: bool,
    ) -> Result<Option<Tensor>> {
        if !self.cached {
            return Err(NnError::NoForwardCache {
                layer: "Conv2d".into(),
            });
        }
        let g = self.geom(&self.in_shape)?;
        let b = self.in_shape[0];
        let (oc, ckk, ohw) = (self.out_channels(), g.ckk(), g.ohw());
        if gout.shape() != [b, oc, g.oh, g.ow] {
            return Err(shape_err(
                "Conv2d backward",
                &[b, oc, g.oh, g.ow],
                gout.shape(),
            ));
        }
        if !need_input && !need_params {
            return Ok(None);
        }
        let per = ckk * ohw;
        let ph = Phases::new(g);
        let src_per = Self::src_len(g);
        let in_per = g.c * g.h * g.w;
        // `cols` holds the forward pass's one-image scratch, then every image's source.
        let (cm, srcs) = self.cols.split_at_mut(per);
        // With phases every value of `dx` is written by `merge_phases`; otherwise `col2im` adds.
        let mut dx = need_input.then(|| {
            if ph.is_some() {
                Tensor::dirty_pooled(&self.in_shape)
            } else {
                Tensor::zeros_pooled(&self.in_shape)
            }
        });
        // Overwritten by each (non-accumulating) product.
        let mut dcols = crate::tensor::take_buf_dirty(if need_input { per } else { 0 });
        let mut pbuf = crate::tensor::take_buf_dirty(match (need_input, ph) {
            (true, Some(p)) => p.len(g),
            _ => 0,
        });
        for (n, gn) in gout.data().chunks_exact(oc * ohw).enumerate() {
            if need_params {
                // dW += dY · colsᵀ (the image unfolded again, into the L2-sized scratch).
                unfold(&srcs[n * src_per..(n + 1) * src_per], g, ph, cm);
                gemm(
                    oc,
                    ckk,
                    ohw,
                    gn,
                    false,
                    cm,
                    true,
                    self.weight.grad.data_mut(),
                    true,
                    1.0,
                );
                for (d, r) in self
                    .bias
                    .grad
                    .data_mut()
                    .iter_mut()
                    .zip(gn.chunks_exact(ohw))
                {
                    *d += sum_wide(r);
                }
            }
            let Some(dx) = dx.as_mut() else { continue };
            let dxn = &mut dx.data_mut()[n * in_per..(n + 1) * in_per];
            gemm(
                ckk,
                ohw,
                oc,
                self.weight.value.data(),
                true,
                gn,
                false,
                &mut dcols,
                false,
                1.0,
            );
            fold(&dcols, g, ph, &mut pbuf, dxn);
        }
        crate::tensor::give_buf(dcols);
        crate::tensor::give_buf(pbuf);
        Ok(dx)
    }

    /// Re-initializes weight and bias.
    pub fn reinit(&mut self, init: Init, seed: u64) {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        init_params(init, &mut self.weight.value, &mut self.bias.value, &mut rng);
    }

    fn jvp(
        &self,
        x: &Tensor,
        dx: &Tensor,
        dp: Option<(&[f32], &[f32])>,
    ) -> Result<(Tensor, Tensor)> {
        let shape = self.out_shape(x.shape())?;
        let mut cols = Vec::new();
        let mut y = Tensor::zeros(&shape);
        self.apply(
            x.data(),
            x.shape(),
            self.weight.value.data(),
            Some(self.bias.value.data()),
            &mut cols,
            false,
            y.data_mut(),
        )?;
        let mut dy = Tensor::zeros(&shape);
        self.apply(
            dx.data(),
            x.shape(),
            self.weight.value.data(),
            None,
            &mut cols,
            false,
            dy.data_mut(),
        )?;
        if let Some((dw, db)) = dp {
            let mut t = Tensor::zeros(&shape);
            self.apply(
                x.data(),
                x.shape(),
                dw,
                Some(db),
                &mut cols,
                false,
                t.data_mut(),
            )?;
            dy.add_assign(&t)?;
        }
        Ok((y, dy))
    }
}

/// Element-wise activation functions.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[non_exhaustive]
pub enum Activation {
    /// `max(x, 0)`; the gradient at 0 is 0, as in PyTorch.
    Relu,
    /// `x` if `x > 0`, else `slope * x` (PyTorch's default slope is 0.01).
    LeakyRelu(f32),
    /// `tanh(x)`.
    Tanh,
    /// `1 / (1 + exp(-x))`.
    Sigmoid,
}

impl Activation {
    /// `f(x)`.
    #[inline]
    pub fn apply(self, x: f32) -> f32 {
        match self {
            Activation::Relu => x.max(0.0),
            Activation::LeakyRelu(s) => {
                if x > 0.0 {
                    x
                } else {
                    s * x
                }
            }
            Activation::Tanh => x.tanh(),
            Activation::Sigmoid => 1.0 / (1.0 + (-x).exp()),
        }
    }

    /// `f'(x)` given the input `x` and the output `y = f(x)`.
    #[inline]
    pub fn derivative(self, x: f32, y: f32) -> f32 {
        match self {
            Activation::Relu => {
                if x > 0.0 {
                    1.0
                } else {
                    0.0
                }
            }
            Activation::LeakyRelu(s) => {
                if x > 0.0 {
                    1.0
                } else {
                    s
                }
            }
            Activation::Tanh => 1.0 - y * y,
            Activation::Sigmoid => y * (1.0 - y),
        }
    }

    /// `ys[i] = f(xs[i])` (one pass instead of a copy and an in-place pass).
    fn apply_into(self, xs: &[f32], ys: &mut [f32]) {
        match self {
            Activation::Relu => {
                for (y, &x) in ys.iter_mut().zip(xs) {
                    *y = x.max(0.0);
                }
            }
            _ => {
                for (y, &x) in ys.iter_mut().zip(xs) {
                    *y = self.apply(x);
                }
            }
        }
    }

    fn apply_slice(self, xs: &mut [f32]) {
        match self {
            Activation::Relu => {
                for x in xs {
                    *x = x.max(0.0);
                }
            }
            _ => {
                for x in xs {
                    *x = self.apply(*x);
                }
            }
        }
    }

    /// The PyTorch module name, e.g. `ReLU`.
    pub fn torch_name(self) -> &'static str {
        match self {
            Activation::Relu => "ReLU",
            Activation::LeakyRelu(_) => "LeakyReLU",
            Activation::Tanh => "Tanh",
            Activation::Sigmoid => "Sigmoid",
        }
    }
}

/// An activation layer. It caches its input and output for `backward`.
#[derive(Debug, Clone, PartialEq)]
pub struct ActivationLayer {
    kind: Activation,
    input: Tensor,
    output: Tensor,
    cached: bool,
}

impl ActivationLayer {
    /// A layer applying `kind` element-wise.
    pub fn new(kind: Activation) -> Self {
        Self {
            kind,
            input: Tensor::default(),
            output: Tensor::default(),
            cached: false,
        }
    }

    /// Which activation.
    pub fn kind(&self) -> Activation {
        self.kind
    }

    /// Forward pass (any shape).
    pub fn forward(&mut self, x: &Tensor) -> Tensor {
        // Overwritten entirely.
        let mut y = Tensor::dirty_pooled(x.shape());
        self.kind.apply_into(x.data(), y.data_mut());
        if matches!(self.kind, Activation::LeakyRelu(_)) {
            self.input.assign(x);
        }
        self.output.assign(&y);
        self.cached = true;
        y
    }

    /// Backward pass: `dx = f'(x) ⊙ g`.
    pub fn backward(&mut self, g: &Tensor) -> Result<Tensor> {
        if !self.cached {
            return Err(NnError::NoForwardCache {
                layer: self.kind.torch_name().into(),
            });
        }
        if g.shape() != self.output.shape() {
            return Err(shape_err(
                format!("{} backward", self.kind.torch_name()),
                self.output.shape(),
                g.shape(),
            ));
        }
        let y = self.output.data();
        if self.kind == Activation::Relu {
            // ReLU: x > 0 exactly when y > 0. Branch-free select in one pass over g and y into
            // a buffer it overwrites entirely (vectorizes; random signs would defeat a branch).
            let mut dx = Tensor::dirty_pooled(g.shape());
            for ((d, &gv), &yv) in dx.data_mut().iter_mut().zip(g.data()).zip(y) {
                *d = if yv > 0.0 { gv } else { 0.0 };
            }
            return Ok(dx);
        }
        let mut dx = Tensor::copy_pooled(g.shape(), g.data());
        match self.kind {
            Activation::Relu => unreachable!("handled above"),
            Activation::LeakyRelu(_) => {
                for ((d, &xv), &yv) in dx.data_mut().iter_mut().zip(self.input.data()).zip(y) {
                    *d *= self.kind.derivative(xv, yv);
                }
            }
            Activation::Tanh | Activation::Sigmoid => {
                for (d, &yv) in dx.data_mut().iter_mut().zip(y) {
                    *d *= self.kind.derivative(0.0, yv);
                }
            }
        }
        Ok(dx)
    }
}

/// Flattens `[batch, d1, d2, ...]` into `[batch, d1 * d2 * ...]` (as `torch.nn.Flatten()`).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Flatten {
    in_shape: Vec<usize>,
    cached: bool,
}

impl Flatten {
    /// A flatten layer.
    pub fn new() -> Self {
        Self::default()
    }

    /// Forward pass.
    pub fn forward(&mut self, x: &Tensor) -> Tensor {
        self.in_shape.clear();
        self.in_shape.extend_from_slice(x.shape());
        self.cached = true;
        Tensor::copy_pooled(&[x.rows(), x.cols()], x.data())
    }

    /// Backward pass: reshapes the gradient back.
    pub fn backward(&mut self, g: &Tensor) -> Result<Tensor> {
        if !self.cached {
            return Err(NnError::NoForwardCache {
                layer: "Flatten".into(),
            });
        }
        if g.len() != self.in_shape.iter().product::<usize>() {
            return Err(shape_err("Flatten backward", &self.in_shape, g.shape()));
        }
        Ok(Tensor::copy_pooled(&self.in_shape, g.data()))
    }
}

/// One layer of a [`crate::Sequential`].
#[derive(Debug, Clone, PartialEq)]
#[non_exhaustive]
pub enum Layer {
    /// Fully connected.
    Linear(Linear),
    /// 2-d convolution.
    Conv2d(Conv2d),
    /// Element-wise activation.
    Activation(ActivationLayer),
    /// Flatten all but the batch axis.
    Flatten(Flatten),
}

impl From<Linear> for Layer {
    fn from(l: Linear) -> Self {
        Layer::Linear(l)
    }
}
impl From<Conv2d> for Layer {
    fn from(l: Conv2d) -> Self {
        Layer::Conv2d(l)
    }
}
impl From<Activation> for Layer {
    fn from(a: Activation) -> Self {
        Layer::Activation(ActivationLayer::new(a))
    }
}
impl From<Flatten> for Layer {
    fn from(f: Flatten) -> Self {
        Layer::Flatten(f)
    }
}

impl Layer {
    /// A ReLU layer.
    pub fn relu() -> Self {
        Activation::Relu.into()
    }
    /// A LeakyReLU layer with the given negative slope.
    pub fn leaky_relu(slope: f32) -> Self {
        Activation::LeakyRelu(slope).into()
    }
    /// A Tanh layer.
    pub fn tanh() -> Self {
        Activation::Tanh.into()
    }
    /// A Sigmoid layer.
    pub fn sigmoid() -> Self {
        Activation::Sigmoid.into()
    }
    /// A Flatten layer.
    pub fn flatten() -> Self {
        Flatten::new().into()
    }

    /// Forward pass, caching what backward needs.
    pub fn forward(&mut self, x: &Tensor) -> Result<Tensor> {
        match self {
            Layer::Linear(l) => l.forward(x),
            Layer::Conv2d(l) => l.forward(x),
            Layer::Activation(l) => Ok(l.forward(x)),
            Layer::Flatten(l) => Ok(l.forward(x)),
        }
    }

    /// Backward pass: accumulates parameter gradients, returns the input gradient.
    pub fn backward(&mut self, g: &Tensor) -> Result<Tensor> {
        self.backward_opt(g, true, true)
            .map(Option::unwrap_or_default)
    }

    pub(crate) fn backward_opt(
        &mut self,
        g: &Tensor,
        need_input: bool,
        need_params: bool,
    ) -> Result<Option<Tensor>> {
        match self {
            Layer::Linear(l) => l.backward_opt(g, need_input, need_params),
            Layer::Conv2d(l) => l.backward_opt(g, need_input, need_params),
            Layer::Activation(l) => {
                if need_input {
                    l.backward(g).map(Some)
                } else {
                    Ok(None)
                }
            }
            Layer::Flatten(l) => {
                if need_input {
                    l.backward(g).map(Some)
                } else {
                    Ok(None)
                }
            }
        }
    }

    /// Re-initializes the parameters (no-op for parameter-free layers).
    pub fn reinit(&mut self, init: Init, seed: u64) {
        match self {
            Layer::Linear(l) => l.reinit(init, seed),
            Layer::Conv2d(l) => l.reinit(init, seed),
            Layer::Activation(_) | Layer::Flatten(_) => {}
        }
    }

    /// The PyTorch module this layer corresponds to, e.g. `Linear(36, 400)`.
    pub fn torch_repr(&self) -> String {
        match self {
            Layer::Linear(l) => format!("Linear({}, {})", l.in_features(), l.out_features()),
            Layer::Conv2d(c) => {
                let (kh, kw) = c.kernel();
                format!(
                    "Conv2d({}, {}, kernel_size=({kh}, {kw}), stride={}, padding={})",
                    c.in_channels(),
                    c.out_channels(),
                    c.stride,
                    c.padding
                )
            }
            Layer::Activation(a) => match a.kind {
                Activation::LeakyRelu(s) => format!("LeakyReLU({s})"),
                k => format!("{}()", k.torch_name()),
            },
            Layer::Flatten(_) => "Flatten()".into(),
        }
    }

    /// Output shape for an input shape (batch included), without computing anything.
    pub fn output_shape(&self, in_shape: &[usize]) -> Result<Vec<usize>> {
        let mut out = Vec::new();
        self.shape_into(in_shape, &mut out)?;
        Ok(out)
    }

    /// Like [`Layer::output_shape`], writing into a reused vector.
    pub(crate) fn shape_into(&self, in_shape: &[usize], out: &mut Vec<usize>) -> Result<()> {
        out.clear();
        match self {
            Layer::Linear(l) => {
                if in_shape.len() != 2 || in_shape[1] != l.in_features() {
                    return Err(shape_err(
                        format!("Linear({}->{})", l.in_features(), l.out_features()),
                        &[in_shape.first().copied().unwrap_or(1), l.in_features()],
                        in_shape,
                    ));
                }
                out.extend_from_slice(&[in_shape[0], l.out_features()]);
            }
            Layer::Conv2d(c) => {
                let g = c.geom(in_shape)?;
                out.extend_from_slice(&[in_shape[0], c.out_channels(), g.oh, g.ow]);
            }
            Layer::Activation(_) => out.extend_from_slice(in_shape),
            Layer::Flatten(_) => out.extend_from_slice(&[
                in_shape.first().copied().unwrap_or(1),
                in_shape.iter().skip(1).product(),
            ]),
        }
        Ok(())
    }

    /// Inference: `y = layer(x)` without caching, writing into reusable buffers. With
    /// `then_relu`, a Linear layer also applies the ReLU that follows it (in the same pass);
    /// other layers ignore the flag.
    pub(crate) fn infer(
        &self,
        x: &[f32],
        shape: &[usize],
        y: &mut Vec<f32>,
        y_shape: &mut Vec<usize>,
        cols: &mut Vec<f32>,
        then_relu: bool,
    ) -> Result<()> {
        self.shape_into(shape, y_shape)?;
        let n: usize = y_shape.iter().product();
        y.resize(n, 0.0);
        match self {
            Layer::Linear(l) => {
                linear_apply(
                    x,
                    shape[0],
                    l.weight.value.data(),
                    Some(l.bias.value.data()),
                    l.in_features(),
                    l.out_features(),
                    y,
                    then_relu,
                );
                Ok(())
            }
            Layer::Conv2d(c) => c.apply(
                x,
                shape,
                c.weight.value.data(),
                Some(c.bias.value.data()),
                cols,
                false,
                y,
            ),
            Layer::Activation(_) | Layer::Flatten(_) => {
                y.copy_from_slice(x);
                if let Layer::Activation(a) = self {
                    a.kind.apply_slice(y);
                }
                Ok(())
            }
        }
    }

    /// In-place inference for element-wise layers; returns false if the layer is not in-place.
    pub(crate) fn infer_inplace(&self, buf: &mut [f32]) -> bool {
        match self {
            Layer::Activation(a) => {
                a.kind.apply_slice(buf);
                true
            }
            Layer::Flatten(_) => true,
            _ => false,
        }
    }

    /// Forward-mode derivative: `(y, dy)` for input `x` with tangent `dx` and optional
    /// parameter tangents `(dW, db)`.
    pub(crate) fn jvp(
        &self,
        x: &Tensor,
        dx: &Tensor,
        dp: Option<(&[f32], &[f32])>,
    ) -> Result<(Tensor, Tensor)> {
        match self {
            Layer::Linear(l) => l.jvp(x, dx, dp),
            Layer::Conv2d(c) => c.jvp(x, dx, dp),
            Layer::Activation(a) => {
                let y = x.map(|v| a.kind.apply(v));
                let mut dy = dx.clone();
                for ((d, &xv), &yv) in dy.data_mut().iter_mut().zip(x.data()).zip(y.data()) {
                    *d *= a.kind.derivative(xv, yv);
                }
                Ok((y, dy))
            }
            Layer::Flatten(_) => {
                let s = [x.rows(), x.cols()];
                Ok((x.clone().reshape(&s)?, dx.clone().reshape(&s)?))
            }
        }
    }
}

impl Parameters for Layer {
    fn params(&self) -> Vec<&Param> {
        match self {
            Layer::Linear(l) => vec![&l.weight, &l.bias],
            Layer::Conv2d(c) => vec![&c.weight, &c.bias],
            Layer::Activation(_) | Layer::Flatten(_) => Vec::new(),
        }
    }

    fn params_mut(&mut self) -> Vec<&mut Param> {
        match self {
            Layer::Linear(l) => vec![&mut l.weight, &mut l.bias],
            Layer::Conv2d(c) => vec![&mut c.weight, &mut c.bias],
            Layer::Activation(_) | Layer::Flatten(_) => Vec::new(),
        }
    }

    fn param_names(&self) -> Vec<String> {
        match self {
            Layer::Linear(_) | Layer::Conv2d(_) => vec!["weight".into(), "bias".into()],
            Layer::Activation(_) | Layer::Flatten(_) => Vec::new(),
        }
    }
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

        /// Forward and backward of a whole batch (dx, dW, db; the unfolding re-done per image
        /// in backward, phase-split or direct) equal the direct convolution and its adjoints
        /// for random shapes, strides, paddings and batch sizes, and the batched result equals
        /// the image-by-image one. Also checks the inference and JVP paths' forward.
        #[test]
        fn conv_batch_forward_backward_match_direct(
            b in 1usize..5, c in 1usize..4, oc in 1usize..4, kh in 1usize..6, kw in 1usize..6,
            s in 1usize..6, p in 0usize..3, extra_h in 0usize..9, extra_w in 0usize..9,
            seed in 0u64..1000,
        ) {
            let (h, w) = (kh + extra_h, kw + extra_w);
            let mut conv = Conv2d::with_init(c, oc, (kh, kw), s, p, Init::UniformFanIn, seed).unwrap();
            let (oh, ow) = conv.output_size(h, w).unwrap();
            let x = Tensor::randn(&[b, c, h, w], seed + 1);
            let gy = Tensor::randn(&[b, oc, oh, ow], seed + 2);
            let y = conv.forward(&x).unwrap();
            conv.weight.grad.data_mut().fill(0.0);
            conv.bias.grad.data_mut().fill(0.0);
            let dx = conv.backward(&gy).unwrap();
            let (wt, bias) = (conv.weight.value.data(), conv.bias.value.data());
            let mut want_y = vec![0.0f64; y.len()];
            let mut want_dx = vec![0.0f64; x.len()];
            let mut want_dw = vec![0.0f64; wt.len()];
            let mut want_db = vec![0.0f64; oc];
            for n in 0..b { for o in 0..oc { for oy in 0..oh { for ox in 0..ow {
                let yi = ((n * oc + o) * oh + oy) * ow + ox;
                let gv = gy.data()[yi] as f64;
                want_y[yi] += bias[o] as f64;
                want_db[o] += gv;
                for ci in 0..c { for i in 0..kh { for j in 0..kw {
                    let iy = (oy * s + i) as isize - p as isize;
                    let ix = (ox * s + j) as isize - p as isize;
                    if iy >= 0 && ix >= 0 && (iy as usize) < h && (ix as usize) < w {
                        let xi = ((n * c + ci) * h + iy as usize) * w + ix as usize;
                        let wi = ((o * c + ci) * kh + i) * kw + j;
                        want_y[yi] += wt[wi] as f64 * x.data()[xi] as f64;
                        want_dx[xi] += wt[wi] as f64 * gv;
                        want_dw[wi] += x.data()[xi] as f64 * gv;
                    }
                }}}
            }}}}
            let close = |got: &[f32], want: &[f64], what: &str| -> std::result::Result<(), TestCaseError> {
                prop_assert_eq!(got.len(), want.len());
                for (k, (&g, &w)) in got.iter().zip(want).enumerate() {
                    prop_assert!((g as f64 - w).abs() < 1e-4 * (1.0 + w.abs()), "{} [{}]: {} vs {}", what, k, g, w);
                }
                Ok(())
            };
            close(y.data(), &want_y, "y")?;
            close(dx.data(), &want_dx, "dx")?;
            close(conv.weight.grad.data(), &want_dw, "dW")?;
            close(conv.bias.grad.data(), &want_db, "db")?;
            // Image by image: the same values (GEMM blocking does not depend on the batch).
            let in_per = c * h * w;
            let out_per = oc * oh * ow;
            for n in 0..b {
                let xn = Tensor::from_slice(&[1, c, h, w], &x.data()[n * in_per..(n + 1) * in_per]).unwrap();
                let gn = Tensor::from_slice(&[1, oc, oh, ow], &gy.data()[n * out_per..(n + 1) * out_per]).unwrap();
                let yn = conv.forward(&xn).unwrap();
                prop_assert_eq!(yn.data(), &y.data()[n * out_per..(n + 1) * out_per]);
                let dxn = conv.backward_opt(&gn, true, false).unwrap().unwrap();
                prop_assert_eq!(dxn.data(), &dx.data()[n * in_per..(n + 1) * in_per]);
            }
            // Inference and JVP forward.
            let (yj, _) = conv.jvp(&x, &Tensor::zeros(x.shape()), None).unwrap();
            prop_assert_eq!(yj.data(), y.data());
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
