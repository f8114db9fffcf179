//! # kestrel-pg
//!
//! Policy-gradient learners for Kestrel: generalized advantage estimation, PPO and TRPO,
//! for `Discrete` actions (categorical policy, `Action = usize`) and `Box` actions
//! (Gaussian policy with a state-independent log-std, `Action = Vec<f32>`). The learners
//! know environments only through kestrel-core's [`Env`](kestrel_core::Env) trait and
//! train through its harness ([`TrainOptions`](kestrel_core::TrainOptions),
//! [`TrainReport`](kestrel_core::TrainReport), evaluation, callbacks, run directory).
//!
//! ```
//! use kestrel_core::{Env, EnvError, Info, Space, Step, TrainOptions};
//! use kestrel_pg::ppo::{self, PpoConfig};
//!
//! /// Say `1` to get a reward; episodes last 8 steps.
//! #[derive(Clone)]
//! struct Bandit { t: usize, o: Space, a: Space }
//! impl Env for Bandit {
//!     type Obs = Vec<f32>;
//!     type Action = usize;
//!     fn observation_space(&self) -> &Space { &self.o }
//!     fn action_space(&self) -> &Space { &self.a }
//!     fn reset(&mut self, _: Option<u64>) -> Result<(Vec<f32>, Info), EnvError> {
//!         self.t = 0;
//!         Ok((vec![0.0], Info::new()))
//!     }
//!     fn step(&mut self, a: &usize) -> Result<Step<Vec<f32>>, EnvError> {
//!         self.t += 1;
//!         Ok(Step { obs: vec![0.0], reward: (*a == 1) as u8 as f64, terminated: false,
//!                   truncated: self.t == 8, info: Info::new() })
//!     }
//! }
//! let env = Bandit { t: 0, o: Space::uniform_box(1, -1.0, 1.0)?, a: Space::Discrete(2) };
//! let mut config = PpoConfig::default();
//! config.rollout.n_envs = 2;
//! config.rollout.n_steps = 64;
//! config.learning_rate = 3e-3;
//! let opts = TrainOptions { total_steps: 2048, eval_every: 1024, eval_episodes: 2, ..TrainOptions::default() };
//! let (mut agent, report) = kestrel_pg::train(&config, env.clone(), env, &opts)?;
//! assert_eq!(agent.predict(&[0.0])?, 1);
//! assert_eq!(report.last_eval().unwrap().mean_return, 8.0);
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```
//!
//! ## Training, checkpoints and exact resume
//!
//! PPO and TRPO share one loop, [`PgTrainer`] ([`mod@trainer`]), which collects rollouts
//! from a [`VecEnv`](kestrel_core::vector::VecEnv) in seeded-episode mode and checkpoints
//! at rollout boundaries: networks, Adam state, observation statistics, generators, loop
//! counters and each env copy's current episode, in kestrel-core's checkpoint envelope
//! (the same `run.json` as the off-policy learners') plus one safetensors file. The entry
//! points are the same generic family as kestrel-value's and kestrel-ac's: [`train`],
//! [`train_with_callbacks`], [`trainer()`], [`restore`], [`resume`] (and [`train_vec`] for a
//! caller-built vector env); a resumed run is bit for bit equal to an uninterrupted one.
//!
//! ## Observations
//!
//! The observation layout comes from the env's space ([`ObsLayout`]): a `Box` gets MLPs;
//! `Tuple([Box [c, h, w], Box [d]])` (an image followed by a vector in one flat
//! `Vec<f32>`) gets kestrel-nn's multi-input net for both the actor and the critic: the
//! image through the Nature CNN, the vector through linear 16 + ReLU, concatenated, then
//! the head (docs/papers.md §3).
//!
//! ## Equations
//!
//! - GAE (Schulman et al. 2016, eq. 16): `Â_t = Σ_l (γλ)^l δ_{t+l}`,
//!   `δ_t = r_t + γ V(s_{t+1}) − V(s_t)`; terminals do not bootstrap, truncations bootstrap
//!   from the stored final observation ([`gae()`](fn@gae)).
//! - PPO (Schulman et al. 2017, eq. 7): `L^CLIP = E[min(r Â, clip(r, 1−ε, 1+ε) Â)]`, and the
//!   combined objective of eq. 9 `L^CLIP − c1 L^VF + c2 H` ([`ppo`]).
//! - TRPO (Schulman et al. 2015): maximize `E[r Â]` subject to `E[KL(π_old ‖ π)] ≤ δ`; the
//!   step is `sqrt(2δ / xᵀFx) · x` with `x = F⁻¹g` from conjugate gradient on the
//!   Fisher-vector product `F v = Jᵀ M J v` (a JVP, the head's Fisher `M`, and a VJP),
//!   followed by a backtracking line search ([`trpo`]).
#![warn(missing_docs)]

pub mod dist;
pub mod error;
pub mod gae;
pub mod policy;
pub mod ppo;
pub mod presets;
pub mod rollout;
pub mod trainer;
pub mod trpo;

pub use dist::Head;
pub use error::{PgError, Result};
pub use gae::{GaeOutput, RolloutView, gae};
pub use policy::{ActorCritic, NetConfig, ObsLayout, ObsNorm, PgAction, PgAgent, PgNet, Policy};
pub use ppo::{LrSchedule, PpoConfig};
pub use rollout::Rollout;
pub use trainer::{
    Algorithm, CHECKPOINT_FILE, PgTrainer, RolloutConfig, checkpoint_n_envs, restore, resume,
    resume_with_callbacks, train, train_vec, train_with_callbacks, trainer,
};
pub use trpo::TrpoConfig;
