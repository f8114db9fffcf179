//! DDPG: Deep Deterministic Policy Gradient (Lillicrap et al. 2015, "Continuous control with
//! deep reinforcement learning").
//!
//! Reads top to bottom: config → networks → the update step (ALGO LOGIC) → acting.
//!
//! - Critic: minimize `(1/N) Σ (y_i − Q(s_i, a_i))²` with
//!   `y_i = r_i + γ (1 − d_i) Q′(s_{i+1}, μ′(s_{i+1}))` (Algorithm 1).
//! - Actor: `∇_θ J ≈ (1/N) Σ ∇_a Q(s, a)|_{a=μ(s_i)} ∇_θ μ(s_i)` (eq. 6).
//! - Targets: `θ′ ← τθ + (1 − τ)θ′` for both networks after every step.
//! - Exploration: `μ(s_t) + N_t`, N an Ornstein-Uhlenbeck process (θ 0.15, σ 0.2).
//!
//! Differences from the paper, on purpose: the action enters the critic at its input
//! (as in Fujimoto et al.'s "OurDDPG" re-implementation), not at the second hidden layer;
//! no batch normalization.
//!
//! `train_with_ddpg_replay` (crate-private) is the hook ETGL-DDPG uses (same learner, other buffers).

use kestrel_core::{Callback, Env, KRng, SeedStream, TrainOptions, TrainReport};
use kestrel_nn::{Adam, AdamConfig, Parameters, Sequential, Tensor, loss};
use kestrel_replay::{Batch, NStep};
use serde::{Deserialize, Serialize};

use crate::agent::{Agent, Policy};
use crate::common::{
    AcError, ActionScaler, BatchTensors, Critic, Noise, NoiseConfig, actor_mlp, check_finite,
    check_lr, check_tau, check_value, config_err, init_last_layer_uniform, soft_update,
};
use crate::offpolicy::{EnvDims, Learner, LoopSpec, OffPolicyConfig, ReplaySpec, run};

/// DDPG hyper-parameters. `Default` is the paper's (Lillicrap et al. 2015, §7).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[non_exhaustive]
pub struct DdpgConfig {
    /// The loop: γ 0.99, buffer 1e6, batch 64, 400-300 nets (paper); 1000 random
    /// steps (ours; the paper starts with the noisy actor).
    pub off: OffPolicyConfig,
    /// Actor learning rate, Adam (paper: 1e-4).
    pub actor_lr: f32,
    /// Critic learning rate, Adam (paper: 1e-3).
    pub critic_lr: f32,
    /// L2 weight decay of the critic (paper: 1e-2).
    pub critic_weight_decay: f32,
    /// Target update rate τ (paper: 0.001).
    pub tau: f32,
    /// Final-layer init bound `U(−b, b)` for actor and critic (paper: 3e-3; `None` keeps
    /// PyTorch's default init).
    pub final_layer_init: Option<f32>,
    /// Exploration noise (paper: OU θ 0.15, σ 0.2; dt 1e-2 as in OpenAI baselines).
    pub exploration: NoiseConfig,
}

impl Default for DdpgConfig {
    fn default() -> Self {
        Self {
            off: OffPolicyConfig {
                gamma: 0.99,
                buffer_size: 1_000_000,
                batch_size: 64,
                learning_starts: 1_000,
                train_freq: 1,
                gradient_steps: 1,
                actor_hidden: vec![400, 300],
                critic_hidden: vec![400, 300],
            },
            actor_lr: 1e-4,
            critic_lr: 1e-3,
            critic_weight_decay: 1e-2,
            tau: 1e-3,
            final_layer_init: Some(3e-3),
            exploration: NoiseConfig::ou(),
        }
    }
}

impl DdpgConfig {
    /// Our Pendulum-sized preset (ours): 64-64 nets, batch 128, γ 0.98, both lr 1e-3,
    /// τ 0.005, no weight decay, Gaussian σ 0.1 exploration.
    pub fn fast() -> Self {
        Self {
            off: OffPolicyConfig::fast(),
            actor_lr: 1e-3,
            critic_lr: 1e-3,
            critic_weight_decay: 0.0,
            tau: 0.005,
            final_layer_init: Some(3e-3),
            exploration: NoiseConfig::Gaussian { sigma: 0.1 },
        }
    }

    /// PAPERS.md §2: actor lr 1e-4, critic lr 1e-3, batch 64, 400-300, OU σ 0.2 (θ 0.15,
    /// dt 1e-2, no decay), τ 0.005 and no weight decay (ours; the seed gives neither).
    pub fn etgl_paper() -> Self {
        Self {
            critic_weight_decay: 0.0,
            tau: 0.005,
            ..Self::default()
        }
    }

    /// PAPERS.md §1 (the I-TD3 paper's DDPG row): γ 0.99, actor and critic lr 1e-3,
    /// τ 0.005, batch 64.
    pub fn itd3_paper() -> Self {
        Self {
            actor_lr: 1e-3,
            critic_weight_decay: 0.0,
            tau: 0.005,
            ..Self::default()
        }
    }

    /// PAPERS.md §5 (tracking): lr 1e-3, γ 0.99, buffer 50k, batch 32.
    pub fn tracking_paper() -> Self {
        let mut c = Self {
            actor_lr: 1e-3,
            ..Self::default()
        };
        c.off.buffer_size = 50_000;
        c.off.batch_size = 32;
        c
    }

    /// Checks every field.
    pub fn validate(&self) -> Result<(), AcError> {
        self.off.validate()?;
        check_lr("actor_lr", self.actor_lr)?;
        check_lr("critic_lr", self.critic_lr)?;
        check_tau(self.tau)?;
        if !(self.critic_weight_decay.is_finite() && self.critic_weight_decay >= 0.0) {
            return Err(config_err(
                "critic_weight_decay",
                self.critic_weight_decay,
                "must be >= 0",
            ));
        }
        if let Some(b) = self.final_layer_init
            && !(b.is_finite() && b > 0.0)
        {
            return Err(config_err("final_layer_init", b, "must be finite and > 0"));
        }
        self.exploration.validate()
    }
}

// ---------------------------------------------------------------------------------------
// Networks
// ---------------------------------------------------------------------------------------

/// A goal-direction bias added to the exploration noise (ETGL; see [`crate::etgl`]).
pub(crate) type ExplorationBias = Box<dyn FnMut(&[f32], &mut [f32]) + Send>;

/// DDPG's state: actor μ, critic Q, targets, optimizers, noise.
pub(crate) struct Ddpg {
    pub cfg: DdpgConfig,
    pub actor: Sequential,
    pub actor_t: Sequential,
    pub critic: Critic,
    pub critic_t: Critic,
    actor_opt: Adam,
    critic_opt: Adam,
    noise: Noise,
    /// ETGL's goal-conditioned term: adds to the noisy action in place.
    pub bias: Option<ExplorationBias>,
    pub algo: &'static str,
}

impl Ddpg {
    pub fn new(cfg: &DdpgConfig, od: usize, ad: usize, seeds: SeedStream) -> Result<Self, AcError> {
        cfg.validate()?;
        let init = seeds.child("init");
        let mut actor = actor_mlp(od, ad, &cfg.off.actor_hidden, init.seed("actor"))?;
        let mut critic = Critic::new(od, ad, &cfg.off.critic_hidden, init.seed("critic"))?;
        if let Some(bound) = cfg.final_layer_init {
            init_last_layer_uniform(&mut actor, bound, init.seed("actor-final"));
            init_last_layer_uniform(&mut critic.net, bound, init.seed("critic-final"));
        }
        let critic_adam = AdamConfig {
            weight_decay: cfg.critic_weight_decay,
            ..AdamConfig::with_lr(cfg.critic_lr)
        };
        Ok(Self {
            actor_opt: Adam::new(AdamConfig::with_lr(cfg.actor_lr), &actor)?,
            critic_opt: Adam::new(critic_adam, &critic)?,
            actor_t: actor.clone(),
            critic_t: critic.clone(),
            actor,
            critic,
            noise: Noise::new(cfg.exploration, ad),
            bias: None,
            algo: "ddpg",
            cfg: cfg.clone(),
        })
    }
}

// ---------------------------------------------------------------------------------------
// ALGO LOGIC
// ---------------------------------------------------------------------------------------

/// The DDPG target `y = r + disc · Q′(s′, μ′(s′))`, `disc = γ^n (1 − d)` (with n-step
/// rows, the ETGL longest-n-step target of eq. 24).
pub fn ddpg_target(
    actor_t: &mut Sequential,
    critic_t: &mut Critic,
    s2: &Tensor,
    r: &Tensor,
    disc: &Tensor,
) -> Result<Tensor, AcError> {
    let a2 = actor_t.predict(s2)?;
    let q = critic_t.predict(s2, &a2)?;
    Ok(r.add(&q.mul(disc)?)?)
}

impl Ddpg {
    fn train_step(&mut self, batch: &Batch, step: u64) -> Result<(), AcError> {
        let bt = BatchTensors::from_batch(batch)?;
        let b = bt.s.rows();

        // Critic: minimize MSE(Q(s, a), y).
        let y = ddpg_target(
            &mut self.actor_t,
            &mut self.critic_t,
            &bt.s2,
            &bt.r,
            &bt.disc,
        )?;
        check_finite(&y, "DDPG target", step)?;
        let q = self.critic.forward(&bt.s, &bt.a)?;
        let l = loss::mse(&q, &y)?;
        check_value(l.value, "DDPG critic loss", step)?;
        self.critic.zero_grad();
        self.critic.backward_params(&l.grad)?;
        self.critic_opt.step(&mut self.critic)?;

        // Actor: minimize −mean Q(s, μ(s)) through dQ/da.
        let pi = self.actor.forward(&bt.s)?;
        let qpi = self.critic.forward(&bt.s, &pi)?;
        check_finite(&qpi, "DDPG actor Q", step)?;
        let da = self
            .critic
            .action_grad(&Tensor::full(qpi.shape(), -1.0 / b as f32))?;
        self.actor.zero_grad();
        self.actor.backward_params(&da)?;
        self.actor_opt.step(&mut self.actor)?;

        // Targets.
        soft_update(&mut self.actor_t, &self.actor, self.cfg.tau)?;
        soft_update(&mut self.critic_t, &self.critic, self.cfg.tau)?;
        Ok(())
    }
}

// ---------------------------------------------------------------------------------------
// Acting
// ---------------------------------------------------------------------------------------

impl Learner for Ddpg {
    fn explore(&mut self, obs: &[f32], rng: &mut KRng) -> Result<Vec<f32>, AcError> {
        let mut a = self.greedy(obs)?;
        self.noise.perturb(&mut a, rng);
        if let Some(bias) = &mut self.bias {
            bias(obs, &mut a);
            for v in &mut a {
                *v = v.clamp(-1.0, 1.0);
            }
        }
        Ok(a)
    }

    fn greedy(&mut self, obs: &[f32]) -> Result<Vec<f32>, AcError> {
        Ok(self
            .actor
            .predict(&Tensor::from_slice(&[1, obs.len()], obs)?)?
            .into_vec())
    }

    fn episode_start(&mut self) {
        self.noise.reset();
    }

    fn update(
        &mut self,
        batch: &Batch,
        step: u64,
        _rng: &mut KRng,
    ) -> Result<Option<Vec<f32>>, AcError> {
        self.train_step(batch, step)?;
        Ok(None)
    }

    fn to_agent(&self, scaler: &ActionScaler) -> Agent {
        Agent::new(
            self.algo,
            Policy::Deterministic(self.actor.clone()),
            scaler.clone(),
            self.cfg.exploration,
            self.critic.obs_dim(),
            self.cfg.off.actor_hidden.clone(),
            self.cfg.off.critic_hidden.clone(),
        )
    }
}

/// Trains DDPG on `env`, evaluating on `eval_env`.
pub fn train<E>(
    config: &DdpgConfig,
    env: E,
    eval_env: E,
    opts: &TrainOptions,
) -> Result<(Agent, TrainReport), AcError>
where
    E: Env<Obs = Vec<f32>, Action = Vec<f32>>,
{
    train_with_callbacks(config, env, eval_env, opts, &mut [])
}

/// [`train`] with callbacks.
pub fn train_with_callbacks<E>(
    config: &DdpgConfig,
    env: E,
    eval_env: E,
    opts: &TrainOptions,
    callbacks: &mut [&mut dyn Callback],
) -> Result<(Agent, TrainReport), AcError>
where
    E: Env<Obs = Vec<f32>, Action = Vec<f32>>,
{
    let spec = LoopSpec {
        off: &config.off,
        replay: ReplaySpec::Uniform,
        nstep: NStep::new(1, config.off.gamma)?,
        config,
    };
    train_with_ddpg_replay(config, &spec, None, "ddpg", env, eval_env, opts, callbacks)
}

/// The DDPG learner on any buffer and n-step rule (ETGL-DDPG's entry point).
pub(crate) fn train_with_ddpg_replay<E, C: Serialize>(
    config: &DdpgConfig,
    spec: &LoopSpec<'_, C>,
    bias: Option<Box<dyn FnOnce(usize, usize) -> Result<ExplorationBias, AcError>>>,
    algo: &'static str,
    mut env: E,
    mut eval_env: E,
    opts: &TrainOptions,
    callbacks: &mut [&mut dyn Callback],
) -> Result<(Agent, TrainReport), AcError>
where
    E: Env<Obs = Vec<f32>, Action = Vec<f32>>,
{
    let dims = EnvDims::of(&env)?;
    let mut learner = Ddpg::new(
        config,
        dims.obs_dim,
        dims.act_dim(),
        SeedStream::new(opts.seed),
    )?;
    learner.algo = algo;
    if let Some(make) = bias {
        learner.bias = Some(make(dims.obs_dim, dims.act_dim())?);
    }
    let report = run(
        &mut learner,
        spec,
        &dims,
        &mut env,
        &mut eval_env,
        opts,
        callbacks,
    )?;
    Ok((learner.to_agent(&dims.scaler), report))
}
