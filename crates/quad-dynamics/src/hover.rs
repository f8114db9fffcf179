//! `quad-hover-crazyflie`: bring a Crazyflie 2.x from a random state to a hover at a set
//! point, in the spirit of the "learning to fly in seconds" setups (Eschmann et al. 2023):
//! normalized RPM actions at 100 Hz, a motor lag, randomized initial states, a shaped
//! reward and early termination. All values are ours unless marked.
//!
//! - Observation (22): position error `p − p*` (3), rotation matrix `R` row-major (9),
//!   velocity (3, world), body rates (3), previous action (4).
//! - Action: four rotor speeds `[-1, 1]^4 → [0, ω_max]` (RPM).
//! - Reward: `r = 1 − (w_p‖p − p*‖² + w_q(1 − q_w²) + w_v‖v‖² + w_ω‖ω‖² + w_a‖a − a_hover‖²)
//!   − w_l‖p − p*‖ + b·exp(−(‖p − p*‖/σ)²)` (`w_l` = [`HoverConfig::position_linear`], `b` =
//!   [`HoverConfig::precision_bonus`], both 0 by default);
//!   termination (position error above 1.5 m, altitude below 0, body z pointing down, or
//!   body rates above 35 rad/s) gives `crash_reward`.
//! - Episodes last 5 s (500 physics steps). The agent decides every
//!   [`HoverConfig::action_repeat`] physics steps (default 1: at 100 Hz); the reward is taken
//!   at the end of each decision. At the end, `info` holds [`Info::SUCCESS`] (no
//!   termination and `‖p − p*‖ < 0.1` m through the last second) and `tracking_error`.

use kestrel_core::{BoxSpace, Env, EnvError, Info, KRng, Space, Step, seed::rng_from_seed};
use nalgebra::{UnitQuaternion, Vector3};
use rand::Rng;
use serde::{Deserialize, Serialize};

use crate::dynamics::{CommandPolicy, QuadSim, QuadState, SimConfig};
use crate::error::QuadError;
use crate::params::QuadParams;
use crate::target::{CRASHED, DIVERGED, TRACKING_ERROR, normalize_rotor_speeds, rotor_command};

/// Configuration of `quad-hover-crazyflie` (all values ours).
///
/// Every field has a default, so a TOML file needs only the fields it changes:
///
/// ```
/// # use kestrel_quad::hover::HoverConfig;
/// let c: HoverConfig = toml::from_str("weights = [5.0, 0.5, 0.05, 0.005, 0.05]").unwrap();
/// assert_eq!(c.weights[0], 5.0);
/// assert_eq!(c.dt, HoverConfig::default().dt);
/// ```
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
#[non_exhaustive]
pub struct HoverConfig {
    /// The drone. Default [`QuadParams::crazyflie2`] with a 0.02 s motor lag.
    pub params: QuadParams,
    /// Physics step (s). Default 0.01.
    pub dt: f64,
    /// Physics steps each action is held for (the agent's step is `action_repeat · dt`).
    /// Default 1. Termination and the success window are checked at every physics step.
    pub action_repeat: usize,
    /// Episode length (s). Default 5.
    pub episode_seconds: f64,
    /// Hover set point (m). Default (0, 0, 1).
    pub target: [f64; 3],
    /// Initial position error, uniform per axis in ±this (m). Default 0.5.
    pub init_position: f64,
    /// Initial velocity, uniform per axis in ±this (m/s). Default 0.5.
    pub init_velocity: f64,
    /// Initial roll and pitch, uniform in ±this (rad). Default 30°.
    pub init_tilt: f64,
    /// Initial yaw, uniform in ±this (rad). Default π.
    pub init_yaw: f64,
    /// Initial body rates, uniform per axis in ±this (rad/s). Default 1.
    pub init_rates: f64,
    /// Terminate when the position error exceeds this (m). Default 1.5.
    pub max_position_error: f64,
    /// Terminate when the body-rate norm exceeds this (rad/s). Default 35.
    pub max_body_rate: f64,
    /// Reward of a terminating step. Default −10.
    pub crash_reward: f64,
    /// Weights `(w_p, w_q, w_v, w_ω, w_a)` of the cost. Default (1, 0.5, 0.05, 0.005, 0.05).
    pub weights: [f64; 5],
    /// Weight `w_l` of a linear distance cost `w_l‖p − p*‖` (per step and metre). Default 0.
    ///
    /// The squared term's pull `2 w_p d` vanishes at the set point: at 0.1 m it is a fifth
    /// of its pull at 0.5 m, and the cost of hovering 0.1 m off is 0.01 per step. The linear
    /// term pulls with `w_l` at every distance, so it asks for the precision of the success
    /// radius while staying moderate far out: `w_l` = 1 costs 0.87 per step at the farthest
    /// start (0.87 m), where `w_p` = 10 costs 7.5, enough that ending the episode early
    /// paid in tuning.
    pub position_linear: f64,
    /// Weight `b` of a bounded precision bonus `b·exp(−(d/σ)²)` added to the reward, with
    /// `σ` = [`HoverConfig::precision_scale`]. Default 0 (ours): it rewards being inside a
    /// radius of the order of `σ` — the success radius — where the linear and squared costs
    /// differ by hundredths between 0.05 and 0.15 m.
    pub precision_bonus: f64,
    /// `σ` of the precision bonus (m). Default 0.1.
    pub precision_scale: f64,
    /// Success radius (m). Default 0.1.
    pub success_radius: f64,
    /// Success window at the end of the episode (s). Default 1.
    pub success_window: f64,
    /// Actions outside `[-1, 1]`: rejected (default) or clipped.
    pub action_policy: CommandPolicy,
}

impl Default for HoverConfig {
    fn default() -> Self {
        Self {
            params: QuadParams::crazyflie2().with_motor_lag(0.02),
            dt: 0.01,
            action_repeat: 1,
            episode_seconds: 5.0,
            target: [0.0, 0.0, 1.0],
            init_position: 0.5,
            init_velocity: 0.5,
            init_tilt: 30f64.to_radians(),
            init_yaw: std::f64::consts::PI,
            init_rates: 1.0,
            max_position_error: 1.5,
            max_body_rate: 35.0,
            crash_reward: -10.0,
            weights: [1.0, 0.5, 0.05, 0.005, 0.05],
            position_linear: 0.0,
            precision_bonus: 0.0,
            precision_scale: 0.1,
            success_radius: 0.1,
            success_window: 1.0,
            action_policy: CommandPolicy::Reject,
        }
    }
}

impl HoverConfig {
    /// `quad-hover-crazyflie-linear-r2` (ours): the default task with a linear distance cost
    /// (`position_linear` = 1 per step and metre) and each action held for 2 physics steps
    /// (the agent decides at 50 Hz; the physics still steps at 100 Hz).
    ///
    /// Chosen on tuning seed 100 (evaluation starts reset from 900 000 + k): with the 100 Hz
    /// decisions of the default, TD3 flies but its hover point wanders 0.1–0.3 m around the
    /// set point from one evaluation to the next; at 50 Hz without the linear cost it flies
    /// without crashing from 35k steps and never comes within the 0.1 m success radius;
    /// with both it reached 98% success at 70k steps. The success test is the default's.
    pub fn linear_r2() -> Self {
        Self {
            position_linear: 1.0,
            action_repeat: 2,
            ..Self::default()
        }
    }

    fn validate(&self) -> Result<(), QuadError> {
        if !(self.precision_scale.is_finite() && self.precision_scale > 0.0) {
            return Err(QuadError::InvalidParam {
                name: "precision_scale",
                value: self.precision_scale,
                reason: "must be finite and > 0",
            });
        }
        if self.action_repeat == 0 || self.action_repeat > 1000 {
            return Err(QuadError::InvalidParam {
                name: "action_repeat",
                value: self.action_repeat as f64,
                reason: "must be in 1..=1000",
            });
        }
        let vals = [
            ("episode_seconds", self.episode_seconds),
            ("init_position", self.init_position),
            ("init_velocity", self.init_velocity),
            ("init_tilt", self.init_tilt),
            ("init_yaw", self.init_yaw),
            ("init_rates", self.init_rates),
            ("max_position_error", self.max_position_error),
            ("max_body_rate", self.max_body_rate),
            ("success_radius", self.success_radius),
            ("success_window", self.success_window),
            ("position_linear", self.position_linear),
            ("precision_bonus", self.precision_bonus),
        ];
        for (name, value) in vals
            .into_iter()
            .chain(self.weights.iter().map(|&w| ("weights", w)))
        {
            if !(value.is_finite() && value >= 0.0) {
                return Err(QuadError::InvalidParam {
                    name,
                    value,
                    reason: "must be finite and >= 0",
                });
            }
        }
        for (name, value) in [
            ("init_position", self.init_position),
            ("init_velocity", self.init_velocity),
            ("init_tilt", self.init_tilt),
            ("init_yaw", self.init_yaw),
            ("init_rates", self.init_rates),
        ] {
            if value > 1e6 {
                return Err(QuadError::InvalidParam {
                    name,
                    value,
                    reason: "must be <= 1e6",
                });
            }
        }
        for (name, value) in std::iter::once(("crash_reward", self.crash_reward))
            .chain(self.target.iter().map(|&v| ("target", v)))
        {
            if !value.is_finite() {
                return Err(QuadError::InvalidParam {
                    name,
                    value,
                    reason: "must be finite",
                });
            }
        }
        Ok(())
    }
}

/// The `quad-hover-crazyflie` task as an [`Env`] (see the module docs).
#[derive(Debug, Clone)]
pub struct CrazyflieHoverEnv {
    config: HoverConfig,
    sim: QuadSim,
    state: QuadState,
    target: Vector3<f64>,
    obs_space: Space,
    action_space: Space,
    rng: KRng,
    live: bool,
    steps: usize,
    max_steps: usize,
    window_steps: usize,
    last_far: usize,
    prev_action: [f32; 4],
    hover_action: f64,
}

impl CrazyflieHoverEnv {
    /// The env with `config`.
    pub fn new(config: HoverConfig) -> Result<Self, QuadError> {
        config.validate()?;
        // The env terminates well before the simulator's divergence bound.
        let sim_config = SimConfig::default()
            .with_dt(config.dt)
            .with_max_body_rate((4.0 * config.max_body_rate).max(100.0));
        let sim = QuadSim::new(config.params, sim_config)?;
        let inf = f64::INFINITY;
        let mut low = vec![-inf; 3];
        low.extend([-1.0; 9]);
        low.extend([-inf; 6]);
        low.extend([-1.0; 4]);
        let high: Vec<f64> = low.iter().map(|v| -v).collect();
        let obs_space =
            Space::Box(
                BoxSpace::from_bounds(low, high).map_err(|_| QuadError::InvalidParam {
                    name: "observation space",
                    value: 22.0,
                    reason: "bad space",
                })?,
            );
        let action_space =
            Space::uniform_box(4, -1.0, 1.0).map_err(|_| QuadError::InvalidParam {
                name: "action space",
                value: 4.0,
                reason: "bad space",
            })?;
        let p = &config.params;
        let hover_action =
            2.0 * (p.hover_omega() - p.omega_min) / (p.omega_max - p.omega_min) - 1.0;
        Ok(Self {
            sim,
            state: QuadState::at_rest(Vector3::from(config.target)),
            target: Vector3::from(config.target),
            obs_space,
            action_space,
            rng: rng_from_seed(0),
            live: false,
            steps: 0,
            max_steps: (config.episode_seconds / config.dt).round().max(1.0) as usize,
            window_steps: (config.success_window / config.dt).round().max(1.0) as usize,
            last_far: 0,
            prev_action: [hover_action as f32; 4],
            hover_action,
            config,
        })
    }

    /// The env with the default config.
    pub fn standard() -> Self {
        Self::new(HoverConfig::default()).expect("the default config is valid")
    }

    /// The configuration.
    pub fn config(&self) -> &HoverConfig {
        &self.config
    }

    /// The simulator.
    pub fn sim(&self) -> &QuadSim {
        &self.sim
    }

    /// The true simulator state.
    pub fn state(&self) -> &QuadState {
        &self.state
    }

    /// The hover set point.
    pub fn target(&self) -> Vector3<f64> {
        self.target
    }

    /// Agent steps per episode (physics steps over [`HoverConfig::action_repeat`], rounded
    /// up).
    pub fn max_episode_steps(&self) -> usize {
        self.max_steps.div_ceil(self.config.action_repeat)
    }

    /// The normalized action for rotor speeds `omega`.
    pub fn action_for(&self, omega: &[f64; 4]) -> Vec<f32> {
        normalize_rotor_speeds(omega, &self.config.params).to_vec()
    }

    fn observe(&self) -> Vec<f32> {
        let s = &self.state;
        let e = s.position - self.target;
        let r = s.attitude.to_rotation_matrix();
        let mut obs = Vec::with_capacity(22);
        obs.extend(e.iter().map(|&v| v as f32));
        for i in 0..3 {
            for j in 0..3 {
                obs.push(r[(i, j)].clamp(-1.0, 1.0) as f32);
            }
        }
        obs.extend(s.velocity.iter().map(|&v| v as f32));
        obs.extend(s.body_rates.iter().map(|&v| v as f32));
        obs.extend_from_slice(&self.prev_action);
        obs
    }

    fn terminated(&self) -> bool {
        let s = &self.state;
        (s.position - self.target).norm() > self.config.max_position_error
            || s.position.z < 0.0
            || s.body_z().z < 0.0
            || s.body_rates.norm() > self.config.max_body_rate
    }
}

impl Env for CrazyflieHoverEnv {
    type Obs = Vec<f32>;
    type Action = Vec<f32>;

    fn observation_space(&self) -> &Space {
        &self.obs_space
    }

    fn action_space(&self) -> &Space {
        &self.action_space
    }

    fn reset(&mut self, seed: Option<u64>) -> Result<(Vec<f32>, Info), EnvError> {
        if let Some(s) = seed {
            self.rng = rng_from_seed(s);
        }
        let c = self.config;
        let mut u = |h: f64| {
            if h > 0.0 {
                self.rng.random_range(-h..=h)
            } else {
                0.0
            }
        };
        let position =
            self.target + Vector3::new(u(c.init_position), u(c.init_position), u(c.init_position));
        let velocity = Vector3::new(u(c.init_velocity), u(c.init_velocity), u(c.init_velocity));
        let attitude =
            UnitQuaternion::from_euler_angles(u(c.init_tilt), u(c.init_tilt), u(c.init_yaw));
        let body_rates = Vector3::new(u(c.init_rates), u(c.init_rates), u(c.init_rates));
        self.state = QuadState {
            position,
            velocity,
            attitude,
            body_rates,
            rotor_speeds: [c.params.hover_omega(); 4],
        };
        self.live = true;
        self.steps = 0;
        self.last_far = 0;
        self.prev_action = [self.hover_action as f32; 4];
        let d = (position - self.target).norm();
        Ok((self.observe(), Info::new().with(TRACKING_ERROR, d)))
    }

    fn step(&mut self, action: &Vec<f32>) -> Result<Step<Vec<f32>>, EnvError> {
        if !self.live {
            return Err(EnvError::NeedsReset);
        }
        let cmd = rotor_command(action, &self.config.params, self.config.action_policy)?;
        // A divergence (body rate past the simulator's bound) is a crash: the state stays at
        // its last valid value and the episode ends with the crash reward.
        let mut diverged = false;
        let mut terminated = false;
        for _ in 0..self.config.action_repeat {
            match self.sim.step(&mut self.state, &cmd) {
                Ok(()) => {}
                Err(QuadError::Diverged { .. }) => diverged = true,
                Err(e) => {
                    self.live = false;
                    return Err(e.into());
                }
            }
            self.steps += 1;
            if (self.state.position - self.target).norm() >= self.config.success_radius {
                self.last_far = self.steps;
            }
            terminated = diverged || self.terminated();
            if terminated || self.steps >= self.max_steps {
                break;
            }
        }
        let applied = normalize_rotor_speeds(&cmd, &self.config.params);
        self.prev_action = applied;
        let s = &self.state;
        let c = &self.config;
        let e = s.position - self.target;
        let d = e.norm();
        let reward = if terminated {
            c.crash_reward
        } else {
            let w = &c.weights;
            let qw = s.attitude.quaternion().w;
            let da: f64 = applied
                .iter()
                .map(|&a| (f64::from(a) - self.hover_action).powi(2))
                .sum();
            1.0 - (w[0] * e.norm_squared()
                + w[1] * (1.0 - qw * qw)
                + w[2] * s.velocity.norm_squared()
                + w[3] * s.body_rates.norm_squared()
                + w[4] * da)
                - c.position_linear * d
                + if c.precision_bonus > 0.0 {
                    c.precision_bonus * (-(d / c.precision_scale).powi(2)).exp()
                } else {
                    0.0
                }
        };
        let truncated = !terminated && self.steps >= self.max_steps;
        let mut info = Info::new().with(TRACKING_ERROR, d);
        if terminated || truncated {
            self.live = false;
            let success =
                !terminated && self.last_far.saturating_add(self.window_steps) <= self.steps;
            info.insert_flag(Info::SUCCESS, success);
            info.insert_flag(CRASHED, terminated);
            info.insert_flag(DIVERGED, diverged);
        }
        Ok(Step {
            obs: self.observe(),
            reward,
            terminated,
            truncated,
            info,
        })
    }
}
