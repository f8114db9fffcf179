//! # kestrel-value
//!
//! Value-based learners for discrete actions: DQN (Mnih et al. 2015) and Double DQN
//! (van Hasselt et al. 2016), with the options both share — a dueling head (Wang et al.
//! 2016), prioritized replay (Schaul et al. 2016, from `kestrel-replay`), episode-aware
//! n-step targets, Huber or MSE loss, hard or Polyak target updates, gradient-norm
//! clipping, train frequency, learning starts and gradient steps per update — and
//! ε-greedy exploration schedules (linear over a fraction of training, or exponential).
//!
//! Q-networks come from `kestrel-nn`: an MLP for vector observations, and the multi-input
//! Nature-CNN net for image + vector observations (docs/papers.md §3). The env's observation
//! space declares which: a `Box` gets the MLP, `Tuple([Box [c, h, w], Box [d]])` the
//! multi-input net, so the same agent code runs on both.
//!
//! Training goes through `kestrel-core`'s harness: greedy evaluation every
//! `eval_every` steps, CSV logs and checkpoints in a `RunDir`, early stopping, and exact
//! resume: the shared off-policy loop of kestrel-core ([`DqnTrainer`] is
//! [`OffPolicyLoop`](kestrel_core::OffPolicyLoop) over [`Dqn`]), through the same generic
//! [`train`], [`trainer`], [`restore`] and [`resume`] as every actor-critic learner.
//!
//! ```
//! use kestrel_core::{Env, EnvError, Info, Space, Step, TrainOptions};
//! use kestrel_value::{DqnConfig, EpsilonSchedule, TargetUpdate, ddqn, train};
//!
//! /// A chain of 5 states: action 1 moves right, action 0 left; reaching the right end
//! /// pays +1 and ends the episode; 20 steps truncate it.
//! struct Chain { x: usize, t: usize, o: Space, a: Space }
//! impl Env for Chain {
//!     type Obs = Vec<f32>;
//!     type Action = usize;
//!     fn observation_space(&self) -> &Space { &self.o }
//!     fn action_space(&self) -> &Space { &self.a }
//!     fn reset(&mut self, _: Option<u64>) -> Result<(Vec<f32>, Info), EnvError> {
//!         (self.x, self.t) = (0, 0);
//!         Ok((vec![0.0], Info::new()))
//!     }
//!     fn step(&mut self, a: &usize) -> Result<Step<Vec<f32>>, EnvError> {
//!         self.x = if *a == 1 { self.x + 1 } else { self.x.saturating_sub(1) };
//!         self.t += 1;
//!         let terminated = self.x == 4;
//!         Ok(Step { obs: vec![self.x as f32 / 4.0], reward: f64::from(u8::from(terminated)),
//!                   terminated, truncated: self.t == 20, info: Info::new() })
//!     }
//! }
//! let chain = || Chain { x: 0, t: 0, o: Space::uniform_box(1, 0.0, 1.0).unwrap(),
//!                        a: Space::Discrete(2) };
//!
//! let mut cfg = DqnConfig::default();
//! cfg.net.hidden = vec![16];
//! cfg.lr = 1e-2;
//! cfg.learning_starts = 100;
//! cfg.train_freq = 1;
//! cfg.target_update = TargetUpdate::Hard { every: 50 };
//! cfg.exploration = EpsilonSchedule::linear(1.0, 0.05, 0.5);
//! let opts = TrainOptions { total_steps: 1_500, eval_every: 500, eval_episodes: 2,
//!                           ..TrainOptions::default() };
//! let (mut agent, report) = train(&ddqn::config(&cfg), chain(), chain(), &opts)?;
//! assert_eq!(report.steps, 1_500);
//! assert_eq!(agent.predict(&[0.0])?, 1); // go right
//! # Ok::<(), kestrel_value::ValueError>(())
//! ```
//!
//! ## Equations
//!
//! With the replay batch's n-step reward sum `R = Σ_{k<n} γ^k r_{t+k}` and discount
//! `D = γ^n (1 − terminated)` (bootstrapping on truncation, never on termination):
//!
//! * DQN target (Mnih et al. 2015, Alg. 1 / eq. 2; van Hasselt et al. 2016, eq. 3):
//!   `y = R + D · max_a' Q(s', a'; θ⁻)` — [`dqn_target`];
//! * Double-DQN target (van Hasselt et al. 2016, eq. 4):
//!   `y = R + D · Q(s', argmax_a' Q(s', a'; θ); θ⁻)` — [`double_dqn_target`];
//! * loss `L = (1/B) Σ_i w_i ℓ(Q(s_i, a_i; θ) − y_i)`, ℓ Huber or squared error, `w_i` the
//!   PER importance weights `(N·P(i))^−β / max_j w_j` (Schaul et al. 2016, eq. 2), and new
//!   priorities `p_i = (|δ_i| + ε)^α`;
//! * dueling aggregation (Wang et al. 2016, eq. 9):
//!   `Q(s, a) = V(s) + A(s, a) − (1/|A|) Σ_a' A(s, a')` — [`dueling_aggregate`];
//! * target update `θ⁻ ← θ` every k steps, or `θ⁻ ← τθ + (1 − τ)θ⁻`;
//! * ε-greedy with `ε(t) = ε0 + (ε1 − ε0) · min(1, t / (f·T))` or
//!   `ε(t) = ε1 + (ε0 − ε1) · λ^t` — [`EpsilonSchedule`].
//!
//! ## Presets
//!
//! [`DqnConfig::mnih2015`] (the default), [`DqnConfig::corridor`] (docs/papers.md §3: ε 0.9 →
//! 0.01 over 60%, lr 1e-4, batch 64, buffer 50k, early stopping), [`DqnConfig::kinodynamic`]
//! (§4: 4 × 512, lr 5e-4, γ 0.9, ε 1.0 → 0.05 over 90%, PER α 0.6 β 0.4, update every
//! 1024 steps), [`DqnConfig::kinodynamic_small`] (§4 at a 300k-step budget: 128-128, Huber,
//! ≥ 90% on the scenario-2 benchmark), [`DqnConfig::tracking`] (§5: lr 1e-3, buffer 50k, batch 32, ε 1.0 → 0.01),
//! [`DqnConfig::cartpole`] (rl-zoo's tuned CartPole values). `.double()` switches any of
//! them to Double DQN.
#![warn(missing_docs)]

pub mod ddqn;
pub mod dqn;
pub mod error;
pub mod presets;
pub mod qnet;
pub mod schedule;

pub use ddqn::double_dqn_target;
pub use dqn::{
    Dqn, DqnAgent, DqnConfig, DqnTrainer, EarlyStop, KINODYNAMIC_SMALL_STEPS, TargetRule,
    TargetUpdate, TdLoss, UpdateStats, dqn_target,
};
pub use error::ValueError;
pub use kestrel_core::offpolicy::{
    restore, resume, resume_with_callbacks, train, train_with_callbacks, trainer,
};
pub use qnet::{ObsLayout, QNetConfig, QNetwork, dueling_aggregate, dueling_backward};
pub use schedule::EpsilonSchedule;
