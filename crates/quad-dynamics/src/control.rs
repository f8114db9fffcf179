//! A cascaded PID controller (position → velocity → attitude → body rate → mixer) and
//! the mixer that turns a collective thrust and body torques into rotor speeds.
//!
//! Every loop works in normalized units (accelerations, not forces), so one set of gains
//! flies both presets: the velocity loop asks for a world-frame acceleration that is
//! multiplied by the mass, and the rate loop asks for an angular acceleration that is
//! multiplied by the inertia (plus the gyroscopic term `ω × I·ω`).
//!
//! ```text
//! v_sp  = clamp(K_p,pos·(p* − p))                              position loop (P)
//! a_sp  = PID_vel(v_sp − v)                                    velocity loop (PID)
//! f     = m·(a_sp + g·e_z) + c·v,  tilt(f) ≤ max_tilt           thrust vector
//! q_d   = attitude with body z ∥ f and heading ψ*
//! ω_sp  = clamp(K_att ⊙ 2·sgn(q_e,w)·vec(q_e)) + ω_ff,  q_e = q⁻¹ ⊗ q_d
//! τ     = I·PID_rate(ω_sp − ω) + ω × I·ω                        rate loop (PID)
//! T     = f · b_z                                              collective thrust
//! Ω_i²  = A⁻¹·(T, τ)                                           mixer
//! ```
//!
//! Anti-windup: each integrator is clamped to its limit and stops integrating while the
//! loop output is saturated in the direction of the error.

use nalgebra::{Matrix3, Matrix4, Rotation3, UnitQuaternion, Vector3, Vector4};
use serde::{Deserialize, Serialize};

use crate::dynamics::QuadState;
use crate::error::QuadError;
use crate::params::{QuadParams, YAW_SIGN};

/// Gains and limits of one PID loop.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[non_exhaustive]
pub struct PidGains {
    /// Proportional gain.
    pub kp: f64,
    /// Integral gain.
    pub ki: f64,
    /// Derivative gain (applied to the measurement, so set-point steps cause no kick).
    pub kd: f64,
    /// Bound on the absolute value of the integral term's state.
    pub integral_limit: f64,
    /// Bound on the absolute value of the output.
    pub output_limit: f64,
    /// The integrator only runs while `|error| ≤ integral_band` (infinite: always), so
    /// that large transients do not charge it.
    pub integral_band: f64,
}

impl PidGains {
    /// Gains `kp`, `ki`, `kd` with an integral bound and an output bound (the integrator
    /// runs at any error).
    pub const fn new(kp: f64, ki: f64, kd: f64, integral_limit: f64, output_limit: f64) -> Self {
        Self {
            kp,
            ki,
            kd,
            integral_limit,
            output_limit,
            integral_band: f64::INFINITY,
        }
    }

    /// The same gains with an integration band.
    pub const fn with_band(mut self, band: f64) -> Self {
        self.integral_band = band;
        self
    }

    fn validate(&self, name: &'static str) -> Result<(), QuadError> {
        if self.integral_band.is_nan() || self.integral_band < 0.0 {
            return Err(QuadError::InvalidParam {
                name,
                value: self.integral_band,
                reason: "the integral band must be >= 0",
            });
        }
        for v in [
            self.kp,
            self.ki,
            self.kd,
            self.integral_limit,
            self.output_limit,
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(QuadError::InvalidParam {
                    name,
                    value: v,
                    reason: "PID gains and limits must be finite and >= 0",
                });
            }
        }
        Ok(())
    }
}

/// A scalar PID loop with a clamped, conditionally integrated integrator and a clamped
/// output.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pid {
    /// Gains and limits.
    pub gains: PidGains,
    integral: f64,
    prev_measurement: Option<f64>,
}

impl Pid {
    /// A loop with zero integral.
    pub const fn new(gains: PidGains) -> Self {
        Self {
            gains,
            integral: 0.0,
            prev_measurement: None,
        }
    }

    /// Clears the integrator and the derivative memory.
    pub fn reset(&mut self) {
        self.integral = 0.0;
        self.prev_measurement = None;
    }

    /// The integrator state.
    pub fn integral(&self) -> f64 {
        self.integral
    }

    /// One update: the output for `setpoint` and `measurement` after `dt` seconds.
    pub fn update(&mut self, setpoint: f64, measurement: f64, dt: f64) -> f64 {
        let g = &self.gains;
        let error = setpoint - measurement;
        let d_meas = match self.prev_measurement {
            Some(prev) if dt > 0.0 => (measurement - prev) / dt,
            _ => 0.0,
        };
        self.prev_measurement = Some(measurement);
        let lim = g.integral_limit;
        let candidate = if error.abs() <= g.integral_band {
            (self.integral + error * dt).clamp(-lim, lim)
        } else {
            self.integral
        };
        let raw = g.kp * error + g.ki * candidate - g.kd * d_meas;
        let out = raw.clamp(-g.output_limit, g.output_limit);
        // Conditional integration: keep the new integral unless the output is saturated
        // and the error would push it further into saturation.
        if raw == out || raw.signum() != error.signum() {
            self.integral = candidate;
        }
        out
    }
}

/// Gains and limits of the whole cascade. `Default` is our tuning, which flies both
/// presets (see the crate docs for the measured step responses).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[non_exhaustive]
pub struct CascadeConfig {
    /// Position loop gains (x, y, z) (1/s): velocity set point per metre of error.
    pub position_kp: [f64; 3],
    /// Largest horizontal speed the position loop asks for (m/s).
    pub max_horizontal_speed: f64,
    /// Largest vertical speed the position loop asks for (m/s).
    pub max_vertical_speed: f64,
    /// Horizontal velocity loop (output: acceleration, m/s²).
    pub velocity_xy: PidGains,
    /// Vertical velocity loop (output: acceleration, m/s²).
    pub velocity_z: PidGains,
    /// Largest tilt of the thrust vector (rad).
    pub max_tilt: f64,
    /// Attitude loop gains (roll, pitch, yaw) (1/s): body rate per radian of error.
    pub attitude_kp: [f64; 3],
    /// Largest body rates the attitude loop asks for (roll, pitch, yaw) (rad/s).
    pub max_rates: [f64; 3],
    /// Roll and pitch rate loops (output: angular acceleration, rad/s²).
    pub rate_rp: PidGains,
    /// Yaw rate loop (output: angular acceleration, rad/s²).
    pub rate_yaw: PidGains,
}

impl Default for CascadeConfig {
    fn default() -> Self {
        Self {
            position_kp: [1.0, 1.0, 1.2],
            max_horizontal_speed: 2.0,
            max_vertical_speed: 2.5,
            velocity_xy: PidGains::new(3.0, 0.3, 0.0, 2.0, 6.0).with_band(0.1),
            velocity_z: PidGains::new(4.0, 0.5, 0.0, 2.0, 8.0).with_band(0.1),
            max_tilt: 35f64.to_radians(),
            attitude_kp: [7.0, 7.0, 3.0],
            max_rates: [6.0, 6.0, 3.0],
            rate_rp: PidGains::new(20.0, 4.0, 0.0, 1.0, 200.0).with_band(0.5),
            rate_yaw: PidGains::new(8.0, 1.0, 0.0, 1.0, 50.0).with_band(0.2),
        }
    }
}

impl CascadeConfig {
    /// Gains for a controller that updates every `period` seconds under a zero-order hold
    /// (the agent period of a task, e.g. 0.03 s for `quad-target`): the inner loops are
    /// slowed so that `kp·period` stays well inside the stable range.
    pub fn for_period(period: f64) -> Self {
        let mut c = Self::default();
        if period > 0.015 {
            let s = (0.015 / period).sqrt();
            c.rate_rp.kp *= s;
            c.rate_rp.ki *= s;
            c.attitude_kp = c.attitude_kp.map(|k| k * s);
            c.rate_yaw.kp *= s;
        }
        c
    }

    fn validate(&self) -> Result<(), QuadError> {
        let scalars = [
            ("max_horizontal_speed", self.max_horizontal_speed),
            ("max_vertical_speed", self.max_vertical_speed),
            (
                "position_kp",
                self.position_kp[0]
                    .min(self.position_kp[1])
                    .min(self.position_kp[2]),
            ),
            (
                "attitude_kp",
                self.attitude_kp[0]
                    .min(self.attitude_kp[1])
                    .min(self.attitude_kp[2]),
            ),
            (
                "max_rates",
                self.max_rates[0]
                    .min(self.max_rates[1])
                    .min(self.max_rates[2]),
            ),
        ];
        for (name, value) in scalars {
            if !(value.is_finite() && value >= 0.0) {
                return Err(QuadError::InvalidParam {
                    name,
                    value,
                    reason: "must be finite and >= 0",
                });
            }
        }
        if !(self.max_tilt > 0.0 && self.max_tilt < std::f64::consts::FRAC_PI_2) {
            return Err(QuadError::InvalidParam {
                name: "max_tilt",
                value: self.max_tilt,
                reason: "must be in (0, π/2)",
            });
        }
        self.velocity_xy.validate("velocity_xy")?;
        self.velocity_z.validate("velocity_z")?;
        self.rate_rp.validate("rate_rp")?;
        self.rate_yaw.validate("rate_yaw")
    }
}

/// Turns a collective thrust and body torques into rotor speeds by inverting the
/// allocation matrix `A` (`A·(Ω_i²) = (T, τ_x, τ_y, τ_z)`), with saturation handling:
/// yaw torque is given up first, then roll and pitch torque are scaled down, so that the
/// thrust is kept whenever it is feasible.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Mixer {
    inverse: Matrix4<f64>,
    w2_min: f64,
    w2_max: f64,
}

impl Mixer {
    /// The mixer for `params`. Errors if the allocation matrix is singular (k_t or k_d zero).
    pub fn new(params: &QuadParams) -> Result<Self, QuadError> {
        params.validate()?;
        let pos = params.layout.rotor_positions(params.arm_length);
        let kt = params.k_t;
        let mut a = Matrix4::zeros();
        for i in 0..4 {
            a[(0, i)] = kt;
            a[(1, i)] = pos[i][1] * kt;
            a[(2, i)] = -pos[i][0] * kt;
            a[(3, i)] = YAW_SIGN[i] * params.k_d;
        }
        let inverse = a.try_inverse().ok_or(QuadError::InvalidParam {
            name: "k_t / k_d",
            value: kt.min(params.k_d),
            reason: "the mixer needs k_t > 0 and k_d > 0",
        })?;
        Ok(Self {
            inverse,
            w2_min: params.omega_min * params.omega_min,
            w2_max: params.omega_max * params.omega_max,
        })
    }

    /// Rotor speeds for collective `thrust` (N) and body `torque` (N·m), within the
    /// rotor-speed bounds.
    pub fn mix(&self, thrust: f64, torque: &Vector3<f64>) -> [f64; 4] {
        let base = self.inverse * Vector4::new(thrust, 0.0, 0.0, 0.0);
        let rp = self.inverse * Vector4::new(0.0, torque.x, torque.y, 0.0);
        let yaw = self.inverse * Vector4::new(0.0, 0.0, 0.0, torque.z);
        let fits = |v: &Vector4<f64>| v.iter().all(|&x| x >= self.w2_min && x <= self.w2_max);
        let full = base + rp + yaw;
        let w2 = if fits(&full) {
            full
        } else {
            // Largest s in [0, 1] with base + s·d inside the bounds, per rotor.
            let scale = |base: &Vector4<f64>, d: &Vector4<f64>| {
                let mut s: f64 = 1.0;
                for i in 0..4 {
                    let b = base[i].clamp(self.w2_min, self.w2_max);
                    if d[i] > 0.0 {
                        s = s.min(((self.w2_max - b) / d[i]).max(0.0));
                    } else if d[i] < 0.0 {
                        s = s.min(((self.w2_min - b) / d[i]).max(0.0));
                    }
                }
                s
            };
            let s_rp = scale(&base, &rp);
            let with_rp = base + rp * s_rp;
            let s_yaw = scale(&with_rp, &yaw);
            with_rp + yaw * s_yaw
        };
        let w2 = w2.map(|x| x.clamp(self.w2_min, self.w2_max));
        [w2[0].sqrt(), w2[1].sqrt(), w2[2].sqrt(), w2[3].sqrt()]
    }
}

/// How the heading is controlled.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum YawMode {
    /// Hold the yaw angle ψ* (rad).
    Angle(f64),
    /// Turn at this world yaw rate (rad/s).
    Rate(f64),
}

/// The cascaded PID controller. It keeps integrator state, so call
/// [`reset`](Self::reset) between episodes.
#[derive(Debug, Clone, PartialEq)]
pub struct CascadePid {
    config: CascadeConfig,
    mass: f64,
    gravity: f64,
    drag: f64,
    inertia: [f64; 3],
    thrust_max: f64,
    mixer: Mixer,
    velocity: [Pid; 3],
    rates: [Pid; 3],
}

impl CascadePid {
    /// A controller for `params` with `config`.
    pub fn new(params: &QuadParams, config: CascadeConfig) -> Result<Self, QuadError> {
        config.validate()?;
        let mixer = Mixer::new(params)?;
        Ok(Self {
            config,
            mass: params.mass,
            gravity: params.gravity,
            drag: params.translational_drag,
            inertia: params.inertia,
            thrust_max: 4.0 * params.k_t * params.omega_max * params.omega_max,
            mixer,
            velocity: [
                Pid::new(config.velocity_xy),
                Pid::new(config.velocity_xy),
                Pid::new(config.velocity_z),
            ],
            rates: [
                Pid::new(config.rate_rp),
                Pid::new(config.rate_rp),
                Pid::new(config.rate_yaw),
            ],
        })
    }

    /// A controller for `params` with the default tuning.
    pub fn for_params(params: &QuadParams) -> Result<Self, QuadError> {
        Self::new(params, CascadeConfig::default())
    }

    /// The gains.
    pub fn config(&self) -> &CascadeConfig {
        &self.config
    }

    /// The mixer.
    pub fn mixer(&self) -> &Mixer {
        &self.mixer
    }

    /// Clears every integrator.
    pub fn reset(&mut self) {
        self.velocity
            .iter_mut()
            .chain(self.rates.iter_mut())
            .for_each(Pid::reset);
    }

    /// Full cascade: rotor speeds that fly `state` to `target` (m) with heading `yaw` (rad).
    pub fn position_control(
        &mut self,
        state: &QuadState,
        target: &Vector3<f64>,
        yaw: f64,
        dt: f64,
    ) -> [f64; 4] {
        let c = &self.config;
        let e = target - state.position;
        let mut v = Vector3::new(
            c.position_kp[0] * e.x,
            c.position_kp[1] * e.y,
            c.position_kp[2] * e.z,
        );
        let h = v.xy().norm();
        if h > c.max_horizontal_speed {
            let s = c.max_horizontal_speed / h;
            v.x *= s;
            v.y *= s;
        }
        v.z = v.z.clamp(-c.max_vertical_speed, c.max_vertical_speed);
        self.velocity_control(state, &v, YawMode::Angle(yaw), dt)
    }

    /// Velocity loop and below: rotor speeds that track the world velocity `velocity` (m/s).
    pub fn velocity_control(
        &mut self,
        state: &QuadState,
        velocity: &Vector3<f64>,
        yaw: YawMode,
        dt: f64,
    ) -> [f64; 4] {
        let v = &state.velocity;
        let a = Vector3::new(
            self.velocity[0].update(velocity.x, v.x, dt),
            self.velocity[1].update(velocity.y, v.y, dt),
            self.velocity[2].update(velocity.z, v.z, dt),
        );
        self.acceleration_control(state, &a, yaw, dt)
    }

    /// Rotor speeds that produce the world-frame acceleration `accel` (m/s², gravity
    /// excluded), with the tilt limited to `max_tilt`.
    pub fn acceleration_control(
        &mut self,
        state: &QuadState,
        accel: &Vector3<f64>,
        yaw: YawMode,
        dt: f64,
    ) -> [f64; 4] {
        let m = self.mass;
        let mut f = m * (accel + Vector3::new(0.0, 0.0, self.gravity)) + self.drag * state.velocity;
        f.z = f.z.max(0.1 * m * self.gravity);
        let max_h = f.z * self.config.max_tilt.tan();
        let h = f.xy().norm();
        if h > max_h {
            let s = max_h / h;
            f.x *= s;
            f.y *= s;
        }
        let zb = f.normalize();
        let (_, _, psi_now) = state.euler_angles();
        let (psi, yaw_rate) = match yaw {
            YawMode::Angle(p) => (p, 0.0),
            YawMode::Rate(r) => (psi_now, r),
        };
        let xc = Vector3::new(psi.cos(), psi.sin(), 0.0);
        let yb = zb.cross(&xc).normalize();
        let xb = yb.cross(&zb);
        let rd = Rotation3::from_matrix_unchecked(Matrix3::from_columns(&[xb, yb, zb]));
        let qd = UnitQuaternion::from_rotation_matrix(&rd);
        let thrust = f.dot(&state.body_z()).clamp(0.0, self.thrust_max);
        self.attitude_thrust_control(state, &qd, yaw_rate, thrust, dt)
    }

    /// Attitude loop and below: rotor speeds for the attitude `target`, a world yaw-rate
    /// feed-forward `yaw_rate` (rad/s) and a collective `thrust` (N).
    pub fn attitude_thrust_control(
        &mut self,
        state: &QuadState,
        target: &UnitQuaternion<f64>,
        yaw_rate: f64,
        thrust: f64,
        dt: f64,
    ) -> [f64; 4] {
        let c = &self.config;
        let qe = state.attitude.inverse() * target;
        let sgn = if qe.w < 0.0 { -1.0 } else { 1.0 };
        let e = 2.0 * sgn * qe.vector();
        let ff = state.attitude.inverse() * Vector3::new(0.0, 0.0, yaw_rate);
        let w = Vector3::new(
            (c.attitude_kp[0] * e.x).clamp(-c.max_rates[0], c.max_rates[0]) + ff.x,
            (c.attitude_kp[1] * e.y).clamp(-c.max_rates[1], c.max_rates[1]) + ff.y,
            (c.attitude_kp[2] * e.z).clamp(-c.max_rates[2], c.max_rates[2]) + ff.z,
        );
        self.rate_control(state, &w, thrust, dt)
    }

    /// Rate loop and mixer: rotor speeds for body rates `rates` (rad/s) and a collective
    /// `thrust` (N).
    pub fn rate_control(
        &mut self,
        state: &QuadState,
        rates: &Vector3<f64>,
        thrust: f64,
        dt: f64,
    ) -> [f64; 4] {
        let w = &state.body_rates;
        let alpha = Vector3::new(
            self.rates[0].update(rates.x, w.x, dt),
            self.rates[1].update(rates.y, w.y, dt),
            self.rates[2].update(rates.z, w.z, dt),
        );
        let i = self.inertia;
        let iw = Vector3::new(i[0] * w.x, i[1] * w.y, i[2] * w.z);
        let torque = Vector3::new(i[0] * alpha.x, i[1] * alpha.y, i[2] * alpha.z) + w.cross(&iw);
        self.mixer.mix(thrust, &torque)
    }

    /// Attitude + climb-rate control (the inner loop of [`AttitudeCommand`](crate::AttitudeCommand)):
    /// roll and pitch set points (rad), a yaw rate (rad/s) and a climb rate (m/s).
    pub fn attitude_climb_control(
        &mut self,
        state: &QuadState,
        roll: f64,
        pitch: f64,
        yaw_rate: f64,
        climb_rate: f64,
        dt: f64,
    ) -> [f64; 4] {
        let (_, _, psi) = state.euler_angles();
        let qd = UnitQuaternion::from_euler_angles(roll, pitch, psi);
        let az = self.velocity[2].update(climb_rate, state.velocity.z, dt);
        let fz = self.mass * (self.gravity + az) + self.drag * state.velocity.z;
        let cos_tilt = state.body_z().z.max(0.5);
        let thrust = (fz / cos_tilt).clamp(0.0, self.thrust_max);
        self.attitude_thrust_control(state, &qd, yaw_rate, thrust, dt)
    }
}
