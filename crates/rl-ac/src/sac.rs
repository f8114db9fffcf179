//! SAC: Soft Actor-Critic (Haarnoja et al. 2018, "Soft Actor-Critic: Off-Policy Maximum
//! Entropy Deep RL with a Stochastic Actor", and "Soft Actor-Critic Algorithms and
//! Applications" for the automatic temperature).
//!
//! Reads top to bottom: config → networks → the update step (ALGO LOGIC) → acting.
//!
//! - Policy: `a = tanh(u)`, `u = μ_φ(s) + σ_φ(s) ε`, ε ~ N(0, I) (reparameterization, eq. 11),
//!   with `log π(a|s) = Σ_j [ln N(u_j; μ_j, σ_j²) − ln(1 − tanh² u_j)]` (eq. 21).
//!   log σ is clamped to [−20, 2] (Stable-Baselines3's bounds).
//! - Critics (twin, with targets): `y = r + γ(1 − d)(min_i Q′_i(s′, a′) − α log π(a′|s′))`,
//!   `a′ ~ π(·|s′)` (eq. 3, 5 with clipped double Q).
//! - Actor: minimize `E[α log π(a|s) − min_i Q_i(s, a)]` with `a` reparameterized (eq. 12).
//! - Temperature: minimize `E[−α (log π(a|s) + H̄)]` over log α, H̄ = −dim(A) (eq. 18).
//!
//! Gradients of the actor loss w.r.t. the head outputs, per row (1/B factor left out):
//! `∂/∂μ_j = 2α a_j + g_j (1 − a_j²)` and
//! `∂/∂logσ_j = α(−1 + 2 a_j σ_j ε_j) + g_j (1 − a_j²) σ_j ε_j`, where
//! `g_j = −∂ min_i Q_i / ∂a_j` comes from the critic with the smaller value (dQ/da through
//! kestrel-nn's input gradient), and `d log π/du_j = 2 tanh(u_j)`.

use kestrel_core::offpolicy::BuildOffPolicy;
use kestrel_core::{KRng, SeedStream};
use kestrel_nn::{Adam, AdamConfig, Param, Parameters, Sequential, Tensor, loss};
use kestrel_replay::Batch;
use rand::Rng;
use rand_distr::StandardNormal;
use serde::{Deserialize, Serialize};

use crate::agent::{Agent, LOG_STD_MAX, LOG_STD_MIN, Policy, tanh_gaussian_sample};
use crate::common::{
    AcError, ActionScaler, BatchTensors, Critic, NoiseConfig, check_finite, check_lr, check_tau,
    check_value, config_err, head_mlp, on_both_critics, soft_update,
};
use crate::offpolicy::{
    ActorCritic, ContinuousEnv, EnvDims, Learner, OffPolicyConfig, Part, Setup,
};

/// SAC hyper-parameters. `Default` is the authors' (Haarnoja et al. 2018b, Table 1).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[non_exhaustive]
#[serde(deny_unknown_fields)]
pub struct SacConfig {
    /// The loop: γ 0.99, buffer 1e6, batch 256, 256-256 nets, one update per step
    /// (paper); 1000 random steps (ours).
    pub off: OffPolicyConfig,
    /// Actor learning rate (paper: 3e-4).
    pub actor_lr: f32,
    /// Critic learning rate (paper: 3e-4).
    pub critic_lr: f32,
    /// Temperature learning rate (paper: 3e-4).
    pub alpha_lr: f32,
    /// Target update rate τ (paper: 0.005).
    pub tau: f32,
    /// Target update every this many gradient steps (paper: 1).
    pub target_update_interval: u64,
    /// Initial temperature α (SB3: 1.0).
    pub init_alpha: f32,
    /// Learn α toward the target entropy (paper: true).
    pub auto_alpha: bool,
    /// Target entropy H̄; `None` means −dim(A) (paper).
    pub target_entropy: Option<f32>,
}

impl Default for SacConfig {
    fn default() -> Self {
        Self {
            off: OffPolicyConfig {
                gamma: 0.99,
                buffer_size: 1_000_000,
                batch_size: 256,
                learning_starts: 1_000,
                train_freq: 1,
                gradient_steps: 1,
                actor_hidden: vec![256, 256],
                critic_hidden: vec![256, 256],
            },
            actor_lr: 3e-4,
            critic_lr: 3e-4,
            alpha_lr: 3e-4,
            tau: 0.005,
            target_update_interval: 1,
            init_alpha: 1.0,
            auto_alpha: true,
            target_entropy: None,
        }
    }
}

impl SacConfig {
    /// Checks every field.
    pub fn validate(&self) -> Result<(), AcError> {
        self.off.validate()?;
        check_lr("actor_lr", self.actor_lr)?;
        check_lr("critic_lr", self.critic_lr)?;
        check_lr("alpha_lr", self.alpha_lr)?;
        check_tau(self.tau)?;
        if self.target_update_interval == 0 {
            return Err(config_err("target_update_interval", 0, "must be >= 1"));
        }
        if !(self.init_alpha.is_finite() && self.init_alpha > 0.0) {
            return Err(config_err(
                "init_alpha",
                self.init_alpha,
                "must be finite and > 0",
            ));
        }
        if let Some(h) = self.target_entropy
            && !h.is_finite()
        {
            return Err(config_err("target_entropy", h, "must be finite"));
        }
        Ok(())
    }
}

// ---------------------------------------------------------------------------------------
// Networks
// ---------------------------------------------------------------------------------------

/// log α as a one-parameter model, so that kestrel-nn's Adam can step it.
#[derive(Debug, Clone, PartialEq)]
struct LogAlpha(Param);

impl Parameters for LogAlpha {
    fn params(&self) -> Vec<&Param> {
        vec![&self.0]
    }
    fn params_mut(&mut self) -> Vec<&mut Param> {
        vec![&mut self.0]
    }
    fn param_names(&self) -> Vec<String> {
        vec!["log_alpha".into()]
    }
}

/// SAC's state: the actor head `[μ | log σ]`, twin critics and their targets, log α.
#[derive(Debug, Clone)]
pub(crate) struct Sac {
    cfg: SacConfig,
    actor: Sequential,
    critics: [Critic; 2],
    critics_t: [Critic; 2],
    log_alpha: LogAlpha,
    actor_opt: Adam,
    critic_opt: Adam,
    alpha_opt: Adam,
    target_entropy: f32,
    updates: u64,
}

impl Sac {
    fn new(cfg: &SacConfig, od: usize, ad: usize, seeds: SeedStream) -> Result<Self, AcError> {
        cfg.validate()?;
        let init = seeds.child("init");
        let actor = head_mlp(od, 2 * ad, &cfg.off.actor_hidden, init.seed("actor"))?;
        let critics = [
            Critic::new(od, ad, &cfg.off.critic_hidden, init.seed("critic1"))?,
            Critic::new(od, ad, &cfg.off.critic_hidden, init.seed("critic2"))?,
        ];
        let log_alpha = LogAlpha(Param::new(Tensor::full(&[1], cfg.init_alpha.ln())));
        Ok(Self {
            actor_opt: Adam::new(AdamConfig::with_lr(cfg.actor_lr), &actor)?,
            critic_opt: Adam::new(AdamConfig::with_lr(cfg.critic_lr), &critics[..])?,
            alpha_opt: Adam::new(AdamConfig::with_lr(cfg.alpha_lr), &log_alpha)?,
            critics_t: critics.clone(),
            critics,
            actor,
            log_alpha,
            target_entropy: cfg.target_entropy.unwrap_or(-(ad as f32)),
            updates: 0,
            cfg: cfg.clone(),
        })
    }

    fn alpha(&self) -> f32 {
        self.log_alpha.0.value.data()[0].exp()
    }
}

fn normal(shape: &[usize], rng: &mut KRng) -> Tensor {
    Tensor::from_fn(shape, |_| rng.sample(StandardNormal))
}

// ---------------------------------------------------------------------------------------
// ALGO LOGIC
// ---------------------------------------------------------------------------------------

/// The gradient of `(1/B) Σ_i [α log π(a_i|s_i)]` plus the critic term, with respect to the
/// head output `[μ | log σ]`, given `dl_da = ∂L/∂a` from the critics (already divided
/// by B and signed: `−(1/B) ∂ min Q/∂a`).
pub(crate) fn actor_head_grad(
    head: &Tensor,
    eps: &Tensor,
    a: &Tensor,
    dl_da: &Tensor,
    alpha: f32,
) -> Tensor {
    let (b, ad) = (eps.rows(), eps.cols());
    let inv_b = 1.0 / b as f32;
    let mut g = Tensor::zeros(&[b, 2 * ad]);
    for i in 0..b {
        let h = head.row(i);
        for j in 0..ad {
            let raw_ls = h[ad + j];
            let ls = raw_ls.clamp(LOG_STD_MIN, LOG_STD_MAX);
            let sd = ls.exp();
            let e = eps.row(i)[j];
            let aj = a.row(i)[j];
            let du = dl_da.row(i)[j] * (1.0 - aj * aj) + alpha * inv_b * 2.0 * aj;
            let gr = g.row_mut(i);
            gr[j] = du;
            let in_range = (LOG_STD_MIN..=LOG_STD_MAX).contains(&raw_ls);
            gr[ad + j] = if in_range {
                du * sd * e - alpha * inv_b
            } else {
                0.0
            };
        }
    }
    g
}

impl Sac {
    fn train_step(&mut self, batch: &Batch, step: u64, rng: &mut KRng) -> Result<(), AcError> {
        let bt = BatchTensors::from_batch(batch)?;
        let (b, ad) = (bt.a.rows(), bt.a.cols());
        let alpha = self.alpha();

        // Temperature (eq. 18), from fresh samples of the current policy; α itself is used
        // at its value before this step for the critic and actor losses (SB3's order).
        let head = self.actor.forward(&bt.s)?;
        check_finite(&head, "SAC actor output", step)?;
        let eps = normal(&[b, ad], rng);
        let (a_pi, logp) = tanh_gaussian_sample(&head, &eps);
        if self.cfg.auto_alpha {
            let g = -(logp
                .data()
                .iter()
                .map(|l| l + self.target_entropy)
                .sum::<f32>()
                / b as f32);
            self.log_alpha.0.grad = Tensor::full(&[1], g);
            self.alpha_opt.step(&mut self.log_alpha)?;
        }

        // Critic target: y = r + disc (min Q′(s′, a′) − α log π(a′|s′)), a′ ~ π(·|s′).
        let head2 = self.actor.predict(&bt.s2)?;
        let eps2 = normal(&[b, ad], rng);
        let (a2, logp2) = tanh_gaussian_sample(&head2, &eps2);
        let [q1t, q2t] = on_both_critics(&mut self.critics_t, |c| c.predict(&bt.s2, &a2))?;
        let soft_v = q1t.minimum(&q2t)?.sub(&logp2.scale(alpha))?;
        let y = bt.r.add(&soft_v.mul(&bt.disc)?)?;
        check_finite(&y, "SAC target", step)?;

        // Critic step: MSE(Q1, y) + MSE(Q2, y); the two critics' passes may run on two cores.
        let [l1, l2] = on_both_critics(&mut self.critics, |c| {
            let l = loss::mse(&c.forward(&bt.s, &bt.a)?, &y)?;
            c.zero_grad();
            c.backward_params(&l.grad)?;
            Ok(l.value)
        })?;
        check_value(l1 + l2, "SAC critic loss", step)?;
        self.critic_opt.step(&mut self.critics[..])?;

        // Actor step: minimize mean(α log π(a|s) − min_i Q_i(s, a)), a reparameterized.
        let [p1, p2] = on_both_critics(&mut self.critics, |c| c.forward(&bt.s, &a_pi))?;
        let inv_b = -1.0 / b as f32;
        let g1 = Tensor::from_fn(&[b, 1], |i| {
            if p1.data()[i] <= p2.data()[i] {
                inv_b
            } else {
                0.0
            }
        });
        let g2 = Tensor::from_fn(&[b, 1], |i| {
            if p1.data()[i] <= p2.data()[i] {
                0.0
            } else {
                inv_b
            }
        });
        let [c1, c2] = &mut self.critics;
        let (d1, d2) = kestrel_nn::join2(|| c1.action_grad(&g1), || c2.action_grad(&g2));
        let mut dl_da = d1?;
        dl_da.add_assign(&d2?)?;
        let g_head = actor_head_grad(&head, &eps, &a_pi, &dl_da, alpha);
        self.actor.zero_grad();
        self.actor.backward_params(&g_head)?;
        self.actor_opt.step(&mut self.actor)?;

        self.updates += 1;
        if self.updates.is_multiple_of(self.cfg.target_update_interval) {
            soft_update(&mut self.critics_t[..], &self.critics[..], self.cfg.tau)?;
        }
        Ok(())
    }
}

// ---------------------------------------------------------------------------------------
// Acting
// ---------------------------------------------------------------------------------------

impl Learner for Sac {
    fn explore(&mut self, obs: &[f32], rng: &mut KRng) -> Result<Vec<f32>, AcError> {
        let h = self
            .actor
            .predict(&Tensor::from_slice(&[1, obs.len()], obs)?)?;
        let eps = normal(&[1, h.cols() / 2], rng);
        Ok(tanh_gaussian_sample(&h, &eps).0.into_vec())
    }

    fn greedy(&mut self, obs: &[f32]) -> Result<Vec<f32>, AcError> {
        let h = self
            .actor
            .predict(&Tensor::from_slice(&[1, obs.len()], obs)?)?;
        let ad = h.cols() / 2;
        Ok(h.data()[..ad].iter().map(|m| m.tanh()).collect())
    }

    fn update(
        &mut self,
        batch: &Batch,
        step: u64,
        rng: &mut KRng,
    ) -> Result<Option<Vec<f32>>, AcError> {
        self.train_step(batch, step, rng)?;
        Ok(None)
    }

    fn to_agent(&self, scaler: &ActionScaler) -> Agent {
        Agent::new(
            "sac",
            Policy::TanhGaussian(self.actor.clone()),
            scaler.clone(),
            NoiseConfig::None,
            self.critics[0].obs_dim(),
            self.cfg.off.actor_hidden.clone(),
            self.cfg.off.critic_hidden.clone(),
        )
    }

    fn state_parts(&mut self) -> Vec<Part<'_>> {
        vec![
            Part::Params("train.actor.".into(), &mut self.actor),
            Part::Params("train.critics.".into(), &mut self.critics),
            Part::Params("train.critics_t.".into(), &mut self.critics_t),
            Part::Params("train.".into(), &mut self.log_alpha),
            Part::Adam("train.actor_opt.".into(), &mut self.actor_opt),
            Part::Adam("train.critic_opt.".into(), &mut self.critic_opt),
            Part::Adam("train.alpha_opt.".into(), &mut self.alpha_opt),
            Part::Value("train.updates", &mut self.updates),
        ]
    }
}

/// SAC evaluates with the tanh of the mean.
fn setup(config: &SacConfig, dims: &EnvDims, seeds: SeedStream) -> Result<Setup, AcError> {
    let learner = Sac::new(config, dims.obs_dim, dims.act_dim(), seeds)?;
    Setup::uniform("sac", Box::new(learner), &config.off)
}

/// The link to the shared loop: [`crate::train`], [`crate::trainer`], [`crate::restore`]
/// and [`crate::resume`] build this algorithm from its config with `setup` (below).
impl<E: ContinuousEnv> BuildOffPolicy<E> for SacConfig {
    type Algorithm = ActorCritic<Self>;

    fn build(&self, env: &E, seeds: SeedStream) -> Result<ActorCritic<Self>, AcError> {
        ActorCritic::build(self, setup, env, seeds)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::agent::tanh_gaussian_log_prob;

    /// The twin critics on two cores (`Parallelism::Pair`) give bitwise the networks and the
    /// temperature of the sequential order.
    #[test]
    fn twin_critics_on_two_cores_equal_one_core_bitwise() {
        use crate::common::{param_bits, random_buffer};
        use kestrel_core::seed::rng_from_seed;
        use kestrel_nn::{Parallelism, set_parallelism};

        let (od, ad) = (4, 2);
        let mut cfg = SacConfig::default();
        cfg.off.batch_size = 16;
        cfg.off.actor_hidden = vec![8, 8];
        cfg.off.critic_hidden = vec![8, 8];
        let buf = random_buffer(120, od, ad, 8);
        let run = |par: Parallelism| {
            set_parallelism(par);
            let mut sac = Sac::new(&cfg, od, ad, SeedStream::new(2)).unwrap();
            let (mut rng, mut batch) = (rng_from_seed(9), Batch::new(16, od, ad));
            for step in 0..20 {
                buf.sample_into(&mut batch, &mut rng).unwrap();
                sac.train_step(&batch, step, &mut rng).unwrap();
            }
            set_parallelism(Parallelism::Sequential);
            [
                param_bits(&sac.actor),
                param_bits(&sac.critics[0]),
                param_bits(&sac.critics[1]),
                param_bits(&sac.critics_t[0]),
                vec![sac.alpha().to_bits()],
            ]
        };
        let one = run(Parallelism::Sequential);
        assert_eq!(one, run(Parallelism::Pair));
        let fresh = Sac::new(&cfg, od, ad, SeedStream::new(2)).unwrap();
        assert_ne!(
            one[2],
            param_bits(&fresh.critics[1]),
            "the critic did not move"
        );
    }

    /// The analytic head gradient of L = (1/B) Σ_i [α log π(a_i) + c·a_i] (a linear "critic"
    /// term with dL/da = c/B) against central finite differences of L in [μ | log σ].
    #[test]
    fn actor_head_gradient_matches_finite_differences() {
        let (b, ad) = (3, 2);
        let head = Tensor::from_slice(
            &[b, 2 * ad],
            &[
                0.3, -0.5, -0.2, 0.1, 1.0, 0.2, -1.0, -0.4, -0.7, 0.0, 0.5, 0.3,
            ],
        )
        .unwrap();
        let eps = Tensor::from_slice(&[b, ad], &[0.5, -1.2, 0.3, 0.8, -0.1, 1.5]).unwrap();
        let c = [0.7f32, -1.3];
        let alpha = 0.37;
        let loss_of = |h: &Tensor| -> f64 {
            let (a, logp) = tanh_gaussian_sample(h, &eps);
            let mut l = 0.0f64;
            for i in 0..b {
                l += f64::from(alpha * logp.data()[i]);
                for j in 0..ad {
                    l += f64::from(c[j] * a.row(i)[j]);
                }
            }
            l / b as f64
        };
        let (a, _) = tanh_gaussian_sample(&head, &eps);
        let dl_da = Tensor::from_fn(&[b, ad], |k| c[k % ad] / b as f32);
        let g = actor_head_grad(&head, &eps, &a, &dl_da, alpha);
        let h = 1e-3f32;
        for k in 0..head.len() {
            let mut hp = head.clone();
            hp.data_mut()[k] += h;
            let mut hm = head.clone();
            hm.data_mut()[k] -= h;
            let fd = (loss_of(&hp) - loss_of(&hm)) / f64::from(2.0 * h);
            assert!(
                (fd - f64::from(g.data()[k])).abs() < 2e-3,
                "k {k}: fd {fd} vs {}",
                g.data()[k]
            );
        }
        // Sanity: the per-element log-prob is what the sample sums.
        let (_, logp) = tanh_gaussian_sample(&head, &eps);
        let u0 = 0.3 + (-0.2f32).exp() * 0.5;
        let u1 = -0.5 + 0.1f32.exp() * -1.2;
        let want = tanh_gaussian_log_prob(0.3, -0.2, u0) + tanh_gaussian_log_prob(-0.5, 0.1, u1);
        assert!((logp.data()[0] - want).abs() < 1e-5);
    }
}
