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
//! harness's [`evaluate`](kestrel_core::evaluate), and callbacks may stop the run.
//!
//! Random streams (split from `TrainOptions::seed`): `"init"` (networks), `"env"` (episode
//! `k` of the training env is reset with seed `seed("env") + k`), `"warmup"` (random
//! actions), `"exploration"`, `"replay"`, `"update"` (target noise, SAC samples) and
//! `"eval"` (evaluation episode `j` is reset with `seed("eval") + j`).
//!
//! # Exact resume
//!
//! A [`RunCheckpoint`] (kestrel-core's envelope, `run.json`, plus [`AGENT_FILE`] and
//! [`REPLAY_FILE`]) holds the whole state of a run: every network and target network,
//! every optimizer (Adam moments and step count), SAC's log α and its optimizer, the
//! exploration noise state, the update counters (TD3's delayed-update phase, SD3's next
//! pair, SAC's target interval), the replay buffer, the four generators, the loop counters,
//! the logs and the current episode. The env is brought back by resetting the current
//! episode's seed and replaying its actions ([`EpisodeCursor`](kestrel_core::resume::EpisodeCursor)), and the replayed
//! observation is checked bit for bit. A resumed run equals the uninterrupted one bit for
//! bit: same [`TrainReport`](kestrel_core::TrainReport) (up to wall times) and same final weights.
//!
//! ```
//! use kestrel_ac::{td3::Td3Config, trainer, restore};
//! use kestrel_core::TrainOptions;
//!
//! let mut cfg = Td3Config::fast();
//! cfg.off.learning_starts = 50;
//! cfg.off.actor_hidden = vec![8];
//! cfg.off.critic_hidden = vec![8];
//! let opts = TrainOptions { total_steps: 120, eval_every: 60, eval_episodes: 1, ..TrainOptions::default() };
//! let env = kestrel_classic::make_pendulum;
//! let mut t = trainer(&cfg, env(), env(), &opts)?;
//! t.run_until(70, &mut [])?;
//! let ck = t.checkpoint()?; // in a run directory: `write_checkpoint`, then `resume`
//! let mut resumed = restore(&cfg, &ck, env(), env(), &opts)?;
//! resumed.run(&mut [])?;
//! let (_, report) = resumed.finish()?;
//! assert_eq!(report.steps, 120);
//! # Ok::<(), kestrel_ac::AcError>(())
//! ```

use kestrel_core::checkpoint::{CheckpointError, RunCheckpoint};
use kestrel_core::offpolicy::{Experience, OffPolicyAlgorithm, OffPolicyLoop, Schedule, Tick};
use kestrel_core::resume::RngState;
use kestrel_core::{Env, KRng, SeedStream};
use kestrel_nn::{Checkpoint, Parameters};
use kestrel_replay::{Batch, DualGoal, DualGoalConfig, NStep, ReplayConfig, Transition, Uniform};
use rand::Rng;
use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};

use crate::agent::Agent;
use kestrel_core::config;

use crate::common::{AcError, ActionScaler};

/// The settings of the shared off-policy loop (present in every algorithm's config).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[non_exhaustive]
#[serde(deny_unknown_fields)]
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

    /// Checks every field (kestrel-core's rules, as DQN's).
    pub fn validate(&self) -> Result<(), AcError> {
        config::unit("gamma", self.gamma)?;
        config::at_least("buffer_size", self.buffer_size, 1)?;
        config::at_least("batch_size", self.batch_size, 1)?;
        Schedule {
            learning_starts: self.learning_starts,
            train_freq: self.train_freq,
            gradient_steps: self.gradient_steps,
        }
        .validate()?;
        config::layer_sizes("actor_hidden", &self.actor_hidden)?;
        config::layer_sizes("critic_hidden", &self.critic_hidden)?;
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
        let bad = |e: kestrel_replay::ReplayError| -> AcError {
            CheckpointError::corrupt(REPLAY_FILE, e).into()
        };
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
    /// Every part of the training state (networks, target networks, optimizers, noise,
    /// counters) with its name in the checkpoint: one list, which [`save_parts`] writes and
    /// [`load_parts`] reads back, so the two directions cannot drift.
    fn state_parts(&mut self) -> Vec<Part<'_>>;
    /// Checks what [`load_parts`] restored (counters in range).
    fn check_state(&self) -> Result<(), AcError> {
        Ok(())
    }
}

/// One part of a learner's training state, named as it is in the checkpoint (tensor
/// prefixes and metadata keys under `train.`).
pub(crate) enum Part<'a> {
    /// A network (or several): tensors `{prefix}{pytorch name}`.
    Params(String, &'a mut dyn Parameters),
    /// An optimizer's moments and step count.
    Adam(String, &'a mut kestrel_nn::Adam),
    /// A counter or an exploration state, as metadata text.
    Value(&'static str, &'a mut dyn StateValue),
}

/// A value kept in checkpoint metadata, exactly (floats as bits).
pub(crate) trait StateValue {
    /// The value as text.
    fn to_text(&self) -> Result<String, AcError>;
    /// Restores [`StateValue::to_text`].
    fn set_text(&mut self, text: &str) -> Result<(), AcError>;
}

/// A counter of a learner's state, from its metadata text.
fn parse_counter<T: std::str::FromStr>(text: &str) -> Result<T, AcError>
where
    T::Err: std::fmt::Display,
{
    text.parse()
        .map_err(|e| crate::common::ck_msg(format!("counter {text:?}: {e}")))
}

impl StateValue for u64 {
    fn to_text(&self) -> Result<String, AcError> {
        Ok(self.to_string())
    }
    fn set_text(&mut self, text: &str) -> Result<(), AcError> {
        *self = parse_counter(text)?;
        Ok(())
    }
}

impl StateValue for usize {
    fn to_text(&self) -> Result<String, AcError> {
        Ok(self.to_string())
    }
    fn set_text(&mut self, text: &str) -> Result<(), AcError> {
        *self = parse_counter(text)?;
        Ok(())
    }
}

/// Writes every part into `ck`.
pub(crate) fn save_parts(parts: Vec<Part<'_>>, ck: &mut Checkpoint) -> Result<(), AcError> {
    for part in parts {
        match part {
            Part::Params(prefix, net) => ck.add_params(&prefix, &*net)?,
            Part::Adam(prefix, adam) => ck.add_adam(&prefix, adam)?,
            Part::Value(key, v) => ck.set_metadata(key, v.to_text()?),
        }
    }
    Ok(())
}

/// Restores every part from `ck`, naming the part that fails.
pub(crate) fn load_parts(parts: Vec<Part<'_>>, ck: &Checkpoint) -> Result<(), AcError> {
    for part in parts {
        match part {
            Part::Params(prefix, net) => {
                ck.restore_params(&prefix, net).map_err(ck_err(&prefix))?;
            }
            Part::Adam(prefix, adam) => {
                ck.restore_adam(&prefix, adam).map_err(ck_err(&prefix))?;
            }
            Part::Value(key, v) => v.set_text(meta(ck, key)?)?,
        }
    }
    Ok(())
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
}

impl Setup {
    /// A setup with a uniform one-step buffer.
    pub fn uniform(
        algo: &'static str,
        learner: Box<dyn Learner>,
        off: &OffPolicyConfig,
    ) -> Result<Self, AcError> {
        Ok(Self {
            algo,
            learner,
            off: off.clone(),
            replay: ReplaySpec::Uniform,
            nstep: NStep::new(1, off.gamma)?,
        })
    }
}

/// How an algorithm module builds its [`Setup`] from its config.
pub(crate) type MakeSetup<C> = fn(&C, &EnvDims, SeedStream) -> Result<Setup, AcError>;

pub(crate) fn to_json<T: Serialize + ?Sized>(v: &T) -> Result<String, AcError> {
    serde_json::to_string(v).map_err(|e| CheckpointError::corrupt(AGENT_FILE, e).into())
}

pub(crate) fn meta<'a>(ck: &'a Checkpoint, key: &str) -> Result<&'a str, AcError> {
    ck.metadata(key)
        .ok_or_else(|| crate::common::ck_msg(format!("missing metadata `{key}`")))
}

pub(crate) fn parse_meta<T: DeserializeOwned>(ck: &Checkpoint, key: &str) -> Result<T, AcError> {
    Ok(kestrel_core::checkpoint::parse_json(
        AGENT_FILE,
        key,
        ck.metadata(key),
    )?)
}

/// Wraps an error of a checkpoint part into [`AcError::Checkpoint`], naming the part and
/// keeping the cause.
pub(crate) fn ck_err(what: &str) -> impl FnOnce(kestrel_nn::NnError) -> AcError + '_ {
    move |e| CheckpointError::corrupt(format!("{AGENT_FILE} ({what})"), e).into()
}

/// File names of a run checkpoint inside the run directory's `checkpoint/` folder, beside
/// `run.json`: the agent plus the learner state (a safetensors file that [`Agent::load`]
/// also reads) ...
pub const AGENT_FILE: &str = "agent.safetensors";
/// ... and the replay buffer's binary dump.
pub const REPLAY_FILE: &str = "replay.bin";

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

/// An actor-critic algorithm of this crate as kestrel-core's shared loop runs it: the
/// learner (networks, optimizers, noise), its replay buffer, the minibatch, the loop's
/// four generators (`"warmup"`, `"exploration"`, `"replay"`, `"update"`) and the action
/// scaling. `C` is the algorithm's config.
pub struct ActorCritic<C> {
    config: C,
    algo: &'static str,
    learner: Box<dyn Learner>,
    off: OffPolicyConfig,
    dims: EnvDims,
    buffer: Buffer,
    batch: Batch,
    rngs: Rngs,
    /// The last action in `[-1, 1]` units (what the buffer stores).
    unit: Vec<f32>,
}

impl<C> std::fmt::Debug for ActorCritic<C> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ActorCritic")
            .field("algo", &self.algo)
            .field("buffer_len", &self.buffer.len())
            .finish_non_exhaustive()
    }
}

/// A training run of an actor-critic algorithm: the shared loop over [`ActorCritic`].
pub type OffPolicyTrainer<C, E> = OffPolicyLoop<ActorCritic<C>, E>;

/// The envs every actor-critic learner trains on: flat `f32` observations, box actions.
pub trait ContinuousEnv: Env<Obs = Vec<f32>, Action = Vec<f32>> {}
impl<E: Env<Obs = Vec<f32>, Action = Vec<f32>>> ContinuousEnv for E {}

impl<C: Serialize + Clone> ActorCritic<C> {
    /// Builds the algorithm `make` sets up from `config`, for `env`'s spaces.
    pub(crate) fn build<E: ContinuousEnv>(
        config: &C,
        make: MakeSetup<C>,
        env: &E,
        seeds: SeedStream,
    ) -> Result<Self, AcError> {
        let dims = EnvDims::of(env)?;
        let setup = make(config, &dims, seeds)?;
        setup.off.validate()?;
        let (od, ad) = (dims.obs_dim, dims.act_dim());
        Ok(Self {
            config: config.clone(),
            algo: setup.algo,
            learner: setup.learner,
            buffer: Buffer::new(&setup.replay, setup.off.buffer_size, od, ad, setup.nstep)?,
            batch: Batch::new(setup.off.batch_size, od, ad),
            off: setup.off,
            dims,
            rngs: Rngs::new(seeds),
            unit: Vec::new(),
        })
    }

    /// Elements in the replay buffer.
    pub fn buffer_len(&self) -> usize {
        self.buffer.len()
    }
}

impl<C: Serialize> OffPolicyAlgorithm for ActorCritic<C> {
    type Action = Vec<f32>;
    type Agent = Agent;
    type Config = C;
    type Error = AcError;

    fn name(&self) -> &'static str {
        self.algo
    }

    fn config(&self) -> &C {
        &self.config
    }

    fn schedule(&self) -> Schedule {
        Schedule {
            learning_starts: self.off.learning_starts,
            train_freq: self.off.train_freq,
            gradient_steps: self.off.gradient_steps,
        }
    }

    /// Uniform in `[-1, 1]` during warm-up, then the learner's exploring action; rescaled
    /// to the env's bounds.
    fn act(&mut self, obs: &[f32], tick: Tick) -> Result<Vec<f32>, AcError> {
        let ad = self.dims.act_dim();
        let unit: Vec<f32> = if tick.warmup {
            (0..ad)
                .map(|_| self.rngs.warm.random_range(-1.0f32..=1.0))
                .collect()
        } else {
            self.learner.explore(obs, &mut self.rngs.explore)?
        };
        if unit.len() != ad || unit.iter().any(|v| !v.is_finite()) {
            return Err(AcError::NonFinite {
                what: "action",
                step: tick.step,
            });
        }
        let action = self.dims.scaler.to_env(&unit);
        self.unit = unit;
        Ok(action)
    }

    fn greedy(&mut self, obs: &[f32]) -> Result<Vec<f32>, AcError> {
        Ok(self.dims.scaler.to_env(&self.learner.greedy(obs)?))
    }

    /// Stores the transition with the action in `[-1, 1]` units.
    fn observe(&mut self, e: &Experience<'_, Vec<f32>>) -> Result<(), AcError> {
        self.learner.observe(e.obs, &self.unit, e.next_obs);
        self.buffer.push(&Transition {
            obs: e.obs,
            action: &self.unit,
            reward: e.reward as f32,
            next_obs: e.next_obs,
            terminated: e.terminated,
            truncated: e.truncated,
        })
    }

    /// The dual-goal buffers of I-TD3 and ETGL file the episode by its outcome.
    fn end_episode(&mut self, success: Option<bool>) {
        self.buffer.end_episode(success.unwrap_or(false), true);
    }

    fn start_episode(&mut self) {
        self.learner.episode_start();
    }

    fn ready(&self) -> bool {
        self.buffer.len() > 0
    }

    fn learn(&mut self, step: u64) -> Result<(), AcError> {
        self.buffer
            .sample_into(&mut self.batch, &mut self.rngs.replay)?;
        if let Some(td) = self
            .learner
            .update(&self.batch, step, &mut self.rngs.update)?
        {
            self.buffer.update_priorities(&self.batch, &td)?;
        }
        Ok(())
    }

    fn agent(&self) -> Agent {
        self.learner.to_agent(&self.dims.scaler)
    }

    fn save_policy(&self, dir: &std::path::Path) -> Result<bool, AcError> {
        self.agent().save(dir.join(AGENT_FILE))?;
        Ok(true)
    }

    fn snapshot(&mut self, ck: &mut RunCheckpoint) -> Result<(), AcError> {
        let mut c = self.agent().to_checkpoint()?;
        save_parts(self.learner.state_parts(), &mut c)?;
        c.set_metadata("train.rngs", to_json(&self.rngs.states())?);
        ck.add_part(AGENT_FILE, c.to_bytes()?);
        ck.add_part(REPLAY_FILE, self.buffer.to_bytes());
        Ok(())
    }

    fn restore(&mut self, ck: &RunCheckpoint) -> Result<(), AcError> {
        let c = Checkpoint::from_bytes(ck.part(AGENT_FILE)?).map_err(ck_err("safetensors"))?;
        let buffer = self.buffer.decode_like(ck.part(REPLAY_FILE)?)?;
        if buffer_dims(&buffer) != (self.dims.obs_dim, self.dims.act_dim()) {
            return Err(CheckpointError::mismatch(
                "replay dimensions (obs, action)",
                format!("{:?}", buffer_dims(&buffer)),
                format!("{:?}", (self.dims.obs_dim, self.dims.act_dim())),
            )
            .into());
        }
        load_parts(self.learner.state_parts(), &c)?;
        self.learner.check_state()?;
        self.rngs = Rngs::restore(&parse_meta(&c, "train.rngs")?)?;
        self.buffer = buffer;
        Ok(())
    }
}

fn buffer_dims(b: &Buffer) -> (usize, usize) {
    match b {
        Buffer::Uniform(u) => (u.storage().config().obs_dim, u.storage().config().act_dim),
        Buffer::Dual(d) => (d.config().obs_dim, d.config().act_dim),
    }
}
