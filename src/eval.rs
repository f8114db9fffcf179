//! `kestrel eval RUN_DIR`: deterministic evaluation of a trained policy on its env.
//!
//! Episode `k` resets the env with seed `seed + k`, and the policy acts greedily, so the
//! same run directory, episode count and seed always give the same numbers. Besides the
//! return and the length, every value the env reports in the `Info` of an episode's last
//! step (success, collision, violation, path length, RMSE, level reached, ...) is averaged
//! over the episodes.
//!
//! ```no_run
//! use kestrel::eval::{EvalOptions, evaluate_run};
//!
//! let summary = evaluate_run("runs/dqn-cartpole".as_ref(), &EvalOptions::default())?;
//! println!("{}", summary.table());
//! # Ok::<(), kestrel::Error>(())
//! ```

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::Path;

use kestrel_core::stats::{mean, std_dev};
use kestrel_core::{Env, Info, Step};
use rand::{Rng, SeedableRng};

use crate::error::{BoxError, Error};
use crate::policy::Policy;
use crate::registry::{AnyEnv, make_env};
use crate::train::RunSpec;

/// What to evaluate.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EvalOptions {
    /// Episodes.
    pub episodes: usize,
    /// Episode `k` resets with `seed + k`. The default is far from the training seeds'
    /// env streams.
    pub seed: u64,
    /// Discrete actions only: the probability of a uniformly random action instead of the
    /// greedy one (0, the default, is greedy; 0.05 is the Atari test protocol of Mnih et al.
    /// 2015). A diagnostic of greedy loops: a policy that repeats itself in a state its argmax
    /// cannot leave is freed by a little noise, a poor Q-function is not. The random draws
    /// come from `seed`, so the evaluation stays deterministic.
    pub epsilon: f64,
    /// Evaluate the policy the off-policy loop kept at the run's best training evaluation
    /// (`RUN/best/`, as Stable-Baselines3's `best_model.zip`) instead of the last
    /// checkpoint's. It was chosen on the training evaluations' episodes: evaluate it on
    /// other seeds.
    pub best: bool,
}

impl Default for EvalOptions {
    fn default() -> Self {
        Self {
            episodes: 100,
            seed: 1_000_000_007,
            epsilon: 0.0,
            best: false,
        }
    }
}

/// One evaluated episode.
#[derive(Debug, Clone, PartialEq)]
pub struct EpisodeResult {
    /// Undiscounted return.
    pub ret: f64,
    /// Steps.
    pub length: u64,
    /// The `Info` of the last step.
    pub info: BTreeMap<String, f64>,
}

/// The result of `kestrel eval`.
#[derive(Debug, Clone, PartialEq)]
#[non_exhaustive]
pub struct EvalSummary {
    /// The env.
    pub env: String,
    /// The algorithm.
    pub algo: String,
    /// The seed of the first episode.
    pub seed: u64,
    /// Every episode, in order.
    pub episodes: Vec<EpisodeResult>,
}

impl EvalSummary {
    /// Mean return.
    pub fn mean_return(&self) -> f64 {
        mean(&self.returns())
    }

    fn returns(&self) -> Vec<f64> {
        self.episodes.iter().map(|e| e.ret).collect()
    }

    /// The metrics: `return`, `return_std`, `length`, and the mean of every `Info` key
    /// over the episodes that report it.
    pub fn metrics(&self) -> BTreeMap<String, f64> {
        let mut m = BTreeMap::new();
        m.insert("return".to_string(), self.mean_return());
        m.insert("return_std".to_string(), std_dev(&self.returns()));
        let lengths: Vec<f64> = self.episodes.iter().map(|e| e.length as f64).collect();
        m.insert("length".to_string(), mean(&lengths));
        let mut keys: BTreeMap<&str, Vec<f64>> = BTreeMap::new();
        for e in &self.episodes {
            for (k, v) in &e.info {
                keys.entry(k.as_str()).or_default().push(*v);
            }
        }
        for (k, v) in keys {
            m.insert(k.to_string(), mean(&v));
        }
        m
    }

    /// A Markdown table of [`EvalSummary::metrics`].
    pub fn table(&self) -> String {
        let mut s = format!(
            "{} on {}: {} episodes from seed {}\n\n| metric | mean |\n|---|---|\n",
            self.algo,
            self.env,
            self.episodes.len(),
            self.seed
        );
        for (k, v) in self.metrics() {
            let _ = writeln!(s, "| {k} | {v:.4} |");
        }
        s
    }

    /// One CSV row per episode: `episode,seed,return,length,<info keys...>` (an empty
    /// field where an episode does not report a key).
    pub fn csv(&self) -> String {
        let mut keys: Vec<&str> = self
            .episodes
            .iter()
            .flat_map(|e| e.info.keys().map(String::as_str))
            .collect();
        keys.sort_unstable();
        keys.dedup();
        let mut s = String::from("episode,seed,return,length");
        for k in &keys {
            s.push(',');
            s.push_str(k);
        }
        s.push('\n');
        for (i, e) in self.episodes.iter().enumerate() {
            let _ = write!(
                s,
                "{i},{},{},{}",
                self.seed.wrapping_add(i as u64),
                e.ret,
                e.length
            );
            for k in &keys {
                s.push(',');
                if let Some(v) = e.info.get(*k) {
                    let _ = write!(s, "{v}");
                }
            }
            s.push('\n');
        }
        s
    }
}

fn info_map(info: &Info) -> BTreeMap<String, f64> {
    info.iter().map(|(k, v)| (k.to_string(), v)).collect()
}

fn play<E, F>(env: &mut E, mut act: F, opts: &EvalOptions) -> Result<Vec<EpisodeResult>, BoxError>
where
    E: Env<Obs = Vec<f32>> + ?Sized,
    F: FnMut(&[f32]) -> Result<E::Action, BoxError>,
{
    let mut out = Vec::with_capacity(opts.episodes);
    for k in 0..opts.episodes {
        let (mut obs, _) = env.reset(Some(opts.seed.wrapping_add(k as u64)))?;
        let (mut ret, mut length) = (0.0, 0u64);
        loop {
            let s: Step<Vec<f32>> = env.step(&act(&obs)?)?;
            ret += s.reward;
            length += 1;
            if s.done() {
                out.push(EpisodeResult {
                    ret,
                    length,
                    info: info_map(&s.info),
                });
                break;
            }
            if length > 10_000_000 {
                return Err("the episode did not end after 10^7 steps".into());
            }
            obs = s.obs;
        }
    }
    Ok(out)
}

/// Plays `opts.episodes` greedy (or ε-greedy, [`EvalOptions::epsilon`]) episodes of
/// `policy` on the registered env `env`.
pub fn evaluate_policy(
    policy: &mut Policy,
    env: &str,
    opts: &EvalOptions,
) -> Result<Vec<EpisodeResult>, BoxError> {
    let eps = opts.epsilon;
    if !(0.0..=1.0).contains(&eps) {
        return Err(format!("epsilon must be in [0, 1], got {eps}").into());
    }
    match make_env(env)? {
        AnyEnv::Discrete(mut e) => {
            let n = match e.action_space() {
                kestrel_core::Space::Discrete(n) => *n,
                other => return Err(format!("a discrete env with action space {other:?}").into()),
            };
            // A stream of its own: the env's resets use `seed + k`.
            let mut rng = kestrel_core::KRng::seed_from_u64(opts.seed ^ 0x5eed_e951_0000_0000);
            play(
                e.as_mut(),
                |o| {
                    let greedy = policy.discrete(o)?;
                    if eps > 0.0 && rng.random::<f64>() < eps {
                        Ok(rng.random_range(0..n))
                    } else {
                        Ok(greedy)
                    }
                },
                opts,
            )
        }
        AnyEnv::Continuous(mut e) => {
            if eps > 0.0 {
                return Err(format!(
                    "epsilon applies to discrete actions; {env} has continuous ones"
                )
                .into());
            }
            play(e.as_mut(), |o| policy.continuous(o), opts)
        }
    }
}

/// Loads the policy of the run in `dir` and evaluates it on the run's env.
pub fn evaluate_run(dir: &Path, opts: &EvalOptions) -> Result<EvalSummary, Error> {
    evaluate_run_on(dir, None, opts)
}

/// Loads the policy of the run in `dir` and evaluates it on the registered env `env`, or on
/// the run's env when `env` is `None`. Another env must have the run env's observation and
/// action spaces: a policy trained on the dynamic corridor's training layout tested on the
/// shuffled one, or one trained from exploring starts (`quad-target-hover-rates-explore`)
/// tested from the paper's start (`quad-target-hover-rates`).
pub fn evaluate_run_on(
    dir: &Path,
    env: Option<&str>,
    opts: &EvalOptions,
) -> Result<EvalSummary, Error> {
    if opts.episodes == 0 {
        return Err(Error::Invalid("--episodes must be at least 1".into()));
    }
    let run_err = |source| Error::Run {
        dir: dir.to_path_buf(),
        source,
    };
    let spec = RunSpec::read(dir).map_err(run_err)?;
    let env = match env {
        None => spec.env.clone(),
        Some(other) => {
            let spaces = |name: &str| -> Result<_, BoxError> {
                let e = make_env(name)?;
                Ok((e.observation_space().clone(), e.action_space().clone()))
            };
            let ours = spaces(&spec.env).map_err(run_err)?;
            let theirs =
                spaces(other).map_err(|e| Error::Invalid(format!("--env {other}: {e}")))?;
            if ours != theirs {
                return Err(Error::Invalid(format!(
                    "--env {other}: its spaces (observation {:?}, action {:?}) are not those of \
                     the run's env {} (observation {:?}, action {:?})",
                    theirs.0, theirs.1, spec.env, ours.0, ours.1
                )));
            }
            other.to_owned()
        }
    };
    let mut policy = if opts.best {
        Policy::load_best(dir)?
    } else {
        Policy::load(dir)?
    };
    let episodes = evaluate_policy(&mut policy, &env, opts).map_err(run_err)?;
    Ok(EvalSummary {
        env,
        algo: spec.algo,
        seed: opts.seed,
        episodes,
    })
}
