//! `corridor-static`: the thesis corridor (docs/papers.md §3) with a depth camera and
//! velocity-command drone, as [`CorridorStatic`] (6 discrete actions) and
//! [`CorridorStaticContinuous`] (`v ∈ [-1, 1]³` m/s).
//!
//! ## World
//!
//! [`ThesisCorridor`] from kestrel-raycast: 61.3 × 21.8 × 15 m, levels at `x = 18.5 + 10.8 k`,
//! `k = 0..3`, each a lattice of vertical (floor to ceiling) and horizontal (wall to wall) 1 m
//! columns with 3 m gaps. At reset the middle vertical column of each level is shifted along
//! `y`, and the middle horizontal column along `z`, each by `U[-3, 3]` m; the other columns of
//! that level follow (the "parent"). Walls, floor, ceiling and end walls are solids.
//!
//! ## Drone
//!
//! A sphere of radius [`CorridorConfig::drone_radius`] (ours: 0.3 m) whose velocity follows the
//! command with a first-order response `τ = 0.3 s` ([`FirstOrderVelocity`], solved exactly).
//! One agent step holds the command for 0.5 s (ours), cut into [`CorridorConfig::substeps`]
//! straight segments; each segment is swept against the scene (`Scene::sweep_sphere`, an exact
//! earliest-contact test), so the drone cannot tunnel through a column at any speed. On contact
//! the drone stops at the contact point and the episode terminates.
//!
//! Discrete actions (docs/papers.md §3 order): `0` forward (+x), `1` left (+y), `2` right (−y),
//! `3` up (+z), `4` down (−z), each at 1 m/s with the other axes at 0, and `5` hover (0 m/s).
//!
//! ## Observation (Table 4.2)
//!
//! `Space::Tuple([Box [1, H, W] in [0, 1], Box vector])`, flattened:
//! 1. the depth frame (`H × W`, row-major, row 0 at the top): a forward-facing camera at the
//!    drone's center, 90° horizontal FOV, DepthPerspective, range 20 m, divided by the range;
//! 2. the velocity (3, m/s);
//! 3. the per-axis distance to the goal `d = (|x − x_g|, |y − y_g|, |z − z_g|)` (eq. 4.1);
//! 4. its value at the previous step (3; at reset, the current value);
//! 5. discrete only: the last 10 actions, one-hot (10 × 6, most recent first; zeros before the
//!    episode has that many actions).
//!
//! The goal point is `(x_4 + r_col + r_drone, 0, H/2)`: the plane at which level 4 counts as
//! passed, at the corridor's center line (ours; the thesis gives no coordinates).
//!
//! ## Reward (Table 4.3, eq. 4.2)
//!
//! A step that ends the episode gets exactly the table's value: collision −100, goal (level 4
//! passed) +100, time limit −100 (all three terminal, as docs/papers.md states). Any other step gets
//! `(d_prev − d_cur) − d_pos` (Euclidean distances to the goal point before and after the step,
//! and the distance flown), plus +20 for each level passed for the first time in that step, plus
//! the hover penalty: −0.5 for the hover action (discrete), or −1.5 when every component of the
//! commanded velocity lies in `[−0.2, 0.2]` m/s (continuous). A level `k` is passed when the
//! drone's center is beyond `x_k + r_col + r_drone` (the drone has fully cleared the columns).
//!
//! `info`: `level` (levels passed so far, `0..=4`), `collision` (flag), `progress` (crow-fly
//! progress towards the goal point since the start, metres), `success` (goal reached), `steps`.

use kestrel_core::{BoxSpace, EnvError, Info, KRng, SeedStream, Space, Step};
use kestrel_raycast::{Camera, CameraConfig, CorridorPart, LevelShift, Scene, ThesisCorridor};
use nalgebra::{Point3, UnitQuaternion, Vector3};
use rand::{Rng, SeedableRng};

use crate::error::{CorridorError, check_positive, check_range};
use crate::kinematics::{FirstOrderVelocity, KinematicState};

/// Number of discrete actions (forward, left, right, up, down, hover).
pub const DISCRETE_ACTIONS: usize = 6;

/// The discrete action that hovers.
pub const HOVER: usize = 5;

/// The reward values of Table 4.3.
#[derive(Debug, Clone, Copy, PartialEq)]
#[non_exhaustive]
pub struct CorridorRewards {
    /// Collision (terminal): −100.
    pub collision: f64,
    /// Each level passed: +20.
    pub level_up: f64,
    /// Goal reached (terminal): +100.
    pub goal: f64,
    /// Time limit (terminal): −100.
    pub time_limit: f64,
    /// Hover action, discrete: −0.5.
    pub hover_discrete: f64,
    /// Commanded speed within the hover band on every axis, continuous: −1.5.
    pub hover_continuous: f64,
    /// Half-width of the continuous hover band (m/s): 0.2.
    pub hover_band: f64,
}

impl Default for CorridorRewards {
    fn default() -> Self {
        Self {
            collision: -100.0,
            level_up: 20.0,
            goal: 100.0,
            time_limit: -100.0,
            hover_discrete: -0.5,
            hover_continuous: -1.5,
            hover_band: 0.2,
        }
    }
}

/// How a flight that reaches [`CorridorConfig::max_steps`] ends.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
#[non_exhaustive]
pub enum TimeLimitRule {
    /// A terminal step rewarded [`CorridorRewards::time_limit`] (the thesis's Table 4.3): no
    /// learner bootstraps from it.
    #[default]
    Terminal,
    /// A truncation (ours): the step keeps its usual reward, `truncated` is set and
    /// `terminated` is not, so a learner bootstraps from the last observation, as for a
    /// limit that is not part of the task (Pardo et al. 2018, "Time limits in reinforcement
    /// learning", partial-episode bootstrapping). The observation carries no time, so a
    /// terminal limit is a penalty the agent cannot foresee.
    Truncate,
}

/// Settings of `corridor-static`. `Default` is the thesis (paper values where it gives them, ours
/// marked).
#[derive(Debug, Clone, Copy, PartialEq)]
#[non_exhaustive]
pub struct CorridorConfig {
    /// Corridor and lattice dimensions (paper).
    pub corridor: ThesisCorridor,
    /// The depth camera (paper: 150 × 150, 90°, DepthPerspective, 20 m, normalized). Tests use a
    /// smaller resolution for speed.
    pub camera: CameraConfig,
    /// Half-range of the uniform middle-column shifts (paper: 3 m).
    pub shift_range: f64,
    /// Radius of the drone's collision sphere (ours: 0.3 m).
    pub drone_radius: f64,
    /// Time constant of the velocity response (paper: 0.3 s).
    pub tau: f64,
    /// Duration of one agent step (ours: 0.5 s).
    pub agent_dt: f64,
    /// Swept segments per agent step (ours: 10).
    pub substeps: usize,
    /// Speed of a discrete action, and the bound of each continuous component (paper: 1 m/s).
    pub speed: f64,
    /// Lower corner of the start box (ours: x 1.5, y −1, z 6.5).
    pub start_min: [f64; 3],
    /// Upper corner of the start box (ours: x 2.5, y 1, z 8.5).
    pub start_max: [f64; 3],
    /// Agent steps before the time limit (ours: 400, i.e. 200 s).
    pub max_steps: usize,
    /// Length of the discrete action history (paper: 10).
    pub action_history: usize,
    /// Reward values (paper).
    pub rewards: CorridorRewards,
    /// How the time limit ends a flight (paper: a terminal step, [`TimeLimitRule::Terminal`]).
    pub time_limit: TimeLimitRule,
}

impl Default for CorridorConfig {
    fn default() -> Self {
        Self {
            corridor: ThesisCorridor::default(),
            camera: CameraConfig::default(),
            shift_range: 3.0,
            drone_radius: 0.3,
            tau: 0.3,
            agent_dt: 0.5,
            substeps: 10,
            speed: 1.0,
            start_min: [1.5, -1.0, 6.5],
            start_max: [2.5, 1.0, 8.5],
            max_steps: 400,
            action_history: 10,
            rewards: CorridorRewards::default(),
            time_limit: TimeLimitRule::Terminal,
        }
    }
}

impl CorridorConfig {
    /// The reduced corridor of `kestrel reproduce corridor --quick` (ours, registered as
    /// `corridor-static-small`): the thesis's cross-section (21.8 × 15 m), lattice (1 m columns,
    /// 3 m gaps, middle columns shifted by `U[-3, 3]` m), drone and rewards, with a 40 × 40
    /// depth image instead of 150 × 150 and two levels at `x = 8` and `14` m in a 20 m corridor
    /// instead of four at `18.5 + 10.8 k` in 61.3 m; time limit 120 steps (60 s) instead of 400.
    /// The Nature CNN needs at least 36 × 36 pixels (kernels 8, 4, 3 at strides 4, 2, 1).
    pub fn small() -> Self {
        let mut c = Self::default().with_resolution(40, 40).with_max_steps(120);
        c.corridor.levels = 2;
        c.corridor.first_level_x = 8.0;
        c.corridor.level_spacing = 6.0;
        c.corridor.length = 20.0;
        c
    }

    /// A one-level corridor for CI-sized learning tests (ours; `tests/corridor_learning.rs`):
    /// the thesis's cross-section, lattice and rewards, a 36 × 36 depth image (the Nature CNN's
    /// smallest), one level at `x = 7` m in a 12 m corridor (passing it is the goal), and a
    /// time limit of 60 steps (30 s).
    pub fn tiny() -> Self {
        let mut c = Self::default().with_resolution(36, 36).with_max_steps(60);
        c.corridor.levels = 1;
        c.corridor.first_level_x = 7.0;
        c.corridor.length = 12.0;
        c
    }

    /// Sets the camera resolution (the thesis uses 150 × 150).
    pub fn with_resolution(mut self, width: usize, height: usize) -> Self {
        self.camera = self.camera.with_resolution(width, height);
        self
    }

    /// Sets the time limit in agent steps.
    pub fn with_max_steps(mut self, max_steps: usize) -> Self {
        self.max_steps = max_steps;
        self
    }

    /// Sets how the time limit ends a flight.
    pub fn with_time_limit(mut self, rule: TimeLimitRule) -> Self {
        self.time_limit = rule;
        self
    }

    /// Sets the number of swept segments per agent step.
    pub fn with_substeps(mut self, substeps: usize) -> Self {
        self.substeps = substeps;
        self
    }

    /// Sets the speed of discrete actions and the bound of continuous ones.
    pub fn with_speed(mut self, speed: f64) -> Self {
        self.speed = speed;
        self
    }

    /// Sets the drone radius.
    pub fn with_drone_radius(mut self, radius: f64) -> Self {
        self.drone_radius = radius;
        self
    }

    /// The goal point: `(x_last + r_col + r_drone, 0, height/2)`.
    pub fn goal(&self) -> Vector3<f64> {
        let c = &self.corridor;
        Vector3::new(self.pass_x(c.levels.saturating_sub(1)), 0.0, 0.5 * c.height)
    }

    /// The `x` beyond which the drone's center has passed level `k`.
    pub fn pass_x(&self, k: usize) -> f64 {
        let c = &self.corridor;
        c.level_x(k) + 0.5 * c.column_diameter + self.drone_radius
    }

    /// Checks every field, naming the first bad one.
    pub fn validate(&self) -> Result<(), CorridorError> {
        let c = &self.corridor;
        if c.levels == 0 || c.levels > 1000 {
            return Err(CorridorError::Config {
                what: "corridor.levels",
                requirement: "in 1..=1000",
                value: c.levels as f64,
            });
        }
        check_range("shift_range", "in [0, 1000]", self.shift_range, 0.0, 1000.0)?;
        check_positive("tau", "in (0, 100] s", self.tau, 100.0)?;
        check_positive("agent_dt", "in (0, 100] s", self.agent_dt, 100.0)?;
        check_positive("speed", "in (0, 100] m/s", self.speed, 100.0)?;
        if self.substeps == 0 || self.substeps > 10_000 {
            return Err(CorridorError::Config {
                what: "substeps",
                requirement: "in 1..=10000",
                value: self.substeps as f64,
            });
        }
        if self.max_steps == 0 || self.max_steps > 100_000_000 {
            return Err(CorridorError::Config {
                what: "max_steps",
                requirement: "in 1..=1e8",
                value: self.max_steps as f64,
            });
        }
        if self.action_history > 1000 {
            return Err(CorridorError::Config {
                what: "action_history",
                requirement: "<= 1000",
                value: self.action_history as f64,
            });
        }
        let r = &self.rewards;
        for (what, v) in [
            ("rewards.collision", r.collision),
            ("rewards.level_up", r.level_up),
            ("rewards.goal", r.goal),
            ("rewards.time_limit", r.time_limit),
            ("rewards.hover_discrete", r.hover_discrete),
            ("rewards.hover_continuous", r.hover_continuous),
        ] {
            check_range(what, "finite, within +-1e6", v, -1e6, 1e6)?;
        }
        check_range("rewards.hover_band", "in [0, 1e3]", r.hover_band, 0.0, 1e3)?;
        // Corridor geometry is validated by kestrel-raycast when the scene is built; the drone
        // must fit through a gap and into the start box.
        check_positive(
            "drone_radius",
            "in (0, gap/2)",
            self.drone_radius,
            0.5 * c.gap,
        )?;
        if self.drone_radius >= 0.5 * c.gap {
            return Err(CorridorError::Config {
                what: "drone_radius",
                requirement: "smaller than half the gap",
                value: self.drone_radius,
            });
        }
        let r = self.drone_radius;
        let lo = [r, -0.5 * c.width + r, r];
        let hi = [
            c.level_x(0) - 0.5 * c.column_diameter - r,
            0.5 * c.width - r,
            c.height - r,
        ];
        for i in 0..3 {
            let (a, b) = (self.start_min[i], self.start_max[i]);
            if !(a.is_finite() && b.is_finite() && a <= b) {
                return Err(CorridorError::Config {
                    what: "start box",
                    requirement: "finite with start_min <= start_max",
                    value: if a.is_finite() { b } else { a },
                });
            }
            if a <= lo[i] || b >= hi[i] {
                return Err(CorridorError::Config {
                    what: "start box",
                    requirement: "inside the corridor, a drone radius clear of the walls and before level 1",
                    value: if a <= lo[i] { a } else { b },
                });
            }
        }
        Camera::new(self.camera)?;
        Ok(())
    }
}

/// The shared simulation behind both action flavours.
#[derive(Debug, Clone)]
struct Core {
    cfg: CorridorConfig,
    model: FirstOrderVelocity,
    camera: Camera,
    scene: Scene,
    parts: Vec<CorridorPart>,
    shifts: Vec<LevelShift>,
    rng: KRng,
    state: KinematicState,
    start: Vector3<f64>,
    goal: Vector3<f64>,
    prev_dist: [f64; 3],
    level: usize,
    steps: usize,
    live: bool,
    collided: bool,
    /// Most recent first; `None` before the episode has that many actions.
    history: Vec<Option<usize>>,
    discrete: bool,
    obs_space: Space,
    action_space: Space,
}

/// What one step of the simulation produced, before the reward.
struct Outcome {
    collided: bool,
    new_levels: usize,
    d_prev: f64,
    d_cur: f64,
    d_pos: f64,
}

fn per_axis(p: &Vector3<f64>, g: &Vector3<f64>) -> [f64; 3] {
    [(p.x - g.x).abs(), (p.y - g.y).abs(), (p.z - g.z).abs()]
}

impl Core {
    fn new(cfg: &CorridorConfig, discrete: bool) -> Result<Self, CorridorError> {
        let cfg = *cfg;
        cfg.validate()?;
        let model = FirstOrderVelocity::new(cfg.tau).ok_or(CorridorError::Config {
            what: "tau",
            requirement: "> 0",
            value: cfg.tau,
        })?;
        let camera = Camera::new(cfg.camera)?;
        let shifts = vec![LevelShift::default(); cfg.corridor.levels];
        let (scene, parts) = cfg.corridor.build_with_parts(&shifts)?;
        let c = &cfg.corridor;
        let depth_high = if cfg.camera.normalize {
            1.0
        } else {
            cfg.camera.max_range
        };
        let (w, h) = (cfg.camera.width, cfg.camera.height);
        let image = BoxSpace::new(vec![0.0; w * h], vec![depth_high; w * h], vec![1, h, w])
            .map_err(|e| CorridorError::Dataset(e.to_string()))?;
        let mut low = vec![-cfg.speed; 3];
        let mut high = vec![cfg.speed; 3];
        for _ in 0..2 {
            low.extend([0.0; 3]);
            high.extend([c.length, c.width, c.height]);
        }
        if discrete {
            let n = cfg.action_history * DISCRETE_ACTIONS;
            low.extend(std::iter::repeat_n(0.0, n));
            high.extend(std::iter::repeat_n(1.0, n));
        }
        let vector =
            BoxSpace::from_bounds(low, high).map_err(|e| CorridorError::Dataset(e.to_string()))?;
        let obs_space = Space::Tuple(vec![Space::Box(image), Space::Box(vector)]);
        let action_space = if discrete {
            Space::Discrete(DISCRETE_ACTIONS)
        } else {
            Space::uniform_box(3, -cfg.speed, cfg.speed)
                .map_err(|e| CorridorError::Dataset(e.to_string()))?
        };
        let goal = cfg.goal();
        let start = Vector3::from(cfg.start_min);
        Ok(Self {
            model,
            camera,
            scene,
            parts,
            shifts,
            rng: KRng::seed_from_u64(0),
            state: KinematicState {
                position: start,
                velocity: Vector3::zeros(),
            },
            start,
            goal,
            prev_dist: per_axis(&start, &goal),
            level: 0,
            steps: 0,
            live: false,
            collided: false,
            history: vec![None; cfg.action_history],
            discrete,
            obs_space,
            action_space,
            cfg,
        })
    }

    fn reset(&mut self, seed: Option<u64>) -> Result<(Vec<f32>, Info), CorridorError> {
        if let Some(seed) = seed {
            self.rng = SeedStream::new(seed).rng("corridor-static");
        }
        let s = self.cfg.shift_range;
        let shifts: Vec<LevelShift> = (0..self.cfg.corridor.levels)
            .map(|_| {
                let vertical = if s > 0.0 {
                    self.rng.random_range(-s..=s)
                } else {
                    0.0
                };
                let horizontal = if s > 0.0 {
                    self.rng.random_range(-s..=s)
                } else {
                    0.0
                };
                LevelShift {
                    vertical,
                    horizontal,
                }
            })
            .collect();
        let (lo, hi) = (self.cfg.start_min, self.cfg.start_max);
        let mut start = [0.0; 3];
        for i in 0..3 {
            start[i] = if hi[i] > lo[i] {
                self.rng.random_range(lo[i]..=hi[i])
            } else {
                lo[i]
            };
        }
        self.reset_to(&shifts, start)
    }

    fn reset_to(
        &mut self,
        shifts: &[LevelShift],
        start: [f64; 3],
    ) -> Result<(Vec<f32>, Info), CorridorError> {
        let (scene, parts) = self.cfg.corridor.build_with_parts(shifts)?;
        let p = Vector3::from(start);
        if !p.iter().all(|v| v.is_finite()) {
            return Err(CorridorError::Config {
                what: "start position",
                requirement: "finite",
                value: p.iter().copied().find(|v| !v.is_finite()).unwrap_or(0.0),
            });
        }
        if let Some((_, d)) = scene.nearest_within(&Point3::from(p), self.cfg.drone_radius) {
            return Err(CorridorError::Config {
                what: "start position (distance to the nearest obstacle)",
                requirement: "more than the drone radius",
                value: d,
            });
        }
        self.scene = scene;
        self.parts = parts;
        self.shifts = shifts.to_vec();
        self.state = KinematicState {
            position: p,
            velocity: Vector3::zeros(),
        };
        self.start = p;
        self.prev_dist = per_axis(&p, &self.goal);
        self.level = self.levels_passed(&p);
        self.steps = 0;
        self.live = true;
        self.collided = false;
        self.history.iter_mut().for_each(|h| *h = None);
        let obs = self.observe()?;
        Ok((obs, self.info(false)))
    }

    fn levels_passed(&self, p: &Vector3<f64>) -> usize {
        (0..self.cfg.corridor.levels)
            .take_while(|&k| p.x > self.cfg.pass_x(k))
            .count()
    }

    /// Flies `command` for one agent step with swept collision checks.
    fn fly(&mut self, command: &Vector3<f64>) -> Result<Outcome, CorridorError> {
        let p_prev = self.state.position;
        let h = self.cfg.agent_dt / self.cfg.substeps as f64;
        let r = self.cfg.drone_radius;
        let mut collided = false;
        for _ in 0..self.cfg.substeps {
            let next = self.model.advance(&self.state, command, h);
            let hit = self.scene.sweep_sphere(
                &Point3::from(self.state.position),
                &Point3::from(next.position),
                r,
            )?;
            if let Some(hit) = hit {
                self.state = KinematicState {
                    position: hit.center.coords,
                    velocity: Vector3::zeros(),
                };
                collided = true;
                break;
            }
            self.state = next;
        }
        let p = self.state.position;
        let passed = self.levels_passed(&p);
        let new_levels = passed.saturating_sub(self.level);
        self.level = self.level.max(passed);
        Ok(Outcome {
            collided,
            new_levels,
            d_prev: (p_prev - self.goal).norm(),
            d_cur: (p - self.goal).norm(),
            d_pos: (p - p_prev).norm(),
        })
    }

    fn step(
        &mut self,
        command: &Vector3<f64>,
        hover_penalty: f64,
        action: Option<usize>,
    ) -> Result<Step<Vec<f32>>, CorridorError> {
        let out = self.fly(command)?;
        self.steps += 1;
        if let Some(a) = action
            && !self.history.is_empty()
        {
            self.history.rotate_right(1);
            self.history[0] = Some(a);
        }
        let rw = self.cfg.rewards;
        let goal = self.level >= self.cfg.corridor.levels;
        let at_limit = self.steps >= self.cfg.max_steps;
        let (reward, terminated) = if out.collided {
            self.collided = true;
            (rw.collision, true)
        } else if goal {
            (rw.goal, true)
        } else if at_limit && self.cfg.time_limit == TimeLimitRule::Terminal {
            (rw.time_limit, true)
        } else {
            (
                (out.d_prev - out.d_cur) - out.d_pos
                    + rw.level_up * out.new_levels as f64
                    + hover_penalty,
                false,
            )
        };
        let truncated = !terminated && at_limit;
        self.live = !terminated && !truncated;
        let obs = self.observe()?;
        self.prev_dist = per_axis(&self.state.position, &self.goal);
        Ok(Step {
            obs,
            reward,
            terminated,
            truncated,
            info: self.info(goal && !out.collided),
        })
    }

    fn observe(&mut self) -> Result<Vec<f32>, CorridorError> {
        let n = self.obs_space.flat_dim();
        let hw = self.camera.pixel_count();
        let mut obs = vec![0.0f32; n];
        self.camera.set_pose(
            Point3::from(self.state.position),
            UnitQuaternion::identity(),
        )?;
        self.camera.render_into(&self.scene, &mut obs[..hw])?;
        let c = &self.cfg.corridor;
        let v = self.state.velocity;
        let s = self.cfg.speed;
        let d = per_axis(&self.state.position, &self.goal);
        let hi = [c.length, c.width, c.height];
        let tail = &mut obs[hw..];
        for i in 0..3 {
            tail[i] = v[i].clamp(-s, s) as f32;
            tail[3 + i] = d[i].clamp(0.0, hi[i]) as f32;
            tail[6 + i] = self.prev_dist[i].clamp(0.0, hi[i]) as f32;
        }
        if self.discrete {
            for (slot, a) in self.history.iter().enumerate() {
                if let Some(a) = a {
                    tail[9 + slot * DISCRETE_ACTIONS + a] = 1.0;
                }
            }
        }
        Ok(obs)
    }

    fn info(&self, success: bool) -> Info {
        let mut info = Info::new();
        info.insert("level", self.level as f64);
        info.insert_flag("collision", self.collided);
        info.insert(
            "progress",
            (self.start - self.goal).norm() - (self.state.position - self.goal).norm(),
        );
        info.insert_flag(Info::SUCCESS, success);
        info.insert("steps", self.steps as f64);
        info
    }
}

macro_rules! accessors {
    () => {
        /// The config.
        pub fn config(&self) -> &CorridorConfig {
            &self.core.cfg
        }
        /// The current scene (rebuilt at each reset).
        pub fn scene(&self) -> &Scene {
            &self.core.scene
        }
        /// What each primitive of [`scene`](Self::scene) is.
        pub fn parts(&self) -> &[CorridorPart] {
            &self.core.parts
        }
        /// The middle-column shifts of the current episode, one per level.
        pub fn shifts(&self) -> &[LevelShift] {
            &self.core.shifts
        }
        /// The drone's center (m).
        pub fn position(&self) -> Vector3<f64> {
            self.core.state.position
        }
        /// The drone's velocity (m/s).
        pub fn velocity(&self) -> Vector3<f64> {
            self.core.state.velocity
        }
        /// The goal point of the distance terms.
        pub fn goal(&self) -> Vector3<f64> {
            self.core.goal
        }
        /// Levels passed so far in this episode.
        pub fn level(&self) -> usize {
            self.core.level
        }
        /// The camera (posed at the drone after the last observation).
        pub fn camera(&self) -> &Camera {
            &self.core.camera
        }
        /// Starts an episode with the given middle-column shifts (one per level) and start
        /// position, for scripted evaluations. Errors if the start is within a drone radius of
        /// an obstacle or the shifts are invalid.
        pub fn reset_to(
            &mut self,
            shifts: &[LevelShift],
            start: [f64; 3],
        ) -> Result<(Vec<f32>, Info), CorridorError> {
            self.core.reset_to(shifts, start)
        }
    };
}

/// `corridor-static` with the thesis's 6 discrete actions. See the [module docs](self).
#[derive(Debug, Clone)]
pub struct CorridorStatic {
    core: Core,
}

impl CorridorStatic {
    /// The env with `config`.
    pub fn new(config: CorridorConfig) -> Result<Self, CorridorError> {
        Ok(Self {
            core: Core::new(&config, true)?,
        })
    }

    /// The thesis env (150 × 150 depth).
    pub fn paper() -> Self {
        Self::new(CorridorConfig::default()).expect("the default config is valid")
    }

    /// The velocity command of discrete action `a` (m/s), or `None` if `a >= 6`.
    pub fn command(&self, a: usize) -> Option<Vector3<f64>> {
        let s = self.core.cfg.speed;
        Some(match a {
            0 => Vector3::new(s, 0.0, 0.0),
            1 => Vector3::new(0.0, s, 0.0),
            2 => Vector3::new(0.0, -s, 0.0),
            3 => Vector3::new(0.0, 0.0, s),
            4 => Vector3::new(0.0, 0.0, -s),
            HOVER => Vector3::zeros(),
            _ => return None,
        })
    }

    accessors!();
}

impl kestrel_core::Env for CorridorStatic {
    type Obs = Vec<f32>;
    type Action = usize;

    fn observation_space(&self) -> &Space {
        &self.core.obs_space
    }

    fn action_space(&self) -> &Space {
        &self.core.action_space
    }

    fn reset(&mut self, seed: Option<u64>) -> Result<(Vec<f32>, Info), EnvError> {
        Ok(self.core.reset(seed)?)
    }

    fn step(&mut self, action: &usize) -> Result<Step<Vec<f32>>, EnvError> {
        if !self.core.live {
            return Err(EnvError::NeedsReset);
        }
        let cmd = self
            .command(*action)
            .ok_or(EnvError::InvalidDiscreteAction {
                action: *action,
                n: DISCRETE_ACTIONS,
            })?;
        let hover = if *action == HOVER {
            self.core.cfg.rewards.hover_discrete
        } else {
            0.0
        };
        Ok(self.core.step(&cmd, hover, Some(*action))?)
    }
}

/// `corridor-static-continuous`: the same corridor with velocity actions `v ∈ [-1, 1]³` m/s. See
/// the [module docs](self).
#[derive(Debug, Clone)]
pub struct CorridorStaticContinuous {
    core: Core,
}

impl CorridorStaticContinuous {
    /// The env with `config`.
    pub fn new(config: CorridorConfig) -> Result<Self, CorridorError> {
        Ok(Self {
            core: Core::new(&config, false)?,
        })
    }

    /// The thesis env (150 × 150 depth).
    pub fn paper() -> Self {
        Self::new(CorridorConfig::default()).expect("the default config is valid")
    }

    accessors!();
}

impl kestrel_core::Env for CorridorStaticContinuous {
    type Obs = Vec<f32>;
    type Action = Vec<f32>;

    fn observation_space(&self) -> &Space {
        &self.core.obs_space
    }

    fn action_space(&self) -> &Space {
        &self.core.action_space
    }

    fn reset(&mut self, seed: Option<u64>) -> Result<(Vec<f32>, Info), EnvError> {
        Ok(self.core.reset(seed)?)
    }

    fn step(&mut self, action: &Vec<f32>) -> Result<Step<Vec<f32>>, EnvError> {
        if !self.core.live {
            return Err(EnvError::NeedsReset);
        }
        self.core.action_space.check_flat(action)?;
        let cmd = Vector3::new(
            f64::from(action[0]),
            f64::from(action[1]),
            f64::from(action[2]),
        );
        // Compared in f32, as the action is f32 (0.2f32 is slightly above 0.2).
        let band = self.core.cfg.rewards.hover_band as f32;
        let hover = if action.iter().all(|v| v.abs() <= band) {
            self.core.cfg.rewards.hover_continuous
        } else {
            0.0
        };
        Ok(self.core.step(&cmd, hover, None)?)
    }
}
