//! `env_step`: steps per second of each classic env with random actions (single thread).
//! The env is reset whenever an episode ends, as in training.

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use kestrel::core::{Env, SpaceValue, seed::rng_from_seed};

fn bench_env<E>(c: &mut Criterion, name: &str, mut env: E)
where
    E: Env,
    E::Action: SpaceValue,
{
    let mut rng = rng_from_seed(0);
    let actions: Vec<E::Action> = (0..1024)
        .map(|_| E::Action::sample_from(env.action_space(), &mut rng).expect("matching space"))
        .collect();
    env.reset(Some(0)).expect("reset");
    let mut i = 0usize;
    let mut group = c.benchmark_group("env_step");
    group.throughput(Throughput::Elements(1));
    group.bench_function(name, |b| {
        b.iter(|| {
            let s = env.step(&actions[i & 1023]).expect("step");
            i += 1;
            if s.done() {
                env.reset(None).expect("reset");
            }
            s.reward
        });
    });
    group.finish();
}

fn env_step(c: &mut Criterion) {
    bench_env(c, "pendulum", kestrel::classic::make_pendulum());
    bench_env(c, "cartpole", kestrel::classic::make_cartpole());
    bench_env(
        c,
        "mountain-car-continuous",
        kestrel::classic::make_mountain_car_continuous(),
    );
}

criterion_group!(benches, env_step);
criterion_main!(benches);
