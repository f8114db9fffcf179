//! # kestrel-nn
//!
//! Small, fast neural networks for reinforcement learning, with explicit forward and backward
//! passes instead of a general autodiff. It depends on nothing else of Kestrel, so it is useful on
//! its own.
//!
//! - [`Tensor`]: a shape and contiguous row-major `f32` storage; matrix products through faer
//!   (single-threaded unless [`set_parallelism`] says otherwise), element-wise ops, row/column
//!   broadcasting, reductions, [`Tensor::concat_cols`] / [`Tensor::split_cols`] for a critic's
//!   `[state | action]` input.
//! - Layers ([`Layer`]): [`Linear`], [`Conv2d`] (stride, zero padding; im2col + GEMM),
//!   activations ([`Activation`]: ReLU, LeakyReLU, Tanh, Sigmoid), [`Flatten`], and the
//!   [`Sequential`] container. `forward` caches what `backward` needs; `backward` accumulates
//!   parameter gradients and returns the input gradient (dQ/da for actor-critic).
//!   [`Sequential::predict_into`] is the acting path: it caches nothing and, once warm, allocates
//!   nothing; at batch 1 it runs a SIMD matrix-vector kernel over contiguous `[out, in]` rows.
//! - Builders: [`Sequential::mlp`], [`Sequential::nature_cnn`] and [`MultiInputNet`].
//! - Losses with gradients ([`loss`]): MSE, Huber, smooth L1, softmax cross-entropy, and
//!   per-sample weighted variants (PER importance weights).
//! - Optimizers: [`Adam`] (bias correction exactly as `torch.optim.Adam`) and [`Sgd`];
//!   [`clip_grad_norm`]; [`polyak_update`] and [`hard_update`] for target networks.
//! - Seeded init ([`Init`]): PyTorch's default uniform fan-in, Kaiming, orthogonal (PPO).
//! - [`Sequential::jvp`]: forward-mode Jacobian-vector products w.r.t. parameters and/or input, so
//!   TRPO's Fisher-vector product `Jᵀ M J v` needs no general autodiff.
//! - [`Checkpoint`]: safetensors files with PyTorch `state_dict` names, plus optimizer state for
//!   exact resume; corrupt files give errors naming the tensor and shapes, never a panic.
//!
//! ## Example: a tiny regression
//!
//! ```
//! use kestrel_nn::{Activation, Adam, AdamConfig, Parameters, Sequential, Tensor, loss};
//!
//! # fn main() -> Result<(), kestrel_nn::NnError> {
//! // Learn y = sin(3x) on [-1, 1] with a 1-32-32-1 tanh MLP.
//! let mut net = Sequential::mlp(&[1, 32, 32, 1], Activation::Tanh, None, 0)?;
//! let mut adam = Adam::new(AdamConfig::with_lr(1e-2), &net)?;
//! let x = Tensor::from_fn(&[64, 1], |i| i as f32 / 31.5 - 1.0);
//! let y = x.map(|v| (3.0 * v).sin());
//! let mut last = f32::INFINITY;
//! for _ in 0..500 {
//!     let pred = net.forward(&x)?;
//!     let l = loss::mse(&pred, &y)?;
//!     net.zero_grad();
//!     net.backward_params(&l.grad)?;
//!     adam.step(&mut net)?;
//!     last = l.value;
//! }
//! assert!(last < 0.01, "final loss {last}");
//! // Acting: no cache, no allocation once warm.
//! let mut out = Tensor::default();
//! net.predict_into(&Tensor::from_vec(&[1, 1], vec![0.5])?, &mut out)?;
//! assert!((out.data()[0] - 1.5f32.sin()).abs() < 0.2);
//! # Ok(())
//! # }
//! ```
//!
//! ## A critic's dQ/da
//!
//! ```
//! use kestrel_nn::{Activation, Parameters, Sequential, Tensor};
//! # fn main() -> Result<(), kestrel_nn::NnError> {
//! let mut critic = Sequential::mlp(&[36 + 4, 400, 300, 1], Activation::Relu, None, 1)?;
//! let (s, a) = (Tensor::randn(&[64, 36], 2), Tensor::randn(&[64, 4], 3));
//! let q = critic.forward(&Tensor::concat_cols(&[&s, &a])?)?;
//! // d(-mean Q)/dQ, back to the input without touching the critic's gradients.
//! let g = Tensor::full(q.shape(), -1.0 / 64.0);
//! let d_input = critic.backward_input(&g)?;
//! let parts = d_input.split_cols(&[36, 4])?;
//! assert_eq!(parts[1].shape(), &[64, 4]); // dL/da, to backpropagate through the actor
//! assert_eq!(critic.grad_norm(), 0.0);
//! # Ok(())
//! # }
//! ```
//!
//! ## PyTorch compatibility
//!
//! Promised:
//! - The parameter names and layouts of a [`Sequential`] are those of the `torch.nn.Sequential`
//!   with the same layers ([`Sequential::torch_repr`] prints it): `"{i}.weight"` and
//!   `"{i}.bias"` for layer `i`, Linear weights `[out, in]`, Conv2d weights
//!   `[out, in, kh, kw]`, NCHW activations, Flatten in C order. A file from
//!   [`Parameters::save`] loads into that module with
//!   `model.load_state_dict(safetensors.torch.load_file(path))`, and back.
//! - The forward functions, losses (`reduction="mean"`), default init distributions and the
//!   Adam/SGD update rules are PyTorch's, so a model gives the same outputs up to float
//!   rounding, and training follows the same equations.
//!
//! Limits:
//! - Results are not bit-identical to PyTorch: summation order in GEMM differs (and the batch-1
//!   kernel sums in another order than the batched path). Random init draws come from ChaCha8,
//!   not torch's generator: same distribution, different numbers.
//! - Only f32; only the layers listed above; Conv2d has square stride and padding, no dilation or
//!   groups. Weighted losses weight rows (samples), unlike torch's per-class `weight=`.
//! - Optimizer state is saved under our own names (`exp_avg.{param}`, `exp_avg_sq.{param}`,
//!   step and hyper-parameters in the metadata), not torch's pickled `optimizer.state_dict()`.
//! - One forward cache per layer: `backward` uses the most recent `forward`.
//!
//! ## Parallelism and determinism
//!
//! Everything is single-threaded by default ([`Parallelism::Sequential`]); same seed, same inputs
//! and same machine give bit-identical results. [`Parallelism::Rayon`] splits large matrix
//! products and convolutions over rayon's pool (the rounding then depends on the thread
//! count). [`Parallelism::Pair`] is for small networks: it keeps every product on one thread
//! and lets [`join2`] run two independent passes (a learner's twin critics) on two cores
//! through a spinning helper thread, with the sequential results bit for bit.

#![warn(missing_docs)]

mod checkpoint;
mod error;
mod init;
mod layers;
mod linalg;
pub mod loss;
mod multi;
mod optim;
mod pair;
mod params;
mod sequential;
mod tensor;

pub use checkpoint::Checkpoint;
pub use error::{NnError, Result};
pub use init::Init;
pub use layers::{Activation, ActivationLayer, Conv2d, Flatten, Layer, Linear};
pub use linalg::{Parallelism, parallelism, sequentially, set_parallelism};
pub use multi::{MultiInputConfig, MultiInputNet};
pub use optim::{Adam, AdamConfig, Sgd, SgdConfig, clip_grad_norm, hard_update, polyak_update};
pub use pair::join2;
pub use params::{Param, Parameters};
pub use sequential::Sequential;
pub use tensor::Tensor;
