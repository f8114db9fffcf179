//! Physical properties of the simulator, checked against closed forms.

use kestrel_quad::{
    CommandPolicy, Layout, QuadError, QuadParams, QuadSim, QuadState, SimConfig, crazyflie2,
    seed_quadcopter,
};
use nalgebra::{UnitQuaternion, Vector3};
use proptest::prelude::*;

fn sim(params: QuadParams, dt: f64) -> QuadSim {
    QuadSim::new(params, SimConfig::default().with_dt(dt)).unwrap()
}

#[test]
fn free_fall_matches_the_parabola() {
    let params = seed_quadcopter().with_translational_drag(0.0);
    let s = sim(params, 0.01);
    let p0 = Vector3::new(1.0, -2.0, 50.0);
    let v0 = Vector3::new(0.5, 0.25, 3.0);
    let mut state = QuadState {
        velocity: v0,
        ..QuadState::at_rest(p0)
    };
    for k in 1..=300 {
        s.step(&mut state, &[0.0; 4]).unwrap();
        let t = k as f64 * 0.01;
        let expect = p0 + v0 * t - Vector3::new(0.0, 0.0, 0.5 * 9.81 * t * t);
        assert!(
            (state.position - expect).norm() < 1e-9,
            "t {t}: {:?} vs {expect:?}",
            state.position
        );
        let v_expect = v0 - Vector3::new(0.0, 0.0, 9.81 * t);
        assert!((state.velocity - v_expect).norm() < 1e-9);
    }
    assert_eq!(state.attitude, UnitQuaternion::identity());
}

#[test]
fn linear_drag_matches_the_exponential() {
    // Horizontal motion under drag only: v(t) = v0·exp(−c t/m), x(t) = v0·m/c·(1 − exp(−c t/m)).
    let mut params = seed_quadcopter();
    params.gravity = 0.0;
    let s = sim(params, 0.01);
    let v0 = 2.0;
    let mut state = QuadState {
        velocity: Vector3::new(v0, 0.0, 0.0),
        ..QuadState::at_rest(Vector3::zeros())
    };
    for _ in 0..500 {
        s.step(&mut state, &[0.0; 4]).unwrap();
    }
    let k = params.translational_drag / params.mass;
    let t: f64 = 5.0;
    assert!((state.velocity.x - v0 * (-k * t).exp()).abs() < 1e-10);
    assert!((state.position.x - v0 / k * (1.0 - (-k * t).exp())).abs() < 1e-10);
}

#[test]
fn hover_thrust_holds_still_for_10_seconds() {
    for params in [
        seed_quadcopter(),
        crazyflie2(),
        crazyflie2().with_motor_lag(0.05),
    ] {
        let s = sim(params, 0.01);
        let p0 = Vector3::new(0.0, 0.0, 1.0);
        let mut state = QuadState::hovering(p0, &params);
        let hover = [params.hover_omega(); 4];
        for _ in 0..1000 {
            s.step(&mut state, &hover).unwrap();
        }
        assert!(
            (state.position - p0).norm() < 1e-9,
            "{params:?}: drift {:?}",
            state.position - p0
        );
        assert!(state.velocity.norm() < 1e-9);
        assert!(state.body_rates.norm() < 1e-12);
        assert!(state.attitude.angle() < 1e-12);
    }
}

#[test]
fn roll_and_pitch_differentials_give_the_predicted_signs() {
    // Plus: roll torque l·(T1 − T3), pitch torque l·(T2 − T0).
    // X: roll ∝ T0 + T1 − T2 − T3, pitch ∝ T1 + T2 − T0 − T3.
    let cases: [(Layout, [f64; 4], [f64; 4]); 2] = [
        (Layout::Plus, [0.0, 1.0, 0.0, -1.0], [-1.0, 0.0, 1.0, 0.0]),
        (Layout::X, [1.0, 1.0, -1.0, -1.0], [-1.0, 1.0, 1.0, -1.0]),
    ];
    for (layout, roll_pattern, pitch_pattern) in cases {
        let mut params = seed_quadcopter();
        params.layout = layout;
        let s = sim(params, 0.01);
        let h = params.hover_omega();
        for (pattern, axis) in [(roll_pattern, 0usize), (pitch_pattern, 1usize)] {
            let cmd = pattern.map(|d| h + 5.0 * d);
            let w = s.wrench(&cmd);
            assert!(
                w.torque[axis] > 0.0,
                "{layout:?} axis {axis}: {:?}",
                w.torque
            );
            assert!(
                w.torque[1 - axis].abs() < 1e-12 * w.thrust,
                "{layout:?}: {:?}",
                w.torque
            );
            let mut state = QuadState::hovering(Vector3::new(0.0, 0.0, 5.0), &params);
            for _ in 0..20 {
                s.step(&mut state, &cmd).unwrap();
            }
            let (roll, pitch, _) = state.euler_angles();
            if axis == 0 {
                assert!(
                    roll > 0.01 && pitch.abs() < 1e-3 * roll,
                    "{layout:?}: roll {roll} pitch {pitch}"
                );
                // Positive roll tilts the thrust toward −y.
                assert!(state.velocity.y < 0.0);
            } else {
                assert!(
                    pitch > 0.01 && roll.abs() < 1e-3 * pitch,
                    "{layout:?}: roll {roll} pitch {pitch}"
                );
                // Positive pitch tilts the thrust toward +x.
                assert!(state.velocity.x > 0.0);
            }
        }
    }
}

#[test]
fn yaw_differential_turns_the_predicted_way() {
    // Rotors 0 and 2 have drag sign +1: speeding them up yaws the body positively.
    for params in [seed_quadcopter(), crazyflie2()] {
        let s = sim(params, 0.01);
        let h = params.hover_omega();
        let cmd = [h * 1.05, h * 0.95, h * 1.05, h * 0.95];
        let w = s.wrench(&cmd);
        assert!(w.torque.z > 0.0 && w.torque.x.abs() < 1e-15 && w.torque.y.abs() < 1e-15);
        let mut state = QuadState::hovering(Vector3::new(0.0, 0.0, 5.0), &params);
        for _ in 0..20 {
            s.step(&mut state, &cmd).unwrap();
        }
        assert!(state.euler_angles().2 > 0.0);
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]

    #[test]
    fn equal_rotor_speeds_give_no_torque(omega in 0.0f64..900.0, x_layout in any::<bool>()) {
        let mut params = seed_quadcopter();
        params.layout = if x_layout { Layout::X } else { Layout::Plus };
        let s = sim(params, 0.01);
        let w = s.wrench(&[omega; 4]);
        prop_assert_eq!(w.torque, Vector3::zeros());
        prop_assert!((w.thrust - 4.0 * params.k_t * omega * omega).abs() <= 1e-12 * w.thrust.max(1.0));
        // And the attitude stays level while the drone climbs or sinks.
        let mut state = QuadState::at_rest(Vector3::new(0.0, 0.0, 100.0));
        for _ in 0..100 {
            s.step(&mut state, &[omega; 4]).unwrap();
        }
        prop_assert_eq!(state.body_rates, Vector3::zeros());
        prop_assert_eq!(state.attitude, UnitQuaternion::identity());
    }

    #[test]
    fn quaternion_norm_stays_one(seed in any::<u64>(), x_layout in any::<bool>(), lag in any::<bool>()) {
        use rand::Rng;
        let mut rng = kestrel_core::seed::rng_from_seed(seed);
        let mut params = if x_layout { crazyflie2() } else { seed_quadcopter() };
        if lag {
            params = params.with_motor_lag(0.03);
        }
        let config = SimConfig::default().with_max_body_rate(1e6);
        let s = QuadSim::new(params, config).unwrap();
        let h = params.hover_omega();
        let mut state = QuadState::hovering(Vector3::new(0.0, 0.0, 10.0), &params);
        for _ in 0..3000 {
            let cmd: [f64; 4] = std::array::from_fn(|_| h * rng.random_range(0.9..1.1));
            s.step(&mut state, &cmd).unwrap();
            let n = state.attitude.quaternion().norm();
            prop_assert!((n - 1.0).abs() < 1e-12, "norm {n}");
        }
    }
}

/// A drone with asymmetric inertia and no rotor forces spins freely.
fn free_spin(dt: f64, seconds: f64) -> (QuadParams, QuadState, QuadState) {
    let mut params = seed_quadcopter();
    params.inertia = [0.01, 0.02, 0.035];
    params.gravity = 0.0;
    let s = sim(params, dt);
    let start = QuadState {
        body_rates: Vector3::new(3.0, 0.4, 1.5),
        attitude: UnitQuaternion::from_euler_angles(0.3, -0.2, 1.0),
        ..QuadState::at_rest(Vector3::zeros())
    };
    let mut state = start;
    for _ in 0..(seconds / dt).round() as usize {
        s.step(&mut state, &[0.0; 4]).unwrap();
    }
    (params, start, state)
}

#[test]
fn torque_free_spin_conserves_momentum_and_energy() {
    let mut errors = Vec::new();
    for dt in [0.01, 0.005] {
        let (p, a, b) = free_spin(dt, 10.0);
        let l0 = a.angular_momentum_world(&p);
        let de =
            (b.rotational_energy(&p) - a.rotational_energy(&p)).abs() / a.rotational_energy(&p);
        let dl = (b.angular_momentum_world(&p) - l0).norm() / l0.norm();
        // RK4 at dt: local error O((|ω|·dt)^5), here |ω|·dt ≈ 0.034 over 1000 steps.
        assert!(
            de < 1e-6 && dl < 1e-6,
            "dt {dt}: energy {de:e}, momentum {dl:e}"
        );
        // The motion is not trivial: the body rates change direction.
        assert!((b.body_rates - a.body_rates).norm() > 0.1);
        errors.push((de, dl));
    }
    // Halving dt shrinks the drift by about 2^4 (at least 8 here).
    assert!(errors[0].0 / errors[1].0 > 8.0, "{errors:?}");
    assert!(errors[0].1 / errors[1].1 > 8.0, "{errors:?}");
}

fn distance(a: &QuadState, b: &QuadState) -> f64 {
    let dq = a.attitude.angle_to(&b.attitude);
    let r = (a.rotor_speeds.iter().zip(&b.rotor_speeds))
        .map(|(x, y)| (x - y).powi(2))
        .sum::<f64>();
    ((a.position - b.position).norm_squared()
        + (a.velocity - b.velocity).norm_squared()
        + dq * dq
        + (a.body_rates - b.body_rates).norm_squared()
        + r * 1e-6)
        .sqrt()
}

fn run_for(params: QuadParams, dt: f64, seconds: f64) -> QuadState {
    let s = sim(params, dt);
    let h = params.hover_omega();
    let cmd = [h * 1.02, h * 1.01, h * 0.99, h * 1.005];
    let mut state = QuadState {
        velocity: Vector3::new(0.5, -0.3, 0.2),
        body_rates: Vector3::new(0.4, -0.6, 0.3),
        ..QuadState::hovering(Vector3::new(0.0, 0.0, 5.0), &params)
    };
    for _ in 0..(seconds / dt).round() as usize {
        s.step(&mut state, &cmd).unwrap();
    }
    state
}

#[test]
fn rk4_converges_at_fourth_order() {
    for params in [seed_quadcopter(), crazyflie2().with_motor_lag(0.02)] {
        let reference = run_for(params, 0.01 / 64.0, 2.0);
        let e: Vec<f64> = [0.02, 0.01, 0.005]
            .iter()
            .map(|&dt| distance(&run_for(params, dt, 2.0), &reference))
            .collect();
        for w in e.windows(2) {
            let ratio = w[0] / w[1];
            assert!(
                (12.0..22.0).contains(&ratio),
                "{params:?}: errors {e:?}, ratio {ratio}"
            );
        }
    }
}

#[test]
fn motor_lag_follows_the_exponential() {
    let params = seed_quadcopter().with_motor_lag(0.05);
    let s = sim(params, 0.01);
    let mut state = QuadState::at_rest(Vector3::new(0.0, 0.0, 1.0));
    let cmd = [400.0, 500.0, 400.0, 500.0];
    for k in 1..=10 {
        s.step(&mut state, &cmd).unwrap();
        let e = (-(k as f64) * 0.01 / 0.05).exp();
        for i in 0..4 {
            assert!((state.rotor_speeds[i] - cmd[i] * (1.0 - e)).abs() < 1e-9);
        }
    }
}

#[test]
fn bad_commands_are_typed_errors_or_clipped() {
    let params = seed_quadcopter();
    let reject = sim(params, 0.01);
    let clip = QuadSim::new(
        params,
        SimConfig::default().with_command_policy(CommandPolicy::Clip),
    )
    .unwrap();
    let mut state = QuadState::at_rest(Vector3::new(0.0, 0.0, 1.0));
    let before = state;
    assert!(matches!(
        reject.step(&mut state, &[0.0, f64::NAN, 0.0, 0.0]),
        Err(QuadError::NonFiniteCommand { index: 1, .. })
    ));
    assert!(matches!(
        clip.step(&mut state, &[0.0, 0.0, f64::INFINITY, 0.0]),
        Err(QuadError::NonFiniteCommand { index: 2, .. })
    ));
    assert!(matches!(
        reject.step(&mut state, &[0.0, 0.0, 0.0, 901.0]),
        Err(QuadError::CommandOutOfRange {
            index: 3,
            value: 901.0,
            low: 0.0,
            high: 900.0
        })
    ));
    assert_eq!(state, before, "a rejected step leaves the state alone");
    let mut clipped = state;
    clip.step(&mut clipped, &[-5.0, 1000.0, 300.0, 900.0])
        .unwrap();
    let mut direct = state;
    reject
        .step(&mut direct, &[0.0, 900.0, 300.0, 900.0])
        .unwrap();
    assert_eq!(clipped, direct);
}

#[test]
fn divergence_and_bad_states_are_reported() {
    let params = seed_quadcopter();
    let s = sim(params, 0.01);
    let mut state = QuadState {
        body_rates: Vector3::new(99.9, 0.0, 0.0),
        ..QuadState::at_rest(Vector3::zeros())
    };
    // Full roll torque pushes the rate beyond the 100 rad/s bound within one step.
    let err = s.step(&mut state, &[0.0, 900.0, 0.0, 0.0]).unwrap_err();
    assert!(
        matches!(
            err,
            QuadError::Diverged {
                what: "body rate norm",
                ..
            }
        ),
        "{err}"
    );
    let mut state = QuadState::at_rest(Vector3::new(f64::NAN, 0.0, 0.0));
    assert!(matches!(
        s.step(&mut state, &[0.0; 4]),
        Err(QuadError::InvalidState { .. })
    ));
    let mut state = QuadState::at_rest(Vector3::new(1e300, 0.0, 0.0));
    state.velocity.x = 1e308;
    let err = s.step(&mut state, &[0.0; 4]).unwrap_err();
    assert!(
        matches!(err, QuadError::Diverged { bound, .. } if bound.is_infinite()),
        "{err}"
    );
    assert!(matches!(
        QuadSim::new(params, SimConfig::default().with_dt(0.0)),
        Err(QuadError::InvalidParam { name: "dt", .. })
    ));
}
