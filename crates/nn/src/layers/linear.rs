//! [`Linear`], the fully connected layer, and `linear_apply`, the product it shares with the
//! inference path (matrix-vector kernel for small batches, faer GEMM otherwise).

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use super::Activation;
use crate::error::{NnError, Result, shape_err};
use crate::init::{Init, init_params};
use crate::linalg::{gemm, matvec_act};
use crate::params::Param;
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

    pub(super) fn jvp(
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
