//! The one off-policy training loop: DQN and every actor-critic learner run through
//! [`OffPolicyLoop`], and an algorithm is only what [`OffPolicyAlgorithm`] asks for.
//!
//! One env step at a time:
//!
//! 1. **act**: [`OffPolicyAlgorithm::act`] (random during warm-up, then exploring);
//! 2. **step** the env; the observation's length and finiteness and the reward's finiteness
//!    are checked, a violation is an error naming the step;
//! 3. **observe**: the algorithm stores the transition in the buffer it owns;
//! 4. at an episode's end: log the [`EpisodeRecord`], tell the algorithm the outcome
//!    ([`OffPolicyAlgorithm::end_episode`]), reset the env with the next episode's seed;
//! 5. **learn**: every `train_freq` steps after `learning_starts`, `gradient_steps` times
//!    [`OffPolicyAlgorithm::learn`]; then [`OffPolicyAlgorithm::after_step`] (DQN's
//!    target copy);
//! 6. callbacks' `on_step`; every `eval_every` steps a greedy evaluation, logged, handed
//!    to the callbacks and to the algorithm's early-stopping rule;
//! 7. every `checkpoint_every` steps a checkpoint.
//!
//! **The best evaluation's policy.** With a run directory, an evaluation whose mean return
//! is above every earlier one's writes the policy alone to `RUN/best/`
//! ([`BEST_DIR`], through [`OffPolicyAlgorithm::save_policy`]) and `RUN/best/best.json`
//! (its step, mean return and success rate), as Stable-Baselines3's `EvalCallback` keeps
//! `best_model.zip`. The run goes on with its own weights; `kestrel eval --best` tests the
//! kept ones. It is chosen on the evaluations' own episodes; test it on other seeds.
//!
//! Seeds, split from `TrainOptions::seed`: episode `k` of the training env is reset with
//! `seed("env") + k`, evaluation episode `j` with `seed("eval") + j`. The algorithm draws
//! its own streams (networks, exploration, replay) from the same [`SeedStream`].
//!
//! # Exact resume
//!
//! A checkpoint ([`RunCheckpoint`]) is the algorithm's parts ([`OffPolicyAlgorithm::snapshot`])
//! plus the [`RunEnvelope`] with the loop's state: counters, the current episode's
//! [`EpisodeCursor`] (its seed is known, its actions are replayed and the observation checked
//! bit for bit), the evaluations, and the number of episodes already in `progress.csv`. The
//! episode log itself stays in the run directory and is read back from there. A resumed run
//! equals the uninterrupted one bit for bit.

use std::path::Path;
use std::time::Instant;

use serde::{Deserialize, Serialize};
use thiserror::Error;

use crate::checkpoint::{CheckpointError, RunCheckpoint, RunEnvelope, read_episode_log};
use crate::config::{ConfigError, at_least};
use crate::env::{Env, Info};
use crate::error::EnvError;
use crate::harness::{
    Callback, Callbacks, Control, EarlyStopping, EpisodeRecord, EvalError, EvalRecord,
    HarnessError, RunDir, TrainOptions, TrainReport, try_evaluate,
};
use crate::resume::{EpisodeCursor, ExactAction, RunLog};
use crate::seed::SeedStream;

/// An error of a training loop (either family): the vocabulary every learner crate's error
/// converts from.
#[derive(Debug, Error)]
#[non_exhaustive]
pub enum TrainError {
    /// A config (the algorithm's or the options) is out of range.
    #[error(transparent)]
    Config(#[from] ConfigError),
    /// A checkpoint could not be written, read or resumed.
    #[error(transparent)]
    Checkpoint(#[from] CheckpointError),
    /// The env failed.
    #[error("env: {0}")]
    Env(#[from] EnvError),
    /// The run directory could not be written.
    #[error(transparent)]
    Harness(#[from] HarnessError),
    /// A non-finite value appeared (an observation, a reward, an action, a loss).
    #[error("non-finite {what} at step {step}")]
    NonFinite {
        /// What was not finite.
        what: &'static str,
        /// The env step.
        step: u64,
    },
    /// The env returned an observation of the wrong length.
    #[error(
        "the env returned an observation of {got} elements at step {step}, its space has {expected}"
    )]
    ObservationShape {
        /// The env step.
        step: u64,
        /// Elements returned.
        got: usize,
        /// Elements of the observation space.
        expected: usize,
    },
}

/// Converts a [`TrainError`] into a learner crate's error, keeping each kind in the crate's
/// own variant (a config error stays a config error, whether the loop or the learner found
/// it); `other` takes the rest. Every learner crate's `From<TrainError>` is this.
pub fn into_crate_error<E>(e: TrainError, other: impl FnOnce(TrainError) -> E) -> E
where
    E: From<ConfigError> + From<CheckpointError> + From<EnvError> + From<HarnessError>,
{
    match e {
        TrainError::Config(c) => c.into(),
        TrainError::Checkpoint(c) => c.into(),
        TrainError::Env(e) => e.into(),
        TrainError::Harness(h) => h.into(),
        rest => other(rest),
    }
}

/// When an off-policy algorithm learns: the part of its config the loop reads.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct Schedule {
    /// Steps of random actions before learning starts.
    pub learning_starts: u64,
    /// Env steps between update phases (≥ 1).
    pub train_freq: u64,
    /// Gradient steps per update phase (≥ 1).
    pub gradient_steps: usize,
}

impl Schedule {
    /// Checks the fields (the same rule for every algorithm).
    pub fn validate(&self) -> Result<(), ConfigError> {
        at_least("train_freq", self.train_freq, 1)?;
        at_least("gradient_steps", self.gradient_steps, 1)
    }
}

/// Where the loop is when it asks for an action.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Tick {
    /// The env step being taken (1-based).
    pub step: u64,
    /// The run's budget (`TrainOptions::total_steps`), for schedules such as ε.
    pub total_steps: u64,
    /// True during the warm-up (`step <= learning_starts`): act at random.
    pub warmup: bool,
}

/// One env transition, handed to [`OffPolicyAlgorithm::observe`].
#[derive(Debug, Clone, Copy)]
pub struct Experience<'a, A> {
    /// Observation before the step.
    pub obs: &'a [f32],
    /// The env action taken.
    pub action: &'a A,
    /// Reward (finite).
    pub reward: f64,
    /// Observation after the step (before any reset).
    pub next_obs: &'a [f32],
    /// The episode ended in a terminal state (no bootstrap).
    pub terminated: bool,
    /// The episode was cut (time limit): bootstrap from `next_obs`.
    pub truncated: bool,
}

/// An off-policy algorithm as the loop sees it. It owns its networks, optimizers, replay
/// buffer and random streams; the loop owns the env, the run directory, evaluation,
/// callbacks and the envelope.
pub trait OffPolicyAlgorithm {
    /// The env's action type (`usize` for DQN, `Vec<f32>` for the actor-critics).
    type Action: ExactAction;
    /// What training hands back.
    type Agent;
    /// The config, written to `config.toml` and compared on restore.
    type Config: Serialize;
    /// The crate's error type.
    type Error: From<TrainError> + std::error::Error + Send + Sync + 'static;

    /// The algorithm's name (`dqn`, `ddqn`, `td3`, ...), stored in the envelope.
    fn name(&self) -> &'static str;
    /// The config the algorithm was built from.
    fn config(&self) -> &Self::Config;
    /// When to learn.
    fn schedule(&self) -> Schedule;
    /// An action for the training env: random when `tick.warmup`, else exploring.
    fn act(&mut self, obs: &[f32], tick: Tick) -> Result<Self::Action, Self::Error>;
    /// The greedy action (evaluation).
    fn greedy(&mut self, obs: &[f32]) -> Result<Self::Action, Self::Error>;
    /// Stores one transition.
    fn observe(&mut self, exp: &Experience<'_, Self::Action>) -> Result<(), Self::Error>;
    /// The episode ended (`success` from the last step's info).
    fn end_episode(&mut self, success: Option<bool>);
    /// A new training episode starts (after every reset of the training env, the first
    /// included; not after a restore).
    fn start_episode(&mut self) {}
    /// True once the buffer can be sampled.
    fn ready(&self) -> bool;
    /// One gradient step at env step `step`.
    fn learn(&mut self, step: u64) -> Result<(), Self::Error>;
    /// After the learning phase of every env step (DQN copies its target network here).
    fn after_step(&mut self, _step: u64) -> Result<(), Self::Error> {
        Ok(())
    }
    /// The algorithm's early-stopping rule, if its config has one.
    fn early_stopping(&self) -> Option<EarlyStopping> {
        None
    }
    /// Extra text for the verbose evaluation line (loss, ε, ...).
    fn status(&self, _step: u64, _total_steps: u64) -> String {
        String::new()
    }
    /// The current policy.
    fn agent(&self) -> Self::Agent;
    /// Writes the current policy alone (no buffer, no optimizer state the policy does not
    /// need) into the directory `dir`, under the file name its loader reads; `Ok(false)` if
    /// the algorithm cannot, and the loop then keeps no best policy. The loop calls it for
    /// the best evaluation so far (see the module docs).
    fn save_policy(&self, _dir: &Path) -> Result<bool, Self::Error> {
        Ok(false)
    }
    /// The whole algorithm state (networks, targets, optimizers, buffer, generators,
    /// counters) as named parts.
    fn snapshot(&mut self, ck: &mut RunCheckpoint) -> Result<(), Self::Error>;
    /// Restores what [`snapshot`](Self::snapshot) wrote, into an algorithm built from the
    /// same config, seed and env.
    fn restore(&mut self, ck: &RunCheckpoint) -> Result<(), Self::Error>;
}

/// How a config builds its algorithm for an env: the link between a config type and the
/// generic [`train`], [`trainer`], [`restore`] and [`resume`].
pub trait BuildOffPolicy<E: Env>: Serialize {
    /// The algorithm built.
    type Algorithm: OffPolicyAlgorithm<Action = E::Action, Config = Self>;
    /// Builds the algorithm for `env`'s spaces, drawing its random streams from `seeds`.
    fn build(
        &self,
        env: &E,
        seeds: SeedStream,
    ) -> Result<Self::Algorithm, <Self::Algorithm as OffPolicyAlgorithm>::Error>;
}

type AlgoError<C, E> = <<C as BuildOffPolicy<E>>::Algorithm as OffPolicyAlgorithm>::Error;
type AlgoAgent<C, E> = <<C as BuildOffPolicy<E>>::Algorithm as OffPolicyAlgorithm>::Agent;

/// The loop's state in the envelope (exact: floats as bits).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(bound = "")]
struct LoopState<A: ExactAction> {
    step: u64,
    grad_steps: u64,
    cursor: EpisodeCursor<A>,
    stopped: bool,
    /// Evaluations so far (bounded by total_steps / eval_every).
    evals: RunLog,
    /// Episodes already written to progress.csv (the log is read back from there).
    episodes_logged: u64,
}

/// The folder of a run directory that holds the best evaluation's policy (see the module
/// docs).
pub const BEST_DIR: &str = "best";
/// The file in [`BEST_DIR`] that says which evaluation it was.
pub const BEST_FILE: &str = "best.json";

/// What `RUN/best/best.json` records: the evaluation whose policy `RUN/best/` holds.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct BestEval {
    /// Training steps at the evaluation.
    pub step: u64,
    /// Its mean return.
    pub mean_return: f64,
    /// Its success rate, if the env reports success.
    pub success_rate: Option<f64>,
    /// Its episodes.
    pub episodes: usize,
}

/// A training run of an off-policy algorithm, one env step at a time, with exact
/// checkpoint and resume. Built by [`trainer`] (a new run) or [`restore`] (from a
/// checkpoint); [`train`] and [`resume`] are these plus [`run`](Self::run) and
/// [`finish`](Self::finish).
pub struct OffPolicyLoop<A: OffPolicyAlgorithm, E> {
    algo: A,
    schedule: Schedule,
    env: E,
    eval_env: E,
    obs_dim: usize,
    opts: TrainOptions,
    seeds: SeedStream,
    early: Option<EarlyStopping>,
    run: Option<RunDir>,
    start: Instant,
    wall_offset: f64,
    obs: Vec<f32>,
    s: LoopState<A::Action>,
    episodes: Vec<EpisodeRecord>,
}

impl<A: OffPolicyAlgorithm, E> std::fmt::Debug for OffPolicyLoop<A, E> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("OffPolicyLoop")
            .field("algo", &self.algo.name())
            .field("step", &self.s.step)
            .field("episode", &self.s.cursor.episode())
            .finish_non_exhaustive()
    }
}

fn to_json<T: Serialize + ?Sized>(v: &T, what: &str) -> Result<String, TrainError> {
    serde_json::to_string(v)
        .map_err(|e| TrainError::Checkpoint(CheckpointError::corrupt(what.to_string(), e)))
}

fn check_options(opts: &TrainOptions) -> Result<(), ConfigError> {
    if opts.eval_every > 0 && opts.eval_episodes == 0 {
        return Err(ConfigError::range(
            "eval_episodes",
            opts.eval_episodes,
            "must be >= 1 when eval_every > 0",
        ));
    }
    Ok(())
}

fn check_obs(obs: &[f32], expected: usize, step: u64) -> Result<(), TrainError> {
    if obs.len() != expected {
        return Err(TrainError::ObservationShape {
            step,
            got: obs.len(),
            expected,
        });
    }
    if obs.iter().any(|v| !v.is_finite()) {
        return Err(TrainError::NonFinite {
            what: "observation",
            step,
        });
    }
    Ok(())
}

/// The identity of a run that a checkpoint must match: algorithm, config and spaces.
fn identity<A: OffPolicyAlgorithm, E: Env>(
    algo: &A,
    env: &E,
) -> Result<(String, String, String), TrainError> {
    Ok((
        to_json(algo.config(), "config")?,
        format!("{:?}", env.observation_space()),
        format!("{:?}", env.action_space()),
    ))
}

impl<A, E> OffPolicyLoop<A, E>
where
    A: OffPolicyAlgorithm,
    E: Env<Obs = Vec<f32>, Action = A::Action>,
{
    fn assemble(algo: A, env: E, eval_env: E, opts: &TrainOptions) -> Result<Self, A::Error> {
        let schedule = algo.schedule();
        schedule.validate().map_err(TrainError::from)?;
        check_options(opts).map_err(TrainError::from)?;
        let obs_dim = env.observation_space().flat_dim();
        Ok(Self {
            early: algo.early_stopping(),
            algo,
            schedule,
            env,
            eval_env,
            obs_dim,
            opts: opts.clone(),
            seeds: SeedStream::new(opts.seed),
            run: None,
            start: Instant::now(),
            wall_offset: 0.0,
            obs: Vec::new(),
            s: LoopState {
                step: 0,
                grad_steps: 0,
                cursor: EpisodeCursor::new(),
                stopped: false,
                evals: RunLog::new(),
                episodes_logged: 0,
            },
            episodes: Vec::new(),
        })
    }

    /// A new run of `algo` (built for `env` from `opts.seed`). With `opts.run_dir` the run
    /// directory is created: `config.toml`, `progress.csv`, `eval.csv`, `checkpoint/`.
    pub fn new(algo: A, env: E, eval_env: E, opts: &TrainOptions) -> Result<Self, A::Error> {
        let mut t = Self::assemble(algo, env, eval_env, opts)?;
        if let Some(dir) = &opts.run_dir {
            t.run = Some(RunDir::create(dir, t.algo.config()).map_err(TrainError::from)?);
        }
        t.obs = t.reset_env()?;
        t.algo.start_episode();
        Ok(t)
    }

    /// Rebuilds a run from `ck` into `algo`, freshly built from the run's config and seed
    /// for a fresh env of the same kind. The algorithm, seed, config and spaces must be the
    /// checkpoint's, and every part must carry the envelope's hash; each mismatch is a
    /// [`CheckpointError`] naming it. `opts.run_dir`, if set, is reopened: rows logged after
    /// the checkpoint are dropped and the episode log is read back.
    pub fn restore(
        mut algo: A,
        ck: &RunCheckpoint,
        env: E,
        eval_env: E,
        opts: &TrainOptions,
    ) -> Result<Self, A::Error> {
        let (config, obs_space, act_space) = identity(&algo, &env)?;
        let envelope = ck
            .verify(algo.name(), opts.seed, &config, &obs_space, &act_space)
            .map_err(TrainError::from)?;
        let state: LoopState<A::Action> = envelope.state().map_err(TrainError::from)?;
        algo.restore(ck)?;
        let mut t = Self::assemble(algo, env, eval_env, opts)?;
        t.wall_offset = envelope.wall_time();
        if let Some(dir) = &opts.run_dir {
            let run = RunDir::resume_at(dir, state.step).map_err(TrainError::from)?;
            t.episodes = read_episode_log(&dir.join("progress.csv"), state.episodes_logged)
                .map_err(TrainError::from)?;
            t.run = Some(run);
        }
        if let Some(es) = &mut t.early {
            state.evals.replay_into(es);
        }
        let seed = t.env_seed(state.cursor.episode());
        t.obs = state
            .cursor
            .restore(&mut t.env, seed)
            .map_err(|e| TrainError::Checkpoint(e.into()))?;
        t.s = state;
        Ok(t)
    }

    fn env_seed(&self, episode: u64) -> u64 {
        self.seeds.seed("env").wrapping_add(episode)
    }

    fn reset_env(&mut self) -> Result<Vec<f32>, A::Error> {
        let seed = self.env_seed(self.s.cursor.episode());
        let (obs, _) = self.env.reset(Some(seed)).map_err(TrainError::from)?;
        check_obs(&obs, self.obs_dim, self.s.step)?;
        Ok(obs)
    }

    /// The algorithm.
    pub fn algorithm(&self) -> &A {
        &self.algo
    }

    /// The current policy.
    pub fn agent(&self) -> A::Agent {
        self.algo.agent()
    }

    /// Env steps taken so far.
    pub fn steps(&self) -> u64 {
        self.s.step
    }

    /// Gradient steps taken so far.
    pub fn gradient_steps(&self) -> u64 {
        self.s.grad_steps
    }

    /// Training episodes finished so far.
    pub fn episodes(&self) -> u64 {
        self.s.cursor.episode()
    }

    /// Trains until `opts.total_steps` env steps, or until a callback (or the algorithm's
    /// early-stopping rule) says stop.
    pub fn run(&mut self, callbacks: &mut [&mut dyn Callback]) -> Result<(), A::Error> {
        self.run_until(self.opts.total_steps, callbacks)
    }

    /// Trains until `limit` env steps (at most `opts.total_steps`; schedules always refer to
    /// `opts.total_steps`), or until a stop. Stopping at any step and going on later gives
    /// the same run.
    pub fn run_until(
        &mut self,
        limit: u64,
        callbacks: &mut [&mut dyn Callback],
    ) -> Result<(), A::Error> {
        let limit = limit.min(self.opts.total_steps);
        while self.s.step < limit && !self.s.stopped {
            self.step_once(callbacks)?;
        }
        Ok(())
    }

    /// One env step (the numbered steps of the module docs). `self.obs` is the current
    /// observation before and after. After an error the run is not usable any more: restore
    /// it from its last checkpoint.
    fn step_once(&mut self, callbacks: &mut [&mut dyn Callback]) -> Result<(), A::Error> {
        let mut callbacks = Callbacks(callbacks);
        let obs = std::mem::take(&mut self.obs);
        let t = self.s.step + 1;
        let sched = self.schedule;
        // ---- act
        let tick = Tick {
            step: t,
            total_steps: self.opts.total_steps,
            warmup: t <= sched.learning_starts,
        };
        let action = self.algo.act(&obs, tick)?;
        let st = self.env.step(&action).map_err(TrainError::from)?;
        check_obs(&st.obs, self.obs_dim, t)?;
        if !st.reward.is_finite() {
            return Err(TrainError::NonFinite {
                what: "reward",
                step: t,
            }
            .into());
        }
        self.s.step = t;
        self.s.cursor.record_step(&action, st.reward);
        // ---- store
        self.algo.observe(&Experience {
            obs: &obs,
            action: &action,
            reward: st.reward,
            next_obs: &st.obs,
            terminated: st.terminated,
            truncated: st.truncated,
        })?;
        let mut stop = false;
        self.obs = if st.done() {
            let success = st.info.success();
            let progress = st.info.get(Info::PROGRESS);
            let episode = self.s.cursor.episode();
            let (ret, length) = self.s.cursor.end_episode();
            let rec = EpisodeRecord {
                step: t,
                episode,
                ret,
                length,
                success,
                wall_time: self.wall(),
                progress,
            };
            if let Some(rd) = &mut self.run {
                rd.log_episode(&rec).map_err(TrainError::from)?;
                self.s.episodes_logged += 1;
            }
            stop |= callbacks.on_episode(&rec) == Control::Stop;
            self.episodes.push(rec);
            self.algo.end_episode(success);
            let o = self.reset_env()?;
            self.algo.start_episode();
            o
        } else {
            st.obs
        };
        // ---- learn
        if t > sched.learning_starts && t.is_multiple_of(sched.train_freq) && self.algo.ready() {
            for _ in 0..sched.gradient_steps {
                self.algo.learn(t)?;
                self.s.grad_steps += 1;
            }
        }
        self.algo.after_step(t)?;
        stop |= callbacks.on_step(t) == Control::Stop;
        // ---- evaluate
        if self.opts.eval_every > 0 && t.is_multiple_of(self.opts.eval_every) {
            let ev = self.evaluate_now(t)?;
            if let Some(rd) = &mut self.run {
                rd.log_eval(&ev).map_err(TrainError::from)?;
            }
            if self.opts.verbose {
                println!(
                    "step {t:>8}  eval return {:>9.2} ± {:<8.2} len {:>6.1}{}{}  ({:.1} s)",
                    ev.mean_return,
                    ev.std_return,
                    ev.mean_length,
                    ev.success_rate
                        .map_or_else(String::new, |s| format!("  success {:.0}%", 100.0 * s)),
                    self.algo.status(t, self.opts.total_steps),
                    self.wall()
                );
            }
            stop |= callbacks.on_eval(&ev) == Control::Stop;
            if let Some(es) = &mut self.early {
                stop |= es.on_eval(&ev) == Control::Stop;
            }
            self.keep_if_best(&ev)?;
            self.s.evals.push_eval(&ev);
        }
        if stop {
            self.s.stopped = true;
        }
        if self.run.is_some()
            && self.opts.checkpoint_every > 0
            && t.is_multiple_of(self.opts.checkpoint_every)
        {
            self.write_checkpoint()?;
        }
        Ok(())
    }

    fn wall(&self) -> f64 {
        self.wall_offset + self.start.elapsed().as_secs_f64()
    }

    /// With a run directory: if `ev`'s mean return is above every earlier evaluation's,
    /// writes the policy and `best.json` into `RUN/best/` (policy first, each atomically).
    fn keep_if_best(&mut self, ev: &EvalRecord) -> Result<(), A::Error> {
        let Some(root) = self.run.as_ref().map(|r| r.path().to_path_buf()) else {
            return Ok(());
        };
        // Returns are finite (the loop checks every reward), so `<=` is the negation of `>`.
        if self
            .s
            .evals
            .best_eval_return()
            .is_some_and(|best| ev.mean_return <= best)
        {
            return Ok(());
        }
        let dir = root.join(BEST_DIR);
        std::fs::create_dir_all(&dir).map_err(|source| {
            TrainError::from(HarnessError::Io {
                op: "create",
                path: dir.clone(),
                source,
            })
        })?;
        if self.algo.save_policy(&dir)? {
            let record = BestEval {
                step: ev.step,
                mean_return: ev.mean_return,
                success_rate: ev.success_rate,
                episodes: ev.returns.len(),
            };
            let json = serde_json::to_string_pretty(&record).map_err(|e| {
                TrainError::from(HarnessError::Serialize(format!("{BEST_FILE}: {e}")))
            })?;
            crate::harness::atomic_write(&dir.join(BEST_FILE), json.as_bytes())
                .map_err(TrainError::from)?;
        }
        Ok(())
    }

    fn evaluate_now(&mut self, step: u64) -> Result<EvalRecord, A::Error> {
        let algo = &mut self.algo;
        try_evaluate(
            &mut self.eval_env,
            |o: &Vec<f32>| algo.greedy(o),
            self.opts.eval_episodes,
            self.seeds.seed("eval"),
            step,
        )
        .map_err(|e| match e {
            EvalError::Policy(e) => e,
            EvalError::Env(e) => TrainError::from(e).into(),
        })
    }

    /// What the run has done so far. `episodes_log` holds every episode of the run when the
    /// run has a run directory (a resumed run reads the earlier ones back from
    /// `progress.csv`); a run restored without one holds the episodes since the restore.
    pub fn report(&self) -> TrainReport {
        TrainReport {
            steps: self.s.step,
            episodes: self.s.cursor.episode(),
            evals: self.s.evals.evals(),
            episodes_log: self.episodes.clone(),
            wall_time: self.wall(),
            stopped_early: self.s.stopped && self.s.step < self.opts.total_steps,
        }
    }

    /// Ends the run: writes the final checkpoint (with a run directory) and returns the
    /// agent and the report.
    pub fn finish(mut self) -> Result<(A::Agent, TrainReport), A::Error> {
        if self.run.is_some() {
            self.write_checkpoint()?;
        }
        Ok((self.algo.agent(), self.report()))
    }

    /// The whole run state as a [`RunCheckpoint`] (in memory).
    pub fn checkpoint(&mut self) -> Result<RunCheckpoint, A::Error> {
        let mut ck = RunCheckpoint::new();
        self.algo.snapshot(&mut ck)?;
        let mut state = self.s.clone();
        state.cursor.set_obs(&self.obs);
        let (config, obs_space, act_space) = identity(&self.algo, &self.env)?;
        let state = serde_json::to_value(&state)
            .map_err(|e| TrainError::from(CheckpointError::corrupt("run.json (state)", e)))?;
        let mut envelope = RunEnvelope::new(
            self.algo.name(),
            self.opts.seed,
            config,
            obs_space,
            act_space,
            state,
        );
        envelope.wall_bits = self.wall().to_bits();
        ck.seal(envelope).map_err(TrainError::from)?;
        Ok(ck)
    }

    /// Writes the run checkpoint into the run directory (the parts, then `run.json`, each
    /// atomically).
    pub fn write_checkpoint(&mut self) -> Result<(), A::Error> {
        let Some(dir) = self.run.as_ref().map(|r| r.path().to_path_buf()) else {
            return Err(TrainError::from(CheckpointError::NoRunDir).into());
        };
        let ck = self.checkpoint()?;
        ck.write(&dir).map_err(TrainError::from)?;
        Ok(())
    }
}

// ---------------------------------------------------------------------------------------
// The entry points, one family for every off-policy config
// ---------------------------------------------------------------------------------------

/// A new run of the algorithm `config` describes, stepped by
/// [`OffPolicyLoop::run_until`] and checkpointed by [`OffPolicyLoop::checkpoint`]. With
/// `opts.run_dir` the run directory is created.
pub fn trainer<C, E>(
    config: &C,
    env: E,
    eval_env: E,
    opts: &TrainOptions,
) -> Result<OffPolicyLoop<C::Algorithm, E>, AlgoError<C, E>>
where
    C: BuildOffPolicy<E>,
    E: Env<Obs = Vec<f32>>,
{
    let algo = config.build(&env, SeedStream::new(opts.seed))?;
    OffPolicyLoop::new(algo, env, eval_env, opts)
}

/// Trains the algorithm `config` describes on `env`, evaluating greedily on `eval_env`.
pub fn train<C, E>(
    config: &C,
    env: E,
    eval_env: E,
    opts: &TrainOptions,
) -> Result<(AlgoAgent<C, E>, TrainReport), AlgoError<C, E>>
where
    C: BuildOffPolicy<E>,
    E: Env<Obs = Vec<f32>>,
{
    train_with_callbacks(config, env, eval_env, opts, &mut [])
}

/// [`train`] with callbacks (early stopping, progress, ...).
pub fn train_with_callbacks<C, E>(
    config: &C,
    env: E,
    eval_env: E,
    opts: &TrainOptions,
    callbacks: &mut [&mut dyn Callback],
) -> Result<(AlgoAgent<C, E>, TrainReport), AlgoError<C, E>>
where
    C: BuildOffPolicy<E>,
    E: Env<Obs = Vec<f32>>,
{
    let mut t = trainer(config, env, eval_env, opts)?;
    t.run(callbacks)?;
    t.finish()
}

/// Rebuilds a run from a checkpoint, with fresh envs of the same kind. `config` and
/// `opts.seed` must be the run's (a mismatch is an error); `opts.run_dir`, if set, is
/// reopened for appending. Going on from here equals the uninterrupted run bit for bit.
pub fn restore<C, E>(
    config: &C,
    ck: &RunCheckpoint,
    env: E,
    eval_env: E,
    opts: &TrainOptions,
) -> Result<OffPolicyLoop<C::Algorithm, E>, AlgoError<C, E>>
where
    C: BuildOffPolicy<E>,
    E: Env<Obs = Vec<f32>>,
{
    let algo = config.build(&env, SeedStream::new(opts.seed))?;
    OffPolicyLoop::restore(algo, ck, env, eval_env, opts)
}

/// Resumes the run in `opts.run_dir` from its last checkpoint and trains to
/// `opts.total_steps`. The result equals an uninterrupted run, bit for bit.
pub fn resume<C, E>(
    config: &C,
    env: E,
    eval_env: E,
    opts: &TrainOptions,
) -> Result<(AlgoAgent<C, E>, TrainReport), AlgoError<C, E>>
where
    C: BuildOffPolicy<E>,
    E: Env<Obs = Vec<f32>>,
{
    resume_with_callbacks(config, env, eval_env, opts, &mut [])
}

/// [`resume`] with callbacks.
pub fn resume_with_callbacks<C, E>(
    config: &C,
    env: E,
    eval_env: E,
    opts: &TrainOptions,
    callbacks: &mut [&mut dyn Callback],
) -> Result<(AlgoAgent<C, E>, TrainReport), AlgoError<C, E>>
where
    C: BuildOffPolicy<E>,
    E: Env<Obs = Vec<f32>>,
{
    let ck = read_run_checkpoint(opts)?;
    let mut t = restore(config, &ck, env, eval_env, opts)?;
    t.run(callbacks)?;
    t.finish()
}

/// Reads the checkpoint of `opts.run_dir`.
pub fn read_run_checkpoint(opts: &TrainOptions) -> Result<RunCheckpoint, TrainError> {
    let Some(dir) = &opts.run_dir else {
        return Err(CheckpointError::NoRunDir.into());
    };
    Ok(RunCheckpoint::read(dir)?)
}
