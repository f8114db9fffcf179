//! # kestrel-classic
//!
//! The sanity problems of every learner, reproducing gymnasium 1.x step for step: the
//! same constants, integration order, rewards, bounds and termination.
//!
//! | env | gymnasium id | obs | action | episode |
//! |---|---|---|---|---|
//! | [`Pendulum`] | `Pendulum-v1` | `[cos θ, sin θ, θ̇]` | torque in [−2, 2] | 200 steps, never terminates |
//! | [`CartPole`] | `CartPole-v1` | `[x, ẋ, θ, θ̇]` | push left (0) or right (1) | 500 steps; terminates when \|x\| > 2.4 or \|θ\| > 12° |
//! | [`MountainCarContinuous`] | `MountainCarContinuous-v0` | `[position, velocity]` | force in [−1, 1] | 999 steps; terminates at position ≥ 0.45 |
//!
//! `make_*` functions wrap each env in the [`TimeLimit`] gymnasium registers it with.
//!
//! ```
//! use kestrel_core::Env;
//!
//! let mut env = kestrel_classic::make_pendulum();
//! let (obs, _) = env.reset(Some(0))?;
//! assert_eq!(obs.len(), 3);
//! let step = env.step(&vec![0.5])?;
//! assert!(step.reward <= 0.0);
//! kestrel_core::check_env(&mut env, 0)?;
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```
//!
//! Differences from gymnasium: the random starts come from Kestrel's seeded ChaCha8
//! generator, not NumPy's PCG64, so the same seed gives a different (but equally
//! distributed) start. A `step` after the end of an episode is an error rather than a
//! warning, and so is a NaN action or one of the wrong length. Out-of-range continuous
//! actions are clipped, as gymnasium does.
#![warn(missing_docs)]

mod cartpole;
mod mountain_car;
mod pendulum;

pub use cartpole::{CartPole, CartPoleConfig};
pub use mountain_car::{MountainCarConfig, MountainCarContinuous};
pub use pendulum::{Pendulum, PendulumConfig};

use kestrel_core::EnvError;
use kestrel_core::wrappers::TimeLimit;

/// `Pendulum-v1`: the pendulum with its 200-step limit.
pub fn make_pendulum() -> TimeLimit<Pendulum> {
    TimeLimit::new(Pendulum::default(), 200).expect("200 is a valid limit")
}

/// `CartPole-v1`: the cart-pole with its 500-step limit.
pub fn make_cartpole() -> TimeLimit<CartPole> {
    TimeLimit::new(CartPole::default(), 500).expect("500 is a valid limit")
}

/// `MountainCarContinuous-v0`: the continuous mountain car with its 999-step limit.
pub fn make_mountain_car_continuous() -> TimeLimit<MountainCarContinuous> {
    TimeLimit::new(MountainCarContinuous::default(), 999).expect("999 is a valid limit")
}

/// Checks a one-element continuous action: the length and finiteness (the value is
/// clipped by the env, as in gymnasium).
pub(crate) fn scalar_action(action: &[f32]) -> Result<f32, EnvError> {
    match action {
        [a] if a.is_finite() => Ok(*a),
        [a] => Err(EnvError::NonFiniteAction {
            index: 0,
            value: f64::from(*a),
        }),
        _ => Err(EnvError::ActionShape {
            expected: 1,
            got: action.len(),
        }),
    }
}
