//! # kestrel
//!
//! Reinforcement learning for drones, as a workspace of small crates that each stand
//! alone. This facade re-exports them and holds the `kestrel` command-line tool and its
//! registry of environments.
//!
//! | crate | re-exported as | what it holds |
//! |---|---|---|
//! | kestrel-core | [`core`] | `Env`, spaces, wrappers, vector envs, `check_env`, seeding, stats, harness |
//! | kestrel-classic | [`classic`] | Pendulum-v1, CartPole-v1, MountainCarContinuous-v0 (gymnasium-exact) |
//! | kestrel-quad | [`quad`] | 6-DOF quadrotor, RK4, cascaded PID, quad-target and Crazyflie hover tasks |
//! | kestrel-di | [`di`] | 2-D/3-D double integrator, the four kinodynamic scenarios |
//! | kestrel-raycast | [`raycast`] | depth camera, analytic ray casts, swept spheres, BVH scenes |
//! | kestrel-corridor | [`corridor`] | thesis corridor, dynamic corridor, I-TD3 channel, tracking arena |
//! | kestrel-nn | [`nn`] | tensors, layers, conv, losses, Adam, PyTorch-compatible checkpoints |
//! | kestrel-replay | [`replay`] | uniform, prioritized, dual-goal and n-step replay |
//! | kestrel-value | [`value`] | DQN, Double DQN |
//! | kestrel-ac | [`ac`] | DDPG, TD3, I-TD3, SD3, ETGL-DDPG, SAC |
//! | kestrel-pg | [`pg`] | PPO, TRPO, GAE |
//!
//! ```
//! use kestrel::registry;
//!
//! let mut env = registry::make_env("pendulum")?;
//! let report = env.check(0)?;
//! assert!(report.steps > 0);
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```
#![warn(missing_docs)]

pub use kestrel_ac as ac;
pub use kestrel_classic as classic;
pub use kestrel_core as core;
pub use kestrel_corridor as corridor;
pub use kestrel_di as di;
pub use kestrel_nn as nn;
pub use kestrel_pg as pg;
pub use kestrel_quad as quad;
pub use kestrel_raycast as raycast;
pub use kestrel_replay as replay;
pub use kestrel_value as value;

pub mod classifier;
pub mod error;
pub mod eval;
pub mod plot;
pub mod policy;
pub mod progress;
pub mod registry;
pub mod report;
pub mod reproduce;
pub mod sweep;
pub mod train;

pub use error::Error;
