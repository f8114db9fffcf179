//! How far a trained DQN or Double DQN's values are from the returns its greedy policy earns
//! (issue 20: why DQN fails on the corridor where DDQN flies it).
//!
//! `cargo run --release --example q_bias -- [--best] [--episodes N] [--seed S] RUN_DIR...`
//!
//! For each run directory (a `dqn` or `ddqn` run of `kestrel train --run-dir` or of a
//! sweep), the greedy policy flies `N` episodes (default 20) reset from seed `S + k`
//! (default 3 000 003, the corridor's held-out layouts). At every step `t` it records the
//! greedy value `max_a Q(s_t, a)` and the discounted return the flight then earned,
//! `G_t = Σ_k γ^k r_{t+k}` (γ of the run's config; nothing after the episode's end: the
//! corridor ends every flight with a terminal step). Their difference is the bias that
//! van Hasselt et al. (2016, "Deep reinforcement learning with double Q-learning", Fig. 3)
//! measure the same way; for a Q-function of the greedy policy it is zero in expectation.
//! Values are divided by the run's `reward_scale`, so that they are in the env's units.
//! The action gap (the greedy value minus the second best) is printed beside it, because a
//! small gap is what lets a greedy policy loop.
//!
//! Prints one row per run: mean `Q(s_0)` and `G_0`, the mean bias over every step of
//! every flight and over the flights' last 50 steps, the standard deviations of the values
//! and the returns over every step and their correlation (a Q-function that tells states
//! apart has a spread like the returns' and a correlation near 1), the median action gap,
//! and the outcome counts. `--best` loads the policy kept at the best evaluation (`RUN/best/`).

use std::path::PathBuf;

use kestrel::policy::Policy;
use kestrel::registry::{AnyEnv, make_env};
use kestrel::train::RunSpec;

type BoxError = Box<dyn std::error::Error + Send + Sync>;

struct Args {
    best: bool,
    episodes: u64,
    seed: u64,
    runs: Vec<PathBuf>,
}

fn parse(argv: impl IntoIterator<Item = String>) -> Result<Args, String> {
    let mut a = Args {
        best: false,
        episodes: 20,
        seed: 3_000_003,
        runs: Vec::new(),
    };
    let mut it = argv.into_iter();
    while let Some(arg) = it.next() {
        let mut number = |flag: &str| -> Result<u64, String> {
            let v = it.next().ok_or_else(|| format!("{flag} needs a value"))?;
            v.parse()
                .map_err(|_| format!("{flag} needs a whole number, got `{v}`"))
        };
        match arg.as_str() {
            "--best" => a.best = true,
            "--episodes" => a.episodes = number("--episodes")?.max(1),
            "--seed" => a.seed = number("--seed")?,
            f if f.starts_with("--") => return Err(format!("unknown flag {f}")),
            _ => a.runs.push(arg.into()),
        }
    }
    if a.runs.is_empty() {
        return Err("give at least one run directory".into());
    }
    Ok(a)
}

/// One flight: the greedy value and the action gap at each step, the rewards, the outcome.
struct Flight {
    q: Vec<f64>,
    gap: Vec<f64>,
    rewards: Vec<f64>,
    outcome: &'static str,
}

/// `G_t = r_t + γ G_{t+1}`, backwards from the episode's terminal step.
fn discounted_returns(rewards: &[f64], gamma: f64) -> Vec<f64> {
    let mut g = vec![0.0; rewards.len()];
    let mut acc = 0.0;
    for t in (0..rewards.len()).rev() {
        acc = rewards[t] + gamma * acc;
        g[t] = acc;
    }
    g
}

fn fly(
    policy: &mut Policy,
    env: &mut kestrel::core::DynDiscreteEnv,
    seed: u64,
) -> Result<Flight, BoxError> {
    let Policy::Value(agent) = policy else {
        return Err("q_bias needs a dqn or ddqn run".into());
    };
    let (mut obs, _) = env.reset(Some(seed))?;
    let mut f = Flight {
        q: Vec::new(),
        gap: Vec::new(),
        rewards: Vec::new(),
        outcome: "time limit",
    };
    loop {
        let q = agent.q_values(&obs)?;
        let mut sorted: Vec<f64> = q.iter().map(|&v| f64::from(v)).collect();
        sorted.sort_by(|a, b| b.total_cmp(a));
        f.q.push(sorted[0]);
        f.gap
            .push(sorted[0] - sorted.get(1).copied().unwrap_or(sorted[0]));
        let a = agent.predict(&obs)?;
        let s = env.step(&a)?;
        f.rewards.push(s.reward);
        if s.done() {
            if s.info.success() == Some(true) {
                f.outcome = "goal";
            } else if s.info.flag("collision") == Some(true) {
                f.outcome = "collision";
            } else if s.truncated {
                f.outcome = "truncated";
            }
            return Ok(f);
        }
        obs = s.obs;
    }
}

fn mean(x: &[f64]) -> f64 {
    if x.is_empty() {
        f64::NAN
    } else {
        x.iter().sum::<f64>() / x.len() as f64
    }
}

/// The standard deviations of `x` and `y` and their Pearson correlation.
fn moments(x: &[f64], y: &[f64]) -> (f64, f64, f64) {
    let (mx, my) = (mean(x), mean(y));
    let (mut sxx, mut syy, mut sxy) = (0.0, 0.0, 0.0);
    for (a, b) in x.iter().zip(y) {
        sxx += (a - mx) * (a - mx);
        syy += (b - my) * (b - my);
        sxy += (a - mx) * (b - my);
    }
    let n = x.len() as f64;
    ((sxx / n).sqrt(), (syy / n).sqrt(), sxy / (sxx * syy).sqrt())
}

fn run(args: &Args) -> Result<(), BoxError> {
    println!(
        "run | Q(s0) | G0 | bias, all steps | bias, last 50 steps | sd of Q | sd of G | corr(Q, G) | median action gap | goal/collision/time limit"
    );
    for dir in &args.runs {
        let spec = RunSpec::read(dir)?;
        let mut policy = if args.best {
            Policy::load_best(dir)?
        } else {
            Policy::load(dir)?
        };
        // Q is in units of `reward_scale` × the env's reward; G in the env's.
        let (gamma, scale) = match &policy {
            Policy::Value(a) => (
                f64::from(a.config().gamma),
                f64::from(a.config().reward_scale),
            ),
            _ => return Err(format!("{}: not a dqn or ddqn run", dir.display()).into()),
        };
        let AnyEnv::Discrete(mut env) = make_env(&spec.env)? else {
            return Err(format!("{}: env {} has box actions", dir.display(), spec.env).into());
        };
        let (mut q0, mut g0, mut bias_all, mut bias_end, mut gaps) =
            (Vec::new(), Vec::new(), Vec::new(), Vec::new(), Vec::new());
        let (mut qs, mut gs) = (Vec::new(), Vec::new());
        let mut outcomes = [0usize; 3];
        for k in 0..args.episodes {
            let mut f = fly(&mut policy, &mut env, args.seed + k)?;
            f.q.iter_mut()
                .chain(f.gap.iter_mut())
                .for_each(|v| *v /= scale);
            let g = discounted_returns(&f.rewards, gamma);
            q0.push(f.q[0]);
            g0.push(g[0]);
            let n = f.q.len();
            qs.extend_from_slice(&f.q);
            gs.extend_from_slice(&g);
            for t in 0..n {
                bias_all.push(f.q[t] - g[t]);
                if t + 50 >= n {
                    bias_end.push(f.q[t] - g[t]);
                }
            }
            gaps.extend_from_slice(&f.gap);
            outcomes[match f.outcome {
                "goal" => 0,
                "collision" => 1,
                _ => 2,
            }] += 1;
        }
        gaps.sort_by(f64::total_cmp);
        let (sq, sg, r) = moments(&qs, &gs);
        println!(
            "{} | {:.1} | {:.1} | {:+.1} | {:+.1} | {:.1} | {:.1} | {:.2} | {:.3} | {}/{}/{}",
            dir.display(),
            mean(&q0),
            mean(&g0),
            mean(&bias_all),
            mean(&bias_end),
            sq,
            sg,
            r,
            gaps[gaps.len() / 2],
            outcomes[0],
            outcomes[1],
            outcomes[2]
        );
    }
    Ok(())
}

fn main() {
    let result = parse(std::env::args().skip(1))
        .map_err(BoxError::from)
        .and_then(|a| run(&a));
    if let Err(e) = result {
        eprintln!("error: {e}");
        std::process::exit(1);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn discounted_returns_match_the_sum() {
        let r = [1.0, -2.0, 0.5, 10.0];
        let g = discounted_returns(&r, 0.9);
        for t in 0..r.len() {
            let direct: f64 = (t..r.len())
                .map(|k| 0.9f64.powi((k - t) as i32) * r[k])
                .sum();
            assert!((g[t] - direct).abs() < 1e-12, "t {t}: {} vs {direct}", g[t]);
        }
    }
}
