//! The training loop shared by PPO and TRPO, with exact resume.
//!
//! Both learners alternate the same two phases: collect `n_steps` steps of every env copy
//! with the current policy, then update from that rollout. Only the update (and which
//! optimizer it owns) differs; it is the [`Algorithm`] trait, implemented by
//! [`PpoConfig`](crate::PpoConfig) and [`TrpoConfig`](crate::TrpoConfig). The settings
//! both share (env copies, rollout length, γ, GAE λ, observation normalization, networks)
//! are one [`RolloutConfig`], the `rollout` field (`[rollout]` table) of each.
//! [`PgTrainer`] owns everything else: the vector env, the networks, observation
//! normalization, the generators, evaluation, callbacks, the run directory and checkpoints.
//!
//! ## Exact resume
//!
//! Checkpoints are taken at rollout boundaries (between updates), where an on-policy
//! learner holds no rollout data. The envs are then mid-episode; the vector env runs in
//! [seeded-episode mode](VecEnv::seed_every_episode) (episode `k` of copy `i` is reset
//! with `copy_seed(seed("env"), i) + k`) and every copy's actions since its last reset are
//! kept in an [`EpisodeCursor`], so a fresh vector env is brought back to the same point
//! by [`VecEnv::restore_episodes`], which checks the observations bit for bit. A checkpoint
//! (kestrel-core's envelope `run.json`, with the loop state, and one safetensors file,
//! [`CHECKPOINT_FILE`]) holds the policy and value networks
//! (PyTorch names, loadable by [`PgAgent::load`]), the optimizer's moments and step count,
//! the observation-normalization statistics, both generators (actions, minibatches), the
//! loop counters, the cursors and the run log. A resumed run equals the uninterrupted one
//! bit for bit: same weights, same episodes, same evaluations (wall times aside).
//!
//! ```no_run
//! use kestrel_classic::make_cartpole;
//! use kestrel_core::TrainOptions;
//! use kestrel_pg::PpoConfig;
//!
//! let opts = TrainOptions {
//!     run_dir: Some("runs/a".into()),
//!     checkpoint_every: 10_000,
//!     ..TrainOptions::default()
//! };
//! // First process: trains, writing `runs/a/checkpoint/` (model.safetensors, then run.json)
//! // at the first rollout boundary after every 10 k steps (and at the end).
//! let config = PpoConfig::cartpole();
//! let _ = kestrel_pg::train(&config, make_cartpole(), make_cartpole(), &opts);
//! // After an interruption: continues from the last checkpoint to `opts.total_steps`.
//! let (agent, report) = kestrel_pg::resume(&config, make_cartpole(), make_cartpole(), &opts)?;
//! # Ok::<(), kestrel_pg::PgError>(())
//! ```

use std::time::Instant;

use kestrel_core::checkpoint::{CheckpointError, RunCheckpoint, RunEnvelope, read_episode_log};
use kestrel_core::harness::{Callbacks, EpisodeRecord, EvalError, try_evaluate};
use kestrel_core::offpolicy::read_run_checkpoint;
use kestrel_core::resume::{EpisodeCursor, RngState, RunLog};
use kestrel_core::vector::VecEnv;
use kestrel_core::{
    Callback, Control, Env, EvalRecord, KRng, RunDir, SeedStream, TrainOptions, TrainReport, config,
};
use kestrel_nn::{Adam, Checkpoint, Tensor};
use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};

use crate::dist::Head;
use crate::error::{PgError, Result, ensure};
use crate::policy::{ActorCritic, NetConfig, ObsLayout, ObsNorm, PgAction, PgAgent};
use crate::rollout::{Rollout, clone_vec, finite};

/// The checkpoint file inside the run directory's `checkpoint/` folder.
pub const CHECKPOINT_FILE: &str = "model.safetensors";

/// The settings PPO and TRPO share, with the same meaning and the same SB3 / sb3-contrib
/// defaults: what the loop reads (env copies, rollout length, observation normalization,
/// network sizes) and the return estimator of both updates (γ, GAE λ). A `[rollout]` table
/// in a config file.
///
/// The optimizer's learning rate and minibatch size are not here: PPO's drive both
/// networks and the clipped objective (SB3: 3e-4, 64), TRPO's only the value regression
/// (sb3-contrib: 1e-3, 128), so each algorithm's config keeps its own.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[non_exhaustive]
#[serde(deny_unknown_fields)]
pub struct RolloutConfig {
    /// Parallel envs (SB3: 1).
    pub n_envs: usize,
    /// Steps per env per rollout (SB3: 2048).
    pub n_steps: usize,
    /// Discount γ (SB3: 0.99).
    pub gamma: f32,
    /// GAE λ (SB3: 0.95).
    pub gae_lambda: f32,
    /// Normalize observations with running statistics (SB3 `VecNormalize`; default off).
    pub normalize_obs: bool,
    /// Networks (SB3: 64-64 tanh, orthogonal init, log σ = 0).
    pub net: NetConfig,
}

impl Default for RolloutConfig {
    fn default() -> Self {
        Self {
            n_envs: 1,
            n_steps: 2048,
            gamma: 0.99,
            gae_lambda: 0.95,
            normalize_obs: false,
            net: NetConfig::default(),
        }
    }
}

impl RolloutConfig {
    /// Checks every field, naming the first one out of range by its path in the
    /// algorithm's config (`rollout.gamma`).
    pub fn validate(&self) -> Result<()> {
        // kestrel-core's rules, as every learner of every family applies them.
        config::at_least("rollout.n_envs", self.n_envs, 1)?;
        config::at_least("rollout.n_steps", self.n_steps, 1)?;
        config::unit("rollout.gamma", self.gamma)?;
        config::unit("rollout.gae_lambda", self.gae_lambda)?;
        ensure(
            !self.net.hidden.contains(&0),
            "rollout.net.hidden",
            format!("{:?}", self.net.hidden),
            "positive widths",
        )?;
        Ok(())
    }
}

/// What distinguishes PPO from TRPO inside the shared loop: the optimizer and the update
/// after each rollout; the settings the loop reads are the shared [`RolloutConfig`].
pub trait Algorithm: Clone + Serialize + DeserializeOwned {
    /// `"ppo"` or `"trpo"`: names the learner in logs and checkpoints.
    const NAME: &'static str;
    /// Checks every field.
    fn validate(&self) -> Result<()>;
    /// The shared rollout settings (env copies, rollout length, γ, λ, observation
    /// normalization, networks).
    fn rollout(&self) -> &RolloutConfig;
    /// The optimizer of a fresh model (PPO: Adam over both networks; TRPO: Adam over the
    /// value network only, the policy moves by natural-gradient steps).
    fn optimizer(&self, model: &ActorCritic) -> Result<Adam>;
    /// Called before each rollout with `1 − steps / total_steps` (learning-rate schedules).
    fn before_rollout(&self, _adam: &mut Adam, _progress_remaining: f64) -> Result<()> {
        Ok(())
    }
    /// One update from a rollout. `step` (env steps so far) names the step of a
    /// non-finite error.
    fn update(
        &self,
        model: &mut ActorCritic,
        adam: &mut Adam,
        rollout: &Rollout,
        rng: &mut KRng,
        step: u64,
    ) -> Result<()>;
}

/// Loop counters, the envs' current episodes and the logs (serialized into checkpoints;
/// floats as bits).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(bound = "")]
struct Progress<A> {
    steps: u64,
    updates: u64,
    episodes: u64,
    next_eval: u64,
    next_ckpt: u64,
    stopped: bool,
    cursors: Vec<EpisodeCursor<A>>,
    /// Evaluations so far (the episode log stays in the run directory's progress.csv).
    log: RunLog,
    /// Episodes already written to progress.csv.
    episodes_logged: u64,
}

/// A PPO or TRPO training run: create it with [`PgTrainer::new`] (or rebuild it from a
/// checkpoint with [`PgTrainer::restore`]), drive it with [`PgTrainer::run`] or
/// [`PgTrainer::run_updates`], and end it with [`PgTrainer::finish`].
pub struct PgTrainer<E: Env, C> {
    config: C,
    venv: VecEnv<E>,
    eval_env: E,
    head: Head,
    model: ActorCritic,
    adam: Adam,
    norm: Option<ObsNorm>,
    act_rng: KRng,
    mb_rng: KRng,
    /// The envs' current observations, as the envs returned them.
    raw_obs: Vec<Vec<f32>>,
    /// The same, normalized (what the networks see).
    obs: Vec<Vec<f32>>,
    opts: TrainOptions,
    seeds: SeedStream,
    run: Option<RunDir>,
    start: Instant,
    wall_offset: f64,
    s: Progress<E::Action>,
    episodes: Vec<EpisodeRecord>,
}

impl<E: Env, C: std::fmt::Debug> std::fmt::Debug for PgTrainer<E, C> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("PgTrainer")
            .field("algo", &self.config)
            .field("steps", &self.s.steps)
            .field("updates", &self.s.updates)
            .finish_non_exhaustive()
    }
}

fn json(v: &impl Serialize) -> Result<String> {
    serde_json::to_string(v).map_err(|e| CheckpointError::corrupt(CHECKPOINT_FILE, e).into())
}

fn parse_meta<T: DeserializeOwned>(ck: &Checkpoint, key: &str) -> Result<T> {
    Ok(kestrel_core::checkpoint::parse_json(
        CHECKPOINT_FILE,
        key,
        ck.metadata(key),
    )?)
}

fn normalized(norm: Option<&ObsNorm>, o: &[f32]) -> Vec<f32> {
    match norm {
        Some(n) => {
            let mut out = Vec::with_capacity(o.len());
            n.normalize_into(o, &mut out);
            out
        }
        None => o.to_vec(),
    }
}

/// The number of env copies of the run a checkpoint holds (a vector env of that many
/// copies restores it).
pub fn checkpoint_n_envs(ck: &RunCheckpoint) -> Result<usize> {
    #[derive(serde::Deserialize)]
    struct Copies {
        cursors: Vec<serde_json::Value>,
    }
    let c: Copies = ck.envelope()?.state()?;
    Ok(c.cursors.len())
}

impl<E, C> PgTrainer<E, C>
where
    E: Env<Obs = Vec<f32>> + Send,
    E::Action: PgAction,
    C: Algorithm,
{
    /// Sets up a run on `venv` (its length overrides the config's `rollout.n_envs`; it is put in
    /// seeded-episode mode): builds the networks from the env's spaces, resets the envs
    /// and (with `opts.run_dir`) creates the run directory with `config.toml`.
    pub fn new(config: &C, venv: VecEnv<E>, eval_env: E, opts: &TrainOptions) -> Result<Self> {
        config.validate()?;
        let seeds = SeedStream::new(opts.seed);
        let mut venv = venv.seed_every_episode();
        let head = <E::Action as PgAction>::head_for(venv.action_space())?;
        let layout = ObsLayout::from_space(venv.observation_space())?;
        let model = ActorCritic::with_layout(
            &layout,
            head,
            &config.rollout().net,
            seeds.seed("policy-init"),
            seeds.seed("value-init"),
        )?;
        let adam = config.optimizer(&model)?;
        let raw_obs = venv.reset(Some(seeds.seed("env")))?;
        let obs_dim = layout.flat_dim();
        let mut norm = config
            .rollout()
            .normalize_obs
            .then(|| ObsNorm::new(obs_dim));
        for o in &raw_obs {
            if o.len() != obs_dim {
                return Err(PgError::Length {
                    what: "observation",
                    expected: obs_dim,
                    got: o.len(),
                });
            }
            if let Some(n) = &mut norm {
                n.update(o)?;
            }
        }
        let obs = raw_obs
            .iter()
            .map(|o| normalized(norm.as_ref(), o))
            .collect();
        let run = match &opts.run_dir {
            Some(p) => Some(RunDir::create(p, config)?),
            None => None,
        };
        let n = venv.len();
        Ok(Self {
            config: config.clone(),
            venv,
            eval_env,
            head,
            model,
            adam,
            norm,
            act_rng: seeds.rng("action"),
            mb_rng: seeds.rng("minibatch"),
            raw_obs,
            obs,
            opts: opts.clone(),
            seeds,
            run,
            start: Instant::now(),
            wall_offset: 0.0,
            s: Progress {
                steps: 0,
                updates: 0,
                episodes: 0,
                next_eval: opts.eval_every,
                next_ckpt: opts.checkpoint_every,
                stopped: false,
                cursors: vec![EpisodeCursor::new(); n],
                log: RunLog::new(),
                episodes_logged: 0,
            },
            episodes: Vec::new(),
        })
    }

    /// Rebuilds a run from its checkpoint, with a fresh vector env of as many copies
    /// ([`checkpoint_n_envs`]) and a fresh eval env. `config`, `opts.seed` and the spaces
    /// must be the run's; each mismatch is an error naming it. `opts.run_dir`, if set, is
    /// reopened: rows logged after the checkpoint are dropped and the episode log is read
    /// back. Going on from here equals the uninterrupted run bit for bit.
    pub fn restore(
        config: &C,
        ck: &RunCheckpoint,
        venv: VecEnv<E>,
        eval_env: E,
        opts: &TrainOptions,
    ) -> Result<Self> {
        config.validate()?;
        let envelope = ck.verify(
            C::NAME,
            opts.seed,
            &json(config)?,
            &format!("{:?}", venv.observation_space()),
            &format!("{:?}", venv.action_space()),
        )?;
        let progress: Progress<E::Action> = envelope.state()?;
        let model_ck = Checkpoint::from_bytes(ck.part(CHECKPOINT_FILE)?)
            .map_err(|e| CheckpointError::corrupt(CHECKPOINT_FILE, e))?;
        let agent = PgAgent::<E::Action>::from_checkpoint(&model_ck, 0)?;
        let model = agent.model;
        let mut adam = config.optimizer(&model)?;
        model_ck
            .restore_adam("adam.", &mut adam)
            .map_err(|e| CheckpointError::corrupt(format!("{CHECKPOINT_FILE} (optimizer)"), e))?;
        let act_rng = parse_meta::<RngState>(&model_ck, "train.act_rng")?.restore()?;
        let mb_rng = parse_meta::<RngState>(&model_ck, "train.mb_rng")?.restore()?;
        let seeds = SeedStream::new(opts.seed);
        let mut venv = venv.seed_every_episode();
        let raw_obs = venv.restore_episodes(seeds.seed("env"), &progress.cursors)?;
        let norm = agent.obs_norm;
        let obs = raw_obs
            .iter()
            .map(|o| normalized(norm.as_ref(), o))
            .collect();
        let (run, episodes) = match &opts.run_dir {
            Some(dir) => (
                Some(RunDir::resume_at(dir, progress.steps)?),
                read_episode_log(&dir.join("progress.csv"), progress.episodes_logged)?,
            ),
            None => (None, Vec::new()),
        };
        Ok(Self {
            head: model.pi.head,
            config: config.clone(),
            venv,
            eval_env,
            model,
            adam,
            norm,
            act_rng,
            mb_rng,
            raw_obs,
            obs,
            opts: opts.clone(),
            seeds,
            run,
            start: Instant::now(),
            wall_offset: envelope.wall_time(),
            s: progress,
            episodes,
        })
    }

    /// The config.
    pub fn config(&self) -> &C {
        &self.config
    }

    /// The networks.
    pub fn model(&self) -> &ActorCritic {
        &self.model
    }

    /// Env steps taken so far.
    pub fn steps(&self) -> u64 {
        self.s.steps
    }

    /// Updates done so far.
    pub fn updates(&self) -> u64 {
        self.s.updates
    }

    /// True when the budget is spent or a callback stopped the run.
    pub fn done(&self) -> bool {
        self.s.stopped || self.s.steps >= self.opts.total_steps
    }

    /// Trains until the budget is spent or `callback` stops the run.
    pub fn run(&mut self, callback: &mut dyn Callback) -> Result<()> {
        while self.update_once(callback)? {}
        Ok(())
    }

    /// Runs at most `n` more rollout-and-update rounds (fewer if the run ends first).
    pub fn run_updates(&mut self, n: u64, callback: &mut dyn Callback) -> Result<()> {
        for _ in 0..n {
            if !self.update_once(callback)? {
                break;
            }
        }
        Ok(())
    }

    /// One rollout and one update; then a checkpoint if one is due. Returns false (doing
    /// nothing) if the run is done, or if a callback stopped it during the rollout (whose
    /// data is then dropped).
    fn update_once(&mut self, cb: &mut dyn Callback) -> Result<bool> {
        if self.done() {
            return Ok(false);
        }
        let pr = 1.0 - self.s.steps as f64 / self.opts.total_steps.max(1) as f64;
        self.config.before_rollout(&mut self.adam, pr)?;
        let Some(rollout) = self.collect(self.config.rollout().n_steps, cb)? else {
            return Ok(false);
        };
        self.config.update(
            &mut self.model,
            &mut self.adam,
            &rollout,
            &mut self.mb_rng,
            self.s.steps,
        )?;
        self.s.updates += 1;
        if self.opts.checkpoint_every > 0 && self.s.steps >= self.s.next_ckpt {
            while self.s.next_ckpt <= self.s.steps {
                self.s.next_ckpt += self.opts.checkpoint_every;
            }
            if self.run.is_some() {
                self.write_checkpoint()?;
            }
        }
        Ok(true)
    }

    /// Collects `n_steps` steps of every env copy with the current policy, logging
    /// finished episodes and evaluating when due. Returns `None` if a callback stopped the
    /// run during collection.
    fn collect(&mut self, n_steps: usize, cb: &mut dyn Callback) -> Result<Option<Rollout>> {
        let n = self.venv.len();
        let d = self.model.obs_dim();
        let ad = self.head.action_dim();
        let len = n_steps * n;
        let mut r = Rollout {
            n_envs: n,
            obs_dim: d,
            act_dim: ad,
            obs: Vec::with_capacity(len * d),
            actions: Vec::with_capacity(len * ad),
            log_probs: Vec::with_capacity(len),
            values: Vec::with_capacity(len),
            rewards: Vec::with_capacity(len),
            terminated: Vec::with_capacity(len),
            truncated: Vec::with_capacity(len),
            final_values: vec![0.0; len],
            last_values: vec![0.0; n],
        };
        let space = self.venv.action_space().clone();
        for t in 0..n_steps {
            let x = Tensor::from_vec(&[n, d], self.obs.concat())?;
            let (out, v) = self.model.predict(&x)?;
            let ls = self.model.pi.log_std.value.data();
            let mut flat = Vec::with_capacity(n * ad);
            let mut acts = Vec::with_capacity(n);
            for i in 0..n {
                let s = self.head.sample(out.row(i), ls, &mut self.act_rng);
                acts.push(<E::Action as PgAction>::from_flat(&s, &space));
                flat.extend_from_slice(&s);
            }
            let lp = self.head.log_prob(&out, ls, &flat);
            r.obs.extend_from_slice(x.data());
            r.actions.extend_from_slice(&flat);
            r.log_probs.extend_from_slice(&lp);
            r.values.extend_from_slice(v.data());
            let vs = self.venv.step(&acts)?;
            if let Some(nm) = &mut self.norm {
                for o in &vs.obs {
                    nm.update(o)?;
                }
            }
            let mut fin_rows = Vec::new();
            let mut fin_idx = Vec::new();
            for i in 0..n {
                finite("reward", self.s.steps, vs.rewards[i])?;
                r.rewards.push(vs.rewards[i] as f32);
                r.terminated.push(vs.terminated[i]);
                r.truncated.push(vs.truncated[i]);
                if vs.truncated[i]
                    && !vs.terminated[i]
                    && let Some(f) = &vs.final_obs[i]
                {
                    fin_rows.extend(normalized(self.norm.as_ref(), f));
                    fin_idx.push(t * n + i);
                }
            }
            if !fin_idx.is_empty() {
                let fx = Tensor::from_vec(&[fin_idx.len(), d], fin_rows)?;
                let fv = self.model.values(&fx)?;
                for (j, &k) in fin_idx.iter().enumerate() {
                    r.final_values[k] = fv.data()[j];
                }
            }
            for (i, o) in vs.obs.into_iter().enumerate() {
                self.obs[i] = normalized(self.norm.as_ref(), &o);
                self.raw_obs[i] = o;
            }
            for (i, act) in acts.iter().enumerate() {
                self.s.steps += 1;
                let cursor = &mut self.s.cursors[i];
                cursor.record_step(act, vs.rewards[i]);
                if vs.terminated[i] || vs.truncated[i] {
                    let (ret, length) = cursor.end_episode();
                    let rec = EpisodeRecord::new(
                        self.s.steps,
                        self.s.episodes,
                        ret,
                        length,
                        vs.infos[i].success(),
                        self.wall(),
                    )
                    .with_progress(vs.infos[i].get(kestrel_core::Info::PROGRESS));
                    self.s.episodes += 1;
                    if let Some(run) = &mut self.run {
                        run.log_episode(&rec)?;
                        self.s.episodes_logged += 1;
                    }
                    if cb.on_episode(&rec) == Control::Stop {
                        self.s.stopped = true;
                    }
                    self.episodes.push(rec);
                }
                if cb.on_step(self.s.steps) == Control::Stop {
                    self.s.stopped = true;
                }
            }
            if self.opts.eval_every > 0 && self.s.steps >= self.s.next_eval {
                while self.s.next_eval <= self.s.steps {
                    self.s.next_eval += self.opts.eval_every;
                }
                self.eval(cb)?;
            }
            if self.s.stopped {
                return Ok(None);
            }
        }
        let x = Tensor::from_vec(&[n, d], self.obs.concat())?;
        r.last_values = self.model.values(&x)?.into_vec();
        Ok(Some(r))
    }

    fn wall(&self) -> f64 {
        self.wall_offset + self.start.elapsed().as_secs_f64()
    }

    /// Evaluates the deterministic policy on the eval env (episodes seeded
    /// `seed("eval") + j`, so every evaluation is independent of the ones before).
    fn eval(&mut self, cb: &mut dyn Callback) -> Result<()> {
        let space = self.eval_env.action_space().clone();
        let head = self.head;
        let norm = self.norm.clone();
        let model = &mut self.model;
        let mut buf = Vec::new();
        let rec = try_evaluate(
            &mut self.eval_env,
            |o: &Vec<f32>| -> Result<E::Action> {
                if let Some(nm) = &norm {
                    nm.normalize_into(o, &mut buf);
                } else {
                    buf.clear();
                    buf.extend_from_slice(o);
                }
                let x = Tensor::from_slice(&[1, buf.len()], &buf)?;
                let out = model.pi.net.predict(&x)?;
                Ok(<E::Action as PgAction>::from_flat(
                    &head.mode(out.row(0)),
                    &space,
                ))
            },
            self.opts.eval_episodes,
            self.seeds.seed("eval"),
            self.s.steps,
        )
        .map_err(|e| match e {
            EvalError::Policy(e) => e,
            EvalError::Env(e) => PgError::Env(e),
        })?;
        self.log_eval(&rec, cb)
    }

    fn log_eval(&mut self, rec: &EvalRecord, cb: &mut dyn Callback) -> Result<()> {
        if let Some(run) = &mut self.run {
            run.log_eval(rec)?;
        }
        if self.opts.verbose {
            println!(
                "[{}] step {:>8}  eval return {:>9.2} ± {:>7.2}  ({:.1} s)",
                C::NAME,
                rec.step,
                rec.mean_return,
                rec.std_return,
                self.wall()
            );
        }
        if cb.on_eval(rec) == Control::Stop {
            self.s.stopped = true;
        }
        self.s.log.push_eval(rec);
        Ok(())
    }

    /// The current policy as an agent (frozen normalization statistics).
    pub fn agent(&self) -> Result<PgAgent<E::Action>> {
        PgAgent::new(
            self.model.clone(),
            self.norm.clone(),
            self.venv.action_space().clone(),
            C::NAME,
            self.seeds.seed("eval"),
        )
    }

    /// What the run has done so far.
    pub fn report(&self) -> TrainReport {
        TrainReport::new(
            self.s.steps,
            self.s.episodes,
            self.s.log.evals(),
            self.episodes.clone(),
            self.wall(),
            self.s.stopped,
        )
    }

    /// The whole run state: one part, [`CHECKPOINT_FILE`] (the agent's weights and
    /// metadata, so that [`PgAgent::load`] reads it, the optimizer and both generators),
    /// and kestrel-core's envelope with the loop state.
    pub fn checkpoint(&self) -> Result<RunCheckpoint> {
        let mut ck = self.agent()?.to_checkpoint()?;
        ck.add_adam("adam.", &self.adam)?;
        ck.set_metadata("train.act_rng", json(&RngState::of(&self.act_rng))?);
        ck.set_metadata("train.mb_rng", json(&RngState::of(&self.mb_rng))?);
        let mut progress = self.s.clone();
        for (c, o) in progress.cursors.iter_mut().zip(&self.raw_obs) {
            c.set_obs(o);
        }
        let mut run = RunCheckpoint::new();
        run.add_part(CHECKPOINT_FILE, ck.to_bytes()?);
        let state = serde_json::to_value(&progress)
            .map_err(|e| CheckpointError::corrupt("run.json (state)", e))?;
        let mut envelope = RunEnvelope::new(
            C::NAME,
            self.opts.seed,
            json(&self.config)?,
            format!("{:?}", self.venv.observation_space()),
            format!("{:?}", self.venv.action_space()),
            state,
        );
        envelope.wall_bits = self.wall().to_bits();
        run.seal(envelope)?;
        Ok(run)
    }

    /// Writes the checkpoint into the run directory (the part, then `run.json`, each
    /// atomically).
    pub fn write_checkpoint(&self) -> Result<()> {
        let Some(run) = &self.run else {
            return Err(CheckpointError::NoRunDir.into());
        };
        self.checkpoint()?.write(run.path())?;
        Ok(())
    }

    /// Ends the run: a final evaluation (if evaluations are on, none ran at this step and
    /// no callback stopped the run), the final checkpoint (with a run directory), and the
    /// agent with the report.
    pub fn finish(
        mut self,
        callback: &mut dyn Callback,
    ) -> Result<(PgAgent<E::Action>, TrainReport)> {
        let evaluated_now = self
            .s
            .log
            .evals()
            .last()
            .is_some_and(|e| e.step == self.s.steps);
        if self.opts.eval_every > 0 && !evaluated_now && !self.s.stopped {
            self.eval(callback)?;
        }
        if self.run.is_some() {
            self.write_checkpoint()?;
        }
        Ok((self.agent()?, self.report()))
    }
}

// ---------------------------------------------------------------------------------------
// The entry points: the same family as kestrel-core's off-policy ones
// ---------------------------------------------------------------------------------------

/// A new run of `config` (PPO or TRPO) on `config.rollout().n_envs` clones of `env`.
pub fn trainer<C, E>(
    config: &C,
    env: E,
    eval_env: E,
    opts: &TrainOptions,
) -> Result<PgTrainer<E, C>>
where
    E: Env<Obs = Vec<f32>> + Clone + Send,
    E::Action: PgAction,
    C: Algorithm,
{
    config.validate()?;
    PgTrainer::new(
        config,
        clone_vec(env, config.rollout().n_envs)?,
        eval_env,
        opts,
    )
}

/// Trains `config` on `config.rollout().n_envs` clones of `env`, evaluating on `eval_env`.
pub fn train<C, E>(
    config: &C,
    env: E,
    eval_env: E,
    opts: &TrainOptions,
) -> Result<(PgAgent<E::Action>, TrainReport)>
where
    E: Env<Obs = Vec<f32>> + Clone + Send,
    E::Action: PgAction,
    C: Algorithm,
{
    train_with_callbacks(config, env, eval_env, opts, &mut [])
}

/// [`train`] with callbacks (early stopping, progress).
pub fn train_with_callbacks<C, E>(
    config: &C,
    env: E,
    eval_env: E,
    opts: &TrainOptions,
    callbacks: &mut [&mut dyn Callback],
) -> Result<(PgAgent<E::Action>, TrainReport)>
where
    E: Env<Obs = Vec<f32>> + Clone + Send,
    E::Action: PgAction,
    C: Algorithm,
{
    let mut t = trainer(config, env, eval_env, opts)?;
    let mut cb = Callbacks(callbacks);
    t.run(&mut cb)?;
    t.finish(&mut cb)
}

/// [`train_with_callbacks`] on a vector env built by the caller (its length overrides
/// `config.rollout().n_envs`).
pub fn train_vec<C, E>(
    config: &C,
    venv: VecEnv<E>,
    eval_env: E,
    opts: &TrainOptions,
    callbacks: &mut [&mut dyn Callback],
) -> Result<(PgAgent<E::Action>, TrainReport)>
where
    E: Env<Obs = Vec<f32>> + Send,
    E::Action: PgAction,
    C: Algorithm,
{
    let mut t = PgTrainer::new(config, venv, eval_env, opts)?;
    let mut cb = Callbacks(callbacks);
    t.run(&mut cb)?;
    t.finish(&mut cb)
}

/// Rebuilds a run from a checkpoint on as many clones of `env` as it has copies.
pub fn restore<C, E>(
    config: &C,
    ck: &RunCheckpoint,
    env: E,
    eval_env: E,
    opts: &TrainOptions,
) -> Result<PgTrainer<E, C>>
where
    E: Env<Obs = Vec<f32>> + Clone + Send,
    E::Action: PgAction,
    C: Algorithm,
{
    let venv = clone_vec(env, checkpoint_n_envs(ck)?)?;
    PgTrainer::restore(config, ck, venv, eval_env, opts)
}

/// Resumes the run in `opts.run_dir` from its checkpoint and trains to
/// `opts.total_steps`; the result equals the uninterrupted run bit for bit.
pub fn resume<C, E>(
    config: &C,
    env: E,
    eval_env: E,
    opts: &TrainOptions,
) -> Result<(PgAgent<E::Action>, TrainReport)>
where
    E: Env<Obs = Vec<f32>> + Clone + Send,
    E::Action: PgAction,
    C: Algorithm,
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
) -> Result<(PgAgent<E::Action>, TrainReport)>
where
    E: Env<Obs = Vec<f32>> + Clone + Send,
    E::Action: PgAction,
    C: Algorithm,
{
    let ck = read_run_checkpoint(opts)?;
    let mut t = restore(config, &ck, env, eval_env, opts)?;
    let mut cb = Callbacks(callbacks);
    t.run(&mut cb)?;
    t.finish(&mut cb)
}
