//! Runs the learning-test configurations on seeds 0, 1 and 2 and prints, per run, the env
//! steps at which an evaluation first passed the threshold (or the best evaluation if none
//! did) and the wall time.
//!
//! `cargo run -p kestrel-pg --example seeds [--release]`

use std::time::Instant;

use kestrel_classic::{make_cartpole, make_pendulum};
use kestrel_core::StopAtReturn;
use kestrel_core::{TrainOptions, TrainReport};
use kestrel_pg::PgError;
use kestrel_pg::ppo::PpoConfig;
use kestrel_pg::trpo::TrpoConfig;

fn opts(seed: u64, total: u64, every: u64) -> TrainOptions {
    TrainOptions {
        total_steps: total,
        seed,
        eval_every: every,
        eval_episodes: 10,
        ..TrainOptions::default()
    }
}

fn line(name: &str, seed: u64, threshold: f64, r: &TrainReport, wall: f64) {
    let best = r.best_eval_return().unwrap_or(f64::NAN);
    let passed = r.evals.iter().find(|e| e.mean_return >= threshold);
    match passed {
        Some(e) => println!(
            "| {name} | {seed} | passed at {} steps | {:.1} | {wall:.1} s |",
            e.step, e.mean_return
        ),
        None => println!(
            "| {name} | {seed} | not reached in {} steps | best {best:.1} | {wall:.1} s |",
            r.steps
        ),
    }
}

fn main() -> Result<(), PgError> {
    println!("| run | seed | result | eval return | wall |\n|---|---|---|---|---|");
    for seed in 0..3 {
        let t = Instant::now();
        let mut stop = StopAtReturn(475.0);
        let (_, r) = kestrel_pg::train_with_callbacks(
            &PpoConfig::cartpole(),
            make_cartpole(),
            make_cartpole(),
            &opts(seed, 100_000, 4096),
            &mut [&mut stop],
        )?;
        line(
            "PPO CartPole-v1 (>= 475, 100k)",
            seed,
            475.0,
            &r,
            t.elapsed().as_secs_f64(),
        );
    }
    for seed in 0..3 {
        let t = Instant::now();
        let mut stop = StopAtReturn(475.0);
        let (_, r) = kestrel_pg::train_with_callbacks(
            &TrpoConfig::cartpole(),
            make_cartpole(),
            make_cartpole(),
            &opts(seed, 100_000, 4096),
            &mut [&mut stop],
        )?;
        line(
            "TRPO CartPole-v1 (>= 475, 100k)",
            seed,
            475.0,
            &r,
            t.elapsed().as_secs_f64(),
        );
    }
    for seed in 0..3 {
        let t = Instant::now();
        let mut stop = StopAtReturn(-300.0);
        let (_, r) = kestrel_pg::train_with_callbacks(
            &PpoConfig::pendulum(),
            make_pendulum(),
            make_pendulum(),
            &opts(seed, 200_000, 8192),
            &mut [&mut stop],
        )?;
        line(
            "PPO Pendulum-v1 (>= -300, 200k)",
            seed,
            -300.0,
            &r,
            t.elapsed().as_secs_f64(),
        );
    }
    Ok(())
}
