//! One DQN gradient step: (1) MLP 4 × 512 on a 9-D observation (docs/papers.md §4), batch 64,
//! prioritized replay (sample + update + priority update); (2) the multi-input Nature-CNN
//! net on 1 × 150 × 150 depth + a 9-D vector (docs/papers.md §3), batch 32, uniform replay.
//! The PyTorch anchor is `benches/torch_dqn_step.py`. (3) The corridor's own step (issue 20):
//! the same net at batch 64 from a `FrameReplay` of 8-bit frames, on one thread and with
//! the matrix products on two (`kestrel_nn::set_parallelism`).

use std::hint::black_box;

use criterion::{Criterion, criterion_group, criterion_main};
use kestrel_core::{BoxSpace, Space};
use kestrel_nn::Parallelism;
use kestrel_replay::{
    Batch, FrameLayout, FrameReplay, PerConfig, Prioritized, ReplayConfig, Transition, Uniform,
};
use kestrel_value::{DqnAgent, DqnConfig, TargetRule};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn fill(n: usize, obs_dim: usize, mut push: impl FnMut(&Transition<'_>)) {
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    let mut s: Vec<f32> = (0..obs_dim).map(|_| rng.random()).collect();
    for t in 0..n {
        let s2: Vec<f32> = (0..obs_dim).map(|_| rng.random()).collect();
        push(&Transition {
            obs: &s,
            action: &[rng.random_range(0..6) as f32],
            reward: rng.random::<f32>() - 0.5,
            next_obs: &s2,
            terminated: t % 100 == 99,
            truncated: false,
        });
        s = s2;
    }
}

fn mlp_per_step(c: &mut Criterion) {
    let mut cfg = DqnConfig::kinodynamic();
    cfg.target = TargetRule::Double;
    let obs = Space::uniform_box(9, -1.0, 1.0).unwrap();
    let mut agent = DqnAgent::new(&cfg, &obs, &Space::Discrete(6), 0).unwrap();
    let rcfg = ReplayConfig::new(100_000, 9, 1);
    let mut buf = Prioritized::new(rcfg, PerConfig::default()).unwrap();
    fill(20_000, 9, |t| {
        buf.push(t).unwrap();
    });
    let mut batch = Batch::for_config(&rcfg, 64);
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let mut td = Vec::new();
    c.bench_function("ddqn_step_mlp4x512_b64_per", |b| {
        b.iter(|| {
            buf.sample_into(&mut batch, &mut rng).unwrap();
            let s = agent.update(&batch, &mut td, 0).unwrap();
            buf.update_priorities(&batch, &td).unwrap();
            black_box(s.loss)
        });
    });
}

/// The corridor's Double-DQN agent: Nature CNN on 1 × 150 × 150 + a 9-D vector, 6 actions.
fn cnn_agent() -> DqnAgent {
    let mut cfg = DqnConfig::corridor();
    cfg.target = TargetRule::Double;
    let img =
        Space::Box(BoxSpace::new(vec![0.0; 22_500], vec![1.0; 22_500], vec![1, 150, 150]).unwrap());
    let obs = Space::Tuple(vec![img, Space::uniform_box(9, -1.0, 1.0).unwrap()]);
    DqnAgent::new(&cfg, &obs, &Space::Discrete(6), 0).unwrap()
}

fn cnn_step(c: &mut Criterion) {
    let mut agent = cnn_agent();
    let dim = 22_500 + 9;
    let rcfg = ReplayConfig::new(2_000, dim, 1);
    let mut buf = Uniform::new(rcfg).unwrap();
    fill(2_000, dim, |t| {
        buf.push(t).unwrap();
    });
    let mut batch = Batch::for_config(&rcfg, 32);
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let mut td = Vec::new();
    let mut g = c.benchmark_group("cnn");
    g.sample_size(10);
    g.bench_function("ddqn_step_multi_input_cnn_150_b32", |b| {
        b.iter(|| {
            buf.sample_into(&mut batch, &mut rng).unwrap();
            black_box(agent.update(&batch, &mut td, 0).unwrap().loss)
        });
    });
    g.finish();
}

fn cnn_step_b64(c: &mut Criterion) {
    let mut agent = cnn_agent();
    let dim = 22_500 + 9;
    let mut buf = FrameReplay::new(2_000, FrameLayout::new(1, 150, 150, 9), 1).unwrap();
    fill(2_000, dim, |t| {
        buf.push(t).unwrap();
    });
    let mut batch = Batch::new(64, dim, 1);
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let mut td = Vec::new();
    let mut g = c.benchmark_group("cnn");
    g.sample_size(10);
    for (name, par) in [
        (
            "ddqn_step_multi_input_cnn_150_b64_frames",
            Parallelism::Sequential,
        ),
        (
            "ddqn_step_multi_input_cnn_150_b64_frames_2threads",
            Parallelism::Rayon(2),
        ),
    ] {
        kestrel_nn::set_parallelism(par);
        g.bench_function(name, |b| {
            b.iter(|| {
                buf.sample_into(&mut batch, &mut rng).unwrap();
                black_box(agent.update(&batch, &mut td, 0).unwrap().loss)
            });
        });
    }
    kestrel_nn::set_parallelism(Parallelism::Sequential);
    g.finish();
}

criterion_group!(benches, mlp_per_step, cnn_step, cnn_step_b64);
criterion_main!(benches);
