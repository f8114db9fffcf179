//! [`Flatten`]: folds every axis but the batch axis into one.

use crate::error::{NnError, Result, shape_err};
use crate::tensor::Tensor;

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
