//! `physics_step`: one RK4 step of the seed quadcopter (compare with the NumPy anchor
//! `shared/anchors/numpy_quad_step.py`), the same with a motor lag and the X-layout
//! Crazyflie, and a full `quad-target` env step (3 physics steps, observation, reward).
use std::hint::black_box;

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use kestrel_core::Env;
use kestrel_quad::{QuadParams, QuadSim, QuadState, QuadTargetEnv, crazyflie2, seed_quadcopter};
use nalgebra::Vector3;

fn bench_sim(
    c: &mut criterion::BenchmarkGroup<'_, criterion::measurement::WallTime>,
    name: &str,
    params: QuadParams,
) {
    let sim = QuadSim::with_params(params).expect("valid preset");
    let hover = [params.hover_omega(); 4];
    c.bench_function(name, |b| {
        let mut state = QuadState::hovering(Vector3::new(0.0, 0.0, 1.0), &params);
        b.iter(|| {
            sim.step(&mut state, black_box(&hover))
                .expect("hover is finite");
            black_box(&state);
        });
    });
}

fn physics_step(c: &mut Criterion) {
    let mut group = c.benchmark_group("physics_step");
    group.throughput(Throughput::Elements(1));
    bench_sim(&mut group, "quad_rk4", seed_quadcopter());
    bench_sim(
        &mut group,
        "quad_rk4_motor_lag",
        seed_quadcopter().with_motor_lag(0.03),
    );
    bench_sim(&mut group, "crazyflie_rk4", crazyflie2());
    group.bench_function("quad_target_env_step", |b| {
        let mut env = QuadTargetEnv::paper();
        env.reset(Some(0)).expect("reset");
        // A hover action: the episode runs its full 500 steps, then is reset.
        let w = seed_quadcopter().hover_omega();
        let a = (2.0 * w / 900.0 - 1.0) as f32;
        let action = vec![a; 4];
        b.iter(|| {
            let step = env.step(black_box(&action)).expect("valid action");
            if step.done() {
                env.reset(None).expect("reset");
            }
            black_box(step);
        });
    });
    group.finish();
}

criterion_group!(benches, physics_step);
criterion_main!(benches);
