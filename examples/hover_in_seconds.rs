//! "Learning to fly in seconds" (issue 17): TD3 with the `hover-r2` preset
//! (`Td3Config::hover_r2`) learns `quad-hover-crazyflie-linear-r2` (`HoverConfig::linear_r2`:
//! the Crazyflie hover task with a linear distance cost, each action held for 20 ms) from
//! random initial states, timed, in the spirit of RLtools (Eschmann et al. 2023: a Crazyflie
//! hover policy in 18 s on a laptop CPU).
//!
//! `cargo run --release --example hover_in_seconds -- [--seeds N] [--first-seed S]
//! [--eval-every K] [--eval-episodes E] [--eval-root R] [--max-steps M] [--target P]
//! [--threads T] [--config FILE.toml] [--env-config FILE.toml] [--out FILE.csv] [--quiet]`
//!
//! For each training seed `S, S+1, ..., S+N-1` (default 5 seeds from 0): train with the
//! preset (or the whole TD3 config of `--config`, as `kestrel train --print-config` writes
//! it), on `HoverConfig::linear_r2` (or, with `--env-config`, the default [`HoverConfig`]
//! with the fields the file sets: an empty file is plain `quad-hover-crazyflie`), and, every
//! `K` env steps (default 5000), evaluate the greedy policy on `E` (default
//! 100) random starts reset with the seeds `R + k`, `k = 0..E` (default `R` = 1_700_017,
//! held out: no training or tuning run resets with them; training episodes are reset with
//! seeds hashed from the training seed). Stop at the first evaluation with success ≥ `P`
//! (default 0.95) or at `M` env steps (default 300_000).
//!
//! The training wall time counts only the training (building the learner, env steps,
//! acting, gradient steps); the evaluations are timed apart and the total is both. The
//! training CPU time of the thread (Linux `/proc/thread-self/schedstat`) is printed beside
//! it, since a loaded machine stretches wall time. With `--threads 1` (the default)
//! everything runs on one thread (kestrel-nn's matrix products are sequential by default).
//! `--threads 2` sets [`kestrel_nn::Parallelism::Pair`]: TD3 runs its twin critics' passes
//! on two cores ([`kestrel_nn::join2`]), bitwise the same numbers as on one, and the CPU
//! time is then the process's (both threads, the helper's waiting spins included).
//!
//! Prints one line per evaluation (unless `--quiet`), one table row per seed, then the mean
//! training wall time to the target with a 95% bootstrap interval over the seeds that reached
//! it, and how many did. `--out` writes the per-seed rows as CSV (atomically).

use std::fmt::Write as _;
use std::path::PathBuf;
use std::time::Instant;

use kestrel_ac::Agent;
use kestrel_ac::td3::Td3Config;
use kestrel_core::stats::{mean, quantile, stratified_bootstrap_ci};
use kestrel_core::{Env, TrainOptions};
use kestrel_quad::{CrazyflieHoverEnv, HoverConfig};

type BoxError = Box<dyn std::error::Error + Send + Sync>;

/// The held-out root of the evaluation starts.
const EVAL_ROOT: u64 = 1_700_017;

#[derive(Debug)]
struct Args {
    seeds: u64,
    first_seed: u64,
    eval_every: u64,
    eval_episodes: u64,
    eval_root: u64,
    max_steps: u64,
    target: f64,
    threads: u64,
    config: Option<PathBuf>,
    env_config: Option<PathBuf>,
    out: Option<PathBuf>,
    quiet: bool,
}

const USAGE: &str = "usage: hover_in_seconds [--seeds N] [--first-seed S] [--eval-every K] \
[--eval-episodes E] [--eval-root R] [--max-steps M] [--target P] [--threads T] [--config FILE.toml] \
[--env-config FILE.toml] [--out FILE.csv] [--quiet]";

fn parse_u64(name: &str, v: &str, min: u64) -> Result<u64, String> {
    let n: u64 = v
        .parse()
        .map_err(|_| format!("{name} needs a whole number, got `{v}`"))?;
    if n < min {
        return Err(format!("{name} must be at least {min}, got {n}"));
    }
    Ok(n)
}

fn parse_args(argv: impl IntoIterator<Item = String>) -> Result<Args, String> {
    let mut a = Args {
        seeds: 5,
        first_seed: 0,
        eval_every: 5_000,
        eval_episodes: 100,
        eval_root: EVAL_ROOT,
        max_steps: 300_000,
        target: 0.95,
        threads: 1,
        config: None,
        env_config: None,
        out: None,
        quiet: false,
    };
    let mut it = argv.into_iter();
    while let Some(flag) = it.next() {
        if flag == "--quiet" {
            a.quiet = true;
            continue;
        }
        if flag == "--help" || flag == "-h" {
            return Err(USAGE.into());
        }
        let v = it
            .next()
            .ok_or_else(|| format!("{flag} needs a value\n{USAGE}"))?;
        match flag.as_str() {
            "--seeds" => a.seeds = parse_u64(&flag, &v, 1)?,
            "--first-seed" => a.first_seed = parse_u64(&flag, &v, 0)?,
            "--eval-every" => a.eval_every = parse_u64(&flag, &v, 1)?,
            "--eval-episodes" => a.eval_episodes = parse_u64(&flag, &v, 1)?,
            "--eval-root" => a.eval_root = parse_u64(&flag, &v, 0)?,
            "--max-steps" => a.max_steps = parse_u64(&flag, &v, 1)?,
            "--threads" => {
                a.threads = parse_u64(&flag, &v, 1)?;
                if a.threads > 2 {
                    return Err(format!("--threads must be 1 or 2, got {}", a.threads));
                }
            }
            "--target" => {
                a.target = v
                    .parse()
                    .ok()
                    .filter(|p: &f64| *p > 0.0 && *p <= 1.0)
                    .ok_or_else(|| format!("--target needs a number in (0, 1], got `{v}`"))?;
            }
            "--config" => a.config = Some(PathBuf::from(v)),
            "--env-config" => a.env_config = Some(PathBuf::from(v)),
            "--out" => a.out = Some(PathBuf::from(v)),
            other => return Err(format!("unknown argument `{other}`\n{USAGE}")),
        }
    }
    if a.first_seed.checked_add(a.seeds).is_none() {
        return Err("--first-seed + --seeds overflows".into());
    }
    if a.eval_root.checked_add(a.eval_episodes).is_none() {
        return Err("--eval-root + --eval-episodes overflows".into());
    }
    Ok(a)
}

/// CPU time of the calling thread (s), from `/proc/thread-self/schedstat` (Linux); `None`
/// elsewhere.
fn thread_cpu_seconds() -> Option<f64> {
    let text = std::fs::read_to_string("/proc/thread-self/schedstat").ok()?;
    let ns: u64 = text.split_whitespace().next()?.parse().ok()?;
    Some(ns as f64 * 1e-9)
}

/// CPU time of the whole process (s, every thread), from `CLOCK_PROCESS_CPUTIME_ID`.
fn process_cpu_seconds() -> Option<f64> {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: `ts` is a valid, writable timespec for the duration of the call.
    #[allow(unsafe_code)]
    let rc = unsafe { libc::clock_gettime(libc::CLOCK_PROCESS_CPUTIME_ID, &raw mut ts) };
    (rc == 0).then_some(ts.tv_sec as f64 + ts.tv_nsec as f64 * 1e-9)
}

/// What an evaluation measured.
#[derive(Debug, Clone, Copy)]
struct Eval {
    /// Fraction of successful episodes.
    success: f64,
    /// Fraction of episodes that ended in a crash (termination).
    crashed: f64,
    /// Mean episode length (steps).
    length: f64,
    /// Median distance to the set point at the end of the episodes that did not crash (m).
    final_error: f64,
    /// Mean offset `p − p*` at the end of the episodes that did not crash (m), per axis: a
    /// steady bias (for example a hover below the set point) shows here.
    final_offset: [f64; 3],
}

/// The greedy policy on the starts reset with `root + k`, `k < episodes`.
fn evaluate(
    agent: &mut Agent,
    env: &mut CrazyflieHoverEnv,
    root: u64,
    episodes: u64,
) -> Result<Eval, BoxError> {
    let (mut ok, mut crashed, mut steps) = (0u64, 0u64, 0u64);
    let mut errors = Vec::new();
    let mut offset = [0.0; 3];
    for k in 0..episodes {
        let (mut obs, _) = env.reset(Some(root + k))?;
        loop {
            let a = agent.predict(&obs)?;
            let s = env.step(&a)?;
            steps += 1;
            obs = s.obs;
            if s.terminated || s.truncated {
                ok += u64::from(s.info.success() == Some(true));
                crashed += u64::from(s.terminated);
                if !s.terminated {
                    errors.extend(s.info.get(kestrel_quad::target::TRACKING_ERROR));
                    let e = env.state().position - env.target();
                    for (o, v) in offset.iter_mut().zip(e.iter()) {
                        *o += v;
                    }
                }
                break;
            }
        }
    }
    let n = episodes as f64;
    Ok(Eval {
        success: ok as f64 / n,
        crashed: crashed as f64 / n,
        length: steps as f64 / n,
        final_error: quantile(&errors, 0.5),
        final_offset: offset.map(|o| o / errors.len().max(1) as f64),
    })
}

/// One training seed's outcome.
#[derive(Debug, Clone)]
struct SeedRun {
    seed: u64,
    reached: bool,
    steps: u64,
    gradient_steps: u64,
    episodes: u64,
    success: f64,
    evals: usize,
    train_wall: f64,
    train_cpu: Option<f64>,
    eval_wall: f64,
    total_wall: f64,
}

fn run_seed(
    cfg: &Td3Config,
    env_cfg: &HoverConfig,
    seed: u64,
    a: &Args,
) -> Result<SeedRun, BoxError> {
    let total = Instant::now();
    // The training CPU clock: the thread's on one thread, the process's on more.
    let cpu_now = if a.threads > 1 {
        process_cpu_seconds
    } else {
        thread_cpu_seconds
    };
    let opts = TrainOptions {
        total_steps: a.max_steps,
        seed,
        eval_every: 0,
        ..TrainOptions::default()
    };
    let mut eval_env = CrazyflieHoverEnv::new(*env_cfg)?;
    let (mut train_wall, mut train_cpu, mut eval_wall) = (0.0, Some(0.0), 0.0);
    let timed = |wall: &mut f64, cpu: &mut Option<f64>, t0: Instant, c0: Option<f64>| {
        *wall += t0.elapsed().as_secs_f64();
        *cpu = match (*cpu, c0, cpu_now()) {
            (Some(acc), Some(c0), Some(c1)) => Some(acc + (c1 - c0)),
            _ => None,
        };
    };
    let (t0, c0) = (Instant::now(), cpu_now());
    let mut t = kestrel_ac::trainer(
        cfg,
        CrazyflieHoverEnv::new(*env_cfg)?,
        CrazyflieHoverEnv::new(*env_cfg)?,
        &opts,
    )?;
    timed(&mut train_wall, &mut train_cpu, t0, c0);
    let mut evals = 0;
    let success = loop {
        let next = t.steps().saturating_add(a.eval_every).min(a.max_steps);
        let (t0, c0) = (Instant::now(), cpu_now());
        t.run_until(next, &mut [])?;
        timed(&mut train_wall, &mut train_cpu, t0, c0);
        let e0 = Instant::now();
        let mut agent = t.agent();
        let e = evaluate(&mut agent, &mut eval_env, a.eval_root, a.eval_episodes)?;
        eval_wall += e0.elapsed().as_secs_f64();
        evals += 1;
        if !a.quiet {
            println!(
                "  seed {seed} step {:>7}: success {:5.1}%  crashed {:5.1}%  length {:5.1}  final error {} m  offset ({:+.3}, {:+.3}, {:+.3})  train {train_wall:6.2} s  eval {eval_wall:5.2} s",
                t.steps(),
                100.0 * e.success,
                100.0 * e.crashed,
                e.length,
                if e.final_error.is_nan() {
                    "  n/a".to_string()
                } else {
                    format!("{:5.3}", e.final_error)
                },
                e.final_offset[0],
                e.final_offset[1],
                e.final_offset[2],
            );
        }
        if e.success >= a.target || t.steps() >= a.max_steps {
            break e.success;
        }
    };
    Ok(SeedRun {
        seed,
        reached: success >= a.target,
        steps: t.steps(),
        gradient_steps: t.gradient_steps(),
        episodes: t.episodes(),
        success,
        evals,
        train_wall,
        train_cpu,
        eval_wall,
        total_wall: total.elapsed().as_secs_f64(),
    })
}

fn csv(runs: &[SeedRun]) -> String {
    let mut s = String::from(
        "seed,reached,env_steps,gradient_steps,episodes,success,evals,train_wall_s,train_cpu_s,eval_wall_s,total_wall_s\n",
    );
    for r in runs {
        let cpu = r.train_cpu.map_or(String::new(), |c| format!("{c:.3}"));
        let _ = writeln!(
            s,
            "{},{},{},{},{},{:.2},{},{:.3},{cpu},{:.3},{:.3}",
            r.seed,
            r.reached,
            r.steps,
            r.gradient_steps,
            r.episodes,
            r.success,
            r.evals,
            r.train_wall,
            r.eval_wall,
            r.total_wall
        );
    }
    s
}

fn fmt_cpu(c: Option<f64>) -> String {
    c.map_or_else(|| "n/a".into(), |c| format!("{c:.2}"))
}

/// The config in the TOML file at `path`, if one is given.
fn read_toml<T: serde::de::DeserializeOwned>(
    path: Option<&std::path::Path>,
) -> Result<Option<T>, BoxError> {
    let Some(path) = path else { return Ok(None) };
    let text =
        std::fs::read_to_string(path).map_err(|e| format!("read {}: {e}", path.display()))?;
    Ok(Some(
        toml::from_str(&text).map_err(|e| format!("{}: {e}", path.display()))?,
    ))
}

fn main() {
    if let Err(e) = real_main() {
        eprintln!("hover_in_seconds: {e}");
        std::process::exit(2);
    }
}

fn real_main() -> Result<(), BoxError> {
    let a = parse_args(std::env::args().skip(1))?;
    if a.threads > 1 {
        kestrel_nn::set_parallelism(kestrel_nn::Parallelism::Pair);
    }
    let cfg = read_toml(a.config.as_deref())?.unwrap_or_else(Td3Config::hover_r2);
    cfg.validate()?;
    let env_cfg = read_toml(a.env_config.as_deref())?.unwrap_or_else(HoverConfig::linear_r2);
    // A bad env config fails here, before any training.
    CrazyflieHoverEnv::new(env_cfg)?;
    // Fail on a bad --out before training, not after.
    if let Some(dir) = a.out.as_ref().and_then(|p| p.parent())
        && !dir.as_os_str().is_empty()
    {
        std::fs::create_dir_all(dir).map_err(|e| format!("create {}: {e}", dir.display()))?;
    }
    println!(
        "TD3 `{}` on quad-hover-crazyflie{}: seeds {}..{}, eval every {} steps on {} starts (reset seeds {}+k), target {:.0}%, budget {} steps, {} thread(s)",
        a.config
            .as_ref()
            .map_or_else(|| "hover-r2".into(), |p| p.display().to_string()),
        a.env_config
            .as_ref()
            .map_or_else(|| "-linear-r2".into(), |p| format!(" ({})", p.display())),
        a.first_seed,
        a.first_seed + a.seeds - 1,
        a.eval_every,
        a.eval_episodes,
        a.eval_root,
        100.0 * a.target,
        a.max_steps,
        a.threads
    );
    let mut runs = Vec::new();
    for seed in a.first_seed..a.first_seed + a.seeds {
        runs.push(run_seed(&cfg, &env_cfg, seed, &a)?);
    }
    println!(
        "\n| seed | reached | env steps | success | train wall s | train CPU s | eval wall s | total wall s |"
    );
    println!("|---|---|---|---|---|---|---|---|");
    for r in &runs {
        println!(
            "| {} | {} | {} | {:.0}% | {:.2} | {} | {:.2} | {:.2} |",
            r.seed,
            if r.reached { "yes" } else { "no" },
            r.steps,
            100.0 * r.success,
            r.train_wall,
            fmt_cpu(r.train_cpu),
            r.eval_wall,
            r.total_wall
        );
    }
    let reached: Vec<&SeedRun> = runs.iter().filter(|r| r.reached).collect();
    println!(
        "\nreached {:.0}% within {} steps: {} of {} seeds",
        100.0 * a.target,
        a.max_steps,
        reached.len(),
        runs.len()
    );
    if !reached.is_empty() {
        let ci = |xs: &[f64]| stratified_bootstrap_ci(&[xs.to_vec()], mean, 10_000, 0.95, 0);
        let wall: Vec<f64> = reached.iter().map(|r| r.train_wall).collect();
        let total: Vec<f64> = reached.iter().map(|r| r.total_wall).collect();
        let steps: Vec<f64> = reached.iter().map(|r| r.steps as f64).collect();
        let (w, t, s) = (ci(&wall), ci(&total), ci(&steps));
        println!(
            "over those seeds: training wall {:.2} s [{:.2}, {:.2}], total wall {:.2} s [{:.2}, {:.2}], env steps {:.0} [{:.0}, {:.0}] (mean, 95% bootstrap CI)",
            w.point, w.low, w.high, t.point, t.low, t.high, s.point, s.low, s.high
        );
        let cpu: Option<Vec<f64>> = reached.iter().map(|r| r.train_cpu).collect();
        if let Some(cpu) = cpu {
            let c = ci(&cpu);
            println!(
                "training CPU {:.2} s [{:.2}, {:.2}]",
                c.point, c.low, c.high
            );
        }
    }
    if let Some(path) = &a.out {
        kestrel_core::harness::atomic_write(path, csv(&runs).as_bytes())?;
        println!("wrote {}", path.display());
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn args(v: &[&str]) -> Result<Args, String> {
        parse_args(v.iter().map(ToString::to_string))
    }

    #[test]
    fn bad_arguments_are_errors() {
        assert!(args(&["--seeds", "0"]).unwrap_err().contains("at least 1"));
        assert!(
            args(&["--seeds", "x"])
                .unwrap_err()
                .contains("whole number")
        );
        assert!(args(&["--target", "1.5"]).unwrap_err().contains("(0, 1]"));
        assert!(args(&["--out"]).unwrap_err().contains("needs a value"));
        assert!(args(&["--bogus", "1"]).unwrap_err().contains("unknown"));
        let a = args(&["--seeds", "2", "--first-seed", "100"]).unwrap();
        assert_eq!((a.seeds, a.first_seed, a.eval_root), (2, 100, EVAL_ROOT));
    }
}
