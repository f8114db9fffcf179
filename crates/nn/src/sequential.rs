//! [`Sequential`]: a chain of layers, with the MLP and Nature-CNN builders and the JVP.

use std::fmt::Write as _;

use rand::{RngCore, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::error::{NnError, Result, shape_err};
use crate::init::Init;
use crate::layers::{Activation, Conv2d, Flatten, Layer, Linear};
use crate::params::{Param, Parameters};
use crate::tensor::Tensor;

/// Reusable inference buffers (not part of the model's state).
#[derive(Debug, Clone, Default)]
struct Scratch {
    a: Vec<f32>,
    b: Vec<f32>,
    cols: Vec<f32>,
    shape_a: Vec<usize>,
    shape_b: Vec<usize>,
}

/// Layers applied in order, as `torch.nn.Sequential`: the parameters of layer `i` are named
/// `"{i}.weight"` and `"{i}.bias"`.
///
/// Training: [`Sequential::forward`] caches what [`Sequential::backward`] needs. Acting and
/// target computation: [`Sequential::predict`] / [`Sequential::predict_into`] touch no cache.
#[derive(Debug, Clone, Default)]
pub struct Sequential {
    layers: Vec<Layer>,
    scratch: Scratch,
}

impl PartialEq for Sequential {
    fn eq(&self, other: &Self) -> bool {
        self.layers == other.layers
    }
}

impl Sequential {
    /// A network from its layers.
    pub fn new(layers: Vec<Layer>) -> Self {
        Self {
            layers,
            scratch: Scratch::default(),
        }
    }

    /// A multi-layer perceptron: `Linear(sizes[0], sizes[1])`, `hidden`, ..., `Linear(.., sizes[n])`,
    /// then `output` if given. Layers are initialized as PyTorch does by default, from one ChaCha8
    /// stream seeded by `seed`.
    ///
    /// `Sequential::mlp(&[36, 400, 300, 4], Activation::Relu, Some(Activation::Tanh), seed)` is the
    /// TD3 actor; `&[40, 400, 300, 1]` with `None` its critic.
    pub fn mlp(
        sizes: &[usize],
        hidden: Activation,
        output: Option<Activation>,
        seed: u64,
    ) -> Result<Self> {
        Self::mlp_with_init(sizes, hidden, output, Init::UniformFanIn, seed)
    }

    /// [`Sequential::mlp`] with a chosen [`Init`] for every linear layer.
    pub fn mlp_with_init(
        sizes: &[usize],
        hidden: Activation,
        output: Option<Activation>,
        init: Init,
        seed: u64,
    ) -> Result<Self> {
        if sizes.len() < 2 || sizes.contains(&0) {
            return Err(NnError::InvalidArgument(format!(
                "mlp sizes {sizes:?}: need at least input and output, all positive"
            )));
        }
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut layers = Vec::new();
        for (i, w) in sizes.windows(2).enumerate() {
            layers.push(Layer::Linear(Linear::with_rng(w[0], w[1], init, &mut rng)));
            if i + 2 < sizes.len() {
                layers.push(hidden.into());
            }
        }
        if let Some(a) = output {
            layers.push(a.into());
        }
        Ok(Self::new(layers))
    }

    /// The Nature-DQN CNN trunk (Mnih et al. 2015) for `[batch, channels, height, width]` input:
    /// `Conv2d(c, 32, 8, stride 4)`, ReLU, `Conv2d(32, 64, 4, stride 2)`, ReLU,
    /// `Conv2d(64, 64, 3, stride 1)`, ReLU, Flatten, `Linear(64 * h3 * w3, 256)`, ReLU.
    /// On 150×150 the flatten is 64·15·15 = 14400 (docs/papers.md §3). Push a head to get outputs.
    pub fn nature_cnn(channels: usize, height: usize, width: usize, seed: u64) -> Result<Self> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let c1 = Conv2d::with_rng(channels, 32, (8, 8), 4, 0, Init::UniformFanIn, &mut rng)?;
        let (h1, w1) = c1.output_size(height, width)?;
        let c2 = Conv2d::with_rng(32, 64, (4, 4), 2, 0, Init::UniformFanIn, &mut rng)?;
        let (h2, w2) = c2.output_size(h1, w1)?;
        let c3 = Conv2d::with_rng(64, 64, (3, 3), 1, 0, Init::UniformFanIn, &mut rng)?;
        let (h3, w3) = c3.output_size(h2, w2)?;
        let fc = Linear::with_rng(64 * h3 * w3, 256, Init::UniformFanIn, &mut rng);
        Ok(Self::new(vec![
            c1.into(),
            Layer::relu(),
            c2.into(),
            Layer::relu(),
            c3.into(),
            Layer::relu(),
            Flatten::new().into(),
            fc.into(),
            Layer::relu(),
        ]))
    }

    /// Appends a layer (builder style).
    pub fn with(mut self, layer: impl Into<Layer>) -> Self {
        self.layers.push(layer.into());
        self
    }

    /// Appends a layer.
    pub fn push(&mut self, layer: impl Into<Layer>) {
        self.layers.push(layer.into());
    }

    /// The layers.
    pub fn layers(&self) -> &[Layer] {
        &self.layers
    }

    /// The layers, mutable (e.g. to re-initialize one of them).
    pub fn layers_mut(&mut self) -> &mut [Layer] {
        &mut self.layers
    }

    /// Re-initializes every parametric layer with `init` (one seed per layer drawn from `seed`).
    pub fn reinit(&mut self, init: Init, seed: u64) {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        for l in &mut self.layers {
            l.reinit(init, rng.next_u64());
        }
    }

    /// Output shape for an input shape (batch included).
    pub fn output_shape(&self, in_shape: &[usize]) -> Result<Vec<usize>> {
        let mut s = in_shape.to_vec();
        for l in &self.layers {
            s = l.output_shape(&s)?;
        }
        Ok(s)
    }

    /// The PyTorch module this network corresponds to, as `print(model)` would show it.
    pub fn torch_repr(&self) -> String {
        let mut s = String::from("Sequential(\n");
        for (i, l) in self.layers.iter().enumerate() {
            let _ = writeln!(s, "  ({i}): {}", l.torch_repr());
        }
        s.push(')');
        s
    }

    /// Forward pass, caching every layer's input/output for [`Sequential::backward`].
    pub fn forward(&mut self, x: &Tensor) -> Result<Tensor> {
        let mut iter = self.layers.iter_mut();
        let Some(first) = iter.next() else {
            return Ok(x.clone());
        };
        let mut h = first.forward(x)?;
        for l in iter {
            let next = l.forward(&h)?;
            std::mem::replace(&mut h, next).recycle();
        }
        Ok(h)
    }

    fn backward_impl(
        &mut self,
        g: &Tensor,
        need_input: bool,
        need_params: bool,
    ) -> Result<Option<Tensor>> {
        let n = self.layers.len();
        if n == 0 {
            return Ok(need_input.then(|| g.clone()));
        }
        let mut cur: Option<Tensor> = None;
        for (i, l) in self.layers.iter_mut().enumerate().rev() {
            let gin = cur.as_ref().unwrap_or(g);
            let want_input = i > 0 || need_input;
            let next = l.backward_opt(gin, want_input, need_params)?;
            if !want_input {
                if let Some(c) = cur {
                    c.recycle();
                }
                return Ok(None);
            }
            if let Some(c) = std::mem::replace(&mut cur, next) {
                c.recycle();
            }
        }
        Ok(cur)
    }

    /// Backward pass from `dL/d(output)`: accumulates every parameter gradient and returns
    /// `dL/d(input)` (for a critic on `[state | action]`, split it with [`Tensor::split_cols`] to
    /// get dQ/da).
    pub fn backward(&mut self, grad_out: &Tensor) -> Result<Tensor> {
        self.backward_impl(grad_out, true, true)
            .map(Option::unwrap_or_default)
    }

    /// Backward pass that accumulates parameter gradients but skips the input gradient of the
    /// first layer (saves work when the input is data, as in a critic or a CNN update).
    pub fn backward_params(&mut self, grad_out: &Tensor) -> Result<()> {
        self.backward_impl(grad_out, false, true).map(|_| ())
    }

    /// Backward pass that returns the input gradient and leaves parameter gradients untouched
    /// (the actor update's dQ/da through a critic that is not being trained at that moment).
    pub fn backward_input(&mut self, grad_out: &Tensor) -> Result<Tensor> {
        self.backward_impl(grad_out, true, false)
            .map(Option::unwrap_or_default)
    }

    /// Inference: the output for `x` without touching the training caches.
    pub fn predict(&mut self, x: &Tensor) -> Result<Tensor> {
        let mut out = Tensor::default();
        self.predict_into(x, &mut out)?;
        Ok(out)
    }

    /// Inference into a caller-provided output tensor, caching nothing. After the first call for
    /// a given input shape, this allocates nothing (internal ping-pong buffers and `out` are
    /// reused), and batch sizes below 4 use a SIMD matrix-vector kernel instead of GEMM.
    pub fn predict_into(&mut self, x: &Tensor, out: &mut Tensor) -> Result<()> {
        let mut s = std::mem::take(&mut self.scratch);
        let r = self.predict_scratch(x, out, &mut s);
        self.scratch = s;
        r
    }

    fn predict_scratch(&self, x: &Tensor, out: &mut Tensor, s: &mut Scratch) -> Result<()> {
        // Shape pass: validates every layer and sizes both ping-pong buffers to the largest
        // activation, so that steady-state calls never reallocate whatever their parity.
        s.shape_a.clear();
        s.shape_a.extend_from_slice(x.shape());
        let mut largest = 0;
        for l in &self.layers {
            l.shape_into(&s.shape_a, &mut s.shape_b)?;
            largest = largest.max(s.shape_b.iter().product::<usize>());
            std::mem::swap(&mut s.shape_a, &mut s.shape_b);
        }
        s.a.reserve(largest.saturating_sub(s.a.len()));
        s.b.reserve(largest.saturating_sub(s.b.len()));
        // The current activation is `x` until the first non-in-place layer, then `s.a`.
        let mut in_x = true;
        s.shape_a.clear();
        s.shape_a.extend_from_slice(x.shape());
        let mut i = 0;
        while i < self.layers.len() {
            let l = &self.layers[i];
            i += 1;
            if !in_x && l.infer_inplace(&mut s.a) {
                l.shape_into(&s.shape_a, &mut s.shape_b)?;
                std::mem::swap(&mut s.shape_a, &mut s.shape_b);
                continue;
            }
            // A Linear layer followed by a ReLU applies it in its own output pass (the ReLU
            // keeps the shape, so it is simply skipped).
            let fuse = matches!(l, Layer::Linear(_))
                && matches!(self.layers.get(i), Some(Layer::Activation(a)) if a.kind() == Activation::Relu);
            let src: &[f32] = if in_x { x.data() } else { &s.a };
            l.infer(src, &s.shape_a, &mut s.b, &mut s.shape_b, &mut s.cols, fuse)?;
            std::mem::swap(&mut s.a, &mut s.b);
            std::mem::swap(&mut s.shape_a, &mut s.shape_b);
            in_x = false;
            if fuse {
                i += 1;
            }
        }
        out.resize_to(&s.shape_a);
        if in_x {
            out.data_mut().copy_from_slice(x.data());
        } else {
            out.data_mut().copy_from_slice(&s.a);
        }
        Ok(())
    }

    /// Jacobian-vector product (forward-mode): returns `(y, dy)` with `y = f(x; θ)` and
    /// `dy = ∂f/∂θ · dθ + ∂f/∂x · dx`.
    ///
    /// `param_tangent` is a flat vector in [`Parameters::flat_params`] order (None = zero);
    /// `input_tangent` has the shape of `x` (None = zero). With the VJP of
    /// [`Sequential::backward`] this gives TRPO's Fisher-vector product `Jᵀ M J v` without a
    /// general autodiff. Caches nothing.
    pub fn jvp(
        &self,
        x: &Tensor,
        param_tangent: Option<&[f32]>,
        input_tangent: Option<&Tensor>,
    ) -> Result<(Tensor, Tensor)> {
        if let Some(pt) = param_tangent
            && pt.len() != self.num_params()
        {
            return Err(shape_err(
                "jvp parameter tangent",
                &[self.num_params()],
                &[pt.len()],
            ));
        }
        let mut dx = match input_tangent {
            Some(t) => {
                if t.shape() != x.shape() {
                    return Err(shape_err("jvp input tangent", x.shape(), t.shape()));
                }
                t.clone()
            }
            None => Tensor::zeros(x.shape()),
        };
        let mut h = x.clone();
        let mut off = 0;
        for l in &self.layers {
            let ps = l.params();
            let dp = match (param_tangent, ps.len()) {
                (Some(pt), 2) => {
                    let (nw, nb) = (ps[0].value.len(), ps[1].value.len());
                    let r = Some((&pt[off..off + nw], &pt[off + nw..off + nw + nb]));
                    off += nw + nb;
                    r
                }
                _ => None,
            };
            let (y, dy) = l.jvp(&h, &dx, dp)?;
            h = y;
            dx = dy;
        }
        Ok((h, dx))
    }
}

impl Parameters for Sequential {
    fn params(&self) -> Vec<&Param> {
        self.layers.iter().flat_map(Parameters::params).collect()
    }

    fn params_mut(&mut self) -> Vec<&mut Param> {
        self.layers
            .iter_mut()
            .flat_map(Parameters::params_mut)
            .collect()
    }

    fn param_names(&self) -> Vec<String> {
        self.layers
            .iter()
            .enumerate()
            .flat_map(|(i, l)| l.param_names().into_iter().map(move |n| format!("{i}.{n}")))
            .collect()
    }
}
