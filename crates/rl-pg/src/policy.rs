//! The actor-critic networks shared by PPO and TRPO, the action-type glue, observation
//! normalization, and the trained agent (`act`, `predict`, `save`, `load`).

use std::marker::PhantomData;
use std::path::Path;

use kestrel_core::resume::ExactAction;
use kestrel_core::wrappers::RunningMeanStd;
use kestrel_core::{KRng, Space};
use kestrel_nn::{
    Activation, Checkpoint, Init, Layer, MultiInputConfig, MultiInputNet, Param, Parameters,
    Sequential, Tensor,
};
use serde::{Deserialize, Serialize};

use crate::dist::Head;
use crate::error::{PgError, Result};

/// An action type a policy-gradient learner can produce: `usize` (categorical policy over a
/// `Discrete` space) or `Vec<f32>` (Gaussian policy over a `Box` space).
///
/// Actions are stored exactly ([`ExactAction`]) in a checkpoint's episode cursors.
pub trait PgAction: ExactAction + Clone + Send + Sync + 'static {
    /// The policy head for `space`, or an error if this action type cannot live in it.
    fn head_for(space: &Space) -> Result<Head>;
    /// The env action for a flat sample of the head (an index as one `f32`, or the
    /// Gaussian sample). Gaussian samples are clipped to the space's bounds, as SB3 does;
    /// the unclipped sample is what the learner stores.
    fn from_flat(flat: &[f32], space: &Space) -> Self;
}

impl PgAction for usize {
    fn head_for(space: &Space) -> Result<Head> {
        match space.as_discrete() {
            Some(n) if n > 0 => Ok(Head::Categorical { n }),
            _ => Err(PgError::Space(format!(
                "a categorical policy needs a Discrete(n > 0) action space, got {space:?}"
            ))),
        }
    }

    fn from_flat(flat: &[f32], _space: &Space) -> Self {
        flat[0] as usize
    }
}

impl PgAction for Vec<f32> {
    fn head_for(space: &Space) -> Result<Head> {
        match space.as_box() {
            Some(b) if !b.is_empty() => Ok(Head::Gaussian { dim: b.len() }),
            _ => Err(PgError::Space(format!(
                "a Gaussian policy needs a non-empty Box action space, got {space:?}"
            ))),
        }
    }

    fn from_flat(flat: &[f32], space: &Space) -> Self {
        match space.as_box() {
            Some(b) => flat
                .iter()
                .zip(b.low().iter().zip(b.high()))
                .map(|(&v, (&lo, &hi))| v.clamp(lo as f32, hi as f32))
                .collect(),
            None => flat.to_vec(),
        }
    }
}

pub use kestrel_core::ObsLayout;

/// Sizes and init of the actor-critic networks.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct NetConfig {
    /// Hidden layer widths of both the policy and the value MLP (SB3: 64-64).
    pub hidden: Vec<usize>,
    /// Hidden activation of the MLPs (SB3: Tanh).
    pub activation: Activation,
    /// Orthogonal init: gain √2 for hidden layers, 0.01 for the policy head, 1 for the value
    /// head (SB3 / the PPO implementation details). Otherwise PyTorch's default init. For
    /// the multi-input net only the output layer is re-initialized (trunk: PyTorch init).
    pub ortho_init: bool,
    /// Initial `log σ` of the Gaussian head (SB3: 0).
    pub log_std_init: f32,
    /// Image + vector observations: width of the vector branch (docs/papers.md §3: 16).
    #[serde(default = "default_vector_hidden")]
    pub vector_hidden: usize,
    /// Image + vector observations: hidden widths of the ReLU head after the
    /// concatenation (docs/papers.md §3: none).
    #[serde(default)]
    pub cnn_head_hidden: Vec<usize>,
}

fn default_vector_hidden() -> usize {
    16
}

impl Default for NetConfig {
    fn default() -> Self {
        Self {
            hidden: vec![64, 64],
            activation: Activation::Tanh,
            ortho_init: true,
            log_std_init: 0.0,
            vector_hidden: 16,
            cnn_head_hidden: Vec::new(),
        }
    }
}

/// One network of the actor-critic, on flat observations `[b, layout.flat_dim()]`: an MLP
/// for vector observations, or kestrel-nn's [`MultiInputNet`] (image through the Nature
/// CNN, vector through linear 16 + ReLU, concatenated, then the head; docs/papers.md §3) for
/// image + vector observations, which it splits as [`ObsLayout`] says.
#[derive(Debug, Clone, PartialEq)]
#[allow(clippy::large_enum_variant)] // built once per run, never moved in a hot loop
pub enum PgNet {
    /// An MLP.
    Mlp(Sequential),
    /// The multi-input net, with the image and vector sizes of its layout.
    Multi(MultiInputNet),
}

fn mlp(sizes: &[usize], cfg: &NetConfig, head_gain: f32, seed: u64) -> Result<Sequential> {
    if !cfg.ortho_init {
        return Ok(Sequential::mlp(sizes, cfg.activation, None, seed)?);
    }
    let mut net = Sequential::mlp_with_init(
        sizes,
        cfg.activation,
        None,
        Init::Orthogonal {
            gain: std::f32::consts::SQRT_2,
        },
        seed,
    )?;
    reinit_last(&mut net, head_gain, seed);
    Ok(net)
}

fn reinit_last(net: &mut Sequential, gain: f32, seed: u64) {
    if let Some(last) = net
        .layers_mut()
        .iter_mut()
        .rev()
        .find(|l| matches!(l, Layer::Linear(_)))
    {
        last.reinit(Init::Orthogonal { gain }, seed ^ 0x5EED);
    }
}

impl PgNet {
    /// Builds a network from `layout` to `outputs`, seeded; `head_gain` is the orthogonal
    /// gain of the output layer (with `cfg.ortho_init`).
    pub fn new(
        layout: &ObsLayout,
        outputs: usize,
        cfg: &NetConfig,
        head_gain: f32,
        seed: u64,
    ) -> Result<Self> {
        match *layout {
            ObsLayout::Vector { dim } => {
                let mut sizes = vec![dim];
                sizes.extend_from_slice(&cfg.hidden);
                sizes.push(outputs);
                Ok(Self::Mlp(mlp(&sizes, cfg, head_gain, seed)?))
            }
            ObsLayout::ImageVector { image, vector_dim } => {
                let mc = MultiInputConfig {
                    image,
                    vector_dim,
                    vector_hidden: cfg.vector_hidden,
                    head_hidden: cfg.cnn_head_hidden.clone(),
                    outputs,
                };
                let mut net = MultiInputNet::new(&mc, seed)?;
                if cfg.ortho_init {
                    reinit_last(&mut net.head, head_gain, seed);
                }
                Ok(Self::Multi(net))
            }
            ref other => Err(PgError::Space(format!(
                "observation layout {other:?} has no policy network"
            ))),
        }
    }

    /// Splits flat `[b, c·h·w + d]` observations into the image `[b, c, h, w]` and the
    /// vector `[b, d]`.
    fn split(net: &MultiInputNet, obs: &Tensor) -> Result<(Tensor, Tensor)> {
        let cfg = net.config();
        let (c, h, w) = cfg.image;
        let d = c * h * w + cfg.vector_dim;
        if obs.ndim() != 2 || obs.cols() != d {
            return Err(PgError::Length {
                what: "observation",
                expected: d,
                got: if obs.ndim() == 2 {
                    obs.cols()
                } else {
                    obs.len()
                },
            });
        }
        let mut parts = obs.split_cols(&[c * h * w, cfg.vector_dim])?.into_iter();
        match (parts.next(), parts.next()) {
            (Some(img), Some(vec)) => Ok((img.reshape(&[obs.rows(), c, h, w])?, vec)),
            _ => Err(PgError::Length {
                what: "observation",
                expected: d,
                got: obs.cols(),
            }),
        }
    }

    /// Forward pass on flat observations, caching for [`PgNet::backward_params`].
    pub fn forward(&mut self, obs: &Tensor) -> Result<Tensor> {
        match self {
            Self::Mlp(s) => Ok(s.forward(obs)?),
            Self::Multi(m) => {
                let (i, v) = Self::split(m, obs)?;
                Ok(m.forward(&i, &v)?)
            }
        }
    }

    /// Inference without caching.
    pub fn predict(&mut self, obs: &Tensor) -> Result<Tensor> {
        match self {
            Self::Mlp(s) => Ok(s.predict(obs)?),
            Self::Multi(m) => {
                let (i, v) = Self::split(m, obs)?;
                Ok(m.predict(&i, &v)?)
            }
        }
    }

    /// Accumulates parameter gradients for `grad_out` after [`PgNet::forward`].
    pub fn backward_params(&mut self, grad_out: &Tensor) -> Result<()> {
        match self {
            Self::Mlp(s) => Ok(s.backward_params(grad_out)?),
            Self::Multi(m) => Ok(m.backward_params(grad_out)?),
        }
    }

    /// Jacobian-vector product with respect to the parameters: `(y, J v)` for a tangent
    /// `v` in [`Parameters::flat_params`] order. For the multi-input net the JVP runs
    /// through both branches (kestrel-nn's JVP covers Conv2d, Flatten, Linear and the
    /// activations), and their tangents are concatenated like the activations before the
    /// head's JVP; it is exact, no trunk is frozen.
    pub fn jvp(&self, obs: &Tensor, v: &[f32]) -> Result<(Tensor, Tensor)> {
        if v.len() != self.num_params() {
            return Err(PgError::Length {
                what: "JVP tangent",
                expected: self.num_params(),
                got: v.len(),
            });
        }
        match self {
            Self::Mlp(s) => Ok(s.jvp(obs, Some(v), None)?),
            Self::Multi(m) => {
                let (img, vec) = Self::split(m, obs)?;
                let (nc, nv) = (m.cnn.num_params(), m.vector.num_params());
                let (a, da) = m.cnn.jvp(&img, Some(&v[..nc]), None)?;
                let (b, db) = m.vector.jvp(&vec, Some(&v[nc..nc + nv]), None)?;
                let h = Tensor::concat_cols(&[&a, &b])?;
                let dh = Tensor::concat_cols(&[&da, &db])?;
                Ok(m.head.jvp(&h, Some(&v[nc + nv..]), Some(&dh))?)
            }
        }
    }
}

impl Parameters for PgNet {
    fn params(&self) -> Vec<&Param> {
        match self {
            Self::Mlp(s) => s.params(),
            Self::Multi(m) => m.params(),
        }
    }

    fn params_mut(&mut self) -> Vec<&mut Param> {
        match self {
            Self::Mlp(s) => s.params_mut(),
            Self::Multi(m) => m.params_mut(),
        }
    }

    fn param_names(&self) -> Vec<String> {
        match self {
            Self::Mlp(s) => s.param_names(),
            Self::Multi(m) => m.param_names(),
        }
    }
}

/// The policy `π(a|s)`: a network from observations to logits or means, and for the
/// Gaussian head a state-independent `log σ`. Parameter names: `net.{i}.weight`, ...,
/// `log_std` (multi-input: `net.cnn.0.weight`, `net.vector.0.weight`, `net.head.0.weight`).
#[derive(Debug, Clone, PartialEq)]
pub struct Policy {
    /// The distribution.
    pub head: Head,
    /// Observations to logits / means.
    pub net: PgNet,
    /// `log σ`, `[dim]` for the Gaussian head, empty for the categorical one.
    pub log_std: Param,
}

impl Parameters for Policy {
    fn params(&self) -> Vec<&Param> {
        let mut v = self.net.params();
        if self.head.is_gaussian() {
            v.push(&self.log_std);
        }
        v
    }

    fn params_mut(&mut self) -> Vec<&mut Param> {
        let gaussian = self.head.is_gaussian();
        let mut v = self.net.params_mut();
        if gaussian {
            v.push(&mut self.log_std);
        }
        v
    }

    fn param_names(&self) -> Vec<String> {
        let mut v: Vec<String> = self
            .net
            .param_names()
            .into_iter()
            .map(|n| format!("net.{n}"))
            .collect();
        if self.head.is_gaussian() {
            v.push("log_std".into());
        }
        v
    }
}

/// Policy and value function `V(s)`, each its own network on the same observation layout.
/// Parameter names: `pi.net.{i}.weight`, `pi.log_std`, `vf.{i}.weight`, ...
#[derive(Debug, Clone, PartialEq)]
pub struct ActorCritic {
    /// The policy.
    pub pi: Policy,
    /// The value network, observations to one output.
    pub vf: PgNet,
    /// The observation layout.
    pub layout: ObsLayout,
    /// Sizes and init.
    pub net: NetConfig,
}

impl ActorCritic {
    /// Builds the two MLPs (seeded independently) for `obs_dim`-element observations.
    pub fn new(
        obs_dim: usize,
        head: Head,
        net: &NetConfig,
        pi_seed: u64,
        vf_seed: u64,
    ) -> Result<Self> {
        Self::with_layout(
            &ObsLayout::Vector { dim: obs_dim },
            head,
            net,
            pi_seed,
            vf_seed,
        )
    }

    /// Builds the two networks (seeded independently) for observations laid out as
    /// `layout`: MLPs for vectors, two multi-input nets for image + vector.
    pub fn with_layout(
        layout: &ObsLayout,
        head: Head,
        net: &NetConfig,
        pi_seed: u64,
        vf_seed: u64,
    ) -> Result<Self> {
        let obs_dim = layout.flat_dim();
        crate::error::ensure(obs_dim > 0, "obs_dim", obs_dim, "positive")?;
        crate::error::ensure(
            net.log_std_init.is_finite(),
            "log_std_init",
            net.log_std_init,
            "finite",
        )?;
        let log_std = if head.is_gaussian() {
            Tensor::full(&[head.outputs()], net.log_std_init)
        } else {
            Tensor::zeros(&[0])
        };
        Ok(Self {
            pi: Policy {
                head,
                net: PgNet::new(layout, head.outputs(), net, 0.01, pi_seed)?,
                log_std: Param::new(log_std),
            },
            vf: PgNet::new(layout, 1, net, 1.0, vf_seed)?,
            layout: layout.clone(),
            net: net.clone(),
        })
    }

    /// Length of one flat observation.
    pub fn obs_dim(&self) -> usize {
        self.layout.flat_dim()
    }

    /// Policy outputs and values for a batch of observations `[b, obs_dim]`, without
    /// touching the training caches.
    pub fn predict(&mut self, obs: &Tensor) -> Result<(Tensor, Tensor)> {
        Ok((self.pi.net.predict(obs)?, self.vf.predict(obs)?))
    }

    /// Values `V(s)`, `[b, 1]`, without touching the training caches.
    pub fn values(&mut self, obs: &Tensor) -> Result<Tensor> {
        self.vf.predict(obs)
    }
}

impl Parameters for ActorCritic {
    fn params(&self) -> Vec<&Param> {
        let mut v = self.pi.params();
        v.extend(self.vf.params());
        v
    }

    fn params_mut(&mut self) -> Vec<&mut Param> {
        let mut v = self.pi.params_mut();
        v.extend(self.vf.params_mut());
        v
    }

    fn param_names(&self) -> Vec<String> {
        let mut v: Vec<String> = self
            .pi
            .param_names()
            .into_iter()
            .map(|n| format!("pi.{n}"))
            .collect();
        v.extend(self.vf.param_names().into_iter().map(|n| format!("vf.{n}")));
        v
    }
}

/// Observation normalization with running statistics (SB3's `VecNormalize(norm_reward=False)`):
/// `clip((x − μ) / sqrt(σ² + ε), ±clip)`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ObsNorm {
    /// The running statistics.
    pub stats: RunningMeanStd,
    /// Clip of the normalized value (SB3: 10).
    pub clip: f32,
    /// Added to the variance (SB3: 1e-8).
    pub epsilon: f64,
}

impl ObsNorm {
    /// Empty statistics for `dim`-element observations.
    pub fn new(dim: usize) -> Self {
        Self {
            stats: RunningMeanStd::new(dim),
            clip: 10.0,
            epsilon: 1e-8,
        }
    }

    /// Adds one observation to the statistics.
    pub fn update(&mut self, obs: &[f32]) -> Result<()> {
        Ok(self.stats.update(obs)?)
    }

    /// Normalizes `obs` into `out`.
    pub fn normalize_into(&self, obs: &[f32], out: &mut Vec<f32>) {
        out.clear();
        let mean = self.stats.mean();
        for (i, &x) in obs.iter().enumerate() {
            let s = (self.stats.var(i) + self.epsilon).sqrt();
            let v = ((f64::from(x) - mean[i]) / s) as f32;
            out.push(v.clamp(-self.clip, self.clip));
        }
    }
}

/// Metadata stored beside the weights in a checkpoint.
#[derive(Debug, Clone, Serialize, Deserialize)]
struct AgentMeta {
    algo: String,
    head: Head,
    obs_dim: usize,
    /// Absent in checkpoints written before image + vector observations: a vector.
    #[serde(default)]
    layout: Option<ObsLayout>,
    net: NetConfig,
    action_space: Space,
    obs_norm: Option<ObsNorm>,
}

/// A trained PPO or TRPO agent.
#[derive(Debug, Clone)]
pub struct PgAgent<A> {
    /// The networks.
    pub model: ActorCritic,
    /// Observation normalization, if it was trained with it (frozen statistics).
    pub obs_norm: Option<ObsNorm>,
    /// The env's action space (for clipping Gaussian actions).
    pub action_space: Space,
    /// Which learner produced it (`"ppo"` or `"trpo"`).
    pub algo: String,
    rng: KRng,
    buf: Vec<f32>,
    _action: PhantomData<fn() -> A>,
}

impl<A: PgAction> PgAgent<A> {
    /// Wraps trained networks. `seed` seeds the sampling of [`PgAgent::act`].
    pub fn new(
        model: ActorCritic,
        obs_norm: Option<ObsNorm>,
        action_space: Space,
        algo: &str,
        seed: u64,
    ) -> Result<Self> {
        let head = A::head_for(&action_space)?;
        if head != model.pi.head {
            return Err(PgError::Space(format!(
                "policy head {:?} does not fit action space {action_space:?}",
                model.pi.head
            )));
        }
        Ok(Self {
            model,
            obs_norm,
            action_space,
            algo: algo.into(),
            rng: kestrel_core::seed::rng_from_seed(seed),
            buf: Vec::new(),
            _action: PhantomData,
        })
    }

    fn outputs(&mut self, obs: &[f32]) -> Result<Tensor> {
        if obs.len() != self.model.obs_dim() {
            return Err(PgError::Length {
                what: "observation",
                expected: self.model.obs_dim(),
                got: obs.len(),
            });
        }
        let mut buf = std::mem::take(&mut self.buf);
        if let Some(n) = &self.obs_norm {
            n.normalize_into(obs, &mut buf);
        } else {
            buf.clear();
            buf.extend_from_slice(obs);
        }
        let x = Tensor::from_vec(&[1, obs.len()], buf)?;
        let out = self.model.pi.net.predict(&x)?;
        self.buf = x.into_vec();
        Ok(out)
    }

    /// A sampled (exploring) action.
    pub fn act(&mut self, obs: &[f32]) -> Result<A> {
        let out = self.outputs(obs)?;
        let s = self.model.pi.head.sample(
            out.row(0),
            self.model.pi.log_std.value.data(),
            &mut self.rng,
        );
        Ok(A::from_flat(&s, &self.action_space))
    }

    /// The deterministic action: the most likely index, or the Gaussian mean (clipped).
    pub fn predict(&mut self, obs: &[f32]) -> Result<A> {
        let out = self.outputs(obs)?;
        let m = self.model.pi.head.mode(out.row(0));
        Ok(A::from_flat(&m, &self.action_space))
    }

    /// `V(s)`.
    pub fn value(&mut self, obs: &[f32]) -> Result<f32> {
        let mut buf = Vec::new();
        let x = match &self.obs_norm {
            Some(n) => {
                n.normalize_into(obs, &mut buf);
                buf
            }
            None => obs.to_vec(),
        };
        let x = Tensor::from_vec(&[1, obs.len()], x)?;
        Ok(self.model.vf.predict(&x)?.data()[0])
    }

    /// The checkpoint: weights under PyTorch-style names plus JSON metadata.
    pub fn to_checkpoint(&self) -> Result<Checkpoint> {
        let mut ck = Checkpoint::new();
        ck.add_params("", &self.model)?;
        let meta = AgentMeta {
            algo: self.algo.clone(),
            head: self.model.pi.head,
            obs_dim: self.model.obs_dim(),
            layout: Some(self.model.layout.clone()),
            net: self.model.net.clone(),
            action_space: self.action_space.clone(),
            obs_norm: self.obs_norm.clone(),
        };
        let json = serde_json::to_string(&meta).map_err(|e| crate::error::ck_msg(e.to_string()))?;
        ck.set_metadata("kestrel_pg", json);
        Ok(ck)
    }

    /// Rebuilds an agent from [`PgAgent::to_checkpoint`]'s output.
    pub fn from_checkpoint(ck: &Checkpoint, seed: u64) -> Result<Self> {
        let json = ck
            .metadata("kestrel_pg")
            .ok_or_else(|| crate::error::ck_msg("no `kestrel_pg` metadata"))?;
        let meta: AgentMeta =
            serde_json::from_str(json).map_err(|e| crate::error::ck_msg(e.to_string()))?;
        let layout = meta
            .layout
            .unwrap_or(ObsLayout::Vector { dim: meta.obs_dim });
        if layout.flat_dim() != meta.obs_dim {
            return Err(crate::error::ck_msg(format!(
                "layout {layout:?} does not have obs_dim {}",
                meta.obs_dim
            )));
        }
        let mut model = ActorCritic::with_layout(&layout, meta.head, &meta.net, 0, 0)?;
        ck.restore_params("", &mut model)?;
        Self::new(model, meta.obs_norm, meta.action_space, &meta.algo, seed)
    }

    /// Writes weights (safetensors) and metadata to `path`, atomically.
    pub fn save(&self, path: impl AsRef<Path>) -> Result<()> {
        let bytes = self.to_checkpoint()?.to_bytes()?;
        kestrel_core::harness::atomic_write(path.as_ref(), &bytes)?;
        Ok(())
    }

    /// Loads an agent written by [`PgAgent::save`].
    pub fn load(path: impl AsRef<Path>) -> Result<Self> {
        let ck = Checkpoint::load(path)?;
        Self::from_checkpoint(&ck, 0)
    }
}
