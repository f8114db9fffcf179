//! `corridor-dynamic`: the thesis corridor with moving obstacles (docs/papers.md §3), as
//! [`CorridorDynamic`] (6 discrete actions, as in the thesis's dynamic experiments).
//!
//! ## World
//!
//! The corridor of `corridor-static` (same walls and level positions) without columns. Each
//! level holds [`DynamicConfig::cubes`] cubes (half side `U[1, 2]` m) and
//! [`DynamicConfig::discs`] squashed cylinders (radius `U[1.5, 2.5]` m, thickness 1 m, axis along
//! the corridor), each moving back and forth along `y` or `z` between two points at constant
//! speed, 20 s per leg (paper). The layout (sizes, paths) is generated once from
//! [`DynamicConfig::layout_seed`] and stays fixed (the training layout); with
//! [`DynamicConfig::shuffle`] every reset permutes which level each obstacle set sits at (the
//! test layout). At reset each obstacle starts at a random point of its cycle (ours).
//!
//! ## Motion and collisions
//!
//! The drone is the velocity-command model of `corridor-static`. Each sub-step sweeps the drone's
//! sphere against the walls, and against each moving obstacle in that obstacle's frame (the
//! drone's segment minus the obstacle's displacement over the sub-step), which is exact for an
//! obstacle moving in a straight line during the sub-step; a sub-step containing a turn-around
//! point is off by at most `speed × sub-step` (≤ 1.5 cm with the defaults).
//!
//! ## Observation
//!
//! `Space::Tuple([Box [3, H, W], Box vector])`: three depth frames taken at the start, the middle
//! and the end of the action (paper; at reset all three are the reset frame), then the vector of
//! `corridor-static` (velocity, goal distance, its previous value, 10 × 6 action history).
//! Rewards and `info` are those of `corridor-static`; level `k` is passed when the drone's
//! center is beyond the farthest `x` any obstacle of that level reaches plus the drone radius.

use kestrel_core::{BoxSpace, EnvError, Info, KRng, SeedStream, Space, Step};
use kestrel_raycast::{Aabb, Camera, Cylinder, Plane, Primitive, Scene};
use nalgebra::{Point3, UnitQuaternion, Vector3};
use rand::{Rng, SeedableRng};

use crate::corridor::{CorridorConfig, DISCRETE_ACTIONS, HOVER, TimeLimitRule};
use crate::error::{CorridorError, check_positive};
use crate::kinematics::{FirstOrderVelocity, KinematicState};

/// The shape of a moving obstacle.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum MovingShape {
    /// An axis-aligned cube of half side `half`.
    Cube {
        /// Half side (m).
        half: f64,
    },
    /// A squashed cylinder (a disc) with its axis along the corridor (`x`).
    Disc {
        /// Radius (m).
        radius: f64,
        /// Half thickness along `x` (m).
        half_length: f64,
    },
}

/// An obstacle moving back and forth between `a` and `b` at constant speed.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MovingObstacle {
    /// The shape.
    pub shape: MovingShape,
    /// One end of the path (center position, m).
    pub a: Vector3<f64>,
    /// The other end.
    pub b: Vector3<f64>,
    /// Time of one leg (s).
    pub leg_time: f64,
}

impl MovingObstacle {
    /// Center at time `t` (a triangle wave: at `a` for `t = 0`, at `b` for `t = leg_time`).
    pub fn center(&self, t: f64) -> Vector3<f64> {
        let ph = (t / self.leg_time).rem_euclid(2.0);
        let s = if ph <= 1.0 { ph } else { 2.0 - ph };
        self.a + (self.b - self.a) * s
    }

    /// The primitive at time `t`.
    pub fn primitive(&self, t: f64) -> Result<Primitive, CorridorError> {
        let c = self.center(t);
        Ok(match self.shape {
            MovingShape::Cube { half } => {
                Aabb::from_center(Point3::from(c), Vector3::repeat(half))?.into()
            }
            MovingShape::Disc {
                radius,
                half_length,
            } => {
                let d = Vector3::x() * half_length;
                Cylinder::new(Point3::from(c - d), Point3::from(c + d), radius)?.into()
            }
        })
    }

    /// Largest `x` the obstacle reaches.
    pub fn max_x(&self) -> f64 {
        let hx = match self.shape {
            MovingShape::Cube { half } => half,
            MovingShape::Disc { half_length, .. } => half_length,
        };
        self.a.x.max(self.b.x) + hx
    }

    /// Half extents of the shape's bounding box.
    fn half_extents(&self) -> Vector3<f64> {
        match self.shape {
            MovingShape::Cube { half } => Vector3::repeat(half),
            MovingShape::Disc {
                radius,
                half_length,
            } => Vector3::new(half_length, radius, radius),
        }
    }
}

/// Settings of `corridor-dynamic`.
#[derive(Debug, Clone, Copy, PartialEq)]
#[non_exhaustive]
pub struct DynamicConfig {
    /// Everything shared with `corridor-static` (corridor, camera, drone, rewards). Its
    /// `shift_range` is unused.
    pub base: CorridorConfig,
    /// Cubes per level (ours: 2).
    pub cubes: usize,
    /// Squashed cylinders per level (ours: 2).
    pub discs: usize,
    /// Time of one leg of each obstacle's motion (paper: 20 s).
    pub leg_time: f64,
    /// Seed of the fixed (training) layout.
    pub layout_seed: u64,
    /// Shuffle the order of the levels at every reset (the thesis's test layout).
    pub shuffle: bool,
}

impl Default for DynamicConfig {
    fn default() -> Self {
        Self {
            base: CorridorConfig::default(),
            cubes: 2,
            discs: 2,
            leg_time: 20.0,
            layout_seed: 0,
            shuffle: false,
        }
    }
}

impl DynamicConfig {
    /// The reduced dynamic corridor of `kestrel reproduce corridor --quick` (ours, registered
    /// as `corridor-dynamic-small` and `corridor-dynamic-shuffled-small`): the corridor of
    /// [`CorridorConfig::small`] (40 × 40 × 3 depth, two levels at `x = 8` and `14` m, 20 m
    /// long, 120 steps) with the default moving obstacles.
    pub fn small() -> Self {
        Self {
            base: CorridorConfig::small(),
            ..Self::default()
        }
    }

    /// Sets the camera resolution.
    pub fn with_resolution(mut self, width: usize, height: usize) -> Self {
        self.base = self.base.with_resolution(width, height);
        self
    }

    /// Turns the shuffled test layout on or off.
    pub fn with_shuffle(mut self, shuffle: bool) -> Self {
        self.shuffle = shuffle;
        self
    }

    /// Sets the time limit in agent steps.
    pub fn with_max_steps(mut self, max_steps: usize) -> Self {
        self.base = self.base.with_max_steps(max_steps);
        self
    }

    /// The fixed layout: one list of obstacles per level (at the unshuffled level positions).
    pub fn layout(&self) -> Vec<Vec<MovingObstacle>> {
        let c = &self.base.corridor;
        let mut rng = SeedStream::new(self.layout_seed).rng("corridor-dynamic-layout");
        let (hw, h) = (0.5 * c.width, c.height);
        (0..c.levels)
            .map(|k| {
                let x = c.level_x(k);
                (0..self.cubes + self.discs)
                    .map(|i| {
                        let shape = if i < self.cubes {
                            MovingShape::Cube {
                                half: rng.random_range(1.0..=2.0),
                            }
                        } else {
                            MovingShape::Disc {
                                radius: rng.random_range(1.5..=2.5),
                                half_length: 0.5,
                            }
                        };
                        let probe = MovingObstacle {
                            shape,
                            a: Vector3::zeros(),
                            b: Vector3::zeros(),
                            leg_time: self.leg_time,
                        };
                        let he = probe.half_extents();
                        // Centers keep 0.5 m between the shape and every wall.
                        let (ylo, yhi) = (-hw + he.y + 0.5, hw - he.y - 0.5);
                        let (zlo, zhi) = (he.z + 0.5, h - he.z - 0.5);
                        let along_y = rng.random::<bool>();
                        let (lo, hi) = if along_y { (ylo, yhi) } else { (zlo, zhi) };
                        let p0 = rng.random_range(lo..=hi);
                        let p1 = rng.random_range(lo..=hi);
                        let other = if along_y {
                            rng.random_range(zlo..=zhi)
                        } else {
                            rng.random_range(ylo..=yhi)
                        };
                        let (a, b) = if along_y {
                            (Vector3::new(x, p0, other), Vector3::new(x, p1, other))
                        } else {
                            (Vector3::new(x, other, p0), Vector3::new(x, other, p1))
                        };
                        MovingObstacle {
                            shape,
                            a,
                            b,
                            leg_time: self.leg_time,
                        }
                    })
                    .collect()
            })
            .collect()
    }

    /// Checks every field.
    pub fn validate(&self) -> Result<(), CorridorError> {
        self.base.validate()?;
        check_positive("leg_time", "in (0, 1e4] s", self.leg_time, 1e4)?;
        let c = &self.base.corridor;
        if self.cubes + self.discs > 100 {
            return Err(CorridorError::Config {
                what: "cubes + discs",
                requirement: "<= 100 per level",
                value: (self.cubes + self.discs) as f64,
            });
        }
        if c.width < 2.0 * 2.5 + 1.0 + 0.1 || c.height < 2.0 * 2.5 + 1.0 + 0.1 {
            return Err(CorridorError::Config {
                what: "corridor width/height",
                requirement: "at least 6.1 m for the moving obstacles",
                value: c.width.min(c.height),
            });
        }
        if c.level_spacing < 2.0 * 2.0 + 2.0 * self.base.drone_radius + 0.5 {
            return Err(CorridorError::Config {
                what: "corridor level_spacing",
                requirement: "room for a drone between levels",
                value: c.level_spacing,
            });
        }
        Ok(())
    }
}

/// `corridor-dynamic`. See the [module docs](self).
#[derive(Debug, Clone)]
pub struct CorridorDynamic {
    cfg: DynamicConfig,
    layout: Vec<Vec<MovingObstacle>>,
    /// The obstacles of the current episode (layout, possibly shuffled), with phase offsets.
    obstacles: Vec<(MovingObstacle, f64)>,
    /// Level index of each obstacle.
    obstacle_level: Vec<usize>,
    pass_x: Vec<f64>,
    walls: Scene,
    /// Walls followed by every obstacle at the current time (for the camera).
    scene: Scene,
    /// One single-primitive scene per obstacle, for the relative sweeps.
    singles: Vec<Scene>,
    model: FirstOrderVelocity,
    camera: Camera,
    rng: KRng,
    time: f64,
    state: KinematicState,
    start: Vector3<f64>,
    goal: Vector3<f64>,
    prev_dist: [f64; 3],
    level: usize,
    steps: usize,
    live: bool,
    collided: bool,
    history: Vec<Option<usize>>,
    obs_space: Space,
    action_space: Space,
}

fn per_axis(p: &Vector3<f64>, g: &Vector3<f64>) -> [f64; 3] {
    [(p.x - g.x).abs(), (p.y - g.y).abs(), (p.z - g.z).abs()]
}

impl CorridorDynamic {
    /// The env with `config`.
    pub fn new(config: DynamicConfig) -> Result<Self, CorridorError> {
        config.validate()?;
        let b = &config.base;
        let c = &b.corridor;
        let (l, hw, h) = (c.length, 0.5 * c.width, c.height);
        let walls = Scene::from_primitives(vec![
            Plane::new(Point3::origin(), Vector3::z())?.into(),
            Plane::new(Point3::new(0.0, 0.0, h), -Vector3::z())?.into(),
            Plane::new(Point3::new(0.0, -hw, 0.0), Vector3::y())?.into(),
            Plane::new(Point3::new(0.0, hw, 0.0), -Vector3::y())?.into(),
            Plane::new(Point3::origin(), Vector3::x())?.into(),
            Plane::new(Point3::new(l, 0.0, 0.0), -Vector3::x())?.into(),
        ]);
        let model = FirstOrderVelocity::new(b.tau).ok_or(CorridorError::Config {
            what: "tau",
            requirement: "> 0",
            value: b.tau,
        })?;
        let camera = Camera::new(b.camera)?;
        let (w, hh) = (b.camera.width, b.camera.height);
        let depth_high = if b.camera.normalize {
            1.0
        } else {
            b.camera.max_range
        };
        let bad = |e: EnvError| CorridorError::Dataset(e.to_string());
        let image = BoxSpace::new(
            vec![0.0; 3 * w * hh],
            vec![depth_high; 3 * w * hh],
            vec![3, hh, w],
        )
        .map_err(bad)?;
        let mut low = vec![-b.speed; 3];
        let mut high = vec![b.speed; 3];
        for _ in 0..2 {
            low.extend([0.0; 3]);
            high.extend([c.length, c.width, c.height]);
        }
        let n = b.action_history * DISCRETE_ACTIONS;
        low.extend(std::iter::repeat_n(0.0, n));
        high.extend(std::iter::repeat_n(1.0, n));
        let vector = BoxSpace::from_bounds(low, high).map_err(bad)?;
        let layout = config.layout();
        let goal_x = layout.last().map_or(c.level_x(0), |lv| {
            lv.iter()
                .map(MovingObstacle::max_x)
                .fold(c.level_x(c.levels - 1), f64::max)
        }) + b.drone_radius;
        let goal = Vector3::new(goal_x, 0.0, 0.5 * c.height);
        let start = Vector3::from(b.start_min);
        let mut env = Self {
            layout,
            obstacles: vec![],
            obstacle_level: vec![],
            pass_x: vec![],
            scene: walls.clone(),
            walls,
            singles: vec![],
            model,
            camera,
            rng: KRng::seed_from_u64(0),
            time: 0.0,
            state: KinematicState {
                position: start,
                velocity: Vector3::zeros(),
            },
            start,
            goal,
            prev_dist: [0.0; 3],
            level: 0,
            steps: 0,
            live: false,
            collided: false,
            history: vec![None; b.action_history],
            obs_space: Space::Tuple(vec![Space::Box(image), Space::Box(vector)]),
            action_space: Space::Discrete(DISCRETE_ACTIONS),
            cfg: config,
        };
        let order: Vec<usize> = (0..c.levels).collect();
        let phases = vec![0.0; (config.cubes + config.discs) * c.levels];
        env.arrange(&order, &phases)?;
        Ok(env)
    }

    /// The thesis env (150 × 150 × 3 depth), training layout.
    pub fn paper() -> Self {
        Self::new(DynamicConfig::default()).expect("the default config is valid")
    }

    /// Places obstacle set `order[k]` of the layout at level `k`, with per-obstacle phase
    /// offsets (seconds).
    fn arrange(&mut self, order: &[usize], phases: &[f64]) -> Result<(), CorridorError> {
        let c = self.cfg.base.corridor;
        self.obstacles.clear();
        self.obstacle_level.clear();
        self.pass_x = vec![0.0; c.levels];
        let mut ph = phases.iter();
        for (k, &src) in order.iter().enumerate() {
            let dx = c.level_x(k) - c.level_x(src);
            let mut far = c.level_x(k);
            for o in &self.layout[src] {
                let mut o = *o;
                o.a.x += dx;
                o.b.x += dx;
                far = far.max(o.max_x());
                self.obstacles.push((o, ph.next().copied().unwrap_or(0.0)));
                self.obstacle_level.push(k);
            }
            self.pass_x[k] = far + self.cfg.base.drone_radius;
        }
        self.singles = self
            .obstacles
            .iter()
            .map(|(o, p)| o.primitive(*p).map(|q| Scene::from_primitives(vec![q])))
            .collect::<Result<_, _>>()?;
        self.place(0.0)
    }

    /// Moves every obstacle to episode time `t`.
    fn place(&mut self, t: f64) -> Result<(), CorridorError> {
        let mut prims: Vec<Primitive> = self.walls.primitives().to_vec();
        for (i, (o, p)) in self.obstacles.iter().enumerate() {
            let q = o.primitive(t + p)?;
            self.singles[i].set(0, q)?;
            prims.push(q);
        }
        if self.scene.len() == prims.len() {
            for (i, q) in prims.iter().enumerate().skip(self.walls.len()) {
                self.scene.set(i, *q)?;
            }
        } else {
            self.scene = Scene::from_primitives(prims);
        }
        self.time = t;
        Ok(())
    }

    /// The config.
    pub fn config(&self) -> &DynamicConfig {
        &self.cfg
    }

    /// The scene at the current time (walls, then obstacles).
    pub fn scene(&self) -> &Scene {
        &self.scene
    }

    /// The moving obstacles of this episode with their phase offsets (s).
    pub fn obstacles(&self) -> &[(MovingObstacle, f64)] {
        &self.obstacles
    }

    /// Episode time (s).
    pub fn time(&self) -> f64 {
        self.time
    }

    /// The drone's center.
    pub fn position(&self) -> Vector3<f64> {
        self.state.position
    }

    /// Levels passed so far.
    pub fn level(&self) -> usize {
        self.level
    }

    /// The `x` beyond which level `k` counts as passed.
    pub fn pass_x(&self, k: usize) -> Option<f64> {
        self.pass_x.get(k).copied()
    }

    fn levels_passed(&self, p: &Vector3<f64>) -> usize {
        self.pass_x.iter().take_while(|&&x| p.x > x).count()
    }

    fn render(&mut self, out: &mut [f32]) -> Result<(), CorridorError> {
        self.camera.set_pose(
            Point3::from(self.state.position),
            UnitQuaternion::identity(),
        )?;
        self.camera.render_into(&self.scene, out)?;
        Ok(())
    }

    fn vector_into(&self, tail: &mut [f32]) {
        let b = &self.cfg.base;
        let c = &b.corridor;
        let v = self.state.velocity;
        let d = per_axis(&self.state.position, &self.goal);
        let hi = [c.length, c.width, c.height];
        for i in 0..3 {
            tail[i] = v[i].clamp(-b.speed, b.speed) as f32;
            tail[3 + i] = d[i].clamp(0.0, hi[i]) as f32;
            tail[6 + i] = self.prev_dist[i].clamp(0.0, hi[i]) as f32;
        }
        for (slot, a) in self.history.iter().enumerate() {
            if let Some(a) = a {
                tail[9 + slot * DISCRETE_ACTIONS + a] = 1.0;
            }
        }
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

    fn do_reset(&mut self, seed: Option<u64>) -> Result<(Vec<f32>, Info), CorridorError> {
        if let Some(seed) = seed {
            self.rng = SeedStream::new(seed).rng("corridor-dynamic");
        }
        let levels = self.cfg.base.corridor.levels;
        let mut order: Vec<usize> = (0..levels).collect();
        if self.cfg.shuffle {
            for i in (1..levels).rev() {
                let j = self.rng.random_range(0..=i);
                order.swap(i, j);
            }
        }
        let n = (self.cfg.cubes + self.cfg.discs) * levels;
        let period = 2.0 * self.cfg.leg_time;
        let phases: Vec<f64> = (0..n).map(|_| self.rng.random_range(0.0..period)).collect();
        self.arrange(&order, &phases)?;
        let (lo, hi) = (self.cfg.base.start_min, self.cfg.base.start_max);
        let mut p = Vector3::zeros();
        for i in 0..3 {
            p[i] = if hi[i] > lo[i] {
                self.rng.random_range(lo[i]..=hi[i])
            } else {
                lo[i]
            };
        }
        self.state = KinematicState {
            position: p,
            velocity: Vector3::zeros(),
        };
        self.start = p;
        self.prev_dist = per_axis(&p, &self.goal);
        self.level = 0;
        self.steps = 0;
        self.live = true;
        self.collided = false;
        self.history.iter_mut().for_each(|h| *h = None);
        let hw = self.camera.pixel_count();
        let mut obs = vec![0.0f32; self.obs_space.flat_dim()];
        self.render(&mut obs[..hw])?;
        let (first, rest) = obs.split_at_mut(hw);
        rest[..hw].copy_from_slice(first);
        rest[hw..2 * hw].copy_from_slice(first);
        self.vector_into(&mut obs[3 * hw..]);
        Ok((obs, self.info(false)))
    }

    fn do_step(&mut self, action: usize) -> Result<Step<Vec<f32>>, CorridorError> {
        let b = self.cfg.base;
        let s = b.speed;
        let cmd = match action {
            0 => Vector3::new(s, 0.0, 0.0),
            1 => Vector3::new(0.0, s, 0.0),
            2 => Vector3::new(0.0, -s, 0.0),
            3 => Vector3::new(0.0, 0.0, s),
            4 => Vector3::new(0.0, 0.0, -s),
            _ => Vector3::zeros(),
        };
        let hw = self.camera.pixel_count();
        let mut obs = vec![0.0f32; self.obs_space.flat_dim()];
        // Frame 0: the start of the action.
        self.render(&mut obs[..hw])?;
        let p_prev = self.state.position;
        let h = b.agent_dt / b.substeps as f64;
        let r = b.drone_radius;
        let mid = b.substeps / 2;
        let mut collided = false;
        let mut mid_done = false;
        let t0 = self.time;
        for k in 0..b.substeps {
            if k == mid && mid > 0 {
                self.render(&mut obs[hw..2 * hw])?;
                mid_done = true;
            }
            let next = self.model.advance(&self.state, &cmd, h);
            let (p0, p1) = (self.state.position, next.position);
            let t_a = t0 + k as f64 * h;
            let t_b = t0 + (k + 1) as f64 * h;
            // Earliest contact along this sub-step, as a fraction of it.
            let mut first: Option<f64> = self
                .walls
                .sweep_sphere(&Point3::from(p0), &Point3::from(p1), r)?
                .map(|hit| hit.fraction);
            for (i, (o, ph)) in self.obstacles.iter().enumerate() {
                let shift = o.center(t_b + ph) - o.center(t_a + ph);
                // Relative motion in the obstacle's frame; singles[i] holds it at t_a.
                let rel_end = p1 - shift;
                if let Some(hit) =
                    self.singles[i].sweep_sphere(&Point3::from(p0), &Point3::from(rel_end), r)?
                {
                    first = Some(first.map_or(hit.fraction, |f| f.min(hit.fraction)));
                }
            }
            if let Some(f) = first {
                let p = p0 + (p1 - p0) * f;
                self.state = KinematicState {
                    position: p,
                    velocity: Vector3::zeros(),
                };
                self.place(t_a + f * h)?;
                collided = true;
                break;
            }
            self.state = next;
            self.place(t_b)?;
        }
        if !mid_done {
            // One sub-step, or a collision before the middle: the frame at the stop.
            self.render(&mut obs[hw..2 * hw])?;
        }
        self.render(&mut obs[2 * hw..3 * hw])?;
        self.steps += 1;
        if !self.history.is_empty() {
            self.history.rotate_right(1);
            self.history[0] = Some(action);
        }
        let p = self.state.position;
        let passed = self.levels_passed(&p);
        let new_levels = passed.saturating_sub(self.level);
        self.level = self.level.max(passed);
        let rw = b.rewards;
        let goal = self.level >= b.corridor.levels;
        let at_limit = self.steps >= b.max_steps;
        let (reward, terminated) = if collided {
            self.collided = true;
            (rw.collision, true)
        } else if goal {
            (rw.goal, true)
        } else if at_limit && b.time_limit == TimeLimitRule::Terminal {
            (rw.time_limit, true)
        } else {
            let d_prev = (p_prev - self.goal).norm();
            let d_cur = (p - self.goal).norm();
            let d_pos = (p - p_prev).norm();
            let hover = if action == HOVER {
                rw.hover_discrete
            } else {
                0.0
            };
            (
                (d_prev - d_cur) - d_pos + rw.level_up * new_levels as f64 + hover,
                false,
            )
        };
        let truncated = !terminated && at_limit;
        self.live = !terminated && !truncated;
        self.vector_into(&mut obs[3 * hw..]);
        self.prev_dist = per_axis(&p, &self.goal);
        Ok(Step {
            obs,
            reward,
            terminated,
            truncated,
            info: self.info(goal && !collided),
        })
    }
}

impl kestrel_core::Env for CorridorDynamic {
    type Obs = Vec<f32>;
    type Action = usize;

    fn observation_space(&self) -> &Space {
        &self.obs_space
    }

    fn action_space(&self) -> &Space {
        &self.action_space
    }

    fn reset(&mut self, seed: Option<u64>) -> Result<(Vec<f32>, Info), EnvError> {
        Ok(self.do_reset(seed)?)
    }

    fn step(&mut self, action: &usize) -> Result<Step<Vec<f32>>, EnvError> {
        if !self.live {
            return Err(EnvError::NeedsReset);
        }
        if *action >= DISCRETE_ACTIONS {
            return Err(EnvError::InvalidDiscreteAction {
                action: *action,
                n: DISCRETE_ACTIONS,
            });
        }
        Ok(self.do_step(*action)?)
    }
}
