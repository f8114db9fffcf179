//! The 6-DOF rigid-body model and its fixed-step RK4 integrator.
//!
//! State `x = (p, v, q, ω)` plus the rotor speeds `Ω`; `q` rotates body vectors into the
//! world frame (z up). With thrust `T_i = k_t·Ω_i²` and yaw drag `Q_i = k_d·Ω_i²`:
//!
//! ```text
//! ṗ = v
//! v̇ = (1/m)·R(q)·(0, 0, ΣT_i) − (0, 0, g) − (c/m)·v
//! q̇ = ½·q ⊗ (0, ω)
//! ω̇ = I⁻¹·(τ − ω × I·ω),   τ = (Σ y_i·T_i, −Σ x_i·T_i, Σ s_i·Q_i)
//! Ω̇ = (Ω_cmd − Ω)/τ_m       (with motor lag; otherwise Ω = Ω_cmd)
//! ```
//!
//! The motor equation is linear, so it is solved exactly over the step and evaluated at
//! the RK4 stage times (0, dt/2, dt); the rigid body is integrated with classical RK4 and
//! the quaternion is renormalized after each step.

use nalgebra::{Quaternion, UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};

use crate::error::QuadError;
use crate::params::{QuadParams, YAW_SIGN};

/// The full simulator state. Position and velocity are in the world frame (z up), body
/// rates in the body frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct QuadState {
    /// Position of the centre of mass (m).
    pub position: Vector3<f64>,
    /// Velocity in the world frame (m/s).
    pub velocity: Vector3<f64>,
    /// Attitude: rotates body-frame vectors into the world frame.
    pub attitude: UnitQuaternion<f64>,
    /// Angular velocity in the body frame (rad/s).
    pub body_rates: Vector3<f64>,
    /// Current rotor speeds (the preset's raw unit).
    pub rotor_speeds: [f64; 4],
}

impl QuadState {
    /// At rest at `position`, level, rotors stopped.
    pub fn at_rest(position: Vector3<f64>) -> Self {
        Self {
            position,
            velocity: Vector3::zeros(),
            attitude: UnitQuaternion::identity(),
            body_rates: Vector3::zeros(),
            rotor_speeds: [0.0; 4],
        }
    }

    /// At rest at `position`, level, rotors at the hover speed of `params`.
    pub fn hovering(position: Vector3<f64>, params: &QuadParams) -> Self {
        Self {
            rotor_speeds: [params.hover_omega(); 4],
            ..Self::at_rest(position)
        }
    }

    /// Roll, pitch and yaw (φ, θ, ψ) in radians, Z-Y-X convention:
    /// `R = R_z(ψ)·R_y(θ)·R_x(φ)`.
    pub fn euler_angles(&self) -> (f64, f64, f64) {
        self.attitude.euler_angles()
    }

    /// The body z axis in the world frame (the thrust direction).
    pub fn body_z(&self) -> Vector3<f64> {
        let q = self.attitude.quaternion();
        let (w, x, y, z) = (q.w, q.i, q.j, q.k);
        Vector3::new(
            2.0 * (x * z + w * y),
            2.0 * (y * z - w * x),
            1.0 - 2.0 * (x * x + y * y),
        )
    }

    /// True if every component is finite.
    pub fn is_finite(&self) -> bool {
        self.position.iter().all(|v| v.is_finite())
            && self.velocity.iter().all(|v| v.is_finite())
            && self.attitude.coords.iter().all(|v| v.is_finite())
            && self.body_rates.iter().all(|v| v.is_finite())
            && self.rotor_speeds.iter().all(|v| v.is_finite())
    }

    /// Rotational kinetic energy `½·ωᵀ·I·ω` (J).
    pub fn rotational_energy(&self, params: &QuadParams) -> f64 {
        let w = &self.body_rates;
        let i = params.inertia;
        0.5 * (i[0] * w.x * w.x + i[1] * w.y * w.y + i[2] * w.z * w.z)
    }

    /// Angular momentum in the world frame `R·I·ω` (kg·m²/s).
    pub fn angular_momentum_world(&self, params: &QuadParams) -> Vector3<f64> {
        let i = params.inertia;
        let w = &self.body_rates;
        self.attitude * Vector3::new(i[0] * w.x, i[1] * w.y, i[2] * w.z)
    }
}

/// What to do with a rotor command outside `[omega_min, omega_max]`. NaN and infinite
/// commands are always rejected.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[non_exhaustive]
pub enum CommandPolicy {
    /// Return [`QuadError::CommandOutOfRange`] (ours: the default).
    #[default]
    Reject,
    /// Clip the command into the range.
    Clip,
}

/// Integrator settings.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[non_exhaustive]
pub struct SimConfig {
    /// Physics time step (s). Default 0.01 (paper, docs/papers.md §2).
    pub dt: f64,
    /// Handling of out-of-range rotor commands. Default [`CommandPolicy::Reject`] (ours).
    pub command_policy: CommandPolicy,
    /// Largest body-rate norm (rad/s) a step may produce before it is reported as
    /// divergence. Default 100 rad/s (ours; ≈ 16 rev/s, far beyond any controlled flight).
    pub max_body_rate: f64,
}

impl Default for SimConfig {
    fn default() -> Self {
        Self {
            dt: 0.01,
            command_policy: CommandPolicy::Reject,
            max_body_rate: 100.0,
        }
    }
}

impl SimConfig {
    /// The config with another time step.
    pub fn with_dt(mut self, dt: f64) -> Self {
        self.dt = dt;
        self
    }

    /// The config with another command policy.
    pub fn with_command_policy(mut self, policy: CommandPolicy) -> Self {
        self.command_policy = policy;
        self
    }

    /// The config with another divergence bound on the body-rate norm (rad/s).
    pub fn with_max_body_rate(mut self, max_body_rate: f64) -> Self {
        self.max_body_rate = max_body_rate;
        self
    }

    /// Checks that the values are in range.
    pub fn validate(&self) -> Result<(), QuadError> {
        if !(self.dt.is_finite() && self.dt > 0.0 && self.dt <= 1.0) {
            return Err(QuadError::InvalidParam {
                name: "dt",
                value: self.dt,
                reason: "must be in (0, 1] s",
            });
        }
        if !(self.max_body_rate.is_finite() && self.max_body_rate > 0.0) {
            return Err(QuadError::InvalidParam {
                name: "max_body_rate",
                value: self.max_body_rate,
                reason: "must be finite and > 0",
            });
        }
        Ok(())
    }
}

/// Collective thrust and body torque produced by four rotor speeds.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Wrench {
    /// Total thrust along body z (N).
    pub thrust: f64,
    /// Torque about the body axes (N·m).
    pub torque: Vector3<f64>,
}

/// A quadrotor simulator: parameters, integrator settings and derived constants.
/// Stepping takes the state by reference and allocates nothing.
#[derive(Debug, Clone, PartialEq)]
pub struct QuadSim {
    params: QuadParams,
    config: SimConfig,
    rotor_x: [f64; 4],
    rotor_y: [f64; 4],
    inv_inertia: [f64; 3],
    inv_mass: f64,
    /// `(exp(−dt/2τ), exp(−dt/τ))` with motor lag.
    decay: Option<(f64, f64)>,
}

/// Rigid-body part of the state as a flat vector: p (3), v (3), q = (w, x, y, z) (4), ω (3).
type Flat = [f64; 13];

impl QuadSim {
    /// A simulator for `params` with integrator `config`. Errors if a value is out of range.
    pub fn new(params: QuadParams, config: SimConfig) -> Result<Self, QuadError> {
        params.validate()?;
        config.validate()?;
        let pos = params.layout.rotor_positions(params.arm_length);
        let decay = params.motor_tau.map(|tau| {
            let half = (-0.5 * config.dt / tau).exp();
            (half, half * half)
        });
        Ok(Self {
            params,
            config,
            rotor_x: [pos[0][0], pos[1][0], pos[2][0], pos[3][0]],
            rotor_y: [pos[0][1], pos[1][1], pos[2][1], pos[3][1]],
            inv_inertia: params.inertia.map(|i| 1.0 / i),
            inv_mass: 1.0 / params.mass,
            decay,
        })
    }

    /// A simulator with the default integrator settings (dt 0.01 s).
    pub fn with_params(params: QuadParams) -> Result<Self, QuadError> {
        Self::new(params, SimConfig::default())
    }

    /// The physical parameters.
    pub fn params(&self) -> &QuadParams {
        &self.params
    }

    /// The integrator settings.
    pub fn config(&self) -> &SimConfig {
        &self.config
    }

    /// The physics time step (s).
    pub fn dt(&self) -> f64 {
        self.config.dt
    }

    /// Thrust and torque produced by rotor speeds `omega`.
    pub fn wrench(&self, omega: &[f64; 4]) -> Wrench {
        let w2 = omega.map(|w| w * w);
        let (thrust, tx, ty, tz) = self.wrench_sq(&w2);
        Wrench {
            thrust,
            torque: Vector3::new(tx, ty, tz),
        }
    }

    #[inline]
    fn wrench_sq(&self, w2: &[f64; 4]) -> (f64, f64, f64, f64) {
        let kt = self.params.k_t;
        let t = [kt * w2[0], kt * w2[1], kt * w2[2], kt * w2[3]];
        let thrust = t[0] + t[1] + t[2] + t[3];
        let (x, y) = (&self.rotor_x, &self.rotor_y);
        let tx = y[0] * t[0] + y[1] * t[1] + y[2] * t[2] + y[3] * t[3];
        let ty = -(x[0] * t[0] + x[1] * t[1] + x[2] * t[2] + x[3] * t[3]);
        let kd = self.params.k_d;
        let tz = kd
            * (YAW_SIGN[0] * w2[0]
                + YAW_SIGN[1] * w2[1]
                + YAW_SIGN[2] * w2[2]
                + YAW_SIGN[3] * w2[3]);
        (thrust, tx, ty, tz)
    }

    /// Time derivative of the rigid-body state for squared rotor speeds `w2`.
    #[inline]
    fn deriv(&self, s: &Flat, wrench: (f64, f64, f64, f64)) -> Flat {
        let p = &self.params;
        let (thrust, tx, ty, tz) = wrench;
        let (vx, vy, vz) = (s[3], s[4], s[5]);
        let (qw, qx, qy, qz) = (s[6], s[7], s[8], s[9]);
        let (wx, wy, wz) = (s[10], s[11], s[12]);
        let a = thrust * self.inv_mass;
        let c = p.translational_drag * self.inv_mass;
        // Third column of R(q): the body z axis in the world frame.
        let bx = 2.0 * (qx * qz + qw * qy);
        let by = 2.0 * (qy * qz - qw * qx);
        let bz = 1.0 - 2.0 * (qx * qx + qy * qy);
        let i = &p.inertia;
        let ii = &self.inv_inertia;
        [
            vx,
            vy,
            vz,
            a * bx - c * vx,
            a * by - c * vy,
            a * bz - p.gravity - c * vz,
            -0.5 * (qx * wx + qy * wy + qz * wz),
            0.5 * (qw * wx + qy * wz - qz * wy),
            0.5 * (qw * wy - qx * wz + qz * wx),
            0.5 * (qw * wz + qx * wy - qy * wx),
            ii[0] * (tx - (i[2] - i[1]) * wy * wz),
            ii[1] * (ty - (i[0] - i[2]) * wz * wx),
            ii[2] * (tz - (i[1] - i[0]) * wx * wy),
        ]
    }

    /// Validates a rotor command against the rotor-speed bounds and the command policy.
    pub fn check_command(&self, command: &[f64; 4]) -> Result<[f64; 4], QuadError> {
        let (low, high) = (self.params.omega_min, self.params.omega_max);
        let mut out = *command;
        for (index, v) in out.iter_mut().enumerate() {
            if !v.is_finite() {
                return Err(QuadError::NonFiniteCommand { index, value: *v });
            }
            if *v < low || *v > high {
                match self.config.command_policy {
                    CommandPolicy::Clip => *v = v.clamp(low, high),
                    CommandPolicy::Reject => {
                        return Err(QuadError::CommandOutOfRange {
                            index,
                            value: *v,
                            low,
                            high,
                        });
                    }
                }
            }
        }
        Ok(out)
    }

    /// Advances `state` by one time step `dt` under the rotor `command`.
    ///
    /// On error the state is left unchanged: a bad command, a non-finite input state, or a
    /// step whose result is non-finite or spins faster than
    /// [`SimConfig::max_body_rate`].
    pub fn step(&self, state: &mut QuadState, command: &[f64; 4]) -> Result<(), QuadError> {
        let cmd = self.check_command(command)?;
        let s0 = flatten(state)?;
        let dt = self.config.dt;
        // Rotor speeds at the RK4 stage times t, t + dt/2, t + dt (exact for the lag).
        let (mid, end) = match self.decay {
            None => (cmd, cmd),
            Some((eh, ef)) => {
                let r = &state.rotor_speeds;
                if let Some(v) = r.iter().find(|v| !v.is_finite()) {
                    return Err(QuadError::InvalidState {
                        what: "rotor_speeds",
                        value: *v,
                    });
                }
                let at = |e: f64| {
                    [
                        cmd[0] + (r[0] - cmd[0]) * e,
                        cmd[1] + (r[1] - cmd[1]) * e,
                        cmd[2] + (r[2] - cmd[2]) * e,
                        cmd[3] + (r[3] - cmd[3]) * e,
                    ]
                };
                (at(eh), at(ef))
            }
        };
        let start = if self.decay.is_some() {
            state.rotor_speeds
        } else {
            cmd
        };
        let sq = |w: [f64; 4]| w.map(|x| x * x);
        // Thrust and torque at the stage times: one wrench without lag, three with it.
        let f0 = self.wrench_sq(&sq(start));
        let (fm, f1) = if self.decay.is_some() {
            (self.wrench_sq(&sq(mid)), self.wrench_sq(&sq(end)))
        } else {
            (f0, f0)
        };
        let k1 = self.deriv(&s0, f0);
        let k2 = self.deriv(&axpy(&s0, 0.5 * dt, &k1), fm);
        let k3 = self.deriv(&axpy(&s0, 0.5 * dt, &k2), fm);
        let k4 = self.deriv(&axpy(&s0, dt, &k3), f1);
        let h6 = dt / 6.0;
        let mut s1 = [0.0; 13];
        for j in 0..13 {
            s1[j] = s0[j] + h6 * (k1[j] + 2.0 * (k2[j] + k3[j]) + k4[j]);
        }
        let next = self.unflatten(&s1, end)?;
        *state = next;
        Ok(())
    }

    /// Checks the integrated state and builds the next `QuadState`.
    fn unflatten(&self, s: &Flat, rotor_speeds: [f64; 4]) -> Result<QuadState, QuadError> {
        const NAMES: [&str; 13] = [
            "position.x",
            "position.y",
            "position.z",
            "velocity.x",
            "velocity.y",
            "velocity.z",
            "attitude.w",
            "attitude.x",
            "attitude.y",
            "attitude.z",
            "body_rates.x",
            "body_rates.y",
            "body_rates.z",
        ];
        for (j, v) in s.iter().enumerate() {
            if !v.is_finite() {
                return Err(QuadError::Diverged {
                    what: NAMES[j],
                    value: *v,
                    bound: f64::INFINITY,
                });
            }
        }
        let rate = (s[10] * s[10] + s[11] * s[11] + s[12] * s[12]).sqrt();
        if rate > self.config.max_body_rate {
            return Err(QuadError::Diverged {
                what: "body rate norm",
                value: rate,
                bound: self.config.max_body_rate,
            });
        }
        let n = (s[6] * s[6] + s[7] * s[7] + s[8] * s[8] + s[9] * s[9]).sqrt();
        if !(n.is_finite() && n > 1e-12) {
            return Err(QuadError::Diverged {
                what: "attitude norm",
                value: n,
                bound: 0.0,
            });
        }
        let q = Quaternion::new(s[6] / n, s[7] / n, s[8] / n, s[9] / n);
        Ok(QuadState {
            position: Vector3::new(s[0], s[1], s[2]),
            velocity: Vector3::new(s[3], s[4], s[5]),
            attitude: UnitQuaternion::new_unchecked(q),
            body_rates: Vector3::new(s[10], s[11], s[12]),
            rotor_speeds,
        })
    }
}

#[inline]
fn axpy(x: &Flat, a: f64, y: &Flat) -> Flat {
    let mut out = [0.0; 13];
    for j in 0..13 {
        out[j] = x[j] + a * y[j];
    }
    out
}

fn flatten(state: &QuadState) -> Result<Flat, QuadError> {
    let q = state.attitude.quaternion();
    let s = [
        state.position.x,
        state.position.y,
        state.position.z,
        state.velocity.x,
        state.velocity.y,
        state.velocity.z,
        q.w,
        q.i,
        q.j,
        q.k,
        state.body_rates.x,
        state.body_rates.y,
        state.body_rates.z,
    ];
    if let Some(v) = s.iter().find(|v| !v.is_finite()) {
        return Err(QuadError::InvalidState {
            what: "rigid-body state",
            value: *v,
        });
    }
    let n = (q.w * q.w + q.i * q.i + q.j * q.j + q.k * q.k).sqrt();
    if !(n > 1e-6 && n.is_finite()) {
        return Err(QuadError::InvalidState {
            what: "attitude quaternion norm",
            value: n,
        });
    }
    let mut s = s;
    for v in &mut s[6..10] {
        *v /= n;
    }
    Ok(s)
}
