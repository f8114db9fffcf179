//! Learning tests on classic control with fixed seeds: each test needs 2 of seeds 0, 1, 2
//! to pass (it stops after two passes). Each run stops as soon as an evaluation (10
//! deterministic episodes) reaches its threshold. `examples/seeds.rs` records all seeds.

use kestrel_classic::{make_cartpole, make_pendulum};
use kestrel_core::StopAtReturn;
use kestrel_core::{TrainOptions, TrainReport};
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

/// Runs seeds 0, 1, 2 until two reach `threshold`; panics with every result otherwise.
fn two_of_three(threshold: f64, mut run: impl FnMut(u64) -> TrainReport) {
    let mut passes = 0;
    let mut results = Vec::new();
    for seed in 0..3 {
        let r = run(seed);
        let best = r.best_eval_return().unwrap_or(f64::NEG_INFINITY);
        results.push((seed, best, r.steps));
        if best >= threshold {
            passes += 1;
            if passes == 2 {
                return;
            }
        }
    }
    panic!("fewer than 2 of 3 seeds reached {threshold}: (seed, best eval, steps) = {results:?}");
}

#[test]
fn ppo_solves_cartpole_2_of_3_seeds() {
    two_of_three(475.0, |seed| {
        let mut stop = StopAtReturn(475.0);
        kestrel_pg::train_with_callbacks(
            &PpoConfig::cartpole(),
            make_cartpole(),
            make_cartpole(),
            &opts(seed, 100_000, 4096),
            &mut [&mut stop],
        )
        .unwrap()
        .1
    });
}

#[test]
fn trpo_solves_cartpole_2_of_3_seeds() {
    two_of_three(475.0, |seed| {
        let mut stop = StopAtReturn(475.0);
        kestrel_pg::train_with_callbacks(
            &TrpoConfig::cartpole(),
            make_cartpole(),
            make_cartpole(),
            &opts(seed, 100_000, 4096),
            &mut [&mut stop],
        )
        .unwrap()
        .1
    });
}

#[test]
fn ppo_solves_pendulum_2_of_3_seeds() {
    two_of_three(-300.0, |seed| {
        let mut stop = StopAtReturn(-300.0);
        kestrel_pg::train_with_callbacks(
            &PpoConfig::pendulum(),
            make_pendulum(),
            make_pendulum(),
            &opts(seed, 200_000, 8192),
            &mut [&mut stop],
        )
        .unwrap()
        .1
    });
}
