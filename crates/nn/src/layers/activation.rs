//! Element-wise activation functions ([`Activation`]) and the layer that applies one
//! ([`ActivationLayer`]).

use crate::error::{NnError, Result, shape_err};
use crate::tensor::Tensor;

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

    pub(super) fn apply_slice(self, xs: &mut [f32]) {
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
