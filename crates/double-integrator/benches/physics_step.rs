//! `physics_step`: one exact double-integrator step (physics only), the same with the
//! swept validity check of scenario 3's world, and a full env step (action decoding,
//! physics, swept check, reward, observation).

use std::hint::black_box;

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use kestrel_core::Env;
use kestrel_di::{KinoEnv3, Scenario, State, step_exact};

fn physics(c: &mut Criterion) {
    let mut g = c.benchmark_group("physics_step");
    g.throughput(Throughput::Elements(1));
    let a = [1.0, -1.0, 0.5];
    g.bench_function("di3_step_exact", |b| {
        let mut s = State::new([5.0, 5.0, 5.0], [0.1, -0.2, 0.3]);
        b.iter(|| {
            s = step_exact(black_box(&s), black_box(&a), black_box(0.1));
            s
        });
    });
    let world = Scenario::S3.config::<3>().unwrap().fixed_world().unwrap();
    g.bench_function("di3_step_swept_check_s3", |b| {
        let s = State::new([5.0, 5.0, 5.0], [0.1, -0.2, 0.3]);
        b.iter(|| {
            let s = black_box(&s);
            let arc = s.arc(a, 0.1);
            let next = step_exact(s, &a, 0.1);
            (next, world.check_arc(&arc).is_ok())
        });
    });
    g.bench_function("di3_env_step_s3", |b| {
        let mut env = KinoEnv3::scenario(Scenario::S3).unwrap();
        env.reset(Some(0)).unwrap();
        let mut k = 0usize;
        b.iter(|| {
            k = (k + 1) % 6;
            let step = env.step(black_box(&k)).unwrap();
            if step.terminated || step.truncated {
                env.reset(None).unwrap();
            }
            step.reward
        });
    });
    g.finish();
}

criterion_group!(benches, physics);
criterion_main!(benches);
