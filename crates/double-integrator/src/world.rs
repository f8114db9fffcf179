//! The valid set `X_valid`: workspace bounds, per-axis velocity bounds and obstacles,
//! with swept (continuous-time) checking of each step.

use serde::{Deserialize, Serialize};

use crate::dynamics::{Arc, State};
use crate::error::DiError;
use crate::geometry::{Aabb, Obstacle};

/// Slack (m/s) on the velocity bound, so that a speed reached by summing exact
/// increments (20 pushes of 0.1 m/s make 2.0000000000000004) is not a violation.
pub const SPEED_TOL: f64 = 1e-9;

/// Why a state or a step left the valid set.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[non_exhaustive]
pub enum Violation {
    /// The path left the workspace along `axis`.
    Bounds {
        /// The axis.
        axis: usize,
    },
    /// The velocity along `axis` exceeded the bound.
    Speed {
        /// The axis.
        axis: usize,
    },
    /// The path met obstacle `index` (fixed obstacles first, then random ones).
    Obstacle {
        /// Index of the obstacle in [`World::obstacles`].
        index: usize,
    },
}

/// A workspace with obstacles and a per-axis speed bound.
///
/// The valid set is `{(p, v) : p ∈ workspace, |vᵢ| ≤ max_speed for every i, p in no
/// obstacle}`. A step is valid if the whole path of the step stays in it: the
/// velocity is linear in `t`, so its bound is checked at the ends; the workspace is
/// checked with the exact range of each coordinate's parabola; obstacles with the
/// swept checks of [`geometry`](crate::geometry).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct World<const D: usize> {
    workspace: Aabb<D>,
    max_speed: f64,
    obstacles: Vec<Obstacle<D>>,
}

impl<const D: usize> World<D> {
    /// A world. Errors if the workspace is degenerate (not finite, or zero width on an
    /// axis), the speed bound is not finite and positive, or an obstacle is invalid.
    pub fn new(
        workspace: Aabb<D>,
        max_speed: f64,
        obstacles: Vec<Obstacle<D>>,
    ) -> Result<Self, DiError> {
        if D == 0 {
            return Err(DiError::config("dim", "the dimension must be at least 1"));
        }
        workspace.validate("workspace")?;
        if let Some(i) = (0..D).find(|&i| workspace.max[i] <= workspace.min[i]) {
            return Err(DiError::config(
                "workspace",
                format!("axis {i} has zero width"),
            ));
        }
        if let Some(i) = (0..D).find(|&i| {
            !(workspace.max[i] - workspace.min[i]).is_finite()
                || !(workspace.max[i] + workspace.min[i]).is_finite()
        }) {
            return Err(DiError::config(
                "workspace",
                format!("axis {i} is too large to represent its width and centre"),
            ));
        }
        if !(max_speed.is_finite() && max_speed > 0.0) {
            return Err(DiError::config(
                "max_speed",
                format!("must be finite and > 0, got {max_speed}"),
            ));
        }
        for o in &obstacles {
            o.validate("obstacles")?;
        }
        Ok(Self {
            workspace,
            max_speed,
            obstacles,
        })
    }

    /// The workspace box.
    pub fn workspace(&self) -> &Aabb<D> {
        &self.workspace
    }

    /// The per-axis speed bound (m/s).
    pub fn max_speed(&self) -> f64 {
        self.max_speed
    }

    /// The obstacles.
    pub fn obstacles(&self) -> &[Obstacle<D>] {
        &self.obstacles
    }

    /// Replaces the obstacles (they are validated).
    pub fn set_obstacles(&mut self, obstacles: Vec<Obstacle<D>>) -> Result<(), DiError> {
        for o in &obstacles {
            o.validate("obstacles")?;
        }
        self.obstacles = obstacles;
        Ok(())
    }

    pub(crate) fn obstacles_mut(&mut self) -> &mut Vec<Obstacle<D>> {
        &mut self.obstacles
    }

    /// Checks one state: inside the workspace, within the speed bound, in no obstacle.
    /// A non-finite state is a bounds violation.
    pub fn check_state(&self, s: &State<D>) -> Result<(), Violation> {
        for i in 0..D {
            if !(s.p[i] >= self.workspace.min[i] && s.p[i] <= self.workspace.max[i]) {
                return Err(Violation::Bounds { axis: i });
            }
        }
        for i in 0..D {
            if s.v[i].is_nan() || s.v[i].abs() > self.max_speed + SPEED_TOL {
                return Err(Violation::Speed { axis: i });
            }
        }
        match self.obstacles.iter().position(|o| o.contains(&s.p)) {
            Some(index) => Err(Violation::Obstacle { index }),
            None => Ok(()),
        }
    }

    /// Checks the whole path of one step (the start state is assumed valid; its
    /// velocity is checked too, as a step that starts too fast is not valid).
    /// Bounds are checked before speed and speed before obstacles.
    pub fn check_arc(&self, arc: &Arc<D>) -> Result<(), Violation> {
        for i in 0..D {
            let (lo, hi) = arc.axis_range(i);
            if !(lo >= self.workspace.min[i] && hi <= self.workspace.max[i]) {
                return Err(Violation::Bounds { axis: i });
            }
        }
        let v1 = arc.velocity(arc.dt);
        for i in 0..D {
            let (m0, m1) = (arc.v0[i].abs(), v1[i].abs());
            if m0.is_nan() || m1.is_nan() || m0.max(m1) > self.max_speed + SPEED_TOL {
                return Err(Violation::Speed { axis: i });
            }
        }
        match self.obstacles.iter().position(|o| o.hit_by(arc)) {
            Some(index) => Err(Violation::Obstacle { index }),
            None => Ok(()),
        }
    }

    /// Distance from `p` to the nearest obstacle (infinite with none).
    pub fn clearance(&self, p: &[f64; D]) -> f64 {
        self.obstacles
            .iter()
            .map(|o| o.distance(p))
            .fold(f64::INFINITY, f64::min)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn world() -> World<2> {
        let ws = Aabb::new([0.0, 0.0], [10.0, 10.0]).unwrap();
        let ob = Obstacle::Box(Aabb::new([4.0, 4.0], [6.0, 6.0]).unwrap());
        World::new(ws, 2.0, vec![ob]).unwrap()
    }

    #[test]
    fn state_checks() {
        let w = world();
        assert_eq!(w.check_state(&State::at_rest([1.0, 1.0])), Ok(()));
        assert_eq!(w.check_state(&State::at_rest([0.0, 10.0])), Ok(()));
        assert_eq!(
            w.check_state(&State::at_rest([-0.1, 1.0])),
            Err(Violation::Bounds { axis: 0 })
        );
        assert_eq!(
            w.check_state(&State::new([1.0, 1.0], [0.0, -2.5])),
            Err(Violation::Speed { axis: 1 })
        );
        assert_eq!(
            w.check_state(&State::at_rest([5.0, 4.0])),
            Err(Violation::Obstacle { index: 0 })
        );
        assert_eq!(
            w.check_state(&State::at_rest([f64::NAN, 1.0])),
            Err(Violation::Bounds { axis: 0 })
        );
    }

    #[test]
    fn a_step_that_leaves_and_returns_is_a_violation() {
        // Starts at x = 0.01 moving out at 1 m/s, pushed back at 10 m/s²: the path
        // reaches x = 0.01 − 0.05 < 0 at t = 0.1 and ends inside at t = 0.25.
        let w = world();
        let arc = State::new([0.01, 5.0], [-1.0, 0.0]).arc([10.0, 0.0], 0.25);
        assert!(arc.position(0.25)[0] > 0.0);
        assert_eq!(w.check_arc(&arc), Err(Violation::Bounds { axis: 0 }));
    }

    #[test]
    fn nan_paths_are_never_valid() {
        let w = world();
        let nan_v = State::new([1.0, 1.0], [0.0, f64::NAN]).arc([0.0, 0.0], 0.1);
        assert!(w.check_arc(&nan_v).is_err());
        let nan_a = State::new([1.0, 1.0], [0.0, 0.0]).arc([f64::NAN, 0.0], 0.1);
        assert!(w.check_arc(&nan_a).is_err());
        let nan_p = State::new([f64::NAN, 1.0], [0.0, 0.0]).arc([0.0, 0.0], 0.1);
        assert!(w.check_arc(&nan_p).is_err());
    }

    #[test]
    fn config_errors_name_the_field() {
        let ws = Aabb {
            min: [0.0, 0.0],
            max: [0.0, 10.0],
        };
        assert!(matches!(
            World::new(ws, 2.0, vec![]),
            Err(DiError::Config {
                field: "workspace",
                ..
            })
        ));
        let ws = Aabb::new([0.0, 0.0], [10.0, 10.0]).unwrap();
        assert!(matches!(
            World::new(ws, -1.0, vec![]),
            Err(DiError::Config {
                field: "max_speed",
                ..
            })
        ));
        let bad = Obstacle::Box(Aabb {
            min: [1.0, 1.0],
            max: [0.0, 2.0],
        });
        assert!(matches!(
            World::new(ws, 2.0, vec![bad]),
            Err(DiError::Config {
                field: "obstacles",
                ..
            })
        ));
    }
}
