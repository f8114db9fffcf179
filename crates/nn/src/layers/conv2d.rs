//! [`Conv2d`]: a 2-d convolution as im2col (see [`super::im2col`]) plus one GEMM per image, with
//! its backward pass and forward-mode derivative.

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use super::im2col::{ConvGeom, Phases, fold, split_phases, unfold};
use crate::error::{NnError, Result, shape_err};
use crate::init::{Init, init_params};
use crate::linalg::gemm;
use crate::params::Param;
use crate::tensor::Tensor;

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
    }
}
