//! # kestrel-corridor
//!
//! Obstacle worlds for drone reinforcement learning, built from kestrel-raycast primitives:
//!
//! | env | type | what |
//! |---|---|---|
//! | `corridor-static` | [`CorridorStatic`] (`Action = usize`) | the thesis corridor (docs/papers.md §3), 6 discrete velocity actions |
//! | `corridor-static-continuous` | [`CorridorStaticContinuous`] (`Action = Vec<f32>`) | the same, `v ∈ [-1, 1]³` m/s |
//! | `corridor-dynamic` | [`CorridorDynamic`] (`Action = usize`) | moving cubes and squashed cylinders, 3 stacked frames; `corridor-dynamic-shuffled` shuffles the level order |
//! | `tracking` | [`Tracking`] (`Action = usize`) | docs/papers.md §5: a 60 × 60 m arena, a moving ground target and the simulated detector |
//! | `tracking-continuous` | [`TrackingContinuous`] (`Action = Vec<f32>`) | the same, `[forward speed, yaw rate] ∈ [-1, 1]²` for DDPG and SAC |
//! | `channel` | [`Channel`] (`Action = Vec<f32>`) | the I-TD3 obstacle channel (docs/papers.md §1), seed quadcopter under the PID attitude interface |
//! | `channel-progress` | [`Channel`] (`Action = Vec<f32>`) | `channel` with the baselines' symmetric progress reward ([`ChannelReward::Progress`]) |
//!
//! Observations are flat `Vec<f32>` laid out as the env's `Space::Tuple` declares: the depth
//! frame first, then the vector part (see [`corridor`]). The drone is a sphere; each agent step
//! is cut into straight segments swept exactly against the scene, so nothing tunnels through a
//! 1 m column.
//!
//! Equations: the first-order velocity response `v̇ = (c − v)/τ` solved in closed form
//! ([`kinematics`]); the per-axis goal distance (thesis eq. 4.1); the movement reward
//! `(d_prev − d_cur) − d_pos` (eq. 4.2) and Table 4.3's terminal and hover rewards.
//!
//! ```
//! use kestrel_core::Env;
//! use kestrel_corridor::{CorridorConfig, CorridorStatic};
//!
//! // A small 16 x 16 camera keeps the example fast; the thesis uses 150 x 150.
//! let mut env = CorridorStatic::new(CorridorConfig::default().with_resolution(16, 16))?;
//! let (obs, _) = env.reset(Some(7))?;
//! assert_eq!(obs.len(), 16 * 16 + 9 + 10 * 6);
//! let mut last = None;
//! for _ in 0..40 {
//!     let step = env.step(&0)?; // forward at 1 m/s
//!     let done = step.done();
//!     last = Some(step);
//!     if done { break; }
//! }
//! // 40 forward steps (20 s) cover at most 20 m: the drone is at or before level 1.
//! assert!(env.position().x < 2.5 + 20.0);
//! assert!(last.unwrap().info.get("level").unwrap() <= 1.0);
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```
#![warn(missing_docs)]

pub mod channel;
pub mod corridor;
pub mod dataset;
pub mod dynamic;
mod error;
pub mod kinematics;
pub mod pursuit;
pub mod scripted;
pub mod tracking;
pub mod viz;

pub use channel::{
    CHANNEL_FAN_SPAN, CHANNEL_OBS_DIM, Channel, ChannelConfig, ChannelPart, ChannelReward,
    ChannelRow,
};
pub use corridor::{
    CorridorConfig, CorridorRewards, CorridorStatic, CorridorStaticContinuous, DISCRETE_ACTIONS,
    HOVER,
};
pub use dynamic::{CorridorDynamic, DynamicConfig, MovingObstacle, MovingShape};
pub use error::CorridorError;
pub use kinematics::{FirstOrderVelocity, KinematicState};
pub use pursuit::{EpisodeStats, Pursuit, PursuitGains, TrackingSummary, run_episode};
pub use tracking::{Detector, DetectorStats, Tracking, TrackingContinuous};

/// Names of the envs this crate provides with discrete actions (for a CLI registry).
pub const DISCRETE_ENV_NAMES: [&str; 4] = [
    "corridor-static",
    "corridor-dynamic",
    "corridor-dynamic-shuffled",
    "tracking",
];

/// Names of the envs this crate provides with continuous actions (for a CLI registry).
pub const CONTINUOUS_ENV_NAMES: [&str; 4] = [
    "corridor-static-continuous",
    "channel",
    "channel-progress",
    "tracking-continuous",
];

/// The discrete-action env called `name` with its paper config, boxed.
pub fn make_discrete_env(name: &str) -> Option<kestrel_core::DynDiscreteEnv> {
    match name {
        "corridor-static" => Some(Box::new(CorridorStatic::paper())),
        "corridor-dynamic" => Some(Box::new(CorridorDynamic::paper())),
        "tracking" => Some(Box::new(Tracking::paper())),
        "corridor-dynamic-shuffled" => Some(Box::new(
            CorridorDynamic::new(DynamicConfig::default().with_shuffle(true))
                .expect("the default config is valid"),
        )),
        _ => None,
    }
}

/// The registered channel env called `name` (`channel` or `channel-progress`), unboxed, for
/// evaluations that look at its scene and state.
pub fn make_channel(name: &str) -> Option<Channel> {
    let cfg = match name {
        "channel" => ChannelConfig::default(),
        "channel-progress" => ChannelConfig {
            reward: ChannelReward::Progress,
            ..ChannelConfig::default()
        },
        _ => return None,
    };
    Some(Channel::new(cfg).expect("the registered configs are valid"))
}

/// The continuous-action env called `name` with its paper config, boxed.
pub fn make_continuous_env(name: &str) -> Option<kestrel_core::DynContinuousEnv> {
    match name {
        "corridor-static-continuous" => Some(Box::new(CorridorStaticContinuous::paper())),
        "channel" | "channel-progress" => make_channel(name).map(|c| Box::new(c) as _),
        "tracking-continuous" => Some(Box::new(TrackingContinuous::paper())),
        _ => None,
    }
}
