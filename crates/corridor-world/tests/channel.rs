//! channel (docs/papers.md §1): env contract, layout properties, reward cases.

use kestrel_core::{Env, EnvError, check_env};
use kestrel_corridor::{Channel, ChannelConfig, ChannelReward, ChannelRow};
use nalgebra::Point3;
use proptest::prelude::*;

#[test]
fn check_env_passes() {
    let mut env = Channel::paper();
    let r = check_env(&mut env, 5).unwrap();
    eprintln!("channel check_env: {r:?}");
    assert!(r.episodes >= 1);
    assert_eq!(env.observation_space().flat_dim(), 24);
}

#[test]
fn shaping_reward_cases_in_order() {
    let env = Channel::paper();
    assert_eq!(env.shaping_reward(-1.0), -0.5);
    assert_eq!(env.shaping_reward(-0.1), -0.05);
    assert_eq!(env.shaping_reward(0.0), -0.05);
    assert_eq!(env.shaping_reward(0.2), -0.05);
    assert!((env.shaping_reward(1.0) - 0.1).abs() < 1e-15);
    assert!((env.shaping_reward(0.3) - 0.03).abs() < 1e-15);
}

/// The baselines' reward (`channel-progress`) is the progress term in both directions,
/// with no stall penalty; the terminal rewards are the same.
#[test]
fn progress_reward_is_symmetric() {
    let mut c = ChannelConfig::default();
    c.reward = ChannelReward::Progress;
    let env = Channel::new(c).unwrap();
    for v in [-1.0, -0.1, 0.0, 0.1, 0.2, 1.0, 3.0] {
        assert_eq!(env.shaping_reward(v), 0.1 * v, "v_y = {v}");
    }
    let reg = kestrel_corridor::make_channel("channel-progress").unwrap();
    assert_eq!(reg.config().reward, ChannelReward::Progress);
    assert_eq!(
        kestrel_corridor::make_channel("channel")
            .unwrap()
            .config()
            .reward,
        ChannelReward::Shaped
    );
    assert!(kestrel_corridor::make_channel("corridor-static").is_none());
}

fn row(y: f64, gap_x: f64, boxes: [bool; 2]) -> ChannelRow {
    ChannelRow { y, gap_x, boxes }
}

#[test]
fn observation_at_a_scripted_start() {
    let mut env = Channel::paper();
    let (obs, _) = env
        .reset_to(&[row(8.0, 1.5, [true, true])], [0.0, 0.0, 2.0])
        .unwrap();
    // Goal (0, 40, 2) relative to the drone, divided by the 40 m length.
    assert_eq!(&obs[0..3], &[0.0, 1.0, 0.0]);
    assert_eq!(&obs[3..6], &[0.0, 0.0, 0.0]);
    // 16 rays over ±60 degrees, 8 degrees apart: rays 7 and 8 point 4 degrees either side of
    // the heading (+y) and meet the box face at y = 8 - 0.4 (the gap spans x 0.7..2.3; they
    // cross y = 7.6 at |x| = 0.53).
    let face = 7.6 / 4f64.to_radians().cos() / 10.0;
    for k in [7, 8] {
        assert!(
            (f64::from(obs[6 + k]) - face).abs() < 1e-6,
            "{}",
            obs[6 + k]
        );
    }
    // Rays 0 and 15, 60 degrees off the heading, meet the side walls at |x| = 3 first.
    let wall = 3.0 / 60f64.to_radians().sin() / 10.0;
    for k in [0, 15] {
        assert!(
            (f64::from(obs[6 + k]) - wall).abs() < 1e-6,
            "{}",
            obs[6 + k]
        );
    }
    assert!((obs[22] - 1.0).abs() < 1e-6 && obs[23].abs() < 1e-6);

    // The old state: the full circle from the heading, unscaled.
    let mut c = ChannelConfig::default();
    c.fan_span = std::f64::consts::TAU;
    c.normalize_obs = false;
    let mut env = Channel::new(c).unwrap();
    let (obs, _) = env
        .reset_to(&[row(8.0, 1.5, [true, true])], [0.0, 0.0, 2.0])
        .unwrap();
    assert_eq!(&obs[0..3], &[0.0, 40.0, 0.0]);
    // Ray 0 points along the heading (+y) and meets the box face at y = 8 - 0.4.
    assert!((obs[6] - 0.76).abs() < 1e-6, "{}", obs[6]);
    // Ray 4 (90 degrees left of +y, i.e. -x) meets the wall at x = -3.
    assert!((obs[10] - 0.3).abs() < 1e-6, "{}", obs[10]);
}

#[test]
fn collision_goal_and_timeout() {
    let mut env = Channel::paper();
    // Fly pitched forward into a box row.
    env.reset_to(&[row(6.0, 1.5, [true, true])], [0.0, 0.0, 2.0])
        .unwrap();
    let end = loop {
        let s = env.step(&vec![1.0, 0.0, 0.0, 0.0]).unwrap();
        if s.done() {
            break s;
        }
    };
    assert!(end.terminated && !end.truncated);
    assert_eq!(end.reward, -2.0);
    assert_eq!(end.info.flag("collision"), Some(true));
    assert_eq!(end.info.success(), Some(false));
    let y = env.state().position.y;
    assert!((y - (6.0 - 0.4 - 0.3)).abs() < 1e-6, "{y}");
    assert_eq!(env.step(&vec![0.0; 4]).unwrap_err(), EnvError::NeedsReset);

    // No rows: the exit plane is reached.
    env.reset_to(&[], [0.0, 36.0, 2.0]).unwrap();
    let end = loop {
        let s = env.step(&vec![1.0, 0.0, 0.0, 0.0]).unwrap();
        if s.done() {
            break s;
        }
    };
    assert!(end.terminated);
    assert_eq!(end.reward, 10.0);
    assert_eq!(end.info.success(), Some(true));

    // Timeout: truncated, not a success.
    let mut env = Channel::new(ChannelConfig::default().with_max_steps(5)).unwrap();
    env.reset(Some(1)).unwrap();
    for k in 0..5 {
        let s = env.step(&vec![0.0; 4]).unwrap();
        assert_eq!(s.truncated, k == 4);
        assert!(!s.terminated);
        assert_eq!(s.info.success(), Some(false));
    }
}

#[test]
fn malformed_actions_and_configs() {
    let mut env = Channel::paper();
    env.reset(Some(0)).unwrap();
    assert!(env.step(&vec![1.5, 0.0, 0.0, 0.0]).is_err());
    assert!(env.step(&vec![f32::NAN, 0.0, 0.0, 0.0]).is_err());
    assert!(env.step(&vec![0.0; 3]).is_err());
    let mut c = ChannelConfig::default();
    c.gap_width = 0.5;
    assert!(Channel::new(c).is_err());
    let mut c = ChannelConfig::default();
    c.gap_offset = (0.5, 2.0);
    assert!(Channel::new(c).is_err(), "gap over the axis");
    let mut c = ChannelConfig::default();
    c.drone_radius = f64::NAN;
    assert!(Channel::new(c).is_err());
    for span in [0.0, -1.0, 7.0, f64::NAN] {
        let mut c = ChannelConfig::default();
        c.fan_span = span;
        let e = Channel::new(c).unwrap_err().to_string();
        assert!(e.contains("fan_span"), "{e}");
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(32))]

    /// No straight line parallel to the channel axis passes all rows, and the straight segment
    /// from the start to the goal is blocked; yet every row's gap lets the drone through.
    #[test]
    fn straight_lines_never_pass_and_gaps_are_open(seed in any::<u64>()) {
        let mut env = Channel::paper();
        env.reset(Some(seed)).unwrap();
        let r = env.config().drone_radius;
        let p0 = env.state().position;
        let g = env.config().goal();
        let hit = env.scene().sweep_sphere(&Point3::from(p0), &Point3::from(g), r).unwrap();
        prop_assert!(hit.is_some());
        for i in 0..=108 {
            let x = -2.7 + 0.05 * f64::from(i);
            for z in [0.5, 2.0, 3.5] {
                let hit = env
                    .scene()
                    .sweep_sphere(&Point3::new(x, 0.0, z), &Point3::new(x, 40.0, z), r)
                    .unwrap();
                prop_assert!(hit.is_some(), "line x = {} z = {} passes", x, z);
            }
        }
        for row in env.rows() {
            let hit = env
                .scene()
                .sweep_sphere(
                    &Point3::new(row.gap_x, row.y - 2.0, 2.0),
                    &Point3::new(row.gap_x, row.y + 2.0, 2.0),
                    r,
                )
                .unwrap();
            prop_assert!(hit.is_none(), "gap of row at y = {} is blocked", row.y);
        }
    }
}

/// A divergence of the simulator under the attitude interface (here forced by a body-rate
/// bound of 0.5 rad/s, which a full yaw-rate command crosses) ends the episode as a
/// collision, with the collision reward and `diverged` set; `step` returns no error, so a
/// training run goes on.
#[test]
fn a_diverging_simulation_ends_the_episode_as_a_crash() {
    let mut cfg = ChannelConfig::default();
    cfg.interface.sim.max_body_rate = 0.5;
    let mut env = Channel::new(cfg).unwrap();
    env.reset(Some(1)).unwrap();
    let mut last = None;
    for t in 0..200 {
        let s = env
            .step(&vec![0.0, 0.0, 1.0, 0.0])
            .unwrap_or_else(|e| panic!("step {t}: {e}"));
        if s.done() {
            last = Some(s);
            break;
        }
    }
    let s = last.expect("the episode did not end");
    assert!(s.terminated);
    assert_eq!(s.reward, -2.0);
    assert_eq!(s.info.flag("diverged"), Some(true));
    assert_eq!(s.info.flag("collision"), Some(true));
    assert_eq!(s.info.success(), Some(false));
}
