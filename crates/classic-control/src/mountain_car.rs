//! `MountainCarContinuous-v0` (gymnasium `classic_control/continuous_mountain_car.py`).

use kestrel_core::{BoxSpace, Env, EnvError, Info, KRng, Space, Step, seed::rng_from_seed};
use rand::Rng;
use serde::{Deserialize, Serialize};

use crate::scalar_action;

/// Constants of the continuous mountain car; the defaults are gymnasium's.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MountainCarConfig {
    /// Leftmost position (−1.2).
    pub min_position: f32,
    /// Rightmost position (0.6).
    pub max_position: f32,
    /// Maximum speed (0.07).
    pub max_speed: f32,
    /// Goal position (0.45).
    pub goal_position: f32,
    /// Minimum velocity at the goal (0.0).
    pub goal_velocity: f32,
    /// Engine power (0.0015).
    pub power: f32,
}

impl Default for MountainCarConfig {
    fn default() -> Self {
        Self {
            min_position: -1.2,
            max_position: 0.6,
            max_speed: 0.07,
            goal_position: 0.45,
            goal_velocity: 0.0,
            power: 0.0015,
        }
    }
}

/// The continuous mountain car: drive an underpowered car up the right hill.
/// Reward `100·[goal] − 0.1·a²` with `a` the raw action.
///
/// Gymnasium stores this env's state in f32 and computes its steps in f32; so does
/// this implementation (gymnasium's first step after a reset is in f64, a difference
/// below 1e-7).
#[derive(Debug, Clone)]
pub struct MountainCarContinuous {
    config: MountainCarConfig,
    state: [f32; 2],
    rng: KRng,
    live: bool,
    obs_space: Space,
    act_space: Space,
}

impl Default for MountainCarContinuous {
    fn default() -> Self {
        Self::new(MountainCarConfig::default())
    }
}

impl MountainCarContinuous {
    /// A mountain car with the given constants.
    pub fn new(config: MountainCarConfig) -> Self {
        let low = vec![f64::from(config.min_position), -f64::from(config.max_speed)];
        let high = vec![f64::from(config.max_position), f64::from(config.max_speed)];
        let obs_space = Space::Box(BoxSpace::from_bounds(low, high).expect("valid bounds"));
        let act_space = Space::Box(BoxSpace::uniform(1, -1.0, 1.0).expect("valid bounds"));
        Self {
            config,
            state: [0.0; 2],
            rng: rng_from_seed(0),
            live: false,
            obs_space,
            act_space,
        }
    }

    /// The state `(position, velocity)`.
    pub fn state(&self) -> [f32; 2] {
        self.state
    }

    /// Sets the state and starts an episode from it.
    pub fn set_state(&mut self, state: [f32; 2]) {
        self.state = state;
        self.live = true;
    }
}

impl Env for MountainCarContinuous {
    type Obs = Vec<f32>;
    type Action = Vec<f32>;

    fn observation_space(&self) -> &Space {
        &self.obs_space
    }

    fn action_space(&self) -> &Space {
        &self.act_space
    }

    fn reset(&mut self, seed: Option<u64>) -> Result<(Vec<f32>, Info), EnvError> {
        if let Some(s) = seed {
            self.rng = rng_from_seed(s);
        }
        self.state = [self.rng.random_range(-0.6f64..-0.4) as f32, 0.0];
        self.live = true;
        Ok((self.state.to_vec(), Info::new()))
    }

    fn step(&mut self, action: &Vec<f32>) -> Result<Step<Vec<f32>>, EnvError> {
        if !self.live {
            return Err(EnvError::NeedsReset);
        }
        let c = &self.config;
        let a = scalar_action(action)?;
        let force = a.clamp(-1.0, 1.0);
        let [mut position, mut velocity] = self.state;
        // math.cos is taken in f64 of the f32 argument, then rounded back to f32.
        let gravity = (0.0025 * f64::from(3.0 * position).cos()) as f32;
        velocity += force * c.power - gravity;
        velocity = velocity.clamp(-c.max_speed, c.max_speed);
        position += velocity;
        position = position.clamp(c.min_position, c.max_position);
        if position == c.min_position && velocity < 0.0 {
            velocity = 0.0;
        }
        let terminated = position >= c.goal_position && velocity >= c.goal_velocity;
        let reward = if terminated { 100.0 } else { 0.0 } - f64::from(a).powi(2) * 0.1;
        self.state = [position, velocity];
        self.live = !terminated;
        let mut info = Info::new();
        if terminated {
            info.insert_flag(Info::SUCCESS, true);
        }
        Ok(Step {
            obs: self.state.to_vec(),
            reward,
            terminated,
            truncated: false,
            info,
        })
    }
}
