//! # kestrel-ac
//!
//! Off-policy actor-critic learners for continuous control, each in one file that reads
//! top to bottom like its paper: [`ddpg`], [`td3`], [`itd3`], [`sd3`], [`etgl`] and [`sac`].
//! All are trained by kestrel-core's one off-policy loop
//! ([`OffPolicyLoop`](kestrel_core::OffPolicyLoop), the same loop as DQN's) over any
//! `E: Env<Obs = Vec<f32>, Action = Vec<f32>>` with a bounded box action space: actors output
//! `tanh` values in `[-1, 1]` and [`ActionScaler`] maps them to the env's bounds.
//!
//! One family of generic entry points serves every algorithm, chosen by its config type:
//! [`train`] / [`train_with_callbacks`] (a whole run), [`trainer`] (an [`OffPolicyTrainer`]
//! to step with `run_until` and checkpoint with `checkpoint` / `write_checkpoint`),
//! [`restore`] (from a [`RunCheckpoint`](kestrel_core::RunCheckpoint)) and [`resume`] (from
//! the run directory of `TrainOptions::run_dir`). A resumed run equals the uninterrupted one
//! bit for bit (see [`offpolicy`]).
//!
//! ```
//! use kestrel_ac::td3;
//! use kestrel_core::StopAtReturn;
//! use kestrel_core::TrainOptions;
//!
//! let mut cfg = td3::Td3Config::fast();
//! cfg.off.learning_starts = 100;
//! let opts = TrainOptions { total_steps: 300, eval_every: 300, eval_episodes: 1, ..TrainOptions::default() };
//! let env = kestrel_classic::make_pendulum();
//! let eval_env = kestrel_classic::make_pendulum();
//! let (mut agent, report) = kestrel_ac::train(&cfg, env, eval_env, &opts)?;
//! assert_eq!(report.steps, 300);
//! let a = agent.predict(&[1.0, 0.0, 0.0])?;
//! assert!(a[0].abs() <= 2.0);
//! # Ok::<(), kestrel_ac::AcError>(())
//! ```
#![warn(missing_docs)]

pub mod agent;
pub mod common;
pub mod ddpg;
pub mod etgl;
pub mod itd3;
pub mod offpolicy;
pub mod presets;
pub mod sac;
pub mod sd3;
pub mod td3;

pub use agent::{Agent, Policy};
pub use common::{AcError, ActionScaler, Critic, Noise, NoiseConfig};
pub use kestrel_core::offpolicy::{
    restore, resume, resume_with_callbacks, train, train_with_callbacks, trainer,
};
pub use offpolicy::{ActorCritic, ContinuousEnv, OffPolicyConfig, OffPolicyTrainer};
