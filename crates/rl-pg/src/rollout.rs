//! Rollout collection from a [`VecEnv`], shared by PPO and TRPO, with the harness pieces:
//! episode logging, periodic evaluation, callbacks, the run directory and checkpoints.

use std::time::Instant;

use kestrel_core::harness::EpisodeRecord;
use kestrel_core::vector::{Execution, VecEnv};
use kestrel_core::{Callback, Control, Env, RunDir, TrainOptions, TrainReport, evaluate};
use kestrel_nn::Tensor;
use rand::Rng;
use serde::Serialize;

use crate::dist::Head;
use crate::error::{PgError, Result};
use crate::policy::{ActorCritic, ObsNorm, PgAction, PgAgent};

/// A callback that never stops training.
#[derive(Debug, Clone, Copy, Default)]
pub struct NoCallback;

impl Callback for NoCallback {}

/// Stops training at the first evaluation whose mean return reaches `threshold` (the
/// learning tests' "stop as soon as an evaluation passes").
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StopOnReturn {
    /// Mean evaluation return to reach.
    pub threshold: f64,
}

impl Callback for StopOnReturn {
    fn on_eval(&mut self, r: &kestrel_core::EvalRecord) -> Control {
        if r.mean_return >= self.threshold {
            Control::Stop
        } else {
            Control::Continue
        }
    }
}

/// One rollout of `n_steps × n_envs` transitions (index `t * n_envs + i`).
#[derive(Debug, Clone, Default)]
pub struct Rollout {
    /// Number of envs.
    pub n_envs: usize,
    /// Observation length.
    pub obs_dim: usize,
    /// Stored action length (1 for a categorical index).
    pub act_dim: usize,
    /// Observations (normalized if normalization is on), `[len, obs_dim]`.
    pub obs: Vec<f32>,
    /// Sampled (unclipped) actions, `[len, act_dim]`.
    pub actions: Vec<f32>,
    /// `log π_old(a|s)`.
    pub log_probs: Vec<f32>,
    /// `V_old(s)`.
    pub values: Vec<f32>,
    /// Rewards.
    pub rewards: Vec<f32>,
    /// Terminated flags.
    pub terminated: Vec<bool>,
    /// Truncated flags.
    pub truncated: Vec<bool>,
    /// `V(final obs)` where the episode ended (0 elsewhere).
    pub final_values: Vec<f32>,
    /// `V(s)` of the observation after the last step, per env.
    pub last_values: Vec<f32>,
}

impl Rollout {
    /// Number of transitions.
    pub fn len(&self) -> usize {
        self.rewards.len()
    }

    /// True if empty.
    pub fn is_empty(&self) -> bool {
        self.rewards.is_empty()
    }

    /// The GAE view of this rollout.
    pub fn view(&self) -> crate::gae::RolloutView<'_> {
        crate::gae::RolloutView {
            n_envs: self.n_envs,
            rewards: &self.rewards,
            values: &self.values,
            terminated: &self.terminated,
            truncated: &self.truncated,
            final_values: &self.final_values,
            last_values: &self.last_values,
        }
    }

    /// Gathers the observation rows `idx` into a `[idx.len(), obs_dim]` tensor.
    pub fn obs_rows(&self, idx: &[usize]) -> Result<Tensor> {
        let d = self.obs_dim;
        let mut v = Vec::with_capacity(idx.len() * d);
        for &k in idx {
            v.extend_from_slice(&self.obs[k * d..(k + 1) * d]);
        }
        Ok(Tensor::from_vec(&[idx.len(), d], v)?)
    }

    /// Gathers the action rows `idx`.
    pub fn action_rows(&self, idx: &[usize]) -> Vec<f32> {
        let d = self.act_dim;
        let mut v = Vec::with_capacity(idx.len() * d);
        for &k in idx {
            v.extend_from_slice(&self.actions[k * d..(k + 1) * d]);
        }
        v
    }
}

/// Gathers `src[idx]`.
pub(crate) fn gather(src: &[f32], idx: &[usize]) -> Vec<f32> {
    idx.iter().map(|&k| src[k]).collect()
}

/// Checks that every value is finite.
pub(crate) fn finite(what: &'static str, step: u64, v: f64) -> Result<()> {
    if v.is_finite() {
        Ok(())
    } else {
        Err(PgError::NonFinite {
            what,
            step,
            value: v,
        })
    }
}

/// Drives the vector env and the harness for one training run.
pub(crate) struct Runner<'c, E: Env> {
    venv: VecEnv<E>,
    eval_env: E,
    head: Head,
    obs: Vec<Vec<f32>>,
    pub(crate) norm: Option<ObsNorm>,
    ep_ret: Vec<f64>,
    ep_len: Vec<u64>,
    pub(crate) steps: u64,
    report: TrainReport,
    run: Option<RunDir>,
    opts: TrainOptions,
    cb: &'c mut dyn Callback,
    next_eval: u64,
    next_ckpt: u64,
    eval_seed: u64,
    start: Instant,
    pub(crate) stopped: bool,
    algo: &'static str,
}

impl<'c, E> Runner<'c, E>
where
    E: Env<Obs = Vec<f32>> + Send,
    E::Action: PgAction,
{
    /// Resets the envs (seeded from `env_seed`) and opens the run directory.
    #[allow(clippy::too_many_arguments)]
    pub(crate) fn new(
        mut venv: VecEnv<E>,
        eval_env: E,
        normalize: bool,
        env_seed: u64,
        eval_seed: u64,
        opts: &TrainOptions,
        config: &impl Serialize,
        cb: &'c mut dyn Callback,
        algo: &'static str,
    ) -> Result<Self> {
        let head = <E::Action as PgAction>::head_for(venv.action_space())?;
        let obs_dim = venv.observation_space().flat_dim();
        let raw = venv.reset(Some(env_seed))?;
        let mut norm = normalize.then(|| ObsNorm::new(obs_dim));
        let mut obs = Vec::with_capacity(raw.len());
        if let Some(n) = &mut norm {
            for o in &raw {
                n.update(o)?;
            }
        }
        for o in raw {
            if o.len() != obs_dim {
                return Err(PgError::Length {
                    what: "observation",
                    expected: obs_dim,
                    got: o.len(),
                });
            }
            obs.push(normalized(norm.as_ref(), o));
        }
        let run = match &opts.run_dir {
            Some(p) => Some(RunDir::create(p, config)?),
            None => None,
        };
        let n = venv.len();
        Ok(Self {
            venv,
            eval_env,
            head,
            obs,
            norm,
            ep_ret: vec![0.0; n],
            ep_len: vec![0; n],
            steps: 0,
            report: TrainReport {
                steps: 0,
                episodes: 0,
                evals: Vec::new(),
                episodes_log: Vec::new(),
                wall_time: 0.0,
                stopped_early: false,
            },
            run,
            opts: opts.clone(),
            cb,
            next_eval: opts.eval_every,
            next_ckpt: opts.checkpoint_every,
            eval_seed,
            start: Instant::now(),
            stopped: false,
            algo,
        })
    }

    pub(crate) fn obs_dim(&self) -> usize {
        self.venv.observation_space().flat_dim()
    }

    /// True when the budget is spent or a callback stopped the run.
    pub(crate) fn done(&self) -> bool {
        self.stopped || self.steps >= self.opts.total_steps
    }

    /// Fraction of the budget left, `1 − steps / total` (SB3's `progress_remaining`).
    pub(crate) fn progress_remaining(&self) -> f64 {
        1.0 - self.steps as f64 / self.opts.total_steps.max(1) as f64
    }

    /// Collects `n_steps` steps of every env with the current policy. Returns `None` if a
    /// callback stopped the run during collection.
    pub(crate) fn collect(
        &mut self,
        model: &mut ActorCritic,
        n_steps: usize,
        rng: &mut impl Rng,
    ) -> Result<Option<Rollout>> {
        let n = self.venv.len();
        let d = self.obs_dim();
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
            let (out, v) = model.predict(&x)?;
            let ls = model.pi.log_std.value.data();
            let mut flat = Vec::with_capacity(n * ad);
            let mut acts = Vec::with_capacity(n);
            for i in 0..n {
                let s = self.head.sample(out.row(i), ls, rng);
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
                let rew = vs.rewards[i];
                finite("reward", self.steps, rew)?;
                r.rewards.push(rew as f32);
                r.terminated.push(vs.terminated[i]);
                r.truncated.push(vs.truncated[i]);
                if vs.truncated[i]
                    && !vs.terminated[i]
                    && let Some(f) = &vs.final_obs[i]
                {
                    fin_rows.extend(normalized(self.norm.as_ref(), f.clone()));
                    fin_idx.push(t * n + i);
                }
            }
            if !fin_idx.is_empty() {
                let fx = Tensor::from_vec(&[fin_idx.len(), d], fin_rows)?;
                let fv = model.vf.predict(&fx)?;
                for (j, &k) in fin_idx.iter().enumerate() {
                    r.final_values[k] = fv.data()[j];
                }
            }
            for (i, o) in vs.obs.into_iter().enumerate() {
                self.obs[i] = normalized(self.norm.as_ref(), o);
            }
            for i in 0..n {
                self.steps += 1;
                self.ep_ret[i] += vs.rewards[i];
                self.ep_len[i] += 1;
                if vs.terminated[i] || vs.truncated[i] {
                    let rec = EpisodeRecord {
                        step: self.steps,
                        episode: self.report.episodes,
                        ret: self.ep_ret[i],
                        length: self.ep_len[i],
                        success: vs.infos[i].success(),
                        wall_time: self.start.elapsed().as_secs_f64(),
                    };
                    self.ep_ret[i] = 0.0;
                    self.ep_len[i] = 0;
                    self.report.episodes += 1;
                    if let Some(run) = &mut self.run {
                        run.log_episode(&rec)?;
                    }
                    if self.cb.on_episode(&rec) == Control::Stop {
                        self.stopped = true;
                    }
                    self.report.episodes_log.push(rec);
                }
                if self.cb.on_step(self.steps) == Control::Stop {
                    self.stopped = true;
                }
            }
            if self.opts.eval_every > 0 && self.steps >= self.next_eval {
                while self.next_eval <= self.steps {
                    self.next_eval += self.opts.eval_every;
                }
                self.eval(model)?;
            }
            if self.opts.checkpoint_every > 0 && self.steps >= self.next_ckpt {
                while self.next_ckpt <= self.steps {
                    self.next_ckpt += self.opts.checkpoint_every;
                }
                self.checkpoint(model)?;
            }
            if self.stopped {
                return Ok(None);
            }
        }
        let x = Tensor::from_vec(&[n, d], self.obs.concat())?;
        r.last_values = model.vf.predict(&x)?.into_vec();
        Ok(Some(r))
    }

    /// Evaluates the deterministic policy on the eval env.
    pub(crate) fn eval(&mut self, model: &mut ActorCritic) -> Result<()> {
        let space = self.eval_env.action_space().clone();
        let head = self.head;
        let norm = self.norm.clone();
        let mut err: Option<PgError> = None;
        let mut buf = Vec::new();
        let fallback = head.mode(&vec![0.0; head.outputs()]);
        let rec = evaluate(
            &mut self.eval_env,
            |o: &Vec<f32>| {
                let res = (|| -> Result<Vec<f32>> {
                    if let Some(nm) = &norm {
                        nm.normalize_into(o, &mut buf);
                    } else {
                        buf.clear();
                        buf.extend_from_slice(o);
                    }
                    let x = Tensor::from_slice(&[1, buf.len()], &buf)?;
                    let out = model.pi.net.predict(&x)?;
                    Ok(head.mode(out.row(0)))
                })();
                let flat = match res {
                    Ok(f) => f,
                    Err(e) => {
                        err.get_or_insert(e);
                        fallback.clone()
                    }
                };
                <E::Action as PgAction>::from_flat(&flat, &space)
            },
            self.opts.eval_episodes,
            self.eval_seed,
            self.steps,
        )?;
        if let Some(e) = err {
            return Err(e);
        }
        if let Some(run) = &mut self.run {
            run.log_eval(&rec)?;
        }
        if self.opts.verbose {
            println!(
                "[{}] step {:>8}  eval return {:>9.2} ± {:>7.2}  ({:.1} s)",
                self.algo,
                rec.step,
                rec.mean_return,
                rec.std_return,
                self.start.elapsed().as_secs_f64()
            );
        }
        if self.cb.on_eval(&rec) == Control::Stop {
            self.stopped = true;
        }
        self.report.evals.push(rec);
        Ok(())
    }

    fn agent(&self, model: &ActorCritic) -> Result<PgAgent<E::Action>> {
        PgAgent::new(
            model.clone(),
            self.norm.clone(),
            self.venv.action_space().clone(),
            self.algo,
            self.eval_seed,
        )
    }

    fn checkpoint(&self, model: &ActorCritic) -> Result<()> {
        if let Some(run) = &self.run {
            let bytes = self.agent(model)?.to_checkpoint()?.to_bytes()?;
            run.write_checkpoint("model.safetensors", &bytes)?;
        }
        Ok(())
    }

    /// Final evaluation (if evaluations are on and none ran at this step), checkpoint, and
    /// the agent with the report.
    pub(crate) fn finish(
        mut self,
        mut model: ActorCritic,
    ) -> Result<(PgAgent<E::Action>, TrainReport)> {
        let evaluated_now = self
            .report
            .evals
            .last()
            .is_some_and(|e| e.step == self.steps);
        if self.opts.eval_every > 0 && !evaluated_now && !self.stopped {
            self.eval(&mut model)?;
        }
        self.checkpoint(&model)?;
        let agent = self.agent(&model)?;
        let mut report = self.report;
        report.steps = self.steps;
        report.wall_time = self.start.elapsed().as_secs_f64();
        report.stopped_early = self.stopped;
        Ok((agent, report))
    }
}

fn normalized(norm: Option<&ObsNorm>, o: Vec<f32>) -> Vec<f32> {
    match norm {
        Some(n) => {
            let mut out = Vec::with_capacity(o.len());
            n.normalize_into(&o, &mut out);
            out
        }
        None => o,
    }
}

/// Builds a sequential vector env of `n` copies of `env` (`n − 1` clones and `env` itself).
pub(crate) fn clone_vec<E: Env + Clone>(env: E, n: usize) -> Result<VecEnv<E>> {
    let mut envs: Vec<E> = (1..n).map(|_| env.clone()).collect();
    envs.push(env);
    Ok(VecEnv::new(envs, Execution::Sequential)?)
}
