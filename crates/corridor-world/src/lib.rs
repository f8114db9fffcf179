//! # kestrel-corridor
//!
//! Obstacle worlds for drone reinforcement learning, built from kestrel-raycast primitives:
//!
//! | env | type | what |
//! |---|---|---|
//! | `corridor-static` | [`CorridorStatic`] (`Action = usize`) | the thesis corridor (docs/papers.md §3), 6 discrete velocity actions |
//! | `corridor-static-continuous` | [`CorridorStaticContinuous`] (`Action = Vec<f32>`) | the same, `v ∈ [-1, 1]³` m/s |
//! | `corridor-dynamic` | [`CorridorDynamic`] (`Action = usize`) | moving cubes and squashed cylinders, 3 stacked frames; `corridor-dynamic-shuffled` shuffles the level order |
//! | `corridor-static-small`, `corridor-static-continuous-small`, `corridor-dynamic-small`, `corridor-dynamic-shuffled-small` | the same types | the reduced corridor of `--quick` ([`CorridorConfig::small`], [`DynamicConfig::small`]): 40 × 40 depth, two levels in 20 m |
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
    HOVER, TimeLimitRule,
};
pub use dynamic::{CorridorDynamic, DynamicConfig, MovingObstacle, MovingShape};
pub use error::CorridorError;
pub use kinematics::{FirstOrderVelocity, KinematicState};
pub use pursuit::{EpisodeStats, Pursuit, PursuitGains, TrackingSummary, run_episode};
pub use tracking::{Detector, DetectorStats, Tracking, TrackingContinuous};

/// Names of the envs this crate provides with discrete actions (for a CLI registry).
pub const DISCRETE_ENV_NAMES: [&str; 9] = [
    "corridor-static",
    "corridor-dynamic",
    "corridor-dynamic-shuffled",
    "corridor-static-truncated",
    "corridor-static-small",
    "corridor-static-truncated-small",
    "corridor-dynamic-small",
    "corridor-dynamic-shuffled-small",
    "tracking",
];

/// Names of the envs this crate provides with continuous actions (for a CLI registry).
pub const CONTINUOUS_ENV_NAMES: [&str; 7] = [
    "corridor-static-continuous",
    "corridor-static-continuous-small",
    "corridor-static-continuous-truncated",
    "corridor-static-continuous-truncated-small",
    "channel",
    "channel-progress",
    "tracking-continuous",
];

/// Every env of this crate as `(name, description, discrete actions)`, in the order the
/// CLI's registry and the Python bindings show them; the one list of their descriptions.
pub const ENV_DESCRIPTIONS: [(&str, &str, bool); 16] = [
    (
        "corridor-static",
        "thesis corridor, 4 lattice levels, 150x150 depth + state, 6 actions",
        true,
    ),
    (
        "corridor-static-continuous",
        "thesis corridor, 150x150 depth + state, velocity in [-1, 1]^3",
        false,
    ),
    (
        "corridor-dynamic",
        "thesis corridor with moving obstacles, 3 stacked depth frames, 6 actions",
        true,
    ),
    (
        "corridor-dynamic-shuffled",
        "dynamic corridor, test layout with shuffled levels",
        true,
    ),
    (
        "corridor-static-truncated",
        "corridor-static with the time limit as a truncation, bootstrapped (ours)",
        true,
    ),
    (
        "corridor-static-continuous-truncated",
        "corridor-static-continuous with the time limit as a truncation (ours)",
        false,
    ),
    (
        "corridor-static-small",
        "reduced thesis corridor (--quick): 2 levels in 20 m, 40x40 depth, 6 actions",
        true,
    ),
    (
        "corridor-static-continuous-small",
        "reduced thesis corridor (--quick), velocity in [-1, 1]^3",
        false,
    ),
    (
        "corridor-static-truncated-small",
        "corridor-static-small with the time limit as a truncation (ours)",
        true,
    ),
    (
        "corridor-static-continuous-truncated-small",
        "corridor-static-continuous-small with the time limit as a truncation (ours)",
        false,
    ),
    (
        "corridor-dynamic-small",
        "reduced dynamic corridor (--quick): 2 levels, 3 stacked 40x40 depth frames",
        true,
    ),
    (
        "corridor-dynamic-shuffled-small",
        "reduced dynamic corridor, test layout with shuffled levels",
        true,
    ),
    (
        "channel",
        "I-TD3 narrow obstacle channel, quadrotor under PID attitude control",
        false,
    ),
    (
        "channel-progress",
        "the I-TD3 channel with the baselines' symmetric progress reward",
        false,
    ),
    (
        "tracking",
        "60x60 m arena, moving ground target seen through a simulated detector",
        true,
    ),
    (
        "tracking-continuous",
        "tracking with [forward speed, yaw rate] in [-1, 1]^2 for DDPG and SAC",
        false,
    ),
];

/// The config of the static corridor called `name` (`corridor-static`,
/// `corridor-static-continuous`, their `-truncated` variants, which end a flight at the
/// time limit with [`TimeLimitRule::Truncate`], and the `-small` variants of all four), or
/// `None`.
pub fn corridor_config(name: &str) -> Option<CorridorConfig> {
    let (base, cfg) = match name.strip_suffix("-small") {
        Some(b) => (b, CorridorConfig::small()),
        None => (name, CorridorConfig::default()),
    };
    match base {
        "corridor-static" | "corridor-static-continuous" => Some(cfg),
        "corridor-static-truncated" | "corridor-static-continuous-truncated" => {
            Some(cfg.with_time_limit(TimeLimitRule::Truncate))
        }
        _ => None,
    }
}

/// The config of the dynamic corridor called `name` (`corridor-dynamic`,
/// `corridor-dynamic-shuffled` and their `-small` variants), or `None`.
pub fn dynamic_config(name: &str) -> Option<DynamicConfig> {
    match name {
        "corridor-dynamic" => Some(DynamicConfig::default()),
        "corridor-dynamic-shuffled" => Some(DynamicConfig::default().with_shuffle(true)),
        "corridor-dynamic-small" => Some(DynamicConfig::small()),
        "corridor-dynamic-shuffled-small" => Some(DynamicConfig::small().with_shuffle(true)),
        _ => None,
    }
}

/// The discrete-action env called `name` with its paper config, boxed.
pub fn make_discrete_env(name: &str) -> Option<kestrel_core::DynDiscreteEnv> {
    if name == "tracking" {
        return Some(Box::new(Tracking::paper()));
    }
    if name.starts_with("corridor-static")
        && !name.contains("continuous")
        && let Some(cfg) = corridor_config(name)
    {
        return Some(Box::new(
            CorridorStatic::new(cfg).expect("the registered configs are valid"),
        ));
    }
    dynamic_config(name).map(|cfg| {
        Box::new(CorridorDynamic::new(cfg).expect("the registered configs are valid")) as _
    })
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
        "corridor-static-continuous"
        | "corridor-static-continuous-small"
        | "corridor-static-continuous-truncated"
        | "corridor-static-continuous-truncated-small" => corridor_config(name).map(|cfg| {
            Box::new(CorridorStaticContinuous::new(cfg).expect("the registered configs are valid"))
                as _
        }),
        "channel" | "channel-progress" => make_channel(name).map(|c| Box::new(c) as _),
        "tracking-continuous" => Some(Box::new(TrackingContinuous::paper())),
        _ => None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use kestrel_core::Env;

    /// The descriptions hold every name once, with the name lists' action kind.
    #[test]
    fn descriptions_cover_every_env() {
        let mut described: Vec<(&str, bool)> =
            ENV_DESCRIPTIONS.iter().map(|d| (d.0, d.2)).collect();
        let mut named: Vec<(&str, bool)> = DISCRETE_ENV_NAMES
            .iter()
            .map(|n| (*n, true))
            .chain(CONTINUOUS_ENV_NAMES.iter().map(|n| (*n, false)))
            .collect();
        described.sort_unstable();
        named.sort_unstable();
        assert_eq!(described, named);
    }

    /// Every registered name builds an env of its kind (cheaply: only the small variants
    /// render here), and the small variants are the reduced configs.
    #[test]
    fn registered_names_build() {
        for name in DISCRETE_ENV_NAMES {
            assert!(
                corridor_config(name).is_some()
                    || dynamic_config(name).is_some()
                    || name == "tracking",
                "{name}"
            );
        }
        for name in CONTINUOUS_ENV_NAMES {
            assert!(
                make_continuous_env(name).is_some()
                    || name.ends_with("-small") && corridor_config(name).is_some(),
                "{name}"
            );
        }
        for name in [
            "corridor-static-small",
            "corridor-dynamic-small",
            "corridor-dynamic-shuffled-small",
        ] {
            let mut env = make_discrete_env(name).unwrap();
            let (obs, _) = env.reset(Some(3)).unwrap();
            let frames = if name.contains("dynamic") { 3 } else { 1 };
            assert_eq!(obs.len(), frames * 40 * 40 + 9 + 60, "{name}");
        }
        let mut env = make_continuous_env("corridor-static-continuous-small").unwrap();
        assert_eq!(env.reset(Some(3)).unwrap().0.len(), 40 * 40 + 9);
        assert!(make_discrete_env("corridor-static-continuous-small").is_none());
        assert!(make_discrete_env("nope").is_none());
        // The `-truncated` names differ from their base only in the time-limit rule.
        for name in DISCRETE_ENV_NAMES.iter().chain(&CONTINUOUS_ENV_NAMES) {
            if let Some(c) = corridor_config(name) {
                let want = if name.contains("-truncated") {
                    TimeLimitRule::Truncate
                } else {
                    TimeLimitRule::Terminal
                };
                assert_eq!(c.time_limit, want, "{name}");
                let base = corridor_config(&name.replace("-truncated", "")).unwrap();
                assert_eq!(c, base.with_time_limit(want), "{name}");
            }
        }
        let s = CorridorConfig::small();
        assert_eq!((s.corridor.levels, s.max_steps), (2, 120));
        assert!(s.validate().is_ok() && CorridorConfig::tiny().validate().is_ok());
        assert!(
            dynamic_config("corridor-dynamic-shuffled-small")
                .unwrap()
                .shuffle
        );
    }
}
