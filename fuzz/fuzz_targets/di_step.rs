//! Arbitrary states, commands, dt, world geometry and env configs through
//! `kestrel_di::checked_step`, the swept checks of `World::check_arc`, and
//! `KinoEnv::{new, reset, step}`: every call gives either a finite result or a typed
//! error, never a panic or a silent NaN.
#![no_main]

use kestrel_core::Env;
use kestrel_di::{
    Aabb, Continuous, GoalSpec, KinoEnv, Obstacle, Scenario, Sphere, StartSpec, State, World,
    checked_step,
};
use libfuzzer_sys::fuzz_target;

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

    /// Either a raw f64 (any bit pattern) or a value near `typical`, so that the fuzzer
    /// reaches valid configurations as well as broken ones.
    fn value(&mut self, typical: f64) -> f64 {
        let mode = self.byte();
        let x = self.f64();
        match mode % 4 {
            0 => x,
            _ if x.is_finite() => typical * (1.0 + (x % 1.0)),
            _ => typical,
        }
    }

    fn vec3(&mut self, typical: f64) -> [f64; 3] {
        [
            self.value(typical),
            self.value(typical),
            self.value(typical),
        ]
    }
}

fuzz_target!(|data: &[u8]| {
    let mut b = Bytes(data);

    // The physics step: finite next state or a typed error.
    let s = State::new(b.vec3(5.0), b.vec3(1.0));
    let a = b.vec3(1.0);
    let dt = b.value(0.1);
    if let Ok(next) = checked_step(&s, &a, dt) {
        assert!(
            next.is_finite(),
            "checked_step returned a non-finite state {next:?}"
        );
    }

    // The swept validity check on arbitrary geometry: never panics, and a step that
    // starts inside an obstacle or outside the workspace is never valid.
    let ws = Aabb {
        min: b.vec3(0.0),
        max: b.vec3(10.0),
    };
    let obstacles = vec![
        Obstacle::Box(Aabb {
            min: b.vec3(3.0),
            max: b.vec3(5.0),
        }),
        Obstacle::Sphere(Sphere {
            center: b.vec3(5.0),
            radius: b.value(1.0),
        }),
    ];
    if let Ok(world) = World::new(ws, b.value(2.0), obstacles) {
        let arc = s.arc(a, dt);
        let verdict = world.check_arc(&arc);
        if world.check_state(&s).is_err() {
            assert!(
                verdict.is_err(),
                "an invalid start state passed the step check: {arc:?}"
            );
        }
    }

    // An env from a perturbed scenario config: construction, reset and steps give
    // finite observations and rewards or typed errors.
    let scenario = Scenario::ALL[usize::from(b.byte() % 4)];
    let Ok(mut cfg) = scenario.config::<3>() else {
        return;
    };
    let (lo, hi) = (b.vec3(0.0), b.vec3(10.0));
    cfg.workspace = Aabb { min: lo, max: hi };
    cfg.dt = b.value(0.1);
    cfg.max_speed = b.value(2.0);
    cfg.accel = b.value(1.0);
    cfg.goal_radius = b.value(0.5);
    cfg.max_steps = usize::from(b.byte()) + 1;
    cfg.normalize_obs = b.byte() % 2 == 0;
    cfg.relative_targets = b.byte() % 2 == 0;
    match b.byte() % 3 {
        0 => {
            cfg.goal = GoalSpec::Fixed {
                center: b.vec3(9.0),
            }
        }
        1 => {
            cfg.start = StartSpec::Fixed {
                state: State::new(b.vec3(1.0), b.vec3(0.5)),
            }
        }
        _ => {}
    }
    let Ok(mut env) = KinoEnv::<3, Continuous>::new(cfg) else {
        return;
    };
    let seed = u64::from(b.byte());
    if env.reset(Some(seed)).is_err() {
        return;
    }
    for _ in 0..64 {
        let action = vec![
            b.value(0.5) as f32,
            b.value(0.5) as f32,
            b.value(0.5) as f32,
        ];
        match env.step(&action) {
            Ok(step) => {
                assert!(step.reward.is_finite(), "non-finite reward {}", step.reward);
                assert!(
                    step.obs.iter().all(|x| x.is_finite()),
                    "non-finite obs {:?}",
                    step.obs
                );
                assert!(env.state().is_finite());
                if step.terminated || step.truncated {
                    break;
                }
            }
            Err(_) => {
                if b.0.is_empty() {
                    break;
                }
            }
        }
    }
});
