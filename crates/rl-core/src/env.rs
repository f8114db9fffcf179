//! The [`Env`] trait, with gymnasium semantics, and what a step returns.

use crate::error::Result;
use crate::space::Space;

/// Extra information returned by `reset` and `step`: a small list of named numbers.
///
/// Keys are `&'static str`, so an empty `Info` costs nothing and a filled one allocates
/// once. Flags are stored as `0.0` / `1.0`.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Info {
    entries: Vec<(&'static str, f64)>,
}

impl Info {
    /// The key under which an episode's success flag is reported.
    pub const SUCCESS: &'static str = "success";

    /// The key under which an env reports how far toward its goal the agent has got (for
    /// example metres of crow-fly distance); training logs it per episode
    /// ([`crate::harness::EpisodeRecord::progress`]).
    pub const PROGRESS: &'static str = "progress";

    /// An empty info.
    pub const fn new() -> Self {
        Self {
            entries: Vec::new(),
        }
    }

    /// Sets `key` to `value`, replacing an earlier value.
    pub fn insert(&mut self, key: &'static str, value: f64) {
        match self.entries.iter_mut().find(|(k, _)| *k == key) {
            Some(e) => e.1 = value,
            None => self.entries.push((key, value)),
        }
    }

    /// Sets a boolean flag.
    pub fn insert_flag(&mut self, key: &'static str, flag: bool) {
        self.insert(key, if flag { 1.0 } else { 0.0 });
    }

    /// Builder form of [`insert`](Self::insert).
    #[must_use]
    pub fn with(mut self, key: &'static str, value: f64) -> Self {
        self.insert(key, value);
        self
    }

    /// The value under `key`.
    pub fn get(&self, key: &str) -> Option<f64> {
        self.entries.iter().find(|(k, _)| *k == key).map(|e| e.1)
    }

    /// The flag under `key` (any non-zero value is true).
    pub fn flag(&self, key: &str) -> Option<bool> {
        self.get(key).map(|v| v != 0.0)
    }

    /// The success flag, if the env reports one.
    pub fn success(&self) -> Option<bool> {
        self.flag(Self::SUCCESS)
    }

    /// All entries, in insertion order.
    pub fn iter(&self) -> impl Iterator<Item = (&'static str, f64)> + '_ {
        self.entries.iter().copied()
    }

    /// True if there are no entries.
    pub fn is_empty(&self) -> bool {
        self.entries.is_empty()
    }
}

/// The result of one [`Env::step`].
///
/// `terminated` means the episode reached a terminal state of the MDP (a crash, the
/// goal): the value of the next state is zero. `truncated` means it was cut short
/// from outside (a time limit): the next state still has a value, so learners
/// bootstrap from `obs`. Bootstrapping uses `terminated` only.
#[derive(Debug, Clone, PartialEq)]
pub struct Step<O> {
    /// The observation after the action.
    pub obs: O,
    /// The reward for the transition.
    pub reward: f64,
    /// The episode reached a terminal state.
    pub terminated: bool,
    /// The episode was cut short (time limit) without reaching a terminal state.
    pub truncated: bool,
    /// Extra information.
    pub info: Info,
}

impl<O> Step<O> {
    /// True if the episode is over, for either reason.
    pub fn done(&self) -> bool {
        self.terminated || self.truncated
    }

    /// Maps the observation, keeping everything else.
    pub fn map_obs<P>(self, f: impl FnOnce(O) -> P) -> Step<P> {
        Step {
            obs: f(self.obs),
            reward: self.reward,
            terminated: self.terminated,
            truncated: self.truncated,
            info: self.info,
        }
    }
}

/// An environment with gymnasium semantics.
///
/// - `reset(Some(seed))` reseeds the env's generator and starts an episode; two resets
///   with the same seed give the same observation. `reset(None)` starts an episode and
///   continues the current random stream.
/// - `step` after a terminated or truncated step, without a reset, is an error
///   ([`EnvError::NeedsReset`](crate::EnvError::NeedsReset)), and so is a malformed action.
///
/// Observations are usually `Vec<f32>` and actions `Vec<f32>` (box) or `usize`
/// (discrete); see [`SpaceValue`](crate::SpaceValue).
pub trait Env {
    /// The observation type.
    type Obs: Clone;
    /// The action type.
    type Action: Clone;

    /// The space observations lie in.
    fn observation_space(&self) -> &Space;

    /// The space actions must lie in.
    fn action_space(&self) -> &Space;

    /// Starts an episode.
    fn reset(&mut self, seed: Option<u64>) -> Result<(Self::Obs, Info)>;

    /// Applies one action.
    fn step(&mut self, action: &Self::Action) -> Result<Step<Self::Obs>>;
}

impl<E: Env + ?Sized> Env for Box<E> {
    type Obs = E::Obs;
    type Action = E::Action;

    fn observation_space(&self) -> &Space {
        (**self).observation_space()
    }

    fn action_space(&self) -> &Space {
        (**self).action_space()
    }

    fn reset(&mut self, seed: Option<u64>) -> Result<(Self::Obs, Info)> {
        (**self).reset(seed)
    }

    fn step(&mut self, action: &Self::Action) -> Result<Step<Self::Obs>> {
        (**self).step(action)
    }
}

/// A boxed env with continuous (box) actions.
pub type DynContinuousEnv = Box<dyn Env<Obs = Vec<f32>, Action = Vec<f32>> + Send>;

/// A boxed env with discrete actions.
pub type DynDiscreteEnv = Box<dyn Env<Obs = Vec<f32>, Action = usize> + Send>;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn info_insert_replaces() {
        let mut i = Info::new().with("a", 1.0);
        i.insert("a", 2.0);
        i.insert_flag(Info::SUCCESS, true);
        assert_eq!(i.get("a"), Some(2.0));
        assert_eq!(i.success(), Some(true));
        assert_eq!(i.iter().count(), 2);
        assert_eq!(i.get("b"), None);
    }
}
