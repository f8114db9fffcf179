//! The cascaded PID as a baseline agent on the rotor-speed tasks.
//!
//! The PID reads the true simulator state (position, velocity, attitude, body rates), as
//! a flight controller with an IMU and a position fix would; it does not see only the
//! agent's observation. It updates once per agent step and its rotor speeds are held for
//! the action repeat, like an agent's action.

use kestrel_core::{Env, EnvError};
use nalgebra::Vector3;

use crate::control::{CascadeConfig, CascadePid};
use crate::error::QuadError;
use crate::hover::CrazyflieHoverEnv;
use crate::params::QuadParams;
use crate::target::{EPISODE_RMSE, QuadTargetEnv, TRACKING_RMSE, normalize_rotor_speeds};

/// A PID position controller that emits normalized rotor-speed actions.
#[derive(Debug, Clone, PartialEq)]
pub struct PidAgent {
    pid: CascadePid,
    params: QuadParams,
    period: f64,
}

impl PidAgent {
    /// A PID agent for `params` updating every `period` seconds, with gains from
    /// [`CascadeConfig::for_period`].
    pub fn new(params: &QuadParams, period: f64) -> Result<Self, QuadError> {
        let pid = CascadePid::new(params, CascadeConfig::for_period(period))?;
        Ok(Self {
            pid,
            params: *params,
            period,
        })
    }

    /// Clears the integrators (call at every episode start).
    pub fn reset(&mut self) {
        self.pid.reset();
    }

    /// The normalized action that flies `state` toward `target` with heading 0.
    pub fn act(&mut self, state: &crate::QuadState, target: &Vector3<f64>) -> Vec<f32> {
        let omega = self.pid.position_control(state, target, 0.0, self.period);
        normalize_rotor_speeds(&omega, &self.params).to_vec()
    }
}

/// What the PID baseline achieved over a set of episodes.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BaselineReport {
    /// Episodes played.
    pub episodes: usize,
    /// Fraction of episodes with the success flag.
    pub success_rate: f64,
    /// Mean over episodes of the tracking RMSE over the success window (m).
    pub tracking_rmse: f64,
    /// Mean over episodes of the RMSE over the whole episode (m).
    pub episode_rmse: f64,
    /// Mean undiscounted return.
    pub mean_return: f64,
}

/// Plays `episodes` episodes of `quad-target` with the PID baseline, resetting with seeds
/// `seed, seed + 1, …`.
pub fn evaluate_pid_on_target(
    env: &mut QuadTargetEnv,
    episodes: usize,
    seed: u64,
) -> Result<BaselineReport, EnvError> {
    let mut agent = PidAgent::new(&env.config().params, env.agent_dt())?;
    let (mut wins, mut rmse, mut ep_rmse, mut ret) = (0usize, 0.0, 0.0, 0.0);
    for e in 0..episodes {
        env.reset(Some(seed.wrapping_add(e as u64)))?;
        agent.reset();
        loop {
            let target = env.target();
            let action = agent.act(env.state(), &target);
            let step = env.step(&action)?;
            ret += step.reward;
            if step.done() {
                wins += usize::from(step.info.success() == Some(true));
                rmse += step.info.get(TRACKING_RMSE).unwrap_or(f64::NAN);
                ep_rmse += step.info.get(EPISODE_RMSE).unwrap_or(f64::NAN);
                break;
            }
        }
    }
    let n = episodes.max(1) as f64;
    Ok(BaselineReport {
        episodes,
        success_rate: wins as f64 / n,
        tracking_rmse: rmse / n,
        episode_rmse: ep_rmse / n,
        mean_return: ret / n,
    })
}

/// Plays `episodes` episodes of `quad-hover-crazyflie` with the PID baseline. The
/// tracking RMSE fields hold the mean final distance to the set point.
pub fn evaluate_pid_on_hover(
    env: &mut CrazyflieHoverEnv,
    episodes: usize,
    seed: u64,
) -> Result<BaselineReport, EnvError> {
    let mut agent = PidAgent::new(&env.config().params, env.config().dt)?;
    let (mut wins, mut dist, mut ret) = (0usize, 0.0, 0.0);
    for e in 0..episodes {
        env.reset(Some(seed.wrapping_add(e as u64)))?;
        agent.reset();
        loop {
            let target = env.target();
            let action = agent.act(env.state(), &target);
            let step = env.step(&action)?;
            ret += step.reward;
            if step.done() {
                wins += usize::from(step.info.success() == Some(true));
                dist += (env.state().position - target).norm();
                break;
            }
        }
    }
    let n = episodes.max(1) as f64;
    Ok(BaselineReport {
        episodes,
        success_rate: wins as f64 / n,
        tracking_rmse: dist / n,
        episode_rmse: dist / n,
        mean_return: ret / n,
    })
}
