//! The double integrator and its exact discretization.
//!
//! Continuous time (seed eq. 14): ṗ = v, v̇ = u, per axis. With the acceleration `u`
//! held constant over a step of length `dt` (zero-order hold), the solution is exact:
//!
//! ```text
//! p(t) = p₀ + v₀·t + ½·u·t²      v(t) = v₀ + u·t      0 ≤ t ≤ dt
//! ```
//!
//! so [`step_exact`] introduces no discretization error, and the path inside a step is
//! a parabola per axis ([`Arc`]), which is what the swept validity checks of
//! [`geometry`](crate::geometry) test against obstacles.

use serde::{Deserialize, Serialize};

use crate::error::{DiError, check_finite};

/// The state of a `D`-dimensional double integrator: position and velocity.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct State<const D: usize> {
    /// Position (m).
    #[serde(with = "crate::serde_arr")]
    pub p: [f64; D],
    /// Velocity (m/s).
    #[serde(with = "crate::serde_arr")]
    pub v: [f64; D],
}

impl<const D: usize> State<D> {
    /// A state at position `p` with velocity `v`.
    pub const fn new(p: [f64; D], v: [f64; D]) -> Self {
        Self { p, v }
    }

    /// A state at rest at position `p`.
    pub const fn at_rest(p: [f64; D]) -> Self {
        Self { p, v: [0.0; D] }
    }

    /// True if every element is finite.
    pub fn is_finite(&self) -> bool {
        self.p.iter().chain(&self.v).all(|x| x.is_finite())
    }

    /// The path followed during one step of length `dt` under constant acceleration `a`.
    pub const fn arc(&self, a: [f64; D], dt: f64) -> Arc<D> {
        Arc {
            p0: self.p,
            v0: self.v,
            a,
            dt,
        }
    }
}

/// One exact double-integrator step under constant acceleration `a` (no checks; see
/// [`checked_step`] for validated input):
/// `p ← p + v·dt + ½·a·dt²`, `v ← v + a·dt`.
#[inline]
pub fn step_exact<const D: usize>(s: &State<D>, a: &[f64; D], dt: f64) -> State<D> {
    let half_dt2 = 0.5 * dt * dt;
    let mut out = *s;
    for i in 0..D {
        out.p[i] = s.p[i] + s.v[i] * dt + a[i] * half_dt2;
        out.v[i] = s.v[i] + a[i] * dt;
    }
    out
}

/// [`step_exact`] with validated input: every element of the state and the command
/// must be finite and `dt` finite and positive, and the result must be finite (huge
/// inputs may overflow). Never panics and never returns a NaN.
pub fn checked_step<const D: usize>(
    s: &State<D>,
    a: &[f64; D],
    dt: f64,
) -> Result<State<D>, DiError> {
    if !(dt.is_finite() && dt > 0.0) {
        return Err(DiError::InvalidDt(dt));
    }
    check_finite("position", &s.p)?;
    check_finite("velocity", &s.v)?;
    check_finite("acceleration", a)?;
    let next = step_exact(s, a, dt);
    if let Some((axis, &value)) = next.p.iter().enumerate().find(|(_, x)| !x.is_finite()) {
        return Err(DiError::Diverged {
            what: "position",
            axis,
            value,
        });
    }
    if let Some((axis, &value)) = next.v.iter().enumerate().find(|(_, x)| !x.is_finite()) {
        return Err(DiError::Diverged {
            what: "velocity",
            axis,
            value,
        });
    }
    Ok(next)
}

/// The path of one step: `p(t) = p0 + v0·t + ½·a·t²` for `t ∈ [0, dt]` (for a
/// negative `dt`, the swept checks cover `[dt, 0]`, the same parabola back in time).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Arc<const D: usize> {
    /// Position at the start of the step.
    pub p0: [f64; D],
    /// Velocity at the start of the step.
    pub v0: [f64; D],
    /// Constant acceleration during the step.
    pub a: [f64; D],
    /// Step length (s).
    pub dt: f64,
}

impl<const D: usize> Arc<D> {
    /// Position at time `t` (seconds after the start of the step).
    #[inline]
    pub fn position(&self, t: f64) -> [f64; D] {
        let mut out = self.p0;
        for i in 0..D {
            out[i] += self.v0[i] * t + 0.5 * self.a[i] * t * t;
        }
        out
    }

    /// Velocity at time `t`.
    #[inline]
    pub fn velocity(&self, t: f64) -> [f64; D] {
        let mut out = self.v0;
        for i in 0..D {
            out[i] += self.a[i] * t;
        }
        out
    }

    /// The exact range `[min, max]` of coordinate `axis` over `t ∈ [0, dt]`: the extremes
    /// of a parabola lie at the ends or at its vertex `t* = −v0/a`. NaN in, NaN out (so
    /// that range tests fail on it).
    pub fn axis_range(&self, axis: usize) -> (f64, f64) {
        let (p, v, a) = (self.p0[axis], self.v0[axis], self.a[axis]);
        let at = |t: f64| p + v * t + 0.5 * a * t * t;
        let end = at(self.dt);
        if p.is_nan() || end.is_nan() {
            return (f64::NAN, f64::NAN);
        }
        let (mut lo, mut hi) = (p.min(end), p.max(end));
        if a != 0.0 {
            let tv = -v / a;
            // The interval runs from 0 to dt (backward if dt < 0).
            if tv > self.dt.min(0.0) && tv < self.dt.max(0.0) {
                let x = at(tv);
                if x.is_nan() {
                    return (f64::NAN, f64::NAN);
                }
                lo = lo.min(x);
                hi = hi.max(x);
            }
        }
        (lo, hi)
    }

    /// The Euclidean norm of the acceleration, which bounds how far the path strays
    /// from its chords: on a sub-interval of length `h`, by at most `|a|·h²/8`.
    pub fn accel_norm(&self) -> f64 {
        self.a.iter().map(|x| x * x).sum::<f64>().sqrt()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn one_step_by_hand() {
        let s = State::new([1.0, 2.0, 3.0], [0.5, -1.0, 0.0]);
        let n = step_exact(&s, &[1.0, 0.0, -1.0], 0.1);
        // p = p0 + v·0.1 + 0.5·a·0.01
        assert!((n.p[0] - 1.055).abs() < 1e-15);
        assert!((n.p[1] - 1.9).abs() < 1e-15);
        assert!((n.p[2] - 2.995).abs() < 1e-15);
        assert!((n.v[0] - 0.6).abs() < 1e-15);
        assert!((n.v[1] + 1.0).abs() < 1e-15);
        assert!((n.v[2] + 0.1).abs() < 1e-15);
    }

    #[test]
    fn checked_step_rejects_bad_input() {
        let s = State::new([0.0, 0.0], [0.0, 0.0]);
        assert_eq!(
            checked_step(&s, &[0.0, 0.0], 0.0),
            Err(DiError::InvalidDt(0.0))
        );
        assert!(matches!(
            checked_step(&s, &[0.0, 0.0], f64::NAN),
            Err(DiError::InvalidDt(_))
        ));
        assert!(matches!(
            checked_step(&s, &[0.0, f64::NAN], 0.1),
            Err(DiError::NonFinite {
                what: "acceleration",
                axis: 1,
                ..
            })
        ));
        let s = State::new([0.0, f64::INFINITY], [0.0, 0.0]);
        assert!(matches!(
            checked_step(&s, &[0.0, 0.0], 0.1),
            Err(DiError::NonFinite {
                what: "position",
                axis: 1,
                ..
            })
        ));
        let s = State::new([f64::MAX, 0.0], [f64::MAX, 0.0]);
        assert!(matches!(
            checked_step(&s, &[0.0, 0.0], 1.0),
            Err(DiError::Diverged {
                what: "position",
                axis: 0,
                ..
            })
        ));
    }

    #[test]
    fn axis_range_includes_the_vertex() {
        // Thrown up at 1 m/s against −10 m/s²: apex at t = 0.1, height 0.05.
        let arc = State::new([0.0], [1.0]).arc([-10.0], 0.3);
        let (lo, hi) = arc.axis_range(0);
        assert!((hi - 0.05).abs() < 1e-15);
        // End: 0.3 − 5·0.09 = −0.15.
        assert!((lo + 0.15).abs() < 1e-15);
    }
}
