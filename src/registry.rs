//! The registry of environments the CLI knows by name.
//!
//! Each entry builds a fresh, boxed env. Envs with box actions and envs with discrete
//! actions are boxed behind different trait objects; [`AnyEnv`] holds either.

use std::time::{Duration, Instant};

use kestrel_core::{
    CheckError, CheckReport, DynContinuousEnv, DynDiscreteEnv, Env, EnvError, KRng, Space,
    SpaceValue, check_env, seed::rng_from_seed,
};
use thiserror::Error;

/// A registered env, with box or discrete actions.
#[non_exhaustive]
pub enum AnyEnv {
    /// Box actions (`Vec<f32>`).
    Continuous(DynContinuousEnv),
    /// Discrete actions (`usize`).
    Discrete(DynDiscreteEnv),
}

impl std::fmt::Debug for AnyEnv {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let kind = match self {
            AnyEnv::Continuous(_) => "Continuous",
            AnyEnv::Discrete(_) => "Discrete",
        };
        f.debug_struct("AnyEnv")
            .field("kind", &kind)
            .field("observation_space", self.observation_space())
            .finish()
    }
}

/// Throughput measured by [`AnyEnv::bench`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Throughput {
    /// Steps taken.
    pub steps: u64,
    /// Episodes finished.
    pub episodes: u64,
    /// Wall time.
    pub seconds: f64,
}

impl Throughput {
    /// Steps per second.
    pub fn steps_per_second(&self) -> f64 {
        self.steps as f64 / self.seconds.max(1e-12)
    }
}

impl AnyEnv {
    /// The observation space.
    pub fn observation_space(&self) -> &Space {
        match self {
            AnyEnv::Continuous(e) => e.observation_space(),
            AnyEnv::Discrete(e) => e.observation_space(),
        }
    }

    /// The action space.
    pub fn action_space(&self) -> &Space {
        match self {
            AnyEnv::Continuous(e) => e.action_space(),
            AnyEnv::Discrete(e) => e.action_space(),
        }
    }

    /// Runs [`check_env`] on the env.
    pub fn check(&mut self, seed: u64) -> Result<CheckReport, CheckError> {
        match self {
            AnyEnv::Continuous(e) => check_env(e.as_mut(), seed),
            AnyEnv::Discrete(e) => check_env(e.as_mut(), seed),
        }
    }

    /// Steps the env with uniformly random actions for `steps` steps or until `budget`
    /// has passed, whichever comes first, resetting at the end of every episode.
    pub fn bench(
        &mut self,
        steps: u64,
        budget: Duration,
        seed: u64,
    ) -> Result<Throughput, EnvError> {
        let mut rng = rng_from_seed(seed);
        match self {
            AnyEnv::Continuous(e) => bench_env(e.as_mut(), steps, budget, seed, &mut rng),
            AnyEnv::Discrete(e) => bench_env(e.as_mut(), steps, budget, seed, &mut rng),
        }
    }
}

fn bench_env<E>(
    env: &mut E,
    steps: u64,
    budget: Duration,
    seed: u64,
    rng: &mut KRng,
) -> Result<Throughput, EnvError>
where
    E: Env + ?Sized,
    E::Action: SpaceValue,
{
    // Actions are drawn up front so that the timing measures the env, not the sampler.
    let pool: Vec<E::Action> = (0..1024)
        .map(|_| E::Action::sample_from(env.action_space(), rng))
        .collect::<Option<_>>()
        .ok_or_else(|| {
            EnvError::Invalid("the action space does not match the env's action type".into())
        })?;
    env.reset(Some(seed))?;
    let start = Instant::now();
    let (mut n, mut episodes) = (0u64, 0u64);
    while n < steps {
        if env.step(&pool[(n % 1024) as usize])?.done() {
            episodes += 1;
            env.reset(None)?;
        }
        n += 1;
        if n % 256 == 0 && start.elapsed() > budget {
            break;
        }
    }
    Ok(Throughput {
        steps: n,
        episodes,
        seconds: start.elapsed().as_secs_f64(),
    })
}

/// A registry entry.
#[derive(Debug, Clone, Copy)]
pub struct EnvEntry {
    /// The name the CLI uses.
    pub name: &'static str,
    /// One line about the env.
    pub description: &'static str,
    /// Builds a fresh env; receives the entry's name.
    pub make: fn(&str) -> Result<AnyEnv, EnvError>,
}

/// An error looking up an env.
#[derive(Debug, Error)]
#[non_exhaustive]
pub enum RegistryError {
    /// No env of that name.
    #[error("unknown env `{name}`; known envs: {known}")]
    UnknownEnv {
        /// The name asked for.
        name: String,
        /// The registered names.
        known: String,
    },
    /// The env could not be built.
    #[error("could not build env `{name}`: {source}")]
    Build {
        /// The env's name.
        name: String,
        /// Why.
        source: EnvError,
    },
}

/// Boxes an env with box actions.
pub fn continuous<E>(env: E) -> AnyEnv
where
    E: Env<Obs = Vec<f32>, Action = Vec<f32>> + Send + 'static,
{
    AnyEnv::Continuous(Box::new(env))
}

/// Boxes an env with discrete actions.
pub fn discrete<E>(env: E) -> AnyEnv
where
    E: Env<Obs = Vec<f32>, Action = usize> + Send + 'static,
{
    AnyEnv::Discrete(Box::new(env))
}

/// A `quad-target` or `quad-hover-crazyflie` variant by name ([`kestrel_quad::make_env`]).
fn quad_target(name: &str) -> Result<AnyEnv, EnvError> {
    kestrel_quad::make_env(name)
        .map(AnyEnv::Continuous)
        .ok_or_else(|| EnvError::Config(format!("no quad-target or quad-hover variant {name}")))
}

/// Every registered env, in display order.
pub fn envs() -> Vec<EnvEntry> {
    let mut all = vec![
        EnvEntry {
            name: "pendulum",
            description: "Pendulum-v1 (gymnasium-exact), 200 steps",
            make: |_| Ok(continuous(kestrel_classic::make_pendulum())),
        },
        EnvEntry {
            name: "cartpole",
            description: "CartPole-v1 (gymnasium-exact), 500 steps",
            make: |_| Ok(discrete(kestrel_classic::make_cartpole())),
        },
        EnvEntry {
            name: "mountain-car-continuous",
            description: "MountainCarContinuous-v0 (gymnasium-exact), 999 steps",
            make: |_| Ok(continuous(kestrel_classic::make_mountain_car_continuous())),
        },
    ];
    for (name, description) in kestrel_quad::ENV_DESCRIPTIONS {
        all.push(EnvEntry {
            name,
            description,
            make: quad_target,
        });
    }
    for (name, description, discrete) in kestrel_corridor::ENV_DESCRIPTIONS {
        let make: fn(&str) -> Result<AnyEnv, EnvError> = if discrete {
            |n| {
                kestrel_corridor::make_discrete_env(n)
                    .map(AnyEnv::Discrete)
                    .ok_or_else(|| EnvError::Config(format!("no corridor env {n}")))
            }
        } else {
            |n| {
                kestrel_corridor::make_continuous_env(n)
                    .map(AnyEnv::Continuous)
                    .ok_or_else(|| EnvError::Config(format!("no corridor env {n}")))
            }
        };
        all.push(EnvEntry {
            name,
            description,
            make,
        });
    }
    for (name, description) in kestrel_di::registry::ENV_DESCRIPTIONS {
        let make: fn(&str) -> Result<AnyEnv, EnvError> = if name.ends_with("-cont") {
            |n| {
                kestrel_di::registry::make_continuous(n)
                    .map(AnyEnv::Continuous)
                    .map_err(EnvError::from)
            }
        } else {
            |n| {
                kestrel_di::registry::make_discrete(n)
                    .map(AnyEnv::Discrete)
                    .map_err(EnvError::from)
            }
        };
        all.push(EnvEntry {
            name,
            description,
            make,
        });
    }
    all
}

/// Builds the env registered as `name`.
pub fn make_env(name: &str) -> Result<AnyEnv, RegistryError> {
    let all = envs();
    let entry = all
        .iter()
        .find(|e| e.name == name)
        .ok_or_else(|| RegistryError::UnknownEnv {
            name: name.to_string(),
            known: all.iter().map(|e| e.name).collect::<Vec<_>>().join(", "),
        })?;
    (entry.make)(entry.name).map_err(|source| RegistryError::Build {
        name: name.to_string(),
        source,
    })
}

/// A short description of a space, for listings: `Box(3) [-1, 1]…`, `Discrete(2)`.
pub fn describe_space(space: &Space) -> String {
    match space {
        Space::Box(b) => {
            let lo = b.low().iter().copied().fold(f64::INFINITY, f64::min);
            let hi = b.high().iter().copied().fold(f64::NEG_INFINITY, f64::max);
            format!(
                "Box{:?} in [{}, {}]",
                b.shape(),
                fmt_bound(lo),
                fmt_bound(hi)
            )
        }
        Space::Discrete(n) => format!("Discrete({n})"),
        Space::Tuple(parts) => {
            let inner: Vec<String> = parts.iter().map(describe_space).collect();
            format!("Tuple({})", inner.join(", "))
        }
        other => format!("{other:?}"),
    }
}

fn fmt_bound(x: f64) -> String {
    if x.abs() >= f64::from(f32::MAX) || x.is_infinite() {
        if x > 0.0 { "inf".into() } else { "-inf".into() }
    } else {
        format!("{}", (x * 1e4).round() / 1e4)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_registered_env_builds_and_passes_check_env() {
        for entry in envs() {
            let mut env = make_env(entry.name).unwrap();
            env.check(0)
                .unwrap_or_else(|e| panic!("{}: {e}", entry.name));
        }
    }

    #[test]
    fn names_are_unique() {
        let mut names: Vec<_> = envs().iter().map(|e| e.name).collect();
        let n = names.len();
        names.sort_unstable();
        names.dedup();
        assert_eq!(names.len(), n);
    }

    #[test]
    fn unknown_names_list_the_known_ones() {
        let err = make_env("nope").unwrap_err().to_string();
        assert!(
            err.contains("pendulum") && err.contains("cartpole"),
            "{err}"
        );
    }

    #[test]
    fn bench_counts_steps_and_episodes() {
        let mut env = make_env("cartpole").unwrap();
        let t = env.bench(5_000, Duration::from_secs(60), 0).unwrap();
        assert_eq!(t.steps, 5_000);
        // Random CartPole episodes last about 22 steps on average, never 500.
        assert!(t.episodes > 5_000 / 500, "{t:?}");
    }

    #[test]
    fn spaces_are_described() {
        assert_eq!(describe_space(&Space::Discrete(2)), "Discrete(2)");
        let env = make_env("pendulum").unwrap();
        assert_eq!(describe_space(env.observation_space()), "Box[3] in [-8, 8]");
    }
}
