//! `CartPole-v1` (gymnasium `classic_control/cartpole.py`, Euler integration).

use kestrel_core::{BoxSpace, Env, EnvError, Info, KRng, Space, Step, seed::rng_from_seed};
use rand::Rng;
use serde::{Deserialize, Serialize};

/// Constants of the cart-pole; the defaults are gymnasium's.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CartPoleConfig {
    /// Gravity (9.8).
    pub gravity: f64,
    /// Cart mass (1.0).
    pub masscart: f64,
    /// Pole mass (0.1).
    pub masspole: f64,
    /// Half the pole's length (0.5).
    pub length: f64,
    /// Push force (10.0).
    pub force_mag: f64,
    /// Time step (0.02 s).
    pub tau: f64,
    /// Pole angle at which the episode terminates (12°, in radians).
    pub theta_threshold: f64,
    /// Cart position at which the episode terminates (2.4).
    pub x_threshold: f64,
}

impl Default for CartPoleConfig {
    fn default() -> Self {
        Self {
            gravity: 9.8,
            masscart: 1.0,
            masspole: 0.1,
            length: 0.5,
            force_mag: 10.0,
            tau: 0.02,
            theta_threshold: 12.0 * 2.0 * std::f64::consts::PI / 360.0,
            x_threshold: 2.4,
        }
    }
}

/// The cart-pole balancing task. Reward 1 for every step, the terminating one included.
#[derive(Debug, Clone)]
pub struct CartPole {
    config: CartPoleConfig,
    state: [f64; 4],
    rng: KRng,
    live: bool,
    obs_space: Space,
    act_space: Space,
}

impl Default for CartPole {
    fn default() -> Self {
        Self::new(CartPoleConfig::default())
    }
}

impl CartPole {
    /// A cart-pole with the given constants.
    pub fn new(config: CartPoleConfig) -> Self {
        let big = f64::from(f32::MAX);
        let high = vec![
            config.x_threshold * 2.0,
            big,
            config.theta_threshold * 2.0,
            big,
        ];
        let low = high.iter().map(|h| -h).collect();
        let obs_space = Space::Box(BoxSpace::from_bounds(low, high).expect("valid bounds"));
        Self {
            config,
            state: [0.0; 4],
            rng: rng_from_seed(0),
            live: false,
            obs_space,
            act_space: Space::Discrete(2),
        }
    }

    /// The state `(x, ẋ, θ, θ̇)`.
    pub fn state(&self) -> [f64; 4] {
        self.state
    }

    /// Sets the state and starts an episode from it.
    pub fn set_state(&mut self, state: [f64; 4]) {
        self.state = state;
        self.live = true;
    }

    fn obs(&self) -> Vec<f32> {
        self.state.iter().map(|&v| v as f32).collect()
    }
}

impl Env for CartPole {
    type Obs = Vec<f32>;
    type Action = usize;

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
        for v in &mut self.state {
            *v = self.rng.random_range(-0.05..0.05);
        }
        self.live = true;
        Ok((self.obs(), Info::new()))
    }

    fn step(&mut self, action: &usize) -> Result<Step<Vec<f32>>, EnvError> {
        if !self.live {
            return Err(EnvError::NeedsReset);
        }
        if *action > 1 {
            return Err(EnvError::InvalidDiscreteAction {
                action: *action,
                n: 2,
            });
        }
        let c = &self.config;
        let [x, x_dot, theta, theta_dot] = self.state;
        let total_mass = c.masspole + c.masscart;
        let polemass_length = c.masspole * c.length;
        let force = if *action == 1 {
            c.force_mag
        } else {
            -c.force_mag
        };
        let (sintheta, costheta) = theta.sin_cos();
        let temp = (force + polemass_length * theta_dot * theta_dot * sintheta) / total_mass;
        let thetaacc = (c.gravity * sintheta - costheta * temp)
            / (c.length * (4.0 / 3.0 - c.masspole * costheta * costheta / total_mass));
        let xacc = temp - polemass_length * thetaacc * costheta / total_mass;
        // Euler, in gymnasium's order: positions first, from the old velocities.
        self.state = [
            x + c.tau * x_dot,
            x_dot + c.tau * xacc,
            theta + c.tau * theta_dot,
            theta_dot + c.tau * thetaacc,
        ];
        let [x, _, theta, _] = self.state;
        let terminated = x < -c.x_threshold
            || x > c.x_threshold
            || theta < -c.theta_threshold
            || theta > c.theta_threshold;
        self.live = !terminated;
        Ok(Step {
            obs: self.obs(),
            reward: 1.0,
            terminated,
            truncated: false,
            info: Info::new(),
        })
    }
}
