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

pub use kestrel_classic as classic;
pub use kestrel_core as core;
pub use kestrel_di as di;
pub use kestrel_quad as quad;

pub mod registry;
