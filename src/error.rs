//! The error type of the experiment layer (`eval`, `reproduce`, `report`, `sweep`).

use std::path::PathBuf;

use thiserror::Error;

/// A boxed error from a learner crate or the training front end.
pub type BoxError = Box<dyn std::error::Error + Send + Sync>;

/// What went wrong in an experiment command. Every variant names the offending value and,
/// where there is one, the file.
#[derive(Debug, Error)]
#[non_exhaustive]
pub enum Error {
    /// A name that is not registered (paper, cell, env, algorithm, metric).
    #[error("unknown {what} `{name}`; known: {known}")]
    UnknownName {
        /// What kind of name (`paper`, `cell`, ...).
        what: &'static str,
        /// The name given.
        name: String,
        /// The registered names.
        known: String,
    },
    /// Reading or writing a file failed.
    #[error("{op} {path}: {source}")]
    Io {
        /// What was being done.
        op: &'static str,
        /// The file.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
    /// A file that exists but cannot be parsed.
    #[error("{path}: {message}")]
    Parse {
        /// The file.
        path: PathBuf,
        /// What is wrong with it.
        message: String,
    },
    /// Run directories that cannot be merged or resumed together.
    #[error("{0}")]
    Mismatch(String),
    /// A bad argument or spec.
    #[error("{0}")]
    Invalid(String),
    /// Training or evaluating a run failed.
    #[error("run {dir}: {source}")]
    Run {
        /// The run directory.
        dir: PathBuf,
        /// The cause.
        source: BoxError,
    },
    /// Some runs of a batch failed (the others finished).
    #[error("{failed} of {total} runs failed:\n{details}")]
    Batch {
        /// Failed runs.
        failed: usize,
        /// All runs.
        total: usize,
        /// One line per failure.
        details: String,
    },
}

impl Error {
    /// A failure of the run in `dir`, keeping its cause.
    pub fn run(dir: impl Into<PathBuf>, source: impl Into<BoxError>) -> Self {
        Error::Run {
            dir: dir.into(),
            source: source.into(),
        }
    }

    /// An I/O error with its operation and path.
    pub fn io(op: &'static str, path: impl Into<PathBuf>) -> impl FnOnce(std::io::Error) -> Self {
        let path = path.into();
        move |source| Error::Io { op, path, source }
    }

    /// A parse error of `path`.
    pub fn parse(path: impl Into<PathBuf>, message: impl std::fmt::Display) -> Self {
        Error::Parse {
            path: path.into(),
            message: message.to_string(),
        }
    }
}

/// Reads a file to a string, naming it on failure.
pub(crate) fn read_text(path: &std::path::Path) -> Result<String, Error> {
    std::fs::read_to_string(path).map_err(Error::io("read", path))
}

/// Writes a file atomically (temporary file and rename), creating its directory.
pub(crate) fn write_atomic(path: &std::path::Path, bytes: &[u8]) -> Result<(), Error> {
    if let Some(dir) = path.parent() {
        std::fs::create_dir_all(dir).map_err(Error::io("create directory", dir))?;
    }
    kestrel_core::harness::atomic_write(path, bytes).map_err(|e| Error::Run {
        dir: path.to_path_buf(),
        source: Box::new(e),
    })
}
