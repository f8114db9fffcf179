//! Proximal Policy Optimization (Schulman, Wolski, Dhariwal, Radford and Klimov 2017),
//! with the implementation details of Stable-Baselines3's `PPO`.
//!
//! Reads top to bottom: config (`Default` = SB3's; the named presets are in
//! [`mod@crate::presets`]) -> networks -> ALGO LOGIC (the clipped surrogate, eq. 7 of
//! the paper; the value loss; the entropy bonus; the combined objective, eq. 9) -> the
//! training loop. The loop itself (rollouts, evaluation, checkpoints, exact resume) is
//! shared with TRPO in [`mod@crate::trainer`]; this file supplies PPO's [`Algorithm`] impl:
//! Adam over both networks, the learning-rate schedule, and [`ppo_update`].

use kestrel_core::{KRng, config};
use kestrel_nn::{Adam, AdamConfig, Parameters, Tensor, clip_grad_norm};
use rand::seq::SliceRandom;
use serde::{Deserialize, Serialize};

use crate::error::{Result, ensure};
use crate::gae::gae;
use crate::policy::ActorCritic;
use crate::rollout::{Rollout, finite, gather};
use crate::trainer::{Algorithm, RolloutConfig};

/// A learning-rate schedule over the training budget.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[non_exhaustive]
#[serde(deny_unknown_fields)]
pub enum LrSchedule {
    /// The same learning rate throughout.
    Constant,
    /// `lr · progress_remaining`, falling linearly to 0 (rl-zoo's `lin_<lr>`).
    Linear,
}

/// PPO hyper-parameters. `Default` is SB3's `PPO` ("(SB3)"); values marked "(ours)" are
/// choices of this crate. The named presets (`corridor`, `cartpole`, `pendulum`) are in
/// [`mod@crate::presets`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[non_exhaustive]
#[serde(deny_unknown_fields)]
pub struct PpoConfig {
    /// The settings shared with TRPO: env copies, rollout length, γ, GAE λ, observation
    /// normalization, networks (all SB3's by default).
    pub rollout: RolloutConfig,
    /// Minibatch size (SB3: 64).
    pub batch_size: usize,
    /// Passes over each rollout (SB3: 10).
    pub n_epochs: usize,
    /// Adam learning rate (SB3: 3e-4).
    pub learning_rate: f32,
    /// Learning-rate schedule (SB3: constant).
    pub lr_schedule: LrSchedule,
    /// Clip range ε of the surrogate (paper, SB3: 0.2).
    pub clip_range: f32,
    /// Clip range of the value prediction around the old value; `None` = no clipping (SB3).
    pub clip_range_vf: Option<f32>,
    /// Normalize advantages per minibatch (SB3: true).
    pub normalize_advantage: bool,
    /// Entropy coefficient c2 (SB3: 0).
    pub ent_coef: f32,
    /// Value-loss coefficient c1 (SB3: 0.5).
    pub vf_coef: f32,
    /// Global gradient-norm clip (SB3: 0.5).
    pub max_grad_norm: f32,
    /// Stop the epochs of an update early when the approximate KL exceeds 1.5× this
    /// (SB3: None).
    pub target_kl: Option<f32>,
}

impl Default for PpoConfig {
    fn default() -> Self {
        Self {
            rollout: RolloutConfig::default(),
            batch_size: 64,
            n_epochs: 10,
            learning_rate: 3e-4,
            lr_schedule: LrSchedule::Constant,
            clip_range: 0.2,
            clip_range_vf: None,
            normalize_advantage: true,
            ent_coef: 0.0,
            vf_coef: 0.5,
            max_grad_norm: 0.5,
            target_kl: None,
        }
    }
}

impl PpoConfig {
    /// Checks every field, naming the first one out of range.
    pub fn validate(&self) -> Result<()> {
        self.rollout.validate()?;
        // kestrel-core's rules, as every learner of every family applies them.
        config::at_least("batch_size", self.batch_size, 1)?;
        config::at_least("n_epochs", self.n_epochs, 1)?;
        config::positive("learning_rate", self.learning_rate)?;
        ensure(
            self.clip_range > 0.0 && self.clip_range.is_finite(),
            "clip_range",
            self.clip_range,
            "positive",
        )?;
        if let Some(c) = self.clip_range_vf {
            ensure(c > 0.0 && c.is_finite(), "clip_range_vf", c, "positive")?;
        }
        ensure(
            self.ent_coef.is_finite(),
            "ent_coef",
            self.ent_coef,
            "finite",
        )?;
        ensure(
            self.vf_coef.is_finite() && self.vf_coef >= 0.0,
            "vf_coef",
            self.vf_coef,
            "finite and >= 0",
        )?;
        ensure(
            self.max_grad_norm > 0.0,
            "max_grad_norm",
            self.max_grad_norm,
            "positive",
        )?;
        if let Some(k) = self.target_kl {
            ensure(k > 0.0, "target_kl", k, "positive")?;
        }
        Ok(())
    }
}

// ---------------------------------------------------------------------------------------
// ALGO LOGIC
// ---------------------------------------------------------------------------------------

/// The clipped surrogate loss (eq. 7, negated for minimization) over a minibatch:
/// `L = −(1/B) Σ min(r_i Â_i, clip(r_i, 1−ε, 1+ε) Â_i)` with `r_i = exp(log π − log π_old)`.
/// Returns `(L, ∂L/∂log π_i, clip fraction)`. Where the clipped term is the minimum and
/// `r_i` is outside `[1−ε, 1+ε]`, the term is constant and its gradient is exactly zero.
pub fn clipped_surrogate(
    log_probs: &[f32],
    old_log_probs: &[f32],
    advantages: &[f32],
    clip: f32,
) -> (f32, Vec<f32>, f32) {
    let b = log_probs.len().max(1) as f32;
    let mut loss = 0.0f32;
    let mut clipped = 0usize;
    let grads = log_probs
        .iter()
        .zip(old_log_probs)
        .zip(advantages)
        .map(|((&lp, &old), &a)| {
            let r = (lp - old).exp();
            let unclipped = r * a;
            let rc = r.clamp(1.0 - clip, 1.0 + clip);
            let clipped_term = rc * a;
            if (r - 1.0).abs() > clip {
                clipped += 1;
            }
            if unclipped <= clipped_term {
                loss -= unclipped;
                -unclipped / b // d(r a)/d log π = r a
            } else {
                loss -= clipped_term;
                // min is the clipped term: its gradient is r a inside the range, 0 outside.
                if (1.0 - clip..=1.0 + clip).contains(&r) {
                    -unclipped / b
                } else {
                    0.0
                }
            }
        })
        .collect();
    (loss / b, grads, clipped as f32 / b)
}

/// Statistics of one PPO update.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize)]
pub struct PpoStats {
    /// Mean clipped-surrogate loss of the last epoch.
    pub policy_loss: f32,
    /// Mean value loss of the last epoch.
    pub value_loss: f32,
    /// Mean entropy of the last epoch.
    pub entropy: f32,
    /// Mean approximate KL `E[(r − 1) − log r]` of the last epoch.
    pub approx_kl: f32,
    /// Fraction of samples whose ratio was clipped, last epoch.
    pub clip_fraction: f32,
    /// Epochs run (fewer than `n_epochs` if `target_kl` stopped them).
    pub epochs: usize,
}

/// Normalizes advantages to zero mean and unit (unbiased, as `torch.std`) std.
pub(crate) fn normalize(adv: &mut [f32]) {
    if adv.len() < 2 {
        return;
    }
    let n = adv.len() as f64;
    let m = adv.iter().map(|&a| f64::from(a)).sum::<f64>() / n;
    let var = adv.iter().map(|&a| (f64::from(a) - m).powi(2)).sum::<f64>() / (n - 1.0);
    let s = var.sqrt() + 1e-8;
    for a in adv {
        *a = ((f64::from(*a) - m) / s) as f32;
    }
}

/// One PPO update (all epochs over one rollout). `step` is only used to name the step in
/// a non-finite error.
pub fn ppo_update(
    config: &PpoConfig,
    model: &mut ActorCritic,
    adam: &mut Adam,
    rollout: &Rollout,
    rng: &mut impl rand::Rng,
    step: u64,
) -> Result<PpoStats> {
    let g = gae(
        &rollout.view(),
        config.rollout.gamma,
        config.rollout.gae_lambda,
    )?;
    let head = model.pi.head;
    let len = rollout.len();
    let mut idx: Vec<usize> = (0..len).collect();
    let mut stats = PpoStats::default();
    for epoch in 0..config.n_epochs {
        idx.shuffle(rng);
        let (mut pl, mut vl, mut en, mut kl, mut cf, mut nb) = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0);
        for mb in idx.chunks(config.batch_size) {
            let b = mb.len();
            let obs = rollout.obs_rows(mb)?;
            let acts = rollout.action_rows(mb);
            let old_lp = gather(&rollout.log_probs, mb);
            let old_v = gather(&rollout.values, mb);
            let ret = gather(&g.returns, mb);
            let mut adv = gather(&g.advantages, mb);
            if config.normalize_advantage {
                normalize(&mut adv);
            }
            // Policy: clipped surrogate (eq. 7) and entropy bonus.
            let out = model.pi.net.forward(&obs)?;
            let ls = model.pi.log_std.value.data().to_vec();
            let lp = head.log_prob(&out, &ls, &acts);
            let ent = head.entropy(&out, &ls);
            let (policy_loss, g_lp, clip_frac) =
                clipped_surrogate(&lp, &old_lp, &adv, config.clip_range);
            let ent_mean = ent.iter().sum::<f32>() / b as f32;
            // loss term ent_coef * (−mean H): ∂/∂H_i = −ent_coef / B.
            let g_h = vec![-config.ent_coef / b as f32; b];
            let (d_out, d_ls) = head.backward(&out, &ls, &acts, &g_lp, &g_h);
            // Value: (optionally clipped) MSE to the λ-returns, times vf_coef.
            let v = model.vf.forward(&obs)?;
            let mut d_v = Tensor::zeros(v.shape());
            let mut value_loss = 0.0f32;
            for i in 0..b {
                let raw = v.data()[i];
                let (pred, pass) = match config.clip_range_vf {
                    Some(c) => {
                        let dv = raw - old_v[i];
                        (old_v[i] + dv.clamp(-c, c), dv.abs() <= c)
                    }
                    None => (raw, true),
                };
                let e = pred - ret[i];
                value_loss += e * e / b as f32;
                d_v.data_mut()[i] = if pass {
                    config.vf_coef * 2.0 * e / b as f32
                } else {
                    0.0
                };
            }
            let loss = policy_loss - config.ent_coef * ent_mean + config.vf_coef * value_loss;
            finite("PPO loss", step, f64::from(loss))?;
            // Gradient step on the combined objective (eq. 9), globally clipped.
            model.zero_grad();
            model.pi.net.backward_params(&d_out)?;
            for (gr, d) in model.pi.log_std.grad.data_mut().iter_mut().zip(&d_ls) {
                *gr += d;
            }
            model.vf.backward_params(&d_v)?;
            let norm = clip_grad_norm(model, config.max_grad_norm)?;
            finite("PPO gradient norm", step, f64::from(norm))?;
            adam.step(model)?;
            let approx_kl: f32 = lp
                .iter()
                .zip(&old_lp)
                .map(|(&l, &o)| {
                    let lr = l - o;
                    lr.exp() - 1.0 - lr
                })
                .sum::<f32>()
                / b as f32;
            pl += policy_loss;
            vl += value_loss;
            en += ent_mean;
            kl += approx_kl;
            cf += clip_frac;
            nb += 1.0;
        }
        stats = PpoStats {
            policy_loss: pl / nb,
            value_loss: vl / nb,
            entropy: en / nb,
            approx_kl: kl / nb,
            clip_fraction: cf / nb,
            epochs: epoch + 1,
        };
        if let Some(t) = config.target_kl
            && stats.approx_kl > 1.5 * t
        {
            break;
        }
    }
    Ok(stats)
}

// ---------------------------------------------------------------------------------------
// Training loop (shared with the other learner: crate::trainer)
// ---------------------------------------------------------------------------------------

impl Algorithm for PpoConfig {
    const NAME: &'static str = "ppo";

    fn validate(&self) -> Result<()> {
        PpoConfig::validate(self)
    }

    fn rollout(&self) -> &RolloutConfig {
        &self.rollout
    }

    fn optimizer(&self, model: &ActorCritic) -> Result<Adam> {
        Ok(Adam::new(AdamConfig::with_lr(self.learning_rate), model)?)
    }
    fn before_rollout(&self, adam: &mut Adam, progress_remaining: f64) -> Result<()> {
        let lr = match self.lr_schedule {
            LrSchedule::Constant => self.learning_rate,
            LrSchedule::Linear => (f64::from(self.learning_rate) * progress_remaining) as f32,
        };
        Ok(adam.set_lr(lr.max(0.0))?)
    }

    fn update(
        &self,
        model: &mut ActorCritic,
        adam: &mut Adam,
        rollout: &Rollout,
        rng: &mut KRng,
        step: u64,
    ) -> Result<()> {
        ppo_update(self, model, adam, rollout, rng, step).map(|_| ())
    }
}
