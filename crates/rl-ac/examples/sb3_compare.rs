//! Wall-clock against Stable-Baselines3 on Pendulum-v1.
//!
//! 1. Equal settings: TD3 with SB3's (rl-zoo) settings of `shared/anchors/sb3_pendulum.py`:
//!    400-300 nets, batch 256, lr 1e-3, γ 0.98, 1000 random steps, one update per step,
//!    15 000 steps; one evaluation of 10 episodes at the end (not timed, as in the script).
//! 2. Time to solve: the `fast` TD3 preset, stopping at the first evaluation (every 1000
//!    steps, 10 episodes) with mean return >= -200; wall time includes the evaluations.
//!
//! `cargo run --release -p kestrel-ac --example sb3_compare -- [seeds]`

use std::time::Instant;

use kestrel_ac::td3;
use kestrel_core::StopAtReturn;
use kestrel_core::{Callback, TrainOptions, evaluate};

fn main() -> Result<(), kestrel_ac::AcError> {
    let seeds: u64 = std::env::args()
        .nth(1)
        .and_then(|s| s.parse().ok())
        .unwrap_or(3);
    let mk = kestrel_classic::make_pendulum;

    let mut cfg = td3::Td3Config::default();
    cfg.off.gamma = 0.98;
    cfg.off.buffer_size = 200_000;
    cfg.off.batch_size = 256;
    cfg.off.learning_starts = 1_000;
    let opts = TrainOptions {
        total_steps: 15_000,
        seed: 0,
        eval_every: 0,
        ..TrainOptions::default()
    };
    let t = Instant::now();
    let (mut agent, _) = kestrel_ac::train(&cfg, mk(), mk(), &opts)?;
    let wall = t.elapsed().as_secs_f64();
    let mut env = mk();
    let ev = evaluate(
        &mut env,
        |o: &Vec<f32>| agent.predict(o).unwrap_or_else(|_| vec![0.0]),
        10,
        12345,
        15_000,
    )?;
    println!(
        "equal settings: kestrel td3 steps=15000 wall_s={wall:.1} sps={:.0} eval_return={:.1}+-{:.1}  (SB3: 179 s, 84 sps, -160)",
        15_000.0 / wall,
        ev.mean_return,
        ev.std_return
    );

    println!("| seed | solved | steps | best eval | wall s |");
    println!("|---|---|---|---|---|");
    for seed in 0..seeds {
        let o = TrainOptions {
            total_steps: 20_000,
            seed,
            eval_every: 1_000,
            eval_episodes: 10,
            ..TrainOptions::default()
        };
        let mut stop = StopAtReturn(-200.0);
        let cbs: &mut [&mut dyn Callback] = &mut [&mut stop];
        let t = Instant::now();
        let (_, r) =
            kestrel_ac::train_with_callbacks(&td3::Td3Config::fast(), mk(), mk(), &o, cbs)?;
        let best = r.best_eval_return().unwrap_or(f64::NAN);
        println!(
            "| {seed} | {} | {} | {best:.1} | {:.2} |",
            best >= -200.0,
            r.steps,
            t.elapsed().as_secs_f64()
        );
    }
    Ok(())
}
