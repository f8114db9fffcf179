//! The Python-free core of the bindings: one env behind a uniform interface
//! ([`EnvCore`]), and `n` of them with gymnasium 1.x next-step autoreset ([`VecCore`]).
//! Everything here is plain Rust, tested with `cargo test`.

use std::panic::{AssertUnwindSafe, catch_unwind};

use kestrel_core::{Env, EnvError, Info, Space, Step};
use rayon::prelude::*;

use crate::registry::{self, Inner};

/// An action handed over from Python, before validation.
#[derive(Debug, Clone, Copy)]
pub enum Action<'a> {
    /// A box action, flattened.
    Box(&'a [f32]),
    /// A discrete action (signed, so that a negative index is reported, not wrapped).
    Discrete(i64),
}

/// One registered env.
pub struct EnvCore {
    name: String,
    inner: Inner,
    observation_space: Space,
    action_space: Space,
    /// Reused for box actions, so that a step does not allocate for its action.
    action_buf: Vec<f32>,
    /// Set after an env panicked: the env's state is unknown until the next reset.
    poisoned: bool,
}

impl std::fmt::Debug for EnvCore {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("EnvCore")
            .field("name", &self.name)
            .field("observation_space", &self.observation_space)
            .field("action_space", &self.action_space)
            .finish()
    }
}

/// Runs `f`, turning a panic inside an env into an error, so that Python sees an
/// exception rather than an abort or a `PanicException`.
fn guarded<T>(poisoned: &mut bool, f: impl FnOnce() -> Result<T, EnvError>) -> Result<T, EnvError> {
    match catch_unwind(AssertUnwindSafe(f)) {
        Ok(r) => r,
        Err(payload) => {
            *poisoned = true;
            let msg = payload
                .downcast_ref::<&str>()
                .map(|s| (*s).to_string())
                .or_else(|| payload.downcast_ref::<String>().cloned())
                .unwrap_or_else(|| "unknown panic".into());
            Err(EnvError::Diverged(format!(
                "the env panicked ({msg}); call reset"
            )))
        }
    }
}

impl EnvCore {
    /// Builds the env registered as `name`.
    pub fn new(name: &str) -> Result<Self, EnvError> {
        let inner = registry::build(name)?;
        let (observation_space, action_space) = match &inner {
            Inner::Pendulum(e) => (e.observation_space().clone(), e.action_space().clone()),
            Inner::CartPole(e) => (e.observation_space().clone(), e.action_space().clone()),
            Inner::MountainCar(e) => (e.observation_space().clone(), e.action_space().clone()),
            Inner::Continuous(e) => (e.observation_space().clone(), e.action_space().clone()),
            Inner::Discrete(e) => (e.observation_space().clone(), e.action_space().clone()),
        };
        let n = action_space.flat_dim();
        Ok(Self {
            name: name.to_string(),
            inner,
            observation_space,
            action_space,
            action_buf: Vec::with_capacity(n),
            poisoned: false,
        })
    }

    /// The registered name.
    pub fn name(&self) -> &str {
        &self.name
    }

    /// The observation space.
    pub fn observation_space(&self) -> &Space {
        &self.observation_space
    }

    /// The action space.
    pub fn action_space(&self) -> &Space {
        &self.action_space
    }

    /// True if actions are discrete indices.
    pub fn is_discrete(&self) -> bool {
        matches!(self.action_space, Space::Discrete(_))
    }

    /// Starts an episode (`seed`: reseed the env's generator first).
    pub fn reset(&mut self, seed: Option<u64>) -> Result<(Vec<f32>, Info), EnvError> {
        let inner = &mut self.inner;
        let r = guarded(&mut self.poisoned, || match inner {
            Inner::Pendulum(e) => e.reset(seed),
            Inner::CartPole(e) => e.reset(seed),
            Inner::MountainCar(e) => e.reset(seed),
            Inner::Continuous(e) => e.reset(seed),
            Inner::Discrete(e) => e.reset(seed),
        });
        if r.is_ok() {
            self.poisoned = false;
        }
        r
    }

    /// Checks an action against the action space's shape, finiteness and (discrete)
    /// range. Box bounds are left to the env: some clip, as gymnasium does, others reject.
    pub fn validate(&self, action: Action<'_>) -> Result<(), EnvError> {
        match (action, &self.action_space) {
            (Action::Discrete(a), Space::Discrete(n)) => {
                if a < 0 || a as u64 >= *n as u64 {
                    return Err(EnvError::Invalid(format!(
                        "discrete action {a} is out of range 0..{n}"
                    )));
                }
                Ok(())
            }
            (Action::Box(a), space @ (Space::Box(_) | Space::Tuple(_))) => {
                let expected = space.flat_dim();
                if a.len() != expected {
                    return Err(EnvError::ActionShape {
                        expected,
                        got: a.len(),
                    });
                }
                if let Some((index, v)) = a.iter().enumerate().find(|(_, v)| !v.is_finite()) {
                    return Err(EnvError::NonFiniteAction {
                        index,
                        value: f64::from(*v),
                    });
                }
                Ok(())
            }
            (Action::Discrete(a), _) => Err(EnvError::Invalid(format!(
                "env {} has box actions, got the integer {a}",
                self.name
            ))),
            (Action::Box(_), _) => Err(EnvError::Invalid(format!(
                "env {} has discrete actions, got an array",
                self.name
            ))),
        }
    }

    /// Validates and applies one action.
    pub fn step(&mut self, action: Action<'_>) -> Result<Step<Vec<f32>>, EnvError> {
        self.validate(action)?;
        if self.poisoned {
            return Err(EnvError::NeedsReset);
        }
        if let Action::Box(a) = action {
            self.action_buf.clear();
            self.action_buf.extend_from_slice(a);
        }
        let (inner, buf) = (&mut self.inner, &self.action_buf);
        guarded(&mut self.poisoned, || match (inner, action) {
            (Inner::Pendulum(e), _) => e.step(buf),
            (Inner::MountainCar(e), _) => e.step(buf),
            (Inner::Continuous(e), _) => e.step(buf),
            (Inner::CartPole(e), Action::Discrete(a)) => e.step(&(a as usize)),
            (Inner::Discrete(e), Action::Discrete(a)) => e.step(&(a as usize)),
            // validate() has matched the action's kind to the space's.
            (Inner::CartPole(_) | Inner::Discrete(_), Action::Box(_)) => {
                Err(EnvError::Invalid("a box action for a discrete env".into()))
            }
        })
    }

    /// The physical state of a classic-control env (`pendulum`: `[θ, θ̇]`, `cartpole`:
    /// `[x, ẋ, θ, θ̇]`, `mountain-car-continuous`: `[position, velocity]`).
    pub fn state(&self) -> Result<Vec<f64>, EnvError> {
        match &self.inner {
            Inner::Pendulum(e) => Ok(e.inner().state().to_vec()),
            Inner::CartPole(e) => Ok(e.inner().state().to_vec()),
            Inner::MountainCar(e) => Ok(e.inner().state().iter().map(|&v| v.into()).collect()),
            _ => Err(self.no_state()),
        }
    }

    /// Sets the physical state of a classic-control env (see [`state`](Self::state)) and
    /// continues the episode from it; the time limit's step count is kept.
    pub fn set_state(&mut self, state: &[f64]) -> Result<(), EnvError> {
        if let Some((i, v)) = state.iter().enumerate().find(|(_, v)| !v.is_finite()) {
            return Err(EnvError::Invalid(format!(
                "state element {i} is not finite ({v})"
            )));
        }
        let want = match &self.inner {
            Inner::Pendulum(_) => 2,
            Inner::CartPole(_) => 4,
            Inner::MountainCar(_) => 2,
            _ => return Err(self.no_state()),
        };
        if state.len() != want {
            return Err(EnvError::Invalid(format!(
                "env {} has a state of {want} elements, got {}",
                self.name,
                state.len()
            )));
        }
        match &mut self.inner {
            Inner::Pendulum(e) => e.inner_mut().set_state([state[0], state[1]]),
            Inner::CartPole(e) => e
                .inner_mut()
                .set_state([state[0], state[1], state[2], state[3]]),
            Inner::MountainCar(e) => e.inner_mut().set_state([state[0] as f32, state[1] as f32]),
            _ => unreachable!("checked above"),
        }
        self.poisoned = false;
        Ok(())
    }

    fn no_state(&self) -> EnvError {
        EnvError::Invalid(format!(
            "env {} has no state setter (only pendulum, cartpole and mountain-car-continuous do)",
            self.name
        ))
    }
}

/// What [`VecCore::step`] returns: flat, batched buffers (one allocation each per batch).
#[derive(Debug, Clone, PartialEq)]
pub struct VecStep {
    /// `n × obs_dim` observations, row-major.
    pub obs: Vec<f32>,
    /// Reward per env.
    pub rewards: Vec<f64>,
    /// Terminated flag per env.
    pub terminated: Vec<bool>,
    /// Truncated flag per env.
    pub truncated: Vec<bool>,
    /// Info per env: of the step, or of the reset for an env that was autoreset.
    pub infos: Vec<Info>,
}

/// `n` envs of one name, stepped together with gymnasium 1.x `NEXT_STEP` autoreset: the
/// step after the one that ended an env's episode resets that env (with the seed given for
/// it) and returns its first observation, reward 0, and both flags false; its action is
/// ignored.
#[derive(Debug)]
pub struct VecCore {
    envs: Vec<EnvCore>,
    /// Env `i` ended its episode at the last step and is reset at the next.
    autoreset: Vec<bool>,
    obs_dim: usize,
    parallel: bool,
}

impl VecCore {
    /// `n ≥ 1` envs registered as `name`, stepped on rayon's pool if `parallel`.
    pub fn new(name: &str, n: usize, parallel: bool) -> Result<Self, EnvError> {
        if n == 0 {
            return Err(EnvError::Config(
                "a vector env needs at least one env".into(),
            ));
        }
        let envs = (0..n)
            .map(|_| EnvCore::new(name))
            .collect::<Result<Vec<_>, _>>()?;
        let obs_dim = envs[0].observation_space().flat_dim();
        Ok(Self {
            envs,
            autoreset: vec![false; n],
            obs_dim,
            parallel,
        })
    }

    /// Number of envs.
    pub fn len(&self) -> usize {
        self.envs.len()
    }

    /// Always false (a vector env has at least one env).
    pub fn is_empty(&self) -> bool {
        self.envs.is_empty()
    }

    /// The first env (for its spaces and name).
    pub fn first(&self) -> &EnvCore {
        &self.envs[0]
    }

    /// Which envs will be reset at the next step.
    pub fn autoreset(&self) -> &[bool] {
        &self.autoreset
    }

    /// Length of one flat observation.
    pub fn obs_dim(&self) -> usize {
        self.obs_dim
    }

    fn check_len(&self, what: &str, got: usize) -> Result<(), EnvError> {
        if got != self.envs.len() {
            return Err(EnvError::Invalid(format!(
                "{what}: expected one per env ({}), got {got}",
                self.envs.len()
            )));
        }
        Ok(())
    }

    /// Runs `f` on every env with its item of `items`, in parallel if asked; the results
    /// come back in env order.
    fn each<T, R, F>(&mut self, items: Vec<T>, f: F) -> Vec<R>
    where
        T: Send,
        R: Send,
        F: Fn((&mut EnvCore, &mut bool), T) -> R + Sync + Send,
    {
        let envs = self.envs.iter_mut().zip(self.autoreset.iter_mut());
        if self.parallel {
            let envs: Vec<_> = envs.collect();
            envs.into_par_iter()
                .zip(items)
                .map(|(e, t)| f(e, t))
                .collect()
        } else {
            envs.zip(items).map(|(e, t)| f(e, t)).collect()
        }
    }

    /// Resets every env, env `i` with `seeds[i]`, and clears pending autoresets.
    pub fn reset(&mut self, seeds: &[Option<u64>]) -> Result<(Vec<f32>, Vec<Info>), EnvError> {
        self.check_len("seeds", seeds.len())?;
        let results = self.each(seeds.to_vec(), |(env, pending), seed| {
            *pending = false;
            env.reset(seed)
        });
        let d = self.obs_dim;
        let mut obs = vec![0.0f32; self.envs.len() * d];
        let mut infos = Vec::with_capacity(self.envs.len());
        for (i, r) in results.into_iter().enumerate() {
            let (o, info) = r?;
            copy_obs(&mut obs[i * d..(i + 1) * d], &o)?;
            infos.push(info);
        }
        Ok((obs, infos))
    }

    /// Steps every env once: `actions[i]` for env `i`, or, for an env whose episode ended
    /// at the previous step, a reset with `reset_seeds[i]` (`None`: continue its stream).
    /// Every action is validated before any env moves, so a bad action changes nothing.
    pub fn step(
        &mut self,
        actions: &[Action<'_>],
        reset_seeds: &[Option<u64>],
    ) -> Result<VecStep, EnvError> {
        self.check_len("actions", actions.len())?;
        self.check_len("reset seeds", reset_seeds.len())?;
        for (i, (env, a)) in self.envs.iter().zip(actions).enumerate() {
            if !self.autoreset[i] {
                env.validate(*a)
                    .map_err(|e| EnvError::Invalid(format!("env {i}: {e}")))?;
            }
        }
        let items: Vec<_> = actions
            .iter()
            .copied()
            .zip(reset_seeds.iter().copied())
            .collect();
        let results = self.each(
            items,
            |(env, pending), (action, seed)| -> Result<Step<Vec<f32>>, EnvError> {
                if *pending {
                    let (obs, info) = env.reset(seed)?;
                    *pending = false;
                    Ok(Step {
                        obs,
                        reward: 0.0,
                        terminated: false,
                        truncated: false,
                        info,
                    })
                } else {
                    let s = env.step(action)?;
                    *pending = s.done();
                    Ok(s)
                }
            },
        );
        let n = self.envs.len();
        let d = self.obs_dim;
        let mut out = VecStep {
            obs: vec![0.0; n * d],
            rewards: Vec::with_capacity(n),
            terminated: Vec::with_capacity(n),
            truncated: Vec::with_capacity(n),
            infos: Vec::with_capacity(n),
        };
        for (i, r) in results.into_iter().enumerate() {
            let s: Step<Vec<f32>> = r?;
            copy_obs(&mut out.obs[i * d..(i + 1) * d], &s.obs)?;
            out.rewards.push(s.reward);
            out.terminated.push(s.terminated);
            out.truncated.push(s.truncated);
            out.infos.push(s.info);
        }
        Ok(out)
    }

    /// Env `i`, for reading its state in tests.
    pub fn env(&self, i: usize) -> Option<&EnvCore> {
        self.envs.get(i)
    }
}

fn copy_obs(row: &mut [f32], obs: &[f32]) -> Result<(), EnvError> {
    if row.len() != obs.len() {
        return Err(EnvError::Invalid(format!(
            "the env returned an observation of {} elements, its space has {}",
            obs.len(),
            row.len()
        )));
    }
    row.copy_from_slice(obs);
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn run_single(name: &str, seed: u64, actions: &[i64], resets: &[u64]) -> Vec<Vec<f32>> {
        // What env i of a vector env must see: reset(seed), then steps, and a reset with the
        // next of `resets` after each episode end (the reset obs recorded in place of a step).
        let mut env = EnvCore::new(name).unwrap();
        let mut out = vec![env.reset(Some(seed)).unwrap().0];
        let mut next_reset = resets.iter();
        let mut done = false;
        for &a in actions {
            if done {
                out.push(env.reset(Some(*next_reset.next().unwrap())).unwrap().0);
                done = false;
            } else {
                let s = env.step(Action::Discrete(a)).unwrap();
                done = s.done();
                out.push(s.obs);
            }
        }
        out
    }

    #[test]
    #[allow(clippy::needless_range_loop)] // as in the workspace's lints
    fn vector_env_equals_single_envs_with_next_step_autoreset() {
        for parallel in [false, true] {
            let n = 3;
            let mut v = VecCore::new("cartpole", n, parallel).unwrap();
            let seeds: Vec<_> = (0..n as u64).map(|i| Some(10 + i)).collect();
            let (obs, _) = v.reset(&seeds).unwrap();
            let mut traj: Vec<Vec<Vec<f32>>> = (0..n)
                .map(|i| vec![obs[i * 4..i * 4 + 4].to_vec()])
                .collect();
            let actions: Vec<Vec<i64>> = (0..n)
                .map(|i| (0..200).map(|t| ((t * 7 + i * 3) % 5 % 2) as i64).collect())
                .collect();
            let mut resets_used: Vec<Vec<u64>> = vec![Vec::new(); n];
            let mut ends = 0;
            for t in 0..200 {
                let pending = v.autoreset().to_vec();
                let reset_seeds: Vec<_> = (0..n)
                    .map(|i| Some(1000 * (i as u64 + 1) + t as u64))
                    .collect();
                for i in 0..n {
                    if pending[i] {
                        resets_used[i].push(reset_seeds[i].unwrap());
                    }
                }
                let acts: Vec<_> = (0..n).map(|i| Action::Discrete(actions[i][t])).collect();
                let s = v.step(&acts, &reset_seeds).unwrap();
                for i in 0..n {
                    traj[i].push(s.obs[i * 4..i * 4 + 4].to_vec());
                    if pending[i] {
                        // The reset step: reward 0, flags false.
                        assert_eq!(s.rewards[i], 0.0);
                        assert!(!s.terminated[i] && !s.truncated[i]);
                    } else {
                        assert_eq!(s.rewards[i], 1.0);
                    }
                    ends += usize::from(s.terminated[i]);
                }
            }
            // A fixed alternating policy drops the pole in well under 200 steps.
            assert!(ends >= n, "{ends}");
            for i in 0..n {
                let want = run_single("cartpole", 10 + i as u64, &actions[i], &resets_used[i]);
                assert_eq!(traj[i], want, "env {i}, parallel {parallel}");
            }
        }
    }

    #[test]
    fn a_bad_action_moves_no_env() {
        let mut v = VecCore::new("cartpole", 2, false).unwrap();
        v.reset(&[Some(1), Some(2)]).unwrap();
        let before: Vec<_> = (0..2).map(|i| v.env(i).unwrap().state().unwrap()).collect();
        let err = v
            .step(&[Action::Discrete(0), Action::Discrete(2)], &[None, None])
            .unwrap_err();
        assert!(err.to_string().contains("env 1"), "{err}");
        let after: Vec<_> = (0..2).map(|i| v.env(i).unwrap().state().unwrap()).collect();
        assert_eq!(before, after);
    }

    #[test]
    fn actions_are_validated() {
        let mut env = EnvCore::new("pendulum").unwrap();
        env.reset(Some(0)).unwrap();
        assert!(matches!(
            env.step(Action::Box(&[0.0, 1.0])),
            Err(EnvError::ActionShape {
                expected: 1,
                got: 2
            })
        ));
        assert!(matches!(
            env.step(Action::Box(&[f32::NAN])),
            Err(EnvError::NonFiniteAction { index: 0, .. })
        ));
        assert!(env.step(Action::Discrete(0)).is_err());
        // Out-of-range torques are clipped by the env, as gymnasium's Pendulum does.
        assert!(env.step(Action::Box(&[5.0])).is_ok());
        let mut cp = EnvCore::new("cartpole").unwrap();
        cp.reset(Some(0)).unwrap();
        assert!(cp.step(Action::Discrete(-1)).is_err());
        assert!(cp.step(Action::Discrete(2)).is_err());
        assert!(cp.step(Action::Box(&[0.0])).is_err());
        assert!(cp.step(Action::Discrete(1)).is_ok());
    }

    #[test]
    fn state_round_trips_and_drives_the_step() {
        let mut env = EnvCore::new("pendulum").unwrap();
        env.reset(Some(0)).unwrap();
        env.set_state(&[std::f64::consts::PI, 0.0]).unwrap();
        assert_eq!(env.state().unwrap(), vec![std::f64::consts::PI, 0.0]);
        // Hanging straight down at rest with no torque: the cost is π² (angle −π ≡ π).
        let s = env.step(Action::Box(&[0.0])).unwrap();
        assert!(
            (s.reward + std::f64::consts::PI.powi(2)).abs() < 1e-9,
            "{}",
            s.reward
        );
        assert!(env.set_state(&[0.0]).is_err());
        assert!(env.set_state(&[f64::NAN, 0.0]).is_err());
        let mut di = EnvCore::new("di-s1").unwrap();
        assert!(di.state().is_err() && di.set_state(&[0.0]).is_err());
    }
}
