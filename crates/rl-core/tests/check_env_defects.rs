//! `check_env` must catch each defect of a deliberately broken env, one test per defect,
//! and pass the same env without the defect.

use kestrel_core::{
    CheckError, Env, EnvError, Info, KRng, Space, Step, check_env, seed::rng_from_seed,
};
use rand::Rng;

#[derive(Clone, Copy, PartialEq)]
enum Defect {
    None,
    NondeterministicReset,
    ObsOutOfBounds,
    NanObs,
    NanReward,
    AcceptsStepAfterDone,
    AcceptsWrongShape,
    AcceptsNanAction,
    WrongObsLength,
    NondeterministicStep,
}

/// A noisy 1-D point mass: obs [x, v] in [-10, 10]², ends after 5 steps.
struct Broken {
    defect: Defect,
    rng: KRng,
    /// Never reseeded: the source of deliberate nondeterminism.
    wild: KRng,
    x: f64,
    t: usize,
    live: bool,
    obs: Space,
    act: Space,
    resets: u64,
}

impl Broken {
    fn new(defect: Defect) -> Self {
        Self {
            defect,
            rng: rng_from_seed(0),
            wild: rng_from_seed(99),
            x: 0.0,
            t: 0,
            live: false,
            obs: Space::uniform_box(2, -10.0, 10.0).unwrap(),
            act: Space::uniform_box(1, -1.0, 1.0).unwrap(),
            resets: 0,
        }
    }

    fn observe(&mut self) -> Vec<f32> {
        let mut o = vec![self.x as f32, self.t as f32];
        match self.defect {
            Defect::ObsOutOfBounds if self.t == 3 => o[0] = 11.0,
            Defect::NanObs if self.t == 2 => o[1] = f32::NAN,
            Defect::WrongObsLength if self.t == 1 => o.push(0.0),
            _ => {}
        }
        o
    }
}

impl Env for Broken {
    type Obs = Vec<f32>;
    type Action = Vec<f32>;

    fn observation_space(&self) -> &Space {
        &self.obs
    }

    fn action_space(&self) -> &Space {
        &self.act
    }

    fn reset(&mut self, seed: Option<u64>) -> Result<(Vec<f32>, Info), EnvError> {
        if let Some(s) = seed {
            self.rng = rng_from_seed(s);
        }
        self.resets += 1;
        self.x = self.rng.random_range(-1.0..1.0);
        if self.defect == Defect::NondeterministicReset {
            self.x += self.wild.random_range(0.0..0.1);
        }
        self.t = 0;
        self.live = true;
        Ok((self.observe(), Info::new()))
    }

    fn step(&mut self, a: &Vec<f32>) -> Result<Step<Vec<f32>>, EnvError> {
        let skip_live = self.defect == Defect::AcceptsStepAfterDone;
        if !self.live && !skip_live {
            return Err(EnvError::NeedsReset);
        }
        let shape_ok = a.len() == 1 || self.defect == Defect::AcceptsWrongShape;
        if !shape_ok {
            return Err(EnvError::ActionShape {
                expected: 1,
                got: a.len(),
            });
        }
        let value = a.first().copied().unwrap_or(0.0);
        if !value.is_finite() && self.defect != Defect::AcceptsNanAction {
            return Err(EnvError::NonFiniteAction {
                index: 0,
                value: f64::from(value),
            });
        }
        self.t += 1;
        let noise = if self.defect == Defect::NondeterministicStep && self.resets > 3 {
            self.wild.random_range(0.0..0.01)
        } else {
            self.rng.random_range(-0.01..0.01)
        };
        self.x = (self.x + 0.1 * f64::from(value.clamp(-1.0, 1.0)) + noise).clamp(-5.0, 5.0);
        let reward = if self.defect == Defect::NanReward && self.t == 4 {
            f64::NAN
        } else {
            -self.x.abs()
        };
        let terminated = self.t >= 5;
        self.live = !terminated;
        Ok(Step {
            obs: self.observe(),
            reward,
            terminated,
            truncated: false,
            info: Info::new(),
        })
    }
}

fn check(defect: Defect) -> Result<(), CheckError> {
    check_env(&mut Broken::new(defect), 1).map(|_| ())
}

#[test]
fn the_correct_env_passes() {
    let report = check_env(&mut Broken::new(Defect::None), 1).unwrap();
    assert!(report.episodes >= 1 && report.steps >= 5);
}

#[test]
fn nondeterministic_reset_is_caught() {
    assert!(matches!(
        check(Defect::NondeterministicReset),
        Err(CheckError::NondeterministicReset { .. })
    ));
}

#[test]
fn nondeterministic_steps_are_caught() {
    assert!(matches!(
        check(Defect::NondeterministicStep),
        Err(CheckError::NondeterministicStep { .. })
    ));
}

#[test]
fn obs_out_of_bounds_is_caught() {
    let err = check(Defect::ObsOutOfBounds).unwrap_err();
    assert!(
        matches!(
            err,
            CheckError::ObsOutOfSpace {
                source: EnvError::ActionOutOfBounds { index: 0, .. },
                ..
            }
        ),
        "{err}"
    );
}

#[test]
fn wrong_obs_length_is_caught() {
    assert!(matches!(
        check(Defect::WrongObsLength),
        Err(CheckError::ObsOutOfSpace { .. })
    ));
}

#[test]
fn nan_obs_is_caught() {
    let err = check(Defect::NanObs).unwrap_err();
    assert!(matches!(err, CheckError::ObsOutOfSpace { .. }), "{err}");
    assert!(err.to_string().contains("not finite"), "{err}");
}

#[test]
fn nan_reward_is_caught() {
    assert!(matches!(
        check(Defect::NanReward),
        Err(CheckError::NonFiniteReward { step: 3, .. })
    ));
}

#[test]
fn step_after_done_is_caught() {
    assert!(matches!(
        check(Defect::AcceptsStepAfterDone),
        Err(CheckError::StepAfterDone {
            terminated: true,
            ..
        })
    ));
}

#[test]
fn accepting_a_wrong_action_shape_is_caught() {
    assert!(matches!(
        check(Defect::AcceptsWrongShape),
        Err(CheckError::MalformedActionAccepted { .. })
    ));
}

#[test]
fn accepting_a_nan_action_is_caught() {
    assert!(matches!(
        check(Defect::AcceptsNanAction),
        Err(CheckError::MalformedActionAccepted { .. })
    ));
}
