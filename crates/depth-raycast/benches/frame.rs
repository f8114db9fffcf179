//! A 150 x 150 DepthPerspective frame of the thesis corridor from near the start (x = 2), with the
//! analytic tile renderer (single core and rayon rows) and, as the reference in the same run,
//! rapier3d's query pipeline. Also a 16-ray fan and a swept-sphere step.
#![allow(missing_docs)]

use criterion::{Criterion, criterion_group, criterion_main};
use kestrel_raycast::{Camera, CameraConfig, LevelShift, RapierScene, RayFan, ThesisCorridor};
use nalgebra::{Point3, UnitQuaternion};
use std::hint::black_box;

fn corridor() -> kestrel_raycast::Scene {
    // Fixed, non-trivial middle-column shifts (as a seeded reset would draw them).
    let shifts = [
        LevelShift {
            vertical: 1.3,
            horizontal: -0.7,
        },
        LevelShift {
            vertical: -2.1,
            horizontal: 2.4,
        },
        LevelShift {
            vertical: 0.4,
            horizontal: -2.9,
        },
        LevelShift {
            vertical: 2.8,
            horizontal: 1.1,
        },
    ];
    ThesisCorridor::default().build(&shifts).unwrap()
}

fn bench(c: &mut Criterion) {
    let scene = corridor();
    let cam = Camera::new(CameraConfig::default())
        .unwrap()
        .with_pose(Point3::new(2.0, 0.3, 7.2), UnitQuaternion::identity())
        .unwrap();
    let mut out = vec![0.0f32; cam.pixel_count()];
    let mut g = c.benchmark_group("corridor_frame_150x150");
    g.bench_function("analytic_single_core", |b| {
        b.iter(|| cam.render_into(black_box(&scene), &mut out).unwrap());
    });
    g.bench_function("analytic_rayon_rows", |b| {
        b.iter(|| cam.render_into_par(black_box(&scene), &mut out).unwrap());
    });
    g.bench_function("analytic_brute_force_reference", |b| {
        b.iter(|| {
            cam.render_reference_into(black_box(&scene), &mut out)
                .unwrap();
        });
    });
    let rapier = RapierScene::from_scene(&scene);
    g.bench_function("rapier_query_pipeline", |b| {
        b.iter(|| rapier.render_into(black_box(&cam), &mut out).unwrap());
    });
    g.finish();

    let fan = RayFan::default();
    let mut fan_out = vec![0.0f32; fan.len()];
    let p = Point3::new(17.0, 0.3, 7.2);
    c.bench_function("ray_fan_16", |b| {
        b.iter(|| {
            fan.cast_into(&scene, black_box(&p), 0.3, &mut fan_out)
                .unwrap();
        });
    });
    let p1 = Point3::new(19.5, 0.1, 7.0);
    c.bench_function("sweep_sphere_r0.3_2.5m", |b| {
        b.iter(|| scene.sweep_sphere(black_box(&p), &p1, 0.3).unwrap());
    });
    c.bench_function("rapier_sweep_sphere_r0.3_2.5m", |b| {
        b.iter(|| rapier.sweep_sphere(black_box(&p), &p1, 0.3));
    });
}

criterion_group!(benches, bench);
criterion_main!(benches);
