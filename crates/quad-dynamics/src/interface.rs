//! Higher-level action interfaces flown through the PID inner loop: attitude + climb rate
//! (docs/papers.md §1) and world velocity. Another crate (corridor-world) holds one of these
//! next to its own world and calls [`AttitudeInterface::apply`] once per control period.

use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

use crate::control::{CascadeConfig, CascadePid, YawMode};
use crate::dynamics::{CommandPolicy, QuadSim, QuadState, SimConfig};
use crate::error::QuadError;
use crate::params::QuadParams;

/// Maps a normalized action in `[-1, 1]` to a set point: NaN is an error; a value outside
/// `[-1, 1]` is an error or is clipped, as `policy` says.
fn unit(value: f64, index: usize, policy: CommandPolicy) -> Result<f64, QuadError> {
    if !value.is_finite() {
        return Err(QuadError::NonFiniteCommand { index, value });
    }
    if !(-1.0..=1.0).contains(&value) {
        return match policy {
            CommandPolicy::Clip => Ok(value.clamp(-1.0, 1.0)),
            _ => Err(QuadError::CommandOutOfRange {
                index,
                value,
                low: -1.0,
                high: 1.0,
            }),
        };
    }
    Ok(value)
}

/// Limits of the attitude interface. `Default` is docs/papers.md §1: max tilt 25°, max yaw rate
/// 90°/s, max climb rate 1.5 m/s (paper).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[non_exhaustive]
pub struct AttitudeLimits {
    /// Largest roll or pitch set point (rad).
    pub max_tilt: f64,
    /// Largest yaw-rate set point (rad/s).
    pub max_yaw_rate: f64,
    /// Largest climb (or descent) rate set point (m/s).
    pub max_climb_rate: f64,
}

impl Default for AttitudeLimits {
    fn default() -> Self {
        Self {
            max_tilt: 25f64.to_radians(),
            max_yaw_rate: 90f64.to_radians(),
            max_climb_rate: 1.5,
        }
    }
}

/// An attitude + climb-rate set point.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct AttitudeCommand {
    /// Roll set point φ (rad). Positive roll tilts the thrust toward −y (body right).
    pub roll: f64,
    /// Pitch set point θ (rad). Positive pitch tilts the thrust toward +x (body forward).
    pub pitch: f64,
    /// Yaw rate set point (rad/s, about world z).
    pub yaw_rate: f64,
    /// Climb rate set point (m/s, world z).
    pub climb_rate: f64,
}

impl AttitudeCommand {
    /// The set point for a normalized action `[pitch, roll, yaw rate, climb] ∈ [-1, 1]^4`
    /// (docs/papers.md §1 order), scaled by `limits`.
    pub fn from_normalized(
        action: [f64; 4],
        limits: &AttitudeLimits,
        policy: CommandPolicy,
    ) -> Result<Self, QuadError> {
        Ok(Self {
            pitch: unit(action[0], 0, policy)? * limits.max_tilt,
            roll: unit(action[1], 1, policy)? * limits.max_tilt,
            yaw_rate: unit(action[2], 2, policy)? * limits.max_yaw_rate,
            climb_rate: unit(action[3], 3, policy)? * limits.max_climb_rate,
        })
    }
}

/// Limits of the velocity interface (ours).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[non_exhaustive]
pub struct VelocityLimits {
    /// Largest horizontal velocity component (m/s). Default 2.
    pub max_horizontal_speed: f64,
    /// Largest vertical velocity (m/s). Default 1.5.
    pub max_vertical_speed: f64,
    /// Largest yaw rate (rad/s). Default 90°/s.
    pub max_yaw_rate: f64,
}

impl Default for VelocityLimits {
    fn default() -> Self {
        Self {
            max_horizontal_speed: 2.0,
            max_vertical_speed: 1.5,
            max_yaw_rate: 90f64.to_radians(),
        }
    }
}

/// A world-frame velocity set point with a yaw rate.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct VelocityCommand {
    /// Velocity set point (m/s, world frame).
    pub velocity: Vector3<f64>,
    /// Yaw rate set point (rad/s).
    pub yaw_rate: f64,
}

impl VelocityCommand {
    /// The set point for a normalized action `[v_x, v_y, v_z, yaw rate] ∈ [-1, 1]^4`.
    pub fn from_normalized(
        action: [f64; 4],
        limits: &VelocityLimits,
        policy: CommandPolicy,
    ) -> Result<Self, QuadError> {
        Ok(Self {
            velocity: Vector3::new(
                unit(action[0], 0, policy)? * limits.max_horizontal_speed,
                unit(action[1], 1, policy)? * limits.max_horizontal_speed,
                unit(action[2], 2, policy)? * limits.max_vertical_speed,
            ),
            yaw_rate: unit(action[3], 3, policy)? * limits.max_yaw_rate,
        })
    }
}

/// Settings shared by both interfaces.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[non_exhaustive]
pub struct InterfaceConfig {
    /// The drone.
    pub params: QuadParams,
    /// Integrator settings; the PID runs once per physics step (100 Hz at dt 0.01).
    pub sim: SimConfig,
    /// PID gains.
    pub pid: CascadeConfig,
    /// Time between two agent actions (s). Default 0.1 (paper, docs/papers.md §1). Must be a
    /// whole number of physics steps (to within 1e-9).
    pub control_period: f64,
    /// What to do with a normalized action outside `[-1, 1]`. Default Reject.
    pub action_policy: CommandPolicy,
}

impl Default for InterfaceConfig {
    fn default() -> Self {
        Self {
            params: QuadParams::seed_quadcopter(),
            sim: SimConfig::default(),
            pid: CascadeConfig::default(),
            control_period: 0.1,
            action_policy: CommandPolicy::Reject,
        }
    }
}

/// Simulator + PID, stepping several physics steps per action.
#[derive(Debug, Clone, PartialEq)]
struct Inner {
    sim: QuadSim,
    pid: CascadePid,
    substeps: usize,
    policy: CommandPolicy,
}

impl Inner {
    fn new(config: &InterfaceConfig) -> Result<Self, QuadError> {
        let sim = QuadSim::new(config.params, config.sim)?;
        let pid = CascadePid::new(&config.params, config.pid)?;
        let ratio = config.control_period / config.sim.dt;
        if !(ratio.is_finite()
            && ratio >= 0.5
            && (ratio - ratio.round()).abs() < 1e-9 * ratio.max(1.0))
        {
            return Err(QuadError::InvalidParam {
                name: "control_period",
                value: config.control_period,
                reason: "must be a positive whole number of physics steps",
            });
        }
        Ok(Self {
            sim,
            pid,
            substeps: ratio.round() as usize,
            policy: config.action_policy,
        })
    }

    fn run(
        &mut self,
        state: &mut QuadState,
        mut control: impl FnMut(&mut CascadePid, &QuadState, f64) -> [f64; 4],
        mut on_substep: impl FnMut(&QuadState, &QuadState) -> bool,
    ) -> Result<usize, QuadError> {
        let dt = self.sim.dt();
        for k in 0..self.substeps {
            let cmd = control(&mut self.pid, state, dt);
            let before = *state;
            self.sim.step(state, &cmd)?;
            if !on_substep(&before, state) {
                return Ok(k + 1);
            }
        }
        Ok(self.substeps)
    }
}

/// The attitude + climb-rate interface of docs/papers.md §1: an agent action
/// `[pitch, roll, yaw rate, climb] ∈ [-1, 1]^4` is held for one control period, during
/// which the PID inner loop runs at every physics step.
///
/// ```
/// use kestrel_quad::{AttitudeInterface, InterfaceConfig, QuadState};
/// use nalgebra::Vector3;
///
/// let mut drone = AttitudeInterface::new(&InterfaceConfig::default())?;
/// let mut state = QuadState::hovering(Vector3::new(0.0, 0.0, 2.0), drone.sim().params());
/// for _ in 0..20 {
///     drone.apply(&mut state, [0.0, 0.0, 0.0, 1.0])?; // climb at 1.5 m/s
/// }
/// assert!(state.position.z > 3.5 && state.velocity.z > 1.3);
/// # Ok::<(), kestrel_quad::QuadError>(())
/// ```
#[derive(Debug, Clone, PartialEq)]
pub struct AttitudeInterface {
    inner: Inner,
    limits: AttitudeLimits,
}

impl AttitudeInterface {
    /// The interface with the default limits of docs/papers.md §1.
    pub fn new(config: &InterfaceConfig) -> Result<Self, QuadError> {
        Self::with_limits(config, AttitudeLimits::default())
    }

    /// The interface with explicit limits.
    pub fn with_limits(
        config: &InterfaceConfig,
        limits: AttitudeLimits,
    ) -> Result<Self, QuadError> {
        for (name, value) in [
            ("max_tilt", limits.max_tilt),
            ("max_yaw_rate", limits.max_yaw_rate),
            ("max_climb_rate", limits.max_climb_rate),
        ] {
            if !(value.is_finite() && value >= 0.0) {
                return Err(QuadError::InvalidParam {
                    name,
                    value,
                    reason: "must be finite and >= 0",
                });
            }
        }
        Ok(Self {
            inner: Inner::new(config)?,
            limits,
        })
    }

    /// The simulator.
    pub fn sim(&self) -> &QuadSim {
        &self.inner.sim
    }

    /// The limits.
    pub fn limits(&self) -> &AttitudeLimits {
        &self.limits
    }

    /// Physics steps per action.
    pub fn substeps(&self) -> usize {
        self.inner.substeps
    }

    /// Clears the PID integrators (call at every episode start).
    pub fn reset(&mut self) {
        self.inner.pid.reset();
    }

    /// Holds the normalized `action` for one control period. An invalid action is
    /// rejected before any physics step; if a physics step fails (divergence), `state`
    /// holds the last valid physics step.
    pub fn apply(&mut self, state: &mut QuadState, action: [f64; 4]) -> Result<(), QuadError> {
        self.apply_with(state, action, |_, _| true).map(|_| ())
    }

    /// Like [`apply`](Self::apply), calling `on_substep(before, after)` after every
    /// physics step; returning `false` stops early (for a collision). Returns the number
    /// of physics steps taken.
    pub fn apply_with(
        &mut self,
        state: &mut QuadState,
        action: [f64; 4],
        on_substep: impl FnMut(&QuadState, &QuadState) -> bool,
    ) -> Result<usize, QuadError> {
        let cmd = AttitudeCommand::from_normalized(action, &self.limits, self.inner.policy)?;
        self.apply_command(state, &cmd, on_substep)
    }

    /// Holds a set point in physical units for one control period.
    pub fn apply_command(
        &mut self,
        state: &mut QuadState,
        cmd: &AttitudeCommand,
        on_substep: impl FnMut(&QuadState, &QuadState) -> bool,
    ) -> Result<usize, QuadError> {
        let c = *cmd;
        self.inner.run(
            state,
            |pid, s, dt| {
                pid.attitude_climb_control(s, c.roll, c.pitch, c.yaw_rate, c.climb_rate, dt)
            },
            on_substep,
        )
    }
}

/// The velocity-command interface: an agent action `[v_x, v_y, v_z, yaw rate] ∈ [-1, 1]^4`
/// (world frame) held for one control period, with the velocity loop and everything
/// below it running at every physics step.
#[derive(Debug, Clone, PartialEq)]
pub struct VelocityInterface {
    inner: Inner,
    limits: VelocityLimits,
}

impl VelocityInterface {
    /// The interface with the default velocity limits.
    pub fn new(config: &InterfaceConfig) -> Result<Self, QuadError> {
        Self::with_limits(config, VelocityLimits::default())
    }

    /// The interface with explicit limits.
    pub fn with_limits(
        config: &InterfaceConfig,
        limits: VelocityLimits,
    ) -> Result<Self, QuadError> {
        for (name, value) in [
            ("max_horizontal_speed", limits.max_horizontal_speed),
            ("max_vertical_speed", limits.max_vertical_speed),
            ("max_yaw_rate", limits.max_yaw_rate),
        ] {
            if !(value.is_finite() && value >= 0.0) {
                return Err(QuadError::InvalidParam {
                    name,
                    value,
                    reason: "must be finite and >= 0",
                });
            }
        }
        Ok(Self {
            inner: Inner::new(config)?,
            limits,
        })
    }

    /// The simulator.
    pub fn sim(&self) -> &QuadSim {
        &self.inner.sim
    }

    /// The limits.
    pub fn limits(&self) -> &VelocityLimits {
        &self.limits
    }

    /// Physics steps per action.
    pub fn substeps(&self) -> usize {
        self.inner.substeps
    }

    /// Clears the PID integrators (call at every episode start).
    pub fn reset(&mut self) {
        self.inner.pid.reset();
    }

    /// Holds the normalized `action` for one control period. An invalid action is
    /// rejected before any physics step; if a physics step fails (divergence), `state`
    /// holds the last valid physics step.
    pub fn apply(&mut self, state: &mut QuadState, action: [f64; 4]) -> Result<(), QuadError> {
        self.apply_with(state, action, |_, _| true).map(|_| ())
    }

    /// Like [`apply`](Self::apply), with a per-physics-step callback that may stop early.
    pub fn apply_with(
        &mut self,
        state: &mut QuadState,
        action: [f64; 4],
        on_substep: impl FnMut(&QuadState, &QuadState) -> bool,
    ) -> Result<usize, QuadError> {
        let cmd = VelocityCommand::from_normalized(action, &self.limits, self.inner.policy)?;
        self.apply_command(state, &cmd, on_substep)
    }

    /// Holds a velocity set point in physical units for one control period.
    pub fn apply_command(
        &mut self,
        state: &mut QuadState,
        cmd: &VelocityCommand,
        on_substep: impl FnMut(&QuadState, &QuadState) -> bool,
    ) -> Result<usize, QuadError> {
        let c = *cmd;
        self.inner.run(
            state,
            |pid, s, dt| pid.velocity_control(s, &c.velocity, YawMode::Rate(c.yaw_rate), dt),
            on_substep,
        )
    }
}
