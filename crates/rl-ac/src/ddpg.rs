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
//! `Ddpg` with an `ExplorationHook` (crate-private) is what ETGL-DDPG builds on (same
//! learner, other buffers and exploration).

use kestrel_core::offpolicy::BuildOffPolicy;
use kestrel_core::{KRng, SeedStream};
use kestrel_nn::{Adam, AdamConfig, Parameters, Sequential, Tensor, loss};
use kestrel_replay::Batch;
use serde::{Deserialize, Serialize};

use crate::agent::{Agent, Policy};
use crate::common::{
    AcError, ActionScaler, BatchTensors, Critic, Noise, NoiseConfig, actor_mlp, add_action_l2,
    check_action_l2, check_finite, check_lr, check_tau, check_value, config_err,
    init_last_layer_uniform, soft_update,
};
use crate::offpolicy::{
    ActorCritic, ContinuousEnv, EnvDims, Learner, OffPolicyConfig, Part, Setup, StateValue,
};

/// DDPG hyper-parameters. `Default` is the paper's (Lillicrap et al. 2015, §7).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[non_exhaustive]
#[serde(deny_unknown_fields)]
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
    /// Weight λ of an L2 penalty on the actor's actions, `λ · mean(μ(s)²)` added to the actor
    /// loss (ours; OpenAI baselines' DDPG+HER `action_l2`; paper: 0, none). It keeps the actor
    /// off the tanh bounds, where its gradient vanishes.
    #[serde(default)]
    pub action_l2: f32,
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
            action_l2: 0.0,
        }
    }
}

impl DdpgConfig {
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
        check_action_l2(self.action_l2)?;
        self.exploration.validate()
    }
}

// ---------------------------------------------------------------------------------------
// Networks
// ---------------------------------------------------------------------------------------

/// What an extension adds to DDPG's exploration (ETGL's goal bias and εt-greedy): it may change the noisy
/// action, sees every transition, and has a state that checkpoints save.
pub(crate) trait ExplorationHook: Send {
    /// Changes the noisy action `a` (in `[-1, 1]`, clipped again afterwards).
    fn apply(&mut self, obs: &[f32], a: &mut [f32], rng: &mut KRng);
    /// Sees every stored transition (warm-up included).
    fn observe(&mut self, _obs: &[f32], _action: &[f32], _next_obs: &[f32]) {}
    /// Called at every episode start.
    fn episode_start(&mut self) {}
    /// The state, as JSON (floats as bits).
    fn state(&self) -> Result<String, AcError>;
    /// Restores [`ExplorationHook::state`].
    fn set_state(&mut self, json: &str) -> Result<(), AcError>;
}

impl StateValue for Box<dyn ExplorationHook> {
    fn to_text(&self) -> Result<String, AcError> {
        self.state()
    }
    fn set_text(&mut self, text: &str) -> Result<(), AcError> {
        self.set_state(text)
    }
}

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
    /// ETGL's exploration (goal bias, εt-greedy): changes the noisy action in place.
    pub hook: Option<Box<dyn ExplorationHook>>,
    /// ETGL's fixed-n ablation: the critic loss keeps only rows with a full n-step window
    /// (kestrel-replay's fixed-n mode, [`Batch::full_window_weights`]).
    pub fixed_n: Option<usize>,
    /// The fixed-n weights of the last batch (reused).
    weights: Vec<f32>,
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
            hook: None,
            fixed_n: None,
            weights: Vec::new(),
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
        let (l, kept) = match self.fixed_n {
            None => (loss::mse(&q, &y)?, b),
            Some(n) => {
                let kept = batch.full_window_weights(n, &mut self.weights);
                (loss::weighted_mse(&q, &y, &self.weights)?, kept)
            }
        };
        check_value(l.value, "DDPG critic loss", step)?;
        if kept > 0 {
            self.critic.zero_grad();
            self.critic.backward_params(&l.grad)?;
            self.critic_opt.step(&mut self.critic)?;
        }

        // Actor: minimize −mean Q(s, μ(s)) through dQ/da.
        let pi = self.actor.forward(&bt.s)?;
        let qpi = self.critic.forward(&bt.s, &pi)?;
        check_finite(&qpi, "DDPG actor Q", step)?;
        let mut da = self
            .critic
            .action_grad(&Tensor::full(qpi.shape(), -1.0 / b as f32))?;
        add_action_l2(&mut da, &pi, self.cfg.action_l2)?;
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
        if let Some(hook) = &mut self.hook {
            hook.apply(obs, &mut a, rng);
            for v in &mut a {
                *v = v.clamp(-1.0, 1.0);
            }
        }
        Ok(a)
    }

    fn observe(&mut self, obs: &[f32], action: &[f32], next_obs: &[f32]) {
        if let Some(hook) = &mut self.hook {
            hook.observe(obs, action, next_obs);
        }
    }

    fn greedy(&mut self, obs: &[f32]) -> Result<Vec<f32>, AcError> {
        Ok(self
            .actor
            .predict(&Tensor::from_slice(&[1, obs.len()], obs)?)?
            .into_vec())
    }

    fn episode_start(&mut self) {
        self.noise.reset();
        if let Some(hook) = &mut self.hook {
            hook.episode_start();
        }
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

    fn state_parts(&mut self) -> Vec<Part<'_>> {
        let mut parts = vec![
            Part::Params(
                "train.actor.".into(),
                &mut self.actor as &mut dyn Parameters,
            ),
            Part::Params("train.actor_t.".into(), &mut self.actor_t),
            Part::Params("train.critic.".into(), &mut self.critic),
            Part::Params("train.critic_t.".into(), &mut self.critic_t),
            Part::Adam("train.actor_opt.".into(), &mut self.actor_opt),
            Part::Adam("train.critic_opt.".into(), &mut self.critic_opt),
            Part::Value("train.noise", &mut self.noise),
        ];
        if let Some(hook) = &mut self.hook {
            parts.push(Part::Value("train.exploration", hook));
        }
        parts
    }
}

fn setup(config: &DdpgConfig, dims: &EnvDims, seeds: SeedStream) -> Result<Setup, AcError> {
    let learner = Ddpg::new(config, dims.obs_dim, dims.act_dim(), seeds)?;
    Setup::uniform("ddpg", Box::new(learner), &config.off)
}

/// The link to the shared loop: [`crate::train`], [`crate::trainer`], [`crate::restore`]
/// and [`crate::resume`] build this algorithm from its config with `setup` (below).
impl<E: ContinuousEnv> BuildOffPolicy<E> for DdpgConfig {
    type Algorithm = ActorCritic<Self>;

    fn build(&self, env: &E, seeds: SeedStream) -> Result<ActorCritic<Self>, AcError> {
        ActorCritic::build(self, setup, env, seeds)
    }
}
