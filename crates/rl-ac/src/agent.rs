//! [`Agent`]: a trained policy with its action scaler, as every `train` function returns it;
//! `act` explores, `predict` is greedy; `save` / `load` use safetensors weights with JSON
//! metadata, written atomically.
//!
//! Also the policy heads the learners share: the deterministic `tanh` actor and the
//! tanh-squashed Gaussian of SAC (with its log-probability, Haarnoja et al. 2018, eq. 21).

use std::path::Path;

use kestrel_core::KRng;
use kestrel_core::harness::atomic_write;
use kestrel_nn::{Checkpoint, Sequential, Tensor};
use rand::Rng;
use rand_distr::StandardNormal;

use crate::common::{AcError, ActionScaler, Critic, Noise, NoiseConfig, actor_mlp, head_mlp};

/// SAC's bounds on log σ (Stable-Baselines3: `LOG_STD_MIN = -20`, `LOG_STD_MAX = 2`).
pub const LOG_STD_MIN: f32 = -20.0;
/// Upper bound on log σ.
pub const LOG_STD_MAX: f32 = 2.0;

const HALF_LN_2PI: f32 = 0.918_938_5;

/// `ln(1 − tanh²u)`, computed stably as `2 (ln 2 − u − softplus(−2u))`.
pub fn log_one_minus_tanh_sq(u: f32) -> f32 {
    let x = -2.0 * u;
    let softplus = x.max(0.0) + (-x.abs()).exp().ln_1p();
    2.0 * (std::f32::consts::LN_2 - u - softplus)
}

/// Log-density of one element of a tanh-squashed Gaussian at `a = tanh(u)`, given the
/// pre-squash sample `u`: `ln N(u; μ, σ²) − ln(1 − tanh²u)` (Haarnoja et al. 2018, eq. 21).
pub fn tanh_gaussian_log_prob(mean: f32, log_std: f32, u: f32) -> f32 {
    let z = (u - mean) / log_std.exp();
    -0.5 * z * z - log_std - HALF_LN_2PI - log_one_minus_tanh_sq(u)
}

/// A tanh-Gaussian sample from the head output `[mean | log σ]` (`[b, 2·act]`) and the
/// standard-normal draw `eps` (`[b, act]`): returns `a = tanh(μ + σε)` and `log π(a|s)`
/// (`[b, 1]`, summed over the elements).
pub fn tanh_gaussian_sample(head: &Tensor, eps: &Tensor) -> (Tensor, Tensor) {
    let (b, ad) = (eps.rows(), eps.cols());
    let mut a = Tensor::zeros(&[b, ad]);
    let mut logp = Tensor::zeros(&[b, 1]);
    for i in 0..b {
        let h = head.row(i);
        let mut lp = 0.0;
        for j in 0..ad {
            let ls = h[ad + j].clamp(LOG_STD_MIN, LOG_STD_MAX);
            let u = h[j] + ls.exp() * eps.row(i)[j];
            a.row_mut(i)[j] = u.tanh();
            lp += tanh_gaussian_log_prob(h[j], ls, u);
        }
        logp.row_mut(i)[0] = lp;
    }
    (a, logp)
}

/// The policy network(s) of an agent.
#[derive(Debug, Clone, PartialEq)]
#[non_exhaustive]
pub enum Policy {
    /// A deterministic actor with `tanh` output (DDPG, TD3, I-TD3, ETGL-DDPG).
    Deterministic(Sequential),
    /// A head with outputs `[mean | log σ]`, squashed by `tanh` (SAC).
    TanhGaussian(Sequential),
    /// SD3's two actors; each state takes the action of the actor whose own critic
    /// values it higher (Pan et al. 2020, the authors' `select_action`).
    DoubleActor {
        /// The two actors.
        actors: Box<[Sequential; 2]>,
        /// Their critics.
        critics: Box<[Critic; 2]>,
    },
}

fn row(obs: &[f32]) -> Result<Tensor, AcError> {
    Ok(Tensor::from_slice(&[1, obs.len()], obs)?)
}

/// Greedy action in `[-1, 1]` of a policy.
pub(crate) fn greedy_unit(policy: &mut Policy, obs: &[f32]) -> Result<Vec<f32>, AcError> {
    let x = row(obs)?;
    match policy {
        Policy::Deterministic(net) => Ok(net.predict(&x)?.into_vec()),
        Policy::TanhGaussian(net) => {
            let h = net.predict(&x)?;
            let ad = h.cols() / 2;
            Ok(h.data()[..ad].iter().map(|m| m.tanh()).collect())
        }
        Policy::DoubleActor { actors, critics } => {
            let a1 = actors[0].predict(&x)?;
            let a2 = actors[1].predict(&x)?;
            let q1 = critics[0].predict(&x, &a1)?.data()[0];
            let q2 = critics[1].predict(&x, &a2)?.data()[0];
            Ok(if q1 >= q2 { a1 } else { a2 }.into_vec())
        }
    }
}

/// A trained agent: policy, action scaler and exploration noise.
#[derive(Debug, Clone, PartialEq)]
pub struct Agent {
    algo: String,
    policy: Policy,
    scaler: ActionScaler,
    noise: Noise,
    obs_dim: usize,
    hidden: Vec<usize>,
    critic_hidden: Vec<usize>,
}

impl Agent {
    /// An agent from its parts. `hidden` / `critic_hidden` are the hidden sizes the
    /// networks were built with (stored in checkpoints to rebuild them).
    pub fn new(
        algo: &str,
        policy: Policy,
        scaler: ActionScaler,
        noise: NoiseConfig,
        obs_dim: usize,
        hidden: Vec<usize>,
        critic_hidden: Vec<usize>,
    ) -> Self {
        let noise = Noise::new(noise, scaler.dim());
        Self {
            algo: algo.to_string(),
            policy,
            scaler,
            noise,
            obs_dim,
            hidden,
            critic_hidden,
        }
    }

    /// The algorithm that trained it (`"td3"`, `"sac"`, ...).
    pub fn algo(&self) -> &str {
        &self.algo
    }

    /// The policy networks.
    pub fn policy(&self) -> &Policy {
        &self.policy
    }

    /// The action scaler.
    pub fn scaler(&self) -> &ActionScaler {
        &self.scaler
    }

    fn check_obs(&self, obs: &[f32]) -> Result<(), AcError> {
        if obs.len() != self.obs_dim {
            return Err(AcError::Observation(format!(
                "length {}, expected {}",
                obs.len(),
                self.obs_dim
            )));
        }
        if let Some(i) = obs.iter().position(|v| !v.is_finite()) {
            return Err(AcError::Observation(format!("element {i} is not finite")));
        }
        Ok(())
    }

    /// The greedy (deterministic) action, in the env's units: the actor's output, the
    /// tanh of SAC's mean.
    pub fn predict(&mut self, obs: &[f32]) -> Result<Vec<f32>, AcError> {
        self.check_obs(obs)?;
        let u = greedy_unit(&mut self.policy, obs)?;
        Ok(self.scaler.to_env(&u))
    }

    /// An exploring action, in the env's units: the greedy action plus the training
    /// noise (deterministic policies), or a sample of the policy (SAC).
    pub fn act(&mut self, obs: &[f32], rng: &mut KRng) -> Result<Vec<f32>, AcError> {
        self.check_obs(obs)?;
        let u = match &mut self.policy {
            Policy::TanhGaussian(net) => {
                let h = net.predict(&row(obs)?)?;
                let ad = h.cols() / 2;
                let eps = Tensor::from_fn(&[1, ad], |_| rng.sample(StandardNormal));
                tanh_gaussian_sample(&h, &eps).0.into_vec()
            }
            p => {
                let mut u = greedy_unit(p, obs)?;
                self.noise.perturb(&mut u, rng);
                u
            }
        };
        Ok(self.scaler.to_env(&u))
    }

    /// Resets the exploration noise (call at each episode start).
    pub fn reset_noise(&mut self) {
        self.noise.reset();
    }

    /// The checkpoint: weights under `actor.` / `actor1.` / `critic1.` ..., metadata JSON.
    pub fn to_checkpoint(&self) -> Result<Checkpoint, AcError> {
        let mut ck = Checkpoint::new();
        let kind = match &self.policy {
            Policy::Deterministic(n) => {
                ck.add_params("actor", n)?;
                "deterministic"
            }
            Policy::TanhGaussian(n) => {
                ck.add_params("actor", n)?;
                "tanh_gaussian"
            }
            Policy::DoubleActor { actors, critics } => {
                ck.add_params("actor1", &actors[0])?;
                ck.add_params("actor2", &actors[1])?;
                ck.add_params("critic1", &critics[0])?;
                ck.add_params("critic2", &critics[1])?;
                "double_actor"
            }
        };
        ck.set_metadata("kestrel_ac.algo", self.algo.clone());
        ck.set_metadata("kestrel_ac.kind", kind);
        ck.set_metadata("kestrel_ac.obs_dim", self.obs_dim.to_string());
        ck.set_metadata("kestrel_ac.hidden", json(&self.hidden));
        ck.set_metadata("kestrel_ac.critic_hidden", json(&self.critic_hidden));
        ck.set_metadata("kestrel_ac.scaler", json(&self.scaler));
        ck.set_metadata("kestrel_ac.noise", json(self.noise.config()));
        Ok(ck)
    }

    /// Rebuilds an agent from [`Agent::to_checkpoint`]'s output.
    pub fn from_checkpoint(ck: &Checkpoint) -> Result<Self, AcError> {
        fn meta<'a>(ck: &'a Checkpoint, k: &str) -> Result<&'a str, AcError> {
            ck.metadata(k)
                .ok_or_else(|| crate::common::ck_msg(format!("missing metadata `{k}`")))
        }
        fn parse<T: serde::de::DeserializeOwned>(ck: &Checkpoint, k: &str) -> Result<T, AcError> {
            serde_json::from_str(meta(ck, k)?)
                .map_err(|e| crate::common::ck_msg(format!("metadata `{k}`: {e}")))
        }
        let algo = meta(ck, "kestrel_ac.algo")?.to_string();
        let obs_dim: usize = parse(ck, "kestrel_ac.obs_dim")?;
        let hidden: Vec<usize> = parse(ck, "kestrel_ac.hidden")?;
        let critic_hidden: Vec<usize> = parse(ck, "kestrel_ac.critic_hidden")?;
        let scaler: ActionScaler = parse(ck, "kestrel_ac.scaler")?;
        let scaler = ActionScaler::new(scaler.low().to_vec(), scaler.high().to_vec())
            .map_err(|e| crate::common::ck_msg(e.to_string()))?;
        let noise: NoiseConfig = parse(ck, "kestrel_ac.noise")?;
        let ad = scaler.dim();
        if obs_dim == 0 {
            return Err(crate::common::ck_msg("obs_dim is 0"));
        }
        let policy = match meta(ck, "kestrel_ac.kind")? {
            "deterministic" => {
                let mut n = actor_mlp(obs_dim, ad, &hidden, 0)?;
                ck.restore_params("actor", &mut n)?;
                Policy::Deterministic(n)
            }
            "tanh_gaussian" => {
                let mut n = head_mlp(obs_dim, 2 * ad, &hidden, 0)?;
                ck.restore_params("actor", &mut n)?;
                Policy::TanhGaussian(n)
            }
            "double_actor" => {
                let mut actors = Box::new([
                    actor_mlp(obs_dim, ad, &hidden, 0)?,
                    actor_mlp(obs_dim, ad, &hidden, 0)?,
                ]);
                let mut critics = Box::new([
                    Critic::new(obs_dim, ad, &critic_hidden, 0)?,
                    Critic::new(obs_dim, ad, &critic_hidden, 0)?,
                ]);
                ck.restore_params("actor1", &mut actors[0])?;
                ck.restore_params("actor2", &mut actors[1])?;
                ck.restore_params("critic1", &mut critics[0])?;
                ck.restore_params("critic2", &mut critics[1])?;
                Policy::DoubleActor { actors, critics }
            }
            other => {
                return Err(crate::common::ck_msg(format!(
                    "unknown policy kind `{other}`"
                )));
            }
        };
        Ok(Self::new(
            &algo,
            policy,
            scaler,
            noise,
            obs_dim,
            hidden,
            critic_hidden,
        ))
    }

    /// Writes the agent to `path` (safetensors), atomically.
    pub fn save(&self, path: impl AsRef<Path>) -> Result<(), AcError> {
        let bytes = self.to_checkpoint()?.to_bytes()?;
        atomic_write(path.as_ref(), &bytes)?;
        Ok(())
    }

    /// Reads an agent written by [`Agent::save`].
    pub fn load(path: impl AsRef<Path>) -> Result<Self, AcError> {
        let ck = Checkpoint::load(path)?;
        Self::from_checkpoint(&ck)
    }
}

fn json<T: serde::Serialize + ?Sized>(v: &T) -> String {
    serde_json::to_string(v).unwrap_or_default()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn normal_cdf(x: f64) -> f64 {
        // Abramowitz-Stegun 7.1.26 is too coarse; integrate the density instead.
        let n = 20_000;
        let lo = -12.0f64;
        let h = (x - lo) / n as f64;
        let f = |t: f64| (-0.5 * t * t).exp() / (2.0 * std::f64::consts::PI).sqrt();
        let mut s = f(lo) + f(x);
        for k in 1..n {
            s += if k % 2 == 1 { 4.0 } else { 2.0 } * f(lo + k as f64 * h);
        }
        s * h / 3.0
    }

    /// The density of a = tanh(u), u ~ N(μ, σ²), from our log-prob (via u = atanh a),
    /// integrates to 1 over (−1, 1), and its integral up to tanh(c) is Φ((c − μ)/σ).
    #[test]
    fn tanh_gaussian_log_prob_matches_numeric_integration() {
        for &(mu, ls) in &[(0.0f32, 0.0f32), (0.7, -0.5), (-1.2, 0.4)] {
            let dens = |a: f64| -> f64 {
                let u = a.atanh() as f32;
                f64::from(tanh_gaussian_log_prob(mu, ls, u)).exp()
            };
            // Simpson in u-space would be trivial; integrate in a-space to test the Jacobian.
            let integrate = |lo: f64, hi: f64| -> f64 {
                let n = 200_000;
                let h = (hi - lo) / n as f64;
                (0..n).map(|k| dens(lo + (k as f64 + 0.5) * h)).sum::<f64>() * h
            };
            let total = integrate(-1.0 + 1e-9, 1.0 - 1e-9);
            assert!((total - 1.0).abs() < 2e-3, "mu {mu} ls {ls}: total {total}");
            for &c in &[-0.5f64, 0.3, 1.1] {
                let p = integrate(-1.0 + 1e-9, c.tanh());
                let want = normal_cdf((c - f64::from(mu)) / f64::from(ls).exp());
                assert!(
                    (p - want).abs() < 2e-3,
                    "mu {mu} ls {ls} c {c}: {p} vs {want}"
                );
            }
        }
    }

    #[test]
    fn stable_log_one_minus_tanh_sq() {
        for &u in &[-30.0f32, -3.0, -0.2, 0.0, 0.5, 4.0, 40.0] {
            let direct = f64::from(u).tanh();
            let direct = (1.0 - direct * direct).ln();
            let ours = f64::from(log_one_minus_tanh_sq(u));
            if direct.is_finite() {
                assert!(
                    (ours - direct).abs() < 1e-4 * (1.0 + direct.abs()),
                    "{u}: {ours} vs {direct}"
                );
            }
            assert!(ours.is_finite());
        }
    }

    #[test]
    fn agent_round_trips_through_a_file() {
        let scaler = ActionScaler::new(vec![-2.0], vec![2.0]).unwrap();
        let net = actor_mlp(3, 1, &[8], 4).unwrap();
        let mut agent = Agent::new(
            "td3",
            Policy::Deterministic(net),
            scaler,
            NoiseConfig::Gaussian { sigma: 0.1 },
            3,
            vec![8],
            vec![8],
        );
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("agent.safetensors");
        agent.save(&p).unwrap();
        let mut back = Agent::load(&p).unwrap();
        assert_eq!(back, agent);
        let o = [0.1, -0.2, 0.3];
        assert_eq!(back.predict(&o).unwrap(), agent.predict(&o).unwrap());
        assert!(agent.predict(&[0.0]).is_err());
        assert!(agent.predict(&[0.0, f32::NAN, 0.0]).is_err());
        std::fs::write(&p, b"not a checkpoint").unwrap();
        assert!(Agent::load(&p).is_err());
    }
}
