//! [`Param`] (a value and its gradient) and the [`Parameters`] trait every model implements.

use std::path::Path;

use crate::error::{NnError, Result};
use crate::tensor::Tensor;

/// A trainable tensor and its accumulated gradient (same shape).
#[derive(Debug, Clone, PartialEq)]
pub struct Param {
    /// The parameter.
    pub value: Tensor,
    /// The gradient accumulated by `backward` since the last `zero_grad`.
    pub grad: Tensor,
}

impl Param {
    /// A parameter with a zero gradient.
    pub fn new(value: Tensor) -> Self {
        let grad = Tensor::zeros(value.shape());
        Self { value, grad }
    }
}

/// Access to a model's parameters, in a fixed order with PyTorch `state_dict` names.
///
/// Optimizers, gradient clipping, target-network updates and checkpoints work on anything that
/// implements this trait. The three required methods must list the same parameters in the same
/// order.
pub trait Parameters {
    /// The parameters, in order.
    fn params(&self) -> Vec<&Param>;
    /// The parameters, in order, mutable.
    fn params_mut(&mut self) -> Vec<&mut Param>;
    /// The PyTorch `state_dict` key of each parameter, e.g. `0.weight`, `0.bias`, `2.weight`.
    fn param_names(&self) -> Vec<String>;

    /// Sets every gradient to zero.
    fn zero_grad(&mut self) {
        for p in self.params_mut() {
            p.grad.data_mut().fill(0.0);
        }
    }

    /// Total number of scalar parameters.
    fn num_params(&self) -> usize {
        self.params().iter().map(|p| p.value.len()).sum()
    }

    /// All parameters concatenated into one vector (in [`Parameters::params`] order).
    fn flat_params(&self) -> Vec<f32> {
        let mut v = Vec::with_capacity(self.num_params());
        for p in self.params() {
            v.extend_from_slice(p.value.data());
        }
        v
    }

    /// All gradients concatenated into one vector (in [`Parameters::params`] order).
    fn flat_grads(&self) -> Vec<f32> {
        let mut v = Vec::with_capacity(self.num_params());
        for p in self.params() {
            v.extend_from_slice(p.grad.data());
        }
        v
    }

    /// Overwrites all parameters from a flat vector of length [`Parameters::num_params`].
    fn set_flat_params(&mut self, flat: &[f32]) -> Result<()> {
        let n = self.num_params();
        if flat.len() != n {
            return Err(NnError::InvalidArgument(format!(
                "set_flat_params: got {} values for {n} parameters",
                flat.len()
            )));
        }
        let mut off = 0;
        for p in self.params_mut() {
            let l = p.value.len();
            p.value.data_mut().copy_from_slice(&flat[off..off + l]);
            off += l;
        }
        Ok(())
    }

    /// Global L2 norm of all gradients (accumulated in f64).
    fn grad_norm(&self) -> f32 {
        self.params()
            .iter()
            .flat_map(|p| p.grad.data())
            .map(|&g| g as f64 * g as f64)
            .sum::<f64>()
            .sqrt() as f32
    }

    /// Writes the parameters to a safetensors file (atomically), with PyTorch names.
    fn save(&self, path: impl AsRef<Path>) -> Result<()>
    where
        Self: Sized,
    {
        let mut ck = crate::checkpoint::Checkpoint::new();
        ck.add_params("", self)?;
        ck.save(path)
    }

    /// Loads parameters written by [`Parameters::save`] (or by PyTorch's `safetensors`
    /// `save_file(model.state_dict())`). Shapes must match; on error nothing is changed.
    fn load(&mut self, path: impl AsRef<Path>) -> Result<()>
    where
        Self: Sized,
    {
        let ck = crate::checkpoint::Checkpoint::load(path)?;
        ck.restore_params("", self)
    }
}

/// A group of models as one: parameters of element `i` are named `"{i}.{name}"`. Lets one
/// optimizer, one clip or one checkpoint cover several nets, e.g. TD3's twin critics.
impl<T: Parameters> Parameters for [T] {
    fn params(&self) -> Vec<&Param> {
        self.iter().flat_map(Parameters::params).collect()
    }

    fn params_mut(&mut self) -> Vec<&mut Param> {
        self.iter_mut().flat_map(Parameters::params_mut).collect()
    }

    fn param_names(&self) -> Vec<String> {
        self.iter()
            .enumerate()
            .flat_map(|(i, m)| m.param_names().into_iter().map(move |n| format!("{i}.{n}")))
            .collect()
    }
}

impl<T: Parameters> Parameters for Vec<T> {
    fn params(&self) -> Vec<&Param> {
        self.as_slice().params()
    }

    fn params_mut(&mut self) -> Vec<&mut Param> {
        self.as_mut_slice().params_mut()
    }

    fn param_names(&self) -> Vec<String> {
        self.as_slice().param_names()
    }
}

impl<T: Parameters, const N: usize> Parameters for [T; N] {
    fn params(&self) -> Vec<&Param> {
        self.as_slice().params()
    }

    fn params_mut(&mut self) -> Vec<&mut Param> {
        self.as_mut_slice().params_mut()
    }

    fn param_names(&self) -> Vec<String> {
        self.as_slice().param_names()
    }
}
