//! corridor-dynamic: env contract, obstacle motion, stacked frames, swept contacts.

use kestrel_core::{Env, check_env};
use kestrel_corridor::{
    CorridorDynamic, DynamicConfig, HOVER, MovingObstacle, MovingShape, TimeLimitRule,
};
use nalgebra::{Point3, Vector3};
use proptest::prelude::*;

fn small() -> DynamicConfig {
    DynamicConfig::default().with_resolution(8, 8)
}

#[test]
fn check_env_passes_training_and_shuffled() {
    let mut env = CorridorDynamic::new(small().with_max_steps(40)).unwrap();
    check_env(&mut env, 1).unwrap();
    let mut env = CorridorDynamic::new(small().with_max_steps(40).with_shuffle(true)).unwrap();
    check_env(&mut env, 2).unwrap();
}

/// The time limit: −100 and terminated by default (the thesis), the hover penalty and
/// truncated with `TimeLimitRule::Truncate`.
#[test]
fn time_limit_rules() {
    for (rule, reward, terminated) in [
        (TimeLimitRule::Terminal, -100.0, true),
        (TimeLimitRule::Truncate, -0.5, false),
    ] {
        let mut cfg = small().with_max_steps(2);
        cfg.base = cfg.base.with_time_limit(rule);
        let mut env = CorridorDynamic::new(cfg).unwrap();
        env.reset(Some(4)).unwrap();
        assert!(!env.step(&HOVER).unwrap().done());
        let s = env.step(&HOVER).unwrap();
        assert_eq!(s.reward, reward, "{rule:?}");
        assert_eq!(
            (s.terminated, s.truncated),
            (terminated, !terminated),
            "{rule:?}"
        );
    }
}

#[test]
fn triangle_wave_motion_20_s_per_leg() {
    let o = MovingObstacle {
        shape: MovingShape::Cube { half: 1.0 },
        a: Vector3::new(20.0, -4.0, 7.0),
        b: Vector3::new(20.0, 4.0, 7.0),
        leg_time: 20.0,
    };
    assert_eq!(o.center(0.0), o.a);
    assert_eq!(o.center(20.0), o.b);
    assert!((o.center(40.0) - o.a).norm() < 1e-12);
    assert!((o.center(10.0) - Vector3::new(20.0, 0.0, 7.0)).norm() < 1e-12);
    assert!((o.center(30.0) - Vector3::new(20.0, 0.0, 7.0)).norm() < 1e-12);
    // Constant speed: 8 m per 20 s.
    assert!(((o.center(5.5) - o.center(5.0)).norm() - 0.2).abs() < 1e-12);
}

#[test]
fn three_frames_and_obstacles_move() {
    let mut env = CorridorDynamic::new(small()).unwrap();
    let (obs, _) = env.reset(Some(3)).unwrap();
    let hw = 64;
    assert_eq!(obs.len(), 3 * hw + 9 + 60);
    assert_eq!(&obs[..hw], &obs[hw..2 * hw]);
    assert_eq!(&obs[..hw], &obs[2 * hw..3 * hw]);
    let before: Vec<_> = env.obstacles().iter().map(|(o, p)| o.center(*p)).collect();
    let s = env.step(&5).unwrap();
    assert!((env.time() - 0.5).abs() < 1e-12);
    let after: Vec<_> = env
        .obstacles()
        .iter()
        .map(|(o, p)| o.center(0.5 + p))
        .collect();
    assert!(
        before
            .iter()
            .zip(&after)
            .any(|(a, b)| (a - b).norm() > 1e-3)
    );
    assert_eq!(s.reward, -0.5);
    // Frame 0 of this step is the reset frame (same time, same pose).
    assert_eq!(&s.obs[..hw], &obs[..hw]);
    // Shuffling permutes level order between resets but keeps the obstacle set.
    let mut a = CorridorDynamic::new(small().with_shuffle(true)).unwrap();
    let mut shapes = vec![];
    for seed in 0..6 {
        a.reset(Some(seed)).unwrap();
        // Level 1's first obstacle: which layout level it came from shows in its shape.
        let (o, _) = a.obstacles()[0];
        assert!((o.a.x - 18.5).abs() < 1e-9);
        shapes.push(format!("{:?}", o.shape));
    }
    shapes.sort();
    shapes.dedup();
    assert!(shapes.len() > 1, "level order never changed: {shapes:?}");
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(16))]

    /// Wherever an episode ends, the drone never overlaps an obstacle by more than the bound
    /// of the turn-around approximation, and a collision leaves it at contact distance.
    #[test]
    fn swept_contacts_never_penetrate(seed in any::<u64>(), actions in proptest::collection::vec(0usize..6, 1..80)) {
        let mut env = CorridorDynamic::new(small()).unwrap();
        env.reset(Some(seed)).unwrap();
        // Start close to level 1 so obstacles are met.
        let r = env.config().base.drone_radius;
        for a in actions.iter().map(|&a| if a % 2 == 0 { 0 } else { a }) {
            let s = env.step(&a).unwrap();
            let d = env.scene().distance(&Point3::from(env.position())).unwrap();
            prop_assert!(d >= r - 0.02, "penetration: distance {} at {}", d, env.position());
            if s.info.flag("collision") == Some(true) {
                prop_assert!(d <= r + 0.02, "collision flagged at distance {}", d);
            }
            if s.done() { break; }
        }
    }
}
