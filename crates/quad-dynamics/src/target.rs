//! `quad-target`: fly the seed quadcopter from (0, 0, 1) to (0, 0, 10) (docs/papers.md §2).
//!
//! - Observation: eq. 29 `s = [x, y, z, sin φ, cos φ, sin θ, cos θ, sin ψ, cos ψ, v_x, v_y, v_z]`
//!   after each of the `action_repeat = 3` physics steps, concatenated oldest first
//!   (36 values). After a reset the initial state fills all three slots; after a crash
//!   in the middle of a repeat the crashed state fills the remaining slots.
//! - Action: four rotor speeds in [0, 900], given in `[-1, 1]^4` and rescaled
//!   `ω = ω_min + (a + 1)/2·(ω_max − ω_min)` (the paper), or, with
//!   [`QuadTargetConfig::around_hover`] (`quad-target-hover`, ours),
//!   `ω = ω_hover·(1 + 0.1·a)` ([`RotorMapping`]).
//! - Reward (eq. 31–35), at the state after the agent step: `d = ‖p − p*‖`,
//!   `a = ‖(φ, θ, ψ)‖`, `R = tanh(1 − (0.004·d² + 0.008·a))`; a crash (z < 0.15 m, or
//!   |φ| or |θ| > π/3, checked after every physics step) terminates with −100.
//! - Episodes last 15 s (500 agent steps) and are then truncated. At the end of an
//!   episode `info` holds [`Info::SUCCESS`] (no crash and `d < 0.5` m at every physics
//!   step of the last 3 s, ours), `tracking_rmse` (RMS of `d` over the last 3 s),
//!   `episode_rmse` (over the whole episode) and `crashed`; every step holds
//!   `tracking_error` (`d`).

use kestrel_core::{BoxSpace, Env, EnvError, Info, KRng, Space, Step, seed::rng_from_seed};
use nalgebra::{UnitQuaternion, Vector3};
use rand::Rng;
use serde::{Deserialize, Serialize};

use crate::dynamics::{CommandPolicy, QuadSim, QuadState, SimConfig};
use crate::error::QuadError;
use crate::params::QuadParams;

/// Info key: distance to the target after the step (m).
pub const TRACKING_ERROR: &str = "tracking_error";
/// Info key (episode end): RMS distance to the target over the success window (m).
pub const TRACKING_RMSE: &str = "tracking_rmse";
/// Info key (episode end): RMS distance to the target over the whole episode (m).
pub const EPISODE_RMSE: &str = "episode_rmse";
/// Info key (episode end): the episode ended in a crash.
pub const CRASHED: &str = "crashed";
/// Info key (episode end): the crash was a divergence of the simulation (the policy spun
/// the drone past the simulator's body-rate bound, or the state stopped being finite). The
/// episode ends as any crash does, with the crash reward, and training goes on.
pub const DIVERGED: &str = "diverged";

/// Configuration of `quad-target`. `Default` is the paper's setting (docs/papers.md §2).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[non_exhaustive]
pub struct QuadTargetConfig {
    /// The drone (paper: Table 1, [`QuadParams::seed_quadcopter`]).
    pub params: QuadParams,
    /// Physics step (s). Default 0.01 (paper).
    pub dt: f64,
    /// Physics steps per agent step. Default 3 (paper).
    pub action_repeat: usize,
    /// Episode length (s). Default 15 (paper).
    pub episode_seconds: f64,
    /// Start position (m). Default (0, 0, 1) (paper).
    pub start: [f64; 3],
    /// Target position (m). Default (0, 0, 10) (paper).
    pub target: [f64; 3],
    /// Half-width of a uniform perturbation of the start position per axis (m).
    /// Default 0: the paper's fixed start (ours, for randomized evaluation).
    pub start_position_noise: f64,
    /// Half-width of a uniform perturbation of the start roll, pitch and yaw (rad).
    /// Default 0 (ours).
    pub start_attitude_noise: f64,
    /// Crash below this altitude (m). Default 0.15 (paper).
    pub crash_altitude: f64,
    /// Crash when |φ| or |θ| exceeds this (rad). Default π/3 (paper).
    pub crash_tilt: f64,
    /// Reward of the crashing step. Default −100 (paper).
    pub crash_reward: f64,
    /// Weight of `d²` in the penalty. Default 0.004 (paper).
    pub distance_weight: f64,
    /// Weight `w` of a linear distance term subtracted from the paper's reward,
    /// `R = tanh(1 − (0.004·d² + 0.008·a)) − w·d`. Default 0 (paper). The paper's reward
    /// changes by less than 0.003 per step between 0 and 1 m from the target, so nothing in
    /// it asks for the 0.2 m the paper reports; `w` gives the last metre the same pull as the
    /// first (ours).
    #[serde(default)]
    pub linear_distance_weight: f64,
    /// Weight `b` of a bounded precision bonus added to the reward, `b·exp(−(d/σ)²)` with
    /// `σ` = [`QuadTargetConfig::precision_scale`]. Default 0 (paper). Unlike a larger linear
    /// weight it never makes a far state's reward negative (which makes a crash pay: with
    /// `w` = 0.4 every tuning run crashed at once), and its slope peaks at `d = σ/√2` (ours).
    #[serde(default)]
    pub precision_bonus: f64,
    /// `σ` of the precision bonus (m). Default 1.
    #[serde(default = "one")]
    pub precision_scale: f64,
    /// A constant `c` added to the reward of every step that does not crash. Default 0
    /// (paper). With a linear weight `w`, the reward `d` metres away is negative beyond
    /// `d ≈ (0.76 − … ) / w`, and there a crash (−100 once) costs less than flying on, so a
    /// learner started far out learns to crash; `c ≥ w · d_max` keeps every reward up to
    /// `d_max` positive while leaving the pull `w` per metre unchanged (ours).
    #[serde(default)]
    pub alive_bonus: f64,
    /// Weight of `‖(φ, θ, ψ)‖` in the penalty. Default 0.008 (paper).
    pub angle_weight: f64,
    /// Success radius (m). Default 0.5 (ours; the paper does not define success).
    pub success_radius: f64,
    /// Success window at the end of the episode (s). Default 3 (ours).
    pub success_window: f64,
    /// Actions outside `[-1, 1]`: rejected (default) or clipped.
    pub action_policy: CommandPolicy,
    /// How an action becomes rotor speeds. Default [`RotorMapping::Range`] (paper).
    #[serde(default)]
    pub rotor_mapping: RotorMapping,
    /// Append the body rates `(p, q, r)` (rad/s) to each of the stacked states, 15 values per
    /// slot instead of eq. 29's 12. Default false (paper: the rates are only visible as
    /// differences of the Euler sines between slots 10 ms apart).
    #[serde(default)]
    pub observe_body_rates: bool,
    /// Observe the position relative to the target, `p − p*`, in place of eq. 29's `p`.
    /// Default false (paper). The target is fixed, so this only moves the origin; but a
    /// network's initial ReLU kinks lie near its input's zero, which is then the target,
    /// where the task needs resolution (ours).
    #[serde(default)]
    pub observe_relative: bool,
}

impl Default for QuadTargetConfig {
    fn default() -> Self {
        Self {
            params: QuadParams::seed_quadcopter(),
            dt: 0.01,
            action_repeat: 3,
            episode_seconds: 15.0,
            start: [0.0, 0.0, 1.0],
            target: [0.0, 0.0, 10.0],
            start_position_noise: 0.0,
            start_attitude_noise: 0.0,
            crash_altitude: 0.15,
            crash_tilt: std::f64::consts::FRAC_PI_3,
            crash_reward: -100.0,
            distance_weight: 0.004,
            linear_distance_weight: 0.0,
            precision_bonus: 0.0,
            precision_scale: 1.0,
            alive_bonus: 0.0,
            angle_weight: 0.008,
            success_radius: 0.5,
            success_window: 3.0,
            action_policy: CommandPolicy::Reject,
            rotor_mapping: RotorMapping::Range,
            observe_body_rates: false,
            observe_relative: false,
        }
    }
}

impl QuadTargetConfig {
    /// The paper's task with rotor speeds around hover, `ω = ω_hover·(1 + 0.1·a)` (ours; see
    /// [`RotorMapping`]): thrust from 0.81 to 1.21 times the weight, so that the 9 m climb
    /// takes about 4 s at full authority.
    pub fn around_hover() -> Self {
        Self {
            rotor_mapping: RotorMapping::AroundHover { authority: 0.1 },
            ..Self::default()
        }
    }

    /// The registered variants of the task, by env name: `quad-target` (the paper),
    /// `quad-target-hover` ([`QuadTargetConfig::around_hover`]), `quad-target-hover-rates`
    /// (that, with the body rates observed), `quad-target-hover-rates-linear` (that, with
    /// `linear_distance_weight = 0.05`), `quad-target-hover-rates-explore` (the rates variant
    /// with [`QuadTargetConfig::exploring_starts`]), `quad-target-hover-rates-explore-linear`
    /// (both), and `quad-target-hover-rates-explore-linear-r5` and `-r10` (that, with each
    /// action held for 5 or 10 physics steps, 50 or 100 ms, instead of 3: as many stacked
    /// states of 15 values), and `quad-target-hover-rates-explore-linear4x-r2` (four times the
    /// linear weight, 0.2, and each action held for 2 physics steps: 50 Hz decisions; the
    /// best of a tuning sweep on seed 200, docs/results/etgl.md); `None` for any other name.
    pub fn named(name: &str) -> Option<Self> {
        match name {
            "quad-target" => Some(Self::default()),
            "quad-target-hover" => Some(Self::around_hover()),
            "quad-target-hover-rates" => Some(Self::around_hover().with_body_rates(true)),
            "quad-target-hover-rates-linear" => {
                let mut c = Self::around_hover().with_body_rates(true);
                c.linear_distance_weight = 0.05;
                Some(c)
            }
            "quad-target-hover-rates-explore" => {
                Some(Self::named("quad-target-hover-rates")?.exploring_starts())
            }
            "quad-target-hover-rates-explore-linear" => {
                Some(Self::named("quad-target-hover-rates-linear")?.exploring_starts())
            }
            "quad-target-hover-rates-explore-linear-r5" => {
                let mut c = Self::named("quad-target-hover-rates-explore-linear")?;
                c.action_repeat = 5;
                Some(c)
            }
            "quad-target-hover-rates-explore-linear-r10" => {
                let mut c = Self::named("quad-target-hover-rates-explore-linear")?;
                c.action_repeat = 10;
                Some(c)
            }
            "quad-target-hover-rates-explore-linear4x-r2" => {
                let mut c = Self::named("quad-target-hover-rates-explore-linear")?;
                c.linear_distance_weight = 0.2;
                c.action_repeat = 2;
                Some(c)
            }
            _ => None,
        }
    }

    /// The same task trained from exploring starts (ours): each episode starts at rest in the
    /// box `x, y ∈ [−5.5, 5.5]`, `z ∈ [1, 12]` m, with roll, pitch and yaw within ±10°,
    /// instead of the paper's fixed (0, 0, 1). The box holds the paper's start, the whole
    /// climb and the target with 2 m above it, so the critic sees states near the target
    /// (arriving, overshooting, holding) that a policy started at (0, 0, 1) reaches only after
    /// it has learned the climb. The reward, target, crash rules and success flag are the
    /// paper's; evaluate from the paper's start with [`QuadTargetConfig::paper_start`].
    ///
    /// ```
    /// use kestrel_quad::QuadTargetConfig;
    /// let c = QuadTargetConfig::named("quad-target-hover-rates-explore").unwrap();
    /// assert_eq!(c.start, [0.0, 0.0, 6.5]);
    /// assert_eq!(c.paper_start().start, [0.0, 0.0, 1.0]);
    /// ```
    pub fn exploring_starts(mut self) -> Self {
        self.start = [0.0, 0.0, 6.5];
        self.start_position_noise = 5.5;
        self.start_attitude_noise = 10f64.to_radians();
        self
    }

    /// The same config started as in the paper: at rest at (0, 0, 1), without perturbation
    /// (undoes [`QuadTargetConfig::exploring_starts`] for an evaluation).
    pub fn paper_start(mut self) -> Self {
        let paper = Self::default();
        self.start = paper.start;
        self.start_position_noise = paper.start_position_noise;
        self.start_attitude_noise = paper.start_attitude_noise;
        self
    }

    /// The same config with the body rates observed (see
    /// [`QuadTargetConfig::observe_body_rates`]).
    pub fn with_body_rates(mut self, observe: bool) -> Self {
        self.observe_body_rates = observe;
        self
    }

    /// Values per stacked state: 12 (eq. 29), or 15 with the body rates.
    pub fn slot_len(&self) -> usize {
        if self.observe_body_rates { 15 } else { 12 }
    }

    /// The same config with another rotor mapping.
    pub fn with_rotor_mapping(mut self, mapping: RotorMapping) -> Self {
        self.rotor_mapping = mapping;
        self
    }
}

fn one() -> f64 {
    1.0
}

impl QuadTargetConfig {
    fn validate(&self) -> Result<(), QuadError> {
        self.rotor_mapping.validate()?;
        if !(self.precision_scale.is_finite() && self.precision_scale > 0.0) {
            return Err(QuadError::InvalidParam {
                name: "precision_scale",
                value: self.precision_scale,
                reason: "must be finite and > 0",
            });
        }
        let finite_non_negative = [
            ("episode_seconds", self.episode_seconds),
            ("start_position_noise", self.start_position_noise),
            ("start_attitude_noise", self.start_attitude_noise),
            ("crash_tilt", self.crash_tilt),
            ("distance_weight", self.distance_weight),
            ("linear_distance_weight", self.linear_distance_weight),
            ("precision_bonus", self.precision_bonus),
            ("alive_bonus", self.alive_bonus),
            ("angle_weight", self.angle_weight),
            ("success_radius", self.success_radius),
            ("success_window", self.success_window),
        ];
        for (name, value) in finite_non_negative {
            if !(value.is_finite() && value >= 0.0) {
                return Err(QuadError::InvalidParam {
                    name,
                    value,
                    reason: "must be finite and >= 0",
                });
            }
        }
        for (name, value) in [
            ("crash_altitude", self.crash_altitude),
            ("crash_reward", self.crash_reward),
        ]
        .into_iter()
        .chain(
            self.start
                .iter()
                .chain(&self.target)
                .map(|&v| ("start/target", v)),
        ) {
            if !value.is_finite() {
                return Err(QuadError::InvalidParam {
                    name,
                    value,
                    reason: "must be finite",
                });
            }
        }
        for (name, value) in [
            ("start_position_noise", self.start_position_noise),
            ("start_attitude_noise", self.start_attitude_noise),
        ] {
            if value > 1e6 {
                return Err(QuadError::InvalidParam {
                    name,
                    value,
                    reason: "must be <= 1e6",
                });
            }
        }
        if !(self.dt.is_finite() && self.dt > 0.0 && self.success_window / self.dt <= 1e7) {
            return Err(QuadError::InvalidParam {
                name: "success_window",
                value: self.success_window,
                reason: "must span at most 1e7 physics steps (and dt must be > 0)",
            });
        }
        if self.crash_tilt > std::f64::consts::PI {
            return Err(QuadError::InvalidParam {
                name: "crash_tilt",
                value: self.crash_tilt,
                reason: "must be in [0, π]",
            });
        }
        if self.action_repeat == 0 || self.action_repeat > 1000 {
            return Err(QuadError::InvalidParam {
                name: "action_repeat",
                value: self.action_repeat as f64,
                reason: "must be in 1..=1000",
            });
        }
        Ok(())
    }
}

/// How a normalized action `a ∈ [-1, 1]` becomes a rotor speed.
///
/// The paper spans the whole speed range, so that `a = 0` asks for half the top speed: on the
/// seed quadcopter (thrust-to-weight 7.9 at 900) hover is at `a ≈ −0.29` and a one-motor
/// deviation of 0.1 tilts the drone at about 90 rad/s². [`RotorMapping::AroundHover`] is the
/// parameterization of gym-pybullet-drones' `ActionType.RPM` (`ω = ω_hover·(1 + 0.05·a)`):
/// `a = 0` hovers and the authority bounds what an exploring actor can do.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Default)]
pub enum RotorMapping {
    /// `ω = ω_min + (a + 1)/2·(ω_max − ω_min)` (the paper).
    #[default]
    Range,
    /// `ω = ω_hover·(1 + authority·a)`, clamped to `[ω_min, ω_max]` (ours, after
    /// gym-pybullet-drones, which uses `authority = 0.05`).
    AroundHover {
        /// Largest relative deviation from the hover speed, in `(0, 1]`.
        authority: f64,
    },
}

impl RotorMapping {
    /// The rotor speed for the normalized action `a` (assumed in `[-1, 1]`).
    pub fn speed(&self, a: f64, params: &QuadParams) -> f64 {
        match *self {
            Self::Range => {
                params.omega_min + 0.5 * (a + 1.0) * (params.omega_max - params.omega_min)
            }
            Self::AroundHover { authority } => (params.hover_omega() * (1.0 + authority * a))
                .clamp(params.omega_min, params.omega_max),
        }
    }

    /// The normalized action in `[-1, 1]` that asks for rotor speed `omega` (the inverse of
    /// [`RotorMapping::speed`], clamped), for controllers that act on a rotor-speed task.
    pub fn normalize(&self, omega: f64, params: &QuadParams) -> f32 {
        let a = match *self {
            Self::Range => {
                2.0 * (omega - params.omega_min) / (params.omega_max - params.omega_min) - 1.0
            }
            Self::AroundHover { authority } => (omega / params.hover_omega() - 1.0) / authority,
        };
        a.clamp(-1.0, 1.0) as f32
    }

    fn validate(&self) -> Result<(), QuadError> {
        match *self {
            Self::Range => Ok(()),
            Self::AroundHover { authority } => {
                if authority.is_finite() && authority > 0.0 && authority <= 1.0 {
                    Ok(())
                } else {
                    Err(QuadError::InvalidParam {
                        name: "rotor_mapping.authority",
                        value: authority,
                        reason: "must be in (0, 1]",
                    })
                }
            }
        }
    }
}

/// Converts a normalized action into rotor speeds with the paper's full-range mapping,
/// validating it.
pub(crate) fn rotor_command(
    action: &[f32],
    params: &QuadParams,
    policy: CommandPolicy,
) -> Result<[f64; 4], EnvError> {
    mapped_rotor_command(action, params, policy, RotorMapping::Range)
}

/// Converts a normalized action into rotor speeds with `mapping`, validating it.
pub(crate) fn mapped_rotor_command(
    action: &[f32],
    params: &QuadParams,
    policy: CommandPolicy,
    mapping: RotorMapping,
) -> Result<[f64; 4], EnvError> {
    if action.len() != 4 {
        return Err(EnvError::ActionShape {
            expected: 4,
            got: action.len(),
        });
    }
    let mut out = [0.0; 4];
    for (index, (&a, o)) in action.iter().zip(&mut out).enumerate() {
        let value = f64::from(a);
        if !value.is_finite() {
            return Err(EnvError::NonFiniteAction { index, value });
        }
        let v = if (-1.0..=1.0).contains(&value) {
            value
        } else if policy == CommandPolicy::Clip {
            value.clamp(-1.0, 1.0)
        } else {
            return Err(EnvError::ActionOutOfBounds {
                index,
                value,
                low: -1.0,
                high: 1.0,
            });
        };
        *o = mapping.speed(v, params);
    }
    Ok(out)
}

/// The normalized action in `[-1, 1]` for rotor speeds `omega` under the paper's full-range
/// mapping ([`RotorMapping::Range`]), for controllers that act on a rotor-speed task.
pub fn normalize_rotor_speeds(omega: &[f64; 4], params: &QuadParams) -> [f32; 4] {
    omega.map(|w| RotorMapping::Range.normalize(w, params))
}

/// `(sin φ, cos φ, sin θ, cos θ, sin ψ, cos ψ)` of the Z-Y-X Euler angles, read off the
/// rotation matrix without inverse trigonometry (`R₃₁ = −sin θ`, `R₃₂ = cos θ sin φ`,
/// `R₃₃ = cos θ cos φ`, `R₂₁ = cos θ sin ψ`, `R₁₁ = cos θ cos ψ`).
pub fn euler_sin_cos(attitude: &UnitQuaternion<f64>) -> [f64; 6] {
    let q = attitude.quaternion();
    let (w, x, y, z) = (q.w, q.i, q.j, q.k);
    let r11 = 1.0 - 2.0 * (y * y + z * z);
    let r21 = 2.0 * (x * y + w * z);
    let r31 = 2.0 * (x * z - w * y);
    let r32 = 2.0 * (y * z + w * x);
    let r33 = 1.0 - 2.0 * (x * x + y * y);
    let c_theta = (r32 * r32 + r33 * r33).sqrt();
    let c_psi = (r21 * r21 + r11 * r11).sqrt();
    if c_theta > 1e-9 && c_psi > 1e-9 {
        let s_theta = (-r31).clamp(-1.0, 1.0);
        [
            r32 / c_theta,
            r33 / c_theta,
            s_theta,
            c_theta.min(1.0),
            r21 / c_psi,
            r11 / c_psi,
        ]
    } else {
        // Gimbal lock: let nalgebra pick the angles.
        let (phi, theta, psi) = attitude.euler_angles();
        [
            phi.sin(),
            phi.cos(),
            theta.sin(),
            theta.cos(),
            psi.sin(),
            psi.cos(),
        ]
    }
}

/// The eq. 29 state vector, then the body rates if `out` has room for them; returns the
/// Euler sines and cosines it used.
fn eq29(s: &QuadState, origin: &Vector3<f64>, out: &mut [f32]) -> [f64; 6] {
    let t = euler_sin_cos(&s.attitude);
    let p = s.position - origin;
    let vals = [
        p.x,
        p.y,
        p.z,
        t[0],
        t[1],
        t[2],
        t[3],
        t[4],
        t[5],
        s.velocity.x,
        s.velocity.y,
        s.velocity.z,
    ];
    for (o, v) in out.iter_mut().zip(vals) {
        *o = v as f32;
    }
    for (o, v) in out.iter_mut().skip(12).zip(s.body_rates.iter()) {
        *o = *v as f32;
    }
    t
}

/// The `quad-target` task as an [`Env`] (see the module docs).
#[derive(Debug, Clone)]
pub struct QuadTargetEnv {
    config: QuadTargetConfig,
    sim: QuadSim,
    state: QuadState,
    target: Vector3<f64>,
    obs_space: Space,
    action_space: Space,
    rng: KRng,
    live: bool,
    agent_steps: usize,
    max_agent_steps: usize,
    physics_steps: usize,
    /// Squared distances of the last `window` physics steps (ring buffer).
    window: Vec<f64>,
    /// Physics step index of the last state with `d ≥ success_radius` (1-based; 0 = none).
    last_far: usize,
    sum_sq: f64,
    /// The last state's slot (12 or 15 values, [`QuadTargetConfig::slot_len`]).
    last_obs: Vec<f32>,
    cos_crash_tilt: f64,
}

impl QuadTargetEnv {
    /// The point the observed position is measured from: the target with
    /// [`QuadTargetConfig::observe_relative`], else the world origin.
    fn obs_origin(&self) -> Vector3<f64> {
        if self.config.observe_relative {
            self.target
        } else {
            Vector3::zeros()
        }
    }

    /// The env with `config`.
    pub fn new(config: QuadTargetConfig) -> Result<Self, QuadError> {
        config.validate()?;
        let sim = QuadSim::new(config.params, SimConfig::default().with_dt(config.dt))?;
        let agent_dt = config.dt * config.action_repeat as f64;
        let max_agent_steps = (config.episode_seconds / agent_dt).round().max(1.0) as usize;
        let window = (config.success_window / config.dt).round().max(1.0) as usize;
        let inf = f64::INFINITY;
        let slot = config.slot_len();
        let mut low = Vec::with_capacity(slot * config.action_repeat);
        let mut high = Vec::with_capacity(slot * config.action_repeat);
        for _ in 0..config.action_repeat {
            low.extend([
                -inf, -inf, -inf, -1.0, -1.0, -1.0, -1.0, -1.0, -1.0, -inf, -inf, -inf,
            ]);
            high.extend([inf, inf, inf, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, inf, inf, inf]);
            low.resize(low.len() + slot - 12, -inf);
            high.resize(high.len() + slot - 12, inf);
        }
        let obs_space =
            Space::Box(
                BoxSpace::from_bounds(low, high).map_err(|_| QuadError::InvalidParam {
                    name: "action_repeat",
                    value: 0.0,
                    reason: "bad space",
                })?,
            );
        let action_space =
            Space::uniform_box(4, -1.0, 1.0).map_err(|_| QuadError::InvalidParam {
                name: "action space",
                value: 4.0,
                reason: "bad space",
            })?;
        let start = Vector3::from(config.start);
        Ok(Self {
            config,
            sim,
            state: QuadState::at_rest(start),
            target: Vector3::from(config.target),
            obs_space,
            action_space,
            rng: rng_from_seed(0),
            live: false,
            agent_steps: 0,
            max_agent_steps,
            physics_steps: 0,
            window: vec![0.0; window],
            last_far: 0,
            sum_sq: 0.0,
            last_obs: vec![0.0; slot],
            cos_crash_tilt: config.crash_tilt.cos(),
        })
    }

    /// The env with the paper's setting.
    pub fn paper() -> Self {
        Self::new(QuadTargetConfig::default()).expect("the default config is valid")
    }

    /// The configuration.
    pub fn config(&self) -> &QuadTargetConfig {
        &self.config
    }

    /// The simulator.
    pub fn sim(&self) -> &QuadSim {
        &self.sim
    }

    /// The true simulator state (for privileged baselines such as the PID).
    pub fn state(&self) -> &QuadState {
        &self.state
    }

    /// The target position.
    pub fn target(&self) -> Vector3<f64> {
        self.target
    }

    /// Time between two agent steps (s).
    pub fn agent_dt(&self) -> f64 {
        self.config.dt * self.config.action_repeat as f64
    }

    /// Agent steps per episode.
    pub fn max_episode_steps(&self) -> usize {
        self.max_agent_steps
    }

    /// The normalized action that asks for rotor speeds `omega` under this env's
    /// [`RotorMapping`] (clamped to `[-1, 1]`), for controllers such as the PID.
    pub fn normalize_rotor_speeds(&self, omega: &[f64; 4]) -> [f32; 4] {
        let c = &self.config;
        omega.map(|w| c.rotor_mapping.normalize(w, &c.params))
    }

    /// Agent steps taken in the current episode (0 right after a reset).
    pub fn episode_steps(&self) -> usize {
        self.agent_steps
    }

    /// Crash test from the Euler cosines: `|φ| > π/3 ⇔ cos φ < 1/2` (and the same for θ).
    fn crashed(&self, trig: &[f64; 6]) -> bool {
        let c = self.cos_crash_tilt;
        self.state.position.z < self.config.crash_altitude || trig[1] < c || trig[3] < c
    }

    fn record_distance(&mut self) -> f64 {
        let d2 = (self.state.position - self.target).norm_squared();
        self.physics_steps += 1;
        let n = self.window.len();
        self.window[self.physics_steps % n] = d2;
        self.sum_sq += d2;
        if d2 >= self.config.success_radius * self.config.success_radius {
            self.last_far = self.physics_steps;
        }
        d2
    }

    fn end_info(&self, info: &mut Info, crashed: bool) {
        let n = self.window.len().min(self.physics_steps).max(1);
        let window_sum: f64 = if self.physics_steps >= self.window.len() {
            self.window.iter().sum()
        } else {
            self.window[1..=self.physics_steps].iter().sum()
        };
        let covered = self.physics_steps >= self.window.len();
        let success = !crashed
            && covered
            && self.last_far.saturating_add(self.window.len()) <= self.physics_steps;
        info.insert_flag(Info::SUCCESS, success);
        info.insert(TRACKING_RMSE, (window_sum / n as f64).sqrt());
        info.insert(
            EPISODE_RMSE,
            (self.sum_sq / self.physics_steps.max(1) as f64).sqrt(),
        );
        info.insert_flag(CRASHED, crashed);
    }
}

impl Env for QuadTargetEnv {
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
        let c = &self.config;
        let mut start = Vector3::from(c.start);
        let (pn, an) = (c.start_position_noise, c.start_attitude_noise);
        if pn > 0.0 {
            for v in start.iter_mut() {
                *v += self.rng.random_range(-pn..=pn);
            }
        }
        let mut state = QuadState::at_rest(start);
        if an > 0.0 {
            let mut e = [0.0; 3];
            for v in &mut e {
                *v = self.rng.random_range(-an..=an);
            }
            state.attitude = UnitQuaternion::from_euler_angles(e[0], e[1], e[2]);
        }
        self.state = state;
        self.live = true;
        self.agent_steps = 0;
        self.physics_steps = 0;
        self.last_far = 0;
        self.sum_sq = 0.0;
        self.window.iter_mut().for_each(|v| *v = 0.0);
        eq29(&self.state, &self.obs_origin(), &mut self.last_obs);
        let mut obs = Vec::with_capacity(self.last_obs.len() * self.config.action_repeat);
        for _ in 0..self.config.action_repeat {
            obs.extend_from_slice(&self.last_obs);
        }
        let d = (self.state.position - self.target).norm();
        Ok((obs, Info::new().with(TRACKING_ERROR, d)))
    }

    fn step(&mut self, action: &Vec<f32>) -> Result<Step<Vec<f32>>, EnvError> {
        if !self.live {
            return Err(EnvError::NeedsReset);
        }
        let c = &self.config;
        let cmd = mapped_rotor_command(action, &c.params, c.action_policy, c.rotor_mapping)?;
        let repeat = self.config.action_repeat;
        let slot = self.last_obs.len();
        let mut obs = vec![0.0f32; slot * repeat];
        let mut crashed = false;
        let mut diverged = false;
        for k in 0..repeat {
            if !crashed {
                match self.sim.step(&mut self.state, &cmd) {
                    Ok(()) => {
                        self.record_distance();
                        let trig = eq29(&self.state, &self.obs_origin(), &mut self.last_obs);
                        crashed = self.crashed(&trig);
                    }
                    // The simulator left the state at its last valid value: a crash.
                    Err(QuadError::Diverged { .. }) => (crashed, diverged) = (true, true),
                    Err(e) => {
                        self.live = false;
                        return Err(e.into());
                    }
                }
            }
            obs[slot * k..slot * (k + 1)].copy_from_slice(&self.last_obs);
        }
        self.agent_steps += 1;
        let c = &self.config;
        let d = (self.state.position - self.target).norm();
        let reward = if crashed {
            c.crash_reward
        } else {
            let (phi, theta, psi) = self.state.euler_angles();
            let a = (phi * phi + theta * theta + psi * psi).sqrt();
            (1.0 - (c.distance_weight * d * d + c.angle_weight * a)).tanh()
                - c.linear_distance_weight * d
                + if c.precision_bonus > 0.0 {
                    c.precision_bonus * (-(d / c.precision_scale).powi(2)).exp()
                } else {
                    0.0
                }
                + c.alive_bonus
        };
        let truncated = !crashed && self.agent_steps >= self.max_agent_steps;
        let mut info = Info::new().with(TRACKING_ERROR, d);
        if crashed || truncated {
            self.live = false;
            self.end_info(&mut info, crashed);
            info.insert_flag(DIVERGED, diverged);
        }
        Ok(Step {
            obs,
            reward,
            terminated: crashed,
            truncated,
            info,
        })
    }
}
