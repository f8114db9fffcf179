//! corridor-static: env contract, scripted rewards (Table 4.3), swept collisions, passability.

use kestrel_core::{Env, EnvError, check_env};
use kestrel_corridor::{
    CorridorConfig, CorridorStatic, CorridorStaticContinuous, HOVER, TimeLimitRule,
};
use kestrel_raycast::{CorridorPart, LevelShift, Primitive};
use nalgebra::{Point3, Vector3};
use proptest::prelude::*;

const RES: usize = 15;

fn small() -> CorridorConfig {
    CorridorConfig::default().with_resolution(RES, RES)
}

fn centered() -> Vec<LevelShift> {
    vec![LevelShift::default(); 4]
}

/// Closed-form displacement along an axis after `t` seconds from rest with command `c`
/// (first-order response, tau 0.3 s), computed here independently of the crate.
fn disp_from_rest(c: f64, t: f64) -> f64 {
    c * t - c * 0.3 * (1.0 - (-t / 0.3f64).exp())
}

#[test]
fn check_env_passes_discrete_and_continuous() {
    let mut d = CorridorStatic::new(small().with_max_steps(60)).unwrap();
    let r = check_env(&mut d, 3).unwrap();
    assert!(r.episodes >= 1);
    let mut c = CorridorStaticContinuous::new(small().with_max_steps(60)).unwrap();
    let r = check_env(&mut c, 4).unwrap();
    assert!(r.episodes >= 1);
}

#[test]
fn observation_layout_and_spaces() {
    let mut env = CorridorStatic::new(small()).unwrap();
    let space = env.observation_space().clone();
    let parts = space.parts();
    assert_eq!(parts.len(), 2);
    assert_eq!(parts[0].as_box().unwrap().shape(), &[1, RES, RES]);
    assert_eq!(parts[1].flat_dim(), 9 + 60);
    let (obs, info) = env.reset(Some(1)).unwrap();
    assert_eq!(obs.len(), RES * RES + 69);
    space.check_flat(&obs).unwrap();
    assert_eq!(info.get("level"), Some(0.0));
    // Velocity is zero at reset; distance and previous distance agree and equal eq. 4.1.
    let tail = &obs[RES * RES..];
    assert_eq!(&tail[0..3], &[0.0, 0.0, 0.0]);
    let p = env.position();
    let g = env.goal();
    for i in 0..3 {
        assert_eq!(tail[3 + i], ((p[i] - g[i]).abs()) as f32);
        assert_eq!(tail[3 + i], tail[6 + i]);
    }
    assert!(tail[9..].iter().all(|&v| v == 0.0));
    // One step: the action history holds the action in slot 0.
    let s = env.step(&3).unwrap();
    let tail = &s.obs[RES * RES..];
    assert_eq!(tail[9 + 3], 1.0);
    assert_eq!(tail[9..].iter().sum::<f32>(), 1.0);
    // The previous distance is the reset's distance.
    for i in 0..3 {
        assert_eq!(tail[6 + i], ((p[i] - g[i]).abs()) as f32);
    }
    let s = env.step(&0).unwrap();
    let tail = &s.obs[RES * RES..];
    assert_eq!(tail[9], 1.0, "forward now most recent");
    assert_eq!(tail[9 + 6 + 3], 1.0, "up moved to slot 1");
    // Continuous: no history.
    let c = CorridorStaticContinuous::new(small()).unwrap();
    assert_eq!(c.observation_space().flat_dim(), RES * RES + 9);
}

#[test]
fn depth_pixel_sees_the_column_face() {
    let mut env = CorridorStatic::new(small()).unwrap();
    // Middle vertical column of level 1 at (18.5, 0), radius 0.5: face at x = 18.
    let (obs, _) = env.reset_to(&centered(), [17.0, 0.0, 9.5]).unwrap();
    let center = obs[7 * RES + 7];
    assert!((center - 1.0 / 20.0).abs() < 1e-6, "{center}");
    assert!(obs[..RES * RES].iter().all(|&v| (0.0..=1.0).contains(&v)));
}

#[test]
fn hover_and_time_limit_rewards() {
    let mut env = CorridorStatic::new(small().with_max_steps(3)).unwrap();
    env.reset(Some(2)).unwrap();
    let a = env.step(&HOVER).unwrap();
    assert_eq!(a.reward, -0.5);
    assert!(!a.done());
    assert_eq!(env.step(&HOVER).unwrap().reward, -0.5);
    let c = env.step(&HOVER).unwrap();
    assert_eq!(c.reward, -100.0);
    assert!(c.terminated && !c.truncated);
    assert_eq!(c.info.success(), Some(false));
    assert_eq!(env.step(&HOVER).unwrap_err(), EnvError::NeedsReset);
}

/// With `TimeLimitRule::Truncate` the last step keeps the hover penalty, is truncated and not
/// terminated, and still needs a reset; the flight up to it is the terminal rule's, step
/// for step.
#[test]
fn truncated_time_limit() {
    let mut term = CorridorStatic::new(small().with_max_steps(3)).unwrap();
    let mut trunc = CorridorStatic::new(
        small()
            .with_max_steps(3)
            .with_time_limit(TimeLimitRule::Truncate),
    )
    .unwrap();
    assert_eq!(
        term.reset(Some(2)).unwrap().0,
        trunc.reset(Some(2)).unwrap().0
    );
    for k in 0..3 {
        let (a, b) = (term.step(&HOVER).unwrap(), trunc.step(&HOVER).unwrap());
        assert_eq!(a.obs, b.obs);
        assert_eq!(b.reward, -0.5);
        assert!(!b.terminated);
        assert_eq!(b.truncated, k == 2);
        assert_eq!(a.terminated, k == 2);
    }
    assert_eq!(trunc.step(&HOVER).unwrap_err(), EnvError::NeedsReset);
    // Continuous actions share the rule: the hover band's −1.5 at the truncated step.
    let mut cont = CorridorStaticContinuous::new(
        small()
            .with_max_steps(1)
            .with_time_limit(TimeLimitRule::Truncate),
    )
    .unwrap();
    cont.reset(Some(2)).unwrap();
    let s = cont.step(&vec![0.0, 0.0, 0.0]).unwrap();
    assert!(s.truncated && !s.terminated);
    assert_eq!(s.reward, -1.5);
}

#[test]
fn movement_reward_is_eq_4_2() {
    let mut env = CorridorStatic::new(small()).unwrap();
    let start = [5.0, 1.0, 8.0];
    env.reset_to(&centered(), start).unwrap();
    let g = env.goal();
    let s = env.step(&1).unwrap(); // left, +y
    let p1 = Vector3::new(5.0, 1.0 + disp_from_rest(1.0, 0.5), 8.0);
    assert!((env.position() - p1).norm() < 1e-12);
    let p0 = Vector3::from(start);
    let expect = ((p0 - g).norm() - (p1 - g).norm()) - (p1 - p0).norm();
    assert!(
        (s.reward - expect).abs() < 1e-12,
        "{} vs {expect}",
        s.reward
    );
    assert!(s.reward <= 0.0, "triangle inequality");
    // Velocity observation: 1 - e^{-0.5/0.3}.
    let v = s.obs[RES * RES + 1];
    assert!((f64::from(v) - (1.0 - (-0.5f64 / 0.3).exp())).abs() < 1e-6);
}

#[test]
fn continuous_hover_band() {
    let mut env = CorridorStaticContinuous::new(small()).unwrap();
    env.reset_to(&centered(), [5.0, 1.0, 8.0]).unwrap();
    let s = env.step(&vec![0.0, 0.0, 0.0]).unwrap();
    assert_eq!(s.reward, -1.5);
    // Inside the band on every axis: penalized on top of the movement term.
    let p0 = env.position();
    let v0 = env.velocity();
    assert_eq!(v0, Vector3::zeros());
    let s = env.step(&vec![0.2, -0.2, 0.1]).unwrap();
    let p1 = env.position();
    let g = env.goal();
    let movement = ((p0 - g).norm() - (p1 - g).norm()) - (p1 - p0).norm();
    assert!((s.reward - (movement - 1.5)).abs() < 1e-12);
    // One axis outside: no penalty.
    let p0 = env.position();
    let s = env.step(&vec![0.25, 0.0, 0.0]).unwrap();
    let p1 = env.position();
    let movement = ((p0 - g).norm() - (p1 - g).norm()) - (p1 - p0).norm();
    assert!((s.reward - movement).abs() < 1e-12);
    // Malformed actions are rejected.
    assert!(env.step(&vec![f32::NAN, 0.0, 0.0]).is_err());
    assert!(env.step(&vec![1.5, 0.0, 0.0]).is_err());
    assert!(env.step(&vec![0.0, 0.0]).is_err());
}

#[test]
fn collision_is_terminal_minus_100_and_stops_at_contact() {
    let mut env = CorridorStatic::new(small()).unwrap();
    env.reset_to(&centered(), [17.0, 0.0, 9.5]).unwrap();
    let mut last = None;
    for _ in 0..20 {
        let s = env.step(&0).unwrap();
        let done = s.done();
        last = Some(s);
        if done {
            break;
        }
    }
    let s = last.unwrap();
    assert!(s.terminated);
    assert_eq!(s.reward, -100.0);
    assert_eq!(s.info.flag("collision"), Some(true));
    assert_eq!(s.info.success(), Some(false));
    // Contact: center at x = 18 - 0.3 (column face minus drone radius).
    let p = env.position();
    assert!((p.x - 17.7).abs() < 1e-6, "{p}");
    assert_eq!(env.velocity(), Vector3::zeros());
}

#[test]
fn level_up_and_goal_rewards() {
    let mut env = CorridorStatic::new(small()).unwrap();
    // Gap center between vertical columns y = 0 and 4, horizontal columns z = 7.5 and 11.5.
    env.reset_to(&centered(), [17.0, 2.0, 9.5]).unwrap();
    let g = env.goal();
    let pass_x = 18.5 + 0.5 + 0.3;
    let mut saw_level_up = false;
    for _ in 0..30 {
        let p0 = env.position();
        let s = env.step(&0).unwrap();
        let p1 = env.position();
        assert!(!s.done());
        let movement = ((p0 - g).norm() - (p1 - g).norm()) - (p1 - p0).norm();
        if p0.x <= pass_x && p1.x > pass_x {
            assert!((s.reward - (movement + 20.0)).abs() < 1e-9, "{}", s.reward);
            assert_eq!(s.info.get("level"), Some(1.0));
            saw_level_up = true;
            break;
        }
        assert!((s.reward - movement).abs() < 1e-9);
    }
    assert!(saw_level_up);
    // Goal: through the last level's gap.
    let last_x = 18.5 + 3.0 * 10.8;
    env.reset_to(&centered(), [last_x - 1.5, 2.0, 9.5]).unwrap();
    let end = loop {
        let s = env.step(&0).unwrap();
        if s.done() {
            break s;
        }
    };
    assert!(end.terminated);
    assert_eq!(end.reward, 100.0);
    assert_eq!(end.info.success(), Some(true));
    assert_eq!(end.info.get("level"), Some(4.0));
    assert_eq!(end.info.flag("collision"), Some(false));
    assert!(env.position().x > last_x + 0.8);
}

#[test]
fn bad_configs_are_errors() {
    assert!(CorridorStatic::new(small().with_drone_radius(1.6)).is_err());
    assert!(CorridorStatic::new(small().with_drone_radius(f64::NAN)).is_err());
    assert!(CorridorStatic::new(small().with_speed(0.0)).is_err());
    assert!(CorridorStatic::new(small().with_substeps(0)).is_err());
    assert!(CorridorStatic::new(small().with_resolution(0, 4)).is_err());
    let mut cfg = small();
    cfg.tau = -1.0;
    assert!(CorridorStatic::new(cfg).is_err());
    let mut cfg = small();
    cfg.start_max = [30.0, 1.0, 8.0];
    assert!(CorridorStatic::new(cfg).is_err());
    let mut env = CorridorStatic::new(small()).unwrap();
    assert_eq!(env.step(&0).unwrap_err(), EnvError::NeedsReset);
    env.reset(Some(0)).unwrap();
    assert!(matches!(
        env.step(&6),
        Err(EnvError::InvalidDiscreteAction { action: 6, n: 6 })
    ));
    // A start inside a column is refused.
    assert!(env.reset_to(&centered(), [18.5, 0.0, 9.5]).is_err());
    assert!(env.reset_to(&centered()[..2], [5.0, 0.0, 9.5]).is_err());
}

#[test]
fn seeded_resets_are_reproducible_and_randomized() {
    let mut env = CorridorStatic::new(small()).unwrap();
    let (a, _) = env.reset(Some(11)).unwrap();
    let sa = env.shifts().to_vec();
    let (b, _) = env.reset(Some(11)).unwrap();
    assert_eq!(a, b);
    assert_eq!(sa, env.shifts());
    env.reset(Some(12)).unwrap();
    assert_ne!(sa, env.shifts());
    for s in env.shifts() {
        assert!(s.vertical.abs() <= 3.0 && s.horizontal.abs() <= 3.0);
    }
    let p = env.position();
    assert!((1.5..=2.5).contains(&p.x) && (-1.0..=1.0).contains(&p.y));
    assert!((6.5..=8.5).contains(&p.z));
}

/// Positions of a level's columns from the built scene: (vertical y's, horizontal z's).
fn columns(env: &CorridorStatic, level: usize) -> (Vec<f64>, Vec<f64>) {
    let mut ys = vec![];
    let mut zs = vec![];
    for (prim, part) in env.scene().primitives().iter().zip(env.parts()) {
        if let Primitive::Cylinder(c) = prim {
            let (a, _) = c.endpoints();
            match part {
                CorridorPart::VerticalColumn(k) if *k == level => ys.push(a.y),
                CorridorPart::HorizontalColumn(k) if *k == level => zs.push(a.z),
                _ => {}
            }
        }
    }
    ys.sort_by(f64::total_cmp);
    zs.sort_by(f64::total_cmp);
    (ys, zs)
}

/// The widest free interval between neighbouring column surfaces (and the walls), as
/// (width, center).
fn widest_gap(centers: &[f64], lo: f64, hi: f64, r: f64) -> (f64, f64) {
    let mut edges = vec![lo];
    for &c in centers {
        edges.push(c - r);
        edges.push(c + r);
    }
    edges.push(hi);
    edges
        .chunks(2)
        .map(|w| (w[1] - w[0], 0.5 * (w[0] + w[1])))
        .fold(
            (f64::NEG_INFINITY, 0.0),
            |a, b| if b.0 > a.0 { b } else { a },
        )
}

fn straight_config(speed: f64, substeps: usize) -> CorridorConfig {
    let mut cfg = small().with_speed(speed).with_substeps(substeps);
    cfg.camera = cfg.camera.with_resolution(1, 1);
    cfg
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(48))]

    /// Every level keeps a gap of at least 3 m inside the corridor, in y between vertical
    /// columns and in z between horizontal ones, and a drone flown straight through the gap
    /// centers crosses the level without contact.
    #[test]
    fn randomization_keeps_every_level_passable(seed in any::<u64>()) {
        let mut env = CorridorStatic::new(small()).unwrap();
        env.reset(Some(seed)).unwrap();
        let c = env.config().corridor;
        for k in 0..4 {
            let (ys, zs) = columns(&env, k);
            prop_assert!(!ys.is_empty() && !zs.is_empty());
            let (wy, cy) = widest_gap(&ys, -0.5 * c.width, 0.5 * c.width, 0.5);
            let (wz, cz) = widest_gap(&zs, 0.0, c.height, 0.5);
            prop_assert!(wy >= 3.0 - 1e-9, "level {} y gap {}", k, wy);
            prop_assert!(wz >= 3.0 - 1e-9, "level {} z gap {}", k, wz);
            let x = c.level_x(k);
            let hit = env
                .scene()
                .sweep_sphere(&Point3::new(x - 3.0, cy, cz), &Point3::new(x + 3.0, cy, cz), 0.3)
                .unwrap();
            prop_assert!(hit.is_none(), "level {} blocked at ({}, {})", k, cy, cz);
        }
    }

    /// Flying at up to 20 m/s with a single swept segment per 0.5 s step (10 m segments), a
    /// drone aimed at a 1 m column is always stopped at its surface, never past it.
    #[test]
    fn swept_collision_never_misses_a_column(
        shift in -3.0f64..3.0,
        dy in -0.79f64..0.79,
        x0 in 3.0f64..16.0,
        speed in 1.0f64..20.0,
    ) {
        let mut env = CorridorStatic::new(straight_config(speed, 1)).unwrap();
        let shifts = vec![LevelShift { vertical: shift, horizontal: 0.0 }; 4];
        // z = 9.5 is a gap center of the unshifted horizontal columns (7.5, 11.5).
        env.reset_to(&shifts, [x0, shift + dy, 9.5]).unwrap();
        let end = loop {
            let s = env.step(&0).unwrap();
            if s.done() { break s; }
        };
        prop_assert_eq!(end.info.flag("collision"), Some(true));
        prop_assert_eq!(end.reward, -100.0);
        let p = env.position();
        prop_assert!(p.x < 18.5, "passed the column: {}", p);
        // At contact the center is one drone radius from the column's axis plus its radius.
        let d = ((p.x - 18.5).powi(2) + (p.y - shift).powi(2)).sqrt();
        prop_assert!((d - 0.8).abs() < 1e-6, "contact distance {}", d);
    }

    /// The collision flag agrees with a brute-force dense sampling of the exact trajectory
    /// (closed-form positions every 1 ms), except within 1 mm of grazing.
    #[test]
    fn collision_flag_matches_dense_sampling(
        seed in any::<u64>(),
        actions in proptest::collection::vec(proptest::collection::vec(-1.0f32..1.0, 3), 1..6),
        x0 in 15.5f64..17.5,
    ) {
        let mut env = CorridorStaticContinuous::new(straight_config(1.0, 10)).unwrap();
        env.reset(Some(seed)).unwrap();
        let shifts = env.shifts().to_vec();
        let y0 = env.position().y;
        let z0 = env.position().z;
        if env.reset_to(&shifts, [x0, y0, z0]).is_err() { return Ok(()); }
        let scene = env.scene().clone();
        let (mut p, mut v) = (Vector3::new(x0, y0, z0), Vector3::zeros());
        let mut min_dist = f64::INFINITY;
        let mut collided = false;
        for a in &actions {
            let c = Vector3::new(f64::from(a[0]), f64::from(a[1]), f64::from(a[2]));
            // Reference path, sampled densely.
            for i in 1..=500 {
                let t = 0.5 * f64::from(i) / 500.0;
                let e = (-t / 0.3f64).exp();
                let q = p + c * t + (v - c) * (0.3 * (1.0 - e));
                min_dist = min_dist.min(scene.distance(&Point3::from(q)).unwrap());
            }
            let e = (-0.5f64 / 0.3).exp();
            p += c * 0.5 + (v - c) * (0.3 * (1.0 - e));
            v = c + (v - c) * e;
            let s = env.step(a).unwrap();
            if s.info.flag("collision") == Some(true) { collided = true; break; }
            if s.done() { break; }
        }
        if min_dist < 0.3 - 1e-3 {
            prop_assert!(collided, "missed: reference min distance {}", min_dist);
        } else if min_dist > 0.3 + 1e-3 {
            prop_assert!(!collided, "false collision: reference min distance {}", min_dist);
        }
    }
}
