//! Double DQN (van Hasselt, Guez and Silver 2016, "Deep reinforcement learning with double
//! Q-learning"): the online network θ selects the next action, the target network θ⁻
//! evaluates it (eq. 4):
//!
//! ```text
//! y = r + γ^n (1 − d) Q(s', argmax_a' Q(s', a'; θ); θ⁻)        (Double DQN)
//! y = r + γ^n (1 − d) max_a' Q(s', a'; θ⁻)                      (DQN, for comparison)
//! ```
//!
//! Everything else — replay, PER, n-step, dueling, loss, target updates, the training loop —
//! is DQN's ([`crate::dqn`]); the target rule is the only difference
//! ([`TargetRule::Double`]).

use kestrel_nn::Tensor;

use crate::dqn::{DqnConfig, TargetRule, check_target_inputs};
use crate::error::ValueError;

/// The Double-DQN target (van Hasselt et al. 2016, eq. 4), one per row:
/// `a*_i = argmax_a' Q(s'_i, a'; θ)` (first on ties) and
/// `y_i = r_i + discount_i · Q(s'_i, a*_i; θ⁻)`, with `discount_i = γ^n (1 − terminated)`.
/// `q_next_online` is `Q(s', ·; θ)` and `q_next_target` is `Q(s', ·; θ⁻)`, both `[b, |A|]`.
pub fn double_dqn_target(
    rewards: &[f32],
    discounts: &[f32],
    q_next_online: &Tensor,
    q_next_target: &Tensor,
) -> Result<Vec<f32>, ValueError> {
    check_target_inputs(rewards, discounts, q_next_online, Some(q_next_target))?;
    let a_star = q_next_online.argmax_rows(); // the online net selects ...
    let q_eval = q_next_target.gather_cols(&a_star)?; // ... the target net evaluates
    Ok(rewards
        .iter()
        .zip(discounts)
        .zip(q_eval.data())
        .map(|((&r, &d), &q)| r + d * q)
        .collect())
}

/// `config` with the Double-DQN target rule.
pub fn config(config: &DqnConfig) -> DqnConfig {
    let mut c = config.clone();
    c.target = TargetRule::Double;
    c
}
