//! Pieces every algorithm of this crate shares, in one place: the error type, action
//! rescaling, exploration noise (Gaussian and Ornstein-Uhlenbeck), the actor and critic
//! builders (400-300 ReLU by default, as DDPG and TD3 use), the critic wrapper that returns
//! dQ/da, target-network updates and the NaN/inf checks.

use kestrel_core::harness::HarnessError;
use kestrel_core::{CheckpointError, ConfigError, EnvError, KRng, Space, TrainError, config};
use kestrel_nn::{Activation, Layer, NnError, Param, Parameters, Sequential, Tensor};
use kestrel_replay::ReplayError;
use rand::Rng;
use rand_distr::StandardNormal;
use serde::{Deserialize, Serialize};

/// Everything that can go wrong while building or training a learner of this crate.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum AcError {
    /// A config value is out of range, or a config file does not describe a config.
    #[error(transparent)]
    Config(#[from] ConfigError),
    /// The env's action space is not a bounded box.
    #[error("the action space must be a bounded box: {0}")]
    ActionSpace(String),
    /// The env's observation space is not a box, or an observation has the wrong length.
    #[error("observation: {0}")]
    Observation(String),
    /// A NaN or an infinity appeared during training.
    #[error("non-finite {what} at env step {step}")]
    NonFinite {
        /// What was not finite (critic loss, actor output, ...).
        what: &'static str,
        /// The env step at which it was detected.
        step: u64,
    },
    /// The env failed.
    #[error("env: {0}")]
    Env(#[from] EnvError),
    /// A network operation failed.
    #[error("nn: {0}")]
    Nn(#[from] NnError),
    /// A replay buffer operation failed.
    #[error("replay: {0}")]
    Replay(#[from] ReplayError),
    /// The harness (run directory, evaluation) failed.
    #[error("harness: {0}")]
    Harness(#[from] HarnessError),
    /// A checkpoint cannot be written, read or resumed (it keeps its cause).
    #[error(transparent)]
    Checkpoint(#[from] CheckpointError),
    /// The shared training loop failed (an observation of the wrong length).
    #[error(transparent)]
    Train(TrainError),
    /// A run could not be brought back from its checkpoint (generator state, episode
    /// replay).
    #[error("resume: {0}")]
    Resume(#[from] kestrel_core::resume::ResumeError),
}

pub(crate) fn config_err(
    field: &'static str,
    value: impl std::fmt::Debug,
    reason: &'static str,
) -> AcError {
    AcError::Config(ConfigError::range(field, value, reason))
}

/// The exploration noise's state, as its exact bits in JSON.
impl crate::offpolicy::StateValue for Noise {
    fn to_text(&self) -> Result<String, AcError> {
        crate::offpolicy::to_json(&self.state_bits())
    }
    fn set_text(&mut self, text: &str) -> Result<(), AcError> {
        let bits: Vec<u32> =
            serde_json::from_str(text).map_err(|e| ck_msg(format!("noise state: {e}")))?;
        self.set_state_bits(&bits)
    }
}

/// A checkpoint of this crate that holds a bad value (in the agent file).
pub(crate) fn ck_msg(msg: impl Into<String>) -> AcError {
    AcError::Checkpoint(CheckpointError::corrupt(
        crate::offpolicy::AGENT_FILE,
        msg.into(),
    ))
}

/// The loop's errors in this crate's vocabulary: a config, checkpoint, env, harness or
/// non-finite error keeps its own variant, whether the loop or the learner found it.
impl From<TrainError> for AcError {
    fn from(e: TrainError) -> Self {
        kestrel_core::offpolicy::into_crate_error(e, |e| match e {
            TrainError::NonFinite { what, step } => Self::NonFinite { what, step },
            other => Self::Train(other),
        })
    }
}

/// Errors unless every element of `t` is finite.
pub(crate) fn check_finite(t: &Tensor, what: &'static str, step: u64) -> Result<(), AcError> {
    if t.data().iter().all(|v| v.is_finite()) {
        Ok(())
    } else {
        Err(AcError::NonFinite { what, step })
    }
}

/// Errors unless `v` is finite.
pub(crate) fn check_value(v: f32, what: &'static str, step: u64) -> Result<(), AcError> {
    if v.is_finite() {
        Ok(())
    } else {
        Err(AcError::NonFinite { what, step })
    }
}

// ---------------------------------------------------------------------------------------
// Action rescaling
// ---------------------------------------------------------------------------------------

/// Maps the actor's `tanh` output in `[-1, 1]^n` to the env's box `[low, high]` and back:
/// `a_env = low + (u + 1) / 2 · (high − low)`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ActionScaler {
    low: Vec<f32>,
    high: Vec<f32>,
}

impl ActionScaler {
    /// A scaler for the box `[low, high]`; every bound must be finite with `low < high`.
    pub fn new(low: Vec<f32>, high: Vec<f32>) -> Result<Self, AcError> {
        if low.len() != high.len() || low.is_empty() {
            return Err(AcError::ActionSpace(format!(
                "bounds of lengths {} and {}",
                low.len(),
                high.len()
            )));
        }
        for (i, (l, h)) in low.iter().zip(&high).enumerate() {
            if !(l.is_finite() && h.is_finite() && l < h) {
                return Err(AcError::ActionSpace(format!(
                    "element {i} has bounds [{l}, {h}]; need finite low < high"
                )));
            }
        }
        Ok(Self { low, high })
    }

    /// The scaler of an env's action space (a bounded box).
    pub fn from_space(space: &Space) -> Result<Self, AcError> {
        let b = space
            .as_box()
            .ok_or_else(|| AcError::ActionSpace(format!("{space:?} is not a box")))?;
        Self::new(
            b.low().iter().map(|&v| v as f32).collect(),
            b.high().iter().map(|&v| v as f32).collect(),
        )
    }

    /// Number of action elements.
    pub fn dim(&self) -> usize {
        self.low.len()
    }

    /// Lower bounds.
    pub fn low(&self) -> &[f32] {
        &self.low
    }

    /// Upper bounds.
    pub fn high(&self) -> &[f32] {
        &self.high
    }

    /// `[-1, 1]` (clamped first) to the env's bounds.
    pub fn to_env(&self, unit: &[f32]) -> Vec<f32> {
        unit.iter()
            .zip(self.low.iter().zip(&self.high))
            .map(|(&u, (&l, &h))| {
                let u = u.clamp(-1.0, 1.0);
                (l + (u + 1.0) * 0.5 * (h - l)).clamp(l, h)
            })
            .collect()
    }

    /// The env's bounds to `[-1, 1]`.
    pub fn to_unit(&self, action: &[f32]) -> Vec<f32> {
        action
            .iter()
            .zip(self.low.iter().zip(&self.high))
            .map(|(&a, (&l, &h))| (2.0 * (a - l) / (h - l) - 1.0).clamp(-1.0, 1.0))
            .collect()
    }
}

// ---------------------------------------------------------------------------------------
// Exploration noise
// ---------------------------------------------------------------------------------------

/// Exploration noise added to a deterministic actor's output (in the normalized `[-1, 1]`
/// action units; the sum is clipped to `[-1, 1]`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[non_exhaustive]
#[serde(deny_unknown_fields)]
pub enum NoiseConfig {
    /// No noise.
    None,
    /// Independent `N(0, σ²)` per element and step (TD3: σ = 0.1).
    Gaussian {
        /// Standard deviation.
        sigma: f32,
    },
    /// Ornstein-Uhlenbeck, discretized as in OpenAI baselines (docs/papers.md §2 eq. 5):
    /// `x ← x + θ(μ − x)dt + σ√dt·ε`, μ = 0, reset to 0 at each episode start.
    /// Stationary variance `σ²dt / (1 − (1 − θdt)²)`, which is `σ²/(2θ)` as dt → 0.
    OrnsteinUhlenbeck {
        /// Mean reversion θ (DDPG: 0.15).
        theta: f32,
        /// Scale σ (DDPG and docs/papers.md §2: 0.2).
        sigma: f32,
        /// Time step (baselines and docs/papers.md §2: 1e-2).
        dt: f32,
    },
}

impl NoiseConfig {
    /// DDPG's OU noise: θ 0.15, σ 0.2, dt 1e-2 (no decay).
    pub const fn ou() -> Self {
        Self::OrnsteinUhlenbeck {
            theta: 0.15,
            sigma: 0.2,
            dt: 1e-2,
        }
    }

    /// Checks the parameters.
    pub fn validate(&self) -> Result<(), AcError> {
        match *self {
            Self::None => Ok(()),
            Self::Gaussian { sigma } => {
                if sigma.is_finite() && sigma >= 0.0 {
                    Ok(())
                } else {
                    Err(config_err("noise.sigma", sigma, "must be finite and >= 0"))
                }
            }
            Self::OrnsteinUhlenbeck { theta, sigma, dt } => {
                if !(sigma.is_finite() && sigma >= 0.0) {
                    Err(config_err("noise.sigma", sigma, "must be finite and >= 0"))
                } else if !(dt.is_finite() && dt > 0.0) {
                    Err(config_err("noise.dt", dt, "must be finite and > 0"))
                } else if !(theta.is_finite() && theta >= 0.0 && theta * dt < 2.0) {
                    Err(config_err(
                        "noise.theta",
                        theta,
                        "need theta >= 0 and theta*dt < 2",
                    ))
                } else {
                    Ok(())
                }
            }
        }
    }
}

/// A running noise process built from a [`NoiseConfig`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Noise {
    config: NoiseConfig,
    state: Vec<f32>,
}

impl Noise {
    /// A process for `dim` action elements.
    pub fn new(config: NoiseConfig, dim: usize) -> Self {
        Self {
            config,
            state: vec![0.0; dim],
        }
    }

    /// The configuration.
    pub fn config(&self) -> &NoiseConfig {
        &self.config
    }

    /// The running state (OU's current value), as exact bits.
    pub(crate) fn state_bits(&self) -> Vec<u32> {
        self.state.iter().map(|v| v.to_bits()).collect()
    }

    /// Restores [`Noise::state_bits`]; the length must match.
    pub(crate) fn set_state_bits(&mut self, bits: &[u32]) -> Result<(), AcError> {
        if bits.len() != self.state.len() {
            return Err(ck_msg(format!(
                "noise state has {} elements, the action has {}",
                bits.len(),
                self.state.len()
            )));
        }
        for (x, &b) in self.state.iter_mut().zip(bits) {
            *x = f32::from_bits(b);
        }
        Ok(())
    }

    /// Resets the OU state to μ = 0 (at each episode start).
    pub fn reset(&mut self) {
        self.state.fill(0.0);
    }

    /// The next noise vector.
    pub fn sample(&mut self, rng: &mut KRng) -> &[f32] {
        match self.config {
            NoiseConfig::None => self.state.fill(0.0),
            NoiseConfig::Gaussian { sigma } => {
                for x in &mut self.state {
                    *x = sigma * rng.sample::<f32, _>(StandardNormal);
                }
            }
            NoiseConfig::OrnsteinUhlenbeck { theta, sigma, dt } => {
                let sd = sigma * dt.sqrt();
                for x in &mut self.state {
                    let e: f32 = rng.sample(StandardNormal);
                    *x += theta * (0.0 - *x) * dt + sd * e;
                }
            }
        }
        &self.state
    }

    /// Adds the next noise vector to `action` (in place) and clips to `[-1, 1]`.
    pub fn perturb(&mut self, action: &mut [f32], rng: &mut KRng) {
        let n = self.sample(rng);
        for (a, e) in action.iter_mut().zip(n) {
            *a = (*a + e).clamp(-1.0, 1.0);
        }
    }
}

/// Clipped Gaussian noise `clip(N(0, σ²), −c, c)` of a given shape: TD3's target policy
/// smoothing (Fujimoto et al. 2018, eq. 15) and SD3's target-action perturbations.
pub(crate) fn clipped_normal(shape: &[usize], sigma: f32, clip: f32, rng: &mut KRng) -> Tensor {
    Tensor::from_fn(shape, |_| {
        let e: f32 = rng.sample(StandardNormal);
        (sigma * e).clamp(-clip, clip)
    })
}

// ---------------------------------------------------------------------------------------
// Networks
// ---------------------------------------------------------------------------------------

/// The default hidden sizes of DDPG (Lillicrap et al. 2015) and TD3 (Fujimoto et al. 2018).
pub const HIDDEN_400_300: [usize; 2] = [400, 300];

fn sizes(input: usize, hidden: &[usize], output: usize) -> Vec<usize> {
    let mut s = Vec::with_capacity(hidden.len() + 2);
    s.push(input);
    s.extend_from_slice(hidden);
    s.push(output);
    s
}

/// A deterministic actor `obs → tanh(...) ∈ [-1, 1]^act`, ReLU hidden layers, PyTorch's
/// default init.
pub fn actor_mlp(
    obs_dim: usize,
    act_dim: usize,
    hidden: &[usize],
    seed: u64,
) -> Result<Sequential, AcError> {
    Ok(Sequential::mlp(
        &sizes(obs_dim, hidden, act_dim),
        Activation::Relu,
        Some(Activation::Tanh),
        seed,
    )?)
}

/// A plain MLP head `input → output` with ReLU hidden layers and no output activation
/// (the SAC actor's `[mean | log σ]`).
pub fn head_mlp(
    input: usize,
    output: usize,
    hidden: &[usize],
    seed: u64,
) -> Result<Sequential, AcError> {
    Ok(Sequential::mlp(
        &sizes(input, hidden, output),
        Activation::Relu,
        None,
        seed,
    )?)
}

/// Re-initializes the last linear layer of `net` from `U(−b, b)` (weights and biases), as
/// DDPG does with b = 3e-3 so that initial outputs are near zero.
pub fn init_last_layer_uniform(net: &mut Sequential, bound: f32, seed: u64) {
    let mut rng = kestrel_core::seed::rng_from_seed(seed);
    if let Some(Layer::Linear(l)) = net
        .layers_mut()
        .iter_mut()
        .rev()
        .find(|l| matches!(l, Layer::Linear(_)))
    {
        for v in l.weight.value.data_mut() {
            *v = rng.random_range(-bound..=bound);
        }
        for v in l.bias.value.data_mut() {
            *v = rng.random_range(-bound..=bound);
        }
    }
}

/// A critic `Q(s, a)`: an MLP on the concatenation `[s | a]` with one output. Its
/// [`Critic::action_grad`] splits kestrel-nn's input gradient at the state/action boundary
/// to give dQ/da for the deterministic policy gradient.
#[derive(Debug, Clone, PartialEq)]
pub struct Critic {
    /// The network on `[s | a]`.
    pub net: Sequential,
    obs_dim: usize,
    act_dim: usize,
}

impl Critic {
    /// A critic with ReLU hidden layers `hidden` (PyTorch default init).
    pub fn new(
        obs_dim: usize,
        act_dim: usize,
        hidden: &[usize],
        seed: u64,
    ) -> Result<Self, AcError> {
        let net = Sequential::mlp(
            &sizes(obs_dim + act_dim, hidden, 1),
            Activation::Relu,
            None,
            seed,
        )?;
        Ok(Self::from_net(net, obs_dim, act_dim))
    }

    /// Wraps a network whose input is `obs_dim + act_dim` wide and whose output is one value.
    pub fn from_net(net: Sequential, obs_dim: usize, act_dim: usize) -> Self {
        Self {
            net,
            obs_dim,
            act_dim,
        }
    }

    /// Observation length.
    pub fn obs_dim(&self) -> usize {
        self.obs_dim
    }

    /// Action length.
    pub fn act_dim(&self) -> usize {
        self.act_dim
    }

    /// Training forward pass `Q(s, a)` (`[b, 1]`), cached for backward.
    pub fn forward(&mut self, s: &Tensor, a: &Tensor) -> Result<Tensor, AcError> {
        Ok(self.net.forward(&Tensor::concat_cols(&[s, a])?)?)
    }

    /// Inference `Q(s, a)` without touching the cache.
    pub fn predict(&mut self, s: &Tensor, a: &Tensor) -> Result<Tensor, AcError> {
        Ok(self.net.predict(&Tensor::concat_cols(&[s, a])?)?)
    }

    /// Accumulates parameter gradients from `dL/dQ` (after [`Critic::forward`]).
    pub fn backward_params(&mut self, grad_q: &Tensor) -> Result<(), AcError> {
        Ok(self.net.backward_params(grad_q)?)
    }

    /// `dL/da = dL/dQ · dQ/da` (`[b, act]`) after [`Critic::forward`], leaving the critic's
    /// parameter gradients untouched.
    pub fn action_grad(&mut self, grad_q: &Tensor) -> Result<Tensor, AcError> {
        let g = self.net.backward_input(grad_q)?;
        let mut parts = g.split_cols(&[self.obs_dim, self.act_dim])?;
        Ok(parts.pop().unwrap_or_default())
    }
}

impl Parameters for Critic {
    fn params(&self) -> Vec<&Param> {
        self.net.params()
    }
    fn params_mut(&mut self) -> Vec<&mut Param> {
        self.net.params_mut()
    }
    fn param_names(&self) -> Vec<String> {
        self.net.param_names()
    }
}

/// Runs `f` on both critics of a twin pair ([`kestrel_nn::join2`]): on two cores when the
/// calling thread's matrix products may use more than one ([`kestrel_nn::parallelism`], set
/// by `--threads`), otherwise one after the other. The results are bitwise those of the
/// sequential order: a twin-critic run gives the same numbers at one thread and at two.
pub(crate) fn on_both_critics<T: Send>(
    critics: &mut [Critic; 2],
    f: impl Fn(&mut Critic) -> Result<T, AcError> + Sync,
) -> Result<[T; 2], AcError> {
    let [c1, c2] = critics;
    let (r1, r2) = kestrel_nn::join2(|| f(c1), || f(c2));
    Ok([r1?, r2?])
}

/// Soft target update `θ' ← τθ + (1 − τ)θ'` (DDPG/TD3/SAC, and docs/papers.md §2 eq. 28).
pub fn soft_update(
    target: &mut (impl Parameters + ?Sized),
    online: &(impl Parameters + ?Sized),
    tau: f32,
) -> Result<(), AcError> {
    Ok(kestrel_nn::polyak_update(target, online, tau)?)
}

/// A batch's columns as tensors: `(s, a, r, s', discount)` with `r` and the discount
/// `γ^n (1 − d)` as `[b, 1]`.
pub(crate) struct BatchTensors {
    pub s: Tensor,
    pub a: Tensor,
    pub r: Tensor,
    pub s2: Tensor,
    pub disc: Tensor,
}

impl BatchTensors {
    pub fn from_batch(b: &kestrel_replay::Batch) -> Result<Self, AcError> {
        let n = b.len();
        Ok(Self {
            s: Tensor::from_slice(&[n, b.obs_dim()], b.obs())?,
            a: Tensor::from_slice(&[n, b.act_dim()], b.actions())?,
            r: Tensor::from_slice(&[n, 1], b.rewards())?,
            s2: Tensor::from_slice(&[n, b.obs_dim()], b.next_obs())?,
            disc: Tensor::from_slice(&[n, 1], b.discounts())?,
        })
    }
}

/// A checked positive learning rate.
pub(crate) fn check_lr(field: &'static str, lr: f32) -> Result<(), AcError> {
    Ok(config::positive(field, lr)?)
}

/// A checked action-penalty weight λ (`action_l2`): finite and ≥ 0.
pub(crate) fn check_action_l2(l2: f32) -> Result<(), AcError> {
    Ok(config::in_range(
        "action_l2",
        l2,
        0.0,
        f64::MAX,
        "must be finite and >= 0",
    )?)
}

/// Adds the gradient of the action penalty `λ · mean(μ²)` (over the batch and the action
/// elements) to the actor's loss gradient `da` at the actions `pi`; nothing when λ = 0.
pub(crate) fn add_action_l2(da: &mut Tensor, pi: &Tensor, l2: f32) -> Result<(), AcError> {
    if l2 > 0.0 {
        da.axpy(2.0 * l2 / pi.len() as f32, pi)?;
    }
    Ok(())
}

/// A checked τ in (0, 1].
pub(crate) fn check_tau(tau: f32) -> Result<(), AcError> {
    Ok(config::unit_open("tau", tau)?)
}

/// A uniform buffer of `n` random transitions (obs in `[-1, 1]^od`, actions in `[-1, 1]^ad`,
/// reward `obs[0] − action[ad − 1]`, every 50th terminal), for update tests.
#[cfg(test)]
pub(crate) fn random_buffer(n: usize, od: usize, ad: usize, seed: u64) -> kestrel_replay::Uniform {
    use rand::Rng;
    let mut buf =
        kestrel_replay::Uniform::new(kestrel_replay::ReplayConfig::new(n, od, ad)).unwrap();
    let mut rng = kestrel_core::seed::rng_from_seed(seed);
    for t in 0..n {
        let s: Vec<f32> = (0..od).map(|_| rng.random_range(-1.0..1.0)).collect();
        let s2: Vec<f32> = (0..od).map(|_| rng.random_range(-1.0..1.0)).collect();
        let a: Vec<f32> = (0..ad).map(|_| rng.random_range(-1.0..1.0)).collect();
        buf.push(&kestrel_replay::Transition {
            obs: &s,
            action: &a,
            reward: s[0] - a[ad - 1],
            next_obs: &s2,
            terminated: t % 50 == 49,
            truncated: false,
        })
        .unwrap();
    }
    buf
}

/// The bit patterns of every parameter of `p`, for bitwise comparisons.
#[cfg(test)]
pub(crate) fn param_bits(p: &dyn Parameters) -> Vec<u32> {
    p.params()
        .iter()
        .flat_map(|q| q.value.data().iter().map(|v| v.to_bits()))
        .collect()
}

/// A linear layer with the given weights (`out × inp`, row-major) and biases, for tests
/// whose targets are computed by hand.
#[cfg(test)]
pub(crate) fn fixed_linear(w: &[f32], b: &[f32], out: usize, inp: usize) -> Layer {
    let mut l = kestrel_nn::Linear::new(inp, out, 0);
    l.weight.value = Tensor::from_slice(&[out, inp], w).unwrap();
    l.bias.value = Tensor::from_slice(&[out], b).unwrap();
    Layer::Linear(l)
}

#[cfg(test)]
mod tests {
    use super::*;
    use kestrel_core::seed::rng_from_seed;

    #[test]
    fn scaler_maps_bounds_and_back() {
        let s = ActionScaler::new(vec![-2.0, 0.0], vec![2.0, 900.0]).unwrap();
        assert_eq!(s.to_env(&[-1.0, 1.0]), vec![-2.0, 900.0]);
        assert_eq!(s.to_env(&[0.0, 0.0]), vec![0.0, 450.0]);
        assert_eq!(s.to_env(&[5.0, -5.0]), vec![2.0, 0.0]);
        let u = s.to_unit(&[1.0, 225.0]);
        assert!((u[0] - 0.5).abs() < 1e-6 && (u[1] + 0.5).abs() < 1e-6);
        assert!(ActionScaler::new(vec![1.0], vec![1.0]).is_err());
        assert!(ActionScaler::new(vec![f32::NEG_INFINITY], vec![1.0]).is_err());
        assert!(ActionScaler::from_space(&Space::Discrete(3)).is_err());
    }

    /// OU stationary variance σ²/(2θ) (continuous time); the exact discrete value is
    /// σ²dt/(1 − (1 − θdt)²), 0.07% away at dt = 1e-2. 64 chains started from the
    /// stationary law, 100k steps each: about 7 500 effective samples (correlation time
    /// 1/(θdt) ≈ 667 steps), so the relative standard error is about 1.6%.
    #[test]
    fn ou_stationary_variance() {
        let (theta, sigma, dt) = (0.15f32, 0.2f32, 1e-2f32);
        let target = f64::from(sigma * sigma / (2.0 * theta));
        let mut rng = rng_from_seed(11);
        let (mut sum, mut sum2, mut n) = (0.0f64, 0.0f64, 0u64);
        for _ in 0..64 {
            let mut noise = Noise::new(NoiseConfig::OrnsteinUhlenbeck { theta, sigma, dt }, 1);
            noise.state[0] = (target.sqrt() as f32) * rng.sample::<f32, _>(StandardNormal);
            for _ in 0..100_000 {
                let x = f64::from(noise.sample(&mut rng)[0]);
                sum += x;
                sum2 += x * x;
                n += 1;
            }
        }
        let mean = sum / n as f64;
        let var = sum2 / n as f64 - mean * mean;
        assert!(
            (var / target - 1.0).abs() < 0.06,
            "OU variance {var} vs sigma^2/(2 theta) = {target}"
        );
    }

    #[test]
    fn gaussian_noise_has_its_sigma() {
        let mut rng = rng_from_seed(3);
        let mut noise = Noise::new(NoiseConfig::Gaussian { sigma: 0.3 }, 4);
        let mut s2 = 0.0f64;
        for _ in 0..10_000 {
            s2 += noise
                .sample(&mut rng)
                .iter()
                .map(|&x| f64::from(x * x))
                .sum::<f64>();
        }
        let sd = (s2 / 40_000.0).sqrt();
        assert!((sd - 0.3).abs() < 0.01, "{sd}");
        assert!(NoiseConfig::Gaussian { sigma: -1.0 }.validate().is_err());
        assert!(
            NoiseConfig::OrnsteinUhlenbeck {
                theta: 0.15,
                sigma: 0.2,
                dt: 0.0
            }
            .validate()
            .is_err()
        );
    }

    /// dQ/da from the split input gradient against central finite differences.
    #[test]
    fn critic_action_gradient_matches_finite_differences() {
        let (od, ad, b) = (3, 2, 4);
        let mut c = Critic::new(od, ad, &[8, 6], 5).unwrap();
        let s = Tensor::randn(&[b, od], 1);
        let a = Tensor::rand_uniform(&[b, ad], -1.0, 1.0, 2);
        c.forward(&s, &a).unwrap();
        // L = Σ_i w_i Q(s_i, a_i) with distinct row weights.
        let w = Tensor::from_fn(&[b, 1], |i| 0.5 + i as f32);
        let g = c.action_grad(&w).unwrap();
        assert_eq!(g.shape(), &[b, ad]);
        assert_eq!(c.net.grad_norm(), 0.0, "parameter gradients untouched");
        let loss = |c: &mut Critic, a: &Tensor| -> f64 {
            let q = c.predict(&s, a).unwrap();
            q.data()
                .iter()
                .zip(w.data())
                .map(|(&q, &w)| f64::from(q) * f64::from(w))
                .sum()
        };
        let h = 1e-2f32;
        for k in 0..b * ad {
            let mut ap = a.clone();
            ap.data_mut()[k] += h;
            let mut am = a.clone();
            am.data_mut()[k] -= h;
            let fd = (loss(&mut c, &ap) - loss(&mut c, &am)) / f64::from(2.0 * h);
            let an = f64::from(g.data()[k]);
            assert!(
                (fd - an).abs() < 2e-3 * (1.0 + fd.abs()),
                "element {k}: fd {fd} vs {an}"
            );
        }
    }

    #[test]
    fn last_layer_init_is_bounded() {
        let mut a = actor_mlp(3, 2, &[16, 16], 0).unwrap();
        init_last_layer_uniform(&mut a, 3e-3, 1);
        let Some(Layer::Linear(l)) = a
            .layers()
            .iter()
            .rev()
            .find(|l| matches!(l, Layer::Linear(_)))
        else {
            panic!("no linear layer")
        };
        assert!(l.weight.value.data().iter().all(|v| v.abs() <= 3e-3));
        assert!(l.bias.value.data().iter().all(|v| v.abs() <= 3e-3));
    }
}
