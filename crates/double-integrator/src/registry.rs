//! Env names for the CLI registry.
//!
//! | name | dimension | actions | scenario |
//! |---|---|---|---|
//! | `di-s1` … `di-s4` | 3-D | 6 discrete | 1–4 |
//! | `di2d-s1` … `di2d-s4` | 2-D | 4 discrete | 1–4 |
//! | `di-s1-cont` … `di-s4-cont` | 3-D | `[−1, 1]^3` | 1–4 |
//! | `di2d-s1-cont` … `di2d-s4-cont` | 2-D | `[−1, 1]^2` | 1–4 |
//!
//! The registered envs are the agent's view of each scenario, [`agent_config`]: the
//! scenario's dynamics, rewards and geometry (the paper's), with observations scaled to
//! about `[−1, 1]` and the goal and obstacle centres relative to the drone. The seed's
//! implementation notes (§IV) say that the network saw relative positions; the scaling is
//! ours. `Scenario::config` keeps the raw, absolute observations of eq. 4 and 5.

use kestrel_core::{DynContinuousEnv, DynDiscreteEnv};

use crate::env::{Continuous, Discrete, KinoEnv};
use crate::error::DiError;
use crate::scenario::{KinoConfig, Scenario};

/// The config behind a registered env: `scenario`'s config with normalized observations
/// and relative targets (see the module docs). The kinodynamic reproduction trains and
/// benchmarks on it.
pub fn agent_config<const D: usize>(scenario: Scenario) -> Result<KinoConfig<D>, DiError> {
    let mut c = scenario.config::<D>()?;
    c.normalize_obs = true;
    c.relative_targets = true;
    Ok(c)
}

/// The discrete-action env names.
pub const DISCRETE_ENV_NAMES: [&str; 8] = [
    "di-s1", "di-s2", "di-s3", "di-s4", "di2d-s1", "di2d-s2", "di2d-s3", "di2d-s4",
];

/// The continuous-action env names.
pub const CONTINUOUS_ENV_NAMES: [&str; 8] = [
    "di-s1-cont",
    "di-s2-cont",
    "di-s3-cont",
    "di-s4-cont",
    "di2d-s1-cont",
    "di2d-s2-cont",
    "di2d-s3-cont",
    "di2d-s4-cont",
];

/// Every env name (discrete first, then continuous) with a one-line description, for
/// `kestrel list`.
pub const ENV_DESCRIPTIONS: [(&str, &str); 16] = [
    (
        "di-s1",
        "3-D double integrator, scenario 1: fixed start and goal, no obstacles; 6 actions, 6-D obs",
    ),
    (
        "di-s2",
        "3-D double integrator, scenario 2: random start and goal; 6 actions, 9-D obs",
    ),
    (
        "di-s3",
        "3-D double integrator, scenario 3: random start and goal, 4 fixed boxes; 6 actions, 9-D obs",
    ),
    (
        "di-s4",
        "3-D double integrator, scenario 4: 1 random obstacle per episode; 6 actions, 12-D obs",
    ),
    (
        "di2d-s1",
        "2-D double integrator, scenario 1: fixed start and goal; 4 actions, 4-D obs",
    ),
    (
        "di2d-s2",
        "2-D double integrator, scenario 2: random start and goal; 4 actions, 6-D obs",
    ),
    (
        "di2d-s3",
        "2-D double integrator, scenario 3: 4 fixed boxes; 4 actions, 6-D obs",
    ),
    (
        "di2d-s4",
        "2-D double integrator, scenario 4: 1 random obstacle; 4 actions, 8-D obs",
    ),
    (
        "di-s1-cont",
        "3-D double integrator, scenario 1, continuous accelerations in [-1, 1]^3",
    ),
    (
        "di-s2-cont",
        "3-D double integrator, scenario 2, continuous accelerations in [-1, 1]^3",
    ),
    (
        "di-s3-cont",
        "3-D double integrator, scenario 3, continuous accelerations in [-1, 1]^3",
    ),
    (
        "di-s4-cont",
        "3-D double integrator, scenario 4, continuous accelerations in [-1, 1]^3",
    ),
    (
        "di2d-s1-cont",
        "2-D double integrator, scenario 1, continuous accelerations in [-1, 1]^2",
    ),
    (
        "di2d-s2-cont",
        "2-D double integrator, scenario 2, continuous accelerations in [-1, 1]^2",
    ),
    (
        "di2d-s3-cont",
        "2-D double integrator, scenario 3, continuous accelerations in [-1, 1]^2",
    ),
    (
        "di2d-s4-cont",
        "2-D double integrator, scenario 4, continuous accelerations in [-1, 1]^2",
    ),
];

/// A parsed env name.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct EnvName {
    /// 2 or 3.
    pub dim: usize,
    /// The scenario.
    pub scenario: Scenario,
    /// Continuous actions (`-cont`).
    pub continuous: bool,
}

impl EnvName {
    /// Parses `di-sN`, `di2d-sN`, with an optional `-cont` suffix.
    pub fn parse(name: &str) -> Option<Self> {
        let (base, continuous) = match name.strip_suffix("-cont") {
            Some(b) => (b, true),
            None => (name, false),
        };
        let (dim, rest) = if let Some(r) = base.strip_prefix("di2d-s") {
            (2, r)
        } else {
            (3, base.strip_prefix("di-s")?)
        };
        let n: usize = rest.parse().ok()?;
        if rest.len() != 1 {
            return None;
        }
        Some(Self {
            dim,
            scenario: Scenario::from_number(n)?,
            continuous,
        })
    }
}

fn unknown(name: &str, names: &[&str]) -> DiError {
    DiError::config(
        "env",
        format!("unknown env `{name}`; known: {}", names.join(", ")),
    )
}

/// Builds a discrete-action env by name (see [`DISCRETE_ENV_NAMES`]).
pub fn make_discrete(name: &str) -> Result<DynDiscreteEnv, DiError> {
    match EnvName::parse(name) {
        Some(EnvName {
            dim: 2,
            scenario,
            continuous: false,
        }) => Ok(Box::new(KinoEnv::<2, Discrete>::new(agent_config(
            scenario,
        )?)?)),
        Some(EnvName {
            dim: 3,
            scenario,
            continuous: false,
        }) => Ok(Box::new(KinoEnv::<3, Discrete>::new(agent_config(
            scenario,
        )?)?)),
        _ => Err(unknown(name, &DISCRETE_ENV_NAMES)),
    }
}

/// Builds a continuous-action env by name (see [`CONTINUOUS_ENV_NAMES`]).
pub fn make_continuous(name: &str) -> Result<DynContinuousEnv, DiError> {
    match EnvName::parse(name) {
        Some(EnvName {
            dim: 2,
            scenario,
            continuous: true,
        }) => Ok(Box::new(KinoEnv::<2, Continuous>::new(agent_config(
            scenario,
        )?)?)),
        Some(EnvName {
            dim: 3,
            scenario,
            continuous: true,
        }) => Ok(Box::new(KinoEnv::<3, Continuous>::new(agent_config(
            scenario,
        )?)?)),
        _ => Err(unknown(name, &CONTINUOUS_ENV_NAMES)),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use kestrel_core::Env;

    #[test]
    fn every_name_builds_with_the_right_spaces() {
        for name in DISCRETE_ENV_NAMES {
            let env = make_discrete(name).unwrap();
            let p = EnvName::parse(name).unwrap();
            assert_eq!(env.action_space().as_discrete(), Some(2 * p.dim));
            assert!(make_continuous(name).is_err());
        }
        for name in CONTINUOUS_ENV_NAMES {
            let env = make_continuous(name).unwrap();
            let p = EnvName::parse(name).unwrap();
            assert_eq!(env.action_space().flat_dim(), p.dim);
            assert!(make_discrete(name).is_err());
        }
        let dims: Vec<usize> = DISCRETE_ENV_NAMES
            .iter()
            .map(|n| make_discrete(n).unwrap().observation_space().flat_dim())
            .collect();
        assert_eq!(dims, [6, 9, 9, 12, 4, 6, 6, 8]);
        let described: Vec<&str> = ENV_DESCRIPTIONS.iter().map(|d| d.0).collect();
        let mut all = DISCRETE_ENV_NAMES.to_vec();
        all.extend(CONTINUOUS_ENV_NAMES);
        assert_eq!(described, all);
        for bad in ["di-s5", "di-s0", "di-s11", "di3d-s1", "di-s1-con", ""] {
            assert!(EnvName::parse(bad).is_none(), "{bad}");
            assert!(matches!(
                make_discrete(bad),
                Err(DiError::Config { field: "env", .. })
            ));
        }
    }
}
