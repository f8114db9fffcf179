//! [`MultiInputNet`]: image through the Nature CNN, a vector through linear 16 + ReLU,
//! concatenated, then a head (the thesis architecture, docs/papers.md §3).

use rand::{RngCore, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::error::{NnError, Result, shape_err};
use crate::layers::{Activation, Linear};
use crate::params::{Param, Parameters};
use crate::sequential::Sequential;
use crate::tensor::Tensor;

/// Sizes of a [`MultiInputNet`].
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct MultiInputConfig {
    /// Image `(channels, height, width)`; the paper uses `(1, 150, 150)` or `(3, 150, 150)`.
    pub image: (usize, usize, usize),
    /// Length of the vector input (velocity, goal distances, action history, ...).
    pub vector_dim: usize,
    /// Width of the vector branch (paper: 16).
    pub vector_hidden: usize,
    /// Hidden layer widths of the head after the concatenation (paper: none).
    pub head_hidden: Vec<usize>,
    /// Number of outputs (e.g. 6 Q-values, or 2 classes).
    pub outputs: usize,
}

impl Default for MultiInputConfig {
    fn default() -> Self {
        Self {
            image: (1, 150, 150),
            vector_dim: 9,
            vector_hidden: 16,
            head_hidden: Vec::new(),
            outputs: 6,
        }
    }
}

/// Two-input network: `head([cnn(image) | vector_branch(vector)])`.
///
/// Parameter names follow a PyTorch module with three `nn.Sequential` children `cnn`, `vector`
/// and `head`: `cnn.0.weight` (first conv), `cnn.7.weight` (the 256-unit linear),
/// `vector.0.weight`, `head.0.weight`, ...
#[derive(Debug, Clone, PartialEq)]
pub struct MultiInputNet {
    /// Nature CNN trunk, `[b, c, h, w] -> [b, 256]`.
    pub cnn: Sequential,
    /// Vector branch, `[b, vector_dim] -> [b, vector_hidden]` (Linear + ReLU).
    pub vector: Sequential,
    /// Head on the concatenation, `[b, 256 + vector_hidden] -> [b, outputs]`.
    pub head: Sequential,
    config: MultiInputConfig,
}

impl MultiInputNet {
    /// Builds the network with PyTorch default init, seeded.
    pub fn new(config: &MultiInputConfig, seed: u64) -> Result<Self> {
        if config.vector_dim == 0 || config.vector_hidden == 0 || config.outputs == 0 {
            return Err(NnError::InvalidArgument(format!(
                "MultiInputConfig sizes must be positive: {config:?}"
            )));
        }
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let (c, h, w) = config.image;
        let cnn = Sequential::nature_cnn(c, h, w, rng.next_u64())?;
        let vector = Sequential::new(vec![
            Linear::new(config.vector_dim, config.vector_hidden, rng.next_u64()).into(),
            Activation::Relu.into(),
        ]);
        let mut sizes = vec![256 + config.vector_hidden];
        sizes.extend_from_slice(&config.head_hidden);
        sizes.push(config.outputs);
        let head = Sequential::mlp(&sizes, Activation::Relu, None, rng.next_u64())?;
        Ok(Self {
            cnn,
            vector,
            head,
            config: config.clone(),
        })
    }

    /// The sizes.
    pub fn config(&self) -> &MultiInputConfig {
        &self.config
    }

    fn check(&self, image: &Tensor, vector: &Tensor) -> Result<()> {
        let (c, h, w) = self.config.image;
        let b = image.rows();
        if image.shape() != [b, c, h, w] {
            return Err(shape_err(
                "MultiInputNet image",
                &[b, c, h, w],
                image.shape(),
            ));
        }
        if vector.shape() != [b, self.config.vector_dim] {
            return Err(shape_err(
                "MultiInputNet vector",
                &[b, self.config.vector_dim],
                vector.shape(),
            ));
        }
        Ok(())
    }

    /// Forward pass (caching for backward). `image: [b, c, h, w]`, `vector: [b, vector_dim]`.
    pub fn forward(&mut self, image: &Tensor, vector: &Tensor) -> Result<Tensor> {
        self.check(image, vector)?;
        let a = self.cnn.forward(image)?;
        let v = self.vector.forward(vector)?;
        self.head.forward(&Tensor::concat_cols(&[&a, &v])?)
    }

    /// Backward pass: accumulates all parameter gradients; returns the gradients with respect to
    /// the image and the vector.
    pub fn backward(&mut self, grad_out: &Tensor) -> Result<(Tensor, Tensor)> {
        let g = self.head.backward(grad_out)?;
        let parts = g.split_cols(&[256, self.config.vector_hidden])?;
        let gi = self.cnn.backward(&parts[0])?;
        let gv = self.vector.backward(&parts[1])?;
        Ok((gi, gv))
    }

    /// Backward pass for training only: parameter gradients, no input gradients.
    pub fn backward_params(&mut self, grad_out: &Tensor) -> Result<()> {
        let g = self.head.backward(grad_out)?;
        let parts = g.split_cols(&[256, self.config.vector_hidden])?;
        self.cnn.backward_params(&parts[0])?;
        self.vector.backward_params(&parts[1])
    }

    /// Inference without caching.
    pub fn predict(&mut self, image: &Tensor, vector: &Tensor) -> Result<Tensor> {
        self.check(image, vector)?;
        let a = self.cnn.predict(image)?;
        let v = self.vector.predict(vector)?;
        self.head.predict(&Tensor::concat_cols(&[&a, &v])?)
    }
}

impl Parameters for MultiInputNet {
    fn params(&self) -> Vec<&Param> {
        let mut v = self.cnn.params();
        v.extend(self.vector.params());
        v.extend(self.head.params());
        v
    }

    fn params_mut(&mut self) -> Vec<&mut Param> {
        let mut v = self.cnn.params_mut();
        v.extend(self.vector.params_mut());
        v.extend(self.head.params_mut());
        v
    }

    fn param_names(&self) -> Vec<String> {
        let mut v: Vec<String> = self
            .cnn
            .param_names()
            .into_iter()
            .map(|n| format!("cnn.{n}"))
            .collect();
        v.extend(
            self.vector
                .param_names()
                .into_iter()
                .map(|n| format!("vector.{n}")),
        );
        v.extend(
            self.head
                .param_names()
                .into_iter()
                .map(|n| format!("head.{n}")),
        );
        v
    }
}
