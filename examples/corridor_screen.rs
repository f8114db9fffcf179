//! Screening runs on the static corridor (issue 20): DQN or Double DQN with the `corridor`
//! preset, one knob of the task or the learner changed from the command line, then greedy
//! flights through layouts that no reported evaluation uses.
//!
//! `cargo run --release --example corridor_screen -- [--env NAME] [--algo dqn|ddqn]
//! [--time-limit terminal|truncate] [--reward-scale C] [--loss huber|mse] [--n-step N] [--seed S]
//! [--steps N] [--layouts K] [--layout-root R]`
//!
//! Defaults: `corridor-static-small` (40 × 40 depth, two levels: a run takes about 40 s),
//! DQN, the thesis's terminal time limit, no reward scaling, the Huber loss, seed 5100 (a
//! tuning seed: the tables train with 5000–5004), 10 000 env steps, 100 layouts reset from
//! seed 800 003 + k (the tables fly 3 000 003 + k).
//!
//! Prints the training wall time and, for the final weights: the goal, collision and
//! time-limit rates and the mean steps of a flight.

use std::time::Instant;

use kestrel::core::{Env, TrainOptions};
use kestrel::corridor::{CorridorStatic, TimeLimitRule, corridor_config};
use kestrel::value::{DqnAgent, DqnConfig, TdLoss};

type BoxError = Box<dyn std::error::Error + Send + Sync>;

struct Args {
    env: String,
    algo: String,
    time_limit: TimeLimitRule,
    reward_scale: f32,
    mse: bool,
    n_step: usize,
    seed: u64,
    steps: u64,
    layouts: u64,
    layout_root: u64,
}

fn parse(argv: impl IntoIterator<Item = String>) -> Result<Args, String> {
    let mut a = Args {
        env: "corridor-static-small".into(),
        algo: "dqn".into(),
        time_limit: TimeLimitRule::Terminal,
        reward_scale: 1.0,
        mse: false,
        n_step: 1,
        seed: 5100,
        steps: 10_000,
        layouts: 100,
        layout_root: 800_003,
    };
    let mut it = argv.into_iter();
    while let Some(flag) = it.next() {
        let v = it.next().ok_or_else(|| format!("{flag} needs a value"))?;
        let bad = |what: &str| format!("{flag} needs {what}, got `{v}`");
        let whole = || v.parse::<u64>().map_err(|_| bad("a whole number"));
        match flag.as_str() {
            "--env" => a.env = v,
            "--algo" if v == "dqn" || v == "ddqn" => a.algo = v,
            "--algo" => return Err(bad("dqn or ddqn")),
            "--time-limit" => {
                a.time_limit = match v.as_str() {
                    "terminal" => TimeLimitRule::Terminal,
                    "truncate" => TimeLimitRule::Truncate,
                    _ => return Err(bad("terminal or truncate")),
                }
            }
            "--reward-scale" => {
                a.reward_scale = v
                    .parse()
                    .ok()
                    .filter(|c: &f32| c.is_finite() && *c > 0.0)
                    .ok_or_else(|| bad("a number > 0"))?;
            }
            "--loss" => {
                a.mse = match v.as_str() {
                    "huber" => false,
                    "mse" => true,
                    _ => return Err(bad("huber or mse")),
                }
            }
            "--n-step" => a.n_step = whole()?.max(1) as usize,
            "--seed" => a.seed = whole()?,
            "--steps" => a.steps = whole()?,
            "--layouts" => a.layouts = whole()?.max(1),
            "--layout-root" => a.layout_root = whole()?,
            _ => return Err(format!("unknown flag {flag}")),
        }
    }
    Ok(a)
}

/// Goal, collision and time-limit rates and the mean steps of greedy flights from
/// `reset(Some(seed))` for each seed.
fn fly(
    agent: &mut DqnAgent,
    env: &mut CorridorStatic,
    seeds: impl Iterator<Item = u64>,
) -> Result<[f64; 4], BoxError> {
    let (mut out, mut n) = ([0.0; 4], 0.0);
    for seed in seeds {
        let (mut obs, _) = env.reset(Some(seed))?;
        let mut steps = 0;
        loop {
            let s = env.step(&agent.predict(&obs)?)?;
            steps += 1;
            if s.done() {
                let goal = s.info.success() == Some(true);
                let collision = s.info.flag("collision") == Some(true);
                out[0] += f64::from(u8::from(goal));
                out[1] += f64::from(u8::from(collision));
                out[2] += f64::from(u8::from(!goal && !collision));
                out[3] += steps as f64;
                break;
            }
            obs = s.obs;
        }
        n += 1.0;
    }
    Ok(out.map(|x| x / n))
}

fn main() {
    if let Err(e) = real_main() {
        eprintln!("corridor_screen: {e}");
        std::process::exit(2);
    }
}

fn real_main() -> Result<(), BoxError> {
    let a = parse(std::env::args().skip(1))?;
    let cfg = corridor_config(&a.env)
        .ok_or_else(|| {
            format!(
                "--env `{}`: one of corridor-static, corridor-static-small",
                a.env
            )
        })?
        .with_time_limit(a.time_limit);
    let mut dqn = DqnConfig::corridor();
    if a.algo == "ddqn" {
        dqn = kestrel::value::ddqn::config(&dqn);
    }
    dqn.reward_scale = a.reward_scale;
    if a.mse {
        dqn.loss = TdLoss::Mse;
    }
    dqn.n_step = a.n_step;
    let opts = TrainOptions {
        total_steps: a.steps,
        seed: a.seed,
        eval_every: 0,
        ..TrainOptions::default()
    };
    let t0 = Instant::now();
    let mut t = kestrel::core::offpolicy::trainer(
        &dqn,
        CorridorStatic::new(cfg)?,
        CorridorStatic::new(cfg)?,
        &opts,
    )?;
    t.run_until(a.steps, &mut [])?;
    let wall = t0.elapsed().as_secs_f64();
    let mut agent = t.agent();
    let mut env = CorridorStatic::new(cfg)?;
    let [goal, collision, timeout, steps] = fly(
        &mut agent,
        &mut env,
        (0..a.layouts).map(|k| a.layout_root + k),
    )?;
    println!(
        "{} {} seed {} (time limit {:?}, reward scale {}, loss {}, n-step {}): {} steps, {} episodes, {wall:.1} s | {} layouts: goal {:.0}%, collision {:.0}%, time limit {:.0}%, {steps:.0} steps",
        a.env,
        a.algo,
        a.seed,
        a.time_limit,
        a.reward_scale,
        if a.mse { "mse" } else { "huber" },
        a.n_step,
        t.steps(),
        t.episodes(),
        a.layouts,
        100.0 * goal,
        100.0 * collision,
        100.0 * timeout,
    );
    Ok(())
}
