//! I-TD3 learns a tiny channel (one row of obstacles, 12 m) on a short budget with a fixed
//! seed, where the random policy does not reach the goal.

use kestrel_ac::itd3;
use kestrel_core::{Env, TrainOptions};
use kestrel_corridor::{Channel, ChannelConfig};

fn tiny() -> ChannelConfig {
    let mut c = ChannelConfig::default();
    c.length = 12.0;
    c.rows = 1;
    c.first_row_y = 6.0;
    c.max_steps = 200;
    c
}

/// Success rate of `act` over 20 episodes seeded 5000..5020 (not used in training).
fn success_rate(mut act: impl FnMut(&[f32], usize) -> Vec<f32>) -> f64 {
    let mut env = Channel::new(tiny()).unwrap();
    let mut ok = 0;
    for k in 0..20 {
        let (mut obs, _) = env.reset(Some(5_000 + k)).unwrap();
        for t in 0.. {
            let s = env.step(&act(&obs, t)).unwrap();
            if s.done() {
                ok += usize::from(s.info.success() == Some(true));
                break;
            }
            obs = s.obs;
        }
    }
    ok as f64 / 20.0
}

/// Measured (seed 0, 20k steps, greedy on 20 held-out starts): the `channel` preset 50%
/// success, with the forward ray fan and the scaled state of today's `ChannelConfig` and with
/// the full-circle unscaled state before it (85 successes in 484 training episodes then); the
/// paper's I-TD3 without the action penalty 0% (33 in 1020 episodes, an actor at the bounds,
/// full-circle state); random actions 0%. The test
/// asks for a quarter: it cannot pass by chance, since the random policy reaches the exit
/// of none of these starts and the greedy policy is deterministic.
#[test]
fn itd3_learns_a_tiny_channel_and_random_does_not() {
    // A random policy: a fixed pseudo-random sequence (splitmix of the call index).
    let mut n = 0u64;
    let random = success_rate(|_, _| {
        (0..4)
            .map(|_| {
                n += 1;
                let u = kestrel_core::seed::splitmix64(n) >> 40;
                (u as f32 / (1u64 << 24) as f32) * 2.0 - 1.0
            })
            .collect()
    });
    assert_eq!(random, 0.0, "random actions reached the exit");
    let mut c = itd3::Itd3Config::channel();
    c.td3.off.learning_starts = 1_000;
    let opts = TrainOptions {
        total_steps: 20_000,
        seed: 0,
        eval_every: 0,
        ..TrainOptions::default()
    };
    let env = || Channel::new(tiny()).unwrap();
    let (mut agent, _) = kestrel_ac::train(&c, env(), env(), &opts).unwrap();
    let learned = success_rate(|o, _| agent.predict(o).unwrap());
    assert!(
        learned >= 0.25,
        "greedy success {learned} on 20 held-out starts"
    );
}
