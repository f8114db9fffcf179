//! The velocity-command drone: a first-order velocity response, solved exactly.
//!
//! AirSim's `moveByVelocity` is modelled as `v̇ = (c − v)/τ` with the command `c` held over
//! the agent step. Over a time `t` the exact solution is
//!
//! ```text
//! v(t) = c + (v₀ − c)·e^(−t/τ)
//! p(t) = p₀ + c·t + (v₀ − c)·τ·(1 − e^(−t/τ))
//! ```
//!
//! so sub-stepping never accumulates integration error: sub-steps only cut the path into the
//! straight segments that are swept against the scene. Each velocity component is a convex
//! combination of its start value and the command, so `|v_i| ≤ max(|v₀_i|, |c_i|)`.

use nalgebra::Vector3;

/// Position and velocity of a point drone (metres, m/s, world frame).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct KinematicState {
    /// Position of the drone's center.
    pub position: Vector3<f64>,
    /// Velocity.
    pub velocity: Vector3<f64>,
}

/// A first-order velocity response with time constant `tau` (thesis: 0.3 s).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FirstOrderVelocity {
    tau: f64,
}

impl FirstOrderVelocity {
    /// A response with time constant `tau > 0` (seconds). Returns `None` for a non-positive or
    /// non-finite `tau`.
    pub fn new(tau: f64) -> Option<Self> {
        (tau.is_finite() && tau > 0.0).then_some(Self { tau })
    }

    /// The time constant.
    pub fn tau(&self) -> f64 {
        self.tau
    }

    /// The state after holding `command` for `dt` seconds, exactly.
    pub fn advance(&self, s: &KinematicState, command: &Vector3<f64>, dt: f64) -> KinematicState {
        let e = (-dt / self.tau).exp();
        let dv = s.velocity - command;
        KinematicState {
            position: s.position + command * dt + dv * (self.tau * (1.0 - e)),
            velocity: command + dv * e,
        }
    }

    /// An upper bound on how far the exact path over a sub-step of `dt` strays from the chord
    /// between its end points, for velocity error `|v₀ − c| ≤ dv_max`: the sagitta bound
    /// `a_max·dt²/8` with `a_max = dv_max/τ`.
    pub fn chord_deviation_bound(&self, dv_max: f64, dt: f64) -> f64 {
        dv_max / self.tau * dt * dt / 8.0
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn advance_matches_fine_euler_integration() {
        let m = FirstOrderVelocity::new(0.3).unwrap();
        let s0 = KinematicState {
            position: Vector3::new(1.0, -2.0, 3.0),
            velocity: Vector3::new(0.5, 0.0, -1.0),
        };
        let c = Vector3::new(1.0, -1.0, 0.25);
        let exact = m.advance(&s0, &c, 0.5);
        // Independent reference: explicit Euler with a tiny step.
        let n = 200_000;
        let h = 0.5 / f64::from(n);
        let (mut p, mut v) = (s0.position, s0.velocity);
        for _ in 0..n {
            p += v * h;
            v += (c - v) / 0.3 * h;
        }
        assert!((exact.position - p).norm() < 1e-5, "{exact:?} vs {p}");
        assert!((exact.velocity - v).norm() < 1e-5);
    }

    #[test]
    fn composition_of_substeps_equals_one_step() {
        let m = FirstOrderVelocity::new(0.3).unwrap();
        let s0 = KinematicState {
            position: Vector3::zeros(),
            velocity: Vector3::new(-1.0, 0.3, 0.0),
        };
        let c = Vector3::new(1.0, 0.0, -1.0);
        let one = m.advance(&s0, &c, 0.5);
        let mut s = s0;
        for _ in 0..10 {
            s = m.advance(&s, &c, 0.05);
        }
        assert!((one.position - s.position).norm() < 1e-12);
        assert!((one.velocity - s.velocity).norm() < 1e-12);
        // After one time constant, 1 - 1/e of the velocity error is gone.
        let t = m.advance(&s0, &c, 0.3);
        let expect = c + (s0.velocity - c) * (-1.0f64).exp();
        assert!((t.velocity - expect).norm() < 1e-12);
    }

    #[test]
    fn bad_tau_is_rejected() {
        assert!(FirstOrderVelocity::new(0.0).is_none());
        assert!(FirstOrderVelocity::new(f64::NAN).is_none());
        assert!(FirstOrderVelocity::new(-1.0).is_none());
    }
}
