//! Pendulum-v1 learning runs for every algorithm of the crate, several seeds, stopping at
//! the first evaluation with mean return >= -200 (10 episodes).
//!
//! `cargo run --release -p kestrel-ac --example pendulum -- [algo|all] [seeds] [steps]`

use std::time::Instant;

use kestrel_ac::{ddpg, sac, sd3, td3};
use kestrel_core::StopAtReturn;
use kestrel_core::{Callback, TrainOptions, TrainReport};

fn run(algo: &str, seed: u64, steps: u64) -> Result<TrainReport, kestrel_ac::AcError> {
    let opts = TrainOptions {
        total_steps: steps,
        seed,
        eval_every: 1_000,
        eval_episodes: 10,
        ..TrainOptions::default()
    };
    let mut stop = StopAtReturn(-200.0);
    let cbs: &mut [&mut dyn Callback] = &mut [&mut stop];
    let (e, v) = (
        kestrel_classic::make_pendulum(),
        kestrel_classic::make_pendulum(),
    );
    Ok(match algo {
        "td3" => kestrel_ac::train_with_callbacks(&td3::Td3Config::fast(), e, v, &opts, cbs)?.1,
        "sac" => kestrel_ac::train_with_callbacks(&sac::SacConfig::fast(), e, v, &opts, cbs)?.1,
        "sd3" => kestrel_ac::train_with_callbacks(&sd3::Sd3Config::fast(), e, v, &opts, cbs)?.1,
        "ddpg" => kestrel_ac::train_with_callbacks(&ddpg::DdpgConfig::fast(), e, v, &opts, cbs)?.1,
        other => panic!("unknown algo {other}"),
    })
}

fn main() -> Result<(), kestrel_ac::AcError> {
    let args: Vec<String> = std::env::args().collect();
    let which = args.get(1).map_or("all", String::as_str);
    let seeds: u64 = args.get(2).and_then(|s| s.parse().ok()).unwrap_or(3);
    let steps: u64 = args.get(3).and_then(|s| s.parse().ok()).unwrap_or(20_000);
    let algos: Vec<&str> = if which == "all" {
        vec!["td3", "sac", "sd3", "ddpg"]
    } else {
        vec![which]
    };
    println!("| algo | seed | solved | steps | best eval | wall s |");
    println!("|---|---|---|---|---|---|");
    for a in algos {
        for seed in 0..seeds {
            let t = Instant::now();
            let r = run(a, seed, steps)?;
            let best = r.best_eval_return().unwrap_or(f64::NAN);
            println!(
                "| {a} | {seed} | {} | {} | {best:.1} | {:.2} |",
                best >= -200.0,
                r.steps,
                t.elapsed().as_secs_f64()
            );
        }
    }
    Ok(())
}
