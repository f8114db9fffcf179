//! `tracking`: DQN navigation and active tracking (docs/papers.md §5), as [`Tracking`], with the
//! simulated detector that replaces YOLO ([`Detector`]).
//!
//! ## World (ours where the paper gives no number)
//!
//! A 60 × 60 m arena (walls at `x, y = ±30`) with 10 static obstacles (boxes and vertical
//! cylinders, seeded at reset, none within 6 m of the start). One ground target, a
//! 1.0 × 1.0 × 1.7 m box, walks between random waypoints at a speed drawn per leg from
//! `U[0.5, 1.5]` m/s; a waypoint whose straight path would cross an obstacle is redrawn.
//!
//! ## Drone
//!
//! Flies at a fixed altitude of 3 m as a unicycle with forward speed `v` and yaw rate `ω`:
//! `ψ += ω Δt`, `p += v (cos ψ, sin ψ) Δt`, agent step `Δt` = [`AGENT_DT`] = 0.5 s, the move swept
//! exactly against the obstacles with a 0.3 m sphere.
//!
//! - [`Tracking`] (discrete): `0` forward (`v` = [`FORWARD_SPEED`] = 1.5 m/s), `1` turn left,
//!   `2` turn right (`ω = ±`[`TURN_RATE`] = 45°/s, in place), `3` hover.
//! - [`TrackingContinuous`] (`tracking-continuous`, for DDPG and SAC): `a ∈ [-1, 1]²` mapped
//!   affinely onto the same limits, `v = FORWARD_SPEED · (a₀ + 1) / 2 ∈ [0, 1.5]` m/s (`a₀ = -1`
//!   hovers, `a₀ = 1` is the discrete forward) and `ω = TURN_RATE · a₁ ∈ [-45, 45]`°/s (`a₁ = ±1`
//!   are the discrete turns). Flying and turning at once follows the arc in 5 straight segments
//!   (`ψ` advanced before each); a pure move or pure turn is one segment, as in the discrete env.
//!   Everything else (world, detector, observation, reward, success) is the same code.
//!
//! ## Detector
//!
//! A forward camera pitched 30° down, 640 × 480 px, 90° horizontal FOV. The target's box is
//! projected into the image (its 8 corners, clipped to the image); it is visible if the box's
//! center is in front of the camera, the clipped box is non-empty, and the line of sight from the
//! camera to the box center is free. A visible target is missed with probability 0.1; otherwise
//! each box edge gets Gaussian noise with σ = 4 px. The detected box's bottom-center pixel is cast
//! back onto the ground plane, giving the target's relative ground position (the paper's
//! coordinate transformation). [`DetectorStats`] accumulates IoU against the true box and AP@0.5.
//!
//! ## State (17 values)
//!
//! Position `(x, y)/30`, velocity `(v_x, v_y)/1.5`, yaw `(sin ψ, cos ψ)`, the detected relative
//! target position in the body frame `(forward, left)/30` (zeros when not detected), the
//! detection flag, and 8 horizontal rays over the full circle (10 m, normalized).
//!
//! ## Reward
//!
//! `d_prev − d_cur` (true distance to the target, the approach reward), `+1` when the target is
//! detected at a true distance within 3–8 m (the holding bonus), `−100` on a collision
//! (terminal). The episode is truncated after 60 s (120 steps); success is no collision and the
//! target held (detected within 3–8 m) on at least half of the steps (ours).
//!
//! ## Info
//!
//! `collision`, `distance` (true ground distance to the target), `detected`, `held_steps`,
//! `path_length` (metres flown this episode) and `success`.

use kestrel_core::{BoxSpace, EnvError, Info, KRng, SeedStream, Space, Step};
use kestrel_raycast::{Aabb, Cylinder, Plane, Primitive, Ray, RayFan, Scene};
use nalgebra::{Point3, Vector3};
use rand::{Rng, SeedableRng};
use rand_distr::{Distribution, Normal};

use crate::error::CorridorError;

/// Agent step Δt (s).
pub const AGENT_DT: f64 = 0.5;
/// Forward speed of the discrete action `0` and of the continuous `a₀ = 1` (m/s).
pub const FORWARD_SPEED: f64 = 1.5;
/// Yaw rate of the discrete turns and of the continuous `a₁ = ±1` (rad/s, 45°/s).
pub const TURN_RATE: f64 = std::f64::consts::FRAC_PI_4;
/// Steps of an episode that is not cut short by a collision (60 s).
pub const EPISODE_STEPS: usize = 120;
/// Length of the observation vector.
pub const TRACKING_OBS_DIM: usize = 17;
/// Straight segments an arc (flying and turning at once) is cut into.
const ARC_SEGMENTS: usize = 5;

/// An image-space box `[u0, v0, u1, v1]` (pixels, `u0 < u1`, `v0 < v1`).
pub type PixelBox = [f64; 4];

/// Intersection over union of two boxes.
pub fn iou(a: &PixelBox, b: &PixelBox) -> f64 {
    let iw = (a[2].min(b[2]) - a[0].max(b[0])).max(0.0);
    let ih = (a[3].min(b[3]) - a[1].max(b[1])).max(0.0);
    let inter = iw * ih;
    let area = |x: &PixelBox| (x[2] - x[0]).max(0.0) * (x[3] - x[1]).max(0.0);
    let union = area(a) + area(b) - inter;
    if union > 0.0 { inter / union } else { 0.0 }
}

/// Detection quality against ground truth.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct DetectorStats {
    /// Frames in which the target was truly visible.
    pub visible: usize,
    /// Detections reported (every detection is of a visible target).
    pub detections: usize,
    /// Detections with IoU ≥ 0.5.
    pub true_positives: usize,
    /// Sum of the IoUs of all detections.
    pub iou_sum: f64,
}

impl DetectorStats {
    /// Mean IoU of the detections (0 with none).
    pub fn mean_iou(&self) -> f64 {
        if self.detections == 0 {
            0.0
        } else {
            self.iou_sum / self.detections as f64
        }
    }

    /// AP@0.5 for this single-class, single-object detector with one confidence level: the
    /// precision-recall curve has one point, so AP = precision × recall.
    pub fn ap50(&self) -> f64 {
        if self.detections == 0 || self.visible == 0 {
            return 0.0;
        }
        let precision = self.true_positives as f64 / self.detections as f64;
        let recall = self.true_positives as f64 / self.visible as f64;
        precision * recall
    }
}

/// The simulated detector: a pinhole camera with a pose, pixel noise and misses.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Detector {
    /// Image width (px).
    pub width: f64,
    /// Image height (px).
    pub height: f64,
    /// Focal length (px).
    pub focal: f64,
    /// Camera pitch below the horizon (rad).
    pub pitch_down: f64,
    /// Pixel noise σ (paper: 4 px).
    pub sigma_px: f64,
    /// Miss probability (paper: 0.1).
    pub miss: f64,
}

impl Default for Detector {
    fn default() -> Self {
        Self {
            width: 640.0,
            height: 480.0,
            focal: 320.0, // 90° horizontal FOV
            pitch_down: 30f64.to_radians(),
            sigma_px: 4.0,
            miss: 0.1,
        }
    }
}

impl Detector {
    /// Camera axes in the world for a drone with heading `yaw`: (forward, left, up).
    fn axes(&self, yaw: f64) -> (Vector3<f64>, Vector3<f64>, Vector3<f64>) {
        let (s, c) = yaw.sin_cos();
        let (sp, cp) = self.pitch_down.sin_cos();
        let heading = Vector3::new(c, s, 0.0);
        let left = Vector3::new(-s, c, 0.0);
        let fwd = heading * cp - Vector3::z() * sp;
        let up = heading * sp + Vector3::z() * cp;
        (fwd, left, up)
    }

    /// Pixel of world point `p` seen from `cam` with heading `yaw`, or `None` behind the camera.
    pub fn project(&self, cam: &Vector3<f64>, yaw: f64, p: &Vector3<f64>) -> Option<[f64; 2]> {
        let (f, l, u) = self.axes(yaw);
        let d = p - cam;
        let z = d.dot(&f);
        if z <= 1e-6 {
            return None;
        }
        Some([
            0.5 * self.width - self.focal * d.dot(&l) / z,
            0.5 * self.height - self.focal * d.dot(&u) / z,
        ])
    }

    /// The ground point (`z = 0`) seen through pixel `(u, v)`, or `None` above the horizon.
    pub fn ground_point(&self, cam: &Vector3<f64>, yaw: f64, px: [f64; 2]) -> Option<Vector3<f64>> {
        let (f, l, u) = self.axes(yaw);
        let dir = f * self.focal - l * (px[0] - 0.5 * self.width) - u * (px[1] - 0.5 * self.height);
        if dir.z >= -1e-9 {
            return None;
        }
        let t = -cam.z / dir.z;
        Some(cam + dir * t)
    }

    /// The true image box of `target` (clipped to the image), or `None` if not in view.
    pub fn true_box(&self, cam: &Vector3<f64>, yaw: f64, target: &Aabb) -> Option<PixelBox> {
        let (mn, mx) = (target.min(), target.max());
        let mut b = [
            f64::INFINITY,
            f64::INFINITY,
            f64::NEG_INFINITY,
            f64::NEG_INFINITY,
        ];
        for i in 0..8 {
            let p = Vector3::new(
                if i & 1 == 0 { mn.x } else { mx.x },
                if i & 2 == 0 { mn.y } else { mx.y },
                if i & 4 == 0 { mn.z } else { mx.z },
            );
            let q = self.project(cam, yaw, &p)?;
            b[0] = b[0].min(q[0]);
            b[1] = b[1].min(q[1]);
            b[2] = b[2].max(q[0]);
            b[3] = b[3].max(q[1]);
        }
        let c = [
            b[0].max(0.0),
            b[1].max(0.0),
            b[2].min(self.width),
            b[3].min(self.height),
        ];
        (c[2] - c[0] > 1.0 && c[3] - c[1] > 1.0).then_some(c)
    }
}

/// `tracking`. See the [module docs](self).
#[derive(Debug, Clone)]
pub struct Tracking {
    detector: Detector,
    scene: Scene,
    fan: RayFan,
    rng: KRng,
    pos: Vector3<f64>,
    vel: Vector3<f64>,
    yaw: f64,
    target: Vector3<f64>,
    waypoint: Vector3<f64>,
    target_speed: f64,
    steps: usize,
    held: usize,
    path_length: f64,
    live: bool,
    collided: bool,
    stats: DetectorStats,
    detection: Option<(PixelBox, Vector3<f64>)>,
    obs_space: Space,
    action_space: Space,
}

const HALF: f64 = 30.0;
const ALT: f64 = 3.0;
const DT: f64 = AGENT_DT;
const MAX_STEPS: usize = EPISODE_STEPS;
const RADIUS: f64 = 0.3;
const SPEED: f64 = FORWARD_SPEED;
const TURN: f64 = TURN_RATE;
const TARGET_HALF: [f64; 3] = [0.5, 0.5, 0.85];

impl Tracking {
    /// The env with the paper's detector (σ = 4 px, 10 % misses).
    pub fn new(detector: Detector) -> Result<Self, CorridorError> {
        let ok = detector.miss.is_finite()
            && (0.0..=1.0).contains(&detector.miss)
            && detector.sigma_px.is_finite()
            && detector.sigma_px >= 0.0
            && detector.focal.is_finite()
            && detector.focal > 0.0
            && detector.width >= 1.0
            && detector.height >= 1.0
            && detector.pitch_down.is_finite();
        if !ok {
            return Err(CorridorError::Config {
                what: "detector",
                requirement: "miss in [0, 1], sigma >= 0, focal > 0, image >= 1 px, finite pitch",
                value: detector.miss,
            });
        }
        let mut low = vec![-1.0; 6];
        let mut high = vec![1.0; 6];
        low.extend([-1.0, -1.0, 0.0]);
        high.extend([1.0, 1.0, 1.0]);
        low.extend([0.0; 8]);
        high.extend([1.0; 8]);
        let bad = |e: EnvError| CorridorError::Dataset(e.to_string());
        Ok(Self {
            detector,
            scene: Scene::new(),
            fan: RayFan::new(8, std::f64::consts::TAU, 10.0, true)?,
            rng: KRng::seed_from_u64(0),
            pos: Vector3::new(0.0, 0.0, ALT),
            vel: Vector3::zeros(),
            yaw: 0.0,
            target: Vector3::new(5.0, 0.0, TARGET_HALF[2]),
            waypoint: Vector3::new(5.0, 0.0, TARGET_HALF[2]),
            target_speed: 1.0,
            steps: 0,
            held: 0,
            path_length: 0.0,
            live: false,
            collided: false,
            stats: DetectorStats::default(),
            detection: None,
            obs_space: Space::Box(BoxSpace::from_bounds(low, high).map_err(bad)?),
            action_space: Space::Discrete(4),
        })
    }

    /// The paper env.
    pub fn paper() -> Self {
        Self::new(Detector::default()).expect("the default detector is valid")
    }

    /// Detector quality accumulated since the env was made.
    pub fn detector_stats(&self) -> DetectorStats {
        self.stats
    }

    /// The scene (walls and obstacles).
    pub fn scene(&self) -> &Scene {
        &self.scene
    }

    /// Drone position.
    pub fn position(&self) -> Vector3<f64> {
        self.pos
    }

    /// Drone heading (rad).
    pub fn yaw(&self) -> f64 {
        self.yaw
    }

    /// True target position (center of its box).
    pub fn target(&self) -> Vector3<f64> {
        self.target
    }

    /// Metres flown since the last reset.
    pub fn path_length(&self) -> f64 {
        self.path_length
    }

    /// The last detection: image box and estimated ground position.
    pub fn detection(&self) -> Option<(PixelBox, Vector3<f64>)> {
        self.detection
    }

    fn target_box(&self) -> Result<Aabb, CorridorError> {
        Ok(Aabb::from_center(
            Point3::from(self.target),
            Vector3::from(TARGET_HALF),
        )?)
    }

    fn new_waypoint(&mut self) {
        for _ in 0..20 {
            let w = Vector3::new(
                self.rng.random_range(-25.0..25.0),
                self.rng.random_range(-25.0..25.0),
                TARGET_HALF[2],
            );
            let blocked = self
                .scene
                .sweep_sphere(&Point3::from(self.target), &Point3::from(w), 0.8)
                .ok()
                .flatten()
                .is_some();
            if !blocked {
                self.waypoint = w;
                self.target_speed = self.rng.random_range(0.5..=1.5);
                return;
            }
        }
        self.waypoint = self.target;
    }

    fn move_target(&mut self) {
        let mut left = self.target_speed * DT;
        for _ in 0..4 {
            let d = self.waypoint - self.target;
            let n = d.norm();
            if n > left {
                self.target += d * (left / n);
                return;
            }
            self.target = self.waypoint;
            left -= n;
            self.new_waypoint();
        }
    }

    fn detect(&mut self) -> Result<(), CorridorError> {
        self.detection = None;
        let tb = self.target_box()?;
        let Some(truth) = self.detector.true_box(&self.pos, self.yaw, &tb) else {
            return Ok(());
        };
        // Line of sight to the target's center.
        let to = self.target - self.pos;
        let dist = to.norm();
        let ray = Ray::new(Point3::from(self.pos), to)?;
        if self.scene.cast_ray_t(&ray, dist).is_some() {
            return Ok(());
        }
        self.stats.visible += 1;
        if self.rng.random::<f64>() < self.detector.miss {
            return Ok(());
        }
        let noise = Normal::new(0.0, self.detector.sigma_px.max(1e-12))
            .map_err(|e| CorridorError::Dataset(e.to_string()))?;
        let mut b = truth;
        for v in &mut b {
            *v += noise.sample(&mut self.rng);
        }
        if b[2] < b[0] {
            b.swap(0, 2);
        }
        if b[3] < b[1] {
            b.swap(1, 3);
        }
        let i = iou(&b, &truth);
        self.stats.detections += 1;
        self.stats.iou_sum += i;
        if i >= 0.5 {
            self.stats.true_positives += 1;
        }
        if let Some(g) =
            self.detector
                .ground_point(&self.pos, self.yaw, [0.5 * (b[0] + b[2]), b[3]])
        {
            self.detection = Some((b, g));
        }
        Ok(())
    }

    fn observe(&self) -> Result<Vec<f32>, CorridorError> {
        let mut o = vec![0.0f32; 17];
        o[0] = (self.pos.x / HALF).clamp(-1.0, 1.0) as f32;
        o[1] = (self.pos.y / HALF).clamp(-1.0, 1.0) as f32;
        o[2] = (self.vel.x / SPEED).clamp(-1.0, 1.0) as f32;
        o[3] = (self.vel.y / SPEED).clamp(-1.0, 1.0) as f32;
        o[4] = self.yaw.sin() as f32;
        o[5] = self.yaw.cos() as f32;
        if let Some((_, g)) = self.detection {
            let d = g - self.pos;
            let (s, c) = self.yaw.sin_cos();
            o[6] = ((c * d.x + s * d.y) / HALF).clamp(-1.0, 1.0) as f32;
            o[7] = ((-s * d.x + c * d.y) / HALF).clamp(-1.0, 1.0) as f32;
            o[8] = 1.0;
        }
        self.fan.cast_into(
            &self.scene,
            &Point3::from(self.pos),
            self.yaw,
            &mut o[9..17],
        )?;
        Ok(o)
    }

    fn ground_distance(&self) -> f64 {
        let d = self.target - self.pos;
        (d.x * d.x + d.y * d.y).sqrt()
    }

    fn do_reset(&mut self, seed: Option<u64>) -> Result<(Vec<f32>, Info), CorridorError> {
        if let Some(seed) = seed {
            self.rng = SeedStream::new(seed).rng("tracking");
        }
        let mut prims: Vec<Primitive> = vec![
            Plane::new(Point3::origin(), Vector3::z())?.into(),
            Plane::new(Point3::new(-HALF, 0.0, 0.0), Vector3::x())?.into(),
            Plane::new(Point3::new(HALF, 0.0, 0.0), -Vector3::x())?.into(),
            Plane::new(Point3::new(0.0, -HALF, 0.0), Vector3::y())?.into(),
            Plane::new(Point3::new(0.0, HALF, 0.0), -Vector3::y())?.into(),
        ];
        let mut placed = 0;
        while placed < 10 {
            let c = Vector3::new(
                self.rng.random_range(-26.0..26.0),
                self.rng.random_range(-26.0..26.0),
                0.0,
            );
            let size = self.rng.random_range(0.5..2.0);
            let is_box = self.rng.random::<bool>();
            // Keep the start (drone at x = -5, target at 0) clear.
            if (c - Vector3::new(-2.5, 0.0, 0.0)).norm() < 6.0 + size {
                continue;
            }
            prims.push(if is_box {
                Aabb::new(
                    Point3::new(c.x - size, c.y - size, 0.0),
                    Point3::new(c.x + size, c.y + size, 6.0),
                )?
                .into()
            } else {
                Cylinder::new(Point3::new(c.x, c.y, 0.0), Point3::new(c.x, c.y, 6.0), size)?.into()
            });
            placed += 1;
        }
        self.scene = Scene::from_primitives(prims);
        self.target = Vector3::new(0.0, 0.0, TARGET_HALF[2]);
        self.new_waypoint();
        self.pos = Vector3::new(-5.0, 0.0, ALT);
        self.vel = Vector3::zeros();
        self.yaw = 0.0;
        self.steps = 0;
        self.held = 0;
        self.path_length = 0.0;
        self.live = true;
        self.collided = false;
        self.detect()?;
        Ok((self.observe()?, self.info(false)))
    }

    fn info(&self, success: bool) -> Info {
        let mut info = Info::new();
        info.insert_flag("collision", self.collided);
        info.insert("distance", self.ground_distance());
        info.insert_flag("detected", self.detection.is_some());
        info.insert("held_steps", self.held as f64);
        info.insert("path_length", self.path_length);
        info.insert_flag(Info::SUCCESS, success);
        info
    }

    /// Moves the drone for one agent step with forward speed `speed` (m/s) and yaw rate `rate`
    /// (rad/s): one straight segment unless both are non-zero, then [`ARC_SEGMENTS`], each
    /// turning first and then swept against the scene. A hit stops the drone where it touched.
    fn fly(&mut self, speed: f64, rate: f64) -> Result<(), CorridorError> {
        let segments = if speed != 0.0 && rate != 0.0 {
            ARC_SEGMENTS
        } else {
            1
        };
        let h = DT / segments as f64;
        for _ in 0..segments {
            self.yaw = (self.yaw + rate * h).rem_euclid(std::f64::consts::TAU);
            self.vel = Vector3::new(self.yaw.cos(), self.yaw.sin(), 0.0) * speed;
            let start = self.pos;
            let end = self.pos + self.vel * h;
            if let Some(hit) =
                self.scene
                    .sweep_sphere(&Point3::from(self.pos), &Point3::from(end), RADIUS)?
            {
                self.pos = hit.center.coords;
                self.vel = Vector3::zeros();
                self.collided = true;
            } else {
                self.pos = end;
            }
            self.path_length += (self.pos - start).norm();
            if self.collided {
                break;
            }
        }
        Ok(())
    }

    /// The discrete action's (speed, yaw rate).
    fn discrete_command(action: usize) -> (f64, f64) {
        match action {
            0 => (SPEED, 0.0),
            1 => (0.0, TURN),
            2 => (0.0, -TURN),
            _ => (0.0, 0.0),
        }
    }

    /// One agent step with forward speed `speed` (m/s) and yaw rate `rate` (rad/s), shared by
    /// both action interfaces.
    fn do_step(&mut self, speed: f64, rate: f64) -> Result<Step<Vec<f32>>, CorridorError> {
        let d_prev = self.ground_distance();
        self.fly(speed, rate)?;
        self.move_target();
        self.detect()?;
        self.steps += 1;
        let d = self.ground_distance();
        let holding = self.detection.is_some() && (3.0..=8.0).contains(&d);
        if holding {
            self.held += 1;
        }
        let (reward, terminated) = if self.collided {
            (-100.0, true)
        } else {
            ((d_prev - d) + if holding { 1.0 } else { 0.0 }, false)
        };
        let truncated = !terminated && self.steps >= MAX_STEPS;
        self.live = !(terminated || truncated);
        let success = truncated && 2 * self.held >= MAX_STEPS;
        Ok(Step {
            obs: self.observe()?,
            reward,
            terminated,
            truncated,
            info: self.info(success),
        })
    }
}

impl kestrel_core::Env for Tracking {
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
        if *action >= 4 {
            return Err(EnvError::InvalidDiscreteAction {
                action: *action,
                n: 4,
            });
        }
        let (speed, rate) = Self::discrete_command(*action);
        Ok(self.do_step(speed, rate)?)
    }
}

/// `tracking-continuous`: [`Tracking`] with the action `[forward speed, yaw rate] ∈ [-1, 1]²`
/// for DDPG and SAC, mapped by [`TrackingContinuous::command`] onto the discrete env's limits.
/// The world, detector, observation, reward and success are [`Tracking`]'s own code. See the
/// [module docs](self).
#[derive(Debug, Clone)]
pub struct TrackingContinuous {
    world: Tracking,
    action_space: Space,
}

impl TrackingContinuous {
    /// The env with `detector`.
    pub fn new(detector: Detector) -> Result<Self, CorridorError> {
        let bad = |e: EnvError| CorridorError::Dataset(e.to_string());
        Ok(Self {
            world: Tracking::new(detector)?,
            action_space: Space::Box(
                BoxSpace::from_bounds(vec![-1.0, -1.0], vec![1.0, 1.0]).map_err(bad)?,
            ),
        })
    }

    /// The paper env (σ = 4 px, 10 % misses).
    pub fn paper() -> Self {
        Self::new(Detector::default()).expect("the default detector is valid")
    }

    /// The shared world, for its accessors (position, yaw, target, detection, statistics).
    pub fn world(&self) -> &Tracking {
        &self.world
    }

    /// Forward speed (m/s) and yaw rate (rad/s) of the action `a` (taken as in `[-1, 1]²`):
    /// `v = FORWARD_SPEED · (a₀ + 1) / 2`, `ω = TURN_RATE · a₁`.
    pub fn command(a: [f32; 2]) -> (f64, f64) {
        (
            FORWARD_SPEED * 0.5 * (f64::from(a[0]) + 1.0),
            TURN_RATE * f64::from(a[1]),
        )
    }
}

impl kestrel_core::Env for TrackingContinuous {
    type Obs = Vec<f32>;
    type Action = Vec<f32>;

    fn observation_space(&self) -> &Space {
        &self.world.obs_space
    }

    fn action_space(&self) -> &Space {
        &self.action_space
    }

    fn reset(&mut self, seed: Option<u64>) -> Result<(Vec<f32>, Info), EnvError> {
        Ok(self.world.do_reset(seed)?)
    }

    fn step(&mut self, action: &Vec<f32>) -> Result<Step<Vec<f32>>, EnvError> {
        if !self.world.live {
            return Err(EnvError::NeedsReset);
        }
        self.action_space.check_flat(action)?;
        let (speed, rate) = Self::command([action[0], action[1]]);
        Ok(self.world.do_step(speed, rate)?)
    }
}
