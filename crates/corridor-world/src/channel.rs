//! `channel`: the I-TD3 narrow multi-obstacle channel (docs/papers.md §1), as [`Channel`].
//!
//! ## World (ours, from the paper's description)
//!
//! A channel along `y`: `x ∈ [−3, 3]` (6 m wide), `z ∈ [0, 4]` (4 m high), a back wall at
//! `y = −1`, the start near `y = 0` and the goal at the exit plane `y = 40`. Four rows of
//! obstacles at `y = 8, 16, 24, 32` (each jittered by `U[−1.5, 1.5]` m at reset). Each row is
//! floor-to-ceiling solid except for one free gap of [`ChannelConfig::gap_width`] (1.6 m):
//! each side of the gap is filled, chosen at random, either by one box or by a run of
//! overlapping vertical cylinders of radius 0.4 m. The gap centers alternate sides of the
//! channel's axis (the side of the first row is random) with `|x| ∈ [1, 2]`, so that every row
//! blocks the straight line from the start to the goal and no straight line parallel to the
//! axis passes two consecutive rows.
//!
//! ## Drone
//!
//! kestrel-quad's seed quadcopter under its PID attitude interface: the action
//! `[pitch, roll, yaw rate, climb] ∈ [−1, 1]⁴` maps to 25°, 25°, 90°/s and 1.5 m/s set points,
//! held for the 0.1 s control period (10 physics steps of 0.01 s). It starts hovering with yaw
//! 90° (body forward = world `+y`). The collision body is a sphere of radius 0.3 m (ours),
//! swept along every physics step.
//!
//! ## State (24 values)
//!
//! Goal position relative to the drone (3, goal point `(0, 40, 2)`, divided by the channel
//! length), velocity (3, divided by [`CHANNEL_VELOCITY_SCALE`]), a fan of 16 horizontal rays
//! over the 120° ahead (±60° about the heading, 8° apart; range 10 m, normalized), and the
//! yaw as `(sin ψ, cos ψ)`.
//!
//! The forward fan and the scaling are ours (issue 18). The paper's state is "relative
//! distance to nearest obstacle (simulated via depth or position)" from AirSim, whose depth
//! camera looks ahead. Our first fan covered the full circle, 22.5° apart, and a 1.6 m gap
//! subtends less than that from more than 4 m away: the agent saw the next gap only when
//! it was too late to move 2–4 m sideways. On seed 200, I-TD3 with the full circle had no
//! success in 858 episodes (40k steps); with the forward fan, its first success came at
//! episode 664, and TD3 with the forward fan reached 43% success over episodes 900–965.
//! [`ChannelConfig::fan_span`] and [`ChannelConfig::normalize_obs`] restore the old state.
//!
//! ## Reward (§2.3, overlapping cases ordered as docs/papers.md says)
//!
//! Goal (`y ≥ 40`) +10, terminal, success; else collision −2, terminal; else if `v_y < 0` then
//! `0.5·v_y`; else if `v_y ≤ 0.2` m/s then −0.05; else `0.1·v_y`. After 600 steps the episode
//! is truncated as a failure (`success` false).

use kestrel_core::{EnvError, Info, KRng, SeedStream, Space, Step};
use kestrel_quad::{AttitudeInterface, InterfaceConfig, QuadError, QuadState};
use kestrel_raycast::{Aabb, Cylinder, Plane, Primitive, RayFan, Scene};
use nalgebra::{Point3, UnitQuaternion, Vector3};
use rand::{Rng, SeedableRng};

use crate::error::{CorridorError, check_positive, check_range};

/// What a primitive of the channel scene is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[non_exhaustive]
pub enum ChannelPart {
    /// A wall, the floor, the ceiling or the back wall.
    Wall,
    /// A box of obstacle row `k`.
    Box(usize),
    /// A vertical cylinder of obstacle row `k`.
    Cylinder(usize),
}

/// The per-step reward of `channel` (the terminal +10 and −2 are the same in both).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
#[non_exhaustive]
pub enum ChannelReward {
    /// I-TD3's asymmetric reward (seed §2.3): `0.5·v_y` backward, −0.05 when stalling at or
    /// below the speed limit, else `0.1·v_y`.
    #[default]
    Shaped,
    /// The baselines' reward (ours; the paper does not state TD3's and DDPG's): the same
    /// progress term in both directions, `0.1·v_y`, with no stall penalty. The shaped
    /// reward's two additions are what the ablation "shaped reward alone" tests.
    Progress,
}

/// Settings of `channel`. `Default` follows docs/papers.md §1 (paper values, ours where marked).
#[derive(Debug, Clone, Copy, PartialEq)]
#[non_exhaustive]
pub struct ChannelConfig {
    /// Channel length along `y` (40 m).
    pub length: f64,
    /// Width along `x` (6 m).
    pub width: f64,
    /// Height (4 m).
    pub height: f64,
    /// Nominal `y` of the first row (ours: 8 m); rows follow every `row_spacing`.
    pub first_row_y: f64,
    /// Distance between rows (ours: 8 m).
    pub row_spacing: f64,
    /// Number of rows (4).
    pub rows: usize,
    /// Half-range of the uniform jitter of each row's `y` (ours: 1.5 m).
    pub row_jitter: f64,
    /// Width of the free gap in each row (ours: 1.6 m).
    pub gap_width: f64,
    /// Smallest and largest `|x|` of a gap center (ours: 1 and 2 m).
    pub gap_offset: (f64, f64),
    /// Cylinder radius (0.4 m).
    pub cylinder_radius: f64,
    /// Thickness of a row's boxes along `y` (ours: 0.8 m, a cylinder's diameter).
    pub box_depth: f64,
    /// Drone collision radius (ours: 0.3 m).
    pub drone_radius: f64,
    /// Start height (ours: 2 m); the start `x` and `z` are jittered by `U[−0.3, 0.3]` m.
    pub start_height: f64,
    /// Agent steps before the timeout (600).
    pub max_steps: usize,
    /// Forward speed below which the drone counts as stalling (0.2 m/s).
    pub speed_limit: f64,
    /// Drone, PID and control period (seed quadcopter, 0.1 s).
    pub interface: InterfaceConfig,
    /// Scale the state for a learner (ours, true; the paper's state is unscaled): the goal
    /// position relative to the drone divided by the channel length, the velocity by
    /// [`CHANNEL_VELOCITY_SCALE`]. The rays are normalized either way. Scaling alone does not
    /// keep an actor off the tanh bounds here: after 6000 steps, I-TD3 and TD3 sat at a
    /// bound for 91–100% of states with and without it (`tests/saturation.rs`); the actors'
    /// `action_l2` penalty does.
    pub normalize_obs: bool,
    /// Angular span of the 16-ray fan, centred on the heading (radians, in `(0, 2π]`; ours:
    /// 120°, `2π/3`). `2π` is the full circle, the rays then starting at the heading.
    pub fan_span: f64,
    /// The per-step reward (I-TD3's shaped reward by default).
    pub reward: ChannelReward,
}

/// The default span of the ray fan, [`ChannelConfig::fan_span`]: 120° ahead (ours).
pub const CHANNEL_FAN_SPAN: f64 = 2.0 * std::f64::consts::FRAC_PI_3;

/// The velocity scale of [`ChannelConfig::normalize_obs`] (m/s, ours: a brisk flight through
/// the channel).
pub const CHANNEL_VELOCITY_SCALE: f64 = 5.0;

impl Default for ChannelConfig {
    fn default() -> Self {
        Self {
            length: 40.0,
            width: 6.0,
            height: 4.0,
            first_row_y: 8.0,
            row_spacing: 8.0,
            rows: 4,
            row_jitter: 1.5,
            gap_width: 1.6,
            gap_offset: (1.0, 2.0),
            cylinder_radius: 0.4,
            box_depth: 0.8,
            drone_radius: 0.3,
            start_height: 2.0,
            max_steps: 600,
            speed_limit: 0.2,
            interface: InterfaceConfig::default(),
            normalize_obs: true,
            fan_span: CHANNEL_FAN_SPAN,
            reward: ChannelReward::Shaped,
        }
    }
}

impl ChannelConfig {
    /// Sets the timeout in agent steps.
    pub fn with_max_steps(mut self, max_steps: usize) -> Self {
        self.max_steps = max_steps;
        self
    }

    /// The divisors of the relative goal position and of the velocity in the state (1 and 1
    /// unless [`ChannelConfig::normalize_obs`]).
    pub fn obs_scales(&self) -> (f64, f64) {
        if self.normalize_obs {
            (self.length, CHANNEL_VELOCITY_SCALE)
        } else {
            (1.0, 1.0)
        }
    }

    /// The goal point of the relative-position state: the exit plane's center at start height.
    pub fn goal(&self) -> Vector3<f64> {
        Vector3::new(0.0, self.length, self.start_height)
    }

    /// Checks every field, naming the first bad one.
    pub fn validate(&self) -> Result<(), CorridorError> {
        check_positive("length", "in (0, 1e4]", self.length, 1e4)?;
        check_positive("width", "in (0, 1e3]", self.width, 1e3)?;
        check_positive("height", "in (0, 1e3]", self.height, 1e3)?;
        check_positive("row_spacing", "in (0, 1e4]", self.row_spacing, 1e4)?;
        check_range(
            "row_jitter",
            "in [0, row_spacing/2)",
            self.row_jitter,
            0.0,
            1e4,
        )?;
        check_positive("cylinder_radius", "in (0, 10]", self.cylinder_radius, 10.0)?;
        check_positive("box_depth", "in (0, 10]", self.box_depth, 10.0)?;
        check_positive("drone_radius", "in (0, 10]", self.drone_radius, 10.0)?;
        check_positive("speed_limit", "in (0, 100]", self.speed_limit, 100.0)?;
        check_positive(
            "fan_span",
            "in (0, 2π]",
            self.fan_span,
            std::f64::consts::TAU,
        )?;
        if self.rows > 1000 {
            return Err(CorridorError::Config {
                what: "rows",
                requirement: "<= 1000",
                value: self.rows as f64,
            });
        }
        if self.max_steps == 0 || self.max_steps > 100_000_000 {
            return Err(CorridorError::Config {
                what: "max_steps",
                requirement: "in 1..=1e8",
                value: self.max_steps as f64,
            });
        }
        if self.row_jitter >= 0.5 * self.row_spacing {
            return Err(CorridorError::Config {
                what: "row_jitter",
                requirement: "smaller than half the row spacing",
                value: self.row_jitter,
            });
        }
        let hw = 0.5 * self.width;
        let (lo, hi) = self.gap_offset;
        check_range("gap_offset.0", "in [0, width/2]", lo, 0.0, hw)?;
        check_range("gap_offset.1", "in [gap_offset.0, width/2]", hi, lo, hw)?;
        if self.gap_width <= 2.0 * self.drone_radius
            || hi + 0.5 * self.gap_width >= hw
            || !self.gap_width.is_finite()
        {
            return Err(CorridorError::Config {
                what: "gap_width",
                requirement: "wider than the drone and inside the channel at the largest offset",
                value: self.gap_width,
            });
        }
        if self.gap_width >= 2.0 * lo {
            // The gap would cover the channel axis: the straight line would pass.
            return Err(CorridorError::Config {
                what: "gap_offset.0",
                requirement: "greater than gap_width/2 (every row must block the axis)",
                value: lo,
            });
        }
        let r = self.drone_radius;
        check_range(
            "start_height",
            "a drone radius + 0.3 m clear of floor and ceiling",
            self.start_height,
            r + 0.3 + 1e-9,
            self.height - r - 0.3 - 1e-9,
        )?;
        let first = self.first_row_y
            - self.row_jitter
            - 0.5 * self.box_depth.max(2.0 * self.cylinder_radius);
        if first <= r + 0.3 + 1.0 {
            return Err(CorridorError::Config {
                what: "first_row_y",
                requirement: "far enough ahead of the start (y = 0)",
                value: self.first_row_y,
            });
        }
        Ok(())
    }
}

/// One obstacle row as generated at reset.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ChannelRow {
    /// `y` of the row's center line.
    pub y: f64,
    /// `x` of the gap's center.
    pub gap_x: f64,
    /// Whether the left (`x < gap`) and right sides are boxes (`true`) or cylinders.
    pub boxes: [bool; 2],
}

/// `channel`: I-TD3's obstacle channel with the seed quadcopter. See the [module docs](self).
#[derive(Debug, Clone)]
pub struct Channel {
    cfg: ChannelConfig,
    drone: AttitudeInterface,
    fan: RayFan,
    scene: Scene,
    parts: Vec<ChannelPart>,
    rows: Vec<ChannelRow>,
    rng: KRng,
    state: QuadState,
    start: Vector3<f64>,
    steps: usize,
    live: bool,
    collided: bool,
    diverged: bool,
    obs_space: Space,
    action_space: Space,
}

/// Number of state values.
pub const CHANNEL_OBS_DIM: usize = 24;

impl Channel {
    /// The env with `config`.
    pub fn new(config: ChannelConfig) -> Result<Self, CorridorError> {
        config.validate()?;
        let drone = AttitudeInterface::new(&config.interface)?;
        let fan = RayFan::new(16, config.fan_span, 10.0, true)
            .map_err(|e| CorridorError::Dataset(e.to_string()))?;
        let (ps, vs) = config.obs_scales();
        let mut low = vec![-100.0 / ps; 3];
        let mut high = vec![100.0 / ps; 3];
        low.extend([-50.0 / vs; 3]);
        high.extend([50.0 / vs; 3]);
        low.extend([0.0; 16]);
        high.extend([1.0; 16]);
        low.extend([-1.0; 2]);
        high.extend([1.0; 2]);
        let obs_space = Space::Box(
            kestrel_core::BoxSpace::from_bounds(low, high)
                .map_err(|e| CorridorError::Dataset(e.to_string()))?,
        );
        let action_space =
            Space::uniform_box(4, -1.0, 1.0).map_err(|e| CorridorError::Dataset(e.to_string()))?;
        let mut env = Self {
            drone,
            fan,
            scene: Scene::new(),
            parts: vec![],
            rows: vec![],
            rng: KRng::seed_from_u64(0),
            state: QuadState::at_rest(Vector3::zeros()),
            start: Vector3::zeros(),
            steps: 0,
            live: false,
            collided: false,
            diverged: false,
            obs_space,
            action_space,
            cfg: config,
        };
        let rows = env.nominal_rows();
        env.build(&rows)?;
        Ok(env)
    }

    /// The paper env.
    pub fn paper() -> Self {
        Self::new(ChannelConfig::default()).expect("the default config is valid")
    }

    fn nominal_rows(&self) -> Vec<ChannelRow> {
        (0..self.cfg.rows)
            .map(|k| ChannelRow {
                y: self.cfg.first_row_y + k as f64 * self.cfg.row_spacing,
                gap_x: if k % 2 == 0 { 1.5 } else { -1.5 },
                boxes: [true, false],
            })
            .collect()
    }

    /// The config.
    pub fn config(&self) -> &ChannelConfig {
        &self.cfg
    }

    /// The ray fan of the state's 16 distances (relative to the heading).
    pub fn fan(&self) -> &RayFan {
        &self.fan
    }

    /// The scene of the current episode.
    pub fn scene(&self) -> &Scene {
        &self.scene
    }

    /// What each primitive of [`scene`](Self::scene) is.
    pub fn parts(&self) -> &[ChannelPart] {
        &self.parts
    }

    /// The obstacle rows of the current episode.
    pub fn rows(&self) -> &[ChannelRow] {
        &self.rows
    }

    /// The drone's state.
    pub fn state(&self) -> &QuadState {
        &self.state
    }

    /// Builds the scene from `rows`.
    fn build(&mut self, rows: &[ChannelRow]) -> Result<(), CorridorError> {
        let c = &self.cfg;
        let (hw, h) = (0.5 * c.width, c.height);
        let mut prims: Vec<Primitive> = vec![
            Plane::new(Point3::origin(), Vector3::z())?.into(),
            Plane::new(Point3::new(0.0, 0.0, h), -Vector3::z())?.into(),
            Plane::new(Point3::new(-hw, 0.0, 0.0), Vector3::x())?.into(),
            Plane::new(Point3::new(hw, 0.0, 0.0), -Vector3::x())?.into(),
            Plane::new(Point3::new(0.0, -1.0, 0.0), Vector3::y())?.into(),
        ];
        let mut parts = vec![ChannelPart::Wall; prims.len()];
        let r = c.cylinder_radius;
        for (k, row) in rows.iter().enumerate() {
            let sides = [
                (-hw, row.gap_x - 0.5 * c.gap_width),
                (row.gap_x + 0.5 * c.gap_width, hw),
            ];
            for (side, &(x0, x1)) in sides.iter().enumerate() {
                if x1 <= x0 {
                    continue;
                }
                if row.boxes[side] {
                    let d = 0.5 * c.box_depth;
                    prims.push(
                        Aabb::new(
                            Point3::new(x0, row.y - d, 0.0),
                            Point3::new(x1, row.y + d, h),
                        )?
                        .into(),
                    );
                    parts.push(ChannelPart::Box(k));
                } else {
                    // Overlapping cylinders whose outer surfaces reach x0 and x1: centers from
                    // x0 + r to x1 - r, at most r apart, so no gap opens between them.
                    // A side narrower than a diameter gets one cylinder whose surface is at
                    // the gap's edge (it reaches into the wall, never into the gap).
                    let (a, b) = if x1 - x0 >= 2.0 * r {
                        (x0 + r, x1 - r)
                    } else if side == 0 {
                        (x1 - r, x1 - r)
                    } else {
                        (x0 + r, x0 + r)
                    };
                    let n = (((b - a) / r).ceil() as usize).max(1);
                    for i in 0..=n {
                        let x = a + (b - a) * i as f64 / n as f64;
                        prims.push(
                            Cylinder::new(Point3::new(x, row.y, 0.0), Point3::new(x, row.y, h), r)?
                                .into(),
                        );
                        parts.push(ChannelPart::Cylinder(k));
                    }
                }
            }
        }
        self.scene = Scene::from_primitives(prims);
        self.parts = parts;
        self.rows = rows.to_vec();
        Ok(())
    }

    fn yaw(&self) -> f64 {
        self.state.euler_angles().2
    }

    fn observe(&self) -> Result<Vec<f32>, CorridorError> {
        let mut obs = vec![0.0f32; CHANNEL_OBS_DIM];
        let rel = self.cfg.goal() - self.state.position;
        let v = self.state.velocity;
        let (ps, vs) = self.cfg.obs_scales();
        for i in 0..3 {
            obs[i] = (rel[i].clamp(-100.0, 100.0) / ps) as f32;
            obs[3 + i] = (v[i].clamp(-50.0, 50.0) / vs) as f32;
        }
        let yaw = self.yaw();
        self.fan.cast_into(
            &self.scene,
            &Point3::from(self.state.position),
            yaw,
            &mut obs[6..22],
        )?;
        obs[22] = yaw.sin() as f32;
        obs[23] = yaw.cos() as f32;
        Ok(obs)
    }

    fn info(&self, success: bool) -> Info {
        let g = self.cfg.goal();
        let mut info = Info::new();
        info.insert_flag("collision", self.collided);
        info.insert_flag("diverged", self.diverged);
        info.insert(
            "progress",
            (self.start - g).norm() - (self.state.position - g).norm(),
        );
        info.insert_flag(Info::SUCCESS, success);
        info.insert("steps", self.steps as f64);
        info
    }

    /// Starts an episode with the given rows and start position, for scripted evaluations.
    pub fn reset_to(
        &mut self,
        rows: &[ChannelRow],
        start: [f64; 3],
    ) -> Result<(Vec<f32>, Info), CorridorError> {
        for row in rows {
            check_range("row y", "finite", row.y, -1e4, 1e4)?;
            check_range(
                "row gap_x",
                "inside the channel",
                row.gap_x,
                -self.cfg.width,
                self.cfg.width,
            )?;
        }
        self.build(rows)?;
        let p = Vector3::from(start);
        if !p.iter().all(|v| v.is_finite()) {
            return Err(CorridorError::Config {
                what: "start position",
                requirement: "finite",
                value: f64::NAN,
            });
        }
        if let Some((_, d)) = self
            .scene
            .nearest_within(&Point3::from(p), self.cfg.drone_radius)
        {
            return Err(CorridorError::Config {
                what: "start position (distance to the nearest obstacle)",
                requirement: "more than the drone radius",
                value: d,
            });
        }
        let mut s = QuadState::hovering(p, self.drone.sim().params());
        s.attitude = UnitQuaternion::from_euler_angles(0.0, 0.0, std::f64::consts::FRAC_PI_2);
        self.state = s;
        self.drone.reset();
        self.start = p;
        self.steps = 0;
        self.live = true;
        self.collided = false;
        self.diverged = false;
        Ok((self.observe()?, self.info(false)))
    }

    fn random_rows(&mut self) -> Vec<ChannelRow> {
        let c = self.cfg;
        let mut side = if self.rng.random::<bool>() { 1.0 } else { -1.0 };
        (0..c.rows)
            .map(|k| {
                let j = if c.row_jitter > 0.0 {
                    self.rng.random_range(-c.row_jitter..=c.row_jitter)
                } else {
                    0.0
                };
                let (lo, hi) = c.gap_offset;
                let off = if hi > lo {
                    self.rng.random_range(lo..=hi)
                } else {
                    lo
                };
                let row = ChannelRow {
                    y: c.first_row_y + k as f64 * c.row_spacing + j,
                    gap_x: side * off,
                    boxes: [self.rng.random::<bool>(), self.rng.random::<bool>()],
                };
                side = -side;
                row
            })
            .collect()
    }

    /// The reward of docs/papers.md §1 for a non-terminal step with forward velocity `v_y`
    /// ([`ChannelConfig::reward`]).
    pub fn shaping_reward(&self, v_y: f64) -> f64 {
        if self.cfg.reward == ChannelReward::Progress {
            0.1 * v_y
        } else if v_y < 0.0 {
            0.5 * v_y
        } else if v_y <= self.cfg.speed_limit {
            -0.05
        } else {
            0.1 * v_y
        }
    }
}

impl kestrel_core::Env for Channel {
    type Obs = Vec<f32>;
    type Action = Vec<f32>;

    fn observation_space(&self) -> &Space {
        &self.obs_space
    }

    fn action_space(&self) -> &Space {
        &self.action_space
    }

    fn reset(&mut self, seed: Option<u64>) -> Result<(Vec<f32>, Info), EnvError> {
        if let Some(seed) = seed {
            self.rng = SeedStream::new(seed).rng("channel");
        }
        let rows = self.random_rows();
        let x = self.rng.random_range(-0.3..=0.3);
        let z = self.cfg.start_height + self.rng.random_range(-0.3..=0.3);
        Ok(self.reset_to(&rows, [x, 0.0, z])?)
    }

    fn step(&mut self, action: &Vec<f32>) -> Result<Step<Vec<f32>>, EnvError> {
        if !self.live {
            return Err(EnvError::NeedsReset);
        }
        self.action_space.check_flat(action)?;
        let a = [
            f64::from(action[0]),
            f64::from(action[1]),
            f64::from(action[2]),
            f64::from(action[3]),
        ];
        let scene = &self.scene;
        let r = self.cfg.drone_radius;
        let mut hit = None;
        let mut sweep_err = None;
        let mut state = self.state;
        let applied = self.drone.apply_with(&mut state, a, |before, after| {
            match scene.sweep_sphere(
                &Point3::from(before.position),
                &Point3::from(after.position),
                r,
            ) {
                Ok(None) => true,
                Ok(Some(h)) => {
                    hit = Some(h);
                    false
                }
                Err(e) => {
                    sweep_err = Some(e);
                    false
                }
            }
        });
        // A divergence of the simulation (the drone spun past the body-rate bound) is a
        // crash: the state stays at its last valid value and the episode ends as a collision.
        let diverged = match applied {
            Ok(_) => false,
            Err(QuadError::Diverged { .. }) => true,
            Err(e) => return Err(CorridorError::from(e).into()),
        };
        if let Some(e) = sweep_err {
            return Err(CorridorError::from(e).into());
        }
        if let Some(h) = hit {
            state.position = h.center.coords;
            state.velocity = Vector3::zeros();
        }
        self.state = state;
        self.steps += 1;
        let goal = hit.is_none() && self.state.position.y >= self.cfg.length;
        let (reward, terminated) = if goal {
            (10.0, true)
        } else if hit.is_some() || diverged {
            self.collided = true;
            self.diverged = diverged;
            (-2.0, true)
        } else {
            (self.shaping_reward(self.state.velocity.y), false)
        };
        let truncated = !terminated && self.steps >= self.cfg.max_steps;
        self.live = !(terminated || truncated);
        Ok(Step {
            obs: self.observe()?,
            reward,
            terminated,
            truncated,
            info: self.info(goal),
        })
    }
}
