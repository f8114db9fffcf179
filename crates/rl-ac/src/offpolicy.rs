//! The off-policy loop every algorithm of this crate is trained by, and its exact
//! checkpoint / resume ([`OffPolicyTrainer`]).
//!
//! One env step at a time: act (uniform random for the first `learning_starts` steps, then
//! the learner's exploring action), step the env with the action rescaled to its bounds,
//! store the transition (the action in `[-1, 1]` units), and every `train_freq` steps run
//! `gradient_steps` updates on minibatches. At an episode's end the buffer is told the
//! outcome (`Info::success()` of the last step), which the dual-goal buffers of I-TD3 and
//! ETGL use. Bootstrapping uses `terminated` only: a truncated transition keeps γ·Q′(s′).
//! Every `eval_every` steps the greedy policy is evaluated on the eval env with the
//! harness's [`evaluate`], and callbacks may stop the run.
//!
//! Random streams (split from `TrainOptions::seed`): `"init"` (networks), `"env"` (episode
//! `k` of the training env is reset with seed `seed("env") + k`), `"warmup"` (random
//! actions), `"exploration"`, `"replay"`, `"update"` (target noise, SAC samples) and
//! `"eval"` (evaluation episode `j` is reset with `seed("eval") + j`).
//!
//! # Exact resume
//!
//! A [`RunCheckpoint`] holds the whole state of a run: every network and target network,
//! every optimizer (Adam moments and step count), SAC's log α and its optimizer, the
//! exploration noise state, the update counters (TD3's delayed-update phase, SD3's next
//! pair, SAC's target interval), the replay buffer, the four generators, the loop counters,
//! the logs and the current episode. The env is brought back by resetting the current
//! episode's seed and replaying its actions ([`EpisodeCursor`]), and the replayed
//! observation is checked bit for bit. A resumed run equals the uninterrupted one bit for
//! bit: same [`TrainReport`] (up to wall times) and same final weights.
//!
//! ```
//! use kestrel_ac::td3;
//! use kestrel_core::TrainOptions;
//!
//! let mut cfg = td3::Td3Config::fast();
//! cfg.off.learning_starts = 50;
//! cfg.off.actor_hidden = vec![8];
//! cfg.off.critic_hidden = vec![8];
//! let opts = TrainOptions { total_steps: 120, eval_every: 60, eval_episodes: 1, ..TrainOptions::default() };
//! let env = kestrel_classic::make_pendulum;
//! let mut t = td3::trainer(&cfg, env(), env(), &opts)?;
//! t.run_until(70, &mut [])?;
//! let ck = t.checkpoint_bytes()?; // in a file: `write_checkpoint`, then `td3::resume`
//! let mut resumed = td3::restore(&cfg, &ck, env(), env(), &opts)?;
//! resumed.run(&mut [])?;
//! let (_, report) = resumed.finish()?;
//! assert_eq!(report.steps, 120);
//! # Ok::<(), kestrel_ac::AcError>(())
//! ```

use std::time::Instant;

use kestrel_core::resume::{EpisodeCursor, RngState, RunLog};
use kestrel_core::{
    Callback, Control, Env, EpisodeRecord, EvalRecord, KRng, RunDir, SeedStream, TrainOptions,
    TrainReport, evaluate,
};
use kestrel_nn::Checkpoint;
use kestrel_replay::{Batch, DualGoal, DualGoalConfig, NStep, ReplayConfig, Transition, Uniform};
use rand::Rng;
use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};

use crate::agent::Agent;
use crate::common::{AcError, ActionScaler, config_err};

/// The settings of the shared off-policy loop (present in every algorithm's config).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[non_exhaustive]
pub struct OffPolicyConfig {
    /// Discount γ.
    pub gamma: f32,
    /// Replay capacity (for the dual-goal buffers: each side's capacity).
    pub buffer_size: usize,
    /// Minibatch size.
    pub batch_size: usize,
    /// Steps of uniformly random actions before learning starts.
    pub learning_starts: u64,
    /// Env steps between update phases.
    pub train_freq: u64,
    /// Gradient steps per update phase.
    pub gradient_steps: usize,
    /// Hidden layer sizes of the actor(s).
    pub actor_hidden: Vec<usize>,
    /// Hidden layer sizes of the critic(s).
    pub critic_hidden: Vec<usize>,
}

impl OffPolicyConfig {
    /// The TD3 paper's loop (Fujimoto et al. 2018): γ 0.99, buffer 1e6, batch 100, 1000
    /// random steps (10 000 for HalfCheetah and Ant), one update per step, 400-300 nets.
    pub fn td3_paper() -> Self {
        Self {
            gamma: 0.99,
            buffer_size: 1_000_000,
            batch_size: 100,
            learning_starts: 1_000,
            train_freq: 1,
            gradient_steps: 1,
            actor_hidden: vec![400, 300],
            critic_hidden: vec![400, 300],
        }
    }

    /// The `fast` loop of our Pendulum presets (ours): γ 0.98, 64-64 nets, batch 128,
    /// 1000 random steps, one update per step.
    pub fn fast() -> Self {
        Self {
            gamma: 0.98,
            buffer_size: 100_000,
            batch_size: 128,
            learning_starts: 1_000,
            train_freq: 1,
            gradient_steps: 1,
            actor_hidden: vec![64, 64],
            critic_hidden: vec![64, 64],
        }
    }

    /// Checks every field.
    pub fn validate(&self) -> Result<(), AcError> {
        if !(0.0..=1.0).contains(&self.gamma) {
            return Err(config_err("gamma", self.gamma, "must be in [0, 1]"));
        }
        if self.buffer_size == 0 {
            return Err(config_err("buffer_size", self.buffer_size, "must be >= 1"));
        }
        if self.batch_size == 0 {
            return Err(config_err("batch_size", self.batch_size, "must be >= 1"));
        }
        if self.train_freq == 0 {
            return Err(config_err("train_freq", self.train_freq, "must be >= 1"));
        }
        if self.actor_hidden.contains(&0) || self.critic_hidden.contains(&0) {
            return Err(config_err(
                "hidden",
                (&self.actor_hidden, &self.critic_hidden),
                "layer sizes must be >= 1",
            ));
        }
        Ok(())
    }
}

/// Which replay buffer the loop fills.
#[derive(Debug, Clone, PartialEq)]
pub(crate) enum ReplaySpec {
    Uniform,
    DualGoal(DualGoalConfig),
}

/// The buffer the loop owns.
#[derive(Debug, Clone)]
pub(crate) enum Buffer {
    Uniform(Uniform),
    Dual(Box<DualGoal>),
}

impl Buffer {
    pub fn new(
        spec: &ReplaySpec,
        capacity: usize,
        obs_dim: usize,
        act_dim: usize,
        nstep: NStep,
    ) -> Result<Self, AcError> {
        nstep.validate()?;
        Ok(match spec {
            ReplaySpec::Uniform => Buffer::Uniform(
                Uniform::new(ReplayConfig::new(capacity, obs_dim, act_dim))?.with_n_step(nstep),
            ),
            ReplaySpec::DualGoal(c) => {
                let mut c = *c;
                c.obs_dim = obs_dim;
                c.act_dim = act_dim;
                Buffer::Dual(Box::new(DualGoal::new(c)?.with_n_step(nstep)))
            }
        })
    }

    pub fn push(&mut self, t: &Transition<'_>) -> Result<(), AcError> {
        match self {
            Buffer::Uniform(b) => {
                b.push(t)?;
            }
            Buffer::Dual(b) => b.push(t)?,
        }
        Ok(())
    }

    pub fn end_episode(&mut self, success: bool, flagged: bool) {
        match self {
            Buffer::Uniform(b) => {
                if !flagged {
                    b.end_episode();
                }
            }
            Buffer::Dual(b) => b.end_episode(success),
        }
    }

    pub fn len(&self) -> usize {
        match self {
            Buffer::Uniform(b) => b.len(),
            Buffer::Dual(b) => b.len(),
        }
    }

    pub fn sample_into(&mut self, batch: &mut Batch, rng: &mut KRng) -> Result<(), AcError> {
        match self {
            Buffer::Uniform(b) => b.sample_into(batch, rng)?,
            Buffer::Dual(b) => b.sample_into(batch, rng)?,
        }
        Ok(())
    }

    pub fn update_priorities(&mut self, batch: &Batch, td: &[f32]) -> Result<(), AcError> {
        if let Buffer::Dual(b) = self {
            b.update_priorities(batch, td)?;
        }
        Ok(())
    }

    /// kestrel-replay's checksummed binary dump.
    pub fn to_bytes(&self) -> Vec<u8> {
        match self {
            Buffer::Uniform(b) => b.to_bytes(),
            Buffer::Dual(b) => b.to_bytes(),
        }
    }

    /// A buffer of the same kind as `self`, from [`Buffer::to_bytes`].
    fn decode_like(&self, bytes: &[u8]) -> Result<Self, AcError> {
        let bad = |e: kestrel_replay::ReplayError| AcError::Checkpoint(format!("replay file: {e}"));
        Ok(match self {
            Buffer::Uniform(_) => Buffer::Uniform(Uniform::from_bytes(bytes).map_err(bad)?),
            Buffer::Dual(_) => Buffer::Dual(Box::new(DualGoal::from_bytes(bytes).map_err(bad)?)),
        })
    }
}

/// What one learner does inside the loop.
pub(crate) trait Learner {
    /// An exploring action in `[-1, 1]`.
    fn explore(&mut self, obs: &[f32], rng: &mut KRng) -> Result<Vec<f32>, AcError>;
    /// The greedy action in `[-1, 1]`.
    fn greedy(&mut self, obs: &[f32]) -> Result<Vec<f32>, AcError>;
    /// Called at every episode start (OU reset).
    fn episode_start(&mut self) {}
    /// One gradient step on `batch`; may return per-row TD errors for PER.
    fn update(
        &mut self,
        batch: &Batch,
        step: u64,
        rng: &mut KRng,
    ) -> Result<Option<Vec<f32>>, AcError>;
    /// Sees every stored transition (warm-up included), before it is learned from.
    fn observe(&mut self, _obs: &[f32], _action: &[f32], _next_obs: &[f32]) {}
    /// The agent to hand back.
    fn to_agent(&self, scaler: &ActionScaler) -> Agent;
    /// Writes every network, target network, optimizer, noise state and counter into `ck`
    /// (tensor names and metadata keys under `train.`).
    fn save_state(&self, ck: &mut Checkpoint) -> Result<(), AcError>;
    /// Restores what [`Learner::save_state`] wrote, into a learner built from the same
    /// config and dimensions.
    fn load_state(&mut self, ck: &Checkpoint) -> Result<(), AcError>;
}

/// The sizes a learner is built for.
pub(crate) struct EnvDims {
    pub obs_dim: usize,
    pub scaler: ActionScaler,
}

impl EnvDims {
    pub fn of<E: Env<Obs = Vec<f32>, Action = Vec<f32>>>(env: &E) -> Result<Self, AcError> {
        let obs_dim = env.observation_space().flat_dim();
        if obs_dim == 0 {
            return Err(AcError::Observation(
                "the observation space is empty".into(),
            ));
        }
        Ok(Self {
            obs_dim,
            scaler: ActionScaler::from_space(env.action_space())?,
        })
    }

    pub fn act_dim(&self) -> usize {
        self.scaler.dim()
    }
}

/// Stops training at the first evaluation whose mean return reaches `threshold`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StopAtReturn(pub f64);

impl Callback for StopAtReturn {
    fn on_eval(&mut self, r: &EvalRecord) -> Control {
        if r.mean_return >= self.0 {
            Control::Stop
        } else {
            Control::Continue
        }
    }
}

/// What an algorithm hands the loop: its learner and the loop settings it implies.
pub(crate) struct Setup {
    /// The algorithm's name (checked on restore).
    pub algo: &'static str,
    /// The learner.
    pub learner: Box<dyn Learner>,
    /// The loop settings actually run (SD3 doubles `gradient_steps`).
    pub off: OffPolicyConfig,
    /// The buffer the loop fills.
    pub replay: ReplaySpec,
    /// The n-step rule of the buffer.
    pub nstep: NStep,
    /// The algorithm config as JSON (checked on restore).
    pub config_json: String,
}

impl Setup {
    /// A setup with a uniform one-step buffer.
    pub fn uniform<C: Serialize>(
        algo: &'static str,
        learner: Box<dyn Learner>,
        off: &OffPolicyConfig,
        config: &C,
    ) -> Result<Self, AcError> {
        Ok(Self {
            algo,
            learner,
            off: off.clone(),
            replay: ReplaySpec::Uniform,
            nstep: NStep::new(1, off.gamma)?,
            config_json: to_json(config)?,
        })
    }
}

/// How an algorithm module builds its [`Setup`] from its config.
pub(crate) type MakeSetup<C> = fn(&C, &EnvDims, SeedStream) -> Result<Setup, AcError>;

fn check_obs(obs: &[f32], dim: usize, step: u64) -> Result<(), AcError> {
    if obs.len() != dim {
        return Err(AcError::Observation(format!(
            "the env returned {} elements at step {step}, its space has {dim}",
            obs.len()
        )));
    }
    if obs.iter().any(|v| !v.is_finite()) {
        return Err(AcError::NonFinite {
            what: "observation",
            step,
        });
    }
    Ok(())
}

pub(crate) fn to_json<T: Serialize + ?Sized>(v: &T) -> Result<String, AcError> {
    serde_json::to_string(v).map_err(|e| AcError::Checkpoint(format!("serialize: {e}")))
}

pub(crate) fn meta<'a>(ck: &'a Checkpoint, key: &str) -> Result<&'a str, AcError> {
    ck.metadata(key)
        .ok_or_else(|| AcError::Checkpoint(format!("missing metadata `{key}`")))
}

pub(crate) fn parse_meta<T: DeserializeOwned>(ck: &Checkpoint, key: &str) -> Result<T, AcError> {
    serde_json::from_str(meta(ck, key)?)
        .map_err(|e| AcError::Checkpoint(format!("metadata `{key}`: {e}")))
}

/// Wraps an error of a checkpoint part into [`AcError::Checkpoint`], naming the part.
pub(crate) fn ck_err(what: &str) -> impl FnOnce(kestrel_nn::NnError) -> AcError + '_ {
    move |e| AcError::Checkpoint(format!("{what}: {e}"))
}

/// FNV-1a (64 bit) of the replay file, stored in the agent file so that a pair of files
/// from two different checkpoints is detected.
fn fnv1a(bytes: &[u8]) -> u64 {
    bytes.iter().fold(0xcbf2_9ce4_8422_2325u64, |h, &b| {
        (h ^ u64::from(b)).wrapping_mul(0x0000_0100_0000_01b3)
    })
}

/// The checkpoint format tag of a run checkpoint.
const RUN_FORMAT: &str = "kestrel-ac/run/1";

/// File names of a run checkpoint inside the run directory's `checkpoint/` folder: the
/// agent plus the learner and loop state (a safetensors file that [`Agent::load`] also
/// reads) ...
pub const AGENT_FILE: &str = "agent.safetensors";
/// ... and the replay buffer's binary dump.
pub const REPLAY_FILE: &str = "replay.bin";

/// A checkpoint of a whole run, as bytes.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RunCheckpoint {
    /// The agent, the learner state and the loop state: a safetensors file, loadable as an
    /// [`Agent`] by [`Agent::load`].
    pub agent: Vec<u8>,
    /// The replay buffer (kestrel-replay's checksummed dump).
    pub replay: Vec<u8>,
}

impl RunCheckpoint {
    /// Reads the run checkpoint of a run directory (`<dir>/checkpoint/agent.safetensors`
    /// and `<dir>/checkpoint/replay.bin`).
    pub fn read(dir: &std::path::Path) -> Result<Self, AcError> {
        let read = |name: &str| {
            let p = dir.join("checkpoint").join(name);
            std::fs::read(&p).map_err(|e| AcError::Checkpoint(format!("{}: {e}", p.display())))
        };
        Ok(Self {
            agent: read(AGENT_FILE)?,
            replay: read(REPLAY_FILE)?,
        })
    }
}

/// Loop counters, the current episode and the logs (serialized in checkpoints; floats as
/// bits so that the round trip is exact).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
struct Progress {
    step: u64,
    cursor: EpisodeCursor<Vec<f32>>,
    stopped: bool,
    log: RunLog,
}

/// The generators of the loop.
#[derive(Debug, Clone)]
struct Rngs {
    warm: KRng,
    explore: KRng,
    replay: KRng,
    update: KRng,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
struct RngStates {
    warm: RngState,
    explore: RngState,
    replay: RngState,
    update: RngState,
}

impl Rngs {
    fn new(seeds: SeedStream) -> Self {
        Self {
            warm: seeds.rng("warmup"),
            explore: seeds.rng("exploration"),
            replay: seeds.rng("replay"),
            update: seeds.rng("update"),
        }
    }

    fn states(&self) -> RngStates {
        RngStates {
            warm: RngState::of(&self.warm),
            explore: RngState::of(&self.explore),
            replay: RngState::of(&self.replay),
            update: RngState::of(&self.update),
        }
    }

    fn restore(s: &RngStates) -> Result<Self, AcError> {
        Ok(Self {
            warm: s.warm.restore()?,
            explore: s.explore.restore()?,
            replay: s.replay.restore()?,
            update: s.update.restore()?,
        })
    }
}

/// A training run of any algorithm of this crate, one env step at a time, with exact
/// checkpoint and resume. Built by each algorithm's `trainer` (a new run) or `restore`
/// (from a [`RunCheckpoint`]); `train` and `resume` are `trainer`/`restore` + [`run`] +
/// [`finish`].
///
/// [`run`]: OffPolicyTrainer::run
/// [`finish`]: OffPolicyTrainer::finish
pub struct OffPolicyTrainer<E> {
    algo: &'static str,
    config_json: String,
    learner: Box<dyn Learner>,
    off: OffPolicyConfig,
    dims: EnvDims,
    buffer: Buffer,
    batch: Batch,
    env: E,
    eval_env: E,
    opts: TrainOptions,
    seeds: SeedStream,
    rngs: Rngs,
    run: Option<RunDir>,
    start: Instant,
    wall_offset: f64,
    obs: Vec<f32>,
    s: Progress,
}

impl<E> std::fmt::Debug for OffPolicyTrainer<E> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("OffPolicyTrainer")
            .field("algo", &self.algo)
            .field("step", &self.s.step)
            .field("episode", &self.s.cursor.episode())
            .field("buffer_len", &self.buffer.len())
            .finish_non_exhaustive()
    }
}

impl<E> OffPolicyTrainer<E>
where
    E: Env<Obs = Vec<f32>, Action = Vec<f32>>,
{
    fn assemble(
        setup: Setup,
        dims: EnvDims,
        env: E,
        eval_env: E,
        opts: &TrainOptions,
        run: Option<RunDir>,
    ) -> Result<Self, AcError> {
        setup.off.validate()?;
        if opts.eval_every > 0 && opts.eval_episodes == 0 {
            return Err(config_err(
                "eval_episodes",
                opts.eval_episodes,
                "must be >= 1 when eval_every > 0",
            ));
        }
        let (od, ad) = (dims.obs_dim, dims.act_dim());
        let seeds = SeedStream::new(opts.seed);
        Ok(Self {
            algo: setup.algo,
            config_json: setup.config_json,
            learner: setup.learner,
            buffer: Buffer::new(&setup.replay, setup.off.buffer_size, od, ad, setup.nstep)?,
            batch: Batch::new(setup.off.batch_size, od, ad),
            off: setup.off,
            dims,
            env,
            eval_env,
            opts: opts.clone(),
            seeds,
            rngs: Rngs::new(seeds),
            run,
            start: Instant::now(),
            wall_offset: 0.0,
            obs: Vec::new(),
            s: Progress {
                step: 0,
                cursor: EpisodeCursor::new(),
                stopped: false,
                log: RunLog::new(),
            },
        })
    }

    /// A new run of the algorithm whose config is `config` (the algorithm modules'
    /// `trainer` functions call this).
    pub(crate) fn create<C: Serialize>(
        config: &C,
        make: MakeSetup<C>,
        env: E,
        eval_env: E,
        opts: &TrainOptions,
    ) -> Result<Self, AcError> {
        let dims = EnvDims::of(&env)?;
        let setup = make(config, &dims, SeedStream::new(opts.seed))?;
        let run = match &opts.run_dir {
            Some(p) => Some(RunDir::create(p, config)?),
            None => None,
        };
        let mut t = Self::assemble(setup, dims, env, eval_env, opts, run)?;
        t.obs = t.reset_env()?;
        t.learner.episode_start();
        Ok(t)
    }

    /// Rebuilds a run from `ck` for the algorithm whose config is `config`, which must be
    /// the config the checkpoint was written with.
    pub(crate) fn restore_with<C: Serialize>(
        config: &C,
        make: MakeSetup<C>,
        ck: &RunCheckpoint,
        env: E,
        eval_env: E,
        opts: &TrainOptions,
    ) -> Result<Self, AcError> {
        let c = Checkpoint::from_bytes(&ck.agent).map_err(ck_err("agent file"))?;
        if c.metadata("kestrel_ac.run.format") != Some(RUN_FORMAT) {
            return Err(AcError::Checkpoint(format!(
                "agent file: run format is {:?}, expected {RUN_FORMAT:?} (a policy-only \
                 checkpoint cannot be resumed)",
                c.metadata("kestrel_ac.run.format")
            )));
        }
        let dims = EnvDims::of(&env)?;
        let setup = make(config, &dims, SeedStream::new(opts.seed))?;
        let algo = meta(&c, "kestrel_ac.algo")?;
        if algo != setup.algo {
            return Err(AcError::Checkpoint(format!(
                "the checkpoint is a `{algo}` run, not `{}`",
                setup.algo
            )));
        }
        if meta(&c, "kestrel_ac.run.config")? != setup.config_json {
            return Err(AcError::Checkpoint(
                "the config differs from the one the checkpoint was written with".into(),
            ));
        }
        let seed: u64 = parse_meta(&c, "kestrel_ac.run.seed")?;
        if seed != opts.seed {
            return Err(AcError::Checkpoint(format!(
                "the checkpoint's seed is {seed}, TrainOptions::seed is {}",
                opts.seed
            )));
        }
        let obs_dim: usize = parse_meta(&c, "kestrel_ac.obs_dim")?;
        let scaler: ActionScaler = parse_meta(&c, "kestrel_ac.scaler")?;
        if obs_dim != dims.obs_dim || scaler != dims.scaler {
            return Err(AcError::Checkpoint(format!(
                "the env (obs {}, actions {:?}..{:?}) is not the checkpoint's (obs {obs_dim}, \
                 actions {:?}..{:?})",
                dims.obs_dim,
                dims.scaler.low(),
                dims.scaler.high(),
                scaler.low(),
                scaler.high()
            )));
        }
        let hash: String = parse_meta(&c, "kestrel_ac.run.replay_fnv1a")?;
        if hash != format!("{:016x}", fnv1a(&ck.replay)) {
            return Err(AcError::Checkpoint(
                "the replay file does not belong to this agent file (checksum differs)".into(),
            ));
        }
        let progress: Progress = parse_meta(&c, "kestrel_ac.run.progress")?;
        let rngs: RngStates = parse_meta(&c, "kestrel_ac.run.rngs")?;
        let wall: u64 = parse_meta(&c, "kestrel_ac.run.wall_bits")?;
        let run = match &opts.run_dir {
            Some(dir) => Some(RunDir::resume_at(dir, progress.step)?),
            None => None,
        };
        let mut t = Self::assemble(setup, dims, env, eval_env, opts, run)?;
        let buffer = t.buffer.decode_like(&ck.replay)?;
        if buffer_dims(&buffer) != (t.dims.obs_dim, t.dims.act_dim()) {
            return Err(AcError::Checkpoint(
                "the replay file's dimensions do not match the env".into(),
            ));
        }
        t.buffer = buffer;
        t.learner.load_state(&c)?;
        t.rngs = Rngs::restore(&rngs)?;
        t.wall_offset = f64::from_bits(wall);
        // Bring the env back to the current episode: reset with its seed, replay its actions.
        let seed = t.env_seed(progress.cursor.episode());
        t.obs = progress.cursor.restore(&mut t.env, seed)?;
        t.s = progress;
        Ok(t)
    }

    /// Resumes the run in `opts.run_dir` (the algorithm modules' `resume` functions).
    pub(crate) fn resume_with<C: Serialize>(
        config: &C,
        make: MakeSetup<C>,
        env: E,
        eval_env: E,
        opts: &TrainOptions,
    ) -> Result<Self, AcError> {
        let Some(dir) = &opts.run_dir else {
            return Err(AcError::Checkpoint(
                "resume needs TrainOptions::run_dir".into(),
            ));
        };
        let ck = RunCheckpoint::read(dir)?;
        Self::restore_with(config, make, &ck, env, eval_env, opts)
    }

    fn env_seed(&self, episode: u64) -> u64 {
        self.seeds.seed("env").wrapping_add(episode)
    }

    fn reset_env(&mut self) -> Result<Vec<f32>, AcError> {
        let seed = self.env_seed(self.s.cursor.episode());
        let (obs, _) = self.env.reset(Some(seed))?;
        check_obs(&obs, self.dims.obs_dim, self.s.step)?;
        Ok(obs)
    }

    /// The algorithm's name.
    pub fn algo(&self) -> &'static str {
        self.algo
    }

    /// Env steps taken so far.
    pub fn steps(&self) -> u64 {
        self.s.step
    }

    /// Training episodes finished so far.
    pub fn episodes(&self) -> u64 {
        self.s.cursor.episode()
    }

    /// The current policy as an [`Agent`].
    pub fn agent(&self) -> Agent {
        self.learner.to_agent(&self.dims.scaler)
    }

    /// Trains until `opts.total_steps` env steps, or until a callback says stop.
    pub fn run(&mut self, callbacks: &mut [&mut dyn Callback]) -> Result<(), AcError> {
        self.run_until(self.opts.total_steps, callbacks)
    }

    /// Trains until `limit` env steps (at most `opts.total_steps`), or until a callback
    /// says stop. Stopping at any step and going on later gives the same run.
    pub fn run_until(
        &mut self,
        limit: u64,
        callbacks: &mut [&mut dyn Callback],
    ) -> Result<(), AcError> {
        let limit = limit.min(self.opts.total_steps);
        let (od, ad) = (self.dims.obs_dim, self.dims.act_dim());
        let mut obs = std::mem::take(&mut self.obs);
        let result = (|| {
            while self.s.step < limit && !self.s.stopped {
                let t = self.s.step + 1;
                // ---- act
                let unit: Vec<f32> = if t <= self.off.learning_starts {
                    (0..ad)
                        .map(|_| self.rngs.warm.random_range(-1.0f32..=1.0))
                        .collect()
                } else {
                    self.learner.explore(&obs, &mut self.rngs.explore)?
                };
                if unit.len() != ad || unit.iter().any(|v| !v.is_finite()) {
                    return Err(AcError::NonFinite {
                        what: "action",
                        step: t,
                    });
                }
                let action = self.dims.scaler.to_env(&unit);
                let step = self.env.step(&action)?;
                check_obs(&step.obs, od, t)?;
                if !step.reward.is_finite() {
                    return Err(AcError::NonFinite {
                        what: "reward",
                        step: t,
                    });
                }
                self.s.step = t;
                self.s.cursor.record_step(&action, step.reward);
                // ---- store
                self.learner.observe(&obs, &unit, &step.obs);
                self.buffer.push(&Transition {
                    obs: &obs,
                    action: &unit,
                    reward: step.reward as f32,
                    next_obs: &step.obs,
                    terminated: step.terminated,
                    truncated: step.truncated,
                })?;
                let mut stop = false;
                if step.done() {
                    let success = step.info.success();
                    let episode = self.s.cursor.episode();
                    let (ret, length) = self.s.cursor.end_episode();
                    let rec = EpisodeRecord {
                        step: t,
                        episode,
                        ret,
                        length,
                        success,
                        wall_time: self.wall(),
                    };
                    if let Some(rd) = &mut self.run {
                        rd.log_episode(&rec)?;
                    }
                    for cb in callbacks.iter_mut() {
                        stop |= cb.on_episode(&rec) == Control::Stop;
                    }
                    self.s.log.push_episode(&rec);
                    self.buffer.end_episode(success.unwrap_or(false), true);
                    obs = self.reset_env()?;
                    self.learner.episode_start();
                } else {
                    obs = step.obs;
                }
                // ---- learn
                if t > self.off.learning_starts
                    && t.is_multiple_of(self.off.train_freq)
                    && self.buffer.len() > 0
                {
                    for _ in 0..self.off.gradient_steps {
                        self.buffer
                            .sample_into(&mut self.batch, &mut self.rngs.replay)?;
                        if let Some(td) =
                            self.learner.update(&self.batch, t, &mut self.rngs.update)?
                        {
                            self.buffer.update_priorities(&self.batch, &td)?;
                        }
                    }
                }
                for cb in callbacks.iter_mut() {
                    stop |= cb.on_step(t) == Control::Stop;
                }
                // ---- evaluate
                if self.opts.eval_every > 0 && t.is_multiple_of(self.opts.eval_every) {
                    let ev = self.evaluate_now(t)?;
                    if let Some(rd) = &mut self.run {
                        rd.log_eval(&ev)?;
                    }
                    if self.opts.verbose {
                        println!(
                            "step {t:>8}  eval mean return {:>10.2} ± {:.2}  ({:.1} s)",
                            ev.mean_return,
                            ev.std_return,
                            self.wall()
                        );
                    }
                    for cb in callbacks.iter_mut() {
                        stop |= cb.on_eval(&ev) == Control::Stop;
                    }
                    self.s.log.push_eval(&ev);
                }
                if stop {
                    self.s.stopped = true;
                }
                if self.run.is_some()
                    && self.opts.checkpoint_every > 0
                    && t.is_multiple_of(self.opts.checkpoint_every)
                {
                    self.obs.clone_from(&obs);
                    self.write_checkpoint()?;
                }
            }
            Ok(())
        })();
        self.obs = obs;
        result
    }

    fn wall(&self) -> f64 {
        self.wall_offset + self.start.elapsed().as_secs_f64()
    }

    fn evaluate_now(&mut self, step: u64) -> Result<EvalRecord, AcError> {
        let learner = &mut self.learner;
        let scaler = &self.dims.scaler;
        let ad = scaler.dim();
        let mut err = None;
        let ev = evaluate(
            &mut self.eval_env,
            |o: &Vec<f32>| match learner.greedy(o) {
                Ok(u) => scaler.to_env(&u),
                Err(e) => {
                    err.get_or_insert(e);
                    vec![0.0; ad]
                }
            },
            self.opts.eval_episodes,
            self.seeds.seed("eval"),
            step,
        )?;
        match err {
            Some(e) => Err(e),
            None => Ok(ev),
        }
    }

    /// What the run has done so far.
    pub fn report(&self) -> TrainReport {
        TrainReport {
            steps: self.s.step,
            episodes: self.s.cursor.episode(),
            evals: self.s.log.evals(),
            episodes_log: self.s.log.episodes(),
            wall_time: self.wall(),
            stopped_early: self.s.stopped && self.s.step < self.opts.total_steps,
        }
    }

    /// Ends the run: writes the final checkpoint (with a run directory) and returns the
    /// agent and the report.
    pub fn finish(self) -> Result<(Agent, TrainReport), AcError> {
        if self.run.is_some() {
            self.write_checkpoint()?;
        }
        Ok((self.agent(), self.report()))
    }

    /// The whole run state as bytes.
    pub fn checkpoint_bytes(&self) -> Result<RunCheckpoint, AcError> {
        let replay = self.buffer.to_bytes();
        let mut ck = self.agent().to_checkpoint()?;
        self.learner.save_state(&mut ck)?;
        let mut progress = self.s.clone();
        progress.cursor.set_obs(&self.obs);
        ck.set_metadata("kestrel_ac.run.format", RUN_FORMAT);
        ck.set_metadata("kestrel_ac.run.config", self.config_json.clone());
        ck.set_metadata("kestrel_ac.run.seed", self.opts.seed.to_string());
        ck.set_metadata("kestrel_ac.run.progress", to_json(&progress)?);
        ck.set_metadata("kestrel_ac.run.rngs", to_json(&self.rngs.states())?);
        ck.set_metadata(
            "kestrel_ac.run.wall_bits",
            self.wall().to_bits().to_string(),
        );
        ck.set_metadata(
            "kestrel_ac.run.replay_fnv1a",
            to_json(&format!("{:016x}", fnv1a(&replay)))?,
        );
        Ok(RunCheckpoint {
            agent: ck.to_bytes()?,
            replay,
        })
    }

    /// Writes the run checkpoint into the run directory (`checkpoint/replay.bin`, then
    /// `checkpoint/agent.safetensors`, each atomically through
    /// [`RunDir::write_checkpoint`]). A crash between the two writes leaves a pair whose
    /// checksum does not match, which [`restore`](crate::td3::restore) reports.
    pub fn write_checkpoint(&self) -> Result<(), AcError> {
        let Some(run) = &self.run else {
            return Err(AcError::Checkpoint(
                "no run directory (TrainOptions::run_dir) to write to".into(),
            ));
        };
        let ck = self.checkpoint_bytes()?;
        run.write_checkpoint(REPLAY_FILE, &ck.replay)?;
        run.write_checkpoint(AGENT_FILE, &ck.agent)?;
        Ok(())
    }
}

fn buffer_dims(b: &Buffer) -> (usize, usize) {
    match b {
        Buffer::Uniform(u) => (u.storage().config().obs_dim, u.storage().config().act_dim),
        Buffer::Dual(d) => (d.config().obs_dim, d.config().act_dim),
    }
}

/// The public entry points of one algorithm module: `train`, `train_with_callbacks`,
/// `trainer`, `restore` and `resume`, all over the module's `setup` function.
macro_rules! entry_points {
    ($name:literal, $cfg:ty, $setup:path) => {
        #[doc = concat!("Trains ", $name, " on `env`, evaluating on `eval_env`.")]
        pub fn train<E>(
            config: &$cfg,
            env: E,
            eval_env: E,
            opts: &kestrel_core::TrainOptions,
        ) -> Result<(crate::Agent, kestrel_core::TrainReport), crate::AcError>
        where
            E: kestrel_core::Env<Obs = Vec<f32>, Action = Vec<f32>>,
        {
            train_with_callbacks(config, env, eval_env, opts, &mut [])
        }

        #[doc = concat!("[`train`] with callbacks (early stopping, [`StopAtReturn`](crate::StopAtReturn), ...).")]
        pub fn train_with_callbacks<E>(
            config: &$cfg,
            env: E,
            eval_env: E,
            opts: &kestrel_core::TrainOptions,
            callbacks: &mut [&mut dyn kestrel_core::Callback],
        ) -> Result<(crate::Agent, kestrel_core::TrainReport), crate::AcError>
        where
            E: kestrel_core::Env<Obs = Vec<f32>, Action = Vec<f32>>,
        {
            let mut t = trainer(config, env, eval_env, opts)?;
            t.run(callbacks)?;
            t.finish()
        }

        #[doc = concat!("A new ", $name, " run, stepped by [`OffPolicyTrainer::run_until`](crate::OffPolicyTrainer::run_until) \
            and checkpointed by [`OffPolicyTrainer::checkpoint_bytes`](crate::OffPolicyTrainer::checkpoint_bytes). \
            With `opts.run_dir` the run directory is created (config, logs, checkpoints).")]
        pub fn trainer<E>(
            config: &$cfg,
            env: E,
            eval_env: E,
            opts: &kestrel_core::TrainOptions,
        ) -> Result<crate::OffPolicyTrainer<E>, crate::AcError>
        where
            E: kestrel_core::Env<Obs = Vec<f32>, Action = Vec<f32>>,
        {
            crate::OffPolicyTrainer::create(config, $setup, env, eval_env, opts)
        }

        #[doc = concat!("Rebuilds a ", $name, " run from a [`RunCheckpoint`](crate::offpolicy::RunCheckpoint), \
            with fresh envs of the same kind. `config` and `opts.seed` must be the run's (a \
            mismatch is an error); `opts.run_dir`, if set, is reopened for appending. Going on \
            from here equals the uninterrupted run bit for bit.")]
        pub fn restore<E>(
            config: &$cfg,
            ck: &crate::offpolicy::RunCheckpoint,
            env: E,
            eval_env: E,
            opts: &kestrel_core::TrainOptions,
        ) -> Result<crate::OffPolicyTrainer<E>, crate::AcError>
        where
            E: kestrel_core::Env<Obs = Vec<f32>, Action = Vec<f32>>,
        {
            crate::OffPolicyTrainer::restore_with(config, $setup, ck, env, eval_env, opts)
        }

        #[doc = concat!("Resumes the ", $name, " run in `opts.run_dir` from its last checkpoint \
            and trains to `opts.total_steps`. The result equals an uninterrupted run, bit for bit.")]
        pub fn resume<E>(
            config: &$cfg,
            env: E,
            eval_env: E,
            opts: &kestrel_core::TrainOptions,
        ) -> Result<(crate::Agent, kestrel_core::TrainReport), crate::AcError>
        where
            E: kestrel_core::Env<Obs = Vec<f32>, Action = Vec<f32>>,
        {
            resume_with_callbacks(config, env, eval_env, opts, &mut [])
        }

        #[doc = "[`resume`] with callbacks (progress reporting, early stopping)."]
        pub fn resume_with_callbacks<E>(
            config: &$cfg,
            env: E,
            eval_env: E,
            opts: &kestrel_core::TrainOptions,
            callbacks: &mut [&mut dyn kestrel_core::Callback],
        ) -> Result<(crate::Agent, kestrel_core::TrainReport), crate::AcError>
        where
            E: kestrel_core::Env<Obs = Vec<f32>, Action = Vec<f32>>,
        {
            let mut t = crate::OffPolicyTrainer::resume_with(config, $setup, env, eval_env, opts)?;
            t.run(callbacks)?;
            t.finish()
        }
    };
}
pub(crate) use entry_points;
