//! The checkpoint envelope every learner family shares.
//!
//! A run checkpoint is a folder `checkpoint/` in the run directory holding the algorithm's
//! parts (for example `agent.safetensors` and `replay.bin`) and `run.json`, the
//! [`RunEnvelope`]: the format, the algorithm, the seed, the config, the env's spaces, the
//! loop's state (counters, the current episode's cursor, the evaluations, a cursor into
//! `progress.csv`), and the FNV-1a hash of every part. The parts are written first and the
//! envelope last, each atomically, so the envelope is the commit point: a crash between two
//! writes leaves an envelope whose hashes do not match the parts, which
//! [`RunCheckpoint::verify`] reports instead of resuming a mix of two checkpoints.
//!
//! ```
//! use kestrel_core::checkpoint::{RunCheckpoint, RunEnvelope, FORMAT};
//!
//! let dir = tempfile::tempdir()?;
//! let mut ck = RunCheckpoint::new();
//! ck.add_part("weights.bin", vec![1, 2, 3]);
//! let env = RunEnvelope::new("td3", 7, "{}".into(), "obs".into(), "act".into(), serde_json::json!({"step": 10}));
//! ck.seal(env)?;
//! ck.write(dir.path())?;
//!
//! let back = RunCheckpoint::read(dir.path())?;
//! let env = back.verify("td3", 7, "{}", "obs", "act")?;
//! assert_eq!(env.format, FORMAT);
//! assert_eq!(back.part("weights.bin")?, &[1, 2, 3]);
//! // Another seed is refused, naming both.
//! assert!(back.verify("td3", 8, "{}", "obs", "act").unwrap_err().to_string().contains("seed"));
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```

use std::collections::BTreeMap;
use std::io;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};
use thiserror::Error;

use crate::harness::{EpisodeRecord, HarnessError, atomic_write};
use crate::resume::ResumeError;
pub use crate::seed::fnv1a;

/// The format tag of [`RunEnvelope`]s written by this version.
pub const FORMAT: &str = "kestrel/run/2";

/// The envelope's file name inside `checkpoint/`.
pub const ENVELOPE_FILE: &str = "run.json";

/// Why a checkpoint cannot be written, read or resumed.
#[derive(Debug, Error)]
#[non_exhaustive]
pub enum CheckpointError {
    /// A file could not be read or written.
    #[error("{op} {path}: {source}")]
    Io {
        /// What was being done.
        op: &'static str,
        /// The file.
        path: PathBuf,
        /// The underlying error.
        #[source]
        source: io::Error,
    },
    /// The checkpoint was written in another format.
    #[error(
        "checkpoint format changed: found {found}, this version reads {FORMAT:?}. Resume it \
         with the version that wrote it, or start the run again; its policy still loads \
         (`kestrel eval`)"
    )]
    FormatChanged {
        /// What was found.
        found: String,
    },
    /// The checkpoint belongs to another run: another algorithm, seed, config or env.
    #[error("the checkpoint's {what} is {saved}, the run being restored has {given}")]
    Mismatch {
        /// What differs (`algorithm`, `seed`, `config`, `observation space`, ...).
        what: &'static str,
        /// The checkpoint's value.
        saved: String,
        /// The caller's value.
        given: String,
    },
    /// A part is missing from the checkpoint.
    #[error("checkpoint part `{0}` is missing")]
    MissingPart(String),
    /// A part's hash is not the one the envelope recorded.
    #[error(
        "checkpoint part `{part}` does not belong to this envelope (FNV-1a {found:016x}, \
         expected {expected:016x}): a crash between two writes, or files of two checkpoints"
    )]
    PartMismatch {
        /// The part.
        part: String,
        /// Its hash.
        found: u64,
        /// The hash the envelope recorded.
        expected: u64,
    },
    /// A part or the envelope does not decode.
    #[error("checkpoint part `{part}` is corrupt")]
    Corrupt {
        /// The part (or `run.json`), and what in it.
        part: String,
        /// Why it does not decode.
        #[source]
        source: Box<dyn std::error::Error + Send + Sync>,
    },
    /// The env could not be brought back to the checkpoint's point.
    #[error("restoring the env: {0}")]
    Resume(#[from] ResumeError),
    /// Resuming needs a run directory.
    #[error("resume needs TrainOptions::run_dir (the run directory holding checkpoint/)")]
    NoRunDir,
}

impl CheckpointError {
    /// A part (or a field of the envelope) that does not decode, keeping the cause.
    pub fn corrupt(
        part: impl Into<String>,
        source: impl Into<Box<dyn std::error::Error + Send + Sync>>,
    ) -> Self {
        Self::Corrupt {
            part: part.into(),
            source: source.into(),
        }
    }

    /// A mismatch between the checkpoint and the caller.
    pub fn mismatch(
        what: &'static str,
        saved: impl std::fmt::Display,
        given: impl std::fmt::Display,
    ) -> Self {
        Self::Mismatch {
            what,
            saved: saved.to_string(),
            given: given.to_string(),
        }
    }
}

impl From<HarnessError> for CheckpointError {
    fn from(e: HarnessError) -> Self {
        match e {
            HarnessError::Io { op, path, source } => Self::Io { op, path, source },
            other => Self::corrupt(ENVELOPE_FILE, other.to_string()),
        }
    }
}

/// What a run checkpoint says about the run: written as `checkpoint/run.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[non_exhaustive]
pub struct RunEnvelope {
    /// [`FORMAT`].
    pub format: String,
    /// The algorithm (`dqn`, `td3`, `ppo`, ...).
    pub algo: String,
    /// The root seed of the run (`TrainOptions::seed`).
    pub seed: u64,
    /// The algorithm's config, as JSON.
    pub config: String,
    /// The training env's observation space, as its `Debug` text.
    pub observation_space: String,
    /// The training env's action space, as its `Debug` text.
    pub action_space: String,
    /// Wall time of the run so far, as `f64` bits.
    pub wall_bits: u64,
    /// The training loop's state (its own layout, exact: floats stored as bits).
    pub state: serde_json::Value,
    /// The FNV-1a hash of every part, by file name (set by [`RunCheckpoint::seal`]).
    pub parts: BTreeMap<String, String>,
}

impl RunEnvelope {
    /// An envelope of the current format; its part hashes are filled in by
    /// [`RunCheckpoint::seal`].
    pub fn new(
        algo: &str,
        seed: u64,
        config: String,
        observation_space: String,
        action_space: String,
        state: serde_json::Value,
    ) -> Self {
        Self {
            format: FORMAT.into(),
            algo: algo.into(),
            seed,
            config,
            observation_space,
            action_space,
            wall_bits: 0f64.to_bits(),
            state,
            parts: BTreeMap::new(),
        }
    }

    /// The loop state as `T`.
    pub fn state<T: serde::de::DeserializeOwned>(&self) -> Result<T, CheckpointError> {
        serde_json::from_value(self.state.clone())
            .map_err(|e| CheckpointError::corrupt(format!("{ENVELOPE_FILE} (state)"), e))
    }

    /// The wall time recorded, in seconds.
    pub fn wall_time(&self) -> f64 {
        f64::from_bits(self.wall_bits)
    }

    /// Reads `<run_dir>/checkpoint/run.json` alone (not the parts it lists, which may hold
    /// a whole replay buffer), checking only its format.
    pub fn read(run_dir: &Path) -> Result<Self, CheckpointError> {
        let path = run_dir.join("checkpoint").join(ENVELOPE_FILE);
        let bytes = std::fs::read(&path).map_err(|source| CheckpointError::Io {
            op: "read",
            path,
            source,
        })?;
        let mut ck = RunCheckpoint::new();
        ck.envelope = bytes;
        ck.envelope()
    }
}

/// A whole run checkpoint in memory: the parts and (once sealed) the envelope.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct RunCheckpoint {
    parts: Vec<(String, Vec<u8>)>,
    envelope: Vec<u8>,
}

impl RunCheckpoint {
    /// An empty checkpoint.
    pub fn new() -> Self {
        Self::default()
    }

    /// Adds (or replaces) a part.
    pub fn add_part(&mut self, name: impl Into<String>, bytes: Vec<u8>) {
        let name = name.into();
        self.parts.retain(|(n, _)| *n != name);
        self.parts.push((name, bytes));
    }

    /// The part `name`.
    pub fn part(&self, name: &str) -> Result<&[u8], CheckpointError> {
        self.parts
            .iter()
            .find(|(n, _)| n == name)
            .map(|(_, b)| b.as_slice())
            .ok_or_else(|| CheckpointError::MissingPart(name.into()))
    }

    /// The parts' names, in order.
    pub fn part_names(&self) -> impl Iterator<Item = &str> {
        self.parts.iter().map(|(n, _)| n.as_str())
    }

    /// Records every part's hash in `envelope` and stores it.
    pub fn seal(&mut self, mut envelope: RunEnvelope) -> Result<(), CheckpointError> {
        envelope.parts = self
            .parts
            .iter()
            .map(|(n, b)| (n.clone(), format!("{:016x}", fnv1a(b))))
            .collect();
        self.envelope = serde_json::to_vec_pretty(&envelope)
            .map_err(|e| CheckpointError::corrupt(ENVELOPE_FILE, e))?;
        Ok(())
    }

    /// The envelope, parsed, without any check beyond the format.
    pub fn envelope(&self) -> Result<RunEnvelope, CheckpointError> {
        #[derive(Deserialize)]
        struct Tag {
            format: Option<String>,
        }
        let tag: Tag = serde_json::from_slice(&self.envelope)
            .map_err(|e| CheckpointError::corrupt(ENVELOPE_FILE, e))?;
        match tag.format.as_deref() {
            Some(FORMAT) => {}
            other => {
                return Err(CheckpointError::FormatChanged {
                    found: format!("{other:?}"),
                });
            }
        }
        serde_json::from_slice(&self.envelope)
            .map_err(|e| CheckpointError::corrupt(ENVELOPE_FILE, e))
    }

    /// Parses the envelope and checks it against the run being restored: the algorithm,
    /// the seed, the config (as JSON), the spaces (as `Debug` text), and every part's hash.
    pub fn verify(
        &self,
        algo: &str,
        seed: u64,
        config: &str,
        observation_space: &str,
        action_space: &str,
    ) -> Result<RunEnvelope, CheckpointError> {
        let env = self.envelope()?;
        if env.algo != algo {
            return Err(CheckpointError::mismatch("algorithm", &env.algo, algo));
        }
        if env.seed != seed {
            return Err(CheckpointError::mismatch("seed", env.seed, seed));
        }
        if env.config != config {
            let (saved, given) = config_diff(&env.config, config);
            return Err(CheckpointError::mismatch("config", saved, given));
        }
        if env.observation_space != observation_space {
            return Err(CheckpointError::mismatch(
                "observation space",
                &env.observation_space,
                observation_space,
            ));
        }
        if env.action_space != action_space {
            return Err(CheckpointError::mismatch(
                "action space",
                &env.action_space,
                action_space,
            ));
        }
        for (name, hash) in &env.parts {
            let bytes = self.part(name)?;
            let expected = u64::from_str_radix(hash, 16).map_err(|e| {
                CheckpointError::corrupt(format!("{ENVELOPE_FILE} (hash of {name})"), e)
            })?;
            let found = fnv1a(bytes);
            if found != expected {
                return Err(CheckpointError::PartMismatch {
                    part: name.clone(),
                    found,
                    expected,
                });
            }
        }
        Ok(env)
    }

    /// Writes the parts, then the envelope, into `<run_dir>/checkpoint/`, each atomically.
    pub fn write(&self, run_dir: &Path) -> Result<(), CheckpointError> {
        let dir = run_dir.join("checkpoint");
        std::fs::create_dir_all(&dir).map_err(|source| CheckpointError::Io {
            op: "create directory",
            path: dir.clone(),
            source,
        })?;
        for (name, bytes) in &self.parts {
            atomic_write(&dir.join(name), bytes)?;
        }
        atomic_write(&dir.join(ENVELOPE_FILE), &self.envelope)?;
        Ok(())
    }

    /// Reads `<run_dir>/checkpoint/`: the envelope and the parts it lists. A folder of an
    /// earlier format (no `run.json`) is a [`CheckpointError::FormatChanged`].
    pub fn read(run_dir: &Path) -> Result<Self, CheckpointError> {
        let dir = run_dir.join("checkpoint");
        let read = |name: &str| {
            let path = dir.join(name);
            std::fs::read(&path).map_err(|source| CheckpointError::Io {
                op: "read",
                path,
                source,
            })
        };
        let env_path = dir.join(ENVELOPE_FILE);
        if !env_path.exists() && dir.is_dir() {
            let older: Vec<String> = std::fs::read_dir(&dir)
                .map(|it| {
                    it.filter_map(Result::ok)
                        .map(|e| e.file_name().to_string_lossy().into_owned())
                        .filter(|n| {
                            let ext = Path::new(n).extension().and_then(|e| e.to_str());
                            matches!(ext, Some("safetensors" | "bin"))
                        })
                        .collect()
                })
                .unwrap_or_default();
            if !older.is_empty() {
                return Err(CheckpointError::FormatChanged {
                    found: format!(
                        "{} without {ENVELOPE_FILE} (format 1, kestrel 0.1)",
                        older.join(" + ")
                    ),
                });
            }
        }
        let mut ck = Self {
            parts: Vec::new(),
            envelope: read(ENVELOPE_FILE)?,
        };
        for name in ck.envelope()?.parts.keys() {
            let bytes = read(name)?;
            ck.parts.push((name.clone(), bytes));
        }
        Ok(ck)
    }
}

fn walk(a: &serde_json::Value, b: &serde_json::Value, path: &str) -> Option<(String, String)> {
    match (a, b) {
        (serde_json::Value::Object(x), serde_json::Value::Object(y)) => {
            let keys: std::collections::BTreeSet<&String> = x.keys().chain(y.keys()).collect();
            keys.into_iter().find_map(|k| {
                let p = if path.is_empty() {
                    k.clone()
                } else {
                    format!("{path}.{k}")
                };
                match (x.get(k), y.get(k)) {
                    (Some(u), Some(v)) => walk(u, v, &p),
                    (u, v) => Some((
                        format!("{p} = {}", u.map_or("(none)".into(), ToString::to_string)),
                        format!("{p} = {}", v.map_or("(none)".into(), ToString::to_string)),
                    )),
                }
            })
        }
        _ if a == b => None,
        _ => Some((format!("{path} = {a}"), format!("{path} = {b}"))),
    }
}

/// Reads the first `n` episode rows of a run's `progress.csv` back, for a resumed run's
/// report (exact: Rust prints floats so that they parse back to the same bits; the wall
/// time is rounded to milliseconds as logged). The checkpoint keeps only the count.
pub fn read_episode_log(path: &Path, n: u64) -> Result<Vec<EpisodeRecord>, CheckpointError> {
    let text = match std::fs::read_to_string(path) {
        Ok(t) => t,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound && n == 0 => return Ok(Vec::new()),
        Err(source) => {
            return Err(CheckpointError::Io {
                op: "read",
                path: path.to_path_buf(),
                source,
            });
        }
    };
    let bad = |line: usize, what: &str| {
        CheckpointError::corrupt(format!("{} line {line}", path.display()), what.to_string())
    };
    let mut out = Vec::with_capacity(n as usize);
    for (i, line) in text.lines().enumerate().skip(1).take(n as usize) {
        let f: Vec<&str> = line.split(',').collect();
        // Six fields before the `progress` column was added, seven since.
        if f.len() != 6 && f.len() != 7 {
            return Err(bad(i + 1, "expected 6 or 7 fields"));
        }
        let num = |k: usize| {
            f[k].parse::<u64>()
                .map_err(|_| bad(i + 1, "not an integer"))
        };
        let flt = |k: usize| f[k].parse::<f64>().map_err(|_| bad(i + 1, "not a number"));
        out.push(EpisodeRecord {
            step: num(0)?,
            episode: num(1)?,
            ret: flt(2)?,
            length: num(3)?,
            success: match f[4] {
                "" => None,
                "0" => Some(false),
                "1" => Some(true),
                _ => return Err(bad(i + 1, "success is not 0, 1 or empty")),
            },
            wall_time: flt(5)?,
            progress: match f.get(6) {
                None | Some(&"") => None,
                Some(_) => Some(flt(6)?),
            },
        });
    }
    if out.len() as u64 != n {
        return Err(bad(
            out.len() + 1,
            "progress.csv has fewer episodes than the checkpoint logged",
        ));
    }
    Ok(out)
}

/// Parses a metadata value of a part as JSON (for algorithms that keep counters and
/// generator states in their safetensors metadata).
pub fn parse_json<T: serde::de::DeserializeOwned>(
    part: &str,
    key: &str,
    text: Option<&str>,
) -> Result<T, CheckpointError> {
    let text =
        text.ok_or_else(|| CheckpointError::corrupt(part, format!("missing metadata `{key}`")))?;
    serde_json::from_str(text).map_err(|e| CheckpointError::corrupt(format!("{part} (`{key}`)"), e))
}

/// The first differing key of two configs' JSON (whole texts if they do not parse).
fn config_diff(saved: &str, given: &str) -> (String, String) {
    let (Ok(a), Ok(b)) = (
        serde_json::from_str::<serde_json::Value>(saved),
        serde_json::from_str::<serde_json::Value>(given),
    ) else {
        return (saved.into(), given.into());
    };
    walk(&a, &b, "").unwrap_or((saved.into(), given.into()))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sealed() -> RunCheckpoint {
        let mut ck = RunCheckpoint::new();
        ck.add_part("a.bin", vec![1, 2, 3]);
        ck.add_part("b.bin", vec![4]);
        ck.seal(RunEnvelope::new(
            "td3",
            3,
            r#"{"lr":0.1,"off":{"gamma":0.99}}"#.into(),
            "O".into(),
            "A".into(),
            serde_json::json!({"step": 5}),
        ))
        .unwrap();
        ck
    }

    #[test]
    fn write_read_verify_round_trips() {
        let dir = tempfile::tempdir().unwrap();
        let ck = sealed();
        ck.write(dir.path()).unwrap();
        let back = RunCheckpoint::read(dir.path()).unwrap();
        assert_eq!(back.part("a.bin").unwrap(), &[1, 2, 3]);
        let env = back
            .verify("td3", 3, r#"{"lr":0.1,"off":{"gamma":0.99}}"#, "O", "A")
            .unwrap();
        assert_eq!(env.state::<serde_json::Value>().unwrap()["step"], 5);
    }

    #[test]
    fn every_mismatch_is_named() {
        let ck = sealed();
        let cfg = r#"{"lr":0.1,"off":{"gamma":0.99}}"#;
        let err = |r: Result<RunEnvelope, CheckpointError>| r.unwrap_err().to_string();
        assert!(err(ck.verify("sac", 3, cfg, "O", "A")).contains("algorithm is td3"));
        assert!(err(ck.verify("td3", 4, cfg, "O", "A")).contains("seed is 3"));
        let e = err(ck.verify("td3", 3, r#"{"lr":0.1,"off":{"gamma":0.9}}"#, "O", "A"));
        assert!(
            e.contains("off.gamma = 0.99") && e.contains("off.gamma = 0.9"),
            "{e}"
        );
        assert!(err(ck.verify("td3", 3, cfg, "X", "A")).contains("observation space"));
        assert!(err(ck.verify("td3", 3, cfg, "O", "X")).contains("action space"));
    }

    #[test]
    fn a_part_of_another_checkpoint_is_refused() {
        let mut ck = sealed();
        ck.add_part("b.bin", vec![5]);
        let e = ck
            .verify("td3", 3, r#"{"lr":0.1,"off":{"gamma":0.99}}"#, "O", "A")
            .unwrap_err();
        assert!(
            matches!(e, CheckpointError::PartMismatch { ref part, .. } if part == "b.bin"),
            "{e}"
        );
    }

    #[test]
    fn an_old_format_folder_says_the_format_changed() {
        let dir = tempfile::tempdir().unwrap();
        std::fs::create_dir_all(dir.path().join("checkpoint")).unwrap();
        std::fs::write(dir.path().join("checkpoint/agent.safetensors"), b"x").unwrap();
        let e = RunCheckpoint::read(dir.path()).unwrap_err();
        assert!(matches!(e, CheckpointError::FormatChanged { .. }), "{e}");
        assert!(e.to_string().contains("format changed"), "{e}");
        // An envelope of another format tag, too.
        let mut ck = sealed();
        ck.envelope = br#"{"format":"kestrel/run/9"}"#.to_vec();
        assert!(matches!(
            ck.envelope(),
            Err(CheckpointError::FormatChanged { .. })
        ));
        // No checkpoint at all is an I/O error naming the file.
        let empty = tempfile::tempdir().unwrap();
        let e = RunCheckpoint::read(empty.path()).unwrap_err();
        assert!(e.to_string().contains("run.json"), "{e}");
    }
}
