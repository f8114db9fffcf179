//! TD3: Twin Delayed Deep Deterministic policy gradient (Fujimoto, van Hoof and Meger 2018,
//! "Addressing Function Approximation Error in Actor-Critic Methods").
//!
//! Reads top to bottom: config → networks → the update step (ALGO LOGIC) → acting; the
//! presets are in [`crate::presets`], the config checks at the end.
//!
//! - Clipped double Q-learning (eq. 10): `y = r + γ (1 − d) min_{i=1,2} Q′_i(s′, ã)`.
//! - Target policy smoothing (eq. 14–15): `ã = clip(μ′(s′) + clip(ε, −c, c), −1, 1)`,
//!   `ε ~ N(0, σ̃²)`, σ̃ = 0.2, c = 0.5 (in units of the max action; our actions are in
//!   `[-1, 1]`, so the paper's values apply unchanged).
//! - Delayed policy updates: the actor and all targets move every `policy_delay` = 2 critic
//!   updates, with τ = 0.005.
//! - Actor: `∇_φ J = mean ∇_a Q_1(s, a)|_{a=μ(s)} ∇_φ μ(s)` (Q_1 only).

use kestrel_core::offpolicy::BuildOffPolicy;
use kestrel_core::{KRng, SeedStream};
use kestrel_nn::{Adam, AdamConfig, Parameters, Sequential, Tensor, loss};
use kestrel_replay::Batch;
use serde::{Deserialize, Serialize};

use crate::agent::{Agent, Policy};
use crate::common::{
    AcError, ActionScaler, BatchTensors, Critic, Noise, NoiseConfig, actor_mlp, add_action_l2,
    check_action_l2, check_finite, check_lr, check_tau, check_value, clipped_normal, config_err,
    on_both_critics, soft_update,
};
use crate::offpolicy::{
    ActorCritic, ContinuousEnv, EnvDims, Learner, OffPolicyConfig, Part, Setup,
};

/// TD3 hyper-parameters. `Default` is the paper's (Fujimoto et al. 2018, Table 3).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[non_exhaustive]
#[serde(deny_unknown_fields)]
pub struct Td3Config {
    /// The loop: γ 0.99, batch 100, 1000 random steps, 400-300 nets (paper).
    pub off: OffPolicyConfig,
    /// Actor learning rate, Adam (paper: 1e-3).
    pub actor_lr: f32,
    /// Critic learning rate, Adam (paper: 1e-3).
    pub critic_lr: f32,
    /// Target update rate τ (paper: 0.005).
    pub tau: f32,
    /// Actor and target updates every this many critic updates (paper: 2).
    pub policy_delay: u64,
    /// Target policy smoothing σ̃ (paper: 0.2).
    pub target_noise: f32,
    /// Target noise clip c (paper: 0.5).
    pub target_noise_clip: f32,
    /// Exploration noise (paper: Gaussian σ = 0.1).
    pub exploration: NoiseConfig,
    /// Weight λ of an L2 penalty on the actor's actions, `λ · mean(μ(s)²)` added to the actor
    /// loss (ours; as the `action_l2` of OpenAI baselines' DDPG+HER; paper: 0, none). It keeps
    /// the actor off the tanh bounds, where its gradient vanishes.
    #[serde(default)]
    pub action_l2: f32,
}

impl Default for Td3Config {
    fn default() -> Self {
        Self {
            off: OffPolicyConfig::td3_paper(),
            actor_lr: 1e-3,
            critic_lr: 1e-3,
            tau: 0.005,
            policy_delay: 2,
            target_noise: 0.2,
            target_noise_clip: 0.5,
            exploration: NoiseConfig::Gaussian { sigma: 0.1 },
            action_l2: 0.0,
        }
    }
}

// ---------------------------------------------------------------------------------------
// Networks
// ---------------------------------------------------------------------------------------

/// TD3's state: actor μ_φ, twin critics Q_θ1, Q_θ2, their targets, optimizers, noise.
#[derive(Debug, Clone)]
pub(crate) struct Td3 {
    pub cfg: Td3Config,
    pub actor: Sequential,
    pub actor_t: Sequential,
    pub critics: [Critic; 2],
    pub critics_t: [Critic; 2],
    actor_opt: Adam,
    critic_opt: Adam,
    noise: Noise,
    updates: u64,
    /// Return TD errors for PER (I-TD3) and weight the critic loss by the IS weights.
    pub prioritized: bool,
}

impl Td3 {
    pub fn new(
        cfg: &Td3Config,
        obs_dim: usize,
        act_dim: usize,
        seeds: kestrel_core::SeedStream,
    ) -> Result<Self, AcError> {
        cfg.validate()?;
        let init = seeds.child("init");
        let actor = actor_mlp(obs_dim, act_dim, &cfg.off.actor_hidden, init.seed("actor"))?;
        let critic = |name| Critic::new(obs_dim, act_dim, &cfg.off.critic_hidden, init.seed(name));
        let critics = [critic("critic1")?, critic("critic2")?];
        Ok(Self {
            actor_opt: Adam::new(AdamConfig::with_lr(cfg.actor_lr), &actor)?,
            critic_opt: Adam::new(AdamConfig::with_lr(cfg.critic_lr), &critics[..])?,
            actor_t: actor.clone(),
            critics_t: critics.clone(),
            actor,
            critics,
            noise: Noise::new(cfg.exploration, act_dim),
            updates: 0,
            prioritized: false,
            cfg: cfg.clone(),
        })
    }
}

// ---------------------------------------------------------------------------------------
// ALGO LOGIC
// ---------------------------------------------------------------------------------------

/// The TD3 target (eqs. 10, 14–15) for next states `s2`, given the smoothing noise `eps`
/// (already clipped to ±c): `y = r + disc · min(Q′1, Q′2)(s′, clip(μ′(s′) + ε, −1, 1))`,
/// with `disc = γ^n (1 − d)` from the batch.
pub fn td3_target(
    actor_t: &mut Sequential,
    critics_t: &mut [Critic; 2],
    s2: &Tensor,
    r: &Tensor,
    disc: &Tensor,
    eps: &Tensor,
) -> Result<Tensor, AcError> {
    let a2 = actor_t.predict(s2)?.add(eps)?.clamp(-1.0, 1.0);
    let [q1, q2] = on_both_critics(critics_t, |c| c.predict(s2, &a2))?;
    Ok(r.add(&q1.minimum(&q2)?.mul(disc)?)?)
}

impl Td3 {
    /// One TD3 iteration: a critic step, and every `policy_delay` iterations an actor step
    /// and the target updates. Returns `(|δ1| + |δ2|)/2` per row when prioritized.
    fn train_step(
        &mut self,
        batch: &Batch,
        step: u64,
        rng: &mut KRng,
    ) -> Result<Option<Vec<f32>>, AcError> {
        let b = batch.len();
        let bt = BatchTensors::from_batch(batch)?;
        let ad = bt.a.cols();

        // Target with policy smoothing (no gradient).
        let eps = clipped_normal(
            &[b, ad],
            self.cfg.target_noise,
            self.cfg.target_noise_clip,
            rng,
        );
        let y = td3_target(
            &mut self.actor_t,
            &mut self.critics_t,
            &bt.s2,
            &bt.r,
            &bt.disc,
            &eps,
        )?;
        check_finite(&y, "TD3 target", step)?;

        // Critic loss: MSE(Q1, y) + MSE(Q2, y), IS-weighted for PER rows; the two critics'
        // passes are independent, so they may run on two threads.
        let [(q1, l1), (q2, l2)] = on_both_critics(&mut self.critics, |c| {
            let q = c.forward(&bt.s, &bt.a)?;
            let l = if self.prioritized {
                loss::weighted_mse(&q, &y, batch.weights())?
            } else {
                loss::mse(&q, &y)?
            };
            c.zero_grad();
            c.backward_params(&l.grad)?;
            Ok((q, l.value))
        })?;
        check_value(l1 + l2, "TD3 critic loss", step)?;
        self.critic_opt.step(&mut self.critics[..])?;
        let td = self.prioritized.then(|| {
            (0..b)
                .map(|i| {
                    0.5 * ((y.data()[i] - q1.data()[i]).abs() + (y.data()[i] - q2.data()[i]).abs())
                })
                .collect()
        });

        // Delayed actor update: maximize Q1(s, μ(s)), then move the targets.
        self.updates += 1;
        if self.updates.is_multiple_of(self.cfg.policy_delay) {
            let pi = self.actor.forward(&bt.s)?;
            let q = self.critics[0].forward(&bt.s, &pi)?;
            check_finite(&q, "TD3 actor Q", step)?;
            let dq = Tensor::full(q.shape(), -1.0 / b as f32);
            let mut da = self.critics[0].action_grad(&dq)?;
            add_action_l2(&mut da, &pi, self.cfg.action_l2)?;
            self.actor.zero_grad();
            self.actor.backward_params(&da)?;
            self.actor_opt.step(&mut self.actor)?;
            soft_update(&mut self.actor_t, &self.actor, self.cfg.tau)?;
            soft_update(&mut self.critics_t[..], &self.critics[..], self.cfg.tau)?;
        }
        Ok(td)
    }
}

// ---------------------------------------------------------------------------------------
// Acting
// ---------------------------------------------------------------------------------------

impl Learner for Td3 {
    fn explore(&mut self, obs: &[f32], rng: &mut KRng) -> Result<Vec<f32>, AcError> {
        let mut a = self.greedy(obs)?;
        self.noise.perturb(&mut a, rng);
        Ok(a)
    }

    fn greedy(&mut self, obs: &[f32]) -> Result<Vec<f32>, AcError> {
        let x = Tensor::from_slice(&[1, obs.len()], obs)?;
        Ok(self.actor.predict(&x)?.into_vec())
    }

    fn episode_start(&mut self) {
        self.noise.reset();
    }

    fn update(
        &mut self,
        batch: &Batch,
        step: u64,
        rng: &mut KRng,
    ) -> Result<Option<Vec<f32>>, AcError> {
        self.train_step(batch, step, rng)
    }

    fn to_agent(&self, scaler: &ActionScaler) -> Agent {
        Agent::new(
            if self.prioritized { "itd3" } else { "td3" },
            Policy::Deterministic(self.actor.clone()),
            scaler.clone(),
            self.cfg.exploration,
            self.critics[0].obs_dim(),
            self.cfg.off.actor_hidden.clone(),
            self.cfg.off.critic_hidden.clone(),
        )
    }

    fn state_parts(&mut self) -> Vec<Part<'_>> {
        vec![
            Part::Params("train.actor.".into(), &mut self.actor),
            Part::Params("train.actor_t.".into(), &mut self.actor_t),
            Part::Params("train.critics.".into(), &mut self.critics),
            Part::Params("train.critics_t.".into(), &mut self.critics_t),
            Part::Adam("train.actor_opt.".into(), &mut self.actor_opt),
            Part::Adam("train.critic_opt.".into(), &mut self.critic_opt),
            Part::Value("train.noise", &mut self.noise),
            // The delayed-update phase: the actor moves when `updates % policy_delay == 0`.
            Part::Value("train.updates", &mut self.updates),
        ]
    }
}

/// The TD3 learner on its own (networks, optimizers, the update step), for benches and
/// custom loops: [`Td3Learner::update`] is exactly the step the training loop runs.
#[derive(Debug, Clone)]
pub struct Td3Learner(Td3);

impl Td3Learner {
    /// A learner for observations of `obs_dim` and actions of `act_dim` elements.
    pub fn new(
        config: &Td3Config,
        obs_dim: usize,
        act_dim: usize,
        seed: u64,
    ) -> Result<Self, AcError> {
        Ok(Self(Td3::new(
            config,
            obs_dim,
            act_dim,
            kestrel_core::SeedStream::new(seed),
        )?))
    }

    /// One TD3 iteration on `batch` (critic step; actor and targets every `policy_delay`).
    pub fn update(&mut self, batch: &Batch, rng: &mut KRng) -> Result<(), AcError> {
        self.0.train_step(batch, 0, rng).map(|_| ())
    }

    /// The greedy action in `[-1, 1]`.
    pub fn greedy(&mut self, obs: &[f32]) -> Result<Vec<f32>, AcError> {
        self.0.greedy(obs)
    }
}

fn setup(config: &Td3Config, dims: &EnvDims, seeds: SeedStream) -> Result<Setup, AcError> {
    let learner = Td3::new(config, dims.obs_dim, dims.act_dim(), seeds)?;
    Setup::uniform("td3", Box::new(learner), &config.off)
}

/// The link to the shared loop: [`crate::train`], [`crate::trainer`], [`crate::restore`]
/// and [`crate::resume`] build this algorithm from its config with `setup` (below).
impl<E: ContinuousEnv> BuildOffPolicy<E> for Td3Config {
    type Algorithm = ActorCritic<Self>;

    fn build(&self, env: &E, seeds: SeedStream) -> Result<ActorCritic<Self>, AcError> {
        ActorCritic::build(self, setup, env, seeds)
    }
}

// ---------------------------------------------------------------------------------------
// Config checks
// ---------------------------------------------------------------------------------------

impl Td3Config {
    /// Checks every field.
    pub fn validate(&self) -> Result<(), AcError> {
        self.off.validate()?;
        check_lr("actor_lr", self.actor_lr)?;
        check_lr("critic_lr", self.critic_lr)?;
        check_tau(self.tau)?;
        kestrel_core::config::at_least("policy_delay", self.policy_delay, 1)?;
        if !(self.target_noise >= 0.0 && self.target_noise_clip >= 0.0) {
            return Err(config_err(
                "target_noise",
                (self.target_noise, self.target_noise_clip),
                "sigma and clip must be >= 0",
            ));
        }
        check_action_l2(self.action_l2)?;
        self.exploration.validate()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use kestrel_nn::Layer;

    use crate::common::fixed_linear as linear;

    /// Tiny fixed nets: actor μ′(s) = tanh(0.5 s), critics Q′1 = s + 2a + 0.1,
    /// Q′2 = −s + a + 1 (obs 1, act 1; linear, so the target is hand-computable).
    #[test]
    fn td3_target_takes_min_and_smoothing_by_hand() {
        let mut actor = Sequential::new(vec![linear(&[0.5], &[0.0], 1, 1), Layer::tanh()]);
        let c1 = Critic::from_net(
            Sequential::new(vec![linear(&[1.0, 2.0], &[0.1], 1, 2)]),
            1,
            1,
        );
        let c2 = Critic::from_net(
            Sequential::new(vec![linear(&[-1.0, 1.0], &[1.0], 1, 2)]),
            1,
            1,
        );
        let mut critics = [c1, c2];
        let s2 = Tensor::from_slice(&[3, 1], &[1.0, -2.0, 4.0]).unwrap();
        let r = Tensor::from_slice(&[3, 1], &[0.5, -1.0, 2.0]).unwrap();
        let disc = Tensor::from_slice(&[3, 1], &[0.99, 0.0, 0.9]).unwrap();
        let eps = Tensor::from_slice(&[3, 1], &[0.5, -0.3, 0.5]).unwrap();
        let y = td3_target(&mut actor, &mut critics, &s2, &r, &disc, &eps).unwrap();
        let want: Vec<f32> = (0..3)
            .map(|i| {
                let s = s2.data()[i];
                let a = ((0.5 * s).tanh() + eps.data()[i]).clamp(-1.0, 1.0);
                let q1 = s + 2.0 * a + 0.1;
                let q2 = -s + a + 1.0;
                r.data()[i] + disc.data()[i] * q1.min(q2)
            })
            .collect();
        // Row 0: a = tanh(0.5) + 0.5 = 0.9621; q1 = 3.0242, q2 = 0.9621 → y = 0.5 + 0.99·0.9621.
        assert!((want[0] - (0.5 + 0.99 * 0.962_117)).abs() < 1e-5);
        // Row 2: tanh(2) + 0.5 > 1 is clipped to 1; q1 = 6.1, q2 = −2 → y = 2 − 1.8.
        assert!((want[2] - 0.2).abs() < 1e-6);
        for i in 0..3 {
            assert!(
                (y.data()[i] - want[i]).abs() < 1e-5,
                "row {i}: {} vs {}",
                y.data()[i],
                want[i]
            );
        }
    }

    /// The twin critics on two cores (`Parallelism::Pair`) give bitwise the networks of the
    /// sequential order, over enough iterations for the actor and target steps to run.
    #[test]
    fn twin_critics_on_two_cores_equal_one_core_bitwise() {
        use crate::common::{param_bits, random_buffer};
        use kestrel_core::seed::rng_from_seed;
        use kestrel_nn::{Parallelism, set_parallelism};

        let (od, ad) = (5, 2);
        let mut cfg = Td3Config::default();
        cfg.off.batch_size = 16;
        cfg.off.actor_hidden = vec![8, 8];
        cfg.off.critic_hidden = vec![8, 8];
        let buf = random_buffer(200, od, ad, 3);
        let run = |par: Parallelism| {
            set_parallelism(par);
            let mut learner = Td3Learner::new(&cfg, od, ad, 11).unwrap();
            let (mut rng, mut batch) = (rng_from_seed(5), Batch::new(16, od, ad));
            for _ in 0..25 {
                buf.sample_into(&mut batch, &mut rng).unwrap();
                learner.update(&batch, &mut rng).unwrap();
            }
            set_parallelism(Parallelism::Sequential);
            let t = &learner.0;
            [
                param_bits(&t.actor),
                param_bits(&t.critics[0]),
                param_bits(&t.critics[1]),
                param_bits(&t.critics_t[1]),
            ]
        };
        let one = run(Parallelism::Sequential);
        assert_eq!(one, run(Parallelism::Pair));
        // And the learner moved: the critics differ from a fresh one's.
        let fresh = Td3Learner::new(&cfg, od, ad, 11).unwrap();
        assert_ne!(one[1], param_bits(&fresh.0.critics[0]));
    }

    #[test]
    fn bad_configs_are_errors() {
        let c = Td3Config {
            tau: 0.0,
            ..Td3Config::default()
        };
        assert!(c.validate().is_err());
        let c = Td3Config {
            policy_delay: 0,
            ..Td3Config::default()
        };
        assert!(c.validate().is_err());
        let mut c = Td3Config::default();
        c.off.gamma = 1.5;
        assert!(matches!(
            c.validate(),
            Err(AcError::Config(kestrel_core::ConfigError::Range {
                field: "gamma",
                ..
            }))
        ));
    }
}
