//! `kestrel train`: any registered algorithm on any registered env of the right kind.
//!
//! The config is the algorithm's `Default` (paper or author values), a named preset, or a
//! TOML file holding the whole config (write one with `--print-config`).

use std::path::{Path, PathBuf};

use kestrel_ac::{ddpg, etgl, itd3, sac, sd3, td3};
use kestrel_core::offpolicy::BuildOffPolicy;
use kestrel_core::vector::{Execution, VecEnv};
use kestrel_core::{Callback, DynContinuousEnv, DynDiscreteEnv, TrainOptions, TrainReport};
use kestrel_pg::{PpoConfig, TrpoConfig};
use kestrel_value::DqnConfig;
use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};

use crate::registry::{AnyEnv, make_env};

/// The algorithms `kestrel train` knows, with the action kinds they accept.
pub const ALGOS: [(&str, &str); 10] = [
    ("dqn", "discrete"),
    ("ddqn", "discrete"),
    ("ddpg", "continuous"),
    ("td3", "continuous"),
    ("itd3", "continuous"),
    ("sd3", "continuous"),
    ("etgl", "continuous"),
    ("sac", "continuous"),
    ("ppo", "discrete or continuous"),
    ("trpo", "discrete or continuous"),
];

/// A named preset: a constructor in the learner crate.
type Presets<C, const N: usize> = [(&'static str, fn() -> C); N];

const DQN_PRESETS: Presets<DqnConfig, 6> = [
    ("default", DqnConfig::default),
    ("corridor", DqnConfig::corridor),
    ("kinodynamic", DqnConfig::kinodynamic),
    ("kinodynamic-small", DqnConfig::kinodynamic_small),
    ("tracking", DqnConfig::tracking),
    ("cartpole", DqnConfig::cartpole),
];
const DDPG_PRESETS: Presets<ddpg::DdpgConfig, 6> = [
    ("default", ddpg::DdpgConfig::default),
    ("itd3-paper", ddpg::DdpgConfig::itd3_paper),
    ("channel", ddpg::DdpgConfig::channel),
    ("fast", ddpg::DdpgConfig::fast),
    ("etgl-paper", ddpg::DdpgConfig::etgl_paper),
    ("tracking-paper", ddpg::DdpgConfig::tracking_paper),
];
const TD3_PRESETS: Presets<td3::Td3Config, 7> = [
    ("default", td3::Td3Config::default),
    ("itd3-paper", td3::Td3Config::itd3_paper),
    ("channel", td3::Td3Config::channel),
    ("fast", td3::Td3Config::fast),
    ("etgl-paper", td3::Td3Config::etgl_paper),
    ("hover", td3::Td3Config::hover),
    ("hover-r2", td3::Td3Config::hover_r2),
];
const ITD3_PRESETS: Presets<itd3::Itd3Config, 2> = [
    ("default", itd3::Itd3Config::default),
    ("channel", itd3::Itd3Config::channel),
];
const SD3_PRESETS: Presets<sd3::Sd3Config, 3> = [
    ("default", sd3::Sd3Config::default),
    ("fast", sd3::Sd3Config::fast),
    ("etgl-paper", sd3::Sd3Config::etgl_paper),
];
const ETGL_PRESETS: Presets<etgl::EtglConfig, 4> = [
    ("default", etgl::EtglConfig::default),
    ("fast", etgl::EtglConfig::fast),
    ("one-step", etgl::EtglConfig::one_step),
    ("without-dual-buffer", etgl::EtglConfig::without_dual_buffer),
];
const SAC_PRESETS: Presets<sac::SacConfig, 4> = [
    ("default", sac::SacConfig::default),
    ("fast", sac::SacConfig::fast),
    ("etgl-paper", sac::SacConfig::etgl_paper),
    ("tracking-paper", sac::SacConfig::tracking_paper),
];
const PPO_PRESETS: Presets<PpoConfig, 5> = [
    ("default", PpoConfig::default),
    ("etgl-paper", PpoConfig::etgl_paper),
    ("corridor", PpoConfig::corridor),
    ("cartpole", PpoConfig::cartpole),
    ("pendulum", PpoConfig::pendulum),
];
const TRPO_PRESETS: Presets<TrpoConfig, 3> = [
    ("default", TrpoConfig::default),
    ("corridor", TrpoConfig::corridor),
    ("cartpole", TrpoConfig::cartpole),
];

/// The preset names of an algorithm (empty for an unknown one).
pub fn preset_names(algo: &str) -> Vec<&'static str> {
    fn names<C, const N: usize>(p: &Presets<C, N>) -> Vec<&'static str> {
        p.iter().map(|(n, _)| *n).collect()
    }
    match algo {
        "dqn" | "ddqn" => names(&DQN_PRESETS),
        "ddpg" => names(&DDPG_PRESETS),
        "td3" => names(&TD3_PRESETS),
        "itd3" => names(&ITD3_PRESETS),
        "sd3" => names(&SD3_PRESETS),
        "etgl" => names(&ETGL_PRESETS),
        "sac" => names(&SAC_PRESETS),
        "ppo" => names(&PPO_PRESETS),
        "trpo" => names(&TRPO_PRESETS),
        _ => Vec::new(),
    }
}

/// What to train.
#[derive(Debug, Clone, PartialEq)]
pub struct TrainRequest {
    /// Registered env name.
    pub env: String,
    /// Algorithm name (see [`ALGOS`]).
    pub algo: String,
    /// Named preset of the algorithm's config (`default` for the paper/author values).
    pub preset: String,
    /// A TOML file with the whole config; overrides `preset`.
    pub config: Option<PathBuf>,
    /// Budget, seed, evaluation and run directory.
    pub opts: TrainOptions,
    /// Print the config as TOML instead of training.
    pub print_config: bool,
}

/// What a run produced.
#[derive(Debug, Clone, PartialEq)]
pub enum TrainOutcome {
    /// The run's report.
    Trained(TrainReport),
    /// The config, as TOML (`--print-config`).
    Config(String),
}

type BoxError = Box<dyn std::error::Error + Send + Sync>;

fn unknown_preset(algo: &str, preset: &str, known: &[&str]) -> BoxError {
    format!(
        "algorithm `{algo}` has no preset `{preset}`; presets: {}",
        known.join(", ")
    )
    .into()
}

/// The preset `auto` picks for an algorithm on an env: a lookup in the paper registry
/// ([`crate::reproduce::auto_preset`]), `default` (the paper or author values) where no
/// entry names the pair.
pub fn auto_preset(algo: &str, env: &str) -> &'static str {
    crate::reproduce::auto_preset(algo, env)
}

/// Picks the config: the TOML file if given, else the named preset (`auto`: see
/// [`auto_preset`]).
fn pick<C: DeserializeOwned + Serialize>(
    req: &TrainRequest,
    presets: &[(&str, fn() -> C)],
) -> Result<C, BoxError> {
    if let Some(path) = &req.config {
        let text =
            std::fs::read_to_string(path).map_err(|e| format!("read {}: {e}", path.display()))?;
        // Unknown keys, wrong types and syntax errors name the key path and its line.
        return kestrel_core::config::from_toml(&text)
            .map_err(|e| format!("config {}: {e}", path.display()).into());
    }
    let names: Vec<&str> = presets.iter().map(|p| p.0).collect();
    let wanted = if req.preset == "auto" {
        auto_preset(&req.algo, &req.env)
    } else {
        req.preset.as_str()
    };
    presets
        .iter()
        .find(|p| p.0 == wanted)
        .map(|p| (p.1)())
        .ok_or_else(|| unknown_preset(&req.algo, &req.preset, &names))
}

fn to_toml<C: Serialize>(c: &C) -> Result<TrainOutcome, BoxError> {
    Ok(TrainOutcome::Config(toml::to_string_pretty(c)?))
}

fn discrete_pair(name: &str) -> Result<(DynDiscreteEnv, DynDiscreteEnv), BoxError> {
    match (make_env(name)?, make_env(name)?) {
        (AnyEnv::Discrete(a), AnyEnv::Discrete(b)) => Ok((a, b)),
        _ => Err(format!("env `{name}` has continuous actions").into()),
    }
}

fn continuous_pair(name: &str) -> Result<(DynContinuousEnv, DynContinuousEnv), BoxError> {
    match (make_env(name)?, make_env(name)?) {
        (AnyEnv::Continuous(a), AnyEnv::Continuous(b)) => Ok((a, b)),
        _ => Err(format!("env `{name}` has discrete actions").into()),
    }
}

/// What `kestrel train` writes as `run.toml` in a run directory (beside the algorithm's
/// `config.toml`), so that `kestrel resume DIR` needs nothing else.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct RunSpec {
    /// Registered env name.
    pub env: String,
    /// Algorithm name.
    pub algo: String,
    /// Root seed.
    pub seed: u64,
    /// Env steps to train for.
    pub total_steps: u64,
    /// Evaluate every this many steps.
    pub eval_every: u64,
    /// Episodes per evaluation.
    pub eval_episodes: usize,
    /// Checkpoint every this many steps (0: only at the end).
    pub checkpoint_every: u64,
}

/// The file name of the [`RunSpec`] in a run directory.
pub const RUN_SPEC_FILE: &str = "run.toml";

impl RunSpec {
    fn of(req: &TrainRequest) -> Self {
        Self {
            env: req.env.clone(),
            algo: req.algo.clone(),
            seed: req.opts.seed,
            total_steps: req.opts.total_steps,
            eval_every: req.opts.eval_every,
            eval_episodes: req.opts.eval_episodes,
            checkpoint_every: req.opts.checkpoint_every,
        }
    }

    fn write(&self, dir: &Path) -> Result<(), BoxError> {
        std::fs::create_dir_all(dir).map_err(|e| format!("create {}: {e}", dir.display()))?;
        kestrel_core::harness::atomic_write(
            &dir.join(RUN_SPEC_FILE),
            toml::to_string_pretty(self)?.as_bytes(),
        )?;
        Ok(())
    }

    /// Reads `run.toml` from a run directory.
    pub fn read(dir: &Path) -> Result<Self, BoxError> {
        let path = dir.join(RUN_SPEC_FILE);
        let text = std::fs::read_to_string(&path).map_err(|e| {
            format!(
                "read {}: {e} (is this a run directory written by `kestrel train --run-dir`?)",
                path.display()
            )
        })?;
        toml::from_str(&text).map_err(|e| format!("{}: {e}", path.display()).into())
    }
}

/// A callback that does nothing.
struct Silent;

impl Callback for Silent {}

/// Runs one training request. With a run directory, writes `run.toml` first.
pub fn run(req: &TrainRequest) -> Result<TrainOutcome, BoxError> {
    run_with_callback(req, &mut Silent)
}

/// [`run`] with a callback, called by the training loop (progress bars, early stopping).
pub fn run_with_callback(
    req: &TrainRequest,
    callback: &mut dyn Callback,
) -> Result<TrainOutcome, BoxError> {
    if let (Some(dir), false) = (&req.opts.run_dir, req.print_config)
        && ALGOS.iter().any(|a| a.0 == req.algo)
    {
        RunSpec::of(req).write(dir)?;
    }
    dispatch(req, false, callback)
}

/// Resumes the run in `dir` from its last checkpoint (written at the end of the run or
/// every `checkpoint_every` steps) and trains to `steps` (default: the original budget).
/// Up to the checkpoint the result is the uninterrupted run's, bit for bit; a larger budget
/// continues it (ε schedules that refer to the budget change from there).
pub fn resume(dir: &Path, steps: Option<u64>) -> Result<TrainOutcome, BoxError> {
    resume_with_callback(dir, steps, true, &mut Silent)
}

/// [`resume`] with a callback; `verbose` prints a line per evaluation.
pub fn resume_with_callback(
    dir: &Path,
    steps: Option<u64>,
    verbose: bool,
    callback: &mut dyn Callback,
) -> Result<TrainOutcome, BoxError> {
    let spec = RunSpec::read(dir)?;
    let req = TrainRequest {
        env: spec.env,
        algo: spec.algo,
        preset: "default".into(),
        config: Some(dir.join("config.toml")),
        opts: TrainOptions {
            total_steps: steps.unwrap_or(spec.total_steps),
            seed: spec.seed,
            eval_every: spec.eval_every,
            eval_episodes: spec.eval_episodes,
            run_dir: Some(dir.to_path_buf()),
            checkpoint_every: spec.checkpoint_every,
            verbose,
        },
        print_config: false,
    };
    dispatch(&req, true, callback)
}

fn dispatch(
    req: &TrainRequest,
    resume: bool,
    cb: &mut dyn Callback,
) -> Result<TrainOutcome, BoxError> {
    match req.algo.as_str() {
        "dqn" | "ddqn" => train_value(req, resume, cb),
        "ddpg" | "td3" | "itd3" | "sd3" | "etgl" | "sac" => train_ac(req, resume, cb),
        "ppo" | "trpo" => train_pg(req, resume, cb),
        other => {
            let known: Vec<&str> = ALGOS.iter().map(|a| a.0).collect();
            Err(format!("unknown algorithm `{other}`; known: {}", known.join(", ")).into())
        }
    }
}

/// Trains (or resumes) an off-policy run of the algorithm `config` describes, through the
/// one generic entry-point family of kestrel-core.
fn train_off_policy<C, E>(
    config: &C,
    (env, eval_env): (E, E),
    req: &TrainRequest,
    resume: bool,
    cb: &mut dyn Callback,
) -> Result<TrainOutcome, BoxError>
where
    C: BuildOffPolicy<E>,
    E: kestrel_core::Env<Obs = Vec<f32>>,
{
    use kestrel_core::offpolicy::{resume_with_callbacks, train_with_callbacks};
    let (_, report) = if resume {
        resume_with_callbacks(config, env, eval_env, &req.opts, &mut [cb])?
    } else {
        train_with_callbacks(config, env, eval_env, &req.opts, &mut [cb])?
    };
    Ok(TrainOutcome::Trained(report))
}

fn train_value(
    req: &TrainRequest,
    resume: bool,
    cb: &mut dyn Callback,
) -> Result<TrainOutcome, BoxError> {
    let mut config: DqnConfig = pick(req, &DQN_PRESETS)?;
    if req.algo == "ddqn" {
        config = kestrel_value::ddqn::config(&config);
    }
    if req.print_config {
        return to_toml(&config);
    }
    train_off_policy(&config, discrete_pair(&req.env)?, req, resume, cb)
}

fn train_ac(
    req: &TrainRequest,
    resume: bool,
    cb: &mut dyn Callback,
) -> Result<TrainOutcome, BoxError> {
    fn go<C>(
        req: &TrainRequest,
        presets: &[(&str, fn() -> C)],
        resume: bool,
        cb: &mut dyn Callback,
    ) -> Result<TrainOutcome, BoxError>
    where
        C: BuildOffPolicy<DynContinuousEnv> + DeserializeOwned,
    {
        let config: C = pick(req, presets)?;
        if req.print_config {
            return to_toml(&config);
        }
        train_off_policy(&config, continuous_pair(&req.env)?, req, resume, cb)
    }
    match req.algo.as_str() {
        "ddpg" => go(req, &DDPG_PRESETS, resume, cb),
        "td3" => go(req, &TD3_PRESETS, resume, cb),
        "itd3" => go(req, &ITD3_PRESETS, resume, cb),
        "sd3" => go(req, &SD3_PRESETS, resume, cb),
        "etgl" => go(req, &ETGL_PRESETS, resume, cb),
        _ => go(req, &SAC_PRESETS, resume, cb),
    }
}

/// Trains a PPO/TRPO run on copies of `make()`, or with `resume` restores it from the
/// checkpoint in `opts.run_dir` (on as many copies as the checkpoint has), to the budget.
fn run_pg<E, C>(
    config: &C,
    make: impl Fn() -> Result<E, BoxError>,
    opts: &TrainOptions,
    resume: bool,
    cb: &mut dyn Callback,
) -> Result<TrainReport, BoxError>
where
    E: kestrel_core::Env<Obs = Vec<f32>> + Send,
    E::Action: kestrel_pg::PgAction,
    C: kestrel_pg::Algorithm,
{
    let mut t = if resume {
        let ck = kestrel_core::offpolicy::read_run_checkpoint(opts)?;
        let n = kestrel_pg::checkpoint_n_envs(&ck)?;
        kestrel_pg::PgTrainer::<E, C>::restore(config, &ck, vec_env(n, &make)?, make()?, opts)?
    } else {
        let venv = vec_env(config.rollout().n_envs.max(1), &make)?;
        kestrel_pg::PgTrainer::<E, C>::new(config, venv, make()?, opts)?
    };
    t.run(cb)?;
    Ok(t.finish(cb)?.1)
}

/// `n` copies of a registered env, stepped sequentially (runs are parallel across seeds).
fn vec_env<E: kestrel_core::Env>(
    n: usize,
    make: impl Fn() -> Result<E, BoxError>,
) -> Result<VecEnv<E>, BoxError> {
    let envs = (0..n).map(|_| make()).collect::<Result<Vec<_>, _>>()?;
    Ok(VecEnv::new(envs, Execution::Sequential)?)
}

fn train_pg(
    req: &TrainRequest,
    resume: bool,
    cb: &mut dyn Callback,
) -> Result<TrainOutcome, BoxError> {
    let discrete = matches!(make_env(&req.env)?, AnyEnv::Discrete(_));
    macro_rules! go {
        ($config:expr) => {{
            let config = $config;
            if req.print_config {
                return to_toml(&config);
            }
            let report = if discrete {
                run_pg(
                    &config,
                    || discrete_pair(&req.env).map(|p| p.0),
                    &req.opts,
                    resume,
                    &mut *cb,
                )?
            } else {
                run_pg(
                    &config,
                    || continuous_pair(&req.env).map(|p| p.0),
                    &req.opts,
                    resume,
                    &mut *cb,
                )?
            };
            Ok(TrainOutcome::Trained(report))
        }};
    }
    if req.algo == "ppo" {
        go!(pick::<PpoConfig>(req, &PPO_PRESETS)?)
    } else {
        go!(pick::<TrpoConfig>(req, &TRPO_PRESETS)?)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn request(env: &str, algo: &str) -> TrainRequest {
        TrainRequest {
            env: env.into(),
            algo: algo.into(),
            preset: "default".into(),
            config: None,
            opts: TrainOptions {
                total_steps: 600,
                eval_every: 0,
                eval_episodes: 1,
                ..TrainOptions::default()
            },
            print_config: true,
        }
    }

    #[test]
    fn every_config_round_trips_through_a_toml_file() {
        let dir = tempfile::tempdir().unwrap();
        for (algo, kind) in ALGOS {
            let env = if kind == "discrete" {
                "cartpole"
            } else {
                "pendulum"
            };
            let mut req = request(env, algo);
            let TrainOutcome::Config(first) = run(&req).unwrap() else {
                panic!("{algo}: no config")
            };
            let path = dir.path().join(format!("{algo}.toml"));
            std::fs::write(&path, &first).unwrap();
            req.config = Some(path);
            let TrainOutcome::Config(second) = run(&req).unwrap() else {
                panic!("{algo}: no config")
            };
            assert_eq!(first, second, "{algo}");
        }
    }

    #[test]
    fn mismatched_kinds_and_unknown_names_are_errors() {
        let mut req = request("pendulum", "dqn");
        req.print_config = false;
        assert!(
            run(&req)
                .unwrap_err()
                .to_string()
                .contains("continuous actions")
        );
        let mut req = request("cartpole", "td3");
        req.print_config = false;
        assert!(
            run(&req)
                .unwrap_err()
                .to_string()
                .contains("discrete actions")
        );
        assert!(
            run(&request("cartpole", "a2c"))
                .unwrap_err()
                .to_string()
                .contains("unknown algorithm")
        );
        let mut req = request("cartpole", "dqn");
        req.preset = "nope".into();
        assert!(
            run(&req)
                .unwrap_err()
                .to_string()
                .contains("presets: default")
        );
    }

    /// `kestrel resume` continues a run from its run directory. TD3 has no schedule tied to
    /// the budget, so a run of 1200 steps equals one of 600 steps resumed to 1200. DQN's ε
    /// and PPO's learning-rate schedules refer to the budget (and PPO evaluates at the end
    /// of the cut run), so for them only the bookkeeping is compared.
    #[test]
    fn resume_continues_a_run_directory() {
        for (env, algo, preset) in [
            ("cartpole", "dqn", "cartpole"),
            ("pendulum", "td3", "fast"),
            ("cartpole", "ppo", "cartpole"),
        ] {
            let dir = tempfile::tempdir().unwrap();
            let mut req = request(env, algo);
            req.preset = preset.into();
            req.print_config = false;
            req.opts.eval_every = 300;
            req.opts.total_steps = 1200;
            req.opts.run_dir = Some(dir.path().join("full"));
            let TrainOutcome::Trained(full) = run(&req).unwrap() else {
                panic!("{algo}: not trained")
            };
            req.opts.total_steps = 600;
            req.opts.run_dir = Some(dir.path().join("cut"));
            run(&req).unwrap();
            let cut = dir.path().join("cut");
            let TrainOutcome::Trained(resumed) = resume(&cut, Some(1200)).unwrap() else {
                panic!("{algo}: not resumed")
            };
            assert_eq!(resumed.steps, full.steps, "{algo}");
            if algo == "td3" {
                assert_eq!(resumed.evals, full.evals, "{algo}");
                assert_eq!(
                    resumed.episodes_log.len(),
                    full.episodes_log.len(),
                    "{algo}"
                );
            }
            // Every evaluation is logged once, the cut run's included.
            let evals = std::fs::read_to_string(cut.join("eval.csv")).unwrap();
            assert_eq!(
                evals.lines().count(),
                1 + resumed.evals.len(),
                "{algo}: {evals}"
            );
        }
        let empty = tempfile::tempdir().unwrap();
        assert!(
            resume(empty.path(), None)
                .unwrap_err()
                .to_string()
                .contains("run.toml")
        );
    }

    /// `auto` resolves to a preset the algorithm has, for every registered env.
    #[test]
    fn auto_presets_exist_for_every_env_and_algorithm() {
        for entry in crate::registry::envs() {
            let discrete = matches!(make_env(entry.name).unwrap(), AnyEnv::Discrete(_));
            for (algo, kind) in ALGOS {
                if (kind == "discrete" && !discrete) || (kind == "continuous" && discrete) {
                    continue;
                }
                let mut req = request(entry.name, algo);
                req.preset = "auto".into();
                assert!(
                    matches!(run(&req), Ok(TrainOutcome::Config(_))),
                    "{algo} on {}: auto preset `{}`",
                    entry.name,
                    auto_preset(algo, entry.name)
                );
            }
        }
        assert_eq!(auto_preset("ddqn", "cartpole"), "cartpole");
        assert_eq!(auto_preset("td3", "pendulum"), "fast");
        assert_eq!(auto_preset("dqn", "di-s2"), "kinodynamic-small");
        assert_eq!(auto_preset("itd3", "channel"), "channel");
        assert_eq!(auto_preset("td3", "quad-hover-crazyflie"), "hover");
        assert_eq!(
            auto_preset("td3", "quad-hover-crazyflie-linear-r2"),
            "hover-r2"
        );
    }

    #[test]
    fn short_runs_train_through_the_registry() {
        for (env, algo, preset) in [
            ("cartpole", "dqn", "cartpole"),
            ("cartpole", "ppo", "cartpole"),
            ("pendulum", "td3", "fast"),
        ] {
            let mut req = request(env, algo);
            req.preset = preset.into();
            req.print_config = false;
            let TrainOutcome::Trained(report) = run(&req).unwrap() else {
                panic!("{algo}: not trained")
            };
            assert!(report.steps >= 600, "{algo}: {} steps", report.steps);
        }
    }
}
