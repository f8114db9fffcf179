//! Episode-aware n-step and longest-n-step targets, computed over the storage at
//! sample time.
//!
//! For a sampled step t, the window walks forward through the stored successors of t
//! (same episode, consecutive generation stamps) and stops at the first of:
//!
//! * a **terminal** step t+k: the sum stops, n = k+1, and the bootstrap is zeroed
//!   (discount 0);
//! * a **truncated** step t+k: the sum stops, n = k+1, and the bootstrap is kept, from the
//!   stored final observation `next_obs[t+k]`;
//! * the end of the stored stream (the ring's write head, an overwritten successor, or an
//!   episode cut by the buffer): n = k+1, bootstrap from `next_obs[t+k]`;
//! * n = n_max.
//!
//! This is the longest admissible horizon n = min(n_max, steps to terminal) of ETGL
//! (docs/papers.md §2, eq. 24):
//!
//! y_t = Σ_{k=0}^{n−1} γ^k r_{t+k} + γ^n (1 − d_{t+n−1}) Q'(s_{t+n}).
//!
//! A fixed-n target with episode-aware truncation is the same computation, so "fixed
//! n = 3" is `NStep::new(3, γ)`. With n_max = 1 it is the ordinary one-step target.

use serde::{Deserialize, Serialize};

use crate::error::{ReplayError, config_err};
use crate::storage::Storage;

/// The n-step rule: longest horizon `n_max` and discount `gamma`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct NStep {
    /// Longest horizon, at least 1.
    pub n_max: usize,
    /// Discount factor γ in [0, 1].
    pub gamma: f32,
}

impl Default for NStep {
    /// One-step targets with γ = 0.99 (ours; set γ to the learner's value).
    fn default() -> Self {
        Self {
            n_max: 1,
            gamma: 0.99,
        }
    }
}

/// The n-step target pieces of one sampled step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NStepTarget {
    /// Σ_{k<n} γ^k r_{t+k}, summed in `f64` and rounded to `f32`, saturating at
    /// ±`f32::MAX` (finite rewards near `f32::MAX` can sum past it; the batch never
    /// holds an infinite reward).
    pub reward: f32,
    /// The horizon used.
    pub n: u32,
    /// γ^n · (1 − terminated).
    pub discount: f32,
    /// The window ended in a terminal state.
    pub terminated: bool,
    /// The slot whose `next_obs` is the bootstrap observation s_{t+n}.
    pub last: usize,
}

impl NStep {
    /// An n-step rule; errors if `n_max == 0` or `gamma` is outside [0, 1].
    pub fn new(n_max: usize, gamma: f32) -> Result<Self, ReplayError> {
        let s = Self { n_max, gamma };
        s.validate()?;
        Ok(s)
    }

    /// Checks the fields.
    pub fn validate(&self) -> Result<(), ReplayError> {
        if self.n_max == 0 || self.n_max > u32::MAX as usize {
            return Err(config_err("n_max", &self.n_max, "must be in 1..=u32::MAX"));
        }
        if !(0.0..=1.0).contains(&self.gamma) {
            return Err(config_err("gamma", &self.gamma, "must be in [0, 1]"));
        }
        Ok(())
    }

    /// The target for the transition in `slot`, or `None` if the slot is empty.
    pub fn target(&self, storage: &Storage, slot: usize) -> Option<NStepTarget> {
        (slot < storage.len()).then(|| self.target_unchecked(storage, slot))
    }

    /// `slot` must be `< storage.len()`.
    #[inline]
    pub(crate) fn target_unchecked(&self, s: &Storage, slot: usize) -> NStepTarget {
        let g = f64::from(self.gamma);
        let mut j = slot;
        let mut acc = 0.0f64;
        let mut gk = 1.0f64;
        let mut k = 1u32;
        loop {
            let m = &s.meta[j];
            acc += gk * f64::from(m.reward);
            gk *= g;
            if m.terminated {
                return NStepTarget {
                    reward: saturate(acc),
                    n: k,
                    discount: 0.0,
                    terminated: true,
                    last: j,
                };
            }
            let next = if m.truncated || k as usize >= self.n_max {
                None
            } else {
                s.successor(j)
            };
            match next {
                Some(n) => {
                    j = n;
                    k += 1;
                }
                None => {
                    return NStepTarget {
                        reward: saturate(acc),
                        n: k,
                        discount: gk as f32,
                        terminated: false,
                        last: j,
                    };
                }
            }
        }
    }
}

/// `x` as an `f32`, clamped to ±`f32::MAX` instead of rounding to ±∞.
#[inline]
fn saturate(x: f64) -> f32 {
    x.clamp(-f64::from(f32::MAX), f64::from(f32::MAX)) as f32
}
