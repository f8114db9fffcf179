//! Arbitrary parameters, integrator settings, states, rotor commands and PID set points
//! through `QuadSim::new`, `QuadSim::step` and `CascadePid`: every call gives either a
//! finite next state with a unit quaternion or a typed error, never a panic or a NaN.
#![no_main]

use kestrel_quad::{CascadePid, CommandPolicy, Layout, QuadParams, QuadSim, QuadState, SimConfig};
use libfuzzer_sys::fuzz_target;
use nalgebra::{Quaternion, UnitQuaternion, Vector3};

struct Bytes<'a>(&'a [u8]);

impl Bytes<'_> {
    fn f64(&mut self) -> f64 {
        if self.0.len() < 8 {
            return 0.0;
        }
        let (head, tail) = self.0.split_at(8);
        self.0 = tail;
        f64::from_le_bytes(head.try_into().expect("8 bytes"))
    }

    fn byte(&mut self) -> u8 {
        match self.0.split_first() {
            Some((&b, tail)) => {
                self.0 = tail;
                b
            }
            None => 0,
        }
    }

    /// Either a raw f64 (any bit pattern, one time in 16) or a value near `typical`, so
    /// that the fuzzer reaches valid configurations as well as broken ones.
    fn value(&mut self, typical: f64) -> f64 {
        let mode = self.byte();
        let x = self.f64();
        match mode % 16 {
            0 => x,
            _ if x.is_finite() => typical * (1.0 + (x % 1.0)),
            _ => typical,
        }
    }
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

fn check(state: &QuadState) {
    assert!(state.is_finite(), "non-finite state accepted: {state:?}");
    let n = state.attitude.quaternion().norm();
    assert!((n - 1.0).abs() < 1e-9, "quaternion norm {n}");
}

fuzz_target!(|data: &[u8]| {
    let mut b = Bytes(data);
    let base = if b.byte() % 2 == 0 {
        QuadParams::seed_quadcopter()
    } else {
        QuadParams::crazyflie2()
    };
    let mut params = base;
    params.mass = b.value(base.mass);
    params.inertia = [
        b.value(base.inertia[0]),
        b.value(base.inertia[1]),
        b.value(base.inertia[2]),
    ];
    params.arm_length = b.value(base.arm_length);
    params.layout = if b.byte() % 2 == 0 {
        Layout::Plus
    } else {
        Layout::X
    };
    params.k_t = b.value(base.k_t);
    params.k_d = b.value(base.k_d);
    params.translational_drag = b.value(0.1);
    params.omega_min = if b.byte() % 2 == 0 {
        0.0
    } else {
        b.value(10.0)
    };
    params.omega_max = b.value(base.omega_max);
    params.motor_tau = if b.byte() % 2 == 0 {
        None
    } else {
        Some(b.value(0.03))
    };
    params.gravity = b.value(9.81);
    let mut config = SimConfig::default()
        .with_dt(b.value(0.01))
        .with_max_body_rate(b.value(100.0));
    if b.byte() % 2 == 1 {
        config = config.with_command_policy(CommandPolicy::Clip);
    }
    let Ok(sim) = QuadSim::new(params, config) else {
        return;
    };
    let mut state = QuadState {
        position: Vector3::new(b.value(1.0), b.value(1.0), b.value(1.0)),
        velocity: Vector3::new(b.value(1.0), b.value(1.0), b.value(1.0)),
        attitude: UnitQuaternion::new_unchecked(Quaternion::new(
            b.value(1.0),
            b.value(0.1),
            b.value(0.1),
            b.value(0.1),
        )),
        body_rates: Vector3::new(b.value(1.0), b.value(1.0), b.value(1.0)),
        rotor_speeds: [0.0; 4].map(|_| b.value(params.omega_max * 0.5)),
    };
    let use_pid = b.byte() % 2 == 0;
    let mut pid = CascadePid::for_params(&params).ok();
    let target = Vector3::new(b.value(1.0), b.value(1.0), b.value(1.0));
    let steps = 1 + b.byte() % 32;
    for _ in 0..steps {
        let cmd = match (&mut pid, use_pid) {
            (Some(pid), true) => pid.position_control(&state, &target, 0.0, sim.dt()),
            _ => [
                b.value(params.omega_max * 0.5),
                b.value(params.omega_max * 0.5),
                b.value(params.omega_max * 0.5),
                b.value(params.omega_max * 0.5),
            ],
        };
        let before = state;
        match sim.step(&mut state, &cmd) {
            Ok(()) => check(&state),
            Err(_) => {
                assert_eq!(
                    bits(&state),
                    bits(&before),
                    "a failed step changed the state"
                );
                return;
            }
        }
    }
});
