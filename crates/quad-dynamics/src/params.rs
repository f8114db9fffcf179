//! Physical parameters of a quadrotor and the two presets.

use serde::{Deserialize, Serialize};

use crate::error::QuadError;

/// Where the four rotors sit in the body frame (x forward, y left, z up).
///
/// Rotor `i` spins so that its drag torque on the body is `s_i·k_d·ω_i²` about body z,
/// with `s = [+1, −1, +1, −1]`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[non_exhaustive]
pub enum Layout {
    /// `+` layout: rotor 0 at `(+l, 0)`, 1 at `(0, +l)`, 2 at `(−l, 0)`, 3 at `(0, −l)`.
    /// Roll torque is `l·(T1 − T3)`, pitch torque `l·(T2 − T0)` (the NumPy anchor's layout).
    Plus,
    /// `X` layout: rotor 0 front-left `(+d, +d)`, 1 rear-left `(−d, +d)`, 2 rear-right
    /// `(−d, −d)`, 3 front-right `(+d, −d)`, with `d = l/√2`.
    /// Roll torque is `d·(T0 + T1 − T2 − T3)`, pitch torque `d·(T1 + T2 − T0 − T3)`.
    X,
}

/// Yaw drag sign of each rotor: the reaction torque of rotor `i` about body z is
/// `YAW_SIGN[i]·k_d·ω_i²`.
pub const YAW_SIGN: [f64; 4] = [1.0, -1.0, 1.0, -1.0];

impl Layout {
    /// Rotor positions `(x, y)` in the body frame for an arm length `arm`.
    pub fn rotor_positions(self, arm: f64) -> [[f64; 2]; 4] {
        match self {
            Layout::Plus => [[arm, 0.0], [0.0, arm], [-arm, 0.0], [0.0, -arm]],
            Layout::X => {
                let d = arm * std::f64::consts::FRAC_1_SQRT_2;
                [[d, d], [-d, d], [-d, -d], [d, -d]]
            }
        }
    }
}

/// Physical parameters of a quadrotor. Units are SI except rotor speeds, which are in
/// the preset's own raw unit (see [`QuadParams::seed_quadcopter`] and
/// [`QuadParams::crazyflie2`]): thrust is `k_t·ω²` and yaw drag `k_d·ω²` in whatever
/// unit `ω` is given.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[non_exhaustive]
pub struct QuadParams {
    /// Mass `m` (kg).
    pub mass: f64,
    /// Principal moments of inertia `(I_xx, I_yy, I_zz)` (kg·m²).
    pub inertia: [f64; 3],
    /// Distance from the centre of mass to each rotor `l` (m).
    pub arm_length: f64,
    /// Rotor placement.
    pub layout: Layout,
    /// Thrust coefficient: rotor thrust `T_i = k_t·ω_i²` (N per unit²).
    pub k_t: f64,
    /// Yaw drag coefficient: rotor reaction torque `Q_i = k_d·ω_i²` (N·m per unit²).
    pub k_d: f64,
    /// Linear translational drag `c`: force `−c·v` in the world frame (kg/s).
    pub translational_drag: f64,
    /// Lowest rotor speed a command may ask for.
    pub omega_min: f64,
    /// Highest rotor speed a command may ask for.
    pub omega_max: f64,
    /// Time constant `τ_m` of a first-order motor lag `dω/dt = (ω_cmd − ω)/τ_m` (s);
    /// `None` means rotors reach their commanded speed instantly.
    pub motor_tau: Option<f64>,
    /// Gravitational acceleration `g` (m/s², acting along −z of the world frame).
    pub gravity: f64,
}

impl QuadParams {
    /// The seed quadcopter of the ETGL comparison paper, Table 1 (docs/papers.md §2): m 1.25 kg,
    /// l 0.25 m, k_t 2.98e-5, k_d 1.14e-7, I = diag(0.0118, 0.0118, 0.0223), drag
    /// 0.15 kg/s, g 9.81, rotor speeds in [0, 900], `+` layout, no motor lag (paper).
    ///
    /// **Units.** The paper calls the rotor speeds "RPM", but the thrust is `k_t·ω²`
    /// with `ω` the *raw* value in [0, 900]. Only that reading can fly: hover is at
    /// `ω = √(m·g / 4k_t) ≈ 320.7` and the thrust-to-weight ratio at `ω = 900` is
    /// `4·k_t·900² / (m·g) ≈ 7.9`. Converting 900 RPM to rad/s (94.2) would give a
    /// total thrust of 1.06 N against a weight of 12.26 N.
    pub fn seed_quadcopter() -> Self {
        Self {
            mass: 1.25,
            inertia: [0.0118, 0.0118, 0.0223],
            arm_length: 0.25,
            layout: Layout::Plus,
            k_t: 2.98e-5,
            k_d: 1.14e-7,
            translational_drag: 0.15,
            omega_min: 0.0,
            omega_max: 900.0,
            motor_tau: None,
            gravity: 9.81,
        }
    }

    /// A Crazyflie 2.x (the `cf2x` model of gym-pybullet-drones): m 0.027 kg, arm
    /// 0.0397 m, `X` layout, k_f 3.16e-10 N/RPM², k_m 7.94e-12 N·m/RPM²,
    /// I = diag(1.4e-5, 1.4e-5, 2.17e-5), g 9.81, no drag and no motor lag.
    /// Rotor speeds are in RPM, from 0 to `√(2.25·m·g / 4k_f) ≈ 21 714` RPM
    /// (thrust-to-weight 2.25, as in gym-pybullet-drones); hover is at ≈ 14 476 RPM.
    pub fn crazyflie2() -> Self {
        let (mass, k_t, gravity) = (0.027, 3.16e-10, 9.81);
        Self {
            mass,
            inertia: [1.4e-5, 1.4e-5, 2.17e-5],
            arm_length: 0.0397,
            layout: Layout::X,
            k_t,
            k_d: 7.94e-12,
            translational_drag: 0.0,
            omega_min: 0.0,
            omega_max: (2.25 * mass * gravity / (4.0 * k_t)).sqrt(),
            motor_tau: None,
            gravity,
        }
    }

    /// The same parameters with a first-order motor lag of time constant `tau` (s).
    pub fn with_motor_lag(mut self, tau: f64) -> Self {
        self.motor_tau = Some(tau);
        self
    }

    /// The same parameters with another translational drag coefficient (kg/s).
    pub fn with_translational_drag(mut self, c: f64) -> Self {
        self.translational_drag = c;
        self
    }

    /// The rotor speed at which the four rotors together carry the weight:
    /// `√(m·g / 4k_t)`.
    pub fn hover_omega(&self) -> f64 {
        (self.mass * self.gravity / (4.0 * self.k_t)).sqrt()
    }

    /// Total thrust at full rotor speed divided by the weight: `4·k_t·ω_max² / (m·g)`.
    pub fn thrust_to_weight(&self) -> f64 {
        4.0 * self.k_t * self.omega_max * self.omega_max / (self.mass * self.gravity)
    }

    /// Checks that every parameter is finite and in range.
    pub fn validate(&self) -> Result<(), QuadError> {
        let positive = [
            ("mass", self.mass),
            ("inertia[0]", self.inertia[0]),
            ("inertia[1]", self.inertia[1]),
            ("inertia[2]", self.inertia[2]),
            ("arm_length", self.arm_length),
        ];
        for (name, value) in positive {
            if !(value.is_finite() && value > 0.0) {
                return Err(QuadError::InvalidParam {
                    name,
                    value,
                    reason: "must be finite and > 0",
                });
            }
        }
        let non_negative = [
            ("k_t", self.k_t),
            ("k_d", self.k_d),
            ("translational_drag", self.translational_drag),
            ("omega_min", self.omega_min),
        ];
        for (name, value) in non_negative {
            if !(value.is_finite() && value >= 0.0) {
                return Err(QuadError::InvalidParam {
                    name,
                    value,
                    reason: "must be finite and >= 0",
                });
            }
        }
        if !(self.omega_max.is_finite() && self.omega_max > self.omega_min) {
            return Err(QuadError::InvalidParam {
                name: "omega_max",
                value: self.omega_max,
                reason: "must be finite and > omega_min",
            });
        }
        if !self.gravity.is_finite() {
            return Err(QuadError::InvalidParam {
                name: "gravity",
                value: self.gravity,
                reason: "must be finite",
            });
        }
        if let Some(tau) = self.motor_tau
            && !(tau.is_finite() && tau > 0.0)
        {
            return Err(QuadError::InvalidParam {
                name: "motor_tau",
                value: tau,
                reason: "must be finite and > 0",
            });
        }
        Ok(())
    }
}

impl Default for QuadParams {
    /// The seed quadcopter ([`QuadParams::seed_quadcopter`]).
    fn default() -> Self {
        Self::seed_quadcopter()
    }
}

/// The seed quadcopter of docs/papers.md §2 (Table 1); see [`QuadParams::seed_quadcopter`].
pub fn seed_quadcopter() -> QuadParams {
    QuadParams::seed_quadcopter()
}

/// A Crazyflie 2.x; see [`QuadParams::crazyflie2`].
pub fn crazyflie2() -> QuadParams {
    QuadParams::crazyflie2()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn seed_units_note_holds() {
        let p = seed_quadcopter();
        assert!(
            (p.hover_omega() - 320.7).abs() < 0.05,
            "{}",
            p.hover_omega()
        );
        assert!(
            (p.thrust_to_weight() - 7.9).abs() < 0.05,
            "{}",
            p.thrust_to_weight()
        );
        // Reading 900 as RPM converted to rad/s cannot lift the drone.
        let w = 900.0 * 2.0 * std::f64::consts::PI / 60.0;
        let thrust = 4.0 * p.k_t * w * w;
        assert!((thrust - 1.06).abs() < 0.01 && thrust < p.mass * p.gravity);
    }

    #[test]
    fn crazyflie_hover_and_limit() {
        let p = crazyflie2();
        assert!(
            (p.hover_omega() - 14476.0).abs() < 1.0,
            "{}",
            p.hover_omega()
        );
        assert!((p.thrust_to_weight() - 2.25).abs() < 1e-9);
        p.validate().unwrap();
    }

    #[test]
    fn validate_names_the_bad_value() {
        let mut p = seed_quadcopter();
        p.inertia[1] = -1.0;
        assert!(matches!(
            p.validate(),
            Err(QuadError::InvalidParam {
                name: "inertia[1]",
                ..
            })
        ));
        let mut p = seed_quadcopter();
        p.omega_max = p.omega_min;
        assert!(matches!(
            p.validate(),
            Err(QuadError::InvalidParam {
                name: "omega_max",
                ..
            })
        ));
        let p = seed_quadcopter().with_motor_lag(f64::NAN);
        assert!(matches!(
            p.validate(),
            Err(QuadError::InvalidParam {
                name: "motor_tau",
                ..
            })
        ));
    }
}
