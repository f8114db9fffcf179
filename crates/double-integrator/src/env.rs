//! The planning envs: [`KinoEnv`] with discrete unit-acceleration actions or
//! continuous accelerations.

use std::fmt::Debug;
use std::marker::PhantomData;

use kestrel_core::{Env, EnvError, Info, KRng, SeedStream, Space, Step};
use rand::Rng;
use serde::{Deserialize, Serialize};

use crate::dynamics::{State, step_exact};
use crate::error::DiError;
use crate::geometry::{Obstacle, dist};
use crate::scenario::{GoalSpec, KinoConfig, SAMPLE_ATTEMPTS, Scenario, StartSpec};
use crate::world::{SPEED_TOL, Violation, World};

/// Info key set to 1 at the end of an episode that left the valid set.
pub const INFO_VIOLATION: &str = "violation";

/// How an episode ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[non_exhaustive]
pub enum Outcome {
    /// The goal region was reached without a violation (success).
    Goal,
    /// The step left the valid set.
    Violation(Violation),
    /// The step cap was reached (truncation).
    TimeLimit,
}

impl Outcome {
    /// True for [`Outcome::Goal`].
    pub fn is_success(self) -> bool {
        self == Outcome::Goal
    }
}

/// How actions map to accelerations: [`Discrete`] or [`Continuous`].
pub trait ActionMode: Debug + Clone + Send + 'static {
    /// The action type.
    type Action: Clone + Debug;
    /// The action space in `dim` dimensions.
    fn action_space(dim: usize) -> Space;
    /// The acceleration of `action`, or an error naming what is wrong with it.
    fn accel<const D: usize>(
        action: &Self::Action,
        magnitude: f64,
        space: &Space,
    ) -> Result<[f64; D], EnvError>;
}

/// Discrete unit-acceleration actions (seed §V): `2·D` actions; action `2i` accelerates
/// along `+axis i` and `2i + 1` along `−axis i` with magnitude [`KinoConfig::accel`]
/// (6 actions in 3-D: +x, −x, +y, −y, +z, −z; 4 in 2-D).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Discrete;

impl ActionMode for Discrete {
    type Action = usize;

    fn action_space(dim: usize) -> Space {
        Space::Discrete(2 * dim)
    }

    fn accel<const D: usize>(
        action: &usize,
        magnitude: f64,
        _space: &Space,
    ) -> Result<[f64; D], EnvError> {
        if *action >= 2 * D {
            return Err(EnvError::InvalidDiscreteAction {
                action: *action,
                n: 2 * D,
            });
        }
        let mut a = [0.0; D];
        a[action / 2] = if action.is_multiple_of(2) {
            magnitude
        } else {
            -magnitude
        };
        Ok(a)
    }
}

/// Continuous actions: `action ∈ [−1, 1]^D`, acceleration `accel · action`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Continuous;

impl ActionMode for Continuous {
    type Action = Vec<f32>;

    fn action_space(dim: usize) -> Space {
        Space::Box(kestrel_core::BoxSpace::uniform(dim, -1.0, 1.0).expect("[-1, 1] is a valid box"))
    }

    fn accel<const D: usize>(
        action: &Vec<f32>,
        magnitude: f64,
        space: &Space,
    ) -> Result<[f64; D], EnvError> {
        space.check_flat(action)?;
        let mut a = [0.0; D];
        for i in 0..D {
            a[i] = magnitude * f64::from(action[i]);
        }
        Ok(a)
    }
}

/// Per-episode overrides of the config's start and goal rules, for
/// [`KinoEnv::reset_with`] (the benchmark starts every instance at rest at a random
/// position, and can pin the goal).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct ResetOptions<const D: usize> {
    /// Replaces [`KinoConfig::start`].
    pub start: Option<StartSpec<D>>,
    /// Replaces [`KinoConfig::goal`].
    pub goal: Option<GoalSpec<D>>,
}

/// A double-integrator planning env (docs/papers.md §4): a state in a workspace with
/// obstacles, a goal ball, the reward of eq. 3, and an observation laid out as
/// eq. 4 / 5: `[p (D), v (D), goal centre (D, if included), random obstacle centres
/// (D each)]`, as `f32`.
///
/// Per step: `s' = step_exact(s, a, dt)`; the path is checked by
/// [`World::check_arc`]; then
/// - a violation (bounds, speed or obstacle, at any time within the step) gives
///   `violation_reward` (−1000) and ends the episode (terminated, not a success);
/// - else `s'` in the goal ball gives `goal_reward` (+1000) and ends it (terminated,
///   success). The goal lies in the valid set, so the two cases never compete;
/// - else the reward is `−‖p' − goal centre‖` (metres), and the episode is truncated
///   after `max_steps` steps.
///
/// The final step's [`Info`] carries [`Info::SUCCESS`] and [`INFO_VIOLATION`] flags.
///
/// Observation bounds: positions lie in the workspace grown by the most a single step
/// can overshoot (`max_speed·dt + ½·accel·dt²`, which the final, violating step may
/// reach), velocities in `±(max_speed + accel·dt)`; goal and obstacle centres in the
/// workspace (relative targets, [`KinoConfig::relative_targets`], within ± the
/// workspace width plus that overshoot). With [`KinoConfig::normalize_obs`] these map to
/// about `[−1, 1]` (relative targets to about `[−2, 2]`).
#[derive(Debug, Clone)]
pub struct KinoEnv<const D: usize, M: ActionMode = Discrete> {
    cfg: KinoConfig<D>,
    world: World<D>,
    n_fixed: usize,
    goal: [f64; D],
    state: State<D>,
    steps: usize,
    live: bool,
    outcome: Option<Outcome>,
    rng: KRng,
    obs_space: Space,
    action_space: Space,
    /// Per observation element: (offset, scale), obs = (x − offset) · scale.
    affine: Vec<(f64, f64)>,
    _mode: PhantomData<M>,
}

/// A 3-D env with discrete actions.
pub type KinoEnv3 = KinoEnv<3, Discrete>;
/// A 2-D env with discrete actions.
pub type KinoEnv2 = KinoEnv<2, Discrete>;
/// A 3-D env with continuous actions.
pub type KinoEnv3Continuous = KinoEnv<3, Continuous>;
/// A 2-D env with continuous actions.
pub type KinoEnv2Continuous = KinoEnv<2, Continuous>;

impl<const D: usize, M: ActionMode> KinoEnv<D, M> {
    /// An env from a config (validated). Call [`Env::reset`] before stepping.
    pub fn new(cfg: KinoConfig<D>) -> Result<Self, DiError> {
        cfg.validate()?;
        let world = cfg.fixed_world()?;
        let n_fixed = world.obstacles().len();
        let (low, high, affine) = obs_layout(&cfg);
        if affine
            .iter()
            .any(|&(off, scale)| !off.is_finite() || !scale.is_finite() || scale <= 0.0)
        {
            return Err(DiError::config(
                "normalize_obs",
                "the workspace or speed bound is too small or too large to normalize by",
            ));
        }
        let obs_space = Space::Box(
            kestrel_core::BoxSpace::from_bounds(low, high)
                .map_err(|e| DiError::config("observation", e.to_string()))?,
        );
        let goal = match &cfg.goal {
            GoalSpec::Fixed { center } => *center,
            GoalSpec::Random => cfg.workspace.center(),
        };
        let state = match &cfg.start {
            StartSpec::Fixed { state } => *state,
            StartSpec::Random { .. } => State::at_rest(cfg.workspace.center()),
        };
        let mut env = Self {
            world,
            n_fixed,
            goal,
            state,
            steps: 0,
            live: false,
            outcome: None,
            rng: SeedStream::new(0).rng("kestrel-di"),
            obs_space,
            action_space: M::action_space(D),
            affine,
            cfg,
            _mode: PhantomData,
        };
        // Place the random obstacles once so that `world()` is meaningful before a reset.
        let templates = env.cfg.random_obstacles.clone();
        env.world.obstacles_mut().extend(templates);
        Ok(env)
    }

    /// The env of one of the paper's scenarios (`D` = 2 or 3).
    pub fn scenario(s: Scenario) -> Result<Self, DiError> {
        Self::new(s.config::<D>()?)
    }

    /// The config.
    pub fn config(&self) -> &KinoConfig<D> {
        &self.cfg
    }

    /// The world: workspace, speed bound, and the fixed obstacles followed by this
    /// episode's random ones.
    pub fn world(&self) -> &World<D> {
        &self.world
    }

    /// The current state.
    pub fn state(&self) -> &State<D> {
        &self.state
    }

    /// The current goal centre.
    pub fn goal(&self) -> [f64; D] {
        self.goal
    }

    /// Steps taken in this episode.
    pub fn steps(&self) -> usize {
        self.steps
    }

    /// This episode's randomly placed obstacles (scenario 4's).
    pub fn random_obstacles(&self) -> &[Obstacle<D>] {
        &self.world.obstacles()[self.n_fixed..]
    }

    /// How the last episode ended (`None` while it runs).
    pub fn outcome(&self) -> Option<Outcome> {
        self.outcome
    }

    /// Starts an episode with the config's start and goal rules replaced by `opts`.
    /// Random draws come from the env's generator (reseeded by `Some(seed)`).
    pub fn reset_with(
        &mut self,
        seed: Option<u64>,
        opts: &ResetOptions<D>,
    ) -> Result<(Vec<f32>, Info), EnvError> {
        if let Some(seed) = seed {
            self.rng = SeedStream::new(seed).rng("kestrel-di");
        }
        let start = opts.start.as_ref().unwrap_or(&self.cfg.start).clone();
        let goal = opts.goal.as_ref().unwrap_or(&self.cfg.goal).clone();
        if let StartSpec::Random { max_speed } = start
            && !(max_speed.is_finite() && (0.0..=self.cfg.max_speed).contains(&max_speed))
        {
            return Err(DiError::config(
                "start",
                format!(
                    "random start max_speed {max_speed} is outside [0, {}]",
                    self.cfg.max_speed
                ),
            )
            .into());
        }
        self.live = false;
        self.sample_layout(&start, &goal)?;
        self.steps = 0;
        self.outcome = None;
        let obs = self.observation();
        if let Some(x) = obs.iter().find(|x| !x.is_finite()) {
            return Err(EnvError::Diverged(format!(
                "reset: observation element {x} is not finite"
            )));
        }
        self.live = true;
        Ok((obs, Info::new()))
    }

    /// Draws the random obstacles, then the goal, then the start; a fixed goal or start
    /// that collides with the random obstacles makes the obstacles be drawn again.
    fn sample_layout(&mut self, start: &StartSpec<D>, goal: &GoalSpec<D>) -> Result<(), DiError> {
        let layouts = if self.cfg.random_obstacles.is_empty() {
            1
        } else {
            1000
        };
        let mut last_err = None;
        for _ in 0..layouts {
            self.place_random_obstacles();
            let g = match goal {
                GoalSpec::Fixed { center } => match self.cfg.check_goal(&self.world, center) {
                    Ok(()) => *center,
                    Err(e) => {
                        last_err = Some(e);
                        continue;
                    }
                },
                GoalSpec::Random => self.sample_goal()?,
            };
            match start {
                StartSpec::Fixed { state } => {
                    if let Err(v) = self.world.check_state(state) {
                        last_err = Some(DiError::InvalidState {
                            what: "start",
                            reason: format!("{state:?} is not in the valid set ({v:?})"),
                        });
                        continue;
                    }
                    self.state = *state;
                }
                StartSpec::Random { max_speed } => {
                    self.state = self.sample_start(*max_speed, &g)?;
                }
            }
            self.goal = g;
            return Ok(());
        }
        Err(last_err.unwrap_or(DiError::Sampling {
            what: "obstacle",
            attempts: layouts,
        }))
    }

    fn place_random_obstacles(&mut self) {
        let ws = self.cfg.workspace;
        let n_fixed = self.n_fixed;
        let templates = &self.cfg.random_obstacles;
        let rng = &mut self.rng;
        let obstacles = self.world.obstacles_mut();
        obstacles.truncate(n_fixed);
        for t in templates {
            let h = t.half_extents();
            let mut c = [0.0; D];
            for i in 0..D {
                c[i] = uniform(rng, ws.min[i] + h[i], ws.max[i] - h[i]);
            }
            obstacles.push(t.centered_at(c));
        }
    }

    fn sample_goal(&mut self) -> Result<[f64; D], DiError> {
        let (ws, r) = (self.cfg.workspace, self.cfg.goal_radius);
        for _ in 0..SAMPLE_ATTEMPTS {
            let mut c = [0.0; D];
            for i in 0..D {
                c[i] = uniform(&mut self.rng, ws.min[i] + r, ws.max[i] - r);
            }
            if self.world.obstacles().iter().all(|o| o.distance(&c) > r) {
                return Ok(c);
            }
        }
        Err(DiError::Sampling {
            what: "goal",
            attempts: SAMPLE_ATTEMPTS,
        })
    }

    fn sample_start(&mut self, max_speed: f64, goal: &[f64; D]) -> Result<State<D>, DiError> {
        let ws = self.cfg.workspace;
        for _ in 0..SAMPLE_ATTEMPTS {
            let mut s = State::at_rest([0.0; D]);
            for i in 0..D {
                s.p[i] = uniform(&mut self.rng, ws.min[i], ws.max[i]);
            }
            for i in 0..D {
                s.v[i] = uniform(&mut self.rng, -max_speed, max_speed);
            }
            if self.world.check_state(&s).is_ok() && !self.cfg.in_goal(&s.p, goal) {
                return Ok(s);
            }
        }
        Err(DiError::Sampling {
            what: "start",
            attempts: SAMPLE_ATTEMPTS,
        })
    }

    /// The observation of the current state (eq. 4 / 5 layout, see the type docs).
    pub fn observation(&self) -> Vec<f32> {
        let mut out = Vec::with_capacity(self.affine.len());
        let mut push = |x: f64| {
            let (off, scale) = self.affine[out.len()];
            out.push(((x - off) * scale) as f32);
        };
        let p = &self.state.p;
        p.iter().chain(&self.state.v).for_each(|&x| push(x));
        // Targets: absolute centres, or relative to the agent.
        let rel = self.cfg.relative_targets;
        let mut push_target = |c: &[f64; D]| {
            for i in 0..D {
                push(if rel { c[i] - p[i] } else { c[i] });
            }
        };
        if self.cfg.include_goal {
            push_target(&self.goal);
        }
        for o in &self.world.obstacles()[self.n_fixed..] {
            push_target(&o.center());
        }
        out
    }

    /// One step with an explicit acceleration (each component within `±accel`), for
    /// planners and tests that bypass the action encoding.
    pub fn step_accel(&mut self, a: &[f64; D]) -> Result<Step<Vec<f32>>, EnvError> {
        if !self.live {
            return Err(EnvError::NeedsReset);
        }
        for (i, &x) in a.iter().enumerate() {
            if !x.is_finite() {
                return Err(EnvError::NonFiniteAction { index: i, value: x });
            }
            if x.abs() > self.cfg.accel {
                return Err(EnvError::ActionOutOfBounds {
                    index: i,
                    value: x,
                    low: -self.cfg.accel,
                    high: self.cfg.accel,
                });
            }
        }
        let arc = self.state.arc(*a, self.cfg.dt);
        let next = step_exact(&self.state, a, self.cfg.dt);
        if !next.is_finite() {
            self.live = false;
            return Err(EnvError::Diverged(format!(
                "non-finite state {next:?} after step {}",
                self.steps
            )));
        }
        self.state = next;
        self.steps += 1;
        let (reward, outcome) = match self.world.check_arc(&arc) {
            Err(v) => (self.cfg.violation_reward, Some(Outcome::Violation(v))),
            Ok(()) if self.cfg.in_goal(&next.p, &self.goal) => {
                (self.cfg.goal_reward, Some(Outcome::Goal))
            }
            Ok(()) => {
                let r = -dist(&next.p, &self.goal);
                (
                    r,
                    (self.steps >= self.cfg.max_steps).then_some(Outcome::TimeLimit),
                )
            }
        };
        let obs = self.observation();
        if !reward.is_finite() || obs.iter().any(|x| !x.is_finite()) {
            self.live = false;
            return Err(EnvError::Diverged(format!(
                "step {}: reward {reward} or observation {obs:?} is not finite",
                self.steps
            )));
        }
        let mut info = Info::new();
        let (mut terminated, mut truncated) = (false, false);
        if let Some(o) = outcome {
            self.live = false;
            self.outcome = Some(o);
            terminated = o != Outcome::TimeLimit;
            truncated = !terminated;
            info.insert_flag(Info::SUCCESS, o.is_success());
            info.insert_flag(INFO_VIOLATION, matches!(o, Outcome::Violation(_)));
        }
        Ok(Step {
            obs,
            reward,
            terminated,
            truncated,
            info,
        })
    }
}

/// Uniform in `[lo, hi]` (returns `lo` when the interval is empty or a point). Written
/// as a convex combination so that no finite interval, however wide, overflows.
fn uniform(rng: &mut KRng, lo: f64, hi: f64) -> f64 {
    if hi > lo {
        let u: f64 = rng.random();
        (lo * (1.0 - u) + hi * u).clamp(lo, hi)
    } else {
        lo
    }
}

/// Observation bounds and per-element affine maps.
fn obs_layout<const D: usize>(cfg: &KinoConfig<D>) -> (Vec<f64>, Vec<f64>, Vec<(f64, f64)>) {
    let ws = &cfg.workspace;
    let vmax = cfg.max_speed + SPEED_TOL;
    // The most one step can carry the agent past the workspace, and its speed past the
    // bound, plus a little slack for rounding.
    let over_p = vmax * cfg.dt + 0.5 * cfg.accel * cfg.dt * cfg.dt;
    let over_v = cfg.accel * cfg.dt;
    let slack = |x: f64| x * (1.0 + 1e-6) + 1e-9;
    let (mut low, mut high, mut affine) = (Vec::new(), Vec::new(), Vec::new());
    let pos_map = |i: usize| {
        if cfg.normalize_obs {
            let half = 0.5 * (ws.max[i] - ws.min[i]);
            (0.5 * (ws.max[i] + ws.min[i]), 1.0 / half)
        } else {
            (0.0, 1.0)
        }
    };
    let mut push = |lo: f64, hi: f64, (off, scale): (f64, f64)| {
        low.push((lo - off) * scale);
        high.push((hi - off) * scale);
        affine.push((off, scale));
    };
    for i in 0..D {
        push(
            ws.min[i] - slack(over_p),
            ws.max[i] + slack(over_p),
            pos_map(i),
        );
    }
    let vmap = if cfg.normalize_obs {
        (0.0, 1.0 / cfg.max_speed)
    } else {
        (0.0, 1.0)
    };
    for _ in 0..D {
        let b = slack(vmax + over_v);
        push(-b, b, vmap);
    }
    let centres = usize::from(cfg.include_goal) + cfg.random_obstacles.len();
    for _ in 0..centres {
        for i in 0..D {
            if cfg.relative_targets {
                // centre − p, with p possibly past the workspace by one step.
                let w = ws.max[i] - ws.min[i] + slack(over_p);
                let scale = pos_map(i).1;
                push(-w, w, (0.0, scale));
            } else {
                push(ws.min[i], ws.max[i], pos_map(i));
            }
        }
    }
    (low, high, affine)
}

impl<const D: usize, M: ActionMode> Env for KinoEnv<D, M> {
    type Obs = Vec<f32>;
    type Action = M::Action;

    fn observation_space(&self) -> &Space {
        &self.obs_space
    }

    fn action_space(&self) -> &Space {
        &self.action_space
    }

    fn reset(&mut self, seed: Option<u64>) -> Result<(Vec<f32>, Info), EnvError> {
        self.reset_with(seed, &ResetOptions::default())
    }

    fn step(&mut self, action: &M::Action) -> Result<Step<Vec<f32>>, EnvError> {
        if !self.live {
            return Err(EnvError::NeedsReset);
        }
        let a = M::accel::<D>(action, self.cfg.accel, &self.action_space)?;
        self.step_accel(&a)
    }
}
