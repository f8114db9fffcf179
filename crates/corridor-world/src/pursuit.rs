//! A PID pursuit baseline for `tracking` and `tracking-continuous` (docs/papers.md §5: the
//! paper's "PID control" row), as [`Pursuit`].
//!
//! The pilot reads **only the observation the learners get** (module docs of
//! [`tracking`](crate::tracking)): its own position and heading, the detected relative target
//! position with the detection flag (pixel noise and misses included) and the 8-ray fan. It
//! never sees the true target.
//!
//! ## One step, top to bottom
//!
//! 1. **Detection memory.** A detection `(f, l)` (body frame, m) is turned into a world point
//!    `p + R(ψ) (f, l)` with the observed position `p` and heading `ψ`, and kept. Without a
//!    detection the last one is used for [`PursuitGains::memory_steps`] steps (the detector misses
//!    10 % of frames, and the target can step behind an obstacle); re-expressed in the current
//!    body frame it stays correct while the drone moves and turns.
//! 2. **PID on the bearing and on the distance** to that point, errors `e_ψ = atan2(l, f)` (rad)
//!    and `e_d = ‖(f, l)‖ − d*` (m, the standoff `d*` = 5 m in the 3–8 m band; the detector reports
//!    the target's near edge, about 0.5 m short of its center):
//!
//!    `ω = K_pψ e_ψ + K_iψ ∫e_ψ dt + K_dψ ė_ψ` (yaw rate, rad/s),
//!    `v = (K_pd e_d + K_id ∫e_d dt + K_dd ė_d) · max(cos e_ψ, 0)` (forward speed, m/s),
//!
//!    with the integrals clamped to `±`[`PursuitGains::integral_limit`] (anti-windup) and the
//!    derivative taken from the previous error (none on the first step after a (re)acquisition,
//!    so no derivative kick). The `cos e_ψ` factor stops the drone flying away from a target
//!    that is off to the side; `v` is clipped to `[0, 1.5]` m/s, `ω` to `±45`°/s.
//! 3. **Search.** When the memory has expired the integrators are reset and the drone turns in
//!    place at full rate toward the side where the target was last seen.
//! 4. **Obstacle rule (ray fan)**, with [`PursuitGains::avoid_distance`] = 2.5 m and
//!    [`PursuitGains::stop_distance`] = 1.5 m:
//!    - if the straight-ahead ray is below 2.5 m, or a ±45° ray below 1.5 m, the drone stops
//!      and turns in place at full rate toward the side with more clearance (the sum of its 45°
//!      and 90° rays), and keeps that side (latched) until both are clear again;
//!    - else, if the pilot would turn toward a side whose 45° ray is below 2.5 m, it does not
//!      turn but flies straight on (at least at half speed), sliding past the obstacle. Without
//!      this the pilot dithers in place beside an obstacle, the target pulling it one way and the
//!      rule the other.
//!
//!    The 8 rays are 45° apart: a 1 m column between two rays is unseen until it is about
//!    1.3 m away, which the 1.5 m stop on the diagonals is there for.
//!
//! ## Actions
//!
//! - [`Pursuit::discrete_action`] quantizes `(v, ω)`: turn (`1` left, `2` right) if
//!   `|ω| ≥ 22.5`°/s (half the discrete turn rate), else forward (`0`) if `v ≥ 0.75` m/s (half the
//!   discrete speed), else hover (`3`).
//! - [`Pursuit::continuous_action`] inverts the continuous env's map:
//!   `a = [2 v / 1.5 − 1, ω / (π/4)]`.
//!
//! [`run_episode`] plays one seeded episode with any policy on either env and returns an
//! [`EpisodeStats`] (success, collision, path length, time the target was held);
//! [`TrackingSummary`] averages them.

use kestrel_core::{Env, EnvError};

use crate::tracking::{AGENT_DT, FORWARD_SPEED, TRACKING_OBS_DIM, TURN_RATE};

/// Observation layout (module docs of [`tracking`](crate::tracking)).
const HALF: f64 = 30.0;
const OBS_POS: usize = 0;
const OBS_SIN_YAW: usize = 4;
const OBS_COS_YAW: usize = 5;
const OBS_TARGET: usize = 6;
const OBS_VISIBLE: usize = 8;
const OBS_RAYS: usize = 9;
const RAY_RANGE: f64 = 10.0;
/// Ray indices: ray `k` points `45° k` counter-clockwise from the heading.
const RAY_FRONT: usize = 0;
const RAY_FRONT_LEFT: usize = 1;
const RAY_LEFT: usize = 2;
const RAY_RIGHT: usize = 6;
const RAY_FRONT_RIGHT: usize = 7;

/// The discrete actions of [`Tracking`](crate::Tracking).
const FORWARD: usize = 0;
const TURN_LEFT: usize = 1;
const TURN_RIGHT: usize = 2;
const HOVER: usize = 3;

/// Gains and thresholds of [`Pursuit`]; [`Default`] is the set the tests measure, hand-tuned
/// (three revisions of the obstacle rule, the PID gains as first chosen).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PursuitGains {
    /// `K_pψ`: yaw rate per bearing error (1/s). 1.5: a 15° error asks for 22.5°/s, the
    /// discrete turn threshold.
    pub kp_bearing: f64,
    /// `K_iψ`: yaw rate per integrated bearing error (1/s²), for a target crossing steadily.
    pub ki_bearing: f64,
    /// `K_dψ`: yaw rate per bearing error rate (dimensionless), damping.
    pub kd_bearing: f64,
    /// `K_pd`: forward speed per distance error (1/s). 1.0: full speed 1.5 m beyond the
    /// standoff, the discrete forward from 0.75 m beyond it.
    pub kp_distance: f64,
    /// `K_id`: forward speed per integrated distance error (1/s²), for a target that keeps
    /// walking away.
    pub ki_distance: f64,
    /// `K_dd`: forward speed per distance error rate (dimensionless): feeds the target's
    /// radial speed forward.
    pub kd_distance: f64,
    /// `d*`: the detected distance held (m).
    pub standoff: f64,
    /// Bound on both integrals (rad·s and m·s).
    pub integral_limit: f64,
    /// Steps the last detection is trusted without a new one.
    pub memory_steps: usize,
    /// Ray length (straight ahead or at ±45°) below which the obstacle rule takes over (m).
    pub avoid_distance: f64,
    /// Length of a ±45° ray below which the drone stops and turns away (m).
    pub stop_distance: f64,
}

impl Default for PursuitGains {
    fn default() -> Self {
        Self {
            kp_bearing: 1.5,
            ki_bearing: 0.1,
            kd_bearing: 0.1,
            kp_distance: 1.0,
            ki_distance: 0.05,
            kd_distance: 0.5,
            standoff: 5.0,
            integral_limit: 2.0,
            memory_steps: 8,
            avoid_distance: 2.5,
            stop_distance: 1.5,
        }
    }
}

/// The PID pursuit pilot. See the [module docs](self). Call [`Pursuit::reset`] at every
/// episode start.
#[derive(Debug, Clone, PartialEq)]
pub struct Pursuit {
    /// Gains and thresholds.
    pub gains: PursuitGains,
    /// `∫e_ψ dt` (rad·s).
    bearing_integral: f64,
    /// `∫e_d dt` (m·s).
    distance_integral: f64,
    /// Previous `(e_ψ, e_d)`, for the derivatives; `None` after a (re)acquisition.
    previous: Option<(f64, f64)>,
    /// The last detection as a world ground point `(x, y)` (m).
    last_seen: Option<[f64; 2]>,
    /// Steps since `last_seen` was detected.
    since_seen: usize,
    /// Sign of the last bearing error: the side to search toward (+1 left, −1 right).
    search_sign: f64,
    /// Side the obstacle rule is turning toward (+1 left, −1 right), while it is active.
    avoiding: Option<f64>,
}

impl Default for Pursuit {
    fn default() -> Self {
        Self::new(PursuitGains::default())
    }
}

impl Pursuit {
    /// A pilot with `gains`, reset.
    pub fn new(gains: PursuitGains) -> Self {
        Self {
            gains,
            bearing_integral: 0.0,
            distance_integral: 0.0,
            previous: None,
            last_seen: None,
            since_seen: 0,
            search_sign: 1.0,
            avoiding: None,
        }
    }

    /// Forgets the integrators, the last detection and the avoidance side (episode start).
    pub fn reset(&mut self) {
        *self = Self::new(self.gains);
    }

    /// The discrete action (`0` forward, `1` left, `2` right, `3` hover) for `obs`, a
    /// [`Tracking`](crate::Tracking) observation. Errors if `obs` is not 17 finite values.
    pub fn discrete_action(&mut self, obs: &[f32]) -> Result<usize, EnvError> {
        let (speed, rate) = self.command(obs)?;
        Ok(if rate >= 0.5 * TURN_RATE {
            TURN_LEFT
        } else if rate <= -0.5 * TURN_RATE {
            TURN_RIGHT
        } else if speed >= 0.5 * FORWARD_SPEED {
            FORWARD
        } else {
            HOVER
        })
    }

    /// The continuous action `[a₀, a₁] ∈ [-1, 1]²` for `obs`, a
    /// [`TrackingContinuous`](crate::TrackingContinuous) observation. Errors if `obs` is not 17
    /// finite values.
    pub fn continuous_action(&mut self, obs: &[f32]) -> Result<Vec<f32>, EnvError> {
        let (speed, rate) = self.command(obs)?;
        let a0 = (2.0 * speed / FORWARD_SPEED - 1.0).clamp(-1.0, 1.0);
        let a1 = (rate / TURN_RATE).clamp(-1.0, 1.0);
        Ok(vec![a0 as f32, a1 as f32])
    }

    /// The pilot's `(forward speed m/s, yaw rate rad/s)` for `obs`, updating its state.
    pub fn command(&mut self, obs: &[f32]) -> Result<(f64, f64), EnvError> {
        if obs.len() != TRACKING_OBS_DIM {
            return Err(EnvError::Invalid(format!(
                "pursuit: observation has length {}, expected {TRACKING_OBS_DIM}",
                obs.len()
            )));
        }
        if let Some((i, v)) = obs.iter().enumerate().find(|(_, v)| !v.is_finite()) {
            return Err(EnvError::Invalid(format!(
                "pursuit: observation element {i} is not finite ({v})"
            )));
        }
        let o = |i: usize| f64::from(obs[i]);
        let g = self.gains;

        // 1. Detection memory, in the world frame.
        let pos = [HALF * o(OBS_POS), HALF * o(OBS_POS + 1)];
        let (s, c) = (o(OBS_SIN_YAW), o(OBS_COS_YAW));
        if o(OBS_VISIBLE) > 0.5 {
            let (f, l) = (HALF * o(OBS_TARGET), HALF * o(OBS_TARGET + 1));
            self.last_seen = Some([pos[0] + c * f - s * l, pos[1] + s * f + c * l]);
            self.since_seen = 0;
        } else {
            self.since_seen = self.since_seen.saturating_add(1);
        }

        let (mut speed, mut rate) = match self.last_seen {
            Some(seen) if self.since_seen <= g.memory_steps => {
                // 2. PID on the bearing and the distance to the remembered target point.
                let (dx, dy) = (seen[0] - pos[0], seen[1] - pos[1]);
                let (f, l) = (c * dx + s * dy, -s * dx + c * dy);
                let e_bearing = l.atan2(f);
                let e_distance = f.hypot(l) - g.standoff;
                let lim = g.integral_limit;
                self.bearing_integral =
                    (self.bearing_integral + e_bearing * AGENT_DT).clamp(-lim, lim);
                self.distance_integral =
                    (self.distance_integral + e_distance * AGENT_DT).clamp(-lim, lim);
                let (d_bearing, d_distance) = match self.previous {
                    Some((pb, pd)) => (
                        wrap_angle(e_bearing - pb) / AGENT_DT,
                        (e_distance - pd) / AGENT_DT,
                    ),
                    None => (0.0, 0.0),
                };
                self.previous = Some((e_bearing, e_distance));
                if e_bearing != 0.0 {
                    self.search_sign = e_bearing.signum();
                }
                let rate = g.kp_bearing * e_bearing
                    + g.ki_bearing * self.bearing_integral
                    + g.kd_bearing * d_bearing;
                let speed = (g.kp_distance * e_distance
                    + g.ki_distance * self.distance_integral
                    + g.kd_distance * d_distance)
                    * e_bearing.cos().max(0.0);
                (speed, rate)
            }
            _ => {
                // 3. Search: turn in place toward the side the target was last seen on.
                self.bearing_integral = 0.0;
                self.distance_integral = 0.0;
                self.previous = None;
                (0.0, self.search_sign * TURN_RATE)
            }
        };

        // 4. Obstacle rule on the forward sector of the ray fan.
        let ray = |k: usize| RAY_RANGE * o(OBS_RAYS + k);
        let diagonal = ray(RAY_FRONT_LEFT).min(ray(RAY_FRONT_RIGHT));
        if ray(RAY_FRONT) < g.avoid_distance || diagonal < g.stop_distance {
            // 4a. Blocked ahead: turn in place toward the more open side, latched.
            let side = *self.avoiding.get_or_insert_with(|| {
                let left = ray(RAY_FRONT_LEFT) + ray(RAY_LEFT);
                let right = ray(RAY_FRONT_RIGHT) + ray(RAY_RIGHT);
                if left >= right { 1.0 } else { -1.0 }
            });
            (speed, rate) = (0.0, side * TURN_RATE);
        } else {
            self.avoiding = None;
            // 4b. Blocked on a diagonal: do not turn toward it; slide past it instead.
            let left_blocked = ray(RAY_FRONT_LEFT) < g.avoid_distance && rate > 0.0;
            let right_blocked = ray(RAY_FRONT_RIGHT) < g.avoid_distance && rate < 0.0;
            if left_blocked || right_blocked {
                (speed, rate) = (speed.max(0.5 * FORWARD_SPEED), 0.0);
            }
        }

        Ok((
            speed.clamp(0.0, FORWARD_SPEED),
            rate.clamp(-TURN_RATE, TURN_RATE),
        ))
    }
}

/// `x` wrapped into `(-π, π]`.
fn wrap_angle(x: f64) -> f64 {
    x.sin().atan2(x.cos())
}

/// What one `tracking` episode did (read from the env's info, so it works for both envs).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EpisodeStats {
    /// The env's success flag (60 s without collision, target held at least half the time).
    pub success: bool,
    /// The episode ended in a collision.
    pub collision: bool,
    /// Metres flown.
    pub path_length: f64,
    /// Time the target was held (detected within 3–8 m), seconds.
    pub held_seconds: f64,
    /// Agent steps taken.
    pub steps: usize,
}

/// Plays one episode of `env` from `reset(Some(seed))`, asking `policy` for an action on every
/// observation, and reads the outcome from the last step's info.
pub fn run_episode<E, P>(env: &mut E, seed: u64, mut policy: P) -> Result<EpisodeStats, EnvError>
where
    E: Env<Obs = Vec<f32>> + ?Sized,
    P: FnMut(&[f32]) -> Result<E::Action, EnvError>,
{
    let (mut obs, _) = env.reset(Some(seed))?;
    let mut steps = 0;
    loop {
        let action = policy(&obs)?;
        let step = env.step(&action)?;
        steps += 1;
        if step.done() {
            let info = &step.info;
            return Ok(EpisodeStats {
                success: info.success() == Some(true),
                collision: info.flag("collision") == Some(true),
                path_length: info.get("path_length").unwrap_or(0.0),
                held_seconds: info.get("held_steps").unwrap_or(0.0) * AGENT_DT,
                steps,
            });
        }
        obs = step.obs;
    }
}

/// Rates and means over a set of [`EpisodeStats`] (zeros for none).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct TrackingSummary {
    /// Episodes summarized.
    pub episodes: usize,
    /// Fraction of successful episodes.
    pub success_rate: f64,
    /// Fraction of episodes that ended in a collision.
    pub collision_rate: f64,
    /// Mean path length over all episodes (m).
    pub mean_path_length: f64,
    /// Mean path length over the successful episodes (m; 0 with none).
    pub mean_path_length_success: f64,
    /// Mean time the target was held (s).
    pub mean_held_seconds: f64,
}

impl TrackingSummary {
    /// The summary of `episodes`.
    pub fn of(episodes: &[EpisodeStats]) -> Self {
        let n = episodes.len();
        if n == 0 {
            return Self::default();
        }
        let mean =
            |f: &dyn Fn(&EpisodeStats) -> f64| episodes.iter().map(f).sum::<f64>() / n as f64;
        let successes: Vec<&EpisodeStats> = episodes.iter().filter(|e| e.success).collect();
        let mean_path_length_success = if successes.is_empty() {
            0.0
        } else {
            successes.iter().map(|e| e.path_length).sum::<f64>() / successes.len() as f64
        };
        Self {
            episodes: n,
            success_rate: mean(&|e| f64::from(u8::from(e.success))),
            collision_rate: mean(&|e| f64::from(u8::from(e.collision))),
            mean_path_length: mean(&|e| e.path_length),
            mean_path_length_success,
            mean_held_seconds: mean(&|e| e.held_seconds),
        }
    }
}
