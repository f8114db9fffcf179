//! Learning tests on classic control with fixed seeds. Each run stops as soon as an
//! evaluation passes its threshold. All seeds are recorded by `examples/seeds.rs`.

use kestrel_classic::{make_cartpole, make_pendulum};
use kestrel_core::TrainOptions;
use kestrel_pg::StopOnReturn;
use kestrel_pg::ppo::{self, PpoConfig};
use kestrel_pg::trpo::{self, TrpoConfig};

fn opts(seed: u64, total: u64, every: u64) -> TrainOptions {
    TrainOptions {
        total_steps: total,
        seed,
        eval_every: every,
        eval_episodes: 10,
        ..TrainOptions::default()
    }
}

#[test]
fn ppo_solves_cartpole() {
    let mut stop = StopOnReturn { threshold: 475.0 };
    let (_, r) = ppo::train_with_callback(
        &PpoConfig::cartpole(),
        make_cartpole(),
        make_cartpole(),
        &opts(0, 100_000, 4096),
        &mut stop,
    )
    .unwrap();
    let best = r.best_eval_return().unwrap();
    assert!(best >= 475.0, "best eval {best} after {} steps", r.steps);
}

#[test]
fn trpo_solves_cartpole() {
    let mut stop = StopOnReturn { threshold: 475.0 };
    let (_, r) = trpo::train_with_callback(
        &TrpoConfig::cartpole(),
        make_cartpole(),
        make_cartpole(),
        &opts(0, 100_000, 4096),
        &mut stop,
    )
    .unwrap();
    let best = r.best_eval_return().unwrap();
    assert!(best >= 475.0, "best eval {best} after {} steps", r.steps);
}

#[test]
fn ppo_solves_pendulum() {
    let mut stop = StopOnReturn { threshold: -300.0 };
    let (_, r) = ppo::train_with_callback(
        &PpoConfig::pendulum(),
        make_pendulum(),
        make_pendulum(),
        &opts(0, 200_000, 8192),
        &mut stop,
    )
    .unwrap();
    let best = r.best_eval_return().unwrap();
    assert!(best >= -300.0, "best eval {best} after {} steps", r.steps);
}
