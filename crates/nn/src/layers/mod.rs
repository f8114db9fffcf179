//! Layers with explicit `forward` (caching what `backward` needs) and `backward` (accumulating
//! parameter gradients, returning the input gradient): the [`Layer`] enum that a
//! [`crate::Sequential`] holds, dispatching to one module per kind.

mod activation;
mod conv2d;
mod flatten;
mod im2col;
mod linear;

pub use activation::{Activation, ActivationLayer};
pub use conv2d::Conv2d;
pub use flatten::Flatten;
pub use linear::Linear;
pub(crate) use linear::linear_apply;

use crate::error::{Result, shape_err};
use crate::init::Init;
use crate::params::{Param, Parameters};
use crate::tensor::Tensor;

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
                    c.stride(),
                    c.padding()
                )
            }
            Layer::Activation(a) => match a.kind() {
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
                    a.kind().apply_slice(y);
                }
                Ok(())
            }
        }
    }

    /// In-place inference for element-wise layers; returns false if the layer is not in-place.
    pub(crate) fn infer_inplace(&self, buf: &mut [f32]) -> bool {
        match self {
            Layer::Activation(a) => {
                a.kind().apply_slice(buf);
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
                let y = x.map(|v| a.kind().apply(v));
                let mut dy = dx.clone();
                for ((d, &xv), &yv) in dy.data_mut().iter_mut().zip(x.data()).zip(y.data()) {
                    *d *= a.kind().derivative(xv, yv);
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
