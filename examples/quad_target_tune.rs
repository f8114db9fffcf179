//! Tuning runs on `quad-target` variants with two of the task's knobs overridden (issue 17):
//! TD3 with a named preset on a named variant, with its linear distance weight and action
//! repeat set from the command line, then greedy flights from the paper's start and from
//! perturbed starts around it.
//!
//! `cargo run --release --example quad_target_tune -- [--env NAME] [--preset NAME]
//! [--linear W] [--bonus B,S] [--crash R] [--alive C] [--relative yes|no] [--repeat R] [--seed S] [--steps N] [--starts K] [--start-root R]`
//!
//! Defaults: `quad-target-hover-rates-explore-linear`, TD3 `hover-r2` (or `hover`,
//! `etgl-paper`, `default`), the variant's own
//! weight and repeat, seed 200 (a tuning seed: no table row trains with it), 150 000 env
//! steps, 20 perturbed starts (±0.5 m, ±10°, as the held-out test of `reproduce etgl`) reset
//! from seed 900 017 + k, which no reported evaluation uses. The held-out starts of the
//! tables (2 000 017 + k) are never flown here.
//!
//! Prints the training wall time, then per flight set: success rate, crashes, and the mean
//! RMSE to the target over the last 3 s.

use std::time::Instant;

use kestrel::ac::td3::Td3Config;
use kestrel::core::{Env, TrainOptions};
use kestrel::quad::{QuadTargetConfig, QuadTargetEnv};

type BoxError = Box<dyn std::error::Error + Send + Sync>;

struct Args {
    env: String,
    preset: String,
    linear: Option<f64>,
    bonus: Option<(f64, f64)>,
    crash: Option<f64>,
    alive: Option<f64>,
    relative: bool,
    repeat: Option<usize>,
    seed: u64,
    steps: u64,
    starts: u64,
    start_root: u64,
}

fn parse(argv: impl IntoIterator<Item = String>) -> Result<Args, String> {
    let mut a = Args {
        env: "quad-target-hover-rates-explore-linear".into(),
        preset: "hover-r2".into(),
        linear: None,
        bonus: None,
        crash: None,
        alive: None,
        relative: false,
        repeat: None,
        seed: 200,
        steps: 150_000,
        starts: 20,
        start_root: 900_017,
    };
    let mut it = argv.into_iter();
    while let Some(flag) = it.next() {
        let v = it.next().ok_or_else(|| format!("{flag} needs a value"))?;
        let bad = |what: &str| format!("{flag} needs {what}, got `{v}`");
        match flag.as_str() {
            "--env" => a.env = v,
            "--preset" => a.preset = v,
            "--linear" => {
                a.linear = Some(
                    v.parse()
                        .ok()
                        .filter(|w: &f64| w.is_finite() && *w >= 0.0)
                        .ok_or_else(|| bad("a number >= 0"))?,
                );
            }
            "--bonus" => {
                // `B,S`: precision bonus weight and scale (m).
                let (b, sc) = v.split_once(',').ok_or_else(|| bad("`B,S`"))?;
                let (b, sc): (f64, f64) = (
                    b.parse().map_err(|_| bad("`B,S`"))?,
                    sc.parse().map_err(|_| bad("`B,S`"))?,
                );
                a.bonus = Some((b, sc));
            }
            "--crash" => {
                a.crash = Some(
                    v.parse()
                        .ok()
                        .filter(|r: &f64| r.is_finite())
                        .ok_or_else(|| bad("a finite number"))?,
                );
            }
            "--relative" => {
                a.relative = match v.as_str() {
                    "yes" => true,
                    "no" => false,
                    _ => return Err(bad("yes or no")),
                }
            }
            "--alive" => {
                a.alive = Some(
                    v.parse()
                        .ok()
                        .filter(|r: &f64| r.is_finite() && *r >= 0.0)
                        .ok_or_else(|| bad("a finite number >= 0"))?,
                );
            }
            "--repeat" => {
                a.repeat = Some(
                    v.parse()
                        .ok()
                        .filter(|r| *r >= 1)
                        .ok_or_else(|| bad("a whole number >= 1"))?,
                );
            }
            "--seed" => a.seed = v.parse().map_err(|_| bad("a whole number"))?,
            "--steps" => a.steps = v.parse().map_err(|_| bad("a whole number"))?,
            "--starts" => a.starts = v.parse().map_err(|_| bad("a whole number"))?,
            "--start-root" => a.start_root = v.parse().map_err(|_| bad("a whole number"))?,
            other => return Err(format!("unknown argument `{other}`")),
        }
    }
    Ok(a)
}

/// Greedy flights: (success rate, crash rate, mean last-3-s RMSE).
fn fly(
    agent: &mut kestrel::ac::Agent,
    env: &mut QuadTargetEnv,
    seeds: impl Iterator<Item = u64>,
) -> Result<(f64, f64, f64), BoxError> {
    let (mut ok, mut crashed, mut rmse, mut n) = (0usize, 0usize, 0.0, 0usize);
    for seed in seeds {
        let (mut obs, _) = env.reset(Some(seed))?;
        loop {
            let a = agent.predict(&obs)?;
            let s = env.step(&a)?;
            obs = s.obs;
            if s.terminated || s.truncated {
                ok += usize::from(s.info.success() == Some(true));
                crashed += usize::from(s.terminated);
                rmse += s
                    .info
                    .get(kestrel::quad::target::TRACKING_RMSE)
                    .unwrap_or(f64::NAN);
                n += 1;
                break;
            }
        }
    }
    let n = n.max(1) as f64;
    Ok((ok as f64 / n, crashed as f64 / n, rmse / n))
}

fn main() {
    if let Err(e) = real_main() {
        eprintln!("quad_target_tune: {e}");
        std::process::exit(2);
    }
}

fn real_main() -> Result<(), BoxError> {
    let a = parse(std::env::args().skip(1))?;
    let mut cfg = QuadTargetConfig::named(&a.env)
        .ok_or_else(|| format!("no quad-target variant `{}`", a.env))?;
    if let Some(w) = a.linear {
        cfg.linear_distance_weight = w;
    }
    if let Some((b, sc)) = a.bonus {
        cfg.precision_bonus = b;
        cfg.precision_scale = sc;
    }
    if let Some(r) = a.crash {
        cfg.crash_reward = r;
    }
    if let Some(r) = a.repeat {
        cfg.action_repeat = r;
    }
    if let Some(c) = a.alive {
        cfg.alive_bonus = c;
    }
    if a.relative {
        cfg.observe_relative = true;
    }
    let td3 = match a.preset.as_str() {
        "hover-r2" => Td3Config::hover_r2(),
        "hover" => Td3Config::hover(),
        "etgl-paper" => Td3Config::etgl_paper(),
        "default" => Td3Config::default(),
        other => {
            return Err(
                format!("--preset `{other}`: one of hover-r2, hover, etgl-paper, default").into(),
            );
        }
    };
    let opts = TrainOptions {
        total_steps: a.steps,
        seed: a.seed,
        eval_every: 0,
        ..TrainOptions::default()
    };
    let t0 = Instant::now();
    let mut t = kestrel::ac::trainer(
        &td3,
        QuadTargetEnv::new(cfg)?,
        QuadTargetEnv::new(cfg)?,
        &opts,
    )?;
    t.run_until(a.steps, &mut [])?;
    let wall = t0.elapsed().as_secs_f64();
    let mut agent = t.agent();
    let mut paper = QuadTargetEnv::new(cfg.paper_start())?;
    let (s0, c0, r0) = fly(&mut agent, &mut paper, std::iter::once(0))?;
    let mut around = cfg.paper_start();
    around.start_position_noise = 0.5;
    around.start_attitude_noise = 10f64.to_radians();
    let mut around = QuadTargetEnv::new(around)?;
    let (s1, c1, r1) = fly(
        &mut agent,
        &mut around,
        (0..a.starts).map(|k| a.start_root + k),
    )?;
    println!(
        "{} (linear {}, bonus {}·exp(−(d/{})²), crash {}, alive {}, relative {}, repeat {}) td3 {} seed {}: {} steps, {} episodes, {wall:.1} s | paper start: success {:.0}%, crashed {:.0}%, RMSE last 3 s {r0:.3} m | {} starts: success {:.0}%, crashed {:.0}%, RMSE {r1:.3} m",
        a.env,
        cfg.linear_distance_weight,
        cfg.precision_bonus,
        cfg.precision_scale,
        cfg.crash_reward,
        cfg.alive_bonus,
        cfg.observe_relative,
        cfg.action_repeat,
        a.preset,
        a.seed,
        t.steps(),
        t.episodes(),
        100.0 * s0,
        100.0 * c0,
        a.starts,
        100.0 * s1,
        100.0 * c1,
    );
    Ok(())
}
