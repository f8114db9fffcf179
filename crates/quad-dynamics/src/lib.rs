//! # kestrel-quad
//!
//! A 6-DOF quadrotor simulator.
#![warn(missing_docs)]

pub mod baseline;
pub mod control;
pub mod dynamics;
pub mod error;
pub mod hover;
pub mod interface;
pub mod params;
pub mod target;

pub use baseline::{BaselineReport, PidAgent, evaluate_pid_on_hover, evaluate_pid_on_target};
pub use control::{CascadeConfig, CascadePid, Mixer, Pid, PidGains, YawMode};
pub use dynamics::{CommandPolicy, QuadSim, QuadState, SimConfig, Wrench};
pub use error::QuadError;
pub use hover::{CrazyflieHoverEnv, HoverConfig};
pub use interface::{
    AttitudeCommand, AttitudeInterface, AttitudeLimits, InterfaceConfig, VelocityCommand,
    VelocityInterface, VelocityLimits,
};
pub use params::{Layout, QuadParams, crazyflie2, seed_quadcopter};
pub use target::{QuadTargetConfig, QuadTargetEnv, normalize_rotor_speeds};
