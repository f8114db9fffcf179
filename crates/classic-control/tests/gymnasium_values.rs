//! Next states and rewards against gymnasium 1.4.0, for fixed states and actions.
//!
//! The expected values were produced by gymnasium itself (set `env.unwrapped.state`,
//! call `step`), and agree with the equations worked by hand in the comments.

use kestrel_classic::{CartPole, MountainCarContinuous, Pendulum};
use kestrel_core::{Env, EnvError, check_env};

fn close(got: &[f32], want: &[f64], tol: f64) {
    assert_eq!(got.len(), want.len());
    for (g, w) in got.iter().zip(want) {
        assert!(
            (f64::from(*g) - w).abs() < tol,
            "got {got:?}, want {want:?}"
        );
    }
}

#[test]
fn pendulum_matches_gymnasium() {
    // θ = 0.5, θ̇ = −1, u = 1.5: θ̇' = −1 + (15 sin 0.5 + 4.5)·0.05 = −0.4154308…,
    // θ' = 0.5 + θ̇'·0.05, cost = 0.25 + 0.1 + 0.00225.
    let cases: [([f64; 2], f32, [f64; 3], f64); 3] = [
        (
            [0.5, -1.0],
            1.5,
            [0.8873509168624878, 0.4610946774482727, -0.41543084383010864],
            -0.3522500001359731,
        ),
        // θ̇ clipped to 8, torque clipped to 2.
        (
            [3.0, 7.9],
            2.0,
            [-0.9667981863021851, -0.2555411159992218, 8.0],
            -15.24500000018999,
        ),
        (
            [-2.5, 0.3],
            -3.0,
            [
                -0.8143720626831055,
                -0.5803431272506714,
                -0.44885411858558655,
            ],
            -6.26300000018999,
        ),
    ];
    for (state, u, obs, reward) in cases {
        let mut env = Pendulum::default();
        env.set_state(state);
        let s = env.step(&vec![u]).unwrap();
        close(&s.obs, &obs, 1e-6);
        assert!((s.reward - reward).abs() < 1e-6, "{} vs {reward}", s.reward);
        assert!(!s.terminated && !s.truncated);
    }
}

#[test]
fn cartpole_matches_gymnasium() {
    let cases: [([f64; 4], usize, [f64; 4], bool); 4] = [
        (
            [0.1, 0.2, 0.05, -0.3],
            1,
            [
                0.10400000214576721,
                0.39437493681907654,
                0.04399999976158142,
                -0.5765041708946228,
            ],
            false,
        ),
        // x goes past 2.4: terminated, and the terminating step still pays 1.
        (
            [2.39, 1.0, 0.0, 0.0],
            1,
            [
                2.4100000858306885,
                1.1951220035552979,
                0.0,
                -0.2926829159259796,
            ],
            true,
        ),
        // θ = 0.21 > 12° = 0.2094: terminated.
        (
            [0.0, 0.0, 0.2, 0.5],
            0,
            [
                0.0,
                -0.1972961127758026,
                0.20999999344348907,
                0.8484537601470947,
            ],
            true,
        ),
        (
            [-0.5, -1.5, -0.1, 2.0],
            0,
            [
                -0.5299999713897705,
                -1.6939455270767212,
                -0.05999999865889549,
                2.2601139545440674,
            ],
            false,
        ),
    ];
    for (state, a, obs, terminated) in cases {
        let mut env = CartPole::default();
        env.set_state(state);
        let s = env.step(&a).unwrap();
        close(&s.obs, &obs, 1e-6);
        assert_eq!(s.reward, 1.0);
        assert_eq!(s.terminated, terminated);
        if terminated {
            assert_eq!(env.step(&0), Err(EnvError::NeedsReset));
        }
    }
}

#[test]
fn cartpole_by_hand_at_rest() {
    // At rest and upright, pushing right: temp = 10/1.1, θ̈ = −temp/(0.5·(4/3 − 0.1/1.1)),
    // ẍ = temp − 0.05·θ̈/1.1. Euler moves only the velocities in the first step.
    let mut env = CartPole::default();
    env.set_state([0.0; 4]);
    let s = env.step(&1).unwrap();
    let temp = 10.0 / 1.1;
    let thetaacc = -temp / (0.5 * (4.0 / 3.0 - 0.1 / 1.1));
    let xacc = temp - 0.05 * thetaacc / 1.1;
    close(&s.obs, &[0.0, 0.02 * xacc, 0.0, 0.02 * thetaacc], 1e-7);
}

#[test]
fn mountain_car_matches_gymnasium() {
    let cases: [([f32; 2], f32, [f64; 2], f64, bool); 4] = [
        (
            [-0.5, 0.01],
            0.7,
            [-0.4891268312931061, 0.010873156599700451],
            -0.048999998331069966,
            false,
        ),
        // Reaches the goal: +100 − 0.1.
        (
            [0.449, 0.02],
            1.0,
            [0.46994516253471375, 0.020945167168974876],
            99.9,
            true,
        ),
        // Hits the left wall: the velocity is zeroed; the reward uses the raw action −2.
        (
            [-1.19, -0.05],
            -2.0,
            [-1.2000000476837158, 0.0],
            -0.4,
            false,
        ),
        (
            [0.3, 0.069],
            0.5,
            [0.3681959807872772, 0.06819597631692886],
            -0.025,
            false,
        ),
    ];
    for (state, a, obs, reward, terminated) in cases {
        let mut env = MountainCarContinuous::default();
        env.set_state(state);
        let s = env.step(&vec![a]).unwrap();
        close(&s.obs, &obs, 1e-6);
        assert!((s.reward - reward).abs() < 1e-6, "{} vs {reward}", s.reward);
        assert_eq!(s.terminated, terminated);
    }
}

#[test]
fn bad_actions_are_errors() {
    let mut p = Pendulum::default();
    p.reset(Some(0)).unwrap();
    assert!(matches!(
        p.step(&vec![f32::NAN]),
        Err(EnvError::NonFiniteAction { .. })
    ));
    assert!(matches!(
        p.step(&vec![0.0, 1.0]),
        Err(EnvError::ActionShape {
            expected: 1,
            got: 2
        })
    ));
    let mut c = CartPole::default();
    c.reset(Some(0)).unwrap();
    assert!(matches!(
        c.step(&2),
        Err(EnvError::InvalidDiscreteAction { action: 2, n: 2 })
    ));
    let mut m = MountainCarContinuous::default();
    assert_eq!(m.step(&vec![0.0]), Err(EnvError::NeedsReset));
}

#[test]
fn episode_lengths_follow_the_registrations() {
    let mut p = kestrel_classic::make_pendulum();
    p.reset(Some(1)).unwrap();
    let n = (1..=10_000)
        .find(|_| p.step(&vec![0.0]).unwrap().truncated)
        .unwrap();
    assert_eq!(n, 200);
    let mut m = kestrel_classic::make_mountain_car_continuous();
    m.reset(Some(1)).unwrap();
    let n = (1..=10_000)
        .find(|_| m.step(&vec![0.0]).unwrap().done())
        .unwrap();
    assert_eq!(n, 999, "zero force never reaches the goal");
}

#[test]
fn resets_start_where_gymnasium_samples() {
    let mut p = Pendulum::default();
    let mut c = CartPole::default();
    let mut m = MountainCarContinuous::default();
    for seed in 0..200 {
        p.reset(Some(seed)).unwrap();
        let [th, thdot] = p.state();
        assert!(th.abs() <= std::f64::consts::PI && thdot.abs() <= 1.0);
        c.reset(Some(seed)).unwrap();
        assert!(c.state().iter().all(|v| v.abs() <= 0.05));
        m.reset(Some(seed)).unwrap();
        let [x, v] = m.state();
        assert!((-0.6..=-0.4).contains(&x) && v == 0.0);
    }
}

#[test]
fn every_env_passes_check_env() {
    check_env(&mut kestrel_classic::make_pendulum(), 0).unwrap();
    check_env(&mut kestrel_classic::make_cartpole(), 0).unwrap();
    check_env(&mut kestrel_classic::make_mountain_car_continuous(), 0).unwrap();
}

/// Whole trajectories under scripted actions, against gymnasium 1.4.0: the final
/// observation, the episode length and the return.
#[test]
fn trajectories_match_gymnasium_step_for_step() {
    let mut p = Pendulum::default();
    p.set_state([2.0, 0.0]);
    let mut ret = 0.0;
    let mut obs = vec![];
    for t in 0..200 {
        let s = p
            .step(&vec![2.0 * (0.1 * f64::from(t)).sin() as f32])
            .unwrap();
        ret += s.reward;
        obs = s.obs;
    }
    close(
        &obs,
        &[
            -0.49050194025039673,
            -0.8714401125907898,
            -6.3336100578308105,
        ],
        1e-5,
    );
    assert!((ret - -1132.5585691212436).abs() < 1e-4, "{ret}");

    let mut c = CartPole::default();
    c.set_state([0.0, 0.0, 0.01, 0.0]);
    let mut n = 0;
    loop {
        let s = c.step(&((n / 3) % 2)).unwrap();
        n += 1;
        if s.terminated {
            close(
                &s.obs,
                &[
                    -0.10773894190788269,
                    -0.023405062034726143,
                    0.22183355689048767,
                    0.528527557849884,
                ],
                1e-6,
            );
            break;
        }
    }
    assert_eq!(n, 18);

    let mut m = MountainCarContinuous::default();
    m.set_state([-0.5, 0.0]);
    let (mut n, mut ret) = (0, 0.0);
    loop {
        let a = if (n / 40) % 2 == 1 { 1.0 } else { -1.0 };
        let s = m.step(&vec![a]).unwrap();
        n += 1;
        ret += s.reward;
        if s.terminated {
            close(&s.obs, &[0.46158698201179504, 0.051956307142972946], 1e-6);
            break;
        }
    }
    assert_eq!(n, 75);
    assert!((ret - 92.5).abs() < 1e-9);
}
