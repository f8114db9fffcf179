//! One PPO epoch over a 2048-step Pendulum rollout with 64-64 nets (batch 64, 32
//! minibatches), to compare with SB3's PPO (`/work/shared/anchors/sb3_pendulum.py ppo`).

use criterion::{Criterion, criterion_group, criterion_main};
use kestrel_core::seed::rng_from_seed;
use kestrel_nn::{Adam, AdamConfig, Tensor};
use kestrel_pg::ppo::{PpoConfig, ppo_update};
use kestrel_pg::{ActorCritic, Head, NetConfig, Rollout};

fn rollout(len: usize) -> Rollout {
    let obs = Tensor::randn(&[len, 3], 1).into_vec();
    let actions = Tensor::randn(&[len, 1], 2).into_vec();
    Rollout {
        n_envs: 1,
        obs_dim: 3,
        act_dim: 1,
        obs,
        actions,
        log_probs: vec![-1.0; len],
        values: Tensor::randn(&[len], 3).into_vec(),
        rewards: Tensor::randn(&[len], 4).into_vec(),
        terminated: vec![false; len],
        truncated: (0..len).map(|i| i % 200 == 199).collect(),
        final_values: vec![0.0; len],
        last_values: vec![0.0],
    }
}

fn bench(c: &mut Criterion) {
    let mut cfg = PpoConfig::default();
    cfg.n_epochs = 1;
    let r = rollout(2048);
    let mut model =
        ActorCritic::new(3, Head::Gaussian { dim: 1 }, &NetConfig::default(), 0, 1).unwrap();
    let mut adam = Adam::new(AdamConfig::with_lr(3e-4), &model).unwrap();
    let mut rng = rng_from_seed(0);
    c.bench_function("ppo_epoch_2048_pendulum_64x64", |b| {
        b.iter(|| ppo_update(&cfg, &mut model, &mut adam, &r, &mut rng, 0).unwrap());
    });
}

criterion_group!(benches, bench);
criterion_main!(benches);
