//! DQN (Mnih et al. 2015, "Human-level control through deep reinforcement learning"), with
//! the options shared by Double DQN ([`crate::ddqn`]): dueling head, prioritized replay,
//! n-step targets, Huber or MSE loss, hard or Polyak target updates, gradient-norm
//! clipping, train frequency, learning starts and gradient steps per update.
//!
//! Read top to bottom: the config ([`DqnConfig`], defaults = the paper, presets for
//! docs/papers.md §3–§5), the networks ([`DqnAgent`]), the update step ("ALGO LOGIC"), acting,
//! and DQN in kestrel-core's shared off-policy loop ([`Dqn`], [`DqnTrainer`];
//! [`crate::train`], [`crate::resume`]).
//!
//! The TD target of DQN (Mnih et al. 2015, Algorithm 1 and the loss of eq. 2; written as
//! eq. 3 of van Hasselt et al. 2016), with the n-step return of the replay buffer:
//!
//! ```text
//! y = Σ_{k<n} γ^k r_{t+k} + γ^n (1 − d) max_a' Q(s_{t+n}, a'; θ⁻)        (DQN)
//! L(θ) = (1/B) Σ_i w_i ℓ(Q(s_i, a_i; θ) − y_i)                           (ℓ: Huber or ½·MSE·2)
//! ```
//!
//! `w_i` are PER importance weights (Schaul et al. 2016, eq. 2; all ones without PER),
//! and after each step the sampled priorities are set from |δ_i| = |Q(s_i, a_i) − y_i|.
//! Bootstrapping uses `terminated` only: on a time-limit truncation the target bootstraps
//! from the last observation (gymnasium semantics).

use std::path::Path;

use kestrel_core::checkpoint::{CheckpointError, RunCheckpoint};
use kestrel_core::harness::{EarlyStopping, atomic_write};
use kestrel_core::offpolicy::{
    BuildOffPolicy, Experience, OffPolicyAlgorithm, OffPolicyLoop, Schedule, Tick,
};
use kestrel_core::resume::RngState;
use kestrel_core::{Env, KRng, SeedStream, Space, config};
use kestrel_nn::{
    Adam, AdamConfig, Checkpoint, Parameters, Tensor, clip_grad_norm, hard_update, loss,
    polyak_update,
};
use kestrel_replay::{
    Batch, FrameLayout, FrameReplay, NStep, PerConfig, Prioritized, ReplayConfig, Transition,
    Uniform,
};
use rand::{Rng, SeedableRng};
use serde::{Deserialize, Serialize};

use crate::ddqn::double_dqn_target;
use crate::error::{ValueError, config_err};
use crate::qnet::{ObsLayout, QNetConfig, QNetwork};
use crate::schedule::EpsilonSchedule;

// ---------------------------------------------------------------------------------------
// Config
// ---------------------------------------------------------------------------------------

/// Which TD target the update uses: the only difference between DQN and Double DQN.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default, Serialize, Deserialize)]
#[non_exhaustive]
pub enum TargetRule {
    /// `y = r + γ max_a' Q(s', a'; θ⁻)` (Mnih et al. 2015): [`dqn_target`].
    #[default]
    Dqn,
    /// `y = r + γ Q(s', argmax_a' Q(s', a'; θ); θ⁻)` (van Hasselt et al. 2016, eq. 4): the
    /// online network selects, the target network evaluates: [`double_dqn_target`].
    Double,
}

/// How the target network θ⁻ follows the online network θ.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[non_exhaustive]
#[serde(deny_unknown_fields)]
pub enum TargetUpdate {
    /// θ⁻ ← θ every `every` env steps (Mnih et al. 2015; SB3's `target_update_interval`).
    Hard {
        /// Env steps between copies, at least 1.
        every: u64,
    },
    /// θ⁻ ← τ θ + (1 − τ) θ⁻ every `every` env steps.
    Polyak {
        /// τ in (0, 1].
        tau: f32,
        /// Env steps between updates, at least 1.
        every: u64,
    },
}

/// The loss ℓ applied to the TD error δ = Q(s, a) − y.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[non_exhaustive]
#[serde(deny_unknown_fields)]
pub enum TdLoss {
    /// Huber loss with threshold `delta` (Mnih et al. 2015 clip the error to [−1, 1], which is
    /// Huber with δ = 1; SB3's `smooth_l1_loss`).
    Huber {
        /// Threshold, > 0.
        delta: f32,
    },
    /// Mean squared error.
    Mse,
}

/// Early stopping on no improvement of the evaluation return (the thesis rule, docs/papers.md
/// §3: an evaluation every 500 steps, patience 10, not before 40 000 steps).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EarlyStop {
    /// Evaluations without improvement before stopping.
    pub patience: usize,
    /// No stop before this many env steps.
    pub min_steps: u64,
}

impl EarlyStop {
    /// The thesis rule: patience 10, minimum 40 000 steps (evaluate every 500 steps with
    /// `TrainOptions::eval_every`).
    pub const fn thesis() -> Self {
        Self {
            patience: 10,
            min_steps: 40_000,
        }
    }
}

/// The env-step budget [`DqnConfig::kinodynamic_small`] is tuned for (its PER β reaches 1
/// at the end of such a run).
pub const KINODYNAMIC_SMALL_STEPS: u64 = 300_000;

/// DQN / Double DQN hyper-parameters. `Default` is Mnih et al. 2015 ("(paper)") where the
/// paper gives a value, with Adam instead of RMSProp ("(ours)"). Presets:
/// [`DqnConfig::corridor`] (§3), [`DqnConfig::kinodynamic`] (§4), [`DqnConfig::tracking`]
/// (§5) and [`DqnConfig::cartpole`] (rl-zoo's tuned CartPole-v1 values).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[non_exhaustive]
#[serde(deny_unknown_fields)]
pub struct DqnConfig {
    /// DQN or Double DQN target (paper: DQN).
    pub target: TargetRule,
    /// Discount γ (paper: 0.99).
    pub gamma: f32,
    /// Adam learning rate (paper: 2.5e-4 with RMSProp; ours: Adam).
    pub lr: f32,
    /// Minibatch size (paper: 32).
    pub batch_size: usize,
    /// Replay capacity in transitions (paper: 1 000 000).
    pub buffer_size: usize,
    /// Env steps of uniformly random actions before learning starts (paper: 50 000).
    pub learning_starts: u64,
    /// Train every this many env steps (paper: 4).
    pub train_freq: u64,
    /// Gradient steps per training round (paper: 1).
    pub gradient_steps: usize,
    /// Target-network update (paper: hard, every 10 000 steps).
    pub target_update: TargetUpdate,
    /// TD loss (paper: error clipped to [−1, 1], i.e. Huber δ = 1).
    pub loss: TdLoss,
    /// Global gradient-norm clip (ours: 10, as SB3; `None`: no clip).
    pub max_grad_norm: Option<f32>,
    /// Every env reward is multiplied by this before it is stored and learned from (ours: 1,
    /// no scaling). The Q-values are then in these units. An exact scale of every return
    /// would not change the greedy policy, but it changes learning: the Huber loss is
    /// quadratic only within δ of the target, and Adam moves each weight by about `lr` a
    /// step. On the corridor (returns of ±100, lr 1e-4) the preset's values stay near 0, and
    /// × 0.01 lets them grow into an overestimate that stalls more runs
    /// (docs/results/corridor.md §3.1d).
    #[serde(default = "one")]
    pub reward_scale: f32,
    /// ε-greedy schedule (paper: 1.0 → 0.1 over the first 1M frames; ours: over 10% of
    /// training).
    pub exploration: EpsilonSchedule,
    /// Prioritized replay (Schaul et al. 2016); `None` samples uniformly (paper: uniform).
    pub per: Option<PerConfig>,
    /// n of the n-step return, episode-aware (paper: 1).
    pub n_step: usize,
    /// Network sizes and the dueling head (ours: 4 × 512 MLP, as §4).
    pub net: QNetConfig,
    /// Early stopping on no improvement (ours: off).
    pub early_stop: Option<EarlyStop>,
    /// Store an image + vector observation whose image the space bounds to [0, 1] (depth
    /// frames) in a [`FrameReplay`]: each frame once, one byte per pixel, within
    /// [`kestrel_replay::QUANT_ERROR_BOUND`] of the pushed value (ours: true; docs/papers.md
    /// §3's 50k-transition buffers of 150 × 150 frames would need 9–27 GB as `f32`). It
    /// applies to uniform replay; with `per` the buffer stays `f32`. `false` keeps `f32`.
    #[serde(default = "yes")]
    pub frame_replay: bool,
}

fn yes() -> bool {
    true
}

fn one() -> f32 {
    1.0
}

impl Default for DqnConfig {
    fn default() -> Self {
        Self {
            target: TargetRule::Dqn,
            gamma: 0.99,
            lr: 2.5e-4,
            batch_size: 32,
            buffer_size: 1_000_000,
            learning_starts: 50_000,
            train_freq: 4,
            gradient_steps: 1,
            target_update: TargetUpdate::Hard { every: 10_000 },
            loss: TdLoss::Huber { delta: 1.0 },
            max_grad_norm: Some(10.0),
            reward_scale: 1.0,
            exploration: EpsilonSchedule::default(),
            per: None,
            n_step: 1,
            net: QNetConfig::default(),
            early_stop: None,
            frame_replay: true,
        }
    }
}

impl DqnConfig {
    /// Mnih et al. 2015 (the default).
    pub fn mnih2015() -> Self {
        Self::default()
    }

    /// The same config with the Double-DQN target.
    pub fn double(mut self) -> Self {
        self.target = TargetRule::Double;
        self
    }

    /// Checks every field (kestrel-core's rules, as every learner applies them); the error
    /// names the first one out of range.
    pub fn validate(&self) -> Result<(), ValueError> {
        config::unit("gamma", self.gamma)?;
        config::positive("lr", self.lr)?;
        config::at_least("batch_size", self.batch_size, 1)?;
        config::at_least("buffer_size", self.buffer_size, 1)?;
        config::at_least("train_freq", self.train_freq, 1)?;
        config::at_least("gradient_steps", self.gradient_steps, 1)?;
        config::at_least("n_step", self.n_step, 1)?;
        match self.target_update {
            TargetUpdate::Hard { every } | TargetUpdate::Polyak { every, .. } if every == 0 => {
                return Err(config_err(
                    "target_update.every",
                    &every,
                    "must be at least 1",
                ));
            }
            TargetUpdate::Polyak { tau, .. } => config::unit_open("target_update.tau", tau)?,
            _ => {}
        }
        if let TdLoss::Huber { delta } = self.loss {
            config::positive("loss.delta", delta)?;
        }
        if let Some(m) = self.max_grad_norm {
            config::positive("max_grad_norm", m)?;
        }
        config::positive("reward_scale", self.reward_scale)?;
        if let Some(p) = &self.per {
            p.validate()?;
        }
        config::layer_sizes("net.hidden", &self.net.hidden)?;
        config::layer_sizes("net.cnn_head_hidden", &self.net.cnn_head_hidden)?;
        config::at_least("net.vector_hidden", self.net.vector_hidden, 1)?;
        self.exploration.validate()
    }
}

// ---------------------------------------------------------------------------------------
// The TD targets (the DQN one; Double DQN's is in `ddqn.rs`)
// ---------------------------------------------------------------------------------------

/// The DQN target (Mnih et al. 2015; eq. 3 of van Hasselt et al. 2016), one per row:
/// `y_i = r_i + discount_i · max_a' Q(s'_i, a'; θ⁻)`, where `r_i` is the (n-step) reward sum
/// and `discount_i = γ^n (1 − terminated)` as the replay batch provides them.
/// `q_next_target` is `Q(s', ·; θ⁻)`, `[b, |A|]`.
pub fn dqn_target(
    rewards: &[f32],
    discounts: &[f32],
    q_next_target: &Tensor,
) -> Result<Vec<f32>, ValueError> {
    check_target_inputs(rewards, discounts, q_next_target, None)?;
    let max_next = q_next_target.max_rows();
    Ok(rewards
        .iter()
        .zip(discounts)
        .zip(max_next.data())
        .map(|((&r, &d), &m)| r + d * m)
        .collect())
}

pub(crate) fn check_target_inputs(
    rewards: &[f32],
    discounts: &[f32],
    a: &Tensor,
    b: Option<&Tensor>,
) -> Result<(), ValueError> {
    let n = rewards.len();
    let bad = |got: &[usize]| {
        ValueError::Nn(kestrel_nn::NnError::ShapeMismatch {
            op: "TD target".into(),
            expected: vec![n, a.cols()],
            got: got.to_vec(),
        })
    };
    if discounts.len() != n {
        return Err(bad(&[discounts.len()]));
    }
    if a.ndim() != 2 || a.rows() != n || a.cols() == 0 {
        return Err(bad(a.shape()));
    }
    if let Some(b) = b
        && b.shape() != a.shape()
    {
        return Err(bad(b.shape()));
    }
    Ok(())
}

// ---------------------------------------------------------------------------------------
// Networks: the agent
// ---------------------------------------------------------------------------------------

/// What one gradient step measured.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct UpdateStats {
    /// The (weighted) TD loss.
    pub loss: f32,
    /// Mean Q(s, a) over the batch.
    pub mean_q: f32,
    /// Global gradient norm before clipping.
    pub grad_norm: f32,
}

/// A DQN / Double-DQN agent: online network θ, target network θ⁻, Adam, and the
/// exploration RNG.
#[derive(Debug, Clone)]
pub struct DqnAgent {
    config: DqnConfig,
    q: QNetwork,
    target: QNetwork,
    adam: Adam,
    rng: KRng,
    obs_buf: Tensor,
}

impl DqnAgent {
    /// A fresh agent for an env with these spaces. The observation space declares the
    /// network ([`ObsLayout::from_space`]); the action space must be `Discrete(n)`, n ≥ 1.
    /// Network init and exploration are split from `seed` (streams `"q-init"`, `"explore"`).
    pub fn new(
        config: &DqnConfig,
        observation_space: &Space,
        action_space: &Space,
        seed: u64,
    ) -> Result<Self, ValueError> {
        config.validate()?;
        let layout = ObsLayout::from_space(observation_space)?;
        let n = match action_space.as_discrete() {
            Some(n) if n > 0 => n,
            _ => {
                return Err(ValueError::Space(format!(
                    "action space {action_space:?}: DQN needs Discrete(n) with n >= 1"
                )));
            }
        };
        let seeds = SeedStream::new(seed);
        let q = QNetwork::new(&layout, n, &config.net, seeds.seed("q-init"))?;
        Self::from_network(config, q, seeds.seed("explore"))
    }

    /// An agent around a given online network (the target starts as a copy), for tests and
    /// custom architectures.
    pub fn from_network(
        config: &DqnConfig,
        q: QNetwork,
        explore_seed: u64,
    ) -> Result<Self, ValueError> {
        config.validate()?;
        let target = q.clone();
        let adam = Adam::new(AdamConfig::with_lr(config.lr), &q)?;
        Ok(Self {
            config: config.clone(),
            q,
            target,
            adam,
            rng: KRng::seed_from_u64(explore_seed),
            obs_buf: Tensor::default(),
        })
    }

    /// The config.
    pub fn config(&self) -> &DqnConfig {
        &self.config
    }

    /// The online network θ.
    pub fn q_network(&self) -> &QNetwork {
        &self.q
    }

    /// The online network θ, mutable.
    pub fn q_network_mut(&mut self) -> &mut QNetwork {
        &mut self.q
    }

    /// The target network θ⁻.
    pub fn target_network(&self) -> &QNetwork {
        &self.target
    }

    /// The target network θ⁻, mutable.
    pub fn target_network_mut(&mut self) -> &mut QNetwork {
        &mut self.target
    }

    /// Number of actions.
    pub fn n_actions(&self) -> usize {
        self.q.n_actions()
    }

    /// Length of one flat observation.
    pub fn obs_dim(&self) -> usize {
        self.q.layout().flat_dim()
    }

    // -----------------------------------------------------------------------------------
    // ALGO LOGIC: one gradient step
    // -----------------------------------------------------------------------------------

    /// One gradient step on a sampled batch (its `weights` are the PER IS weights, all ones
    /// for uniform replay). Writes the TD errors δ_i = Q(s_i, a_i) − y_i into `td_errors`
    /// (for the priority update). `step` is the env step, for error reports.
    pub fn update(
        &mut self,
        batch: &Batch,
        td_errors: &mut Vec<f32>,
        step: u64,
    ) -> Result<UpdateStats, ValueError> {
        let (b, d, n) = (batch.len(), self.obs_dim(), self.n_actions());
        if batch.obs_dim() != d || batch.act_dim() != 1 {
            return Err(ValueError::ObsShape {
                expected: d,
                got: batch.obs_dim(),
            });
        }
        let obs = Tensor::from_slice(&[b, d], batch.obs())?;
        let next_obs = Tensor::from_slice(&[b, d], batch.next_obs())?;
        let actions: Vec<usize> = batch.actions().iter().map(|&a| a as usize).collect();

        // 1. The TD target y (no gradient flows through it).
        let q_next_target = self.target.predict(&next_obs)?;
        // (`max` would silently skip a NaN, so the Q-values are checked before the max.)
        check_finite(&q_next_target, "target-network Q-values", step)?;
        let y = match self.config.target {
            TargetRule::Dqn => dqn_target(batch.rewards(), batch.discounts(), &q_next_target)?,
            TargetRule::Double => {
                let q_next_online = self.q.predict(&next_obs)?;
                check_finite(&q_next_online, "online Q-values of s'", step)?;
                double_dqn_target(
                    batch.rewards(),
                    batch.discounts(),
                    &q_next_online,
                    &q_next_target,
                )?
            }
        };
        if let Some(&v) = y.iter().find(|v| !v.is_finite()) {
            return Err(ValueError::NonFinite {
                what: "TD target",
                step,
                value: v,
            });
        }
        let y = Tensor::from_vec(&[b, 1], y)?;

        // 2. Q(s, a; θ) and the IS-weighted loss L = (1/B) Σ w_i ℓ(Q(s_i, a_i) − y_i).
        let q = self.q.forward(&obs)?;
        let q_sa = q.gather_cols(&actions)?;
        let l = match self.config.loss {
            TdLoss::Huber { delta } => loss::weighted_huber(&q_sa, &y, delta, batch.weights())?,
            TdLoss::Mse => loss::weighted_mse(&q_sa, &y, batch.weights())?,
        };
        if !l.value.is_finite() {
            return Err(ValueError::NonFinite {
                what: "loss",
                step,
                value: l.value,
            });
        }
        td_errors.clear();
        td_errors.extend(q_sa.data().iter().zip(y.data()).map(|(q, y)| q - y));

        // 3. dL/dQ is dL/dQ(s, a) in the taken action's column, zero elsewhere.
        let mut grad_q = Tensor::zeros(&[b, n]);
        for (i, (&a, &g)) in actions.iter().zip(l.grad.data()).enumerate() {
            grad_q.row_mut(i)[a] = g;
        }
        self.q.zero_grad();
        self.q.backward(&grad_q)?;

        // 4. Clip the global gradient norm, then Adam.
        let grad_norm = match self.config.max_grad_norm {
            Some(m) => clip_grad_norm(&mut self.q, m)?,
            None => self.q.grad_norm(),
        };
        if !grad_norm.is_finite() {
            return Err(ValueError::NonFinite {
                what: "gradient norm",
                step,
                value: grad_norm,
            });
        }
        self.adam.step(&mut self.q)?;
        Ok(UpdateStats {
            loss: l.value,
            mean_q: q_sa.mean(),
            grad_norm,
        })
    }

    /// Updates θ⁻ from θ as the config says (hard copy or Polyak average).
    pub fn update_target(&mut self) -> Result<(), ValueError> {
        match self.config.target_update {
            TargetUpdate::Hard { .. } => hard_update(&mut self.target, &self.q)?,
            TargetUpdate::Polyak { tau, .. } => polyak_update(&mut self.target, &self.q, tau)?,
        }
        Ok(())
    }

    // -----------------------------------------------------------------------------------
    // Acting
    // -----------------------------------------------------------------------------------

    /// `Q(s, ·; θ)` for one observation.
    pub fn q_values(&mut self, obs: &[f32]) -> Result<Vec<f32>, ValueError> {
        let d = self.obs_dim();
        if obs.len() != d {
            return Err(ValueError::ObsShape {
                expected: d,
                got: obs.len(),
            });
        }
        if let Some(&v) = obs.iter().find(|v| !v.is_finite()) {
            return Err(ValueError::NonFinite {
                what: "observation",
                step: 0,
                value: v,
            });
        }
        let mut t = std::mem::take(&mut self.obs_buf);
        if t.shape() == [1, d] {
            t.data_mut().copy_from_slice(obs);
        } else {
            t = Tensor::from_slice(&[1, d], obs)?;
        }
        let q = self.q.predict(&t);
        self.obs_buf = t;
        Ok(q?.into_vec())
    }

    /// The greedy action `argmax_a Q(s, a; θ)` (first on ties).
    pub fn predict(&mut self, obs: &[f32]) -> Result<usize, ValueError> {
        let q = self.q_values(obs)?;
        let mut best = 0;
        for (j, &v) in q.iter().enumerate() {
            if v > q[best] {
                best = j;
            }
        }
        Ok(best)
    }

    /// ε-greedy: a uniformly random action with probability `eps`, else the greedy one.
    pub fn act(&mut self, obs: &[f32], eps: f64) -> Result<usize, ValueError> {
        if self.rng.random::<f64>() < eps {
            Ok(self.random_action())
        } else {
            self.predict(obs)
        }
    }

    /// A uniformly random action (used before `learning_starts`).
    pub fn random_action(&mut self) -> usize {
        self.rng.random_range(0..self.n_actions())
    }

    // -----------------------------------------------------------------------------------
    // Save / load
    // -----------------------------------------------------------------------------------

    fn to_checkpoint(&self) -> Result<Checkpoint, ValueError> {
        let mut ck = Checkpoint::new();
        ck.add_params("q.", &self.q)?;
        ck.add_params("target.", &self.target)?;
        ck.add_adam("adam.", &self.adam)?;
        ck.set_metadata("format", "kestrel-value/dqn/1");
        ck.set_metadata("config", json(&self.config)?);
        ck.set_metadata("layout", json(self.q.layout())?);
        ck.set_metadata("n_actions", self.n_actions().to_string());
        ck.set_metadata("rng", json(&RngState::of(&self.rng))?);
        Ok(ck)
    }

    fn from_checkpoint(ck: &Checkpoint) -> Result<Self, ValueError> {
        if ck.metadata("format") != Some("kestrel-value/dqn/1") {
            return Err(CheckpointError::FormatChanged {
                found: format!(
                    "{:?} (expected \"kestrel-value/dqn/1\")",
                    ck.metadata("format")
                ),
            }
            .into());
        }
        let config: DqnConfig = parse_meta(ck, "config")?;
        let layout: ObsLayout = parse_meta(ck, "layout")?;
        let n: usize = parse_meta(ck, "n_actions")?;
        let rng: RngState = parse_meta(ck, "rng")?;
        let q = QNetwork::new(&layout, n, &config.net, 0)?;
        let mut agent = Self::from_network(&config, q, 0)?;
        ck.restore_params("q.", &mut agent.q)?;
        ck.restore_params("target.", &mut agent.target)?;
        ck.restore_adam("adam.", &mut agent.adam)?;
        agent.rng = rng.restore()?;
        Ok(agent)
    }

    /// Saves networks, optimizer, config and exploration RNG to one safetensors file
    /// (written atomically; the online net is `q.*`, the target `target.*`, PyTorch names).
    pub fn save(&self, path: impl AsRef<Path>) -> Result<(), ValueError> {
        let bytes = self.to_checkpoint()?.to_bytes()?;
        atomic_write(path.as_ref(), &bytes)?;
        Ok(())
    }

    /// Loads an agent written by [`DqnAgent::save`].
    pub fn load(path: impl AsRef<Path>) -> Result<Self, ValueError> {
        Self::from_checkpoint(&Checkpoint::load(path)?)
    }
}

fn check_finite(t: &Tensor, what: &'static str, step: u64) -> Result<(), ValueError> {
    match t.data().iter().find(|v| !v.is_finite()) {
        Some(&value) => Err(ValueError::NonFinite { what, step, value }),
        None => Ok(()),
    }
}

fn json(v: &impl Serialize) -> Result<String, ValueError> {
    serde_json::to_string(v).map_err(|e| CheckpointError::corrupt(AGENT_FILE, e).into())
}

fn parse_meta<T: serde::de::DeserializeOwned>(ck: &Checkpoint, key: &str) -> Result<T, ValueError> {
    Ok(kestrel_core::checkpoint::parse_json(
        AGENT_FILE,
        key,
        ck.metadata(key),
    )?)
}

// ---------------------------------------------------------------------------------------
// Replay: uniform or prioritized, behind one type
// ---------------------------------------------------------------------------------------

#[derive(Debug, Clone, PartialEq)]
#[allow(clippy::large_enum_variant)] // one per run, never moved in a hot loop
enum Replay {
    Uniform(Uniform),
    Per(Prioritized),
    /// Uniform, image frames stored once as 8-bit levels ([`DqnConfig::frame_replay`]).
    Frames(FrameReplay),
}

/// The frame layout of an observation space `Tuple([Box [c, h, w] within [0, 1], Box [d]])`.
pub(crate) fn depth_frames(space: &Space) -> Option<FrameLayout> {
    let Space::Tuple(parts) = space else {
        return None;
    };
    let [Space::Box(img), Space::Box(vec)] = parts.as_slice() else {
        return None;
    };
    let unit = img.low().iter().all(|&l| l >= 0.0) && img.high().iter().all(|&h| h <= 1.0);
    match img.shape() {
        &[c, h, w] if unit && vec.shape().len() == 1 => Some(FrameLayout::new(c, h, w, vec.len())),
        _ => None,
    }
}

impl Replay {
    fn new(
        config: &DqnConfig,
        observation_space: &Space,
        obs_dim: usize,
    ) -> Result<Self, ValueError> {
        let cfg = ReplayConfig::new(config.buffer_size, obs_dim, 1);
        let nstep = NStep::new(config.n_step, config.gamma)?;
        let frames = depth_frames(observation_space).filter(|_| config.frame_replay);
        Ok(match (config.per, frames) {
            (Some(per), _) => Self::Per(Prioritized::new(cfg, per)?.with_n_step(nstep)),
            (None, Some(layout)) if layout.obs_dim() == obs_dim => {
                Self::Frames(FrameReplay::new(config.buffer_size, layout, 1)?.with_n_step(nstep))
            }
            (None, _) => Self::Uniform(Uniform::new(cfg)?.with_n_step(nstep)),
        })
    }

    fn push(&mut self, t: &Transition<'_>) -> Result<(), ValueError> {
        match self {
            Self::Uniform(b) => b.push(t)?,
            Self::Per(b) => b.push(t)?,
            Self::Frames(b) => b.push(t)?,
        };
        Ok(())
    }

    fn len(&self) -> usize {
        match self {
            Self::Uniform(b) => b.len(),
            Self::Per(b) => b.len(),
            Self::Frames(b) => b.len(),
        }
    }

    fn sample_into(&mut self, batch: &mut Batch, rng: &mut KRng) -> Result<(), ValueError> {
        match self {
            Self::Uniform(b) => b.sample_into(batch, rng)?,
            Self::Per(b) => b.sample_into(batch, rng)?,
            Self::Frames(b) => b.sample_into(batch, rng)?,
        }
        Ok(())
    }

    /// PER: p_i ← (|δ_i| + ε)^α for the sampled rows (no-op for uniform replay).
    fn update_priorities(&mut self, batch: &Batch, td: &[f32]) -> Result<(), ValueError> {
        if let Self::Per(b) = self {
            b.update_priorities(batch, td)?;
        }
        Ok(())
    }

    fn to_bytes(&self) -> Vec<u8> {
        match self {
            Self::Uniform(b) => b.to_bytes(),
            Self::Per(b) => b.to_bytes(),
            Self::Frames(b) => b.to_bytes(),
        }
    }

    /// A buffer of the same kind as `self`, from [`Replay::to_bytes`].
    fn decode_like(&self, bytes: &[u8]) -> Result<Self, ValueError> {
        let bad = |e| ValueError::Checkpoint(CheckpointError::corrupt(REPLAY_FILE, e));
        Ok(match self {
            Self::Per(_) => Self::Per(Prioritized::from_bytes(bytes).map_err(bad)?),
            Self::Uniform(_) => Self::Uniform(Uniform::from_bytes(bytes).map_err(bad)?),
            Self::Frames(_) => Self::Frames(FrameReplay::from_bytes(bytes).map_err(bad)?),
        })
    }
}

// ---------------------------------------------------------------------------------------
// DQN in the shared off-policy loop
// ---------------------------------------------------------------------------------------

/// The parts of a DQN run checkpoint inside `checkpoint/`: the agent (networks, Adam,
/// config, exploration RNG; loadable by [`DqnAgent::load`]) ...
pub const AGENT_FILE: &str = "agent.safetensors";
/// ... and the replay buffer (kestrel-replay's checksummed dump).
pub const REPLAY_FILE: &str = "replay.bin";

/// DQN as the shared loop ([`OffPolicyLoop`]) runs it: the agent, its replay buffer, the
/// minibatch and the sampling stream (`"replay-sample"`).
#[derive(Debug, Clone)]
pub struct Dqn {
    agent: DqnAgent,
    replay: Replay,
    batch: Batch,
    td: Vec<f32>,
    sample_rng: KRng,
    last_loss: f32,
}

/// A DQN training run: the shared loop over [`Dqn`].
pub type DqnTrainer<E> = OffPolicyLoop<Dqn, E>;

impl Dqn {
    /// DQN for an env with these spaces, seeded from `seeds` (network init and exploration
    /// from `seeds.root()` as [`DqnAgent::new`] splits them; sampling from `"replay-sample"`).
    pub fn new(
        config: &DqnConfig,
        observation_space: &Space,
        action_space: &Space,
        seeds: SeedStream,
    ) -> Result<Self, ValueError> {
        let agent = DqnAgent::new(config, observation_space, action_space, seeds.root())?;
        let replay = Replay::new(config, observation_space, agent.obs_dim())?;
        Ok(Self {
            batch: Batch::new(config.batch_size, agent.obs_dim(), 1),
            td: Vec::with_capacity(config.batch_size),
            replay,
            agent,
            sample_rng: seeds.rng("replay-sample"),
            last_loss: f32::NAN,
        })
    }

    /// The agent.
    pub fn dqn_agent(&self) -> &DqnAgent {
        &self.agent
    }
}

impl<E: Env<Obs = Vec<f32>, Action = usize>> BuildOffPolicy<E> for DqnConfig {
    type Algorithm = Dqn;

    fn build(&self, env: &E, seeds: SeedStream) -> Result<Dqn, ValueError> {
        Dqn::new(self, env.observation_space(), env.action_space(), seeds)
    }
}

impl OffPolicyAlgorithm for Dqn {
    type Action = usize;
    type Agent = DqnAgent;
    type Config = DqnConfig;
    type Error = ValueError;

    fn name(&self) -> &'static str {
        match self.agent.config.target {
            TargetRule::Dqn => "dqn",
            TargetRule::Double => "ddqn",
        }
    }

    fn config(&self) -> &DqnConfig {
        &self.agent.config
    }

    fn schedule(&self) -> Schedule {
        let c = &self.agent.config;
        Schedule {
            learning_starts: c.learning_starts,
            train_freq: c.train_freq,
            gradient_steps: c.gradient_steps,
        }
    }

    /// Uniformly random before learning starts, then ε-greedy with ε at the step before.
    fn act(&mut self, obs: &[f32], tick: Tick) -> Result<usize, ValueError> {
        if tick.warmup {
            Ok(self.agent.random_action())
        } else {
            let eps = self
                .agent
                .config
                .exploration
                .value(tick.step - 1, tick.total_steps);
            self.agent.act(obs, eps)
        }
    }

    fn greedy(&mut self, obs: &[f32]) -> Result<usize, ValueError> {
        self.agent.predict(obs)
    }

    fn observe(&mut self, e: &Experience<'_, usize>) -> Result<(), ValueError> {
        self.replay.push(&Transition {
            obs: e.obs,
            action: &[*e.action as f32],
            reward: (e.reward * f64::from(self.agent.config.reward_scale)) as f32,
            next_obs: e.next_obs,
            terminated: e.terminated,
            truncated: e.truncated,
        })
    }

    fn end_episode(&mut self, _success: Option<bool>) {}

    fn ready(&self) -> bool {
        self.replay.len() > 0
    }

    /// One gradient step on a sampled minibatch, then PER's priority update.
    fn learn(&mut self, step: u64) -> Result<(), ValueError> {
        self.replay
            .sample_into(&mut self.batch, &mut self.sample_rng)?;
        let stats = self.agent.update(&self.batch, &mut self.td, step)?;
        self.replay.update_priorities(&self.batch, &self.td)?;
        self.last_loss = stats.loss;
        Ok(())
    }

    /// θ⁻ follows θ every `target_update.every` env steps.
    fn after_step(&mut self, step: u64) -> Result<(), ValueError> {
        let every = match self.agent.config.target_update {
            TargetUpdate::Hard { every } | TargetUpdate::Polyak { every, .. } => every,
        };
        if step.is_multiple_of(every) {
            self.agent.update_target()?;
        }
        Ok(())
    }

    fn early_stopping(&self) -> Option<EarlyStopping> {
        self.agent
            .config
            .early_stop
            .map(|e| EarlyStopping::new(e.patience, e.min_steps))
    }

    fn status(&self, step: u64, total_steps: u64) -> String {
        // No loss exists before the first update (learning_starts).
        let loss = if self.last_loss.is_nan() {
            "-".to_string()
        } else {
            format!("{:.4}", self.last_loss)
        };
        let eps = self.agent.config.exploration.value(step, total_steps);
        format!("  loss {loss}  eps {eps:.3}")
    }

    fn agent(&self) -> DqnAgent {
        self.agent.clone()
    }

    fn save_policy(&self, dir: &Path) -> Result<bool, ValueError> {
        self.agent.save(dir.join(AGENT_FILE))?;
        Ok(true)
    }

    fn snapshot(&mut self, ck: &mut RunCheckpoint) -> Result<(), ValueError> {
        let mut c = self.agent.to_checkpoint()?;
        c.set_metadata("train.sample_rng", json(&RngState::of(&self.sample_rng))?);
        c.set_metadata("train.last_loss_bits", self.last_loss.to_bits().to_string());
        ck.add_part(AGENT_FILE, c.to_bytes()?);
        ck.add_part(REPLAY_FILE, self.replay.to_bytes());
        Ok(())
    }

    fn restore(&mut self, ck: &RunCheckpoint) -> Result<(), ValueError> {
        let c = Checkpoint::from_bytes(ck.part(AGENT_FILE)?)
            .map_err(|e| CheckpointError::corrupt(AGENT_FILE, e))?;
        let agent = DqnAgent::from_checkpoint(&c)?;
        if agent.obs_dim() != self.agent.obs_dim() || agent.n_actions() != self.agent.n_actions() {
            return Err(CheckpointError::mismatch(
                "network (obs, actions)",
                format!("({}, {})", agent.obs_dim(), agent.n_actions()),
                format!("({}, {})", self.agent.obs_dim(), self.agent.n_actions()),
            )
            .into());
        }
        let replay = self.replay.decode_like(ck.part(REPLAY_FILE)?)?;
        let rng: RngState = parse_meta(&c, "train.sample_rng")?;
        let loss_bits: u32 = parse_meta(&c, "train.last_loss_bits")?;
        self.agent = agent;
        self.replay = replay;
        self.sample_rng = rng.restore()?;
        self.last_loss = f32::from_bits(loss_bits);
        Ok(())
    }
}

#[cfg(test)]
mod replay_choice {
    use super::*;
    use kestrel_core::BoxSpace;

    fn space(high: f64, frames: usize) -> Space {
        let n = frames * 36 * 36;
        let image = BoxSpace::new(vec![0.0; n], vec![high; n], vec![frames, 36, 36]).unwrap();
        let vector = BoxSpace::new(vec![-1.0; 3], vec![1.0; 3], vec![3]).unwrap();
        Space::Tuple(vec![Space::Box(image), Space::Box(vector)])
    }

    fn replay(config: &DqnConfig, space: &Space) -> Replay {
        Replay::new(config, space, space.flat_dim()).unwrap()
    }

    /// Depth frames within [0, 1] go to the frame buffer; anything else, PER, or the
    /// switch off keeps `f32`.
    #[test]
    fn depth_frames_are_stored_as_frames() {
        let c = DqnConfig::corridor();
        for frames in [1, 3] {
            match replay(&c, &space(1.0, frames)) {
                Replay::Frames(b) => assert_eq!(b.layout().frames, frames),
                other => panic!("{other:?}"),
            }
        }
        assert!(matches!(replay(&c, &space(20.0, 1)), Replay::Uniform(_)));
        let vector = Space::Box(BoxSpace::new(vec![0.0; 4], vec![1.0; 4], vec![4]).unwrap());
        assert!(matches!(replay(&c, &vector), Replay::Uniform(_)));
        let off = DqnConfig {
            frame_replay: false,
            ..c.clone()
        };
        assert!(matches!(replay(&off, &space(1.0, 1)), Replay::Uniform(_)));
        let per = DqnConfig {
            per: Some(PerConfig::default()),
            ..c
        };
        assert!(matches!(replay(&per, &space(1.0, 1)), Replay::Per(_)));
    }
}

#[cfg(test)]
mod reward_scale {
    use super::*;
    use kestrel_core::BoxSpace;

    fn dqn(scale: f32) -> Dqn {
        let config = DqnConfig {
            reward_scale: scale,
            batch_size: 4,
            buffer_size: 16,
            net: QNetConfig {
                hidden: vec![8],
                ..QNetConfig::default()
            },
            ..DqnConfig::default()
        };
        let obs = Space::Box(BoxSpace::new(vec![-1.0; 2], vec![1.0; 2], vec![2]).unwrap());
        Dqn::new(&config, &obs, &Space::Discrete(3), SeedStream::new(7)).unwrap()
    }

    /// The replay holds `reward_scale · r`: every sampled reward of a buffer filled with
    /// rewards of −100 is −100 · 0.01 = −1.
    #[test]
    fn stored_rewards_are_scaled() {
        for (scale, want) in [(1.0f32, -100.0f32), (0.01, -1.0)] {
            let mut d = dqn(scale);
            for i in 0..6 {
                let obs = [0.1 * i as f32, 0.0];
                d.observe(&Experience {
                    obs: &obs,
                    action: &1,
                    reward: -100.0,
                    next_obs: &obs,
                    terminated: true,
                    truncated: false,
                })
                .unwrap();
            }
            d.replay
                .sample_into(&mut d.batch, &mut d.sample_rng)
                .unwrap();
            for &r in d.batch.rewards() {
                assert!((r - want).abs() < 1e-6, "scale {scale}: {r} vs {want}");
            }
        }
    }

    #[test]
    fn a_scale_that_is_not_positive_is_rejected() {
        for bad in [0.0f32, -1.0, f32::NAN] {
            let c = DqnConfig {
                reward_scale: bad,
                ..DqnConfig::default()
            };
            let e = c.validate().unwrap_err().to_string();
            assert!(e.contains("reward_scale"), "{e}");
        }
    }
}
