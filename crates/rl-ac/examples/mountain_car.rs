//! ETGL-DDPG against DDPG on MountainCarContinuous-v0 (sparse reward: +100 at the goal,
//! −0.1·a² per step), same budget, same `fast` loop (64-64 nets, batch 128, lr 1e-3),
//! OU exploration (θ 0.15, σ 0.2, dt 1e-2) for both. ETGL adds the GDRB (success = reached
//! the flag), longest n-step targets (n_max 5) and a goal-direction bias toward +x (the
//! flag's side), decaying over the first half of the budget. A third row runs ETGL with the
//! optional εt-greedy search.
//!
//! `cargo run --release -p kestrel-ac --example mountain_car -- [seeds] [steps]`

use std::time::Instant;

use kestrel_ac::{NoiseConfig, ddpg, etgl};
use kestrel_core::{TrainOptions, TrainReport};

fn summary(name: &str, seed: u64, r: &TrainReport, wall: f64) {
    let successes = r
        .episodes_log
        .iter()
        .filter(|e| e.success == Some(true))
        .count();
    let last = r.last_eval().map_or(f64::NAN, |e| e.mean_return);
    let best = r.best_eval_return().unwrap_or(f64::NAN);
    let first = r
        .episodes_log
        .iter()
        .find(|e| e.success == Some(true))
        .map_or_else(|| "-".to_string(), |e| e.step.to_string());
    println!(
        "| {name} | {seed} | {} | {successes} | {first} | {best:.1} | {last:.1} | {wall:.1} |",
        r.episodes
    );
}

fn main() -> Result<(), kestrel_ac::AcError> {
    let args: Vec<String> = std::env::args().collect();
    let seeds: u64 = args.get(1).and_then(|s| s.parse().ok()).unwrap_or(3);
    let steps: u64 = args.get(2).and_then(|s| s.parse().ok()).unwrap_or(30_000);
    let mk = kestrel_classic::make_mountain_car_continuous;
    let mut d = ddpg::DdpgConfig::fast();
    d.exploration = NoiseConfig::ou();
    let mut e = etgl::EtglConfig::fast();
    e.ddpg = d.clone();
    e.goal_direction = etgl::GoalDirection::Constant(vec![1.0]);
    e.goal_bias_decay_steps = steps / 2;
    // The same ETGL with the optional εt-greedy search (`EtglConfig::search`, defaults).
    let mut es = e.clone();
    es.search = Some(etgl::EpsTGreedy::default());
    println!(
        "| algo | seed | episodes | successful train episodes | first success step | best eval | last eval | wall s |"
    );
    println!("|---|---|---|---|---|---|---|---|");
    for seed in 0..seeds {
        let opts = TrainOptions {
            total_steps: steps,
            seed,
            eval_every: 5_000,
            eval_episodes: 5,
            ..TrainOptions::default()
        };
        let t = Instant::now();
        let (_, r) = kestrel_ac::train(&d, mk(), mk(), &opts)?;
        summary("ddpg", seed, &r, t.elapsed().as_secs_f64());
        let t = Instant::now();
        let (_, r) = kestrel_ac::train(&e, mk(), mk(), &opts)?;
        summary("etgl", seed, &r, t.elapsed().as_secs_f64());
        let t = Instant::now();
        let (_, r) = kestrel_ac::train(&es, mk(), mk(), &opts)?;
        summary("etgl+εt", seed, &r, t.elapsed().as_secs_f64());
    }
    Ok(())
}
