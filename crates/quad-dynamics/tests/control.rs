//! The PID cascade, the mixer and the action interfaces.

use kestrel_quad::{
    AttitudeInterface, CascadeConfig, CascadePid, CommandPolicy, InterfaceConfig, Mixer, Pid,
    PidGains, QuadParams, QuadSim, QuadState, SimConfig, VelocityInterface, crazyflie2,
    seed_quadcopter,
};
use nalgebra::Vector3;
use proptest::prelude::*;

/// Flies a position step with the PID updating every `period` s; returns the error norm
/// after every update.
fn position_step(
    params: QuadParams,
    period: f64,
    start: Vector3<f64>,
    target: Vector3<f64>,
    seconds: f64,
) -> Vec<(f64, f64, Vector3<f64>)> {
    let sim = QuadSim::with_params(params).unwrap();
    let mut pid = CascadePid::new(&params, CascadeConfig::for_period(period)).unwrap();
    let sub = (period / sim.dt()).round() as usize;
    let mut s = QuadState::hovering(start, &params);
    let mut out = Vec::new();
    for k in 0..(seconds / period).round() as usize {
        let cmd = pid.position_control(&s, &target, 0.0, period);
        for _ in 0..sub {
            sim.step(&mut s, &cmd).unwrap();
        }
        out.push((
            (k + 1) as f64 * period,
            (s.position - target).norm(),
            s.position,
        ));
    }
    out
}

/// Settling time: the first time after which the error stays below `tol`.
fn settling_time(trace: &[(f64, f64, Vector3<f64>)], tol: f64) -> f64 {
    let last_out = trace.iter().rposition(|&(_, e, _)| e >= tol);
    last_out.map_or(0.0, |i| trace[i].0)
}

#[test]
fn pid_step_response_settles_within_spec() {
    // Spec (ours): a 1 m step along each axis settles to 5 cm within 3 s, with an
    // overshoot below 10 cm, for both presets at 100 Hz.
    let start = Vector3::new(0.0, 0.0, 1.0);
    let target = Vector3::new(1.0, -1.0, 2.0);
    let dir = (target - start).normalize();
    for params in [
        seed_quadcopter(),
        crazyflie2(),
        crazyflie2().with_motor_lag(0.02),
    ] {
        let trace = position_step(params, 0.01, start, target, 10.0);
        let ts = settling_time(&trace, 0.05);
        assert!(ts <= 3.0, "{params:?}: settling time {ts} s");
        let overshoot = trace
            .iter()
            .map(|(_, _, p)| (p - target).dot(&dir))
            .fold(0.0, f64::max);
        assert!(overshoot < 0.1, "overshoot {overshoot}");
        assert!(trace.last().unwrap().1 < 0.01);
    }
}

#[test]
fn pid_climbs_nine_metres_at_the_task_period() {
    // The quad-target climb with the PID at the agent period (0.03 s, zero-order hold):
    // within 0.5 m by 5 s and within 5 cm by 12 s.
    let trace = position_step(
        seed_quadcopter(),
        0.03,
        Vector3::new(0.0, 0.0, 1.0),
        Vector3::new(0.0, 0.0, 10.0),
        15.0,
    );
    assert!(
        settling_time(&trace, 0.5) <= 5.0,
        "{}",
        settling_time(&trace, 0.5)
    );
    assert!(
        settling_time(&trace, 0.05) <= 12.0,
        "{}",
        settling_time(&trace, 0.05)
    );
}

#[test]
fn pid_recovers_from_a_tilted_spinning_start() {
    for params in [seed_quadcopter(), crazyflie2()] {
        let sim = QuadSim::with_params(params).unwrap();
        let mut pid = CascadePid::for_params(&params).unwrap();
        let target = Vector3::new(0.0, 0.0, 2.0);
        let mut s = QuadState {
            attitude: nalgebra::UnitQuaternion::from_euler_angles(0.5, -0.4, 2.0),
            body_rates: Vector3::new(2.0, -1.0, 1.0),
            velocity: Vector3::new(1.0, 0.0, -0.5),
            ..QuadState::hovering(target, &params)
        };
        for _ in 0..500 {
            let cmd = pid.position_control(&s, &target, 0.0, 0.01);
            sim.step(&mut s, &cmd).unwrap();
        }
        assert!((s.position - target).norm() < 0.05, "{:?}", s.position);
        assert!(s.euler_angles().2.abs() < 0.02);
    }
}

#[test]
fn attitude_interface_tracks_its_set_points() {
    for params in [seed_quadcopter(), crazyflie2()] {
        let mut config = InterfaceConfig::default();
        config.params = params;
        let mut drone = AttitudeInterface::new(&config).unwrap();
        assert_eq!(drone.substeps(), 10);
        // Climb at full rate: 1.5 m/s.
        let mut s = QuadState::hovering(Vector3::new(0.0, 0.0, 2.0), &params);
        for _ in 0..30 {
            drone.apply(&mut s, [0.0, 0.0, 0.0, 1.0]).unwrap();
        }
        assert!((s.velocity.z - 1.5).abs() < 0.05, "climb {}", s.velocity.z);
        // Full pitch: 25°, accelerating along +x; climb rate held at 0.
        drone.reset();
        let mut s = QuadState::hovering(Vector3::new(0.0, 0.0, 2.0), &params);
        for _ in 0..10 {
            drone.apply(&mut s, [1.0, 0.0, 0.0, 0.0]).unwrap();
        }
        let (roll, pitch, _) = s.euler_angles();
        assert!(
            (pitch - 25f64.to_radians()).abs() < 0.02 && roll.abs() < 0.02,
            "{pitch} {roll}"
        );
        assert!(
            s.velocity.x > 2.0 && s.velocity.z.abs() < 0.2,
            "{:?}",
            s.velocity
        );
        // Full roll: thrust toward −y.
        drone.reset();
        let mut s = QuadState::hovering(Vector3::new(0.0, 0.0, 2.0), &params);
        for _ in 0..10 {
            drone.apply(&mut s, [0.0, 1.0, 0.0, 0.0]).unwrap();
        }
        assert!((s.euler_angles().0 - 25f64.to_radians()).abs() < 0.02 && s.velocity.y < -2.0);
        // Full yaw rate: 90°/s.
        drone.reset();
        let mut s = QuadState::hovering(Vector3::new(0.0, 0.0, 2.0), &params);
        for _ in 0..10 {
            drone.apply(&mut s, [0.0, 0.0, 1.0, 0.0]).unwrap();
        }
        assert!(
            (s.body_rates.z - 90f64.to_radians()).abs() < 0.05,
            "{}",
            s.body_rates.z
        );
    }
}

#[test]
fn attitude_interface_validates_and_reports_substeps() {
    let mut drone = AttitudeInterface::new(&InterfaceConfig::default()).unwrap();
    let mut s = QuadState::hovering(Vector3::new(0.0, 0.0, 2.0), drone.sim().params());
    assert!(drone.apply(&mut s, [f64::NAN, 0.0, 0.0, 0.0]).is_err());
    assert!(drone.apply(&mut s, [0.0, 1.5, 0.0, 0.0]).is_err());
    let mut seen = 0;
    let n = drone
        .apply_with(&mut s, [0.0, 0.0, 0.0, 0.0], |before, after| {
            seen += 1;
            assert!(before != after || seen > 0);
            seen < 4
        })
        .unwrap();
    assert_eq!((n, seen), (4, 4));
    let mut config = InterfaceConfig::default();
    config.control_period = 0.105;
    assert!(AttitudeInterface::new(&config).is_err());
    config.control_period = 0.1;
    config.action_policy = CommandPolicy::Clip;
    let mut drone = AttitudeInterface::new(&config).unwrap();
    drone.apply(&mut s, [0.0, 1.5, 0.0, 0.0]).unwrap();
}

#[test]
fn velocity_interface_tracks_a_velocity() {
    for params in [seed_quadcopter(), crazyflie2()] {
        let mut config = InterfaceConfig::default();
        config.params = params;
        let mut drone = VelocityInterface::new(&config).unwrap();
        let mut s = QuadState::hovering(Vector3::new(0.0, 0.0, 2.0), &params);
        // v = (1.0, −0.5, 0.3) m/s with a yaw rate of 45°/s.
        let action = [0.5, -0.25, 0.2, 0.5];
        for _ in 0..30 {
            drone.apply(&mut s, action).unwrap();
        }
        let expect = Vector3::new(1.0, -0.5, 0.3);
        assert!((s.velocity - expect).norm() < 0.05, "{:?}", s.velocity);
        assert!(
            (s.body_rates.z - 45f64.to_radians()).abs() < 0.05,
            "{}",
            s.body_rates.z
        );
    }
}

#[test]
fn pid_integrator_is_clamped_and_does_not_wind_up() {
    let mut pid = Pid::new(PidGains::new(1.0, 10.0, 0.0, 0.5, 2.0));
    for _ in 0..1000 {
        let out = pid.update(100.0, 0.0, 0.01);
        assert_eq!(out, 2.0);
    }
    // Saturated the whole time: the integrator did not move toward its bound.
    assert_eq!(pid.integral(), 0.0);
    let mut pid = Pid::new(PidGains::new(0.0, 1.0, 0.0, 0.5, 100.0));
    for _ in 0..1000 {
        pid.update(1.0, 0.0, 0.01);
    }
    assert_eq!(pid.integral(), 0.5);
    // A derivative on the measurement: a set-point step gives no kick.
    let mut pid = Pid::new(PidGains::new(1.0, 0.0, 5.0, 1.0, 100.0));
    pid.update(0.0, 0.0, 0.01);
    assert_eq!(pid.update(1.0, 0.0, 0.01), 1.0);
    assert!((pid.update(1.0, 0.1, 0.01) - (0.9 - 50.0)).abs() < 1e-9);
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]

    #[test]
    fn mixer_inverts_the_allocation(
        x_layout in any::<bool>(),
        thrust_frac in 0.3f64..0.7,
        tx in -1.0f64..1.0, ty in -1.0f64..1.0, tz in -1.0f64..1.0,
    ) {
        let params = if x_layout { crazyflie2() } else { seed_quadcopter() };
        let mixer = Mixer::new(&params).unwrap();
        let sim = QuadSim::new(params, SimConfig::default()).unwrap();
        let t_max = 4.0 * params.k_t * params.omega_max.powi(2);
        let thrust = thrust_frac * t_max;
        // Small torques (2% of the arm moment of the full thrust) are always feasible.
        let scale = 0.02 * t_max * params.arm_length;
        let torque = Vector3::new(tx * scale, ty * scale, tz * scale * params.k_d / params.k_t / params.arm_length);
        let omega = mixer.mix(thrust, &torque);
        let w = sim.wrench(&omega);
        prop_assert!((w.thrust - thrust).abs() < 1e-9 * t_max);
        prop_assert!((w.torque - torque).norm() < 1e-9 * scale);
        // Infeasible requests stay within the rotor bounds.
        let big = mixer.mix(2.0 * t_max, &(torque * 1e3));
        prop_assert!(big.iter().all(|&o| o >= params.omega_min && o <= params.omega_max));
    }
}
