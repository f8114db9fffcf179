//! One [`Policy`] for every trained agent, loaded from a run directory.
//!
//! `kestrel train --run-dir DIR` (and every run of `reproduce` and `sweep`) leaves a
//! `run.toml` naming the env and the algorithm, and a final checkpoint under
//! `checkpoint/`. [`Policy::load`] reads both and rebuilds the agent of the right family:
//! DQN and Double DQN, the six actor-critics, or PPO and TRPO (discrete or continuous).
//! Evaluation, reports and pictures then work the same for every algorithm.
//!
//! ```no_run
//! use kestrel::policy::Policy;
//!
//! let mut policy = Policy::load("runs/dqn-cartpole".as_ref())?;
//! let action = policy.discrete(&[0.0, 0.1, 0.0, -0.1])?;
//! # Ok::<(), Box<dyn std::error::Error + Send + Sync>>(())
//! ```

use std::path::Path;

use kestrel_ac::Agent as AcAgent;
use kestrel_pg::PgAgent;
use kestrel_value::DqnAgent;

use crate::error::{BoxError, Error};
use crate::registry::{AnyEnv, make_env};
use crate::train::RunSpec;

/// A trained agent of any family, acting greedily (deterministically).
#[derive(Debug, Clone)]
#[non_exhaustive]
pub enum Policy {
    /// DQN or Double DQN.
    Value(Box<DqnAgent>),
    /// DDPG, TD3, I-TD3, SD3, ETGL-DDPG or SAC.
    ActorCritic(Box<AcAgent>),
    /// PPO or TRPO on discrete actions.
    PgDiscrete(Box<PgAgent<usize>>),
    /// PPO or TRPO on box actions.
    PgContinuous(Box<PgAgent<Vec<f32>>>),
}

/// The file (under the run directory's `checkpoint/`) that a run of `algo` writes its
/// last checkpoint to, or `None` for an unknown algorithm.
pub fn checkpoint_file(algo: &str) -> Option<&'static str> {
    match algo {
        "dqn" | "ddqn" => Some(kestrel_value::dqn::AGENT_FILE),
        "ddpg" | "td3" | "itd3" | "sd3" | "etgl" | "sac" => Some(kestrel_ac::offpolicy::AGENT_FILE),
        "ppo" | "trpo" => Some(kestrel_pg::CHECKPOINT_FILE),
        _ => None,
    }
}

impl Policy {
    /// Loads the policy of the run in `dir` from its last checkpoint.
    pub fn load(dir: &Path) -> Result<Self, Error> {
        Self::load_from(dir, "checkpoint")
    }

    /// Loads the policy that the off-policy loop kept at the run's best evaluation
    /// (`RUN/best/`, [`kestrel_core::offpolicy::BEST_DIR`]); an error naming the folder if
    /// the run has none (a PPO or TRPO run, or one without evaluations).
    pub fn load_best(dir: &Path) -> Result<Self, Error> {
        Self::load_from(dir, kestrel_core::offpolicy::BEST_DIR)
    }

    fn load_from(dir: &Path, folder: &str) -> Result<Self, Error> {
        let spec = RunSpec::read(dir).map_err(|e| Error::run(dir, e))?;
        let file = checkpoint_file(&spec.algo).ok_or_else(|| Error::UnknownName {
            what: "algorithm",
            name: spec.algo.clone(),
            known: crate::train::ALGOS
                .iter()
                .map(|a| a.0)
                .collect::<Vec<_>>()
                .join(", "),
        })?;
        let p = dir.join(folder).join(file);
        if !p.is_file() {
            let why = if folder == "checkpoint" {
                "the run has not written one yet"
            } else {
                "the run kept no best policy: only off-policy runs with a run directory and \
                 evaluations keep one"
            };
            return Err(Error::run(
                dir,
                format!("no policy {} ({why})", p.display()),
            ));
        }
        Ok(match spec.algo.as_str() {
            "dqn" | "ddqn" => Policy::Value(Box::new(
                DqnAgent::load(&p).map_err(|e| Error::run(dir, e))?,
            )),
            "ppo" | "trpo" => {
                let ck = kestrel_nn::Checkpoint::load(&p).map_err(|e| Error::run(dir, e))?;
                match make_env(&spec.env).map_err(|e| Error::run(dir, e))? {
                    AnyEnv::Discrete(_) => Policy::PgDiscrete(Box::new(
                        PgAgent::from_checkpoint(&ck, 0).map_err(|e| Error::run(dir, e))?,
                    )),
                    AnyEnv::Continuous(_) => Policy::PgContinuous(Box::new(
                        PgAgent::from_checkpoint(&ck, 0).map_err(|e| Error::run(dir, e))?,
                    )),
                }
            }
            // The six actor-critics (checkpoint_file knows no other algorithm).
            _ => Policy::ActorCritic(Box::new(AcAgent::load(&p).map_err(|e| Error::run(dir, e))?)),
        })
    }

    /// The algorithm family, for messages.
    pub fn family(&self) -> &'static str {
        match self {
            Policy::Value(_) => "value",
            Policy::ActorCritic(_) => "actor-critic",
            Policy::PgDiscrete(_) | Policy::PgContinuous(_) => "policy-gradient",
        }
    }

    /// True if the policy acts with discrete actions.
    pub fn is_discrete(&self) -> bool {
        matches!(self, Policy::Value(_) | Policy::PgDiscrete(_))
    }

    /// The greedy discrete action for `obs`; an error for a policy with box actions or an
    /// observation of the wrong length or with a NaN.
    pub fn discrete(&mut self, obs: &[f32]) -> Result<usize, BoxError> {
        match self {
            Policy::Value(a) => Ok(a.predict(obs)?),
            Policy::PgDiscrete(a) => Ok(a.predict(obs)?),
            _ => Err(format!(
                "a {} policy with box actions has no discrete action",
                self.family()
            )
            .into()),
        }
    }

    /// The deterministic box action for `obs`, in the env's units; an error for a policy
    /// with discrete actions.
    pub fn continuous(&mut self, obs: &[f32]) -> Result<Vec<f32>, BoxError> {
        match self {
            Policy::ActorCritic(a) => Ok(a.predict(obs)?),
            Policy::PgContinuous(a) => Ok(a.predict(obs)?),
            _ => Err("a policy with discrete actions has no box action".into()),
        }
    }
}
