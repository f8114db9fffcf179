//! Exact resume: the parts of a training run's state that are neither network weights nor
//! replay data, in a form whose round trip through a checkpoint is bit-exact.
//!
//! A learner that checkpoints a run saves its networks, optimizer state and replay buffer
//! itself. What is left is shared by every learner and lives here:
//!
//! - [`RngState`]: the exact position of a [`KRng`] (seed, stream, word position);
//! - [`EpisodeCursor`]: where the training env is inside its current episode. Kestrel
//!   learners reset episode `k` with a known seed, so the env is restored by resetting
//!   with that seed and replaying the episode's actions. Every Kestrel env is
//!   deterministic under a seed, and the replayed observation is compared bit for bit
//!   with the saved one, so a nondeterministic env is reported instead of silently
//!   resuming a different run;
//! - [`RunLog`]: the evaluations and finished episodes so far, floats stored as bits.
//!
//! The types serialize with serde (learners store them as JSON in checkpoint metadata);
//! no float goes through a decimal representation.
//!
//! ```
//! use kestrel_core::resume::EpisodeCursor;
//! use kestrel_core::wrappers::TimeLimit;
//! use kestrel_core::{Env, Space, Info, Step, EnvError};
//! # struct Drift { x: f32, o: Space, a: Space }
//! # impl Env for Drift {
//! #     type Obs = Vec<f32>; type Action = Vec<f32>;
//! #     fn observation_space(&self) -> &Space { &self.o }
//! #     fn action_space(&self) -> &Space { &self.a }
//! #     fn reset(&mut self, seed: Option<u64>) -> Result<(Vec<f32>, Info), EnvError> {
//! #         self.x = seed.unwrap_or(0) as f32 * 0.5; Ok((vec![self.x], Info::new()))
//! #     }
//! #     fn step(&mut self, a: &Vec<f32>) -> Result<Step<Vec<f32>>, EnvError> {
//! #         self.x += a[0];
//! #         Ok(Step { obs: vec![self.x], reward: 1.0, terminated: false, truncated: false, info: Info::new() })
//! #     }
//! # }
//! # let make = || Drift { x: 0.0, o: Space::uniform_box(1, -1e9, 1e9).unwrap(), a: Space::uniform_box(1, -1.0, 1.0).unwrap() };
//! let mut env = make();
//! let mut cursor = EpisodeCursor::<Vec<f32>>::new();
//! let (mut obs, _) = env.reset(Some(7))?;
//! for a in [0.5, -0.25, 1.0] {
//!     let s = env.step(&vec![a])?;
//!     cursor.record_step(&vec![a], s.reward);
//!     obs = s.obs;
//! }
//! cursor.set_obs(&obs);
//! let json = serde_json::to_string(&cursor)?;
//!
//! // Later, in a fresh process: a fresh env, brought back to the same point.
//! let back: EpisodeCursor<Vec<f32>> = serde_json::from_str(&json)?;
//! let mut fresh = make();
//! assert_eq!(back.restore(&mut fresh, 7)?, obs);
//! assert_eq!(back.len(), 3);
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```

use rand::SeedableRng;
use serde::{Deserialize, Serialize};
use thiserror::Error;

use crate::env::Env;
use crate::error::EnvError;
use crate::harness::{EarlyStopping, EpisodeRecord, EvalRecord};
use crate::seed::KRng;
use crate::vector::{VecEnv, copy_seed};

/// Why a run could not be restored.
#[derive(Debug, Clone, PartialEq, Error)]
#[non_exhaustive]
pub enum ResumeError {
    /// A saved generator state does not parse.
    #[error("rng state: {0}")]
    Rng(String),
    /// Saved actions do not decode (a corrupt or foreign checkpoint).
    #[error("episode cursor: {0}")]
    Corrupt(String),
    /// Replaying the saved episode did not reproduce the saved observation.
    #[error(
        "replaying episode {episode} ({steps} steps) did not reproduce the saved observation \
         (first difference at element {index}); the env is not deterministic under its seed, \
         or it is not the env of the checkpoint"
    )]
    Diverged {
        /// The episode index that was replayed.
        episode: u64,
        /// Steps replayed.
        steps: u64,
        /// The first differing element (or the shorter length, if the lengths differ).
        index: usize,
    },
    /// The number of saved cursors does not match the number of env copies.
    #[error("the checkpoint has {saved} env cursors but the vector env has {copies} copies")]
    Copies {
        /// Cursors in the checkpoint.
        saved: usize,
        /// Copies in the vector env.
        copies: usize,
    },
    /// The env failed while being brought back.
    #[error("env error while restoring: {0}")]
    Env(#[from] EnvError),
}

// ---------------------------------------------------------------------------------------
// Generators
// ---------------------------------------------------------------------------------------

/// The exact state of a ChaCha8 generator: seed, stream and word position.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct RngState {
    seed: [u8; 32],
    stream: u64,
    /// A `u128`, as a decimal string (JSON numbers cannot hold it).
    word_pos: String,
}

impl RngState {
    /// The state of `rng`.
    pub fn of(rng: &KRng) -> Self {
        Self {
            seed: rng.get_seed(),
            stream: rng.get_stream(),
            word_pos: rng.get_word_pos().to_string(),
        }
    }

    /// A generator at exactly this state.
    pub fn restore(&self) -> Result<KRng, ResumeError> {
        let pos: u128 = self
            .word_pos
            .parse()
            .map_err(|e| ResumeError::Rng(format!("word position {:?}: {e}", self.word_pos)))?;
        let mut r = KRng::from_seed(self.seed);
        r.set_stream(self.stream);
        r.set_word_pos(pos);
        Ok(r)
    }
}

// ---------------------------------------------------------------------------------------
// Actions as exact words
// ---------------------------------------------------------------------------------------

/// An action type that an [`EpisodeCursor`] can store exactly, as `u32` words.
pub trait ExactAction: Clone {
    /// Appends the action's words to `out`.
    fn push_words(&self, out: &mut Vec<u32>);
    /// Reads one action from the front of `words`, advancing it; `None` if malformed.
    fn read_words(words: &mut &[u32]) -> Option<Self>;
}

impl ExactAction for usize {
    fn push_words(&self, out: &mut Vec<u32>) {
        let v = *self as u64;
        out.extend([v as u32, (v >> 32) as u32]);
    }

    fn read_words(words: &mut &[u32]) -> Option<Self> {
        let (&[lo, hi], rest) = words.split_first_chunk::<2>()?;
        *words = rest;
        usize::try_from(u64::from(lo) | (u64::from(hi) << 32)).ok()
    }
}

impl ExactAction for Vec<f32> {
    fn push_words(&self, out: &mut Vec<u32>) {
        out.push(u32::try_from(self.len()).unwrap_or(u32::MAX));
        out.extend(self.iter().map(|v| v.to_bits()));
    }

    fn read_words(words: &mut &[u32]) -> Option<Self> {
        let (&n, rest) = words.split_first()?;
        let n = n as usize;
        if rest.len() < n {
            return None;
        }
        let (a, rest) = rest.split_at(n);
        *words = rest;
        Some(a.iter().map(|&b| f32::from_bits(b)).collect())
    }
}

// ---------------------------------------------------------------------------------------
// The current episode
// ---------------------------------------------------------------------------------------

/// Where the training env is inside its current episode: the episode index, the return
/// and length so far, every action taken since the reset, and (at checkpoint time) the
/// current observation.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct EpisodeCursor<A> {
    episode: u64,
    ret_bits: u64,
    len: u64,
    action_words: Vec<u32>,
    obs_bits: Vec<u32>,
    #[serde(skip)]
    _action: std::marker::PhantomData<A>,
}

impl<A> Default for EpisodeCursor<A> {
    fn default() -> Self {
        Self {
            episode: 0,
            ret_bits: 0f64.to_bits(),
            len: 0,
            action_words: Vec::new(),
            obs_bits: Vec::new(),
            _action: std::marker::PhantomData,
        }
    }
}

impl<A: ExactAction> EpisodeCursor<A> {
    /// The cursor of episode 0, before its first step.
    pub fn new() -> Self {
        Self::default()
    }

    /// The index of the current episode (0-based).
    pub fn episode(&self) -> u64 {
        self.episode
    }

    /// The undiscounted return so far.
    pub fn ret(&self) -> f64 {
        f64::from_bits(self.ret_bits)
    }

    /// Steps taken in the current episode.
    pub fn len(&self) -> u64 {
        self.len
    }

    /// True before the episode's first step.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// Records one step of the current episode.
    pub fn record_step(&mut self, action: &A, reward: f64) {
        action.push_words(&mut self.action_words);
        self.ret_bits = (self.ret() + reward).to_bits();
        self.len += 1;
    }

    /// Ends the current episode and moves to the next; returns the finished episode's
    /// return and length.
    pub fn end_episode(&mut self) -> (f64, u64) {
        let out = (self.ret(), self.len);
        self.episode += 1;
        self.ret_bits = 0f64.to_bits();
        self.len = 0;
        self.action_words.clear();
        self.obs_bits.clear();
        out
    }

    /// Stores the current observation, to be checked on restore. Call it just before
    /// serializing the cursor.
    pub fn set_obs(&mut self, obs: &[f32]) {
        self.obs_bits.clear();
        self.obs_bits.extend(obs.iter().map(|v| v.to_bits()));
    }

    /// The actions of the current episode, in order.
    pub fn actions(&self) -> Result<Vec<A>, ResumeError> {
        let mut words = self.action_words.as_slice();
        let mut out = Vec::with_capacity(self.len as usize);
        for i in 0..self.len {
            let a = A::read_words(&mut words).ok_or_else(|| {
                ResumeError::Corrupt(format!("action {i} of {} does not decode", self.len))
            })?;
            out.push(a);
        }
        if !words.is_empty() {
            return Err(ResumeError::Corrupt(format!(
                "{} words left over after {} actions",
                words.len(),
                self.len
            )));
        }
        Ok(out)
    }

    /// Brings `env` to this cursor's point: resets it with `seed` (the seed of the current
    /// episode), replays the actions, and checks the observation against the one stored by
    /// [`set_obs`](Self::set_obs) (if any). Returns the current observation.
    pub fn restore<E>(&self, env: &mut E, seed: u64) -> Result<Vec<f32>, ResumeError>
    where
        E: Env<Obs = Vec<f32>, Action = A> + ?Sized,
    {
        let (mut obs, _) = env.reset(Some(seed))?;
        for a in self.actions()? {
            obs = env.step(&a)?.obs;
        }
        self.check_obs(&obs)?;
        Ok(obs)
    }

    fn check_obs(&self, obs: &[f32]) -> Result<(), ResumeError> {
        if self.obs_bits.is_empty() {
            return Ok(());
        }
        let first_diff = obs
            .iter()
            .zip(&self.obs_bits)
            .position(|(a, &b)| a.to_bits() != b)
            .or((obs.len() != self.obs_bits.len()).then(|| obs.len().min(self.obs_bits.len())));
        match first_diff {
            None => Ok(()),
            Some(index) => Err(ResumeError::Diverged {
                episode: self.episode,
                steps: self.len,
                index,
            }),
        }
    }
}

// ---------------------------------------------------------------------------------------
// Vector envs
// ---------------------------------------------------------------------------------------

impl<E> VecEnv<E>
where
    E: Env<Obs = Vec<f32>> + Send,
    E::Action: ExactAction + Sync,
{
    /// Brings every copy back to its cursor's point, for a vector env in
    /// [seeded-episode mode](VecEnv::seed_every_episode) that was reset with `seed`: copy
    /// `i` is reset with the seed of its episode `cursors[i].episode()` and replays its
    /// actions. Later auto-resets continue the same seed sequence. Returns the current
    /// observations.
    pub fn restore_episodes(
        &mut self,
        seed: u64,
        cursors: &[EpisodeCursor<E::Action>],
    ) -> Result<Vec<Vec<f32>>, ResumeError> {
        if cursors.len() != self.len() {
            return Err(ResumeError::Copies {
                saved: cursors.len(),
                copies: self.len(),
            });
        }
        self.seeded = Some(seed);
        let mut out = Vec::with_capacity(cursors.len());
        for (i, c) in cursors.iter().enumerate() {
            self.episodes[i] = c.episode();
            let s = copy_seed(seed, i).wrapping_add(c.episode());
            out.push(c.restore(&mut self.envs[i], s)?);
        }
        Ok(out)
    }
}

// ---------------------------------------------------------------------------------------
// Logs
// ---------------------------------------------------------------------------------------

#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
struct EvalRow {
    step: u64,
    mean: u64,
    std: u64,
    len: u64,
    success: Option<u64>,
    returns: Vec<u64>,
}

#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
struct EpisodeRow {
    step: u64,
    episode: u64,
    ret: u64,
    length: u64,
    success: Option<bool>,
    wall_time: u64,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    progress: Option<u64>,
}

/// The evaluations and finished training episodes of a run, stored exactly (floats as
/// bits), for [`TrainReport`](crate::TrainReport)s that are identical after a resume.
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct RunLog {
    evals: Vec<EvalRow>,
    episodes: Vec<EpisodeRow>,
}

impl RunLog {
    /// An empty log.
    pub fn new() -> Self {
        Self::default()
    }

    /// Appends an evaluation.
    pub fn push_eval(&mut self, r: &EvalRecord) {
        self.evals.push(EvalRow {
            step: r.step,
            mean: r.mean_return.to_bits(),
            std: r.std_return.to_bits(),
            len: r.mean_length.to_bits(),
            success: r.success_rate.map(f64::to_bits),
            returns: r.returns.iter().map(|v| v.to_bits()).collect(),
        });
    }

    /// Appends a finished episode.
    pub fn push_episode(&mut self, r: &EpisodeRecord) {
        self.episodes.push(EpisodeRow {
            step: r.step,
            episode: r.episode,
            ret: r.ret.to_bits(),
            length: r.length,
            success: r.success,
            wall_time: r.wall_time.to_bits(),
            progress: r.progress.map(f64::to_bits),
        });
    }

    /// Every evaluation, in order.
    pub fn evals(&self) -> Vec<EvalRecord> {
        self.evals
            .iter()
            .map(|e| EvalRecord {
                step: e.step,
                mean_return: f64::from_bits(e.mean),
                std_return: f64::from_bits(e.std),
                mean_length: f64::from_bits(e.len),
                success_rate: e.success.map(f64::from_bits),
                returns: e.returns.iter().map(|&b| f64::from_bits(b)).collect(),
            })
            .collect()
    }

    /// Every finished episode, in order.
    pub fn episodes(&self) -> Vec<EpisodeRecord> {
        self.episodes
            .iter()
            .map(|e| EpisodeRecord {
                step: e.step,
                episode: e.episode,
                ret: f64::from_bits(e.ret),
                length: e.length,
                success: e.success,
                wall_time: f64::from_bits(e.wall_time),
                progress: e.progress.map(f64::from_bits),
            })
            .collect()
    }

    /// The best mean return of the evaluations so far, if any.
    pub fn best_eval_return(&self) -> Option<f64> {
        self.evals
            .iter()
            .map(|e| f64::from_bits(e.mean))
            .reduce(f64::max)
    }

    /// Number of evaluations.
    pub fn eval_count(&self) -> usize {
        self.evals.len()
    }

    /// Number of finished episodes.
    pub fn episode_count(&self) -> usize {
        self.episodes.len()
    }

    /// Feeds every evaluation to `early`, bringing a fresh [`EarlyStopping`] to the state
    /// it had when the log was saved.
    pub fn replay_into(&self, early: &mut EarlyStopping) {
        use crate::harness::Callback;
        for e in self.evals() {
            early.on_eval(&e);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::seed::SeedStream;
    use crate::vector::Execution;
    use crate::wrappers::TimeLimit;
    use crate::wrappers::testenv::Counter;
    use rand::Rng;

    #[test]
    fn rng_state_round_trips_mid_stream() {
        let mut r = SeedStream::new(3).rng("x");
        for _ in 0..37 {
            r.random::<u32>();
        }
        let s: RngState =
            serde_json::from_str(&serde_json::to_string(&RngState::of(&r)).unwrap()).unwrap();
        let mut back = s.restore().unwrap();
        for _ in 0..100 {
            assert_eq!(r.random::<u64>(), back.random::<u64>());
        }
        let bad = RngState {
            word_pos: "x".into(),
            ..s
        };
        assert!(matches!(bad.restore(), Err(ResumeError::Rng(_))));
    }

    #[test]
    fn actions_round_trip_exactly() {
        let mut c = EpisodeCursor::<Vec<f32>>::new();
        let acts = [vec![0.1, -0.0, f32::MIN_POSITIVE], vec![], vec![1e-40]];
        for a in &acts {
            c.record_step(a, 0.1);
        }
        let back: EpisodeCursor<Vec<f32>> =
            serde_json::from_str(&serde_json::to_string(&c).unwrap()).unwrap();
        let got = back.actions().unwrap();
        for (g, a) in got.iter().zip(&acts) {
            let gb: Vec<u32> = g.iter().map(|v| v.to_bits()).collect();
            let ab: Vec<u32> = a.iter().map(|v| v.to_bits()).collect();
            assert_eq!(gb, ab);
        }
        // 0.1 + 0.1 + 0.1 in f64, exactly as summed.
        assert_eq!(back.ret().to_bits(), (0.1f64 + 0.1 + 0.1).to_bits());

        let mut d = EpisodeCursor::<usize>::new();
        for a in [0usize, 5, usize::MAX >> 1] {
            d.record_step(&a, -1.0);
        }
        assert_eq!(d.actions().unwrap(), vec![0, 5, usize::MAX >> 1]);
    }

    #[test]
    fn corrupt_words_are_an_error() {
        let mut c = EpisodeCursor::<usize>::new();
        c.record_step(&3, 1.0);
        c.action_words.pop();
        assert!(matches!(c.actions(), Err(ResumeError::Corrupt(_))));
        let mut v = EpisodeCursor::<Vec<f32>>::new();
        v.record_step(&vec![1.0, 2.0], 1.0);
        v.action_words[0] = 9;
        assert!(matches!(v.actions(), Err(ResumeError::Corrupt(_))));
        v.action_words[0] = 1;
        assert!(matches!(v.actions(), Err(ResumeError::Corrupt(_))));
    }

    #[test]
    fn restore_replays_and_checks_the_observation() {
        let mut env = TimeLimit::new(Counter::new(50), 100).unwrap();
        let mut c = EpisodeCursor::<Vec<f32>>::new();
        env.reset(Some(4)).unwrap();
        let mut obs = Vec::new();
        for _ in 0..5 {
            let s = env.step(&vec![1.0]).unwrap();
            c.record_step(&vec![1.0], s.reward);
            obs = s.obs;
        }
        c.set_obs(&obs);
        let mut fresh = TimeLimit::new(Counter::new(50), 100).unwrap();
        assert_eq!(c.restore(&mut fresh, 4).unwrap(), obs);
        // A saved observation the replay cannot reproduce is reported, with its index.
        let mut wrong = c.clone();
        wrong.obs_bits[1] ^= 1;
        assert!(matches!(
            wrong.restore(&mut fresh, 4),
            Err(ResumeError::Diverged {
                index: 1,
                steps: 5,
                ..
            })
        ));
        wrong.obs_bits.push(0);
        assert!(matches!(
            wrong.restore(&mut fresh, 4),
            Err(ResumeError::Diverged { .. })
        ));
    }

    #[test]
    fn end_episode_returns_and_clears() {
        let mut c = EpisodeCursor::<usize>::new();
        c.record_step(&1, 2.0);
        c.record_step(&0, 0.5);
        assert_eq!(c.end_episode(), (2.5, 2));
        assert_eq!((c.episode(), c.len(), c.ret()), (1, 0, 0.0));
        assert!(c.is_empty() && c.actions().unwrap().is_empty());
    }

    /// A seeded vector env, interrupted at any step and restored from cursors, continues
    /// exactly as the uninterrupted one (auto-resets included).
    #[test]
    fn seeded_vec_env_restores_mid_episode() {
        let make = || {
            VecEnv::from_fn(3, Execution::Sequential, |i| {
                TimeLimit::new(Counter::new(2 + i), 4).unwrap()
            })
            .unwrap()
            .seed_every_episode()
        };
        let act = |t: usize, i: usize| vec![((t + i) % 3) as f32 * 0.5 - 0.5];
        let mut a = make();
        let mut cursors = vec![EpisodeCursor::<Vec<f32>>::new(); 3];
        let mut obs = a.reset(Some(11)).unwrap();
        for t in 0..7 {
            let acts: Vec<Vec<f32>> = (0..3).map(|i| act(t, i)).collect();
            let s = a.step(&acts).unwrap();
            for i in 0..3 {
                cursors[i].record_step(&acts[i], s.rewards[i]);
                if s.terminated[i] || s.truncated[i] {
                    cursors[i].end_episode();
                }
            }
            obs = s.obs;
        }
        for (c, o) in cursors.iter_mut().zip(&obs) {
            c.set_obs(o);
        }
        let mut b = make();
        assert_eq!(b.restore_episodes(11, &cursors).unwrap(), obs);
        for t in 7..20 {
            let acts: Vec<Vec<f32>> = (0..3).map(|i| act(t, i)).collect();
            assert_eq!(a.step(&acts).unwrap(), b.step(&acts).unwrap());
        }
        assert!(matches!(
            b.restore_episodes(11, &cursors[..2]),
            Err(ResumeError::Copies {
                saved: 2,
                copies: 3
            })
        ));
    }

    #[test]
    fn run_log_round_trips_bits() {
        let mut log = RunLog::new();
        log.push_eval(&EvalRecord {
            step: 10,
            mean_return: 0.1 + 0.2,
            std_return: f64::NAN,
            mean_length: 200.0,
            success_rate: Some(1.0 / 3.0),
            returns: vec![0.1, -0.0],
        });
        log.push_episode(&EpisodeRecord {
            step: 5,
            episode: 0,
            ret: -1e-300,
            length: 5,
            success: Some(false),
            wall_time: 0.123,
            progress: Some(-0.5),
        });
        let back: RunLog = serde_json::from_str(&serde_json::to_string(&log).unwrap()).unwrap();
        assert_eq!(back, log);
        let e = &back.evals()[0];
        assert_eq!(e.mean_return.to_bits(), (0.1f64 + 0.2).to_bits());
        assert!(e.std_return.is_nan());
        assert_eq!(back.episodes()[0].ret.to_bits(), (-1e-300f64).to_bits());
        assert_eq!((back.eval_count(), back.episode_count()), (1, 1));
    }

    #[test]
    fn best_eval_return_is_the_largest_mean() {
        let mut log = RunLog::new();
        assert_eq!(log.best_eval_return(), None);
        for (step, mean) in [(1, -3.0), (2, 7.5), (3, 2.0)] {
            log.push_eval(&EvalRecord {
                step,
                mean_return: mean,
                std_return: 0.0,
                mean_length: 1.0,
                success_rate: None,
                returns: vec![mean],
            });
        }
        assert_eq!(log.best_eval_return(), Some(7.5));
    }
}
