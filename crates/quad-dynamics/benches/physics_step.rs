//! `physics_step`: one RK4 step of the seed quadcopter (compare with the NumPy anchor
//! `shared/anchors/numpy_quad_step.py`).
use std::hint::black_box;

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use kestrel_quad::{QuadSim, QuadState, seed_quadcopter};
use nalgebra::Vector3;

fn physics_step(c: &mut Criterion) {
    let params = seed_quadcopter();
    let sim = QuadSim::with_params(params).expect("valid preset");
    let mut group = c.benchmark_group("physics_step");
    group.throughput(Throughput::Elements(1));
    let hover = [params.hover_omega(); 4];
    group.bench_function("quad_rk4", |b| {
        let mut state = QuadState::hovering(Vector3::new(0.0, 0.0, 1.0), &params);
        b.iter(|| {
            sim.step(&mut state, black_box(&hover))
                .expect("hover is finite");
            black_box(&state);
        });
    });
    group.finish();
}

criterion_group!(benches, physics_step);
criterion_main!(benches);
