//! The training harness shared by the learner crates: callbacks, periodic evaluation,
//! CSV logging of episodes and evaluations, early stopping, and a run directory with
//! atomic checkpoints.
//!
//! A learner owns its loop; it calls [`EpisodeTracker::record_step`] after every env
//! step, [`evaluate`] every `eval_every` steps, and hands what they return to its
//! callbacks. A [`RunDir`] writes `config.toml`, `progress.csv`, `eval.csv` and
//! checkpoints; every file is written through a temporary file, fsync and rename, so that
//! a crash never leaves a half-written checkpoint behind.

use std::fs::{self, File, OpenOptions};
use std::io::{self, Write};
use std::path::{Path, PathBuf};
use std::time::Instant;

use serde::Serialize;
use thiserror::Error;

use crate::env::{Env, Info, Step};
use crate::error::EnvError;
use crate::stats::{mean, std_dev};

/// An error of the harness: I/O with the path involved, serialization, or the env.
#[derive(Debug, Error)]
#[non_exhaustive]
pub enum HarnessError {
    /// A file operation failed.
    #[error("{op} {path}: {source}")]
    Io {
        /// What was being done.
        op: &'static str,
        /// The file or directory.
        path: PathBuf,
        /// The underlying error.
        source: io::Error,
    },
    /// A record (the run's config, the best evaluation's summary) could not be serialized;
    /// the message names which.
    #[error("could not serialize {0}")]
    Serialize(String),
    /// The env failed during evaluation.
    #[error("env error during evaluation: {0}")]
    Env(#[from] EnvError),
}

fn io_err<'a>(op: &'static str, path: &'a Path) -> impl FnOnce(io::Error) -> HarnessError + 'a {
    move |source| HarnessError::Io {
        op,
        path: path.to_path_buf(),
        source,
    }
}

/// Writes `bytes` to `path` atomically: a temporary file in the same directory, fsync,
/// rename over `path`, then fsync of the directory. Readers see the old file or the new
/// one, never a mix.
pub fn atomic_write(path: &Path, bytes: &[u8]) -> Result<(), HarnessError> {
    let dir = path
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    let name = path
        .file_name()
        .map_or_else(|| "file".into(), |n| n.to_string_lossy().into_owned());
    let tmp = dir.join(format!(".{name}.tmp-{}", std::process::id()));
    {
        let mut f = File::create(&tmp).map_err(io_err("create", &tmp))?;
        f.write_all(bytes).map_err(io_err("write", &tmp))?;
        f.sync_all().map_err(io_err("fsync", &tmp))?;
    }
    fs::rename(&tmp, path).map_err(io_err("rename to", path))?;
    // Persist the rename itself. Opening a directory for sync is not possible on every
    // platform; failure to do so is not an error of the write.
    if let Ok(d) = File::open(dir) {
        let _ = d.sync_all();
    }
    Ok(())
}

/// One finished training episode.
#[derive(Debug, Clone, PartialEq, Serialize)]
#[non_exhaustive]
pub struct EpisodeRecord {
    /// Total env steps at the end of the episode.
    pub step: u64,
    /// Episode index (0-based).
    pub episode: u64,
    /// Undiscounted return.
    pub ret: f64,
    /// Length in steps.
    pub length: u64,
    /// Success flag, if the env reports one.
    pub success: Option<bool>,
    /// Seconds since training started.
    pub wall_time: f64,
    /// The env's `progress` at the episode's end ([`Info::PROGRESS`]), if it reports one:
    /// how far toward its goal the agent got (`channel`: metres of crow-fly distance).
    pub progress: Option<f64>,
}

impl EpisodeRecord {
    /// A record (for training loops outside this crate; the struct may grow).
    pub fn new(
        step: u64,
        episode: u64,
        ret: f64,
        length: u64,
        success: Option<bool>,
        wall_time: f64,
    ) -> Self {
        Self {
            step,
            episode,
            ret,
            length,
            success,
            wall_time,
            progress: None,
        }
    }

    /// The record with [`EpisodeRecord::progress`] set.
    pub fn with_progress(mut self, progress: Option<f64>) -> Self {
        self.progress = progress;
        self
    }
}

/// Builds [`EpisodeRecord`]s from a stream of steps.
#[derive(Debug, Clone)]
pub struct EpisodeTracker {
    start: Instant,
    steps: u64,
    episodes: u64,
    ret: f64,
    length: u64,
}

impl Default for EpisodeTracker {
    fn default() -> Self {
        Self::new()
    }
}

impl EpisodeTracker {
    /// A tracker whose clock starts now.
    pub fn new() -> Self {
        Self {
            start: Instant::now(),
            steps: 0,
            episodes: 0,
            ret: 0.0,
            length: 0,
        }
    }

    /// Records one step; returns the episode's record if it ended.
    pub fn record_step<O>(&mut self, step: &Step<O>) -> Option<EpisodeRecord> {
        self.record(step.reward, step.done(), &step.info)
    }

    /// Records one step given its parts.
    pub fn record(&mut self, reward: f64, done: bool, info: &Info) -> Option<EpisodeRecord> {
        self.steps += 1;
        self.ret += reward;
        self.length += 1;
        if !done {
            return None;
        }
        let rec = EpisodeRecord {
            step: self.steps,
            episode: self.episodes,
            ret: self.ret,
            length: self.length,
            success: info.success(),
            wall_time: self.start.elapsed().as_secs_f64(),
            progress: info.get(Info::PROGRESS),
        };
        self.episodes += 1;
        self.ret = 0.0;
        self.length = 0;
        Some(rec)
    }

    /// Total steps recorded.
    pub fn steps(&self) -> u64 {
        self.steps
    }

    /// Episodes finished.
    pub fn episodes(&self) -> u64 {
        self.episodes
    }
}

/// The result of an evaluation.
#[derive(Debug, Clone, PartialEq, Serialize)]
#[non_exhaustive]
pub struct EvalRecord {
    /// Training steps when the evaluation ran.
    pub step: u64,
    /// Mean return over the episodes.
    pub mean_return: f64,
    /// Sample standard deviation of the returns.
    pub std_return: f64,
    /// Mean episode length.
    pub mean_length: f64,
    /// Fraction of successful episodes (of those reporting success), if any report it.
    pub success_rate: Option<f64>,
    /// Every episode's return.
    #[serde(skip)]
    pub returns: Vec<f64>,
}

/// Plays `episodes` episodes with `policy`, seeding episode `k` with `seed + k` so that
/// every evaluation sees the same starts. The env must end its episodes (use a
/// TimeLimit).
pub fn evaluate<E, F>(
    env: &mut E,
    mut policy: F,
    episodes: usize,
    seed: u64,
    step: u64,
) -> Result<EvalRecord, HarnessError>
where
    E: Env + ?Sized,
    F: FnMut(&E::Obs) -> E::Action,
{
    try_evaluate(
        env,
        |o| Ok::<_, std::convert::Infallible>(policy(o)),
        episodes,
        seed,
        step,
    )
    .map_err(|e| match e {
        EvalError::Env(e) => HarnessError::Env(e),
        EvalError::Policy(never) => match never {},
    })
}

/// Why [`try_evaluate`] stopped.
#[derive(Debug)]
pub enum EvalError<X> {
    /// The policy failed (the evaluation stops at the first failure).
    Policy(X),
    /// The env failed.
    Env(EnvError),
}

/// [`evaluate`] with a policy that may fail: the first failure ends the evaluation and is
/// returned.
pub fn try_evaluate<E, F, X>(
    env: &mut E,
    mut policy: F,
    episodes: usize,
    seed: u64,
    step: u64,
) -> Result<EvalRecord, EvalError<X>>
where
    E: Env + ?Sized,
    F: FnMut(&E::Obs) -> Result<E::Action, X>,
{
    let mut returns = Vec::with_capacity(episodes);
    let mut lengths = Vec::with_capacity(episodes);
    let mut successes = Vec::new();
    for k in 0..episodes {
        let (mut obs, _) = env
            .reset(Some(seed.wrapping_add(k as u64)))
            .map_err(EvalError::Env)?;
        let (mut ret, mut len) = (0.0, 0.0);
        loop {
            let a = policy(&obs).map_err(EvalError::Policy)?;
            let s = env.step(&a).map_err(EvalError::Env)?;
            ret += s.reward;
            len += 1.0;
            if s.done() {
                if let Some(ok) = s.info.success() {
                    successes.push(if ok { 1.0 } else { 0.0 });
                }
                break;
            }
            obs = s.obs;
        }
        returns.push(ret);
        lengths.push(len);
    }
    Ok(EvalRecord {
        step,
        mean_return: mean(&returns),
        std_return: std_dev(&returns),
        mean_length: mean(&lengths),
        success_rate: (!successes.is_empty()).then(|| mean(&successes)),
        returns,
    })
}

/// Options every learner's `train` function takes: the budget, the seed, evaluation,
/// and where to write the run.
#[derive(Debug, Clone, PartialEq, Serialize, serde::Deserialize)]
pub struct TrainOptions {
    /// Env steps to train for.
    pub total_steps: u64,
    /// Root seed of the run (network init, exploration, env, evaluation).
    pub seed: u64,
    /// Evaluate every this many env steps (0: never during training).
    pub eval_every: u64,
    /// Episodes per evaluation.
    pub eval_episodes: usize,
    /// Run directory for config, logs and checkpoints; `None` writes nothing.
    pub run_dir: Option<PathBuf>,
    /// Write a checkpoint every this many steps (0: only at the end, if `run_dir` is set).
    pub checkpoint_every: u64,
    /// Print a log line after each evaluation.
    pub verbose: bool,
}

impl Default for TrainOptions {
    fn default() -> Self {
        Self {
            total_steps: 100_000,
            seed: 0,
            eval_every: 5_000,
            eval_episodes: 10,
            run_dir: None,
            checkpoint_every: 0,
            verbose: false,
        }
    }
}

/// What a training run returns.
#[derive(Debug, Clone, PartialEq, Serialize)]
#[non_exhaustive]
pub struct TrainReport {
    /// Env steps taken.
    pub steps: u64,
    /// Training episodes finished.
    pub episodes: u64,
    /// Every evaluation, in order.
    pub evals: Vec<EvalRecord>,
    /// Every finished training episode, in order.
    pub episodes_log: Vec<EpisodeRecord>,
    /// Seconds of wall time.
    pub wall_time: f64,
    /// True if a callback (early stopping) ended the run before `total_steps`.
    pub stopped_early: bool,
}

impl TrainReport {
    /// A report (for training loops outside this crate; the struct may grow).
    pub fn new(
        steps: u64,
        episodes: u64,
        evals: Vec<EvalRecord>,
        episodes_log: Vec<EpisodeRecord>,
        wall_time: f64,
        stopped_early: bool,
    ) -> Self {
        Self {
            steps,
            episodes,
            evals,
            episodes_log,
            wall_time,
            stopped_early,
        }
    }

    /// The last evaluation, if any.
    pub fn last_eval(&self) -> Option<&EvalRecord> {
        self.evals.last()
    }

    /// The best mean evaluation return, if any.
    pub fn best_eval_return(&self) -> Option<f64> {
        self.evals.iter().map(|e| e.mean_return).reduce(f64::max)
    }
}

/// What a callback asks the loop to do.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Control {
    /// Go on training.
    Continue,
    /// Stop training now.
    Stop,
}

/// Hooks into a training loop. Every method has a default that does nothing.
pub trait Callback {
    /// After every env step, with the total step count.
    fn on_step(&mut self, _step: u64) -> Control {
        Control::Continue
    }
    /// After every finished training episode.
    fn on_episode(&mut self, _record: &EpisodeRecord) -> Control {
        Control::Continue
    }
    /// After every evaluation.
    fn on_eval(&mut self, _record: &EvalRecord) -> Control {
        Control::Continue
    }
}

/// Stops training when the evaluation return has not improved for `patience`
/// evaluations, but never before `min_steps` (the thesis's rule: an evaluation every 500
/// steps, patience 10, minimum 40 000 steps).
#[derive(Debug, Clone, PartialEq)]
pub struct EarlyStopping {
    /// Evaluations without improvement before stopping.
    pub patience: usize,
    /// No stop before this many steps.
    pub min_steps: u64,
    best: f64,
    since_best: usize,
}

impl EarlyStopping {
    /// A rule with the given patience and minimum.
    pub fn new(patience: usize, min_steps: u64) -> Self {
        Self {
            patience,
            min_steps,
            best: f64::NEG_INFINITY,
            since_best: 0,
        }
    }

    /// The thesis defaults: patience 10, minimum 40 000 steps.
    pub fn thesis() -> Self {
        Self::new(10, 40_000)
    }

    /// The best evaluation return so far.
    pub fn best(&self) -> f64 {
        self.best
    }
}

impl Callback for EarlyStopping {
    fn on_eval(&mut self, r: &EvalRecord) -> Control {
        if r.mean_return > self.best {
            self.best = r.mean_return;
            self.since_best = 0;
        } else {
            self.since_best += 1;
        }
        if r.step >= self.min_steps && self.since_best >= self.patience {
            Control::Stop
        } else {
            Control::Continue
        }
    }
}

/// Several callbacks as one: every hook runs on each of them, in order, and the result is
/// [`Control::Stop`] if any of them says stop.
pub struct Callbacks<'a, 'b>(pub &'a mut [&'b mut dyn Callback]);

impl Callback for Callbacks<'_, '_> {
    fn on_step(&mut self, step: u64) -> Control {
        let mut stop = false;
        for cb in self.0.iter_mut() {
            stop |= cb.on_step(step) == Control::Stop;
        }
        if stop {
            Control::Stop
        } else {
            Control::Continue
        }
    }
    fn on_episode(&mut self, record: &EpisodeRecord) -> Control {
        let mut stop = false;
        for cb in self.0.iter_mut() {
            stop |= cb.on_episode(record) == Control::Stop;
        }
        if stop {
            Control::Stop
        } else {
            Control::Continue
        }
    }
    fn on_eval(&mut self, record: &EvalRecord) -> Control {
        let mut stop = false;
        for cb in self.0.iter_mut() {
            stop |= cb.on_eval(record) == Control::Stop;
        }
        if stop {
            Control::Stop
        } else {
            Control::Continue
        }
    }
}

/// Stops training at the first evaluation whose mean return reaches the threshold.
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

/// Appends rows to a CSV file with a fixed header.
#[derive(Debug)]
pub struct CsvLog {
    path: PathBuf,
    file: File,
}

impl CsvLog {
    /// Creates (or truncates) `path` and writes `header`.
    pub fn create(path: &Path, header: &[&str]) -> Result<Self, HarnessError> {
        let mut file = File::create(path).map_err(io_err("create", path))?;
        writeln!(file, "{}", header.join(",")).map_err(io_err("write", path))?;
        Ok(Self {
            path: path.to_path_buf(),
            file,
        })
    }

    /// Opens `path` for appending (for resumed runs); writes `header` if the file is new.
    pub fn append(path: &Path, header: &[&str]) -> Result<Self, HarnessError> {
        if !path.exists() {
            return Self::create(path, header);
        }
        let file = OpenOptions::new()
            .append(true)
            .open(path)
            .map_err(io_err("open", path))?;
        Ok(Self {
            path: path.to_path_buf(),
            file,
        })
    }

    /// Writes one row of already formatted fields.
    pub fn row(&mut self, fields: &[String]) -> Result<(), HarnessError> {
        writeln!(self.file, "{}", fields.join(",")).map_err(io_err("write", &self.path))
    }

    /// Flushes to the OS.
    pub fn flush(&mut self) -> Result<(), HarnessError> {
        self.file.flush().map_err(io_err("flush", &self.path))
    }
}

/// Keeps the header and the rows of a CSV log whose first field (the env step) is at most
/// `step`. A missing file is left missing; a row whose step does not parse is kept.
fn truncate_after_step(path: &Path, step: u64) -> Result<(), HarnessError> {
    let text = match fs::read_to_string(path) {
        Ok(t) => t,
        Err(e) if e.kind() == io::ErrorKind::NotFound => return Ok(()),
        Err(e) => return Err(io_err("read", path)(e)),
    };
    let mut kept = String::with_capacity(text.len());
    let mut dropped = false;
    for (i, line) in text.lines().enumerate() {
        let later = i > 0
            && line
                .split(',')
                .next()
                .and_then(|f| f.parse::<u64>().ok())
                .is_some_and(|s| s > step);
        if later {
            dropped = true;
        } else {
            kept.push_str(line);
            kept.push('\n');
        }
    }
    if dropped {
        atomic_write(path, kept.as_bytes())?;
    }
    Ok(())
}

fn opt_bool(b: Option<bool>) -> String {
    b.map_or_else(String::new, |b| u8::from(b).to_string())
}

/// A run directory: `config.toml`, `progress.csv` (one row per training episode),
/// `eval.csv` (one row per evaluation), and checkpoints, all under one folder.
#[derive(Debug)]
pub struct RunDir {
    root: PathBuf,
    progress: CsvLog,
    eval: CsvLog,
}

/// Header of `progress.csv`.
pub const PROGRESS_HEADER: [&str; 7] = [
    "step",
    "episode",
    "return",
    "length",
    "success",
    "wall_time",
    "progress",
];
/// Header of `eval.csv`.
pub const EVAL_HEADER: [&str; 5] = [
    "step",
    "mean_return",
    "std_return",
    "mean_length",
    "success_rate",
];

impl RunDir {
    /// Creates `root` (and parents) and the CSV logs, writing `config` as TOML.
    pub fn create(root: impl Into<PathBuf>, config: &impl Serialize) -> Result<Self, HarnessError> {
        let root = root.into();
        fs::create_dir_all(&root).map_err(io_err("create directory", &root))?;
        let toml = toml::to_string_pretty(config)
            .map_err(|e| HarnessError::Serialize(format!("the config: {e}")))?;
        atomic_write(&root.join("config.toml"), toml.as_bytes())?;
        Self::open_logs(root, false)
    }

    /// Reopens an existing run directory for a resumed run; logs are appended to.
    pub fn resume(root: impl Into<PathBuf>) -> Result<Self, HarnessError> {
        let root = root.into();
        if !root.is_dir() {
            return Err(HarnessError::Io {
                op: "open run directory",
                path: root,
                source: io::Error::from(io::ErrorKind::NotFound),
            });
        }
        Self::open_logs(root, true)
    }

    /// Reopens a run directory for a run resumed from its checkpoint at env step `step`:
    /// rows of `progress.csv` and `eval.csv` logged after that step (by a run that went on
    /// past its last checkpoint and then crashed) are dropped, each file rewritten
    /// atomically, so that the resumed run's rows follow without duplicates.
    pub fn resume_at(root: impl Into<PathBuf>, step: u64) -> Result<Self, HarnessError> {
        let root = root.into();
        for name in ["progress.csv", "eval.csv"] {
            truncate_after_step(&root.join(name), step)?;
        }
        Self::resume(root)
    }

    fn open_logs(root: PathBuf, append: bool) -> Result<Self, HarnessError> {
        let open = if append {
            CsvLog::append
        } else {
            CsvLog::create
        };
        let progress = open(&root.join("progress.csv"), &PROGRESS_HEADER)?;
        let eval = open(&root.join("eval.csv"), &EVAL_HEADER)?;
        Ok(Self {
            root,
            progress,
            eval,
        })
    }

    /// The directory.
    pub fn path(&self) -> &Path {
        &self.root
    }

    /// Logs a training episode.
    pub fn log_episode(&mut self, r: &EpisodeRecord) -> Result<(), HarnessError> {
        self.progress.row(&[
            r.step.to_string(),
            r.episode.to_string(),
            format!("{}", r.ret),
            r.length.to_string(),
            opt_bool(r.success),
            format!("{:.3}", r.wall_time),
            r.progress.map_or_else(String::new, |p| format!("{p}")),
        ])
    }

    /// Logs an evaluation.
    pub fn log_eval(&mut self, r: &EvalRecord) -> Result<(), HarnessError> {
        self.eval.row(&[
            r.step.to_string(),
            format!("{}", r.mean_return),
            format!("{}", r.std_return),
            format!("{}", r.mean_length),
            r.success_rate.map_or_else(String::new, |s| format!("{s}")),
        ])?;
        self.eval.flush()?;
        self.progress.flush()
    }

    /// Writes `bytes` as the checkpoint file `name` (for example `model.safetensors`),
    /// atomically.
    pub fn write_checkpoint(&self, name: &str, bytes: &[u8]) -> Result<PathBuf, HarnessError> {
        let dir = self.root.join("checkpoint");
        fs::create_dir_all(&dir).map_err(io_err("create directory", &dir))?;
        let path = dir.join(name);
        atomic_write(&path, bytes)?;
        Ok(path)
    }

    /// Reads the checkpoint file `name`.
    pub fn read_checkpoint(&self, name: &str) -> Result<Vec<u8>, HarnessError> {
        let path = self.root.join("checkpoint").join(name);
        fs::read(&path).map_err(io_err("read", &path))
    }

    /// Writes any other file of the run (a report, a plot), atomically.
    pub fn write_file(&self, name: &str, bytes: &[u8]) -> Result<PathBuf, HarnessError> {
        let path = self.root.join(name);
        atomic_write(&path, bytes)?;
        Ok(path)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::wrappers::TimeLimit;
    use crate::wrappers::testenv::Counter;

    #[derive(Serialize)]
    struct Cfg {
        lr: f64,
        name: String,
    }

    #[test]
    fn atomic_write_replaces_and_leaves_no_temp_file() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("ckpt.bin");
        atomic_write(&p, b"first").unwrap();
        atomic_write(&p, b"second").unwrap();
        assert_eq!(fs::read(&p).unwrap(), b"second");
        let names: Vec<_> = fs::read_dir(dir.path())
            .unwrap()
            .map(|e| e.unwrap().file_name())
            .collect();
        assert_eq!(names.len(), 1, "{names:?}");
    }

    #[test]
    fn atomic_write_to_a_missing_directory_names_the_path() {
        let err = atomic_write(Path::new("/nonexistent-kestrel-dir/x.bin"), b"x").unwrap_err();
        assert!(
            err.to_string().contains("/nonexistent-kestrel-dir"),
            "{err}"
        );
    }

    #[test]
    fn run_dir_writes_config_logs_and_checkpoints() {
        let dir = tempfile::tempdir().unwrap();
        let root = dir.path().join("run");
        let mut run = RunDir::create(
            &root,
            &Cfg {
                lr: 1e-3,
                name: "td3".into(),
            },
        )
        .unwrap();
        let mut tracker = EpisodeTracker::new();
        let mut rec = None;
        for t in 0..3 {
            rec = tracker.record(1.5, t == 2, &Info::new().with(Info::SUCCESS, 1.0));
        }
        let rec = rec.unwrap();
        assert_eq!((rec.ret, rec.length, rec.success), (4.5, 3, Some(true)));
        run.log_episode(&rec).unwrap();
        let ev = EvalRecord {
            step: 3,
            mean_return: 1.0,
            std_return: 0.0,
            mean_length: 3.0,
            success_rate: None,
            returns: vec![],
        };
        run.log_eval(&ev).unwrap();
        run.write_checkpoint("model.bin", b"weights").unwrap();
        assert_eq!(run.read_checkpoint("model.bin").unwrap(), b"weights");
        let cfg = fs::read_to_string(root.join("config.toml")).unwrap();
        assert!(
            cfg.contains("lr = 0.001") && cfg.contains("name = \"td3\""),
            "{cfg}"
        );
        let progress = fs::read_to_string(root.join("progress.csv")).unwrap();
        assert_eq!(
            progress
                .lines()
                .nth(1)
                .unwrap()
                .split(',')
                .take(5)
                .collect::<Vec<_>>(),
            ["3", "0", "4.5", "3", "1"]
        );
        drop(run);
        let mut again = RunDir::resume(&root).unwrap();
        again.log_episode(&rec).unwrap();
        again.log_eval(&ev).unwrap();
        let progress = fs::read_to_string(root.join("progress.csv")).unwrap();
        assert_eq!(progress.lines().count(), 3, "header + 2 rows after resume");
        drop(again);

        // A run that logged past its last checkpoint (step 3) and crashed: resuming at
        // step 3 drops the later rows, so the resumed run does not log them twice.
        let later = EpisodeRecord {
            step: 9,
            ..rec.clone()
        };
        let mut crashed = RunDir::resume(&root).unwrap();
        crashed.log_episode(&later).unwrap();
        crashed
            .log_eval(&EvalRecord {
                step: 8,
                ..ev.clone()
            })
            .unwrap();
        drop(crashed);
        let resumed = RunDir::resume_at(&root, 3).unwrap();
        drop(resumed);
        let progress = fs::read_to_string(root.join("progress.csv")).unwrap();
        let steps: Vec<&str> = progress
            .lines()
            .map(|l| l.split(',').next().unwrap())
            .collect();
        assert_eq!(steps, ["step", "3", "3"]);
        let eval = fs::read_to_string(root.join("eval.csv")).unwrap();
        assert_eq!(
            eval.lines().count(),
            3,
            "header + the two step-3 evals: {eval}"
        );
    }

    #[test]
    fn evaluate_is_deterministic_and_correct() {
        let mut env = TimeLimit::new(Counter::new(4), 10).unwrap();
        let r = evaluate(&mut env, |_| vec![1.0], 3, 0, 0).unwrap();
        // Rewards 1 + 2 + 3 + 4 per episode.
        assert_eq!(r.returns, vec![10.0; 3]);
        assert_eq!(r.mean_length, 4.0);
        assert_eq!(r.success_rate, None);
    }

    #[test]
    fn early_stopping_waits_for_min_steps_and_patience() {
        let mut es = EarlyStopping::new(2, 100);
        let ev = |step, m| EvalRecord {
            step,
            mean_return: m,
            std_return: 0.0,
            mean_length: 0.0,
            success_rate: None,
            returns: vec![],
        };
        assert_eq!(es.on_eval(&ev(10, 5.0)), Control::Continue);
        assert_eq!(es.on_eval(&ev(20, 4.0)), Control::Continue);
        assert_eq!(
            es.on_eval(&ev(30, 4.0)),
            Control::Continue,
            "patience met but before min_steps"
        );
        assert_eq!(es.on_eval(&ev(100, 3.0)), Control::Stop);
        let mut es = EarlyStopping::new(2, 0);
        es.on_eval(&ev(1, 1.0));
        es.on_eval(&ev(2, 0.0));
        assert_eq!(
            es.on_eval(&ev(3, 2.0)),
            Control::Continue,
            "improvement resets patience"
        );
    }
}
