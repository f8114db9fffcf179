//! The in-crate twin of the `quad_step` fuzz target: arbitrary parameters, states,
//! commands and time steps give a finite next state or a typed error, never a panic or a
//! silent NaN, and a failed step leaves the state alone.

use kestrel_quad::{CascadePid, CommandPolicy, Layout, QuadParams, QuadSim, QuadState, SimConfig};
use nalgebra::{Quaternion, UnitQuaternion, Vector3};
use proptest::prelude::*;

/// Any f64 (NaN, infinities, huge and tiny values) one time in `1 + odds`, otherwise a
/// value within a factor of 2 of `typical`.
fn value_with(typical: f64, odds: u32) -> impl Strategy<Value = f64> {
    prop_oneof![1 => any::<f64>(), odds => (0.01f64..2.0).prop_map(move |f| typical * f)]
}

fn value(typical: f64) -> impl Strategy<Value = f64> {
    value_with(typical, 3)
}

fn bits(s: &QuadState) -> Vec<u64> {
    let q = s.attitude.quaternion();
    [
        s.position.as_slice(),
        s.velocity.as_slice(),
        q.coords.as_slice(),
        s.body_rates.as_slice(),
        &s.rotor_speeds,
    ]
    .concat()
    .iter()
    .map(|v| v.to_bits())
    .collect()
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(256))]

    #[test]
    fn arbitrary_inputs_never_panic_or_leak_nan(
        seed_preset in any::<bool>(),
        x_layout in any::<bool>(),
        clip in any::<bool>(),
        use_pid in any::<bool>(),
        phys in proptest::collection::vec(value_with(1.0, 24), 12),
        st in proptest::collection::vec(value(1.0), 17),
        cmd in proptest::collection::vec(value(0.5), 4),
        steps in 1usize..20,
    ) {
        let base = if seed_preset { QuadParams::seed_quadcopter() } else { QuadParams::crazyflie2() };
        let mut p = base;
        p.mass *= phys[0];
        p.inertia = [p.inertia[0] * phys[1], p.inertia[1] * phys[2], p.inertia[2] * phys[3]];
        p.arm_length *= phys[4];
        p.layout = if x_layout { Layout::X } else { Layout::Plus };
        p.k_t *= phys[5];
        p.k_d *= phys[6];
        p.translational_drag = phys[7] * 0.1;
        p.omega_max *= phys[8];
        p.motor_tau = if phys[9] > 1.0 { Some(phys[9] * 0.02) } else { None };
        p.gravity *= phys[10];
        let mut config = SimConfig::default().with_dt(phys[11] * 0.01);
        if clip {
            config = config.with_command_policy(CommandPolicy::Clip);
        }
        let Ok(sim) = QuadSim::new(p, config) else { return Ok(()) };
        let mut state = QuadState {
            position: Vector3::new(st[0], st[1], st[2]),
            velocity: Vector3::new(st[3], st[4], st[5]),
            attitude: UnitQuaternion::new_unchecked(Quaternion::new(st[6], st[7] - 1.0, st[8] - 1.0, st[9] - 1.0)),
            body_rates: Vector3::new(st[10] - 1.0, st[11] - 1.0, st[12] - 1.0),
            rotor_speeds: [st[13], st[14], st[15], st[16]].map(|v| v * p.omega_max),
        };
        let mut pid = CascadePid::for_params(&p).ok();
        let target = Vector3::new(1.0, -1.0, 2.0);
        for _ in 0..steps {
            let command = match (&mut pid, use_pid) {
                (Some(pid), true) => pid.position_control(&state, &target, 0.0, sim.dt()),
                _ => [cmd[0], cmd[1], cmd[2], cmd[3]].map(|c| c * p.omega_max),
            };
            let before = bits(&state);
            if sim.step(&mut state, &command).is_ok() {
                prop_assert!(state.is_finite());
                prop_assert!((state.attitude.quaternion().norm() - 1.0).abs() < 1e-9);
                prop_assert!(state.body_rates.norm() <= sim.config().max_body_rate);
            } else {
                prop_assert_eq!(bits(&state), before);
                break;
            }
        }
    }
}

mod env_configs {
    use kestrel_core::Env;
    use kestrel_quad::{CrazyflieHoverEnv, HoverConfig, QuadTargetConfig, QuadTargetEnv};
    use proptest::prelude::*;

    fn value(typical: f64) -> impl Strategy<Value = f64> {
        prop_oneof![1 => any::<f64>(), 3 => (0.0f64..2.0).prop_map(move |f| typical * f)]
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(64))]

        /// Arbitrary config values build an env or give a typed error; a built env
        /// resets and steps (or reports an error) without panicking.
        #[test]
        fn arbitrary_env_configs_never_panic(v in proptest::collection::vec(value(1.0), 10), repeat in 0usize..5) {
            let mut c = QuadTargetConfig::default();
            c.dt = 0.01 * v[0];
            c.action_repeat = repeat;
            c.episode_seconds = v[1];
            c.start_position_noise = v[2];
            c.start_attitude_noise = v[3];
            c.success_window = 3.0 * v[4];
            c.crash_tilt = v[5];
            if let Ok(mut env) = QuadTargetEnv::new(c) {
                env.reset(Some(1)).unwrap();
                for _ in 0..5 {
                    match env.step(&vec![0.0; 4]) {
                        Ok(s) if !s.done() => prop_assert!(s.reward.is_finite()),
                        _ => break,
                    }
                }
            }
            let mut h = HoverConfig::default();
            h.dt = 0.01 * v[6];
            h.init_position = v[7];
            h.init_rates = v[8];
            h.episode_seconds = v[9];
            if let Ok(mut env) = CrazyflieHoverEnv::new(h) {
                env.reset(Some(1)).unwrap();
                for _ in 0..5 {
                    match env.step(&vec![0.0; 4]) {
                        Ok(s) if !s.done() => prop_assert!(s.reward.is_finite()),
                        _ => break,
                    }
                }
            }
        }
    }
}

mod interfaces {
    use kestrel_quad::{
        AttitudeInterface, CommandPolicy, InterfaceConfig, QuadParams, QuadState, VelocityInterface,
    };
    use nalgebra::{UnitQuaternion, Vector3};
    use proptest::prelude::*;

    fn action() -> impl Strategy<Value = f64> {
        prop_oneof![1 => any::<f64>(), 6 => -1.0f64..=1.0, 1 => -3.0f64..3.0]
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(64))]

        /// Any action sequence through either interface, from a random attitude, gives a
        /// finite state or a typed error that leaves the state alone.
        #[test]
        fn interfaces_give_finite_states_or_errors(
            crazyflie in any::<bool>(),
            velocity in any::<bool>(),
            clip in any::<bool>(),
            euler in proptest::array::uniform3(-3.0f64..3.0),
            actions in proptest::collection::vec(proptest::array::uniform4(action()), 1..20),
        ) {
            let mut config = InterfaceConfig::default();
            config.params = if crazyflie { QuadParams::crazyflie2() } else { QuadParams::seed_quadcopter() };
            if clip {
                config.action_policy = CommandPolicy::Clip;
            }
            let mut state = QuadState {
                attitude: UnitQuaternion::from_euler_angles(euler[0], euler[1], euler[2]),
                ..QuadState::hovering(Vector3::new(0.0, 0.0, 50.0), &config.params)
            };
            let mut att = AttitudeInterface::new(&config).unwrap();
            let mut vel = VelocityInterface::new(&config).unwrap();
            for a in actions {
                let before = state;
                let r = if velocity { vel.apply(&mut state, a) } else { att.apply(&mut state, a) };
                if r.is_ok() {
                    prop_assert!(state.is_finite());
                } else {
                    let valid = a.iter().all(|v| v.is_finite() && (clip || v.abs() <= 1.0));
                    // Invalid actions are rejected before any physics step.
                    if !valid {
                        prop_assert_eq!(state, before);
                    }
                    prop_assert!(state.is_finite());
                    break;
                }
            }
        }
    }
}
