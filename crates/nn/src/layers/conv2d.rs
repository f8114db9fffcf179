//! [`Conv2d`]: a 2-d convolution as im2col (see [`super::im2col`]) plus one GEMM per image, with
//! its backward pass and forward-mode derivative; batch-parallel over images when the calling
//! thread allows more than one thread.

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use super::im2col::{ConvGeom, Phases, fold, split_phases, unfold};
use crate::error::{NnError, Result, shape_err};
use crate::init::{Init, init_params};
use crate::linalg::{Parallelism, gemm, parallelism, sequentially};
use crate::params::Param;
use crate::tensor::Tensor;
use crate::tensor::{give_buf, take_buf_dirty};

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

/// How many chunks the convolutions of a batch of `b` images are split into: the calling
/// thread's [`crate::Parallelism`], at most one chunk per image.
fn batch_threads(b: usize) -> usize {
    match parallelism() {
        Parallelism::Sequential | Parallelism::Pair => 1,
        Parallelism::Rayon(0) => rayon::current_num_threads(),
        Parallelism::Rayon(n) => n,
    }
    .clamp(1, b.max(1))
}

/// The per-image loops of one convolution's geometry, shared by the one-thread path and each
/// chunk of the batch-parallel path.
#[derive(Clone, Copy)]
struct Images {
    g: ConvGeom,
    ph: Option<Phases>,
    oc: usize,
}

impl Images {
    /// `out = conv(x, w) + bias` for the images of `x`, unfolding each into the scratch `cm`.
    /// If `kept`, each image's unfolding source is stored there (for backward); otherwise
    /// `tmp` holds one image's phase split when there are phases.
    #[allow(clippy::too_many_arguments)]
    fn forward(
        self,
        x: &[f32],
        w: &[f32],
        bias: Option<&[f32]>,
        cm: &mut [f32],
        mut kept: Option<&mut [f32]>,
        tmp: &mut [f32],
        out: &mut [f32],
    ) {
        let Self { g, ph, oc } = self;
        let (ckk, ohw) = (g.ckk(), g.ohw());
        let (in_per, src_per) = (g.c * g.h * g.w, Conv2d::src_len(g));
        for (n, (xn, o)) in x
            .chunks_exact(in_per)
            .zip(out.chunks_exact_mut(oc * ohw))
            .enumerate()
        {
            let src: &[f32] = match (kept.as_deref_mut(), ph) {
                (Some(k), _) => {
                    let sn = &mut k[n * src_per..(n + 1) * src_per];
                    match ph {
                        Some(ph) => split_phases(xn, g, ph, sn),
                        None => sn.copy_from_slice(xn),
                    }
                    sn
                }
                // Without a phase split, inference unfolds straight from the input.
                (None, Some(ph)) => {
                    let sn = &mut tmp[..src_per];
                    split_phases(xn, g, ph, sn);
                    sn
                }
                (None, None) => xn,
            };
            unfold(src, g, ph, cm);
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
    }

    /// The backward pass of the images whose unfolding sources are `srcs` and output gradients
    /// `gout`: `params` (dW, db) accumulate, `dx` receives the input gradient (zeroed by the
    /// caller when there are no phases, see [`fold`]).
    #[allow(clippy::too_many_arguments)]
    fn backward(
        self,
        w: &[f32],
        srcs: &[f32],
        gout: &[f32],
        mut params: Option<(&mut [f32], &mut [f32])>,
        mut dx: Option<&mut [f32]>,
        cm: &mut [f32],
        dcols: &mut [f32],
        pbuf: &mut [f32],
    ) {
        let Self { g, ph, oc } = self;
        let (ckk, ohw) = (g.ckk(), g.ohw());
        let (in_per, src_per) = (g.c * g.h * g.w, Conv2d::src_len(g));
        for (n, gn) in gout.chunks_exact(oc * ohw).enumerate() {
            if let Some((dw, db)) = params.as_mut() {
                // dW += dY · colsᵀ (the image unfolded again, into the L2-sized scratch).
                unfold(&srcs[n * src_per..(n + 1) * src_per], g, ph, cm);
                gemm(oc, ckk, ohw, gn, false, cm, true, dw, true, 1.0);
                for (d, r) in db.iter_mut().zip(gn.chunks_exact(ohw)) {
                    *d += sum_wide(r);
                }
            }
            let Some(dx) = dx.as_deref_mut() else {
                continue;
            };
            let dxn = &mut dx[n * in_per..(n + 1) * in_per];
            gemm(ckk, ohw, oc, w, true, gn, false, dcols, false, 1.0);
            fold(dcols, g, ph, pbuf, dxn);
        }
    }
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

    pub(super) fn geom(&self, shape: &[usize]) -> Result<ConvGeom> {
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
    ///
    /// With more than one thread ([`crate::set_parallelism`]) the batch is split into one
    /// contiguous chunk of images per thread (see [`batch_threads`]), each running the same
    /// sequential per-image products with its own scratch: a per-image product is too small
    /// for faer to split well (two threads ran the 150×150 Nature CNN step at 0.96× the
    /// one-thread time). The output is bit-identical to the one-thread output.
    #[allow(clippy::too_many_arguments)]
    pub(super) fn apply(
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
        let threads = batch_threads(b);
        let src_len = match (keep, ph) {
            (true, _) => b * src_per,
            (false, Some(_)) if threads == 1 => src_per,
            (false, _) => 0,
        };
        let need = per + src_len;
        if cols.len() < need {
            cols.resize(need, 0.0);
        }
        let (cm, sbuf) = cols.split_at_mut(per);
        let in_per = g.c * g.h * g.w;
        let (x, out) = (&x[..b * in_per], &mut out[..b * oc * ohw]);
        let images = Images { g, ph, oc };
        if threads == 1 {
            let (kept, tmp) = if keep {
                (Some(&mut sbuf[..b * src_per]), &mut [][..])
            } else {
                (None, &mut sbuf[..src_len])
            };
            images.forward(x, w, bias, cm, kept, tmp, out);
            return Ok(());
        }
        let chunk = b.div_ceil(threads);
        let mut kept = if keep {
            sbuf[..b * src_per]
                .chunks_mut(chunk * src_per)
                .map(Some)
                .collect::<Vec<_>>()
        } else {
            (0..threads).map(|_| None).collect()
        };
        let tmp_len = if !keep && ph.is_some() { src_per } else { 0 };
        rayon::scope(|s| {
            for ((xc, oc_), kc) in x
                .chunks(chunk * in_per)
                .zip(out.chunks_mut(chunk * oc * ohw))
                .zip(kept.drain(..))
            {
                s.spawn(move |_| {
                    let mut cm = take_buf_dirty(per);
                    let mut tmp = take_buf_dirty(tmp_len);
                    sequentially(|| images.forward(xc, w, bias, &mut cm, kc, &mut tmp, oc_));
                    give_buf(cm);
                    give_buf(tmp);
                });
            }
        });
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
        let plen = match (need_input, ph) {
            (true, Some(p)) => p.len(g),
            _ => 0,
        };
        let dcols_len = if need_input { per } else { 0 };
        // `cols` holds the forward pass's one-image scratch, then every image's source.
        let (cm, srcs) = self.cols.split_at_mut(per);
        let srcs = &srcs[..b * src_per];
        // With phases every value of `dx` is written by `merge_phases`; otherwise `col2im` adds.
        let mut dx = need_input.then(|| {
            if ph.is_some() {
                Tensor::dirty_pooled(&self.in_shape)
            } else {
                Tensor::zeros_pooled(&self.in_shape)
            }
        });
        let images = Images { g, ph, oc };
        let w = self.weight.value.data();
        let threads = batch_threads(b);
        if threads == 1 {
            // Overwritten by each (non-accumulating) product.
            let mut dcols = take_buf_dirty(dcols_len);
            let mut pbuf = take_buf_dirty(plen);
            let params =
                need_params.then(|| (self.weight.grad.data_mut(), self.bias.grad.data_mut()));
            let dxs = dx.as_mut().map(Tensor::data_mut);
            images.backward(w, srcs, gout.data(), params, dxs, cm, &mut dcols, &mut pbuf);
            give_buf(dcols);
            give_buf(pbuf);
            return Ok(dx);
        }
        // One chunk of images per thread, each with its own partial dW and db (zeroed), added
        // into the gradients in chunk order afterwards: deterministic for a given thread count.
        let chunk = b.div_ceil(threads);
        let nchunks = b.div_ceil(chunk);
        let plen_w = if need_params { oc * ckk } else { 0 };
        let plen_b = if need_params { oc } else { 0 };
        let mut partials: Vec<(Vec<f32>, Vec<f32>)> = (0..nchunks)
            .map(|_| (vec![0.0; plen_w], vec![0.0; plen_b]))
            .collect();
        let mut dx_chunks: Vec<Option<&mut [f32]>> = match dx.as_mut() {
            Some(d) => d.data_mut().chunks_mut(chunk * in_per).map(Some).collect(),
            None => (0..nchunks).map(|_| None).collect(),
        };
        rayon::scope(|s| {
            for (((sc, gc), (pw, pb)), dc) in srcs
                .chunks(chunk * src_per)
                .zip(gout.data().chunks(chunk * oc * ohw))
                .zip(partials.iter_mut())
                .zip(dx_chunks.drain(..))
            {
                s.spawn(move |_| {
                    let mut cm = take_buf_dirty(per);
                    let mut dcols = take_buf_dirty(dcols_len);
                    let mut pbuf = take_buf_dirty(plen);
                    let params = need_params.then_some((&mut pw[..], &mut pb[..]));
                    sequentially(|| {
                        images.backward(w, sc, gc, params, dc, &mut cm, &mut dcols, &mut pbuf);
                    });
                    give_buf(cm);
                    give_buf(dcols);
                    give_buf(pbuf);
                });
            }
        });
        if need_params {
            for (pw, pb) in &partials {
                for (d, &v) in self.weight.grad.data_mut().iter_mut().zip(pw) {
                    *d += v;
                }
                for (d, &v) in self.bias.grad.data_mut().iter_mut().zip(pb) {
                    *d += v;
                }
            }
        }
        Ok(dx)
    }

    /// Re-initializes weight and bias.
    pub fn reinit(&mut self, init: Init, seed: u64) {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        init_params(init, &mut self.weight.value, &mut self.bias.value, &mut rng);
    }

    pub(super) fn jvp(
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

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(256))]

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

        /// The batch-parallel path (2 or 3 threads, batches that do and do not divide evenly):
        /// output and input gradient bit-identical to one thread, dW and db equal up to the
        /// summation order, and the same again on a second run (determinism per thread count).
        #[test]
        fn conv_batch_parallel_matches_sequential(
            b in 2usize..8, c in 1usize..3, oc in 1usize..4, k in 1usize..5, s in 1usize..4,
            p in 0usize..2, extra in 0usize..7, threads in 2usize..4, seed in 0u64..1000,
        ) {
            let h = k + extra;
            let x = Tensor::randn(&[b, c, h, h + 1], seed + 1);
            let run = |par: crate::Parallelism| {
                let mut conv = Conv2d::with_init(c, oc, (k, k), s, p, Init::UniformFanIn, seed).unwrap();
                let (oh, ow) = conv.output_size(h, h + 1).unwrap();
                let gy = Tensor::randn(&[b, oc, oh, ow], seed + 2);
                crate::set_parallelism(par);
                let y = conv.forward(&x).unwrap();
                let dx = conv.backward(&gy).unwrap();
                let dx_only = conv.backward_opt(&gy, true, false).unwrap().unwrap();
                let (yi, _) = conv.jvp(&x, &Tensor::zeros(x.shape()), None).unwrap();
                crate::set_parallelism(crate::Parallelism::Sequential);
                (y, dx, dx_only, yi, conv.weight.grad.clone(), conv.bias.grad.clone())
            };
            let one = run(crate::Parallelism::Sequential);
            let par = run(crate::Parallelism::Rayon(threads));
            prop_assert_eq!(one.0.data(), par.0.data());
            prop_assert_eq!(one.1.data(), par.1.data());
            prop_assert_eq!(one.2.data(), par.2.data());
            prop_assert_eq!(one.3.data(), par.3.data());
            for (a, b) in one.4.data().iter().zip(par.4.data()).chain(one.5.data().iter().zip(par.5.data())) {
                prop_assert!((a - b).abs() <= 1e-5 * (1.0 + a.abs()), "{} vs {}", a, b);
            }
            let again = run(crate::Parallelism::Rayon(threads));
            prop_assert_eq!(par.4.data(), again.4.data());
            prop_assert_eq!(par.5.data(), again.5.data());
        }
    }
}
