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
//! - Option (ours, off by default): `clipped_double_q` adds a second critic and takes the
//!   target through the smaller of the two target critics, `y = r + γ (1 − d) min_i
//!   Q′_i(s′, μ′(s′))` (TD3's eq. 10, without its target smoothing or delayed actor). It
//!   answers the single critic's overestimation (docs/results/etgl.md) with nothing else
//!   of TD3.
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
    /// Clipped double Q-learning (ours; TD3's eq. 10; paper: false, one critic): a second
    /// critic, and the target through the smaller of the two target critics. The actor
    /// follows the first critic.
    #[serde(default)]
    pub clipped_double_q: bool,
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
            clipped_double_q: false,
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

/// The second critic of [`DdpgConfig::clipped_double_q`], its target and its optimizer.
pub(crate) struct TwinCritic {
    pub critic: Critic,
    pub critic_t: Critic,
    opt: Adam,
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
    /// The second critic, with `clipped_double_q`.
    pub twin: Option<TwinCritic>,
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
        if let Some(bound) = cfg.final_layer_init {
            init_last_layer_uniform(&mut actor, bound, init.seed("actor-final"));
        }
        // A critic drawn from the streams `name` and `name-final`.
        let new_critic = |name: &str| -> Result<Critic, AcError> {
            let mut c = Critic::new(od, ad, &cfg.off.critic_hidden, init.seed(name))?;
            if let Some(bound) = cfg.final_layer_init {
                init_last_layer_uniform(&mut c.net, bound, init.seed(&format!("{name}-final")));
            }
            Ok(c)
        };
        let critic = new_critic("critic")?;
        let critic_adam = AdamConfig {
            weight_decay: cfg.critic_weight_decay,
            ..AdamConfig::with_lr(cfg.critic_lr)
        };
        let twin = if cfg.clipped_double_q {
            let critic = new_critic("critic2")?;
            Some(TwinCritic {
                opt: Adam::new(critic_adam, &critic)?,
                critic_t: critic.clone(),
                critic,
            })
        } else {
            None
        };
        Ok(Self {
            actor_opt: Adam::new(AdamConfig::with_lr(cfg.actor_lr), &actor)?,
            critic_opt: Adam::new(critic_adam, &critic)?,
            actor_t: actor.clone(),
            critic_t: critic.clone(),
            actor,
            critic,
            noise: Noise::new(cfg.exploration, ad),
            twin,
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

/// The clipped double-Q target of [`DdpgConfig::clipped_double_q`]:
/// `y = r + disc · min(Q′1, Q′2)(s′, μ′(s′))` (TD3's eq. 10, without target smoothing).
pub fn ddpg_twin_target(
    actor_t: &mut Sequential,
    critics_t: [&mut Critic; 2],
    s2: &Tensor,
    r: &Tensor,
    disc: &Tensor,
) -> Result<Tensor, AcError> {
    let [c1, c2] = critics_t;
    let a2 = actor_t.predict(s2)?;
    let q1 = c1.predict(s2, &a2)?;
    let q2 = c2.predict(s2, &a2)?;
    Ok(r.add(&q1.minimum(&q2)?.mul(disc)?)?)
}

impl Ddpg {
    fn train_step(&mut self, batch: &Batch, step: u64) -> Result<(), AcError> {
        let bt = BatchTensors::from_batch(batch)?;
        let b = bt.s.rows();

        // Critic(s): minimize MSE(Q(s, a), y).
        let y = match &mut self.twin {
            None => ddpg_target(
                &mut self.actor_t,
                &mut self.critic_t,
                &bt.s2,
                &bt.r,
                &bt.disc,
            )?,
            Some(t) => ddpg_twin_target(
                &mut self.actor_t,
                [&mut self.critic_t, &mut t.critic_t],
                &bt.s2,
                &bt.r,
                &bt.disc,
            )?,
        };
        check_finite(&y, "DDPG target", step)?;
        let kept = match self.fixed_n {
            None => b,
            Some(n) => batch.full_window_weights(n, &mut self.weights),
        };
        let fixed = self.fixed_n.is_some();
        let weights = &self.weights;
        let critic_loss = |critic: &mut Critic| -> Result<_, AcError> {
            let q = critic.forward(&bt.s, &bt.a)?;
            Ok(if fixed {
                loss::weighted_mse(&q, &y, weights)?
            } else {
                loss::mse(&q, &y)?
            })
        };
        let l = critic_loss(&mut self.critic)?;
        check_value(l.value, "DDPG critic loss", step)?;
        if kept > 0 {
            self.critic.zero_grad();
            self.critic.backward_params(&l.grad)?;
            self.critic_opt.step(&mut self.critic)?;
        }
        if let Some(t) = &mut self.twin {
            let l2 = critic_loss(&mut t.critic)?;
            check_value(l2.value, "DDPG second critic loss", step)?;
            if kept > 0 {
                t.critic.zero_grad();
                t.critic.backward_params(&l2.grad)?;
                t.opt.step(&mut t.critic)?;
            }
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
        if let Some(t) = &mut self.twin {
            soft_update(&mut t.critic_t, &t.critic, self.cfg.tau)?;
        }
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
        if let Some(t) = &mut self.twin {
            parts.push(Part::Params("train.critic2.".into(), &mut t.critic));
            parts.push(Part::Params("train.critic2_t.".into(), &mut t.critic_t));
            parts.push(Part::Adam("train.critic2_opt.".into(), &mut t.opt));
        }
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

#[cfg(test)]
mod tests {
    use super::*;
    use kestrel_nn::Layer;

    use crate::common::fixed_linear as linear;

    /// Fixed linear nets: μ′(s) = tanh(0.5 s), Q′1 = s + 2a + 0.1, Q′2 = −s + a + 1. The
    /// clipped double-Q target takes the smaller of the two at the target action, with no
    /// smoothing noise: `y = r + disc · min(Q′1, Q′2)(s′, μ′(s′))`, computed by hand.
    #[test]
    fn twin_target_takes_the_smaller_target_critic_by_hand() {
        let mut actor = Sequential::new(vec![linear(&[0.5], &[0.0], 1, 1), Layer::tanh()]);
        let net = |w: &[f32], b: f32| Sequential::new(vec![linear(w, &[b], 1, 2)]);
        let mut c1 = Critic::from_net(net(&[1.0, 2.0], 0.1), 1, 1);
        let mut c2 = Critic::from_net(net(&[-1.0, 1.0], 1.0), 1, 1);
        let s2 = Tensor::from_slice(&[3, 1], &[1.0, -2.0, 4.0]).unwrap();
        let r = Tensor::from_slice(&[3, 1], &[0.5, -1.0, 2.0]).unwrap();
        let disc = Tensor::from_slice(&[3, 1], &[0.99, 0.0, 0.9]).unwrap();
        let y = ddpg_twin_target(&mut actor, [&mut c1, &mut c2], &s2, &r, &disc).unwrap();
        // Row 0: a = tanh(0.5) = 0.46212; Q′1 = 2.02423, Q′2 = 0.46212 → 0.5 + 0.99·0.46212.
        // Row 1: disc 0 → r. Row 2: a = tanh(2) = 0.96403; Q′1 = 6.02806, Q′2 = −2.03597.
        let want = [
            0.5 + 0.99 * 0.462_117,
            -1.0,
            2.0 + 0.9 * (-4.0 + 0.964_028 + 1.0),
        ];
        for (i, w) in want.iter().enumerate() {
            assert!(
                (y.data()[i] - w).abs() < 1e-5,
                "row {i}: {} vs {w}",
                y.data()[i]
            );
        }
        // The single-critic target through Q′1 alone is larger on rows 0 and 2.
        let single = ddpg_target(&mut actor, &mut c1, &s2, &r, &disc).unwrap();
        assert!(single.data()[0] > y.data()[0] + 1.0 && single.data()[2] > y.data()[2] + 5.0);
    }

    /// The second critic exists only with the option, is initialized apart from the first,
    /// and a training step moves both.
    #[test]
    fn clipped_double_q_adds_a_second_critic_that_trains() {
        let mut cfg = DdpgConfig::default();
        cfg.off.actor_hidden = vec![8];
        cfg.off.critic_hidden = vec![8];
        let plain = Ddpg::new(&cfg, 3, 1, SeedStream::new(5)).unwrap();
        assert!(plain.twin.is_none());
        cfg.clipped_double_q = true;
        let mut d = Ddpg::new(&cfg, 3, 1, SeedStream::new(5)).unwrap();
        let obs = Tensor::from_slice(&[1, 3], &[0.1, -0.2, 0.3]).unwrap();
        let act = Tensor::from_slice(&[1, 1], &[0.4]).unwrap();
        let q = |c: &mut Critic| c.predict(&obs, &act).unwrap().data()[0];
        let before = {
            let t = d.twin.as_mut().unwrap();
            q(&mut t.critic)
        };
        assert_ne!(q(&mut d.critic), before, "the critics share their init");
        let mut buf = crate::offpolicy::Buffer::new(
            &crate::offpolicy::ReplaySpec::Uniform,
            16,
            3,
            1,
            kestrel_replay::NStep::new(1, 0.99).unwrap(),
        )
        .unwrap();
        for i in 0..4 {
            let x = i as f32 * 0.1;
            buf.push(&kestrel_replay::Transition {
                obs: &[x, -x, 0.5],
                action: &[x],
                reward: 1.0,
                next_obs: &[x, x, 0.5],
                terminated: false,
                truncated: false,
            })
            .unwrap();
        }
        let mut batch = Batch::new(4, 3, 1);
        let mut rng = kestrel_core::seed::rng_from_seed(2);
        buf.sample_into(&mut batch, &mut rng).unwrap();
        d.train_step(&batch, 0).unwrap();
        let t = d.twin.as_mut().unwrap();
        assert_ne!(q(&mut t.critic), before, "the second critic did not train");
    }
}
