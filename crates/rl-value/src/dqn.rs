//! DQN (Mnih et al. 2015, "Human-level control through deep reinforcement learning"), with
//! the options shared by Double DQN ([`crate::ddqn`]): dueling head, prioritized replay,
//! n-step targets, Huber or MSE loss, hard or Polyak target updates, gradient-norm
//! clipping, train frequency, learning starts and gradient steps per update.
//!
//! Read top to bottom: the config ([`DqnConfig`], defaults = the paper, presets for
//! docs/papers.md §3–§5), the networks ([`DqnAgent`]), the update step ("ALGO LOGIC"), acting,
//! and the training loop ([`DqnTrainer`], [`train`], [`resume`]).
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
use std::time::Instant;

use kestrel_core::harness::{EarlyStopping, atomic_write};
use kestrel_core::resume::{EpisodeCursor, RngState, RunLog};
use kestrel_core::{
    Callback, Control, Env, EpisodeRecord, EvalRecord, KRng, RunDir, SeedStream, Space,
    TrainOptions, TrainReport, evaluate,
};
use kestrel_nn::{
    Adam, AdamConfig, Checkpoint, Parameters, Tensor, clip_grad_norm, hard_update, loss,
    polyak_update,
};
use kestrel_replay::{Batch, NStep, PerConfig, Prioritized, ReplayConfig, Transition, Uniform};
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
            exploration: EpsilonSchedule::default(),
            per: None,
            n_step: 1,
            net: QNetConfig::default(),
            early_stop: None,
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

    /// docs/papers.md §3 (corridor thesis): 50k steps, ε 0.9 → 0.01 over 60%, lr 1e-4, batch
    /// 64, buffer 50k (paper); multi-input Nature CNN + linear 16 when the env declares an
    /// image; early stopping (10 evaluations, minimum 40k; evaluate every 500 steps). The
    /// rest is ours: learning starts 1000, train every 4 steps, target copy every 1000.
    pub fn corridor() -> Self {
        Self {
            lr: 1e-4,
            batch_size: 64,
            buffer_size: 50_000,
            learning_starts: 1_000,
            target_update: TargetUpdate::Hard { every: 1_000 },
            exploration: EpsilonSchedule::linear(0.9, 0.01, 0.6),
            net: QNetConfig {
                hidden: vec![256, 256],
                ..QNetConfig::default()
            },
            early_stop: Some(EarlyStop::thesis()),
            ..Self::default()
        }
    }

    /// docs/papers.md §4 (kinodynamic planning): 4 × 512 ReLU MLP, Adam lr 5e-4, γ 0.9, ε 1.0 →
    /// 0.05 over 90%, PER α 0.6 β 0.4 with max-normalized IS weights, an update after every
    /// 1024 new experiences (paper). Ours: 64 gradient steps of batch 64 per update, buffer
    /// 100k, learning starts 1024, target copy every 2048 steps (the paper copies every
    /// 30 000 episodes of a 25M-episode run), β annealed to 1, and the Huber loss (δ = 1) of
    /// the default: the paper's eq. 9 is the MSE, but on eq. 3's ±1000 rewards the MSE learns
    /// a nearly constant Q and fails (see [`DqnConfig::kinodynamic_small`] for the numbers).
    /// For a run of a few hundred thousand steps use [`DqnConfig::kinodynamic_small`].
    pub fn kinodynamic() -> Self {
        Self {
            gamma: 0.9,
            lr: 5e-4,
            batch_size: 64,
            buffer_size: 100_000,
            learning_starts: 1_024,
            train_freq: 1_024,
            gradient_steps: 64,
            target_update: TargetUpdate::Hard { every: 2_048 },
            exploration: EpsilonSchedule::linear(1.0, 0.05, 0.9),
            per: Some(PerConfig::default()),
            ..Self::default()
        }
    }

    /// docs/papers.md §4 at a test-sized budget: [`KINODYNAMIC_SMALL_STEPS`] = 300 000 env steps
    /// (about 5000 episodes; the paper trains 25M episodes) for scenario 2 of the double
    /// integrator with normalized observations and relative goals. On the 3-D scenario-2
    /// benchmark (500 instances from random starts at rest) it reaches 93.6%, 93.2%, 94.0%,
    /// 94.6% and 91.0% success for training seeds 0 to 4; about 30 s of training in release
    /// on one core.
    ///
    /// | field | value | source |
    /// |---|---|---|
    /// | γ | 0.9 | paper |
    /// | Adam lr | 5e-4 | paper |
    /// | PER α, β0 | 0.6, 0.4, weights over their buffer max | paper |
    /// | ε | 1.0 → 0.05 over 50% | paper's end points; ours: 50% (paper 90%) |
    /// | net | 128-128 ReLU MLP | ours (paper 4 × 512) |
    /// | loss | Huber δ = 1 | ours (paper MSE) |
    /// | updates | 16 steps of batch 64 every 64 env steps | ours (paper: every 1024) |
    /// | target | hard copy every 1000 env steps | ours |
    /// | β annealing | 0.4 → 1 over the run's 75 000 batches | ours |
    /// | buffer, learning starts | 300 000 (the whole run), 1024 | ours |
    ///
    /// Why (each number: mean success over training seeds 0–1 or 0–4, 500 instances):
    ///
    /// - **Budget.** The old test budget (60k steps, 32 gradient steps per 64) gave 84.2%;
    ///   66 of its 79 failures were speed violations. Its Q-values at
    ///   `|vᵢ| = 2 m/s` were about −30 for every action, the violating one included, where
    ///   the target is −1000: the speed-limit cliff had not been learned. Doubling the
    ///   gradient steps at 60k gave 85.7%; 200k steps gave 94.0% (2 seeds); 300k steps
    ///   with a quarter of the gradient steps per env step gave 92.3% over 5 seeds (seeds
    ///   3 and 4: 89.6%, 87.6%), and 83.6% with twice those gradient steps. More episodes,
    ///   not more gradient steps per sample, is what teaches the cliff.
    /// - **128-128.** At 300k steps, 64-64 gave 92.3% (87.6–96.2%), 128-128 93.3%
    ///   (91.0–94.6%) over 5 seeds, at 2.7 times the training time.
    /// - **Huber, not MSE.** The per-step reward (−distance, a few metres) is tiny next to
    ///   the ±1000 terminal rewards, and the action gaps are small (one step changes the
    ///   velocity by 0.1 m/s). With the MSE the terminal errors dominate the gradient: at
    ///   60k steps the MSE gave 1.7% (Q ≈ −21 at every state), 1.0% with a 256-256 net;
    ///   Huber δ = 3, 10, 30 gave 65.5%, 43.6%, 4.4%. Scaling the rewards (×0.01, ×0.001,
    ///   Huber or MSE) gave 0.6–1.4%, and ×0.01 with δ = 0.01 (the same loss shape) 13.7%:
    ///   with Adam's fixed step size, the smaller the values the larger the optimizer noise
    ///   next to the action gaps. Huber δ = 1 on the raw rewards is close to an L1 loss: the
    ///   smooth part of Q is fitted well and the cliffs slowly.
    /// - **PER.** Emphasizing large errors hurts for the same reason: α = 1 gave 25.2%, a
    ///   fixed β = 0.4 gave 38.0% (batch-max normalized 54.5%); uniform replay 85.1% against
    ///   84.2% with PER at 60k.
    /// - **ε over 50%.** At 300k steps (64-64, 5 seeds), over 90% gave 89.6%, over 50%
    ///   92.3% and over 30% 87.5%.
    /// - **A buffer that holds the whole run.** With 100 000 transitions the evaluation
    ///   success peaked near 150k–180k steps and then fell (one run from 100% to 10% at
    ///   300k): once ε is at its floor the speed-limit and wall violations stop being
    ///   visited, their transitions leave the buffer, and the cliffs are forgotten. On
    ///   held-out seeds 200–202 (500 greedy episodes each, `kestrel sweep` over
    ///   `buffer_size` × ε fraction), 300 000 gave 93.2% [91.8, 94.6] against 79.7%
    ///   [60.0, 91.6] for 100 000 (ε over 50%); ε over 90% gave 87.9% and 83.3%. The
    ///   seed-0–4 numbers above were measured with the 100 000 buffer.
    /// - Not better at 300k (5 seeds): 3-step returns 85.2%, Double DQN 91.3%, lr 2.5e-4
    ///   89.2%, Polyak τ = 0.01 91.6%, batch 128 with 8 gradient steps 90.1%, a 300k
    ///   buffer 89.0%; 400k steps gave 84.4% (3 seeds: the final policy fluctuates). These
    ///   comparisons used the 64-64 net.
    pub fn kinodynamic_small() -> Self {
        Self {
            net: QNetConfig {
                hidden: vec![128, 128],
                ..QNetConfig::default()
            },
            buffer_size: KINODYNAMIC_SMALL_STEPS as usize,
            train_freq: 64,
            gradient_steps: 16,
            target_update: TargetUpdate::Hard { every: 1_000 },
            exploration: EpsilonSchedule::linear(1.0, 0.05, 0.5),
            per: Some(PerConfig {
                beta_steps: KINODYNAMIC_SMALL_STEPS * 16 / 64,
                ..PerConfig::default()
            }),
            ..Self::kinodynamic()
        }
    }

    /// docs/papers.md §5 (navigation and tracking): lr 1e-3, γ 0.99, buffer 50k, batch 32, ε 1.0
    /// → 0.01 (paper). Ours: over 50% of training, 2 × 256 MLP, learning starts 1000,
    /// target copy every 1000 steps.
    pub fn tracking() -> Self {
        Self {
            lr: 1e-3,
            batch_size: 32,
            buffer_size: 50_000,
            learning_starts: 1_000,
            target_update: TargetUpdate::Hard { every: 1_000 },
            exploration: EpsilonSchedule::linear(1.0, 0.01, 0.5),
            net: QNetConfig {
                hidden: vec![256, 256],
                ..QNetConfig::default()
            },
            ..Self::default()
        }
    }

    /// rl-baselines3-zoo's tuned CartPole-v1 DQN: 256-256 MLP, lr 2.3e-3, batch 64, buffer
    /// 100k, learning starts 1000, train every 256 steps with 128 gradient steps, target
    /// copy every 10 steps, ε 1.0 → 0.04 over 16%, Huber, grad clip 10.
    pub fn cartpole() -> Self {
        Self {
            lr: 2.3e-3,
            batch_size: 64,
            buffer_size: 100_000,
            learning_starts: 1_000,
            train_freq: 256,
            gradient_steps: 128,
            target_update: TargetUpdate::Hard { every: 10 },
            exploration: EpsilonSchedule::linear(1.0, 0.04, 0.16),
            net: QNetConfig {
                hidden: vec![256, 256],
                ..QNetConfig::default()
            },
            ..Self::default()
        }
    }

    /// Checks every field; the error names the first one out of range.
    pub fn validate(&self) -> Result<(), ValueError> {
        if !(0.0..=1.0).contains(&self.gamma) {
            return Err(config_err("gamma", &self.gamma, "must be in [0, 1]"));
        }
        if !(self.lr > 0.0 && self.lr.is_finite()) {
            return Err(config_err("lr", &self.lr, "must be positive and finite"));
        }
        if self.batch_size == 0 {
            return Err(config_err("batch_size", &0, "must be at least 1"));
        }
        if self.buffer_size == 0 {
            return Err(config_err("buffer_size", &0, "must be at least 1"));
        }
        if self.train_freq == 0 {
            return Err(config_err("train_freq", &0, "must be at least 1"));
        }
        if self.gradient_steps == 0 {
            return Err(config_err("gradient_steps", &0, "must be at least 1"));
        }
        if self.n_step == 0 {
            return Err(config_err("n_step", &0, "must be at least 1"));
        }
        match self.target_update {
            TargetUpdate::Hard { every } | TargetUpdate::Polyak { every, .. } if every == 0 => {
                return Err(config_err(
                    "target_update.every",
                    &every,
                    "must be at least 1",
                ));
            }
            TargetUpdate::Polyak { tau, .. } if !(tau > 0.0 && tau <= 1.0) => {
                return Err(config_err("target_update.tau", &tau, "must be in (0, 1]"));
            }
            _ => {}
        }
        if let TdLoss::Huber { delta } = self.loss
            && !(delta > 0.0 && delta.is_finite())
        {
            return Err(config_err(
                "loss.delta",
                &delta,
                "must be positive and finite",
            ));
        }
        if let Some(m) = self.max_grad_norm
            && !(m > 0.0 && m.is_finite())
        {
            return Err(config_err(
                "max_grad_norm",
                &m,
                "must be positive and finite",
            ));
        }
        if let Some(p) = &self.per {
            p.validate()?;
        }
        if self.net.hidden.contains(&0) || self.net.cnn_head_hidden.contains(&0) {
            return Err(config_err(
                "net",
                &self.net,
                "layer widths must be positive",
            ));
        }
        if self.net.vector_hidden == 0 {
            return Err(config_err("net.vector_hidden", &0, "must be at least 1"));
        }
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
            return Err(ValueError::Checkpoint(format!(
                "format is {:?}, expected \"kestrel-value/dqn/1\"",
                ck.metadata("format")
            )));
        }
        let config: DqnConfig = parse_meta(ck, "config")?;
        let layout: ObsLayout = parse_meta(ck, "layout")?;
        let n: usize = meta(ck, "n_actions")?
            .parse()
            .map_err(|e| ValueError::Checkpoint(format!("n_actions: {e}")))?;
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
    serde_json::to_string(v).map_err(|e| ValueError::Checkpoint(e.to_string()))
}

fn meta<'a>(ck: &'a Checkpoint, key: &str) -> Result<&'a str, ValueError> {
    ck.metadata(key)
        .ok_or_else(|| ValueError::Checkpoint(format!("missing metadata `{key}`")))
}

fn parse_meta<T: serde::de::DeserializeOwned>(ck: &Checkpoint, key: &str) -> Result<T, ValueError> {
    serde_json::from_str(meta(ck, key)?)
        .map_err(|e| ValueError::Checkpoint(format!("metadata `{key}`: {e}")))
}

// ---------------------------------------------------------------------------------------
// Replay: uniform or prioritized, behind one type
// ---------------------------------------------------------------------------------------

#[derive(Debug, Clone, PartialEq)]
#[allow(clippy::large_enum_variant)] // one per run, never moved in a hot loop
enum Replay {
    Uniform(Uniform),
    Per(Prioritized),
}

impl Replay {
    fn new(config: &DqnConfig, obs_dim: usize) -> Result<Self, ValueError> {
        let cfg = ReplayConfig::new(config.buffer_size, obs_dim, 1);
        let nstep = NStep::new(config.n_step, config.gamma)?;
        Ok(match config.per {
            Some(per) => Self::Per(Prioritized::new(cfg, per)?.with_n_step(nstep)),
            None => Self::Uniform(Uniform::new(cfg)?.with_n_step(nstep)),
        })
    }

    fn push(&mut self, t: &Transition<'_>) -> Result<(), ValueError> {
        match self {
            Self::Uniform(b) => b.push(t)?,
            Self::Per(b) => b.push(t)?,
        };
        Ok(())
    }

    fn len(&self) -> usize {
        match self {
            Self::Uniform(b) => b.len(),
            Self::Per(b) => b.len(),
        }
    }

    fn sample_into(&mut self, batch: &mut Batch, rng: &mut KRng) -> Result<(), ValueError> {
        match self {
            Self::Uniform(b) => b.sample_into(batch, rng)?,
            Self::Per(b) => b.sample_into(batch, rng)?,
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
        }
    }

    fn from_bytes(bytes: &[u8], per: bool) -> Result<Self, ValueError> {
        Ok(if per {
            Self::Per(Prioritized::from_bytes(bytes)?)
        } else {
            Self::Uniform(Uniform::from_bytes(bytes)?)
        })
    }
}

// ---------------------------------------------------------------------------------------
// Training loop
// ---------------------------------------------------------------------------------------

/// The full state of a training run: agent, replay, RNGs, the env's current episode and the
/// logs. [`DqnTrainer::checkpoint_bytes`] / [`DqnTrainer::restore`] resume it bit-exactly.
///
/// Episode `k` of the training env is reset with seed `seed("env") + k`, so a resumed run
/// restores the env by resetting the current episode's seed and replaying its actions
/// (every Kestrel env is deterministic under a seed; a mismatch is reported as an error).
/// Every evaluation plays `eval_episodes` episodes seeded `seed("eval") + j`.
#[derive(Debug)]
pub struct DqnTrainer<E> {
    agent: DqnAgent,
    replay: Replay,
    batch: Batch,
    td: Vec<f32>,
    env: E,
    eval_env: E,
    opts: TrainOptions,
    seeds: SeedStream,
    sample_rng: KRng,
    early: Option<EarlyStopping>,
    run: Option<RunDir>,
    start: Instant,
    wall_offset: f64,
    obs: Vec<f32>,
    s: Progress,
}

/// Loop counters, the current episode and the logs (serialized in checkpoints; floats as
/// bits so that the round trip is exact).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
struct Progress {
    step: u64,
    grad_steps: u64,
    cursor: EpisodeCursor<usize>,
    stopped_early: bool,
    last_loss_bits: u32,
    log: RunLog,
}

/// A checkpoint of a whole run, as bytes: the agent (safetensors) and the replay buffer.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RunCheckpoint {
    /// The agent plus the loop state, a safetensors file.
    pub agent: Vec<u8>,
    /// The replay buffer's binary dump.
    pub replay: Vec<u8>,
}

/// File names of a run checkpoint inside `RunDir`'s `checkpoint/` folder.
pub const AGENT_FILE: &str = "agent.safetensors";
/// See [`AGENT_FILE`].
pub const REPLAY_FILE: &str = "replay.bin";

impl<E> DqnTrainer<E>
where
    E: Env<Obs = Vec<f32>, Action = usize>,
{
    /// Sets up a run: builds the agent from the env's spaces, the replay buffer, and (with
    /// `opts.run_dir`) the run directory with `config.toml`; resets the env.
    pub fn new(
        config: &DqnConfig,
        env: E,
        eval_env: E,
        opts: &TrainOptions,
    ) -> Result<Self, ValueError> {
        let agent = DqnAgent::new(
            config,
            env.observation_space(),
            env.action_space(),
            opts.seed,
        )?;
        let run = match &opts.run_dir {
            Some(dir) => Some(RunDir::create(dir, config)?),
            None => None,
        };
        let replay = Replay::new(config, agent.obs_dim())?;
        let mut t = Self::assemble(agent, replay, env, eval_env, opts, run);
        t.obs = t.reset_env()?;
        Ok(t)
    }

    fn assemble(
        agent: DqnAgent,
        replay: Replay,
        env: E,
        eval_env: E,
        opts: &TrainOptions,
        run: Option<RunDir>,
    ) -> Self {
        let seeds = SeedStream::new(opts.seed);
        let config = agent.config().clone();
        Self {
            batch: Batch::new(config.batch_size, agent.obs_dim(), 1),
            td: Vec::with_capacity(config.batch_size),
            agent,
            replay,
            env,
            eval_env,
            opts: opts.clone(),
            seeds,
            sample_rng: seeds.rng("replay-sample"),
            early: config
                .early_stop
                .map(|e| EarlyStopping::new(e.patience, e.min_steps)),
            run,
            start: Instant::now(),
            wall_offset: 0.0,
            obs: Vec::new(),
            s: Progress {
                step: 0,
                grad_steps: 0,
                cursor: EpisodeCursor::new(),
                stopped_early: false,
                last_loss_bits: f32::NAN.to_bits(),
                log: RunLog::new(),
            },
        }
    }

    fn env_seed(&self, episode: u64) -> u64 {
        self.seeds.seed("env").wrapping_add(episode)
    }

    fn reset_env(&mut self) -> Result<Vec<f32>, ValueError> {
        let (obs, _) = self
            .env
            .reset(Some(self.env_seed(self.s.cursor.episode())))?;
        if obs.len() != self.agent.obs_dim() {
            return Err(ValueError::ObsShape {
                expected: self.agent.obs_dim(),
                got: obs.len(),
            });
        }
        Ok(obs)
    }

    /// The agent.
    pub fn agent(&self) -> &DqnAgent {
        &self.agent
    }

    /// Env steps taken so far.
    pub fn steps(&self) -> u64 {
        self.s.step
    }

    /// Gradient steps taken so far.
    pub fn gradient_steps(&self) -> u64 {
        self.s.grad_steps
    }

    /// Trains until `opts.total_steps` env steps, or until a callback or early stopping
    /// says stop.
    pub fn run(&mut self, callbacks: &mut [&mut dyn Callback]) -> Result<(), ValueError> {
        self.run_until(self.opts.total_steps, callbacks)
    }

    /// Trains until `limit` env steps (at most `opts.total_steps`; the ε schedule always
    /// refers to `opts.total_steps`), or until a callback or early stopping says stop.
    pub fn run_until(
        &mut self,
        limit: u64,
        callbacks: &mut [&mut dyn Callback],
    ) -> Result<(), ValueError> {
        let limit = limit.min(self.opts.total_steps);
        let cfg = self.agent.config().clone();
        let mut obs = std::mem::take(&mut self.obs);
        while self.s.step < limit && !self.s.stopped_early {
            // Act: uniformly random before learning starts, then ε-greedy.
            let action = if self.s.step < cfg.learning_starts {
                self.agent.random_action()
            } else {
                let eps = cfg.exploration.value(self.s.step, self.opts.total_steps);
                self.agent.act(&obs, eps)?
            };
            let st = self.env.step(&action)?;
            self.replay.push(&Transition {
                obs: &obs,
                action: &[action as f32],
                reward: st.reward as f32,
                next_obs: &st.obs,
                terminated: st.terminated,
                truncated: st.truncated,
            })?;
            self.s.step += 1;
            let step = self.s.step;
            self.s.cursor.record_step(&action, st.reward);
            let mut stop = false;
            if st.done() {
                let episode = self.s.cursor.episode();
                let (ret, length) = self.s.cursor.end_episode();
                let rec = EpisodeRecord {
                    step,
                    episode,
                    ret,
                    length,
                    success: st.info.success(),
                    wall_time: self.wall(),
                };
                if let Some(run) = &mut self.run {
                    run.log_episode(&rec)?;
                }
                for cb in callbacks.iter_mut() {
                    stop |= cb.on_episode(&rec) == Control::Stop;
                }
                self.s.log.push_episode(&rec);
                obs = self.reset_env()?;
            } else {
                obs = st.obs;
            }

            // Learn: every `train_freq` steps after `learning_starts`, `gradient_steps` times.
            if step > cfg.learning_starts
                && step.is_multiple_of(cfg.train_freq)
                && self.replay.len() > 0
            {
                for _ in 0..cfg.gradient_steps {
                    self.replay
                        .sample_into(&mut self.batch, &mut self.sample_rng)?;
                    let stats = self.agent.update(&self.batch, &mut self.td, step)?;
                    self.replay.update_priorities(&self.batch, &self.td)?;
                    self.s.last_loss_bits = stats.loss.to_bits();
                    self.s.grad_steps += 1;
                }
            }
            let every = match cfg.target_update {
                TargetUpdate::Hard { every } | TargetUpdate::Polyak { every, .. } => every,
            };
            if step.is_multiple_of(every) {
                self.agent.update_target()?;
            }

            // Evaluate (greedy), log, early-stop.
            if self.opts.eval_every > 0 && step.is_multiple_of(self.opts.eval_every) {
                let rec = self.evaluate_now(step)?;
                if let Some(run) = &mut self.run {
                    run.log_eval(&rec)?;
                }
                if self.opts.verbose {
                    // No loss exists before the first update (learning_starts).
                    let loss = f32::from_bits(self.s.last_loss_bits);
                    let loss = if loss.is_nan() {
                        "-".to_string()
                    } else {
                        format!("{loss:.4}")
                    };
                    println!(
                        "step {step:>8}  eval return {:>9.2} ± {:<8.2} len {:>6.1}{}  loss {}  eps {:.3}",
                        rec.mean_return,
                        rec.std_return,
                        rec.mean_length,
                        rec.success_rate
                            .map_or_else(String::new, |s| format!("  success {:.0}%", 100.0 * s)),
                        loss,
                        cfg.exploration.value(step, self.opts.total_steps),
                    );
                }
                for cb in callbacks.iter_mut() {
                    stop |= cb.on_eval(&rec) == Control::Stop;
                }
                if let Some(es) = &mut self.early {
                    stop |= es.on_eval(&rec) == Control::Stop;
                }
                self.s.log.push_eval(&rec);
            }
            for cb in callbacks.iter_mut() {
                stop |= cb.on_step(step) == Control::Stop;
            }
            if stop {
                self.s.stopped_early = true;
            }
            if self.opts.checkpoint_every > 0
                && step.is_multiple_of(self.opts.checkpoint_every)
                && self.run.is_some()
            {
                self.obs.clone_from(&obs);
                self.write_checkpoint()?;
            }
        }
        self.obs = obs;
        Ok(())
    }

    fn wall(&self) -> f64 {
        self.wall_offset + self.start.elapsed().as_secs_f64()
    }

    fn evaluate_now(&mut self, step: u64) -> Result<EvalRecord, ValueError> {
        let agent = &mut self.agent;
        let mut err = None;
        let rec = evaluate(
            &mut self.eval_env,
            |o: &Vec<f32>| {
                agent.predict(o).unwrap_or_else(|e| {
                    err.get_or_insert(e);
                    0
                })
            },
            self.opts.eval_episodes,
            self.seeds.seed("eval"),
            step,
        )?;
        match err {
            Some(e) => Err(e),
            None => Ok(rec),
        }
    }

    /// What the run has done so far.
    pub fn report(&self) -> TrainReport {
        TrainReport {
            steps: self.s.step,
            episodes: self.s.cursor.episode(),
            evals: self.s.log.evals(),
            episodes_log: self.s.log.episodes(),
            wall_time: self.wall(),
            stopped_early: self.s.stopped_early,
        }
    }

    /// Ends the run: writes the final checkpoint (with a run directory) and returns the
    /// agent and the report.
    pub fn finish(self) -> Result<(DqnAgent, TrainReport), ValueError> {
        if self.run.is_some() {
            self.write_checkpoint()?;
        }
        let report = self.report();
        Ok((self.agent, report))
    }

    /// The whole run state as bytes (agent + loop state, replay buffer).
    pub fn checkpoint_bytes(&self) -> Result<RunCheckpoint, ValueError> {
        let mut ck = self.agent.to_checkpoint()?;
        let mut progress = self.s.clone();
        progress.cursor.set_obs(&self.obs);
        ck.set_metadata("progress", json(&progress)?);
        ck.set_metadata("sample_rng", json(&RngState::of(&self.sample_rng))?);
        ck.set_metadata("wall_time", self.wall().to_string());
        ck.set_metadata(
            "per",
            if self.agent.config.per.is_some() {
                "1"
            } else {
                "0"
            },
        );
        ck.set_metadata("replay_len", self.replay.len().to_string());
        Ok(RunCheckpoint {
            agent: ck.to_bytes()?,
            replay: self.replay.to_bytes(),
        })
    }

    /// Writes the run checkpoint into the run directory (`checkpoint/replay.bin`, then
    /// `checkpoint/agent.safetensors`, each atomically).
    pub fn write_checkpoint(&self) -> Result<(), ValueError> {
        let Some(run) = &self.run else {
            return Err(ValueError::Checkpoint(
                "no run directory (TrainOptions::run_dir) to write to".into(),
            ));
        };
        let ck = self.checkpoint_bytes()?;
        run.write_checkpoint(REPLAY_FILE, &ck.replay)?;
        run.write_checkpoint(AGENT_FILE, &ck.agent)?;
        Ok(())
    }

    /// Rebuilds a run from a checkpoint, with fresh envs of the same kind. `opts` must have
    /// the same seed and total steps as the original run; its `run_dir` (if any) is
    /// reopened for appending.
    pub fn restore(
        ck: &RunCheckpoint,
        env: E,
        eval_env: E,
        opts: &TrainOptions,
    ) -> Result<Self, ValueError> {
        let c = Checkpoint::from_bytes(&ck.agent)?;
        let agent = DqnAgent::from_checkpoint(&c)?;
        let progress: Progress = parse_meta(&c, "progress")?;
        let sample_rng: RngState = parse_meta(&c, "sample_rng")?;
        let wall: f64 = meta(&c, "wall_time")?.parse().unwrap_or(0.0);
        let per = meta(&c, "per")? == "1";
        let replay = Replay::from_bytes(&ck.replay, per)?;
        if meta(&c, "replay_len")? != replay.len().to_string() {
            return Err(ValueError::Checkpoint(
                "the replay file does not belong to this agent checkpoint".into(),
            ));
        }
        if env.observation_space().flat_dim() != agent.obs_dim()
            || env.action_space().as_discrete() != Some(agent.n_actions())
        {
            return Err(ValueError::Checkpoint(
                "the env's spaces do not match the checkpoint's networks".into(),
            ));
        }
        let run = match &opts.run_dir {
            Some(dir) => Some(RunDir::resume_at(dir, progress.step)?),
            None => None,
        };
        let mut t = Self::assemble(agent, replay, env, eval_env, opts, run);
        t.sample_rng = sample_rng.restore()?;
        t.wall_offset = wall;
        if let Some(es) = &mut t.early {
            progress.log.replay_into(es);
        }
        // Bring the env back to the current episode: reset with its seed, replay its actions.
        let seed = t.env_seed(progress.cursor.episode());
        t.obs = progress.cursor.restore(&mut t.env, seed)?;
        t.s = progress;
        Ok(t)
    }
}

/// Trains a DQN agent (Double DQN if `config.target` is [`TargetRule::Double`]) on `env`,
/// evaluating greedily on `eval_env` every `opts.eval_every` steps.
pub fn train<E>(
    config: &DqnConfig,
    env: E,
    eval_env: E,
    opts: &TrainOptions,
) -> Result<(DqnAgent, TrainReport), ValueError>
where
    E: Env<Obs = Vec<f32>, Action = usize>,
{
    train_with_callbacks(config, env, eval_env, opts, &mut [])
}

/// [`train`] with callbacks (a callback returning [`Control::Stop`] ends the run).
pub fn train_with_callbacks<E>(
    config: &DqnConfig,
    env: E,
    eval_env: E,
    opts: &TrainOptions,
    callbacks: &mut [&mut dyn Callback],
) -> Result<(DqnAgent, TrainReport), ValueError>
where
    E: Env<Obs = Vec<f32>, Action = usize>,
{
    let mut t = DqnTrainer::new(config, env, eval_env, opts)?;
    t.run(callbacks)?;
    t.finish()
}

/// Resumes the run in `opts.run_dir` from its last checkpoint and trains to
/// `opts.total_steps`. The result equals an uninterrupted run, bit for bit.
pub fn resume<E>(
    env: E,
    eval_env: E,
    opts: &TrainOptions,
) -> Result<(DqnAgent, TrainReport), ValueError>
where
    E: Env<Obs = Vec<f32>, Action = usize>,
{
    resume_with_callbacks(env, eval_env, opts, &mut [])
}

/// [`resume`] with callbacks (progress reporting, early stopping).
pub fn resume_with_callbacks<E>(
    env: E,
    eval_env: E,
    opts: &TrainOptions,
    callbacks: &mut [&mut dyn Callback],
) -> Result<(DqnAgent, TrainReport), ValueError>
where
    E: Env<Obs = Vec<f32>, Action = usize>,
{
    let Some(dir) = &opts.run_dir else {
        return Err(ValueError::Checkpoint(
            "resume needs TrainOptions::run_dir".into(),
        ));
    };
    let read = |name: &str| {
        let p = dir.join("checkpoint").join(name);
        std::fs::read(&p).map_err(|e| ValueError::Checkpoint(format!("{}: {e}", p.display())))
    };
    let ck = RunCheckpoint {
        agent: read(AGENT_FILE)?,
        replay: read(REPLAY_FILE)?,
    };
    let mut t = DqnTrainer::restore(&ck, env, eval_env, opts)?;
    t.run(callbacks)?;
    t.finish()
}

/// A callback that stops training once an evaluation's mean return reaches a threshold.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StopAtReturn(pub f64);

impl Callback for StopAtReturn {
    fn on_eval(&mut self, r: &EvalRecord) -> Control {
        if r.mean_return >= self.0 {
            Control::Stop
        } else {
            Control::Continue
        }
    }
}
