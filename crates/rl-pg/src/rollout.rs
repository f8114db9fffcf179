//! The rollout buffer shared by PPO and TRPO, and the callbacks of the learning tests.
//! Collection itself is done by [`PgTrainer`](crate::trainer::PgTrainer).

use kestrel_core::Env;
use kestrel_core::vector::{Execution, VecEnv};
use kestrel_nn::Tensor;

use crate::error::{PgError, Result};

/// One rollout of `n_steps × n_envs` transitions (index `t * n_envs + i`).
#[derive(Debug, Clone, Default)]
pub struct Rollout {
    /// Number of envs.
    pub n_envs: usize,
    /// Observation length.
    pub obs_dim: usize,
    /// Stored action length (1 for a categorical index).
    pub act_dim: usize,
    /// Observations (normalized if normalization is on), `[len, obs_dim]`.
    pub obs: Vec<f32>,
    /// Sampled (unclipped) actions, `[len, act_dim]`.
    pub actions: Vec<f32>,
    /// `log π_old(a|s)`.
    pub log_probs: Vec<f32>,
    /// `V_old(s)`.
    pub values: Vec<f32>,
    /// Rewards.
    pub rewards: Vec<f32>,
    /// Terminated flags.
    pub terminated: Vec<bool>,
    /// Truncated flags.
    pub truncated: Vec<bool>,
    /// `V(final obs)` where the episode ended (0 elsewhere).
    pub final_values: Vec<f32>,
    /// `V(s)` of the observation after the last step, per env.
    pub last_values: Vec<f32>,
}

impl Rollout {
    /// Number of transitions.
    pub fn len(&self) -> usize {
        self.rewards.len()
    }

    /// True if empty.
    pub fn is_empty(&self) -> bool {
        self.rewards.is_empty()
    }

    /// The GAE view of this rollout.
    pub fn view(&self) -> crate::gae::RolloutView<'_> {
        crate::gae::RolloutView {
            n_envs: self.n_envs,
            rewards: &self.rewards,
            values: &self.values,
            terminated: &self.terminated,
            truncated: &self.truncated,
            final_values: &self.final_values,
            last_values: &self.last_values,
        }
    }

    /// Gathers the observation rows `idx` into a `[idx.len(), obs_dim]` tensor.
    pub fn obs_rows(&self, idx: &[usize]) -> Result<Tensor> {
        let d = self.obs_dim;
        let mut v = Vec::with_capacity(idx.len() * d);
        for &k in idx {
            v.extend_from_slice(&self.obs[k * d..(k + 1) * d]);
        }
        Ok(Tensor::from_vec(&[idx.len(), d], v)?)
    }

    /// Gathers the action rows `idx`.
    pub fn action_rows(&self, idx: &[usize]) -> Vec<f32> {
        let d = self.act_dim;
        let mut v = Vec::with_capacity(idx.len() * d);
        for &k in idx {
            v.extend_from_slice(&self.actions[k * d..(k + 1) * d]);
        }
        v
    }
}

/// Gathers `src[idx]`.
pub(crate) fn gather(src: &[f32], idx: &[usize]) -> Vec<f32> {
    idx.iter().map(|&k| src[k]).collect()
}

/// Checks that every value is finite.
pub(crate) fn finite(what: &'static str, step: u64, v: f64) -> Result<()> {
    if v.is_finite() {
        Ok(())
    } else {
        Err(PgError::NonFinite {
            what,
            step,
            value: v,
        })
    }
}

/// Builds a sequential vector env of `n` copies of `env` (`n − 1` clones and `env` itself).
pub fn clone_vec<E: Env + Clone>(env: E, n: usize) -> Result<VecEnv<E>> {
    let mut envs: Vec<E> = (1..n).map(|_| env.clone()).collect();
    envs.push(env);
    Ok(VecEnv::new(envs, Execution::Sequential)?)
}
