//! A short ETGL-DDPG run on `quad-target-hover-rates` (the paper's task and reward, with
//! rotor speeds around hover and the body rates observed; issue 17) keeps the drone in the
//! air far longer than the random policy and than the untrained actor, on held-out starts
//! that no training used.

use kestrel_ac::etgl::EtglConfig;
use kestrel_core::{Env, TrainOptions};
use kestrel_quad::{QuadTargetConfig, QuadTargetEnv};

/// The training env: the paper's fixed start.
fn task() -> QuadTargetEnv {
    QuadTargetEnv::new(QuadTargetConfig::around_hover().with_body_rates(true)).unwrap()
}

/// Mean agent steps before the episode ends (a crash, or the 500-step limit) over 10
/// episodes from starts perturbed by ±0.5 m and ±10°, reset seeds 7000..7010.
fn air_time(mut act: impl FnMut(&[f32]) -> Vec<f32>) -> f64 {
    let mut c = QuadTargetConfig::around_hover().with_body_rates(true);
    c.start_position_noise = 0.5;
    c.start_attitude_noise = 10f64.to_radians();
    let mut env = QuadTargetEnv::new(c).unwrap();
    let mut total = 0;
    for k in 0..10 {
        let (mut obs, _) = env.reset(Some(7_000 + k)).unwrap();
        loop {
            let s = env.step(&act(&obs)).unwrap();
            total += 1;
            if s.done() {
                break;
            }
            obs = s.obs;
        }
    }
    f64::from(total) / 10.0
}

fn train(steps: u64) -> kestrel_ac::Agent {
    let opts = TrainOptions {
        total_steps: steps,
        seed: 0,
        eval_every: 0,
        ..TrainOptions::default()
    };
    kestrel_ac::train(&EtglConfig::default(), task(), task(), &opts)
        .unwrap_or_else(|e| panic!("{e}"))
        .0
}

/// Measured (the paper's ETGL-DDPG values: 400-300, actor lr 1e-4, OU σ 0.2; an AMD EPYC
/// with AVX-512, whose matrix kernels round differently from the AVX2 ones, so another CPU
/// trains another trajectory): the random policy stays up 29.0 steps on these starts; the
/// actor after the warm-up 110.8 (its small last layer outputs about 0, which on this
/// interface is hover, so it drifts rather than falls); after 10 000 steps (about 15 s),
/// 310.2. Training seeds 1 and 2 give 93.7 → 210.5 and 92.5 → 183.6, so the learned actor
/// stays up 2.0–2.8 times as long as the untrained one. The test asks for 1.5 times the
/// untrained actor's time and 5 times the random policy's. Every policy is deterministic on a
/// given CPU, so nothing here passes by chance: a learner that stopped learning (the paper
/// interface's actor, which switches the rotors off and falls for 14 steps, or an actor stuck
/// at its start) fails it.
#[test]
fn a_short_etgl_run_flies_longer_than_random_and_than_its_start() {
    // The random policy: a fixed pseudo-random sequence of actions uniform in [-1, 1]^4.
    let mut n = 0u64;
    let random = air_time(|_| {
        (0..4)
            .map(|_| {
                n += 1;
                (kestrel_core::seed::splitmix64(n) >> 11) as f32 / (1u64 << 53) as f32 * 2.0 - 1.0
            })
            .collect()
    });
    // The actor after the 1000 uniform warm-up steps and one update.
    let mut start = train(1_001);
    let untrained = air_time(|o| start.predict(o).unwrap());
    let mut agent = train(10_000);
    let learned = air_time(|o| agent.predict(o).unwrap());
    assert!(
        learned >= 1.5 * untrained && learned >= 5.0 * random,
        "ETGL flew {learned} steps, random {random}, untrained actor {untrained}"
    );
}
