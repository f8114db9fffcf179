//! The TD3 update inside the learner (sampling from the replay buffer included), at the
//! sizes of kestrel-nn's bare TD3-update bench: 400-300 nets, batch 64, obs 36, act 4.
//!
//! `cargo bench -p kestrel-ac --bench td3_update -- --warm-up-time 1 --measurement-time 3`

use criterion::{Criterion, criterion_group, criterion_main};
use kestrel_ac::td3::{Td3Config, Td3Learner};
use kestrel_core::seed::rng_from_seed;
use kestrel_replay::{Batch, ReplayConfig, Transition, Uniform};
use rand::Rng;

fn bench(c: &mut Criterion) {
    let (od, ad, b) = (36, 4, 64);
    let mut cfg = Td3Config::default();
    cfg.off.batch_size = b;
    let mut learner = Td3Learner::new(&cfg, od, ad, 0).unwrap();
    let mut buf = Uniform::new(ReplayConfig::new(100_000, od, ad)).unwrap();
    let mut rng = rng_from_seed(1);
    for t in 0..10_000 {
        let s: Vec<f32> = (0..od).map(|_| rng.random_range(-1.0..1.0)).collect();
        let s2: Vec<f32> = (0..od).map(|_| rng.random_range(-1.0..1.0)).collect();
        let a: Vec<f32> = (0..ad).map(|_| rng.random_range(-1.0..1.0)).collect();
        buf.push(&Transition {
            obs: &s,
            action: &a,
            reward: rng.random_range(-1.0..1.0),
            next_obs: &s2,
            terminated: t % 500 == 499,
            truncated: false,
        })
        .unwrap();
    }
    let mut batch = Batch::new(b, od, ad);
    // One criterion iteration = one TD3 iteration; the actor step runs every second one,
    // as in training (policy delay 2).
    c.bench_function("td3_update_in_learner_400x300_b64_obs36_act4", |bch| {
        bch.iter(|| {
            buf.sample_into(&mut batch, &mut rng).unwrap();
            learner.update(&batch, &mut rng).unwrap();
        });
    });
}

criterion_group!(benches, bench);
criterion_main!(benches);
