//! SD3: Softmax Deep Double Deterministic policy gradients (Pan, Cai and Huang 2020).
//!
//! Reads top to bottom: config → networks → the update step (ALGO LOGIC) → acting.
//!
//! The original algorithm (the default, [`Sd3Target::Softmax`]): two actors π1, π2 and two
//! critics Q1, Q2, each with a target. Every iteration updates the pair i = 1, then i = 2,
//! each on its own minibatch:
//!
//! - K noisy target actions `a′_k = clip(π′_i(s′) + clip(ε_k, −c, c), −1, 1)`,
//!   ε_k ~ N(0, σ²), and `q_k = min(Q′1, Q′2)(s′, a′_k)`;
//! - the softmax operator `softmax_β(q) = Σ_k w_k q_k / Σ_k w_k`,
//!   `w_k = exp(β (q_k − max_k q_k))` (eq. 4 of the paper, shifted by the max for
//!   stability), optionally with importance weights `w_k / p(ε_k)` (the Gaussian density of
//!   the noise), as in the authors' code;
//! - `y = r + γ (1 − d) softmax_β`, critic i minimizes MSE(Q_i(s, a), y), actor i maximizes
//!   `Q_i(s, π_i(s))`, and the pair's targets move by τ.
//!
//! The seed's variant ([`Sd3Target::TwoCriticSoftmax`], docs/papers.md §2 eq. 18–19): the
//! softmax over the two target critics at one target action,
//! `Q_soft = Σ_{i=1,2} exp(β Q′_i) Q′_i / Σ_i exp(β Q′_i)` at `a′ = π′(s′)`.
//!
//! Acting: the action of the actor whose own critic values it higher (authors' code).

use kestrel_core::offpolicy::BuildOffPolicy;
use kestrel_core::{KRng, SeedStream};
use kestrel_nn::{Adam, AdamConfig, Parameters, Sequential, Tensor, loss};
use kestrel_replay::Batch;
use serde::{Deserialize, Serialize};

use crate::agent::{Agent, Policy};
use crate::common::{
    AcError, ActionScaler, BatchTensors, Critic, Noise, NoiseConfig, actor_mlp, check_finite,
    check_lr, check_tau, check_value, clipped_normal, config_err, soft_update,
};
use crate::offpolicy::{
    ActorCritic, ContinuousEnv, EnvDims, Learner, OffPolicyConfig, Part, Setup,
};

/// Which target SD3 computes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[non_exhaustive]
pub enum Sd3Target {
    /// The original SD3: softmax over K noisy target actions of min(Q′1, Q′2) (Pan et al.).
    Softmax,
    /// The seed's eq. 18–19: softmax over the two target critics at π′(s′).
    TwoCriticSoftmax,
}

/// SD3 hyper-parameters. `Default` is the authors' (Pan et al. 2020, and their code).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[non_exhaustive]
#[serde(deny_unknown_fields)]
pub struct Sd3Config {
    /// The loop: TD3's (γ 0.99, batch 100, 400-300 nets, 1000 random steps), which the
    /// paper keeps.
    pub off: OffPolicyConfig,
    /// Actor learning rate (paper: 1e-3).
    pub actor_lr: f32,
    /// Critic learning rate (paper: 1e-3).
    pub critic_lr: f32,
    /// τ (paper: 0.005).
    pub tau: f32,
    /// Softmax inverse temperature β (authors' code default 1e-3; the paper tunes it per
    /// environment).
    pub beta: f32,
    /// Number K of noisy target actions (paper: 50).
    pub num_noise_samples: usize,
    /// Target action noise σ (paper: 0.2).
    pub target_noise: f32,
    /// Target noise clip c (paper: 0.5).
    pub target_noise_clip: f32,
    /// Divide the softmax weights by the noise density (authors' code option; default off).
    pub importance_sampling: bool,
    /// The target rule.
    pub target: Sd3Target,
    /// Exploration noise (paper: Gaussian σ 0.1).
    pub exploration: NoiseConfig,
}

impl Default for Sd3Config {
    fn default() -> Self {
        Self {
            off: OffPolicyConfig::td3_paper(),
            actor_lr: 1e-3,
            critic_lr: 1e-3,
            tau: 0.005,
            beta: 1e-3,
            num_noise_samples: 50,
            target_noise: 0.2,
            target_noise_clip: 0.5,
            importance_sampling: false,
            target: Sd3Target::Softmax,
            exploration: NoiseConfig::Gaussian { sigma: 0.1 },
        }
    }
}

impl Sd3Config {
    /// Checks every field.
    pub fn validate(&self) -> Result<(), AcError> {
        self.off.validate()?;
        check_lr("actor_lr", self.actor_lr)?;
        check_lr("critic_lr", self.critic_lr)?;
        check_tau(self.tau)?;
        if !(self.beta.is_finite() && self.beta >= 0.0) {
            return Err(config_err("beta", self.beta, "must be finite and >= 0"));
        }
        if self.num_noise_samples == 0 {
            return Err(config_err("num_noise_samples", 0, "must be >= 1"));
        }
        if !(self.target_noise >= 0.0 && self.target_noise_clip >= 0.0) {
            return Err(config_err(
                "target_noise",
                (self.target_noise, self.target_noise_clip),
                "must be >= 0",
            ));
        }
        if self.importance_sampling && self.target_noise == 0.0 {
            return Err(config_err(
                "target_noise",
                0.0,
                "importance sampling needs sigma > 0",
            ));
        }
        self.exploration.validate()
    }
}

// ---------------------------------------------------------------------------------------
// Networks
// ---------------------------------------------------------------------------------------

/// SD3's state: two actors, two critics, their targets and optimizers.
#[derive(Debug, Clone)]
pub(crate) struct Sd3 {
    cfg: Sd3Config,
    actors: [Sequential; 2],
    actors_t: [Sequential; 2],
    critics: [Critic; 2],
    critics_t: [Critic; 2],
    actor_opts: [Adam; 2],
    critic_opts: [Adam; 2],
    noise: Noise,
    /// Which pair the next `update` call trains.
    next: usize,
}

impl Sd3 {
    fn new(cfg: &Sd3Config, od: usize, ad: usize, seeds: SeedStream) -> Result<Self, AcError> {
        cfg.validate()?;
        let init = seeds.child("init");
        let (h, hc) = (&cfg.off.actor_hidden, &cfg.off.critic_hidden);
        let actors = [
            actor_mlp(od, ad, h, init.seed("actor1"))?,
            actor_mlp(od, ad, h, init.seed("actor2"))?,
        ];
        let critics = [
            Critic::new(od, ad, hc, init.seed("critic1"))?,
            Critic::new(od, ad, hc, init.seed("critic2"))?,
        ];
        let aopt = AdamConfig::with_lr(cfg.actor_lr);
        let copt = AdamConfig::with_lr(cfg.critic_lr);
        Ok(Self {
            actor_opts: [Adam::new(aopt, &actors[0])?, Adam::new(aopt, &actors[1])?],
            critic_opts: [Adam::new(copt, &critics[0])?, Adam::new(copt, &critics[1])?],
            actors_t: actors.clone(),
            critics_t: critics.clone(),
            actors,
            critics,
            noise: Noise::new(cfg.exploration, ad),
            next: 0,
            cfg: cfg.clone(),
        })
    }
}

// ---------------------------------------------------------------------------------------
// ALGO LOGIC
// ---------------------------------------------------------------------------------------

/// The softmax operator `Σ_k w_k q_k / Σ_k w_k`, `w_k = exp(β (q_k − max q)) / p_k`
/// (`p_k` = 1 without importance sampling). Tends to the mean as β → 0 and to the max as
/// β → ∞.
pub fn softmax_operator(q: &[f32], beta: f32, pdf: Option<&[f32]>) -> f32 {
    let m = q.iter().copied().fold(f32::NEG_INFINITY, f32::max);
    let (mut num, mut den) = (0.0f64, 0.0f64);
    for (k, &qk) in q.iter().enumerate() {
        let mut w = f64::from(beta * (qk - m)).exp();
        if let Some(p) = pdf {
            w /= f64::from(p[k]).max(f64::MIN_POSITIVE);
        }
        num += w * f64::from(qk);
        den += w;
    }
    (num / den) as f32
}

/// Density of clipped-noise vectors under `N(0, σ² I)` (product over elements), as the
/// authors' importance weights use it.
fn noise_pdf(eps: &[f32], sigma: f32) -> f32 {
    let c = 1.0 / ((2.0 * std::f32::consts::PI).sqrt() * sigma);
    eps.iter()
        .map(|&e| c * (-(e * e) / (2.0 * sigma * sigma)).exp())
        .product()
}

/// SD3's target for pair `i` (both rules), given the clipped noise `eps` (`[b·K, act]`,
/// row `i·K + k` for state `i`).
pub fn sd3_target(
    actor_t: &mut Sequential,
    critics_t: &mut [Critic; 2],
    cfg: &Sd3Config,
    s2: &Tensor,
    r: &Tensor,
    disc: &Tensor,
    eps: &Tensor,
) -> Result<Tensor, AcError> {
    let b = s2.rows();
    let a_next = actor_t.predict(s2)?;
    let v: Vec<f32> = match cfg.target {
        Sd3Target::Softmax => {
            let k = cfg.num_noise_samples;
            let (od, ad) = (s2.cols(), a_next.cols());
            let mut s_rep = Tensor::zeros(&[b * k, od]);
            let mut a_rep = Tensor::zeros(&[b * k, ad]);
            for i in 0..b {
                for j in 0..k {
                    s_rep.row_mut(i * k + j).copy_from_slice(s2.row(i));
                    let row = a_rep.row_mut(i * k + j);
                    for (d, x) in row.iter_mut().enumerate() {
                        *x = (a_next.row(i)[d] + eps.row(i * k + j)[d]).clamp(-1.0, 1.0);
                    }
                }
            }
            let q = critics_t[0]
                .predict(&s_rep, &a_rep)?
                .minimum(&critics_t[1].predict(&s_rep, &a_rep)?)?;
            (0..b)
                .map(|i| {
                    let qs = &q.data()[i * k..(i + 1) * k];
                    if cfg.importance_sampling {
                        let pdf: Vec<f32> = (0..k)
                            .map(|j| noise_pdf(eps.row(i * k + j), cfg.target_noise))
                            .collect();
                        softmax_operator(qs, cfg.beta, Some(&pdf))
                    } else {
                        softmax_operator(qs, cfg.beta, None)
                    }
                })
                .collect()
        }
        Sd3Target::TwoCriticSoftmax => {
            let q1 = critics_t[0].predict(s2, &a_next)?;
            let q2 = critics_t[1].predict(s2, &a_next)?;
            (0..b)
                .map(|i| softmax_operator(&[q1.data()[i], q2.data()[i]], cfg.beta, None))
                .collect()
        }
    };
    let v = Tensor::from_vec(&[b, 1], v)?;
    Ok(r.add(&v.mul(disc)?)?)
}

impl Sd3 {
    /// Trains pair `i`: critic i on the softmax target, actor i on Q_i, targets of pair i.
    fn train_pair(
        &mut self,
        i: usize,
        batch: &Batch,
        step: u64,
        rng: &mut KRng,
    ) -> Result<(), AcError> {
        let bt = BatchTensors::from_batch(batch)?;
        let (b, ad) = (bt.a.rows(), bt.a.cols());
        let k = match self.cfg.target {
            Sd3Target::Softmax => self.cfg.num_noise_samples,
            Sd3Target::TwoCriticSoftmax => 1,
        };
        let eps = clipped_normal(
            &[b * k, ad],
            self.cfg.target_noise,
            self.cfg.target_noise_clip,
            rng,
        );
        let y = sd3_target(
            &mut self.actors_t[i],
            &mut self.critics_t,
            &self.cfg,
            &bt.s2,
            &bt.r,
            &bt.disc,
            &eps,
        )?;
        check_finite(&y, "SD3 target", step)?;

        let q = self.critics[i].forward(&bt.s, &bt.a)?;
        let l = loss::mse(&q, &y)?;
        check_value(l.value, "SD3 critic loss", step)?;
        self.critics[i].zero_grad();
        self.critics[i].backward_params(&l.grad)?;
        self.critic_opts[i].step(&mut self.critics[i])?;

        let pi = self.actors[i].forward(&bt.s)?;
        let qpi = self.critics[i].forward(&bt.s, &pi)?;
        check_finite(&qpi, "SD3 actor Q", step)?;
        let da = self.critics[i].action_grad(&Tensor::full(qpi.shape(), -1.0 / b as f32))?;
        self.actors[i].zero_grad();
        self.actors[i].backward_params(&da)?;
        self.actor_opts[i].step(&mut self.actors[i])?;

        soft_update(&mut self.actors_t[i], &self.actors[i], self.cfg.tau)?;
        soft_update(&mut self.critics_t[i], &self.critics[i], self.cfg.tau)?;
        Ok(())
    }
}

// ---------------------------------------------------------------------------------------
// Acting
// ---------------------------------------------------------------------------------------

impl Sd3 {
    fn policy(&self) -> Policy {
        Policy::DoubleActor {
            actors: Box::new(self.actors.clone()),
            critics: Box::new(self.critics.clone()),
        }
    }
}

impl Learner for Sd3 {
    fn explore(&mut self, obs: &[f32], rng: &mut KRng) -> Result<Vec<f32>, AcError> {
        let mut a = self.greedy(obs)?;
        self.noise.perturb(&mut a, rng);
        Ok(a)
    }

    fn greedy(&mut self, obs: &[f32]) -> Result<Vec<f32>, AcError> {
        let x = Tensor::from_slice(&[1, obs.len()], obs)?;
        let a1 = self.actors[0].predict(&x)?;
        let a2 = self.actors[1].predict(&x)?;
        let q1 = self.critics[0].predict(&x, &a1)?.data()[0];
        let q2 = self.critics[1].predict(&x, &a2)?.data()[0];
        Ok(if q1 >= q2 { a1 } else { a2 }.into_vec())
    }

    fn episode_start(&mut self) {
        self.noise.reset();
    }

    /// Each call trains one pair, alternating 1, 2, 1, 2, ...; with `gradient_steps` even,
    /// every phase updates both pairs in turn (the paper's iteration).
    fn update(
        &mut self,
        batch: &Batch,
        step: u64,
        rng: &mut KRng,
    ) -> Result<Option<Vec<f32>>, AcError> {
        let i = self.next;
        self.train_pair(i, batch, step, rng)?;
        self.next = 1 - i;
        Ok(None)
    }

    fn to_agent(&self, scaler: &ActionScaler) -> Agent {
        Agent::new(
            "sd3",
            self.policy(),
            scaler.clone(),
            self.cfg.exploration,
            self.critics[0].obs_dim(),
            self.cfg.off.actor_hidden.clone(),
            self.cfg.off.critic_hidden.clone(),
        )
    }

    fn state_parts(&mut self) -> Vec<Part<'_>> {
        let [a0, a1] = &mut self.actor_opts;
        let [c0, c1] = &mut self.critic_opts;
        vec![
            Part::Params("train.actors.".into(), &mut self.actors),
            Part::Params("train.actors_t.".into(), &mut self.actors_t),
            Part::Params("train.critics.".into(), &mut self.critics),
            Part::Params("train.critics_t.".into(), &mut self.critics_t),
            Part::Adam("train.actor_opt0.".into(), a0),
            Part::Adam("train.critic_opt0.".into(), c0),
            Part::Adam("train.actor_opt1.".into(), a1),
            Part::Adam("train.critic_opt1.".into(), c1),
            Part::Value("train.noise", &mut self.noise),
            Part::Value("train.next_pair", &mut self.next),
        ]
    }

    fn check_state(&self) -> Result<(), AcError> {
        if self.next > 1 {
            return Err(crate::common::ck_msg(format!(
                "train.next_pair is {}, not 0 or 1",
                self.next
            )));
        }
        Ok(())
    }
}

/// Each gradient step of the loop trains one actor-critic pair, alternating; the loop runs
/// `2 × gradient_steps` of them so that every phase is one full SD3 iteration (both pairs).
fn setup(config: &Sd3Config, dims: &EnvDims, seeds: SeedStream) -> Result<Setup, AcError> {
    let learner = Sd3::new(config, dims.obs_dim, dims.act_dim(), seeds)?;
    let mut off = config.off.clone();
    off.gradient_steps *= 2;
    Setup::uniform("sd3", Box::new(learner), &off)
}

/// The link to the shared loop: [`crate::train`], [`crate::trainer`], [`crate::restore`]
/// and [`crate::resume`] build this algorithm from its config with `setup` (below).
impl<E: ContinuousEnv> BuildOffPolicy<E> for Sd3Config {
    type Algorithm = ActorCritic<Self>;

    fn build(&self, env: &E, seeds: SeedStream) -> Result<ActorCritic<Self>, AcError> {
        ActorCritic::build(self, setup, env, seeds)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn softmax_operator_limits_and_direct_value() {
        let q = [1.0f32, -2.0, 3.5, 0.25];
        let mean = q.iter().sum::<f32>() / 4.0;
        assert!((softmax_operator(&q, 1e-7, None) - mean).abs() < 1e-5);
        assert!((softmax_operator(&q, 0.0, None) - mean).abs() < 1e-6);
        assert!((softmax_operator(&q, 1e4, None) - 3.5).abs() < 1e-5);
        // Direct: β = 0.7, w_k = exp(0.7 q_k).
        let beta = 0.7f64;
        let (mut n, mut d) = (0.0f64, 0.0f64);
        for &x in &q {
            let w = (beta * f64::from(x)).exp();
            n += w * f64::from(x);
            d += w;
        }
        assert!((f64::from(softmax_operator(&q, 0.7, None)) - n / d).abs() < 1e-6);
        // Importance weights divide each w_k by p_k.
        let p = [0.5f32, 1.0, 2.0, 0.25];
        let (mut n, mut d) = (0.0f64, 0.0f64);
        for (x, pk) in q.iter().zip(p) {
            let w = (beta * f64::from(*x)).exp() / f64::from(pk);
            n += w * f64::from(*x);
            d += w;
        }
        assert!((f64::from(softmax_operator(&q, 0.7, Some(&p))) - n / d).abs() < 1e-6);
        // Huge values stay finite thanks to the max shift.
        assert!((softmax_operator(&[1e4, 1e4 - 1.0], 10.0, None) - 1e4).abs() < 1e-2);
    }

    /// With constant critics Q′1 = 2, Q′2 = 5 the softmax target is r + γ·2 (min), for any
    /// noise and β; the two-critic variant gives r + γ·(2e^{2β} + 5e^{5β})/(e^{2β} + e^{5β}).
    #[test]
    fn sd3_target_on_constant_critics() {
        use kestrel_nn::{Layer, Linear};
        let lin = |w: &[f32], b: f32| {
            let mut l = Linear::new(w.len(), 1, 0);
            l.weight.value = Tensor::from_slice(&[1, w.len()], w).unwrap();
            l.bias.value = Tensor::from_slice(&[1], &[b]).unwrap();
            Sequential::new(vec![Layer::Linear(l)])
        };
        let mut actor = Sequential::new(vec![lin(&[0.3], 0.0).layers()[0].clone(), Layer::tanh()]);
        let mut critics = [
            Critic::from_net(lin(&[0.0, 0.0], 2.0), 1, 1),
            Critic::from_net(lin(&[0.0, 0.0], 5.0), 1, 1),
        ];
        let s2 = Tensor::from_slice(&[2, 1], &[0.5, -1.0]).unwrap();
        let r = Tensor::from_slice(&[2, 1], &[1.0, -1.0]).unwrap();
        let disc = Tensor::from_slice(&[2, 1], &[0.9, 0.0]).unwrap();
        let mut cfg = Sd3Config {
            num_noise_samples: 3,
            beta: 0.4,
            ..Sd3Config::default()
        };
        let mut rng = kestrel_core::seed::rng_from_seed(0);
        let eps = clipped_normal(&[6, 1], 0.2, 0.5, &mut rng);
        let y = sd3_target(&mut actor, &mut critics, &cfg, &s2, &r, &disc, &eps).unwrap();
        assert!((y.data()[0] - (1.0 + 0.9 * 2.0)).abs() < 1e-5);
        assert!((y.data()[1] + 1.0).abs() < 1e-6);
        cfg.target = Sd3Target::TwoCriticSoftmax;
        let y = sd3_target(&mut actor, &mut critics, &cfg, &s2, &r, &disc, &eps).unwrap();
        let (w1, w2) = ((0.4f64 * 2.0).exp(), (0.4f64 * 5.0).exp());
        let soft = (2.0 * w1 + 5.0 * w2) / (w1 + w2);
        assert!((f64::from(y.data()[0]) - (1.0 + 0.9 * soft)).abs() < 1e-5);
    }
}
