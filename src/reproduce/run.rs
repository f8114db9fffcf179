//! Running the cells × seeds of a study: one run directory per run, `J` runs at a time
//! (each on one thread), restartable.
//!
//! A run directory holds what `kestrel train --run-dir` writes (`run.toml`,
//! `config.toml`, `progress.csv`, `eval.csv`, `checkpoint/`), plus `job.toml` (which
//! study, cell, seed and budget it is) and, once it is finished, `metrics.json` (the
//! study's metrics, written atomically last). A rerun of the same command therefore:
//!
//! - skips a run whose `metrics.json` exists;
//! - resumes a run that has a checkpoint from that checkpoint (bit-exact for every
//!   learner), then evaluates it;
//! - starts over a run with no checkpoint;
//! - refuses a directory whose `job.toml` names another study, cell, seed or budget, so
//!   that quick and full runs, or two budgets, never mix.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::Mutex;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::Instant;

use serde::{Deserialize, Serialize};

use super::{Budget, BudgetOverrides, Cell, EvalContext, Evaluation, Mode, Paper, paper};
use crate::error::{BoxError, Error, read_text, write_atomic};
use crate::policy::Policy;
use crate::progress::{JobProgress, Progress};
use crate::train::{TrainOutcome, TrainRequest};

/// `job.toml`: what a run directory is a run of.
pub const JOB_FILE: &str = "job.toml";
/// `metrics.json`: a finished run's metrics.
pub const METRICS_FILE: &str = "metrics.json";
/// The study name prefix of a TOML grid sweep (`grid:<name>`).
pub const GRID_PREFIX: &str = "grid:";

/// What one run is: written as `job.toml` in its directory.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct JobSpec {
    /// The paper id, or `grid:<name>` for a TOML grid sweep.
    pub study: String,
    /// `quick` or `full`.
    pub mode: Mode,
    /// Training seed.
    pub seed: u64,
    /// Root seed of the final evaluation's instances.
    pub eval_seed: u64,
    /// The budget actually used (after command-line overrides).
    pub budget: Budget,
    /// The cell.
    pub cell: Cell,
    /// The paper whose evaluation gives the metrics, where it is not the study's own (a
    /// grid sweep tuned on a paper's benchmark).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub evaluator: Option<String>,
}

impl JobSpec {
    /// Reads `job.toml` from a run directory.
    pub fn read(dir: &Path) -> Result<Self, Error> {
        let path = dir.join(JOB_FILE);
        toml::from_str(&read_text(&path)?).map_err(|e| Error::parse(&path, e))
    }

    /// The fields in which `self` and `other` differ, as `field: a vs b; ...`, or `None`.
    pub fn difference(&self, other: &Self) -> Option<String> {
        let a = toml::Table::try_from(self).ok()?;
        let b = toml::Table::try_from(other).ok()?;
        let mut out = Vec::new();
        diff_tables("", &a, &b, &mut out);
        (!out.is_empty()).then(|| out.join("; "))
    }

    /// A one-line label (`kinodynamic s2-3d seed 100`).
    pub fn label(&self) -> String {
        format!("{} {} seed {}", self.study, self.cell.id, self.seed)
    }
}

fn diff_tables(prefix: &str, a: &toml::Table, b: &toml::Table, out: &mut Vec<String>) {
    let mut keys: Vec<&String> = a.keys().chain(b.keys()).collect();
    keys.sort();
    keys.dedup();
    for k in keys {
        let path = if prefix.is_empty() {
            k.clone()
        } else {
            format!("{prefix}.{k}")
        };
        match (a.get(k), b.get(k)) {
            (Some(toml::Value::Table(x)), Some(toml::Value::Table(y))) => {
                diff_tables(&path, x, y, out);
            }
            (x, y) if x != y => {
                let show =
                    |v: Option<&toml::Value>| v.map_or("(absent)".into(), ToString::to_string);
                out.push(format!("{path}: {} vs {}", show(x), show(y)));
            }
            _ => {}
        }
    }
}

/// `metrics.json`: a finished run's evaluation.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[non_exhaustive]
pub struct RunMetrics {
    /// The study's metrics and figures.
    #[serde(flatten)]
    pub evaluation: Evaluation,
    /// Env steps trained.
    pub steps: u64,
    /// Training wall time in seconds, over every session of a resumed run (not part of any
    /// table).
    pub train_seconds: f64,
    /// Evaluation wall time in seconds.
    pub eval_seconds: f64,
}

impl RunMetrics {
    /// Reads `metrics.json` from a run directory.
    pub fn read(dir: &Path) -> Result<Self, Error> {
        let path = dir.join(METRICS_FILE);
        serde_json::from_str(&read_text(&path)?).map_err(|e| Error::parse(&path, e))
    }
}

/// One run to do: its spec and its directory.
#[derive(Debug, Clone, PartialEq)]
pub struct Job {
    /// What it is.
    pub spec: JobSpec,
    /// Where it goes.
    pub dir: PathBuf,
}

/// Which cells and seeds of a paper to run.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Selection {
    /// Seeds per cell (default: the paper's for the mode).
    pub seeds: Option<usize>,
    /// Only the cells whose id starts with one of these (default: all).
    pub cells: Vec<String>,
    /// Budget overrides.
    pub overrides: BudgetOverrides,
}

/// The runs of `paper` in `mode` under `out`, cells in table order, then seeds.
pub fn paper_jobs(
    paper: &Paper,
    mode: Mode,
    sel: &Selection,
    out: &Path,
) -> Result<Vec<Job>, Error> {
    let seeds = sel.seeds.unwrap_or_else(|| paper.seeds(mode));
    if seeds == 0 {
        return Err(Error::Invalid("--seeds must be at least 1".into()));
    }
    // A paper's metrics are means over the final evaluation's instances: none is no metric.
    if sel.overrides.instances == Some(0) {
        return Err(Error::Invalid("--instances must be at least 1".into()));
    }
    let cells: Vec<&Cell> = paper
        .cells
        .iter()
        .filter(|c| sel.cells.is_empty() || sel.cells.iter().any(|f| c.id.starts_with(f.as_str())))
        .collect();
    if cells.is_empty() {
        return Err(Error::UnknownName {
            what: "cell",
            name: sel.cells.join(","),
            known: paper
                .cells
                .iter()
                .map(|c| c.id.as_str())
                .collect::<Vec<_>>()
                .join(", "),
        });
    }
    let mut jobs = Vec::new();
    for c in cells {
        // A baseline is deterministic: one run stands for every seed.
        let n = if c.is_baseline() { 1 } else { seeds };
        // A paper may run `--quick` on a reduced env (§3's smaller corridor): the job's cell
        // names the env it really runs on.
        let mut cell = c.clone();
        if mode == Mode::Quick
            && let Some(env) = super::quick_env(paper.id, &c.env)
        {
            cell.env = env.to_string();
        }
        for k in 0..n {
            let seed = paper.first_seed + k as u64;
            jobs.push(Job {
                dir: super::run_dir(out, paper.id, &c.id, seed),
                spec: JobSpec {
                    study: paper.id.to_string(),
                    mode,
                    seed,
                    eval_seed: paper.eval_seed,
                    budget: sel.overrides.apply(c.budget(mode)),
                    cell: cell.clone(),
                    evaluator: None,
                },
            });
        }
    }
    Ok(jobs)
}

/// How a run ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Status {
    /// It was already finished (skipped).
    Skipped,
    /// It resumed from a checkpoint.
    Resumed,
    /// It trained from scratch.
    Trained,
    /// A baseline, evaluated without training.
    Baseline,
}

/// The evaluation function of a run: its `evaluator` paper's, else its study's (the
/// generic greedy-episode evaluation for a grid).
fn evaluator(
    spec: &JobSpec,
) -> Result<fn(&mut EvalContext<'_>) -> Result<Evaluation, Error>, Error> {
    match (&spec.evaluator, spec.study.starts_with(GRID_PREFIX)) {
        (Some(p), _) => Ok(paper(p)?.evaluate),
        (None, true) => Ok(grid_evaluate),
        (None, false) => Ok(paper(&spec.study)?.evaluate),
    }
}

/// The evaluation of a grid sweep: greedy episodes on the cell's env, every `Info` key.
fn grid_evaluate(ctx: &mut EvalContext<'_>) -> Result<Evaluation, Error> {
    let policy = ctx.policy.as_deref_mut().ok_or_else(|| {
        Error::Invalid(format!("grid cell {} has no trained policy", ctx.cell.id))
    })?;
    let opts = crate::eval::EvalOptions {
        episodes: ctx.instances,
        seed: ctx.seed,
        ..crate::eval::EvalOptions::default()
    };
    let episodes =
        crate::eval::evaluate_policy(policy, &ctx.cell.env, &opts).map_err(|source| {
            Error::Run {
                dir: ctx.dir.to_path_buf(),
                source,
            }
        })?;
    let summary = crate::eval::EvalSummary {
        env: ctx.cell.env.clone(),
        algo: ctx.cell.algo.clone(),
        seed: ctx.seed,
        episodes,
    };
    write_atomic(&ctx.dir.join("eval-episodes.csv"), summary.csv().as_bytes())?;
    Ok(Evaluation {
        metrics: summary.metrics(),
        figures: Vec::new(),
    })
}

/// True if the run in `dir` (of `algo`) has written a checkpoint to resume from: the
/// envelope (`run.json`, written last), or a checkpoint of an earlier format, which the
/// resume then reports as such rather than silently starting the run over.
fn has_checkpoint(dir: &Path, algo: &str) -> bool {
    let ck = dir.join("checkpoint");
    ck.join(kestrel_core::checkpoint::ENVELOPE_FILE).is_file()
        || crate::policy::checkpoint_file(algo).is_some_and(|f| ck.join(f).is_file())
            && dir.join(crate::train::RUN_SPEC_FILE).is_file()
}

/// The config file of a cell with overrides: the preset's config with the dotted keys
/// replaced, written into the run directory.
fn override_config(job: &Job) -> Result<Option<PathBuf>, Error> {
    let cell = &job.spec.cell;
    if cell.overrides.is_empty() {
        return Ok(None);
    }
    let req = TrainRequest {
        env: cell.env.clone(),
        algo: cell.algo.clone(),
        preset: cell.preset.clone(),
        config: None,
        opts: kestrel_core::TrainOptions::default(),
        print_config: true,
    };
    let run = |e: BoxError| Error::Run {
        dir: job.dir.clone(),
        source: e,
    };
    let TrainOutcome::Config(text) = crate::train::run(&req).map_err(run)? else {
        return Err(Error::Invalid(
            "print_config did not return a config".into(),
        ));
    };
    let mut table: toml::Table = toml::from_str(&text).map_err(|e| run(Box::new(e)))?;
    for (key, value) in &cell.overrides {
        set_dotted(&mut table, key, value.clone()).map_err(|e| {
            Error::Invalid(format!("cell {}: {e} (the {} config)", cell.id, cell.algo))
        })?;
    }
    let path = job.dir.join("sweep-config.toml");
    let text = toml::to_string_pretty(&table).map_err(|e| run(Box::new(e)))?;
    write_atomic(&path, text.as_bytes())?;
    Ok(Some(path))
}

/// Sets `a.b.c = value` in `table`; the key must exist, and the value keeps its type.
pub fn set_dotted(table: &mut toml::Table, key: &str, value: toml::Value) -> Result<(), String> {
    let mut parts = key.split('.').peekable();
    let mut t = table;
    while let Some(p) = parts.next() {
        let known = || t.keys().cloned().collect::<Vec<_>>().join(", ");
        if parts.peek().is_none() {
            let old = t
                .get(p)
                .ok_or_else(|| format!("unknown config field `{key}`; fields here: {}", known()))?;
            let compatible = matches!(
                (old, &value),
                (toml::Value::Float(_), toml::Value::Integer(_))
                    | (toml::Value::Integer(_), toml::Value::Float(_))
            ) || std::mem::discriminant(old) == std::mem::discriminant(&value);
            if !compatible {
                return Err(format!(
                    "config field `{key}` is a {}, not a {}",
                    old.type_str(),
                    value.type_str()
                ));
            }
            let value = match (old, value) {
                (toml::Value::Float(_), toml::Value::Integer(i)) => toml::Value::Float(i as f64),
                (_, v) => v,
            };
            t.insert(p.to_string(), value);
            return Ok(());
        }
        let k = known();
        t = t
            .get_mut(p)
            .and_then(toml::Value::as_table_mut)
            .ok_or_else(|| format!("unknown config table `{p}` in `{key}`; fields here: {k}"))?;
    }
    Err(format!("empty config key `{key}`"))
}

/// Runs (or skips, or resumes) one job, reporting progress to `progress`.
pub fn run_job(job: &Job, progress: &mut JobProgress<'_>) -> Result<(Status, RunMetrics), Error> {
    let dir = &job.dir;
    std::fs::create_dir_all(dir).map_err(Error::io("create directory", dir))?;
    let job_file = dir.join(JOB_FILE);
    if job_file.is_file() {
        let existing = JobSpec::read(dir)?;
        if let Some(d) = existing.difference(&job.spec) {
            return Err(Error::Mismatch(format!(
                "{} holds another run ({d}); use another --out or remove it",
                dir.display()
            )));
        }
    } else {
        let text = toml::to_string_pretty(&job.spec).map_err(|e| Error::Invalid(e.to_string()))?;
        write_atomic(&job_file, text.as_bytes())?;
    }
    if dir.join(METRICS_FILE).is_file() {
        return Ok((Status::Skipped, RunMetrics::read(dir)?));
    }
    let cell = &job.spec.cell;
    let budget = job.spec.budget;
    let run_err = |source: BoxError| Error::Run {
        dir: dir.clone(),
        source,
    };
    let t0 = Instant::now();
    // The training wall time before this call: a resumed run counts what its checkpoint
    // recorded, so that `train_seconds` is the whole run's however often it was stopped.
    let mut before = 0.0;
    let (status, mut policy) = if cell.is_baseline() {
        (Status::Baseline, None)
    } else {
        let status = if has_checkpoint(dir, &cell.algo) {
            before =
                kestrel_core::checkpoint::RunEnvelope::read(dir).map_or(0.0, |e| e.wall_time());
            progress.status("resuming from its checkpoint");
            crate::train::resume_with_callback(dir, None, false, progress).map_err(run_err)?;
            Status::Resumed
        } else {
            let req = TrainRequest {
                env: cell.env.clone(),
                algo: cell.algo.clone(),
                preset: cell.preset.clone(),
                config: override_config(job)?,
                opts: kestrel_core::TrainOptions {
                    total_steps: budget.steps,
                    seed: job.spec.seed,
                    eval_every: budget.eval_every,
                    eval_episodes: budget.eval_episodes,
                    run_dir: Some(dir.clone()),
                    checkpoint_every: budget.checkpoint_every,
                    verbose: false,
                },
                print_config: false,
            };
            crate::train::run_with_callback(&req, progress).map_err(run_err)?;
            Status::Trained
        };
        (status, Some(Policy::load(dir)?))
    };
    let train_seconds = before + t0.elapsed().as_secs_f64();
    progress.status(&format!("evaluating on {} instances", budget.instances));
    let t1 = Instant::now();
    let evaluate = evaluator(&job.spec)?;
    let mut ctx = EvalContext {
        cell,
        policy: policy.as_mut(),
        dir,
        instances: budget.instances,
        seed: job.spec.eval_seed,
    };
    let evaluation = evaluate(&mut ctx)?;
    if let Some((k, v)) = evaluation.metrics.iter().find(|(_, v)| !v.is_finite()) {
        return Err(run_err(format!("metric {k} is {v}").into()));
    }
    let metrics = RunMetrics {
        evaluation,
        steps: budget.steps,
        train_seconds,
        eval_seconds: t1.elapsed().as_secs_f64(),
    };
    let text = serde_json::to_string_pretty(&metrics).map_err(|e| run_err(Box::new(e)))?;
    write_atomic(&dir.join(METRICS_FILE), text.as_bytes())?;
    Ok((status, metrics))
}

/// What a batch did.
#[derive(Debug, Clone, PartialEq)]
pub struct BatchSummary {
    /// Per job, in order: how it ended.
    pub statuses: Vec<Status>,
    /// Wall time of the batch in seconds.
    pub seconds: f64,
}

/// How a batch of runs uses the machine: `jobs` runs at a time, each on its own thread, and
/// each run's matrix products and convolutions on up to `threads` threads
/// ([`kestrel_nn::set_parallelism`]).
///
/// One thread per run is the default and the fastest use of the cores when there are at least
/// as many runs as cores. A single long run (a corridor CNN) goes faster with `threads: 2`. A
/// run is deterministic for a given thread count, but the count is part of its numerics: a
/// convolution's weight gradient is summed per chunk of the batch, so one and two threads
/// round differently.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Workers {
    /// Runs at a time (at least 1).
    pub jobs: usize,
    /// Threads per run (at least 1).
    pub threads: usize,
}

impl Workers {
    /// `jobs` runs at a time, one thread each.
    pub fn new(jobs: usize) -> Self {
        Self { jobs, threads: 1 }
    }

    /// The same, with `threads` threads per run.
    #[must_use]
    pub fn with_threads(self, threads: usize) -> Self {
        Self { threads, ..self }
    }

    fn parallelism(self) -> kestrel_nn::Parallelism {
        match self.threads {
            0 | 1 => kestrel_nn::Parallelism::Sequential,
            n => kestrel_nn::Parallelism::Rayon(n),
        }
    }
}

/// Runs `jobs`, `workers.jobs` at a time (each on its own thread, with `workers.threads` for
/// its products). Every job runs even if another fails; the failures are returned together.
pub fn run_jobs(
    jobs: &[Job],
    workers: Workers,
    progress: &Progress,
) -> Result<BatchSummary, Error> {
    let t0 = Instant::now();
    let next = AtomicUsize::new(0);
    let results: Mutex<BTreeMap<usize, Result<Status, Error>>> = Mutex::new(BTreeMap::new());
    let par = workers.parallelism();
    let nworkers = workers.jobs.clamp(1, jobs.len().max(1));
    std::thread::scope(|s| {
        for _ in 0..nworkers {
            s.spawn(|| {
                kestrel_nn::set_parallelism(par);
                loop {
                    let i = next.fetch_add(1, Ordering::Relaxed);
                    let Some(job) = jobs.get(i) else { break };
                    let mut p = progress.job(job.spec.label(), job.spec.budget.steps);
                    let r = run_job(job, &mut p);
                    let outcome = match &r {
                        Ok((Status::Skipped, _)) => "already finished, skipped".to_string(),
                        Ok((st, m)) => format!(
                            "{} ({})",
                            match st {
                                Status::Resumed => "resumed and finished",
                                Status::Baseline => "baseline evaluated",
                                _ => "finished",
                            },
                            headline(&m.evaluation)
                        ),
                        Err(e) => format!("FAILED: {e}"),
                    };
                    p.finish(&outcome);
                    if let Ok(mut map) = results.lock() {
                        map.insert(i, r.map(|x| x.0));
                    }
                }
            });
        }
    });
    let results = results.into_inner().unwrap_or_default();
    let mut statuses = Vec::new();
    let mut failures = Vec::new();
    for (i, r) in results {
        match r {
            Ok(s) => statuses.push(s),
            Err(e) => failures.push(format!("  {}: {e}", jobs[i].dir.display())),
        }
    }
    if !failures.is_empty() {
        return Err(Error::Batch {
            failed: failures.len(),
            total: jobs.len(),
            details: failures.join("\n"),
        });
    }
    Ok(BatchSummary {
        statuses,
        seconds: t0.elapsed().as_secs_f64(),
    })
}

fn headline(e: &Evaluation) -> String {
    let mut parts: Vec<String> = Vec::new();
    for key in ["success", "success_fixed_goal", "goal", "return"] {
        if let Some(v) = e.metrics.get(key) {
            parts.push(if key == "return" {
                format!("{key} {v:.2}")
            } else {
                format!("{key} {:.1}%", 100.0 * v)
            });
        }
    }
    parts.join(", ")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn dotted_keys_replace_existing_fields_of_the_same_type() {
        let mut t: toml::Table =
            toml::from_str("lr = 0.001\nbatch = 64\n[net]\nhidden = [64, 64]\n").unwrap();
        set_dotted(&mut t, "lr", toml::Value::Integer(1)).unwrap();
        assert_eq!(t["lr"], toml::Value::Float(1.0));
        set_dotted(
            &mut t,
            "net.hidden",
            toml::Value::try_from(vec![8, 8]).unwrap(),
        )
        .unwrap();
        assert_eq!(
            t["net"]["hidden"],
            toml::Value::try_from(vec![8, 8]).unwrap()
        );
        let e = set_dotted(&mut t, "nope", toml::Value::Integer(1)).unwrap_err();
        assert!(
            e.contains("unknown config field `nope`") && e.contains("batch"),
            "{e}"
        );
        let e = set_dotted(&mut t, "net.depth", toml::Value::Integer(1)).unwrap_err();
        assert!(e.contains("net.depth"), "{e}");
        let e = set_dotted(&mut t, "batch", toml::Value::String("x".into())).unwrap_err();
        assert!(e.contains("is a integer"), "{e}");
    }

    #[test]
    fn job_specs_name_every_difference() {
        let p = paper("kinodynamic").unwrap();
        let jobs = paper_jobs(&p, Mode::Quick, &Selection::default(), Path::new("o")).unwrap();
        let a = jobs[0].spec.clone();
        assert_eq!(a.difference(&a), None);
        let mut b = a.clone();
        b.budget.steps += 1;
        b.mode = Mode::Full;
        let d = a.difference(&b).unwrap();
        assert!(d.contains("budget.steps") && d.contains("mode"), "{d}");
    }
}
