//! A short DQN run on `tracking` keeps the target in view more often than the random policy
//! does (issue 19), on held-out episodes that no training used.

use kestrel_core::{Env, TrainOptions};
use kestrel_corridor::Tracking;
use kestrel_value::DqnConfig;

/// Mean steps with the target held (detected within 3–8 m) over 20 episodes seeded
/// 7000..7020 (not used in training), and the number of successes.
fn held(mut act: impl FnMut(&[f32]) -> usize) -> (f64, usize) {
    let mut env = Tracking::paper();
    let (mut total, mut ok) = (0.0, 0);
    for k in 0..20 {
        let (mut obs, _) = env.reset(Some(7_000 + k)).unwrap();
        loop {
            let s = env.step(&act(&obs)).unwrap();
            if s.done() {
                total += s.info.get("held_steps").unwrap();
                ok += usize::from(s.info.success() == Some(true));
                break;
            }
            obs = s.obs;
        }
    }
    (total / 20.0, ok)
}

/// Measured once (seed 0, the paper's `tracking` preset): after 60k steps (about 500
/// episodes, ten seconds) DQN holds the target 66.0 of 120 steps on these episodes and
/// succeeds in 11 of 20; after 30k steps 23.3 steps and 1 success; the random policy holds it
/// 11.5 steps and never succeeds. The test asks for twice the random policy's time and three
/// successes, well under what was measured and far above what chance gives: both policies are
/// deterministic on these seeds.
#[test]
fn a_short_dqn_run_holds_the_target_longer_than_random() {
    // The random policy: a fixed pseudo-random sequence of the four actions.
    let mut n = 0u64;
    let (random, random_ok) = held(|_| {
        n += 1;
        (kestrel_core::seed::splitmix64(n) % 4) as usize
    });
    let opts = TrainOptions {
        total_steps: 60_000,
        seed: 0,
        eval_every: 0,
        ..TrainOptions::default()
    };
    let (mut agent, _) = kestrel_value::train(
        &DqnConfig::tracking(),
        Tracking::paper(),
        Tracking::paper(),
        &opts,
    )
    .unwrap();
    let (learned, learned_ok) = held(|o| agent.predict(o).unwrap());
    assert_eq!(random_ok, 0, "the random policy succeeded");
    assert!(
        learned >= 2.0 * random && learned_ok >= 3,
        "DQN held {learned} steps ({learned_ok} successes), random {random}"
    );
}
