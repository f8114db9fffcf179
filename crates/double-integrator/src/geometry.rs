//! Boxes, spheres and swept (continuous-time) collision checks against a step's
//! parabolic path.
//!
//! Within one step the path is `p(t) = p0 + v0·t + ½·a·t²` ([`Arc`]). Two tests:
//!
//! - **Boxes: exact.** Let `S = {t ∈ [0, dt] : p(t) ∈ B}` (closed). If `S` is not
//!   empty, its smallest element `t*` is either `0` or a time at which one coordinate
//!   crosses one face plane of `B`: otherwise every coordinate would be strictly
//!   inside its slab at `t*`, and by continuity slightly before `t*` too. So testing
//!   `p(t)` at `t = 0`, `t = dt`, every root in `[0, dt]` of `pᵢ(t) = minᵢ` and
//!   `pᵢ(t) = maxᵢ`, and every vertex `−v0ᵢ/aᵢ` (which catches grazing contacts whose
//!   discriminant rounds below zero) decides the question. Root round-off is absorbed
//!   by inflating the box by [`CONTACT_TOL`] for these point tests, so the check errs
//!   only on the side of reporting a collision within `CONTACT_TOL` of a face.
//! - **Spheres: provably conservative subdivision.** On a sub-interval of length `h`
//!   the path deviates from its chord by at most `|a|·h²/8` (the deviation is
//!   `½·a·(t−t₀)(t₁−t)`). A sub-interval is free if the chord's distance to the centre
//!   exceeds `r + |a|h²/8`; otherwise it is halved. The check reports a collision when an
//!   end point is inside, when the bound can no longer separate (`|a|h²/8 ≤
//!   CONTACT_TOL`, so the path comes within `r + 2·CONTACT_TOL` of the centre), or when
//!   a budget of [`SPHERE_SPLIT_BUDGET`] subdivisions runs out. It never misses a
//!   collision, and it flags a free step only if the path passes within about
//!   `2·CONTACT_TOL` of the surface (or the inputs are so large that the arithmetic
//!   overflows).
//!
//! Obstacles are closed sets: touching a face counts as a collision.

use serde::{Deserialize, Serialize};

use crate::dynamics::Arc;
use crate::error::{DiError, check_finite};

/// Distance (m) within which a contact test may report a collision that exact
/// arithmetic would not: the tolerance for root round-off in the swept checks.
pub const CONTACT_TOL: f64 = 1e-9;

/// The largest number of interval halvings the sphere test performs before it gives up
/// and conservatively reports a collision. Real steps need a handful.
pub const SPHERE_SPLIT_BUDGET: usize = 256;

/// An axis-aligned box `[min, max]` (closed).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Aabb<const D: usize> {
    /// Lower corner.
    #[serde(with = "crate::serde_arr")]
    pub min: [f64; D],
    /// Upper corner.
    #[serde(with = "crate::serde_arr")]
    pub max: [f64; D],
}

impl<const D: usize> Aabb<D> {
    /// A box from its corners. Errors if a coordinate is not finite or `min > max`.
    pub fn new(min: [f64; D], max: [f64; D]) -> Result<Self, DiError> {
        let b = Self { min, max };
        b.validate("box")?;
        Ok(b)
    }

    /// A box from its centre and half extents.
    pub fn from_center(center: [f64; D], half: [f64; D]) -> Result<Self, DiError> {
        let mut min = center;
        let mut max = center;
        for i in 0..D {
            min[i] -= half[i];
            max[i] += half[i];
        }
        Self::new(min, max)
    }

    pub(crate) fn validate(&self, field: &'static str) -> Result<(), DiError> {
        check_finite(field, &self.min)?;
        check_finite(field, &self.max)?;
        if let Some(i) = (0..D).find(|&i| self.min[i] > self.max[i]) {
            return Err(DiError::config(
                field,
                format!(
                    "min[{i}] = {} is above max[{i}] = {}",
                    self.min[i], self.max[i]
                ),
            ));
        }
        Ok(())
    }

    /// The centre.
    pub fn center(&self) -> [f64; D] {
        let mut c = self.min;
        for i in 0..D {
            c[i] = 0.5 * (self.min[i] + self.max[i]);
        }
        c
    }

    /// True if `p` lies in the box (faces included).
    pub fn contains(&self, p: &[f64; D]) -> bool {
        (0..D).all(|i| p[i] >= self.min[i] && p[i] <= self.max[i])
    }

    /// True if `p` lies in the box grown by `tol` on every side.
    fn contains_tol(&self, p: &[f64; D], tol: f64) -> bool {
        (0..D).all(|i| p[i] >= self.min[i] - tol && p[i] <= self.max[i] + tol)
    }

    /// Euclidean distance from `p` to the box (0 inside).
    pub fn distance(&self, p: &[f64; D]) -> f64 {
        let mut d2 = 0.0;
        for i in 0..D {
            let e = (self.min[i] - p[i]).max(p[i] - self.max[i]).max(0.0);
            d2 += e * e;
        }
        d2.sqrt()
    }

    /// True if the path of one step meets the box at any `t ∈ [0, dt]` (exact up to
    /// [`CONTACT_TOL`]; see the [module docs](self)).
    pub fn hit_by(&self, arc: &Arc<D>) -> bool {
        // Broad phase: the exact per-axis range of the arc against the slabs.
        for i in 0..D {
            let (lo, hi) = arc.axis_range(i);
            if !(hi >= self.min[i] - CONTACT_TOL && lo <= self.max[i] + CONTACT_TOL) {
                return false;
            }
        }
        let tol = CONTACT_TOL;
        // The step spans 0..dt (backward in time if dt < 0).
        let (t_lo, t_hi) = (arc.dt.min(0.0), arc.dt.max(0.0));
        let test = |t: f64| t >= t_lo && t <= t_hi && self.contains_tol(&arc.position(t), tol);
        if test(0.0) || test(arc.dt) {
            return true;
        }
        for i in 0..D {
            let (p, v, a) = (arc.p0[i], arc.v0[i], arc.a[i]);
            if a != 0.0 && test(-v / a) {
                return true;
            }
            for plane in [self.min[i], self.max[i]] {
                let (r1, r2) = quadratic_roots(0.5 * a, v, p - plane);
                if r1.is_some_and(test) || r2.is_some_and(test) {
                    return true;
                }
            }
        }
        false
    }
}

/// Real roots of `a·t² + b·t + c = 0` (numerically stable form). A degenerate
/// equation with every `t` a solution gives no roots: the caller tests `t = 0`.
fn quadratic_roots(a: f64, b: f64, c: f64) -> (Option<f64>, Option<f64>) {
    if a == 0.0 {
        return if b == 0.0 {
            (None, None)
        } else {
            (Some(-c / b), None)
        };
    }
    let disc = b * b - 4.0 * a * c;
    if disc.is_nan() || disc < 0.0 {
        return (None, None);
    }
    let q = -0.5 * (b + b.signum() * disc.sqrt());
    if q == 0.0 {
        // b = 0 and c = 0: a double root at 0.
        return (Some(0.0), None);
    }
    (Some(q / a), Some(c / q))
}

/// A ball `|p − center| ≤ radius` (closed).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Sphere<const D: usize> {
    /// Centre.
    #[serde(with = "crate::serde_arr")]
    pub center: [f64; D],
    /// Radius (m).
    pub radius: f64,
}

impl<const D: usize> Sphere<D> {
    /// A sphere. Errors if a number is not finite or the radius is negative.
    pub fn new(center: [f64; D], radius: f64) -> Result<Self, DiError> {
        let s = Self { center, radius };
        s.validate("sphere")?;
        Ok(s)
    }

    pub(crate) fn validate(&self, field: &'static str) -> Result<(), DiError> {
        check_finite(field, &self.center)?;
        if !(self.radius.is_finite() && self.radius >= 0.0) {
            return Err(DiError::config(
                field,
                format!("radius must be finite and >= 0, got {}", self.radius),
            ));
        }
        Ok(())
    }

    /// Distance from `p` to the centre.
    pub fn center_distance(&self, p: &[f64; D]) -> f64 {
        dist(p, &self.center)
    }

    /// True if `p` lies in the ball (surface included).
    pub fn contains(&self, p: &[f64; D]) -> bool {
        self.center_distance(p) <= self.radius
    }

    /// Euclidean distance from `p` to the ball (0 inside).
    pub fn distance(&self, p: &[f64; D]) -> f64 {
        (self.center_distance(p) - self.radius).max(0.0)
    }

    /// True if the path of one step may meet the ball: never false when it does, and
    /// true for a free step only within about `2·CONTACT_TOL` of the surface (see the
    /// [module docs](self)).
    pub fn hit_by(&self, arc: &Arc<D>) -> bool {
        let r = self.radius;
        let amag = arc.accel_norm();
        let mut stack = [(0.0, 0.0); 64];
        let mut top = 1;
        stack[0] = (0.0, arc.dt);
        let mut splits = 0;
        while top > 0 {
            top -= 1;
            let (t0, t1) = stack[top];
            let (q0, q1) = (arc.position(t0), arc.position(t1));
            if self.contains(&q0) || self.contains(&q1) {
                return true;
            }
            let h = t1 - t0;
            let dev = amag * h * h / 8.0;
            if segment_distance(&self.center, &q0, &q1) > r + dev {
                continue;
            }
            // Not separated (or NaN): refine, or give up conservatively.
            if dev.is_nan()
                || dev <= CONTACT_TOL
                || splits >= SPHERE_SPLIT_BUDGET
                || top + 2 > stack.len()
            {
                return true;
            }
            splits += 1;
            let tm = 0.5 * (t0 + t1);
            stack[top] = (tm, t1);
            stack[top + 1] = (t0, tm);
            top += 2;
        }
        false
    }
}

/// Euclidean distance between two points.
pub fn dist<const D: usize>(a: &[f64; D], b: &[f64; D]) -> f64 {
    let mut s = 0.0;
    for i in 0..D {
        let d = a[i] - b[i];
        s += d * d;
    }
    s.sqrt()
}

/// Distance from `c` to the segment `[a, b]`.
fn segment_distance<const D: usize>(c: &[f64; D], a: &[f64; D], b: &[f64; D]) -> f64 {
    let (mut ab2, mut acab) = (0.0, 0.0);
    for i in 0..D {
        let ab = b[i] - a[i];
        ab2 += ab * ab;
        acab += (c[i] - a[i]) * ab;
    }
    let s = if ab2 > 0.0 {
        (acab / ab2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    let mut d2 = 0.0;
    for i in 0..D {
        let e = a[i] + s * (b[i] - a[i]) - c[i];
        d2 += e * e;
    }
    d2.sqrt()
}

/// An obstacle: a closed box or ball.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "shape", rename_all = "snake_case")]
#[non_exhaustive]
pub enum Obstacle<const D: usize> {
    /// An axis-aligned box.
    Box(Aabb<D>),
    /// A ball.
    Sphere(Sphere<D>),
}

impl<const D: usize> Obstacle<D> {
    /// True if `p` is inside (surface included).
    pub fn contains(&self, p: &[f64; D]) -> bool {
        match self {
            Obstacle::Box(b) => b.contains(p),
            Obstacle::Sphere(s) => s.contains(p),
        }
    }

    /// Euclidean distance from `p` to the obstacle (0 inside).
    pub fn distance(&self, p: &[f64; D]) -> f64 {
        match self {
            Obstacle::Box(b) => b.distance(p),
            Obstacle::Sphere(s) => s.distance(p),
        }
    }

    /// The swept check of one step (see [`Aabb::hit_by`] and [`Sphere::hit_by`]).
    pub fn hit_by(&self, arc: &Arc<D>) -> bool {
        match self {
            Obstacle::Box(b) => b.hit_by(arc),
            Obstacle::Sphere(s) => s.hit_by(arc),
        }
    }

    /// The centre (of the box or the ball).
    pub fn center(&self) -> [f64; D] {
        match self {
            Obstacle::Box(b) => b.center(),
            Obstacle::Sphere(s) => s.center,
        }
    }

    /// The same obstacle moved so that its centre is `c`.
    pub fn centered_at(&self, c: [f64; D]) -> Self {
        match *self {
            Obstacle::Box(b) => {
                let mut out = b;
                for i in 0..D {
                    let h = 0.5 * (b.max[i] - b.min[i]);
                    out.min[i] = c[i] - h;
                    out.max[i] = c[i] + h;
                }
                Obstacle::Box(out)
            }
            Obstacle::Sphere(s) => Obstacle::Sphere(Sphere {
                center: c,
                radius: s.radius,
            }),
        }
    }

    /// Half extents of the obstacle's bounding box.
    pub fn half_extents(&self) -> [f64; D] {
        match self {
            Obstacle::Box(b) => {
                let mut h = [0.0; D];
                for i in 0..D {
                    h[i] = 0.5 * (b.max[i] - b.min[i]);
                }
                h
            }
            Obstacle::Sphere(s) => [s.radius; D],
        }
    }

    pub(crate) fn validate(&self, field: &'static str) -> Result<(), DiError> {
        match self {
            Obstacle::Box(b) => b.validate(field),
            Obstacle::Sphere(s) => s.validate(field),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dynamics::State;

    #[test]
    fn tunnelling_through_a_thin_wall_is_caught() {
        // A 1 cm wall at x ∈ [1.0, 1.01]; the step goes from x = 0.9 to x = 1.1.
        let wall = Aabb::new([1.0, 0.0], [1.01, 10.0]).unwrap();
        let arc = State::new([0.9, 5.0], [2.0, 0.0]).arc([0.0, 0.0], 0.1);
        assert!(!wall.contains(&arc.p0) && !wall.contains(&arc.position(0.1)));
        assert!(wall.hit_by(&arc));
        // The same wall, passed at y above it: free.
        let low = Aabb::new([1.0, 0.0], [1.01, 4.0]).unwrap();
        assert!(!low.hit_by(&arc));
    }

    #[test]
    fn parabola_over_a_box_corner() {
        // Up at 1 m/s, decelerating at 10 m/s²: apex height 0.05 at t = 0.1.
        let arc = State::new([0.0, 0.0], [1.0, 1.0]).arc([0.0, -10.0], 0.2);
        let above = Aabb::new([0.09, 0.049], [0.11, 0.06]).unwrap();
        let clear = Aabb::new([0.09, 0.051], [0.11, 0.06]).unwrap();
        assert!(above.hit_by(&arc));
        assert!(!clear.hit_by(&arc));
    }

    #[test]
    fn backward_arcs_cover_the_interval_from_dt_to_0() {
        // dt < 0 runs the same parabola back in time: from x = 1.1 back through the wall.
        let wall = Aabb::new([1.0, 0.0], [1.01, 10.0]).unwrap();
        let back = State::new([1.1, 5.0], [2.0, 0.0]).arc([0.0, 0.0], -0.1);
        assert!(wall.hit_by(&back));
        let ball = Sphere::new([1.0, 5.0], 0.001).unwrap();
        assert!(ball.hit_by(&back));
        // The vertex of a backward arc is inside the range.
        let up = State::new([0.0], [-1.0]).arc([-10.0], -0.3);
        assert!((up.axis_range(0).1 - 0.05).abs() < 1e-15);
    }

    #[test]
    fn sphere_sweep_catches_a_pass_through() {
        let ball = Sphere::new([1.0, 0.0, 0.0], 0.05).unwrap();
        let arc = State::new([0.8, 0.0, 0.0], [4.0, 0.0, 0.0]).arc([0.0; 3], 0.1);
        assert!(ball.hit_by(&arc));
        let miss = State::new([0.8, 0.06, 0.0], [4.0, 0.0, 0.0]).arc([0.0; 3], 0.1);
        assert!(!ball.hit_by(&miss));
    }

    #[test]
    fn quadratic_roots_are_stable() {
        let (a, b) = quadratic_roots(1.0, -3.0, 2.0);
        let mut r = [a.unwrap(), b.unwrap()];
        r.sort_by(f64::total_cmp);
        assert_eq!(r, [1.0, 2.0]);
        assert_eq!(quadratic_roots(0.0, 2.0, -1.0), (Some(0.5), None));
        assert_eq!(quadratic_roots(1.0, 0.0, 1.0), (None, None));
        // Tiny leading coefficient: the small root stays accurate.
        let (r1, r2) = quadratic_roots(1e-12, 1.0, -1.0);
        let small = if r1.unwrap().abs() < r2.unwrap().abs() {
            r1
        } else {
            r2
        };
        assert!((small.unwrap() - 1.0).abs() < 1e-9);
    }

    #[test]
    fn obstacle_serde_roundtrip() {
        let o = Obstacle::Box(Aabb::new([0.0, 1.0], [2.0, 3.0]).unwrap());
        let s = serde_json::to_string(&o).unwrap();
        assert_eq!(serde_json::from_str::<Obstacle<2>>(&s).unwrap(), o);
        assert!(serde_json::from_str::<Obstacle<3>>(&s).is_err());
    }
}
