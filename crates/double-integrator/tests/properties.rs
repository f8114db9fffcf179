//! Property tests: the exact discretization against the closed-form solution and an
//! independent integration, and the swept checks against dense brute-force sampling.

use kestrel_di::{Aabb, Sphere, State, World, checked_step, step_exact};
use proptest::prelude::*;

const SAMPLES: usize = 4000;

fn arr<const D: usize>(v: &[f64]) -> [f64; D] {
    let mut a = [0.0; D];
    a.copy_from_slice(&v[..D]);
    a
}

fn coords(n: usize, r: f64) -> impl Strategy<Value = Vec<f64>> {
    prop::collection::vec(-r..r, n)
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]

    /// n steps under constant acceleration land on p0 + v0·T + ½·a·T², v0 + a·T (T = n·dt).
    #[test]
    fn n_exact_steps_equal_the_analytic_solution(
        p in coords(3, 10.0), v in coords(3, 3.0), a in coords(3, 3.0),
        dt in 0.001f64..0.5, n in 1usize..60,
    ) {
        let (p0, v0, acc) = (arr::<3>(&p), arr::<3>(&v), arr::<3>(&a));
        let mut s = State::new(p0, v0);
        for _ in 0..n {
            s = step_exact(&s, &acc, dt);
        }
        let t = n as f64 * dt;
        for i in 0..3 {
            let pe = p0[i] + v0[i] * t + 0.5 * acc[i] * t * t;
            let ve = v0[i] + acc[i] * t;
            prop_assert!((s.p[i] - pe).abs() <= 1e-10 * (1.0 + pe.abs()), "p[{i}] {} vs {pe}", s.p[i]);
            prop_assert!((s.v[i] - ve).abs() <= 1e-10 * (1.0 + ve.abs()), "v[{i}] {} vs {ve}", s.v[i]);
        }
    }

    /// Piecewise-constant commands: the position is the integral of the (piecewise
    /// linear) velocity, computed independently by the trapezoid rule; and each step
    /// satisfies the kinematic identity v'² − v² = 2·a·(p' − p).
    #[test]
    fn exact_steps_match_an_independent_integration(
        p in coords(2, 10.0), v in coords(2, 2.0),
        cmds in prop::collection::vec(coords(2, 1.0), 1..40), dt in 0.01f64..0.3,
    ) {
        let mut s = State::new(arr::<2>(&p), arr::<2>(&v));
        let mut pos = s.p;
        let mut vel = s.v;
        for c in &cmds {
            let a = arr::<2>(c);
            let prev = s;
            s = checked_step(&s, &a, dt).unwrap();
            for i in 0..2 {
                let v1 = vel[i] + a[i] * dt;
                pos[i] += 0.5 * (vel[i] + v1) * dt;
                vel[i] = v1;
                let lhs = s.v[i] * s.v[i] - prev.v[i] * prev.v[i];
                let rhs = 2.0 * a[i] * (s.p[i] - prev.p[i]);
                prop_assert!((lhs - rhs).abs() < 1e-9, "identity axis {i}: {lhs} vs {rhs}");
            }
        }
        for i in 0..2 {
            prop_assert!((s.p[i] - pos[i]).abs() < 1e-9, "p[{i}] {} vs {}", s.p[i], pos[i]);
            prop_assert!((s.v[i] - vel[i]).abs() < 1e-9);
        }
    }

    /// The box sweep never misses a collision found by sampling the parabola densely, and
    /// never flags a step whose samples stay clearly away from the box.
    #[test]
    fn box_sweep_agrees_with_brute_force_3d(
        c in coords(3, 2.0), h in prop::collection::vec(0.05f64..1.5, 3),
        p in coords(3, 3.0), v in coords(3, 6.0), a in coords(3, 20.0), dt in 0.01f64..0.5,
    ) {
        let b = Aabb::from_center(arr::<3>(&c), arr::<3>(&h)).unwrap();
        let arc = State::new(arr::<3>(&p), arr::<3>(&v)).arc(arr::<3>(&a), dt);
        let (hit, min_d, step_len) = brute_force(&arc, |q| b.contains(q), |q| b.distance(q));
        let swept = b.hit_by(&arc);
        if hit {
            prop_assert!(swept, "sampled collision missed: {arc:?} vs {b:?}");
        }
        if min_d > step_len + 1e-6 {
            prop_assert!(!swept, "free step flagged (min sampled distance {min_d}): {arc:?} vs {b:?}");
        }
    }

    /// The same in 2-D, with arcs aimed through the box's neighbourhood so that
    /// grazing passes are common.
    #[test]
    fn box_sweep_agrees_with_brute_force_2d(
        h in prop::collection::vec(0.05f64..1.0, 2),
        p in coords(2, 1.5), v in coords(2, 8.0), a in coords(2, 40.0), dt in 0.01f64..0.4,
    ) {
        let b = Aabb::from_center([0.0, 0.0], arr::<2>(&h)).unwrap();
        let arc = State::new(arr::<2>(&p), arr::<2>(&v)).arc(arr::<2>(&a), dt);
        let (hit, min_d, step_len) = brute_force(&arc, |q| b.contains(q), |q| b.distance(q));
        let swept = b.hit_by(&arc);
        if hit {
            prop_assert!(swept, "sampled collision missed: {arc:?} vs {b:?}");
        }
        if min_d > step_len + 1e-6 {
            prop_assert!(!swept, "free step flagged (min sampled distance {min_d})");
        }
    }

    /// The sphere sweep (conservative subdivision) against brute force.
    #[test]
    fn sphere_sweep_agrees_with_brute_force(
        c in coords(3, 2.0), r in 0.05f64..1.5,
        p in coords(3, 3.0), v in coords(3, 6.0), a in coords(3, 20.0), dt in 0.01f64..0.5,
    ) {
        let s = Sphere::new(arr::<3>(&c), r).unwrap();
        let arc = State::new(arr::<3>(&p), arr::<3>(&v)).arc(arr::<3>(&a), dt);
        let (hit, min_d, step_len) = brute_force(&arc, |q| s.contains(q), |q| s.distance(q));
        let swept = s.hit_by(&arc);
        if hit {
            prop_assert!(swept, "sampled collision missed: {arc:?} vs {s:?}");
        }
        if min_d > step_len + 1e-6 {
            prop_assert!(!swept, "free step flagged (min sampled distance {min_d})");
        }
    }

    /// The workspace check of a step against brute force: a sample outside is a bounds
    /// violation, and samples clearly inside are not.
    #[test]
    fn bounds_sweep_agrees_with_brute_force(
        p in prop::collection::vec(0.0f64..1.0, 2), v in coords(2, 4.0), a in coords(2, 40.0), dt in 0.01f64..0.4,
    ) {
        let w = World::new(Aabb::new([0.0, 0.0], [1.0, 1.0]).unwrap(), 100.0, vec![]).unwrap();
        let arc = State::new(arr::<2>(&p), arr::<2>(&v)).arc(arr::<2>(&a), dt);
        let ws = *w.workspace();
        let inside = |q: &[f64; 2]| ws.contains(q);
        // Distance to the outside of the workspace, for samples inside it.
        let margin = |q: &[f64; 2]| (0..2).map(|i| q[i].min(1.0 - q[i])).fold(f64::INFINITY, f64::min);
        let (all_inside, min_margin, step_len) = brute_force(&arc, |q| !inside(q), margin);
        let flagged = w.check_arc(&arc).is_err();
        if all_inside {
            prop_assert!(flagged, "sampled exit missed: {arc:?}");
        }
        if !all_inside && min_margin > step_len + 1e-9 {
            prop_assert!(!flagged, "step inside flagged: {arc:?}");
        }
    }
}

/// Samples the arc at `SAMPLES + 1` evenly spaced times: whether any sample satisfies
/// `hit`, the smallest `distance` over the samples, and how far the path can be from
/// its nearest sample (speed bound times half the sample spacing).
fn brute_force<const D: usize>(
    arc: &kestrel_di::Arc<D>,
    hit: impl Fn(&[f64; D]) -> bool,
    distance: impl Fn(&[f64; D]) -> f64,
) -> (bool, f64, f64) {
    let mut any = false;
    let mut min_d = f64::INFINITY;
    for k in 0..=SAMPLES {
        let t = arc.dt * k as f64 / SAMPLES as f64;
        let q = arc.position(t);
        any |= hit(&q);
        min_d = min_d.min(distance(&q));
    }
    let v0 = arc.v0.iter().map(|x| x * x).sum::<f64>().sqrt();
    let speed = v0 + arc.accel_norm() * arc.dt;
    (any, min_d, speed * 0.5 * arc.dt / SAMPLES as f64)
}

/// A seeded sweep over many more random steps than the proptests (boxes and spheres
/// in 3-D): no sampled collision is missed and no clearly free step is flagged, and
/// both kinds of step occur.
#[test]
fn seeded_sweep_against_brute_force() {
    use rand::Rng;
    let mut rng = kestrel_core::seed::rng_from_seed(1);
    let (mut hits, mut clear) = (0, 0);
    for case in 0..20_000 {
        let mut r = |x: f64| rng.random_range(-x..x);
        let c = [r(1.0), r(1.0), r(1.0)];
        let h = [
            r(1.0).abs() + 0.05,
            r(1.0).abs() + 0.05,
            r(1.0).abs() + 0.05,
        ];
        let arc = State::new([r(2.5), r(2.5), r(2.5)], [r(6.0), r(6.0), r(6.0)])
            .arc([r(20.0), r(20.0), r(20.0)], r(0.5).abs() + 0.01);
        let (hit, min_d, step_len, swept) = if case % 2 == 0 {
            let b = Aabb::from_center(c, h).unwrap();
            let (hit, d, l) = brute_force(&arc, |q| b.contains(q), |q| b.distance(q));
            (hit, d, l, b.hit_by(&arc))
        } else {
            let s = Sphere::new(c, h[0]).unwrap();
            let (hit, d, l) = brute_force(&arc, |q| s.contains(q), |q| s.distance(q));
            (hit, d, l, s.hit_by(&arc))
        };
        if hit {
            hits += 1;
            assert!(swept, "case {case}: sampled collision missed: {arc:?}");
        } else if min_d > step_len + 1e-6 {
            clear += 1;
            assert!(!swept, "case {case}: free step flagged: {arc:?}");
        }
    }
    assert!(hits > 300 && clear > 1000, "hits {hits}, clear {clear}");
}
