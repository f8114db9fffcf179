//! The off-policy loop every algorithm of this crate is trained by.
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
//! Random streams (split from `TrainOptions::seed`): `"init"` (networks), `"env"` (first
//! reset), `"warmup"` (random actions), `"exploration"`, `"replay"`, `"update"` (target
//! noise, SAC samples) and `"eval"`.

use kestrel_core::{
    Callback, Control, Env, EvalRecord, KRng, RunDir, SeedStream, TrainOptions, TrainReport,
    evaluate, harness::EpisodeTracker,
};
use kestrel_replay::{Batch, DualGoal, DualGoalConfig, NStep, ReplayConfig, Transition, Uniform};
use rand::Rng;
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
    /// The agent to hand back.
    fn to_agent(&self, scaler: &ActionScaler) -> Agent;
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

pub(crate) struct LoopSpec<'a, C: Serialize> {
    pub off: &'a OffPolicyConfig,
    pub replay: ReplaySpec,
    pub nstep: NStep,
    pub config: &'a C,
}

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

/// Runs the loop. `learner` is updated in place.
pub(crate) fn run<E, L, C>(
    learner: &mut L,
    spec: &LoopSpec<'_, C>,
    dims: &EnvDims,
    env: &mut E,
    eval_env: &mut E,
    opts: &TrainOptions,
    callbacks: &mut [&mut dyn Callback],
) -> Result<TrainReport, AcError>
where
    E: Env<Obs = Vec<f32>, Action = Vec<f32>>,
    L: Learner,
    C: Serialize,
{
    spec.off.validate()?;
    if opts.eval_every > 0 && opts.eval_episodes == 0 {
        return Err(config_err(
            "eval_episodes",
            opts.eval_episodes,
            "must be >= 1 when eval_every > 0",
        ));
    }
    let start = std::time::Instant::now();
    let seeds = SeedStream::new(opts.seed);
    let (od, ad) = (dims.obs_dim, dims.act_dim());
    let mut rng_warm = seeds.rng("warmup");
    let mut rng_explore = seeds.rng("exploration");
    let mut rng_replay = seeds.rng("replay");
    let mut rng_update = seeds.rng("update");
    let eval_seed = seeds.seed("eval");
    let mut buffer = Buffer::new(&spec.replay, spec.off.buffer_size, od, ad, spec.nstep)?;
    let mut batch = Batch::new(spec.off.batch_size, od, ad);
    let mut run_dir = match &opts.run_dir {
        Some(p) => Some(RunDir::create(p, spec.config)?),
        None => None,
    };
    let mut tracker = EpisodeTracker::new();
    let mut report = TrainReport {
        steps: 0,
        episodes: 0,
        evals: Vec::new(),
        episodes_log: Vec::new(),
        wall_time: 0.0,
        stopped_early: false,
    };

    let (mut obs, _) = env.reset(Some(seeds.seed("env")))?;
    check_obs(&obs, od, 0)?;
    learner.episode_start();
    let mut stop = false;
    for t in 1..=opts.total_steps {
        // ---- act
        let unit: Vec<f32> = if t <= spec.off.learning_starts {
            (0..ad)
                .map(|_| rng_warm.random_range(-1.0f32..=1.0))
                .collect()
        } else {
            learner.explore(&obs, &mut rng_explore)?
        };
        if unit.iter().any(|v| !v.is_finite()) {
            return Err(AcError::NonFinite {
                what: "action",
                step: t,
            });
        }
        let step = env.step(&dims.scaler.to_env(&unit))?;
        check_obs(&step.obs, od, t)?;
        if !step.reward.is_finite() {
            return Err(AcError::NonFinite {
                what: "reward",
                step: t,
            });
        }
        // ---- store
        buffer.push(&Transition {
            obs: &obs,
            action: &unit,
            reward: step.reward as f32,
            next_obs: &step.obs,
            terminated: step.terminated,
            truncated: step.truncated,
        })?;
        if let Some(rec) = tracker.record_step(&step) {
            if let Some(rd) = &mut run_dir {
                rd.log_episode(&rec)?;
            }
            for cb in callbacks.iter_mut() {
                stop |= cb.on_episode(&rec) == Control::Stop;
            }
            report.episodes_log.push(rec);
        }
        if step.done() {
            let success = step.info.success().unwrap_or(false);
            buffer.end_episode(success, true);
            obs = env.reset(None)?.0;
            check_obs(&obs, od, t)?;
            learner.episode_start();
        } else {
            obs = step.obs;
        }
        // ---- learn
        if t > spec.off.learning_starts && t % spec.off.train_freq == 0 && buffer.len() > 0 {
            for _ in 0..spec.off.gradient_steps {
                buffer.sample_into(&mut batch, &mut rng_replay)?;
                if let Some(td) = learner.update(&batch, t, &mut rng_update)? {
                    buffer.update_priorities(&batch, &td)?;
                }
            }
        }
        for cb in callbacks.iter_mut() {
            stop |= cb.on_step(t) == Control::Stop;
        }
        // ---- evaluate
        if opts.eval_every > 0 && t % opts.eval_every == 0 {
            let mut err = None;
            let ev = evaluate(
                eval_env,
                |o: &Vec<f32>| match learner.greedy(o) {
                    Ok(u) => dims.scaler.to_env(&u),
                    Err(e) => {
                        err.get_or_insert(e);
                        vec![0.0; ad]
                    }
                },
                opts.eval_episodes,
                eval_seed,
                t,
            )?;
            if let Some(e) = err {
                return Err(e);
            }
            if let Some(rd) = &mut run_dir {
                rd.log_eval(&ev)?;
            }
            if opts.verbose {
                println!(
                    "step {t:>8}  eval mean return {:>10.2} ± {:.2}  ({:.1} s)",
                    ev.mean_return,
                    ev.std_return,
                    start.elapsed().as_secs_f64()
                );
            }
            for cb in callbacks.iter_mut() {
                stop |= cb.on_eval(&ev) == Control::Stop;
            }
            report.evals.push(ev);
        }
        if let Some(rd) = &run_dir
            && opts.checkpoint_every > 0
            && t % opts.checkpoint_every == 0
        {
            let bytes = learner.to_agent(&dims.scaler).to_checkpoint()?.to_bytes()?;
            rd.write_checkpoint("agent.safetensors", &bytes)?;
        }
        report.steps = t;
        if stop {
            report.stopped_early = t < opts.total_steps;
            break;
        }
    }
    if let Some(rd) = &run_dir {
        let bytes = learner.to_agent(&dims.scaler).to_checkpoint()?.to_bytes()?;
        rd.write_checkpoint("agent.safetensors", &bytes)?;
    }
    report.episodes = tracker.episodes();
    report.wall_time = start.elapsed().as_secs_f64();
    Ok(report)
}
