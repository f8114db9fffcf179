//! Learning tests on Pendulum-v1 with the `fast` presets: a run stops at the first
//! evaluation (10 episodes, every 1000 steps) whose mean return is >= -200, within 20k env
//! steps. TD3 must pass on 2 of 3 seeds (the third seed only runs if needed); SAC, SD3 and
//! DDPG on one seed each, to fit the crate's test budget. All seeds of all four are recorded
//! by `examples/pendulum.rs` (see the crate README).

use kestrel_ac::{ddpg, sac, sd3, td3};
use kestrel_core::StopAtReturn;
use kestrel_core::{Callback, TrainOptions, TrainReport};

const THRESHOLD: f64 = -200.0;

fn opts(seed: u64) -> TrainOptions {
    TrainOptions {
        total_steps: 20_000,
        seed,
        eval_every: 1_000,
        eval_episodes: 10,
        ..TrainOptions::default()
    }
}

fn run(algo: &str, seed: u64) -> TrainReport {
    let mut stop = StopAtReturn(THRESHOLD);
    let cbs: &mut [&mut dyn Callback] = &mut [&mut stop];
    let (e, v) = (
        kestrel_classic::make_pendulum(),
        kestrel_classic::make_pendulum(),
    );
    let o = opts(seed);
    let r =
        match algo {
            "td3" => kestrel_ac::train_with_callbacks(&td3::Td3Config::fast(), e, v, &o, cbs)
                .map(|x| x.1),
            "sac" => kestrel_ac::train_with_callbacks(&sac::SacConfig::fast(), e, v, &o, cbs)
                .map(|x| x.1),
            "sd3" => kestrel_ac::train_with_callbacks(&sd3::Sd3Config::fast(), e, v, &o, cbs)
                .map(|x| x.1),
            "ddpg" => kestrel_ac::train_with_callbacks(&ddpg::DdpgConfig::fast(), e, v, &o, cbs)
                .map(|x| x.1),
            _ => unreachable!(),
        };
    r.unwrap()
}

fn solved(r: &TrainReport) -> bool {
    r.best_eval_return().is_some_and(|b| b >= THRESHOLD)
}

#[test]
fn td3_solves_pendulum_on_two_of_three_seeds() {
    let mut passed = 0;
    let mut log = Vec::new();
    for seed in 0..3 {
        let r = run("td3", seed);
        log.push((seed, r.steps, r.best_eval_return()));
        passed += usize::from(solved(&r));
        if passed == 2 {
            break;
        }
    }
    assert!(passed >= 2, "TD3 runs (seed, steps, best eval): {log:?}");
}

#[test]
fn sac_solves_pendulum() {
    let r = run("sac", 0);
    assert!(
        solved(&r),
        "SAC: steps {}, best {:?}",
        r.steps,
        r.best_eval_return()
    );
}

#[test]
fn sd3_solves_pendulum() {
    let r = run("sd3", 0);
    assert!(
        solved(&r),
        "SD3: steps {}, best {:?}",
        r.steps,
        r.best_eval_return()
    );
}

#[test]
fn ddpg_solves_pendulum() {
    let r = run("ddpg", 0);
    assert!(
        solved(&r),
        "DDPG: steps {}, best {:?}",
        r.steps,
        r.best_eval_return()
    );
}
