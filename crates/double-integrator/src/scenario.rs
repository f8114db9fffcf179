//! Scenario configs: the four scenarios of the kinodynamic-planning paper
//! (docs/papers.md §4, seed §III.B–E) and the config type behind every env.

use serde::{Deserialize, Serialize};

use crate::dynamics::State;
use crate::error::{DiError, check_finite};
use crate::geometry::{Aabb, Obstacle, Sphere, dist};
use crate::world::World;

/// How an episode's start state is chosen.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
#[non_exhaustive]
pub enum StartSpec<const D: usize> {
    /// Always the same state (scenario 1).
    Fixed {
        /// The start state.
        state: State<D>,
    },
    /// A position drawn uniformly from the valid part of the workspace (outside the
    /// goal region and the obstacles), and each velocity component uniformly from
    /// `[−max_speed, max_speed]` (0 gives a start at rest).
    Random {
        /// Bound on each initial velocity component (m/s).
        max_speed: f64,
    },
}

/// How an episode's goal region (a ball of radius [`KinoConfig::goal_radius`]) is chosen.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
#[non_exhaustive]
pub enum GoalSpec<const D: usize> {
    /// Always the same centre.
    Fixed {
        /// The centre (m).
        #[serde(with = "crate::serde_arr")]
        center: [f64; D],
    },
    /// A centre drawn uniformly so that the ball lies inside the workspace and clear of
    /// every obstacle.
    Random,
}

/// Everything that defines a double-integrator planning env. `Default` is scenario 1
/// with the paper's values (see [`Scenario`]).
///
/// | field | default | source |
/// |---|---|---|
/// | `workspace` | `[0, 10]^D` m | docs/papers.md §4 |
/// | `max_speed` | 2 m/s per axis | docs/papers.md §4 |
/// | `accel` | 1 m/s² (unit acceleration actions) | seed §V |
/// | `dt` | 0.1 s | docs/papers.md §4 |
/// | `max_steps` | 400 (then truncated) | docs/papers.md §4 |
/// | `goal_radius` | 0.5 m | docs/papers.md §4 |
/// | `goal_reward`, `violation_reward` | +1000, −1000 | seed eq. 3 |
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
#[non_exhaustive]
pub struct KinoConfig<const D: usize> {
    /// The workspace box `W`.
    #[serde(default = "dflt::workspace")]
    pub workspace: Aabb<D>,
    /// Per-axis speed bound: `|vᵢ| > max_speed` leaves the valid set.
    #[serde(default = "dflt::max_speed")]
    pub max_speed: f64,
    /// Magnitude of the acceleration a discrete action applies, and the scale of the
    /// continuous action (`a = accel · action`, `action ∈ [−1, 1]^D`).
    #[serde(default = "dflt::accel")]
    pub accel: f64,
    /// Time step (s).
    #[serde(default = "dflt::dt")]
    pub dt: f64,
    /// Steps before the episode is truncated.
    #[serde(default = "dflt::max_steps")]
    pub max_steps: usize,
    /// Radius of the goal ball (m).
    #[serde(default = "dflt::goal_radius")]
    pub goal_radius: f64,
    /// Reward for reaching the goal (eq. 3).
    #[serde(default = "dflt::goal_reward")]
    pub goal_reward: f64,
    /// Reward for leaving the valid set (eq. 3).
    #[serde(default = "dflt::violation_reward")]
    pub violation_reward: f64,
    /// How the start state is chosen.
    #[serde(default = "dflt::start")]
    pub start: StartSpec<D>,
    /// How the goal is chosen.
    #[serde(default = "dflt::goal")]
    pub goal: GoalSpec<D>,
    /// Put the goal centre in the observation (eq. 4).
    #[serde(default)]
    pub include_goal: bool,
    /// Obstacles that never move.
    #[serde(default)]
    pub obstacles: Vec<Obstacle<D>>,
    /// Obstacles re-centred at random each episode (uniformly, so that each lies inside
    /// the workspace); their centres are appended to the observation (eq. 5).
    #[serde(default)]
    pub random_obstacles: Vec<Obstacle<D>>,
    /// Scale observations to about `[−1, 1]`: positions (agent, goal, obstacles) by the
    /// workspace, `(x − mid)/half-width`, and velocities by `max_speed`. Off by default
    /// (the paper feeds raw metres and m/s).
    #[serde(default)]
    pub normalize_obs: bool,
    /// Give the goal and obstacle centres relative to the agent (`c − p`) instead of
    /// absolute. Eq. 4 and 5 list absolute coordinates (the default); the seed's
    /// implementation notes (§IV) say the network saw relative positions.
    #[serde(default)]
    pub relative_targets: bool,
}

/// Serde defaults for missing config fields: the values of `KinoConfig::default()`.
mod dflt {
    use super::{Aabb, GoalSpec, KinoConfig, StartSpec};

    pub(super) fn workspace<const D: usize>() -> Aabb<D> {
        KinoConfig::<D>::default().workspace
    }
    pub(super) fn start<const D: usize>() -> StartSpec<D> {
        KinoConfig::<D>::default().start
    }
    pub(super) fn goal<const D: usize>() -> GoalSpec<D> {
        KinoConfig::<D>::default().goal
    }
    pub(super) fn max_speed() -> f64 {
        2.0
    }
    pub(super) fn accel() -> f64 {
        1.0
    }
    pub(super) fn dt() -> f64 {
        0.1
    }
    pub(super) fn max_steps() -> usize {
        400
    }
    pub(super) fn goal_radius() -> f64 {
        0.5
    }
    pub(super) fn goal_reward() -> f64 {
        1000.0
    }
    pub(super) fn violation_reward() -> f64 {
        -1000.0
    }
}

impl<const D: usize> Default for KinoConfig<D> {
    fn default() -> Self {
        Self {
            workspace: Aabb {
                min: [0.0; D],
                max: [10.0; D],
            },
            max_speed: dflt::max_speed(),
            accel: dflt::accel(),
            dt: dflt::dt(),
            max_steps: dflt::max_steps(),
            goal_radius: dflt::goal_radius(),
            goal_reward: dflt::goal_reward(),
            violation_reward: dflt::violation_reward(),
            start: StartSpec::Fixed {
                state: State::at_rest([S1_START; D]),
            },
            goal: GoalSpec::Fixed {
                center: [S1_GOAL; D],
            },
            include_goal: false,
            obstacles: Vec::new(),
            random_obstacles: Vec::new(),
            normalize_obs: false,
            relative_targets: false,
        }
    }
}

/// Scenario 1's start position: every coordinate 1 m (near a corner of `[0, 10]^D`).
pub const S1_START: f64 = 1.0;
/// Scenario 1's goal centre: every coordinate 9 m (the opposite corner).
pub const S1_GOAL: f64 = 9.0;

/// Upper bound on a config's rejection-sampling attempts for one start or goal.
pub(crate) const SAMPLE_ATTEMPTS: usize = 10_000;

/// The four scenarios of docs/papers.md §4 (seed §III.B–E).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[non_exhaustive]
pub enum Scenario {
    /// Obstacle-free; fixed start (1, 1, 1) at rest and fixed goal (9, 9, 9) in the
    /// opposite corner. Observation (p, v): 6-D (4-D in 2-D).
    S1,
    /// Obstacle-free; random start at rest and random goal; the goal centre is in the
    /// observation (eq. 4): 9-D (6-D in 2-D).
    S2,
    /// Scenario 2 plus the four fixed boxes of [`scenario3_obstacles`]: 9-D (6-D).
    S3,
    /// One 2 m cube placed at random each episode (the seed's scenario 4 has a single
    /// obstacle whose position varies); its centre is in the observation (eq. 5): 12-D
    /// (8-D in 2-D).
    S4,
}

impl Scenario {
    /// All four, in order.
    pub const ALL: [Scenario; 4] = [Scenario::S1, Scenario::S2, Scenario::S3, Scenario::S4];

    /// 1-based number of the scenario.
    pub fn number(self) -> usize {
        match self {
            Scenario::S1 => 1,
            Scenario::S2 => 2,
            Scenario::S3 => 3,
            Scenario::S4 => 4,
        }
    }

    /// The scenario from its number (1..=4).
    pub fn from_number(n: usize) -> Option<Self> {
        Self::ALL.get(n.wrapping_sub(1)).copied()
    }

    /// The config of this scenario in `D` dimensions (`D` is 2 or 3: the fixed
    /// obstacle layout of scenario 3 is defined for those).
    pub fn config<const D: usize>(self) -> Result<KinoConfig<D>, DiError> {
        if D != 2 && D != 3 {
            return Err(DiError::config(
                "dim",
                format!("the scenarios are defined in 2-D and 3-D, not {D}-D"),
            ));
        }
        let base = KinoConfig::<D>::default();
        let random = KinoConfig {
            start: StartSpec::Random { max_speed: 0.0 },
            goal: GoalSpec::Random,
            include_goal: true,
            ..base.clone()
        };
        Ok(match self {
            Scenario::S1 => base,
            Scenario::S2 => random,
            Scenario::S3 => KinoConfig {
                obstacles: scenario3_obstacles::<D>(),
                ..random
            },
            Scenario::S4 => KinoConfig {
                random_obstacles: vec![Obstacle::Box(Aabb {
                    min: [4.0; D],
                    max: [6.0; D],
                })],
                ..random
            },
        })
    }
}

/// The four fixed boxes of scenario 3 (the paper does not give its layout, so this is
/// ours): in 3-D, 2 × 2 m columns at x, y ∈ {[2, 4], [6, 8]}, alternately from the
/// floor to 6 m and from 4 m to the ceiling, so that paths must go around or over
/// them; in 2-D, their x-y footprints. Scenario 1's corners (1, 1, ·) and (9, 9, ·)
/// stay free.
pub fn scenario3_obstacles<const D: usize>() -> Vec<Obstacle<D>> {
    const BOXES: [([f64; 3], [f64; 3]); 4] = [
        ([2.0, 2.0, 0.0], [4.0, 4.0, 6.0]),
        ([6.0, 2.0, 4.0], [8.0, 4.0, 10.0]),
        ([2.0, 6.0, 4.0], [4.0, 8.0, 10.0]),
        ([6.0, 6.0, 0.0], [8.0, 8.0, 6.0]),
    ];
    BOXES
        .iter()
        .map(|(lo, hi)| {
            let (mut min, mut max) = ([0.0; D], [10.0; D]);
            let n = D.min(3);
            min[..n].copy_from_slice(&lo[..n]);
            max[..n].copy_from_slice(&hi[..n]);
            Obstacle::Box(Aabb { min, max })
        })
        .collect()
}

impl<const D: usize> KinoConfig<D> {
    /// Checks every field, naming the first bad one: finite numbers, `dt > 0`, a
    /// workspace of positive width, a fixed start that is valid, a goal region inside
    /// the workspace and clear of the fixed obstacles, random obstacles that fit.
    pub fn validate(&self) -> Result<(), DiError> {
        let world = self.fixed_world()?;
        if !(self.dt.is_finite() && self.dt > 0.0) {
            return Err(DiError::config(
                "dt",
                format!("must be finite and > 0, got {}", self.dt),
            ));
        }
        if !(self.accel.is_finite() && self.accel > 0.0) {
            return Err(DiError::config(
                "accel",
                format!("must be finite and > 0, got {}", self.accel),
            ));
        }
        if self.max_steps == 0 {
            return Err(DiError::config("max_steps", "must be at least 1"));
        }
        let ws = &self.workspace;
        let min_width = (0..D)
            .map(|i| ws.max[i] - ws.min[i])
            .fold(f64::INFINITY, f64::min);
        if !(self.goal_radius.is_finite()
            && self.goal_radius > 0.0
            && 2.0 * self.goal_radius <= min_width)
        {
            return Err(DiError::config(
                "goal_radius",
                format!(
                    "must be finite, > 0 and fit in the workspace, got {}",
                    self.goal_radius
                ),
            ));
        }
        for (field, r) in [
            ("goal_reward", self.goal_reward),
            ("violation_reward", self.violation_reward),
        ] {
            if !r.is_finite() {
                return Err(DiError::config(field, format!("must be finite, got {r}")));
            }
        }
        match &self.start {
            StartSpec::Fixed { state } => {
                check_finite("start position", &state.p)?;
                check_finite("start velocity", &state.v)?;
                world
                    .check_state(state)
                    .map_err(|v| DiError::InvalidState {
                        what: "start",
                        reason: format!("{state:?} is not in the valid set ({v:?})"),
                    })?;
            }
            StartSpec::Random { max_speed } => {
                if !(max_speed.is_finite() && *max_speed >= 0.0 && *max_speed <= self.max_speed) {
                    return Err(DiError::config(
                        "start",
                        format!(
                            "random start max_speed must lie in [0, {}], got {max_speed}",
                            self.max_speed
                        ),
                    ));
                }
            }
        }
        if let GoalSpec::Fixed { center } = &self.goal {
            self.check_goal(&world, center)?;
        }
        for o in &self.random_obstacles {
            o.validate("random_obstacles")?;
            let h = o.half_extents();
            if let Some(i) = (0..D).find(|&i| 2.0 * h[i] > ws.max[i] - ws.min[i]) {
                return Err(DiError::config(
                    "random_obstacles",
                    format!(
                        "an obstacle of width {} does not fit the workspace along axis {i}",
                        2.0 * h[i]
                    ),
                ));
            }
        }
        Ok(())
    }

    /// The world with the fixed obstacles only.
    pub fn fixed_world(&self) -> Result<World<D>, DiError> {
        World::new(self.workspace, self.max_speed, self.obstacles.clone())
    }

    /// Checks that a goal centre gives a goal ball inside the workspace and clear of the
    /// obstacles of `world`.
    pub(crate) fn check_goal(&self, world: &World<D>, center: &[f64; D]) -> Result<(), DiError> {
        check_finite("goal centre", center)?;
        let r = self.goal_radius;
        let ws = &self.workspace;
        if let Some(i) = (0..D).find(|&i| center[i] - r < ws.min[i] || center[i] + r > ws.max[i]) {
            return Err(DiError::InvalidState {
                what: "goal",
                reason: format!(
                    "the goal ball at {center:?} (radius {r}) leaves the workspace along axis {i}"
                ),
            });
        }
        if let Some(k) = world
            .obstacles()
            .iter()
            .position(|o| o.distance(center) <= r)
        {
            return Err(DiError::InvalidState {
                what: "goal",
                reason: format!("the goal ball at {center:?} (radius {r}) meets obstacle {k}"),
            });
        }
        Ok(())
    }

    /// The goal region as a ball.
    pub fn goal_ball(&self, center: [f64; D]) -> Sphere<D> {
        Sphere {
            center,
            radius: self.goal_radius,
        }
    }

    /// Length of the observation: `2D` (p, v), plus `D` with the goal (eq. 4), plus `D`
    /// per random obstacle (eq. 5).
    pub fn obs_dim(&self) -> usize {
        2 * D + if self.include_goal { D } else { 0 } + D * self.random_obstacles.len()
    }

    /// True if `p` lies in the goal ball centred at `goal`.
    pub fn in_goal(&self, p: &[f64; D], goal: &[f64; D]) -> bool {
        dist(p, goal) <= self.goal_radius
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn scenario_layouts_have_the_paper_dimensions() {
        let dims3: Vec<usize> = Scenario::ALL
            .iter()
            .map(|s| s.config::<3>().unwrap().obs_dim())
            .collect();
        assert_eq!(dims3, [6, 9, 9, 12]);
        let dims2: Vec<usize> = Scenario::ALL
            .iter()
            .map(|s| s.config::<2>().unwrap().obs_dim())
            .collect();
        assert_eq!(dims2, [4, 6, 6, 8]);
        assert_eq!(Scenario::S3.config::<3>().unwrap().obstacles.len(), 4);
        assert!(Scenario::S1.config::<4>().is_err());
        for s in Scenario::ALL {
            s.config::<2>().unwrap().validate().unwrap();
            s.config::<3>().unwrap().validate().unwrap();
            assert_eq!(Scenario::from_number(s.number()), Some(s));
        }
        assert_eq!(Scenario::from_number(0), None);
    }

    #[test]
    fn validation_names_the_field() {
        let field = |c: KinoConfig<3>| match c.validate() {
            Err(DiError::Config { field, .. }) => field,
            other => panic!("expected a config error, got {other:?}"),
        };
        assert_eq!(
            field(KinoConfig {
                dt: 0.0,
                ..KinoConfig::default()
            }),
            "dt"
        );
        assert_eq!(
            field(KinoConfig {
                dt: f64::NAN,
                ..KinoConfig::default()
            }),
            "dt"
        );
        assert_eq!(
            field(KinoConfig {
                max_speed: f64::INFINITY,
                ..KinoConfig::default()
            }),
            "max_speed"
        );
        assert_eq!(
            field(KinoConfig {
                accel: -1.0,
                ..KinoConfig::default()
            }),
            "accel"
        );
        assert_eq!(
            field(KinoConfig {
                max_steps: 0,
                ..KinoConfig::default()
            }),
            "max_steps"
        );
        assert_eq!(
            field(KinoConfig {
                goal_radius: 6.0,
                ..KinoConfig::default()
            }),
            "goal_radius"
        );
        assert_eq!(
            field(KinoConfig {
                goal_reward: f64::NAN,
                ..KinoConfig::default()
            }),
            "goal_reward"
        );
        let flat = Aabb {
            min: [0.0; 3],
            max: [10.0, 0.0, 10.0],
        };
        assert_eq!(
            field(KinoConfig {
                workspace: flat,
                ..KinoConfig::default()
            }),
            "workspace"
        );
        let huge = vec![Obstacle::Box(Aabb {
            min: [0.0; 3],
            max: [11.0, 1.0, 1.0],
        })];
        assert_eq!(
            field(KinoConfig {
                random_obstacles: huge,
                ..KinoConfig::default()
            }),
            "random_obstacles"
        );
        let fast = StartSpec::Random { max_speed: 3.0 };
        assert_eq!(
            field(KinoConfig {
                start: fast,
                ..KinoConfig::default()
            }),
            "start"
        );
        // A fixed start outside the workspace, a goal leaving it or inside an obstacle.
        let out = StartSpec::Fixed {
            state: State::at_rest([11.0, 1.0, 1.0]),
        };
        assert!(matches!(
            KinoConfig::<3> {
                start: out,
                ..KinoConfig::default()
            }
            .validate(),
            Err(DiError::InvalidState { what: "start", .. })
        ));
        let edge = GoalSpec::Fixed {
            center: [9.8, 5.0, 5.0],
        };
        assert!(matches!(
            KinoConfig::<3> {
                goal: edge,
                ..KinoConfig::default()
            }
            .validate(),
            Err(DiError::InvalidState { what: "goal", .. })
        ));
        let inside = GoalSpec::Fixed {
            center: [3.0, 3.0, 3.0],
        };
        let mut c = Scenario::S3.config::<3>().unwrap();
        c.goal = inside;
        assert!(matches!(
            c.validate(),
            Err(DiError::InvalidState { what: "goal", .. })
        ));
    }

    #[test]
    fn config_serde_roundtrip() {
        for s in Scenario::ALL {
            let c = s.config::<3>().unwrap();
            let json = serde_json::to_string(&c).unwrap();
            assert_eq!(serde_json::from_str::<KinoConfig<3>>(&json).unwrap(), c);
            assert!(serde_json::from_str::<KinoConfig<2>>(&json).is_err());
        }
        // Missing fields take the defaults; unknown ones are rejected.
        let c: KinoConfig<3> =
            serde_json::from_str(r#"{"dt": 0.05, "goal": {"kind": "random"}}"#).unwrap();
        assert_eq!(c.dt, 0.05);
        assert_eq!(c.goal, GoalSpec::Random);
        assert_eq!(c.max_steps, 400);
        assert!(serde_json::from_str::<KinoConfig<3>>(r#"{"dtt": 0.05}"#).is_err());
    }
}
