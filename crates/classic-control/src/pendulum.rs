//! `Pendulum-v1` (gymnasium `classic_control/pendulum.py`).

use std::f64::consts::PI;

use kestrel_core::{BoxSpace, Env, EnvError, Info, KRng, Space, Step, seed::rng_from_seed};
use rand::Rng;
use serde::{Deserialize, Serialize};

use crate::scalar_action;

/// Constants of the pendulum; the defaults are gymnasium's.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PendulumConfig {
    /// Gravity (10.0).
    pub g: f64,
    /// Mass (1.0).
    pub m: f64,
    /// Length (1.0).
    pub l: f64,
    /// Time step (0.05 s).
    pub dt: f64,
    /// Maximum angular speed (8.0).
    pub max_speed: f64,
    /// Maximum torque (2.0).
    pub max_torque: f32,
}

impl Default for PendulumConfig {
    fn default() -> Self {
        Self {
            g: 10.0,
            m: 1.0,
            l: 1.0,
            dt: 0.05,
            max_speed: 8.0,
            max_torque: 2.0,
        }
    }
}

/// The inverted pendulum swing-up. State `(θ, θ̇)` in f64; reward
/// `−(angle_normalize(θ)² + 0.1 θ̇² + 0.001 u²)`; semi-implicit Euler:
/// `θ̇ ← clip(θ̇ + (3g/(2l) sin θ + 3/(m l²) u) dt, ±8)`, then `θ ← θ + θ̇ dt`.
#[derive(Debug, Clone)]
pub struct Pendulum {
    config: PendulumConfig,
    state: [f64; 2],
    rng: KRng,
    live: bool,
    obs_space: Space,
    act_space: Space,
}

impl Default for Pendulum {
    fn default() -> Self {
        Self::new(PendulumConfig::default())
    }
}

/// `((x + π) mod 2π) − π` with Python's floor modulo.
fn angle_normalize(x: f64) -> f64 {
    (x + PI).rem_euclid(2.0 * PI) - PI
}

impl Pendulum {
    /// A pendulum with the given constants.
    pub fn new(config: PendulumConfig) -> Self {
        let s = config.max_speed;
        let t = f64::from(config.max_torque);
        let obs_space = Space::Box(
            BoxSpace::from_bounds(vec![-1.0, -1.0, -s], vec![1.0, 1.0, s]).expect("valid bounds"),
        );
        let act_space = Space::Box(BoxSpace::uniform(1, -t, t).expect("valid bounds"));
        Self {
            config,
            state: [0.0; 2],
            rng: rng_from_seed(0),
            live: false,
            obs_space,
            act_space,
        }
    }

    /// The state `(θ, θ̇)`.
    pub fn state(&self) -> [f64; 2] {
        self.state
    }

    /// Sets the state (for tests and scripted starts) and starts an episode from it.
    pub fn set_state(&mut self, state: [f64; 2]) {
        self.state = state;
        self.live = true;
    }

    fn obs(&self) -> Vec<f32> {
        let [th, thdot] = self.state;
        vec![th.cos() as f32, th.sin() as f32, thdot as f32]
    }
}

impl Env for Pendulum {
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
        self.state = [
            self.rng.random_range(-PI..PI),
            self.rng.random_range(-1.0..1.0),
        ];
        self.live = true;
        Ok((self.obs(), Info::new()))
    }

    fn step(&mut self, action: &Vec<f32>) -> Result<Step<Vec<f32>>, EnvError> {
        if !self.live {
            return Err(EnvError::NeedsReset);
        }
        let c = &self.config;
        // The action is f32, as in gymnasium, and the products with it are taken in f32.
        let u = scalar_action(action)?.clamp(-c.max_torque, c.max_torque);
        let [th, thdot] = self.state;
        let costs =
            angle_normalize(th).powi(2) + 0.1 * thdot.powi(2) + f64::from(0.001f32 * (u * u));
        let torque = f64::from((3.0 / (c.m * c.l * c.l)) as f32 * u);
        let newthdot = (thdot + (3.0 * c.g / (2.0 * c.l) * th.sin() + torque) * c.dt)
            .clamp(-c.max_speed, c.max_speed);
        let newth = th + newthdot * c.dt;
        self.state = [newth, newthdot];
        Ok(Step {
            obs: self.obs(),
            reward: -costs,
            terminated: false,
            truncated: false,
            info: Info::new(),
        })
    }
}
