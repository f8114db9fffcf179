//! # kestrel-core
//!
//! The foundation every Kestrel crate builds on: the [`Env`] trait with gymnasium
//! semantics, [`Space`]s, wrappers, vector envs, an env checker, seeding, run
//! statistics and the shared training harness.
//!
//! Algorithm crates (kestrel-value, kestrel-ac, kestrel-pg) know environments only
//! through this crate's traits, and environment crates know nothing of networks.
//!
//! ```
//! use kestrel_core::{Env, EnvError, Info, Space, Step};
//!
//! /// A one-dimensional walk: move left or right; the episode ends at ±3.
//! struct Walk { x: i32, space_o: Space, space_a: Space, live: bool }
//!
//! impl Env for Walk {
//!     type Obs = Vec<f32>;
//!     type Action = usize;
//!     fn observation_space(&self) -> &Space { &self.space_o }
//!     fn action_space(&self) -> &Space { &self.space_a }
//!     fn reset(&mut self, _seed: Option<u64>) -> Result<(Vec<f32>, Info), EnvError> {
//!         self.x = 0;
//!         self.live = true;
//!         Ok((vec![0.0], Info::new()))
//!     }
//!     fn step(&mut self, a: &usize) -> Result<Step<Vec<f32>>, EnvError> {
//!         if !self.live { return Err(EnvError::NeedsReset); }
//!         if *a >= 2 { return Err(EnvError::InvalidDiscreteAction { action: *a, n: 2 }); }
//!         self.x += if *a == 1 { 1 } else { -1 };
//!         let terminated = self.x.abs() == 3;
//!         self.live = !terminated;
//!         Ok(Step { obs: vec![self.x as f32], reward: -1.0, terminated, truncated: false, info: Info::new() })
//!     }
//! }
//!
//! let mut env = Walk {
//!     x: 0,
//!     space_o: Space::uniform_box(1, -3.0, 3.0)?,
//!     space_a: Space::Discrete(2),
//!     live: false,
//! };
//! env.reset(Some(0))?;
//! let mut steps = 0;
//! loop {
//!     steps += 1;
//!     if env.step(&1)?.done() { break; }
//! }
//! assert_eq!(steps, 3);
//! kestrel_core::check_env(&mut env, 0)?;
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```
#![warn(missing_docs)]

pub mod check;
pub mod checkpoint;
pub mod config;
pub mod env;
pub mod error;
pub mod harness;
pub mod offpolicy;
pub mod resume;
pub mod seed;
pub mod space;
pub mod stats;
pub mod vector;
pub mod wrappers;

pub use check::{CheckError, CheckReport, check_env};
pub use checkpoint::{CheckpointError, RunCheckpoint, RunEnvelope, fnv1a};
pub use config::ConfigError;
pub use env::{DynContinuousEnv, DynDiscreteEnv, Env, Info, Step};
pub use error::{EnvError, Result};
pub use harness::{
    Callback, Control, EpisodeRecord, EvalRecord, RunDir, StopAtReturn, TrainOptions, TrainReport,
    evaluate,
};
pub use offpolicy::{OffPolicyAlgorithm, OffPolicyLoop, TrainError};
pub use seed::{KRng, SeedStream};
pub use space::{BoxSpace, ObsLayout, Space, SpaceValue};
