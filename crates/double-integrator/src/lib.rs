//! # kestrel-di
//!
//! A 2-D and 3-D double integrator (a point-mass UAV that integrates acceleration to
//! velocity to position), a workspace with box and sphere obstacles checked along the
//! continuous path of every step, and the four scenarios of the DQN kinodynamic
//! motion-planning paper (docs/papers.md §4, `seeds/kinodynamic-dqn.txt`) as
//! [`kestrel_core::Env`]s, with discrete unit-acceleration actions or continuous
//! accelerations. A benchmark helper runs a policy on random planning instances and
//! draws the paper's success maps.
//!
//! ```
//! use kestrel_core::{Env, check_env};
//! use kestrel_di::{KinoEnv3, Scenario};
//!
//! // Scenario 3 in 3-D: random start and goal, four fixed boxes, 6 discrete actions.
//! let mut env = KinoEnv3::scenario(Scenario::S3)?;
//! let (obs, _) = env.reset(Some(7))?;
//! assert_eq!(obs.len(), 9); // (x, y, z, ẋ, ẏ, ż, goal x, goal y, goal z): eq. 4
//! let step = env.step(&0)?; // +x at 1 m/s² for 0.1 s
//! assert!((step.obs[3] - 0.1).abs() < 1e-6); // ẋ = 0.1 m/s
//! assert!(step.reward < 0.0); // −distance to the goal centre (eq. 3)
//! check_env(&mut env, 0)?;
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```
//!
//! ## Equations
//!
//! **Dynamics** (seed eq. 14): `ṗ = v`, `v̇ = u` on each axis. The command is held
//! over a step, so the discretization is exact ([`step_exact`]):
//!
//! ```text
//! p' = p + v·dt + ½·u·dt²        v' = v + u·dt
//! ```
//!
//! With the defaults `dt = 0.1 s` and a unit action `u = +1 m/s²` from rest, one step
//! moves 0.005 m and gains 0.1 m/s.
//!
//! **Valid set** `X_valid` (seed §III.A): position in the workspace (`[0, 10]^D` m),
//! `|vᵢ| ≤ 2 m/s` on every axis, position in no obstacle. A step is valid if its whole
//! path — a parabola per axis — stays in the valid set ([`World::check_arc`]): the
//! workspace and boxes are checked exactly, spheres by a provably conservative
//! subdivision (see [`geometry`]). A step that crosses a thin wall between two valid
//! end points is therefore a violation.
//!
//! **Reward** (seed eq. 3), for a transition `s → s'`:
//!
//! ```text
//! R(s, a, s') = +1000                    if s' ∈ X_goal   (‖p' − g‖ ≤ 0.5 m)
//!               −1000                    if the step leaves X_valid
//!               −‖p' − g‖                otherwise
//! ```
//!
//! Both first cases end the episode (terminated); otherwise it is truncated after 400
//! steps. The goal ball lies inside the valid set, so a violating step never counts as
//! reaching it.
//!
//! **States** (seed eq. 4, 5): scenario 1 observes `(p, v)` (6-D; 4-D in 2-D);
//! scenarios 2 and 3 add the goal centre `g` (9-D; 6-D); scenario 4 adds the centre
//! of its randomly placed obstacle (12-D; 8-D).
//!
//! | scenario | start | goal | obstacles | obs (3-D / 2-D) |
//! |---|---|---|---|---|
//! | [`Scenario::S1`] | fixed (1, 1, 1) | fixed (9, 9, 9) | none | 6 / 4 |
//! | [`Scenario::S2`] | random, at rest | random | none | 9 / 6 |
//! | [`Scenario::S3`] | random, at rest | random | 4 fixed boxes | 9 / 6 |
//! | [`Scenario::S4`] | random, at rest | random | 1 cube (2 m), random | 12 / 8 |
//!
//! Observations are raw metres and m/s by default: positions span 0–10 and
//! velocities ±2, so a network benefits from [`KinoConfig::normalize_obs`] (positions
//! to `[−1, 1]` by the workspace, velocities by the speed bound) or a
//! `NormalizeObservation` wrapper.
//!
//! ## Baseline
//!
//! [`pd_action`], an obstacle-unaware velocity-tracking rule, on the benchmark (1000
//! instances from random starts at rest, seed 0; `cargo run --release -p kestrel-di
//! --example di_benchmark`):
//!
//! | scenario | 2-D | 3-D | paper's DQN (3-D) |
//! |---|---|---|---|
//! | S1 | 100.0% | 100.0% | 86% |
//! | S2 | 100.0% | 100.0% | 97% (91% with a fixed goal) |
//! | S3 | 42.9% | 56.3% | 91% |
//! | S4 | 87.3% | 95.6% | 71% |
//!
//! The obstacle-free scenarios are easy for a hand-written rule; the obstacles are
//! what a learned planner must handle.
//!
//! ## Env names (CLI)
//!
//! `di-s1` … `di-s4` (3-D), `di2d-s1` … `di2d-s4` (2-D), and the same with `-cont`
//! for continuous actions; see [`registry`].
#![warn(missing_docs)]

pub mod benchmark;
pub mod dynamics;
pub mod env;
pub mod error;
pub mod geometry;
pub mod registry;
pub mod scenario;
mod serde_arr;
pub mod world;

pub use benchmark::{
    BenchmarkReport, BenchmarkSpec, InstanceResult, Projection, SuccessMapOptions, pd_action,
    pd_policy, run_continuous, run_discrete,
};
pub use dynamics::{Arc, State, checked_step, step_exact};
pub use env::{
    ActionMode, Continuous, Discrete, INFO_VIOLATION, KinoEnv, KinoEnv2, KinoEnv2Continuous,
    KinoEnv3, KinoEnv3Continuous, Outcome, ResetOptions,
};
pub use error::DiError;
pub use geometry::{Aabb, Obstacle, Sphere};
pub use registry::{
    CONTINUOUS_ENV_NAMES, DISCRETE_ENV_NAMES, ENV_DESCRIPTIONS, EnvName, agent_config,
    make_continuous, make_discrete,
};
pub use scenario::{GoalSpec, KinoConfig, Scenario, StartSpec};
pub use world::{Violation, World};
