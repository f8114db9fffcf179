//! # kestrel-quad
//!
//! A 6-DOF quadrotor simulator.
#![warn(missing_docs)]

pub mod control;
pub mod dynamics;
pub mod error;
pub mod interface;
pub mod params;

pub use control::{CascadeConfig, CascadePid, Mixer, Pid, PidGains, YawMode};
pub use dynamics::{CommandPolicy, QuadSim, QuadState, SimConfig, Wrench};
pub use error::QuadError;
pub use interface::{
    AttitudeCommand, AttitudeInterface, AttitudeLimits, InterfaceConfig, VelocityCommand,
    VelocityInterface, VelocityLimits,
};
pub use params::{Layout, QuadParams, crazyflie2, seed_quadcopter};
