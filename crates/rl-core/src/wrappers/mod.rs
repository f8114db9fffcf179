//! Wrappers: each takes an env and gives an env with one behaviour changed.
//!
//! | wrapper | changes |
//! |---|---|
//! | [`TimeLimit`] | truncates (never terminates) after `max_steps` |
//! | [`ActionRepeat`] | repeats an action `k` times, sums the rewards, stops at the end of the episode |
//! | [`FrameStack`] | stacks the last `k` observations, oldest first |
//! | [`ClipAction`] | clips box actions to the bounds instead of passing them on |
//! | [`RescaleAction`] | exposes actions in `[low, high]` (usually `[-1, 1]`) and maps them to the env's bounds |
//! | [`NormalizeObservation`] | normalizes observations with a running mean and variance (Welford) |

mod action_repeat;
mod clip_action;
mod frame_stack;
mod normalize_obs;
mod rescale_action;
mod time_limit;

pub use action_repeat::ActionRepeat;
pub use clip_action::ClipAction;
pub use frame_stack::FrameStack;
pub use normalize_obs::{NormalizeObservation, RunningMeanStd};
pub use rescale_action::RescaleAction;
pub use time_limit::TimeLimit;

use crate::error::{EnvError, Result};
use crate::space::{BoxSpace, Space};

/// The box inside `space`, or a config error naming the wrapper that needs one.
pub(crate) fn require_box<'a>(space: &'a Space, wrapper: &str) -> Result<&'a BoxSpace> {
    space
        .as_box()
        .ok_or_else(|| EnvError::Config(format!("{wrapper} needs a box space, got {space:?}")))
}

#[cfg(test)]
pub(crate) mod testenv {
    //! A scripted env for wrapper tests: the observation is `[t, x]` where `t` counts steps
    //! and `x` the sum of actions; the reward is the step number; it terminates at
    //! `terminate_at` steps.
    use crate::env::{Env, Info, Step};
    use crate::error::{EnvError, Result};
    use crate::space::Space;

    pub struct Counter {
        pub t: usize,
        pub x: f32,
        pub terminate_at: usize,
        pub live: bool,
        obs_space: Space,
        act_space: Space,
    }

    impl Counter {
        pub fn new(terminate_at: usize) -> Self {
            Self {
                t: 0,
                x: 0.0,
                terminate_at,
                live: false,
                obs_space: Space::uniform_box(2, -1e9, 1e9).unwrap(),
                act_space: Space::uniform_box(1, -2.0, 2.0).unwrap(),
            }
        }
    }

    impl Env for Counter {
        type Obs = Vec<f32>;
        type Action = Vec<f32>;
        fn observation_space(&self) -> &Space {
            &self.obs_space
        }
        fn action_space(&self) -> &Space {
            &self.act_space
        }
        fn reset(&mut self, seed: Option<u64>) -> Result<(Vec<f32>, Info)> {
            self.t = 0;
            self.x = seed.unwrap_or(0) as f32;
            self.live = true;
            Ok((vec![0.0, self.x], Info::new()))
        }
        fn step(&mut self, a: &Vec<f32>) -> Result<Step<Vec<f32>>> {
            if !self.live {
                return Err(EnvError::NeedsReset);
            }
            self.act_space.check_flat(a)?;
            self.t += 1;
            self.x += a[0];
            let terminated = self.t >= self.terminate_at;
            self.live = !terminated;
            Ok(Step {
                obs: vec![self.t as f32, self.x],
                reward: self.t as f64,
                terminated,
                truncated: false,
                info: Info::new().with("t", self.t as f64),
            })
        }
    }
}
