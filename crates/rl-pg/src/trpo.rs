//! Trust Region Policy Optimization (Schulman, Levine, Moritz, Jordan and Abbeel 2015),
//! with the implementation details of sb3-contrib's `TRPO`.
//!
//! Reads top to bottom: config (`Default` = sb3-contrib's; the named presets are in
//! [`mod@crate::presets`]) -> networks -> ALGO LOGIC (surrogate gradient, the
//! Fisher-vector product from a JVP and a VJP, conjugate gradient, the step scaled to the
//! trust region, the backtracking line search, the value regression) -> the training loop
//! (shared with PPO in [`mod@crate::trainer`]; TRPO's [`Algorithm`] impl owns an Adam over the
//! value network only and calls [`trpo_update`]).
//!
//! The problem (eq. 14 of the paper): maximize `L(θ) = E[π_θ(a|s)/π_old(a|s) · Â]` subject
//! to `E_s[KL(π_old(·|s) ‖ π_θ(·|s))] ≤ δ`. With `g = ∇L` and `F` the Fisher matrix (the
//! Hessian of the mean KL at `θ_old`), the step is `β s` with `s = F⁻¹ g` found by
//! conjugate gradient (Appendix C) and `β = sqrt(2δ / sᵀFs)`, then shrunk by a line search
//! until the surrogate improves and the KL constraint holds.

use kestrel_core::{KRng, config};
use kestrel_nn::{Adam, AdamConfig, Parameters, Tensor};
use rand::seq::SliceRandom;
use serde::{Deserialize, Serialize};

use crate::error::{PgError, Result, ensure};
use crate::gae::gae;
use crate::policy::{ActorCritic, Policy};
use crate::ppo::normalize;
use crate::rollout::{Rollout, finite, gather};
use crate::trainer::{Algorithm, RolloutConfig};

/// TRPO hyper-parameters. `Default` is sb3-contrib's `TRPO` ("(SB3)"); the paper's values
/// are marked "(paper)".
/// The named presets (`corridor`, `cartpole`) are in [`mod@crate::presets`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[non_exhaustive]
#[serde(deny_unknown_fields)]
pub struct TrpoConfig {
    /// The settings shared with PPO: env copies, rollout length, γ, GAE λ, observation
    /// normalization, networks (all sb3-contrib's by default).
    pub rollout: RolloutConfig,
    /// Minibatch size of the value regression (SB3: 128).
    pub batch_size: usize,
    /// Adam learning rate of the value function (SB3: 1e-3).
    pub learning_rate: f32,
    /// Epochs of value regression per rollout (SB3: 10).
    pub n_critic_updates: usize,
    /// Max mean KL δ of a step (paper, SB3: 0.01).
    pub target_kl: f32,
    /// Conjugate-gradient iterations (SB3: 15; paper: 10).
    pub cg_max_steps: usize,
    /// Damping added to the Fisher matrix (SB3: 0.1).
    pub cg_damping: f32,
    /// Line-search shrink factor (SB3: 0.8).
    pub line_search_shrinking_factor: f32,
    /// Line-search steps (SB3: 10).
    pub line_search_max_iter: usize,
    /// Normalize advantages over the rollout (SB3: true).
    pub normalize_advantage: bool,
}

impl Default for TrpoConfig {
    fn default() -> Self {
        Self {
            rollout: RolloutConfig::default(),
            batch_size: 128,
            learning_rate: 1e-3,
            n_critic_updates: 10,
            target_kl: 0.01,
            cg_max_steps: 15,
            cg_damping: 0.1,
            line_search_shrinking_factor: 0.8,
            line_search_max_iter: 10,
            normalize_advantage: true,
        }
    }
}

impl TrpoConfig {
    /// Checks every field, naming the first one out of range.
    pub fn validate(&self) -> Result<()> {
        self.rollout.validate()?;
        // kestrel-core's rules, as every learner of every family applies them.
        config::at_least("batch_size", self.batch_size, 1)?;
        config::positive("learning_rate", self.learning_rate)?;
        ensure(
            self.target_kl > 0.0 && self.target_kl.is_finite(),
            "target_kl",
            self.target_kl,
            "positive",
        )?;
        ensure(
            self.cg_max_steps > 0,
            "cg_max_steps",
            self.cg_max_steps,
            "positive",
        )?;
        ensure(
            self.cg_damping >= 0.0 && self.cg_damping.is_finite(),
            "cg_damping",
            self.cg_damping,
            ">= 0",
        )?;
        ensure(
            self.line_search_shrinking_factor > 0.0 && self.line_search_shrinking_factor < 1.0,
            "line_search_shrinking_factor",
            self.line_search_shrinking_factor,
            "in (0, 1)",
        )?;
        ensure(
            self.line_search_max_iter > 0,
            "line_search_max_iter",
            self.line_search_max_iter,
            "positive",
        )?;
        Ok(())
    }
}

// ---------------------------------------------------------------------------------------
// ALGO LOGIC
// ---------------------------------------------------------------------------------------

/// Conjugate gradient (Appendix C; Nocedal and Wright Alg. 5.2) for `A x = b` with `A`
/// symmetric positive definite given as a product `avp(v) = A v`. Runs at most `iters`
/// iterations, stopping when the squared residual falls below `1e-10`. Dot products in f64.
pub fn conjugate_gradient(
    mut avp: impl FnMut(&[f32]) -> Result<Vec<f32>>,
    b: &[f32],
    iters: usize,
) -> Result<Vec<f32>> {
    let n = b.len();
    let dot = |x: &[f32], y: &[f32]| -> f64 {
        x.iter()
            .zip(y)
            .map(|(&a, &c)| f64::from(a) * f64::from(c))
            .sum()
    };
    let mut x = vec![0.0f32; n];
    let mut r = b.to_vec();
    let mut p = b.to_vec();
    let mut rr = dot(&r, &r);
    for _ in 0..iters {
        if rr < 1e-10 {
            break;
        }
        let ap = avp(&p)?;
        if ap.len() != n {
            return Err(PgError::Length {
                what: "conjugate gradient product",
                expected: n,
                got: ap.len(),
            });
        }
        let pap = dot(&p, &ap);
        if pap <= 0.0 || !pap.is_finite() {
            break;
        }
        let alpha = rr / pap;
        for i in 0..n {
            x[i] += (alpha * f64::from(p[i])) as f32;
            r[i] -= (alpha * f64::from(ap[i])) as f32;
        }
        let rr_new = dot(&r, &r);
        let beta = rr_new / rr;
        for i in 0..n {
            p[i] = (f64::from(r[i]) + beta * f64::from(p[i])) as f32;
        }
        rr = rr_new;
    }
    Ok(x)
}

/// The Fisher-vector product of the mean KL over a batch, `F v = (1/B) Σ_s J_sᵀ M_s J_s v`,
/// at the policy's current parameters, for `v` in [`Parameters::flat_params`] order of
/// [`Policy`] (network parameters, then `log σ`). `J_s v` is kestrel-nn's forward-mode JVP,
/// `M_s` the head's Fisher in output space, and `Jᵀ(·)` the network's backward pass (a
/// VJP); the `log σ` block is `2 I`. No damping is added here.
///
/// For image + vector observations the JVP runs through the whole multi-input net
/// ([`PgNet::jvp`](crate::PgNet::jvp): kestrel-nn's JVP covers Conv2d and Flatten as well
/// as Linear and the activations), so the product is the exact Fisher of every policy
/// parameter, CNN trunk included; no frozen trunk or Gauss-Newton substitute is needed.
/// `tests/multi_input.rs` checks it against a Fisher assembled from the Jacobian's rows.
///
/// `out` must be the policy's outputs on `obs`; the policy's forward cache is overwritten.
pub fn fisher_vector_product(
    policy: &mut Policy,
    obs: &Tensor,
    out: &Tensor,
    v: &[f32],
) -> Result<Vec<f32>> {
    let n_net = policy.net.num_params();
    let n_all = policy.num_params();
    if v.len() != n_all {
        return Err(PgError::Length {
            what: "Fisher-vector product tangent",
            expected: n_all,
            got: v.len(),
        });
    }
    let b = obs.rows().max(1) as f32;
    let (_, j_v) = policy.net.jvp(obs, &v[..n_net])?;
    let mut m = policy
        .head
        .fisher_out(out, policy.log_std.value.data(), &j_v);
    m.scale_inplace(1.0 / b);
    policy.net.forward(obs)?;
    policy.net.zero_grad();
    policy.net.backward_params(&m)?;
    let mut r = policy.net.flat_grads();
    r.extend(v[n_net..].iter().map(|&x| 2.0 * x));
    policy.net.zero_grad();
    Ok(r)
}

/// Statistics of one TRPO update.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize)]
pub struct TrpoStats {
    /// Surrogate objective before the step (0 at `θ_old` with normalized advantages).
    pub surrogate_before: f32,
    /// Surrogate objective after the step.
    pub surrogate_after: f32,
    /// Mean KL of the accepted step (0 if none was accepted).
    pub kl: f32,
    /// Line-search steps tried (1 = the full step was accepted).
    pub line_search_steps: usize,
    /// True if a step was accepted.
    pub accepted: bool,
    /// Mean value loss of the last regression epoch.
    pub value_loss: f32,
}

/// Surrogate `L = mean(exp(log π − log π_old) Â)` and mean KL(old ‖ new) of `policy` on the
/// batch (no caches touched).
fn surrogate_and_kl(
    policy: &mut Policy,
    obs: &Tensor,
    acts: &[f32],
    old_out: &Tensor,
    old_ls: &[f32],
    old_lp: &[f32],
    adv: &[f32],
) -> Result<(f32, f32)> {
    let out = policy.net.predict(obs)?;
    let ls = policy.log_std.value.data();
    let lp = policy.head.log_prob(&out, ls, acts);
    let b = adv.len().max(1) as f32;
    let surr = lp
        .iter()
        .zip(old_lp)
        .zip(adv)
        .map(|((&l, &o), &a)| (l - o).exp() * a)
        .sum::<f32>()
        / b;
    let kl = policy
        .head
        .kl(old_out, old_ls, &out, ls)
        .iter()
        .sum::<f32>()
        / b;
    Ok((surr, kl))
}

/// One TRPO policy step on a batch (`obs`, stored actions, advantages): the natural
/// gradient by CG, scaled to the trust region, and the backtracking line search. The
/// policy is left at `θ_old` if no step is accepted.
pub fn trpo_policy_step(
    config: &TrpoConfig,
    policy: &mut Policy,
    obs: &Tensor,
    acts: &[f32],
    adv: &[f32],
) -> Result<TrpoStats> {
    let head = policy.head;
    let b = adv.len().max(1) as f32;
    // π_old: outputs, log σ, log-probs.
    let old_out = policy.net.forward(obs)?;
    let old_ls = policy.log_std.value.data().to_vec();
    let old_lp = head.log_prob(&old_out, &old_ls, acts);
    // g = ∇θ L at θ_old; there the ratio is 1, so ∂L/∂log π_i = Â_i / B.
    let g_lp: Vec<f32> = adv.iter().map(|&a| a / b).collect();
    let (d_out, d_ls) = head.backward(&old_out, &old_ls, acts, &g_lp, &vec![0.0; adv.len()]);
    policy.zero_grad();
    policy.net.backward_params(&d_out)?;
    let mut g = policy.net.flat_grads();
    g.extend_from_slice(&d_ls);
    policy.zero_grad();
    let damping = config.cg_damping;
    let mut fvp = |v: &[f32]| -> Result<Vec<f32>> {
        let mut r = fisher_vector_product(policy, obs, &old_out, v)?;
        for (ri, &vi) in r.iter_mut().zip(v) {
            *ri += damping * vi;
        }
        Ok(r)
    };
    let s = conjugate_gradient(&mut fvp, &g, config.cg_max_steps)?;
    let fs = fvp(&s)?;
    let sfs: f64 = s
        .iter()
        .zip(&fs)
        .map(|(&a, &c)| f64::from(a) * f64::from(c))
        .sum();
    let theta0 = policy.flat_params();
    let (surr0, _) = surrogate_and_kl(policy, obs, acts, &old_out, &old_ls, &old_lp, adv)?;
    let mut stats = TrpoStats {
        surrogate_before: surr0,
        surrogate_after: surr0,
        ..TrpoStats::default()
    };
    if !(sfs.is_finite() && sfs > 0.0) {
        return Ok(stats);
    }
    // β = sqrt(2δ / sᵀFs): the largest step whose quadratic KL model equals δ.
    let beta = (2.0 * f64::from(config.target_kl) / sfs).sqrt();
    let mut frac = 1.0f64;
    let mut cand = vec![0.0f32; theta0.len()];
    for k in 0..config.line_search_max_iter {
        for i in 0..cand.len() {
            cand[i] = theta0[i] + (frac * beta * f64::from(s[i])) as f32;
        }
        policy.set_flat_params(&cand)?;
        let (surr, kl) = surrogate_and_kl(policy, obs, acts, &old_out, &old_ls, &old_lp, adv)?;
        stats.line_search_steps = k + 1;
        if kl.is_finite() && kl <= config.target_kl && surr > surr0 {
            stats.accepted = true;
            stats.kl = kl;
            stats.surrogate_after = surr;
            return Ok(stats);
        }
        frac *= f64::from(config.line_search_shrinking_factor);
    }
    policy.set_flat_params(&theta0)?;
    Ok(stats)
}

/// One TRPO update over a rollout: GAE, the policy step, then `n_critic_updates` epochs of
/// minibatch regression of `V` on the λ-returns.
pub fn trpo_update(
    config: &TrpoConfig,
    model: &mut ActorCritic,
    vf_adam: &mut Adam,
    rollout: &Rollout,
    rng: &mut impl rand::Rng,
    step: u64,
) -> Result<TrpoStats> {
    let g = gae(
        &rollout.view(),
        config.rollout.gamma,
        config.rollout.gae_lambda,
    )?;
    let len = rollout.len();
    let all: Vec<usize> = (0..len).collect();
    let obs = rollout.obs_rows(&all)?;
    let mut adv = g.advantages.clone();
    if config.normalize_advantage {
        normalize(&mut adv);
    }
    let mut stats = trpo_policy_step(config, &mut model.pi, &obs, &rollout.actions, &adv)?;
    finite("TRPO surrogate", step, f64::from(stats.surrogate_after))?;
    let mut idx = all;
    for _ in 0..config.n_critic_updates {
        idx.shuffle(rng);
        let (mut vl, mut nb) = (0.0f32, 0.0f32);
        for mb in idx.chunks(config.batch_size) {
            let x = rollout.obs_rows(mb)?;
            let ret = gather(&g.returns, mb);
            let v = model.vf.forward(&x)?;
            let bsz = mb.len() as f32;
            let mut d = Tensor::zeros(v.shape());
            let mut l = 0.0;
            for i in 0..mb.len() {
                let e = v.data()[i] - ret[i];
                l += e * e / bsz;
                d.data_mut()[i] = 2.0 * e / bsz;
            }
            finite("TRPO value loss", step, f64::from(l))?;
            model.vf.zero_grad();
            model.vf.backward_params(&d)?;
            vf_adam.step(&mut model.vf)?;
            vl += l;
            nb += 1.0;
        }
        stats.value_loss = vl / nb.max(1.0);
    }
    Ok(stats)
}

// ---------------------------------------------------------------------------------------
// Training loop (shared with the other learner: crate::trainer)
// ---------------------------------------------------------------------------------------

impl Algorithm for TrpoConfig {
    const NAME: &'static str = "trpo";

    fn validate(&self) -> Result<()> {
        TrpoConfig::validate(self)
    }

    fn rollout(&self) -> &RolloutConfig {
        &self.rollout
    }

    fn optimizer(&self, model: &ActorCritic) -> Result<Adam> {
        Ok(Adam::new(
            AdamConfig::with_lr(self.learning_rate),
            &model.vf,
        )?)
    }

    fn update(
        &self,
        model: &mut ActorCritic,
        adam: &mut Adam,
        rollout: &Rollout,
        rng: &mut KRng,
        step: u64,
    ) -> Result<()> {
        trpo_update(self, model, adam, rollout, rng, step).map(|_| ())
    }
}
