//! A short Double DQN run learns to fly the depth camera through a one-level corridor
//! (docs/papers.md §3; issue 20), on held-out layouts that no training used, where the
//! uniformly random policy and the image-blind "always forward" policy mostly fail.
//!
//! The corridor is [`CorridorConfig::tiny`]: the thesis's cross-section (21.8 × 15 m), its
//! lattice of 1 m columns with 3 m gaps whose middle columns are shifted by `U[-3, 3]` m at
//! every reset, its rewards and its six velocity actions; a 36 × 36 depth image (the Nature
//! CNN's smallest) and one level at `x = 7` m, whose passing is the goal, with 60 steps
//! (30 s) to the time limit. The drone starts in `x ∈ [1.5, 2.5]`, `y ∈ [-1, 1]`,
//! `z ∈ [6.5, 8.5]`, so it must find the gap of the shifted lattice in the image and move
//! sideways and up or down to it before flying through.
//!
//! The learner is the `corridor` preset (the thesis's DDQN: ε 0.9 → 0.01 over 60% of
//! training, batch 64, buffer 50k, learning from step 1000, a gradient step every 4 steps)
//! with two changes for a 3000-step budget, documented here: Adam lr 3e-4 instead of 1e-4,
//! and the target network copied every 250 steps instead of 1000 (the preset's copy interval
//! gives only two copies in 3000 steps).
//!
//! Measured (held-out layouts 9300–9339, 3000 training steps, about 25 s per run in the dev
//! profile on one core):
//!
//! | policy | passed the level (of 40) |
//! |---|---|
//! | random actions | 3 (22 collisions, 15 time limits) |
//! | always forward (ignores the image) | 15 (25 collisions) |
//! | this learner, training seeds 0 / 1 / 2 / 3 | 32 / 39 / 38 / 32 |
//! | the preset unchanged, seeds 0 / 1 / 2 | 39 / 21 / 37 |
//! | the preset unchanged, 4000 steps, seeds 0 / 1 / 2 / 3 | 35 / 31 / 17 / 19 |
//! | lr 1e-3, target every 250, seeds 0 / 1 / 2 / 3 | 32 / 6 / 20 / 18 |
//!
//! With the preset unchanged, half of the seeds end with a greedy policy that hovers in
//! front of the columns, alternating up and down (3, 4, 3, 4, …) until the time limit
//! (ε = 0.01 breaks that loop during training, not in the greedy evaluation): its value
//! estimates have not separated the actions yet after two target copies. A faster lr and
//! target removed that on every seed tried; lr 1e-3 was unstable.
//!
//! The test trains seed 0 and asks for 24 of 40 (60%), under every seed measured, and for the
//! random policy to pass at most 8. Both policies are deterministic on these layouts, so the
//! outcome does not vary between runs; and it cannot be reached without the image: the
//! always-forward policy passes 15, and a policy that passed each layout with its 37.5%
//! chance would reach 24 of 40 with probability about 0.3%.

use kestrel_core::{Env, TrainOptions};
use kestrel_corridor::{CorridorConfig, CorridorStatic};
use kestrel_value::DqnConfig;
use kestrel_value::dqn::TargetUpdate;

/// The first held-out layout (not a training seed; `kestrel reproduce corridor` uses
/// 3 000 003 onwards).
const EVAL_FIRST: u64 = 9_300;
/// Held-out layouts.
const N: u64 = 40;

/// Passes of the level and collisions of `act` over the held-out layouts.
fn flights(mut act: impl FnMut(&[f32]) -> usize) -> (usize, usize) {
    let mut env = CorridorStatic::new(CorridorConfig::tiny()).unwrap();
    let (mut passed, mut collisions) = (0, 0);
    for k in 0..N {
        let (mut obs, _) = env.reset(Some(EVAL_FIRST + k)).unwrap();
        loop {
            let s = env.step(&act(&obs)).unwrap();
            if s.done() {
                passed += usize::from(s.info.success() == Some(true));
                collisions += usize::from(s.info.flag("collision") == Some(true));
                break;
            }
            obs = s.obs;
        }
    }
    (passed, collisions)
}

#[test]
fn a_short_ddqn_run_flies_through_the_tiny_corridor() {
    // The random policy: a fixed pseudo-random sequence of the six actions.
    let mut n = 0u64;
    let (random, _) = flights(|_| {
        n += 1;
        (kestrel_core::seed::splitmix64(n) % 6) as usize
    });
    let (forward, _) = flights(|_| 0);

    let mut cfg = kestrel_value::ddqn::config(&DqnConfig::corridor());
    cfg.lr = 3e-4;
    cfg.target_update = TargetUpdate::Hard { every: 250 };
    let opts = TrainOptions {
        total_steps: 3_000,
        seed: 0,
        eval_every: 0,
        ..TrainOptions::default()
    };
    let env = || CorridorStatic::new(CorridorConfig::tiny()).unwrap();
    let (mut agent, _) = kestrel_value::train(&cfg, env(), env(), &opts).unwrap();
    let (learned, collisions) = flights(|o| agent.predict(o).unwrap());
    assert!(random <= 8, "the random policy passed {random} of {N}");
    assert!(
        learned >= 24 && learned > forward + 5,
        "DDQN passed {learned} of {N} ({collisions} collisions); random {random}, always \
         forward {forward}"
    );
}
