//! `check_env`: finds what gymnasium's env checker finds.
//!
//! The checker plays random episodes and reports the first defect it sees:
//! - two resets with the same seed giving different observations, or the same seed and
//!   actions giving different trajectories;
//! - an observation outside the observation space (wrong length, out of bounds);
//! - NaN or infinity in an observation or a reward;
//! - an env that accepts `step` after an episode ended without a `reset`;
//! - an env that accepts a malformed action (wrong shape, NaN, index out of range).

use thiserror::Error;

use crate::env::Env;
use crate::error::EnvError;
use crate::seed::{KRng, SeedStream};
use crate::space::SpaceValue;

/// A defect found by [`check_env`].
#[derive(Debug, Clone, PartialEq, Error)]
#[non_exhaustive]
pub enum CheckError {
    /// Two resets with the same seed gave different observations.
    #[error("reset(Some({seed})) is not deterministic: {first:?} then {second:?}")]
    NondeterministicReset {
        /// The seed used.
        seed: u64,
        /// First observation.
        first: Vec<f32>,
        /// Second observation.
        second: Vec<f32>,
    },
    /// The same seed and actions gave different steps.
    #[error("the same seed and actions gave a different trajectory at step {step}")]
    NondeterministicStep {
        /// The step at which the trajectories diverged.
        step: usize,
    },
    /// An observation lies outside the observation space.
    #[error("{when}: observation outside the observation space: {source}")]
    ObsOutOfSpace {
        /// `reset` or `step N`.
        when: String,
        /// What is wrong with it.
        source: EnvError,
    },
    /// A reward is NaN or infinite.
    #[error("step {step}: reward is not finite ({reward})")]
    NonFiniteReward {
        /// The step.
        step: usize,
        /// The reward.
        reward: f64,
    },
    /// The env accepted a step after the episode ended.
    #[error(
        "step after the end of an episode (terminated {terminated}, truncated {truncated}) was accepted: it must return EnvError::NeedsReset"
    )]
    StepAfterDone {
        /// The ending step was terminated.
        terminated: bool,
        /// The ending step was truncated.
        truncated: bool,
    },
    /// The env accepted an action outside the action space.
    #[error("malformed action {action} was accepted: it must be rejected with an error")]
    MalformedActionAccepted {
        /// The action, formatted.
        action: String,
    },
    /// The env returned an error for a valid action.
    #[error("{when}: env returned an error for a valid call: {source}")]
    Env {
        /// `reset` or `step N`.
        when: String,
        /// The error.
        source: EnvError,
    },
    /// The env never ended an episode within the step budget, so the end-of-episode
    /// contract could not be checked.
    #[error("no episode ended within {steps} steps: wrap the env in a TimeLimit")]
    NeverDone {
        /// The step budget.
        steps: usize,
    },
    /// The spaces cannot hold the env's value types.
    #[error("the {which} space does not hold values of the env's {which} type")]
    SpaceTypeMismatch {
        /// `observation` or `action`.
        which: &'static str,
    },
}

/// What [`check_env`] did.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[non_exhaustive]
pub struct CheckReport {
    /// Episodes played to the end.
    pub episodes: usize,
    /// Steps taken in all.
    pub steps: usize,
}

/// Steps the checker plays before it gives up waiting for an episode to end.
pub const CHECK_STEP_BUDGET: usize = 20_000;

/// Checks `env` against the gymnasium contract with random actions drawn from a
/// generator seeded by `seed`. The env is left in an arbitrary state.
pub fn check_env<E>(env: &mut E, seed: u64) -> Result<CheckReport, CheckError>
where
    E: Env + ?Sized,
    E::Obs: SpaceValue,
    E::Action: SpaceValue,
{
    let streams = SeedStream::new(seed);
    let env_seed = streams.seed("check-env");
    check_reset_determinism(env, env_seed)?;
    let first = play_checked_episodes(env, env_seed, &mut streams.rng("actions"))?;
    let second = play_checked_episodes(env, env_seed, &mut streams.rng("actions"))?;
    if let Some(step) = first
        .trace
        .iter()
        .zip(&second.trace)
        .position(|(a, b)| a != b)
    {
        return Err(CheckError::NondeterministicStep { step });
    }
    check_malformed_actions(env, env_seed)?;
    Ok(CheckReport {
        episodes: first.episodes,
        steps: first.trace.len(),
    })
}

fn when_env(when: &str) -> impl FnOnce(EnvError) -> CheckError + '_ {
    move |source| CheckError::Env {
        when: when.to_string(),
        source,
    }
}

fn check_obs<E: Env + ?Sized>(env: &E, obs: &E::Obs, when: &str) -> Result<(), CheckError>
where
    E::Obs: SpaceValue,
{
    let flat = obs.to_flat();
    if let Some((i, v)) = flat.iter().enumerate().find(|(_, v)| !v.is_finite()) {
        return Err(CheckError::ObsOutOfSpace {
            when: when.to_string(),
            source: EnvError::Invalid(format!("observation element {i} is not finite ({v})")),
        });
    }
    obs.check_in(env.observation_space())
        .map_err(|source| CheckError::ObsOutOfSpace {
            when: when.to_string(),
            source,
        })
}

fn check_reset_determinism<E>(env: &mut E, seed: u64) -> Result<(), CheckError>
where
    E: Env + ?Sized,
    E::Obs: SpaceValue,
{
    let (a, _) = env.reset(Some(seed)).map_err(when_env("reset"))?;
    check_obs(env, &a, "reset")?;
    let (b, _) = env.reset(Some(seed)).map_err(when_env("reset"))?;
    let (a, b) = (a.to_flat(), b.to_flat());
    if a.iter()
        .map(|x| x.to_bits())
        .ne(b.iter().map(|x| x.to_bits()))
    {
        return Err(CheckError::NondeterministicReset {
            seed,
            first: a,
            second: b,
        });
    }
    Ok(())
}

struct Played {
    episodes: usize,
    /// (obs bits, reward bits, terminated, truncated) per step.
    trace: Vec<(Vec<u32>, u64, bool, bool)>,
}

/// Plays from `reset(Some(seed))` until two episodes end (or the budget runs out),
/// checking each observation and reward and the end-of-episode contract.
fn play_checked_episodes<E>(env: &mut E, seed: u64, rng: &mut KRng) -> Result<Played, CheckError>
where
    E: Env + ?Sized,
    E::Obs: SpaceValue,
    E::Action: SpaceValue,
{
    let mut played = Played {
        episodes: 0,
        trace: Vec::new(),
    };
    env.reset(Some(seed)).map_err(when_env("reset"))?;
    while played.episodes < 2 && played.trace.len() < CHECK_STEP_BUDGET {
        let action = E::Action::sample_from(env.action_space(), rng)
            .ok_or(CheckError::SpaceTypeMismatch { which: "action" })?;
        let n = played.trace.len();
        let when = format!("step {n}");
        let step = env.step(&action).map_err(|source| CheckError::Env {
            when: when.clone(),
            source,
        })?;
        check_obs(env, &step.obs, &when)?;
        if !step.reward.is_finite() {
            return Err(CheckError::NonFiniteReward {
                step: n,
                reward: step.reward,
            });
        }
        let bits = step.obs.to_flat().iter().map(|x| x.to_bits()).collect();
        played
            .trace
            .push((bits, step.reward.to_bits(), step.terminated, step.truncated));
        if step.done() {
            played.episodes += 1;
            if env.step(&action).is_ok() {
                return Err(CheckError::StepAfterDone {
                    terminated: step.terminated,
                    truncated: step.truncated,
                });
            }
            env.reset(None).map_err(when_env("reset"))?;
        }
    }
    if played.episodes == 0 {
        return Err(CheckError::NeverDone {
            steps: CHECK_STEP_BUDGET,
        });
    }
    Ok(played)
}

fn check_malformed_actions<E>(env: &mut E, seed: u64) -> Result<(), CheckError>
where
    E: Env + ?Sized,
    E::Action: SpaceValue,
{
    for bad in E::Action::malformed(env.action_space()) {
        env.reset(Some(seed)).map_err(when_env("reset"))?;
        if env.step(&bad).is_ok() {
            return Err(CheckError::MalformedActionAccepted {
                action: format!("{bad:?}"),
            });
        }
    }
    env.reset(Some(seed)).map_err(when_env("reset"))?;
    Ok(())
}
