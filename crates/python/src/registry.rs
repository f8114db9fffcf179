//! The envs `kestrel_gym` knows by name: the same names, descriptions and makers as the
//! `kestrel` CLI's registry (`src/registry.rs` of the root package), built here from the
//! env crates directly, so that this crate does not depend on the CLI.

use kestrel_classic::{CartPole, MountainCarContinuous, Pendulum};
use kestrel_core::{DynContinuousEnv, DynDiscreteEnv, EnvError, wrappers::TimeLimit};

/// A built env. The classic-control envs keep their concrete types so that their state can
/// be read and set (the gymnasium-equality tests start both sides from one state).
pub enum Inner {
    /// `pendulum`.
    Pendulum(TimeLimit<Pendulum>),
    /// `cartpole`.
    CartPole(TimeLimit<CartPole>),
    /// `mountain-car-continuous`.
    MountainCar(TimeLimit<MountainCarContinuous>),
    /// Any other env with box actions.
    Continuous(DynContinuousEnv),
    /// Any other env with discrete actions.
    Discrete(DynDiscreteEnv),
}

/// Every registered env as `(name, description)`, in the CLI's display order.
pub fn entries() -> Vec<(&'static str, &'static str)> {
    let mut all = vec![
        ("pendulum", "Pendulum-v1 (gymnasium-exact), 200 steps"),
        ("cartpole", "CartPole-v1 (gymnasium-exact), 500 steps"),
        (
            "mountain-car-continuous",
            "MountainCarContinuous-v0 (gymnasium-exact), 999 steps",
        ),
    ];
    all.extend(kestrel_quad::ENV_DESCRIPTIONS);
    all.extend(
        kestrel_corridor::ENV_DESCRIPTIONS
            .iter()
            .map(|&(name, description, _)| (name, description)),
    );
    all.extend(kestrel_di::registry::ENV_DESCRIPTIONS);
    all
}

/// Builds the env registered as `name`; an unknown name lists the known ones.
pub fn build(name: &str) -> Result<Inner, EnvError> {
    match name {
        "pendulum" => return Ok(Inner::Pendulum(kestrel_classic::make_pendulum())),
        "cartpole" => return Ok(Inner::CartPole(kestrel_classic::make_cartpole())),
        "mountain-car-continuous" => {
            return Ok(Inner::MountainCar(
                kestrel_classic::make_mountain_car_continuous(),
            ));
        }
        _ => {}
    }
    if let Some(env) = kestrel_quad::make_env(name) {
        return Ok(Inner::Continuous(env));
    }
    if let Some(env) = kestrel_corridor::make_discrete_env(name) {
        return Ok(Inner::Discrete(env));
    }
    if let Some(env) = kestrel_corridor::make_continuous_env(name) {
        return Ok(Inner::Continuous(env));
    }
    if kestrel_di::registry::DISCRETE_ENV_NAMES.contains(&name) {
        return kestrel_di::registry::make_discrete(name)
            .map(Inner::Discrete)
            .map_err(EnvError::from);
    }
    if kestrel_di::registry::CONTINUOUS_ENV_NAMES.contains(&name) {
        return kestrel_di::registry::make_continuous(name)
            .map(Inner::Continuous)
            .map_err(EnvError::from);
    }
    let known: Vec<&str> = entries().iter().map(|e| e.0).collect();
    Err(EnvError::Config(format!(
        "unknown env `{name}`; known envs: {}",
        known.join(", ")
    )))
}

/// Seconds of simulated time per agent step of the corridor envs (their depth frames are
/// rendered at `1 / agent_dt` frames per second), or `None` for the other envs.
pub fn agent_dt(name: &str) -> Option<f64> {
    kestrel_corridor::corridor_config(name)
        .map(|c| c.agent_dt)
        .or_else(|| kestrel_corridor::dynamic_config(name).map(|c| c.base.agent_dt))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_entry_builds_and_names_are_unique() {
        let all = entries();
        for (name, _) in &all {
            assert!(build(name).is_ok(), "{name}");
        }
        let mut names: Vec<_> = all.iter().map(|e| e.0).collect();
        let n = names.len();
        names.sort_unstable();
        names.dedup();
        assert_eq!(names.len(), n);
    }

    /// Every name the env crates export is registered here, so that a new env in a crate
    /// cannot be forgotten by the Python bindings.
    #[test]
    fn every_crate_env_is_registered() {
        let names: Vec<_> = entries().iter().map(|e| e.0).collect();
        let crate_names = kestrel_quad::ENV_NAMES
            .iter()
            .chain(&kestrel_corridor::DISCRETE_ENV_NAMES)
            .chain(&kestrel_corridor::CONTINUOUS_ENV_NAMES)
            .chain(&kestrel_di::registry::DISCRETE_ENV_NAMES)
            .chain(&kestrel_di::registry::CONTINUOUS_ENV_NAMES);
        for name in crate_names {
            assert!(names.contains(name), "{name} is not registered");
        }
        assert_eq!(names.len(), 3 + 11 + 9 + 7 + 16);
    }

    #[test]
    fn corridor_envs_have_an_agent_step_duration() {
        // docs/papers.md §3: one action every 0.5 s.
        for name in ["corridor-static", "corridor-dynamic-shuffled-small"] {
            assert_eq!(agent_dt(name), Some(0.5), "{name}");
        }
        assert_eq!(agent_dt("pendulum"), None);
        assert_eq!(agent_dt("tracking"), None);
    }

    #[test]
    fn unknown_names_list_the_known_ones() {
        let Err(err) = build("nope") else {
            panic!("built an env called nope")
        };
        let msg = err.to_string();
        assert!(
            msg.contains("nope") && msg.contains("corridor-static"),
            "{msg}"
        );
    }
}
