//! `kestrel sweep SPEC --shard I/N`: a grid of runs split deterministically into shards,
//! so that any batch scheduler can run them on many machines; `kestrel report` merges the
//! shards' run directories.
//!
//! `SPEC` is a paper id (its cells × seeds, as `kestrel reproduce` runs them) or a TOML
//! grid over config fields:
//!
//! ```toml
//! name = "cartpole-lr"     # the study name (`grid:cartpole-lr` in the report)
//! env = "cartpole"
//! algo = "dqn"
//! preset = "cartpole"      # the config the grid starts from
//! steps = 20000            # env steps per run
//! eval_every = 5000        # evaluations during training (learning curves)
//! eval_episodes = 10
//! episodes = 50            # greedy episodes of the final evaluation
//! seeds = 3                # training seeds first_seed, first_seed + 1, ...
//! first_seed = 0
//! # evaluate = "kinodynamic"  # optional: score each run with a paper's benchmark instead
//!                             # (`episodes` instances from `eval_seed`)
//!
//! [grid]                   # dotted config keys, each with its values
//! lr = [0.001, 0.0005]
//! "net.hidden" = [[64, 64], [256, 256]]
//! ```
//!
//! The runs are listed in a fixed order (cells in table or grid order, then seeds), and
//! run `k` belongs to shard `k mod N`. `--emit slurm` writes a Slurm job-array script whose
//! task `I` runs shard `I/N`.

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use serde::Deserialize;

use crate::error::{Error, read_text};
use crate::reproduce::run::{GRID_PREFIX, Job, JobSpec, Selection, paper_jobs};
use crate::reproduce::{Budget, Cell, Mode, paper};

/// One shard of `count`: runs `k` with `k mod count == index`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Shard {
    /// 0-based index.
    pub index: usize,
    /// Number of shards.
    pub count: usize,
}

impl std::str::FromStr for Shard {
    type Err = Error;

    /// Parses `I/N` with `0 ≤ I < N`.
    fn from_str(s: &str) -> Result<Self, Error> {
        let bad = || Error::Invalid(format!("shard `{s}` is not I/N with 0 <= I < N (e.g. 0/4)"));
        let (i, n) = s.split_once('/').ok_or_else(bad)?;
        let index: usize = i.trim().parse().map_err(|_| bad())?;
        let count: usize = n.trim().parse().map_err(|_| bad())?;
        if count == 0 || index >= count {
            return Err(bad());
        }
        Ok(Self { index, count })
    }
}

impl Shard {
    /// The jobs of this shard, in order.
    pub fn select(&self, jobs: &[Job]) -> Vec<Job> {
        jobs.iter()
            .enumerate()
            .filter(|(k, _)| k % self.count == self.index)
            .map(|(_, j)| j.clone())
            .collect()
    }

    /// The marker file a finished shard writes into the output directory.
    pub fn done_file(&self, out: &Path) -> PathBuf {
        out.join(format!(".shard-{}-of-{}.done", self.index, self.count))
    }
}

/// A TOML grid over config fields.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Grid {
    /// The study name.
    pub name: String,
    /// Registered env.
    pub env: String,
    /// Algorithm.
    pub algo: String,
    /// The preset the grid starts from.
    #[serde(default = "default_preset")]
    pub preset: String,
    /// Env steps per run.
    pub steps: u64,
    /// Evaluate every this many steps during training (0: never).
    #[serde(default)]
    pub eval_every: u64,
    /// Episodes per evaluation during training.
    #[serde(default = "default_eval_episodes")]
    pub eval_episodes: usize,
    /// Greedy episodes of the final evaluation.
    #[serde(default = "default_episodes")]
    pub episodes: usize,
    /// Checkpoint every this many steps (0: only at the end).
    #[serde(default)]
    pub checkpoint_every: u64,
    /// Training seeds per grid point.
    #[serde(default = "default_seeds")]
    pub seeds: usize,
    /// The first training seed.
    #[serde(default)]
    pub first_seed: u64,
    /// Root seed of the final evaluation.
    #[serde(default = "default_eval_seed")]
    pub eval_seed: u64,
    /// Score runs with this paper's evaluation (its benchmark) instead of greedy episodes
    /// of the env; the env must be one of the paper's cells' envs.
    #[serde(default)]
    pub evaluate: Option<String>,
    /// Dotted config keys with their values.
    #[serde(default)]
    pub grid: BTreeMap<String, Vec<toml::Value>>,
}

fn default_preset() -> String {
    "auto".into()
}
fn default_eval_episodes() -> usize {
    10
}
fn default_episodes() -> usize {
    20
}
fn default_seeds() -> usize {
    1
}
fn default_eval_seed() -> u64 {
    1_000_000_007
}

impl Grid {
    /// Reads and checks a grid file.
    pub fn read(path: &Path) -> Result<Self, Error> {
        let g: Grid = toml::from_str(&read_text(path)?).map_err(|e| Error::parse(path, e))?;
        let bad = |m: String| Error::parse(path, m);
        if g.name.is_empty() || g.name.contains(['/', '\\']) {
            return Err(bad(format!(
                "name `{}` must be non-empty without slashes",
                g.name
            )));
        }
        crate::registry::make_env(&g.env).map_err(|e| bad(e.to_string()))?;
        if crate::train::preset_names(&g.algo).is_empty() {
            return Err(bad(format!(
                "unknown algorithm `{}`; known: {}",
                g.algo,
                crate::train::ALGOS.map(|a| a.0).join(", ")
            )));
        }
        if g.steps == 0 || g.seeds == 0 || g.episodes == 0 {
            return Err(bad("steps, seeds and episodes must be at least 1".into()));
        }
        if let Some(p) = &g.evaluate {
            let p = paper(p).map_err(|e| bad(e.to_string()))?;
            if !p.cells.iter().any(|c| c.env == g.env) {
                return Err(bad(format!(
                    "paper `{}` evaluates no cell on env `{}`",
                    p.id, g.env
                )));
            }
        }
        if let Some((k, _)) = g.grid.iter().find(|(_, v)| v.is_empty()) {
            return Err(bad(format!("grid key `{k}` has no values")));
        }
        Ok(g)
    }

    /// The grid's cells: the cartesian product of the keys' values, last key fastest.
    pub fn cells(&self) -> Vec<Cell> {
        let preset = if self.preset == "auto" {
            crate::train::auto_preset(&self.algo, &self.env).to_string()
        } else {
            self.preset.clone()
        };
        let budget = Budget {
            steps: self.steps,
            eval_every: self.eval_every,
            eval_episodes: self.eval_episodes,
            checkpoint_every: self.checkpoint_every,
            instances: self.episodes,
        };
        let mut points: Vec<BTreeMap<String, toml::Value>> = vec![BTreeMap::new()];
        for (k, values) in &self.grid {
            points = points
                .into_iter()
                .flat_map(|p| {
                    values.iter().map(move |v| {
                        let mut q = p.clone();
                        q.insert(k.clone(), v.clone());
                        q
                    })
                })
                .collect();
        }
        points
            .into_iter()
            .map(|overrides| {
                let label = if overrides.is_empty() {
                    preset.clone()
                } else {
                    overrides
                        .iter()
                        .map(|(k, v)| format!("{k}={v}"))
                        .collect::<Vec<_>>()
                        .join(" ")
                };
                let id: String = label
                    .chars()
                    .map(|c| {
                        if c.is_ascii_alphanumeric() || c == '.' || c == '-' || c == '=' {
                            c
                        } else {
                            '_'
                        }
                    })
                    .collect();
                Cell {
                    id,
                    label,
                    env: self.env.clone(),
                    algo: self.algo.clone(),
                    preset: preset.clone(),
                    quick: budget,
                    full: budget,
                    overrides,
                }
            })
            .collect()
    }

    /// The runs of the grid under `out` (`out/<name>/<cell>/seed-<s>`).
    pub fn jobs(&self, mode: Mode, out: &Path) -> Vec<Job> {
        let study = format!("{GRID_PREFIX}{}", self.name);
        let mut jobs = Vec::new();
        for cell in self.cells() {
            for k in 0..self.seeds {
                let seed = self.first_seed + k as u64;
                jobs.push(Job {
                    dir: crate::reproduce::run_dir(out, &self.name, &cell.id, seed),
                    spec: JobSpec {
                        study: study.clone(),
                        mode,
                        seed,
                        eval_seed: self.eval_seed,
                        budget: cell.budget(mode),
                        cell: cell.clone(),
                        evaluator: self.evaluate.clone(),
                    },
                });
            }
        }
        jobs
    }
}

/// What a sweep runs.
#[derive(Debug, Clone, PartialEq)]
pub enum Spec {
    /// A paper's cells × seeds.
    Paper(String),
    /// A TOML grid file.
    Grid(Box<Grid>),
}

impl Spec {
    /// A path to an existing `.toml` file is a grid; anything else a paper id.
    pub fn parse(s: &str) -> Result<Self, Error> {
        let path = Path::new(s);
        if path.extension().is_some_and(|e| e == "toml") || path.is_file() {
            return Ok(Spec::Grid(Box::new(Grid::read(path)?)));
        }
        Ok(Spec::Paper(paper(s)?.id.to_string()))
    }

    /// Every run of the sweep, in the fixed order that shards split.
    pub fn jobs(&self, mode: Mode, sel: &Selection, out: &Path) -> Result<Vec<Job>, Error> {
        match self {
            Spec::Paper(id) => paper_jobs(&paper(id)?, mode, sel, out),
            Spec::Grid(g) => {
                let mut jobs = g.jobs(mode, out);
                for j in &mut jobs {
                    j.spec.budget = sel.overrides.apply(j.spec.budget);
                }
                Ok(jobs)
            }
        }
    }
}

/// A Slurm job-array script: task `I` of `shards` runs `kestrel sweep SPEC --shard I/N`
/// with the same arguments. `exe`, `spec` and `out` should be absolute paths (the script
/// may run anywhere on the cluster).
pub fn slurm_script(exe: &Path, spec: &str, args: &[String], shards: usize, out: &Path) -> String {
    let quote = |s: &str| {
        if s.chars()
            .all(|c| c.is_ascii_alphanumeric() || "-_./=:,".contains(c))
        {
            s.to_string()
        } else {
            format!("'{}'", s.replace('\'', "'\\''"))
        }
    };
    let mut s = String::new();
    let _ = writeln!(s, "#!/bin/bash");
    let _ = writeln!(
        s,
        "# Kestrel sweep `{spec}` as a Slurm job array of {shards} tasks."
    );
    let _ = writeln!(
        s,
        "# Submit: sbatch THIS_FILE; merge: kestrel report {}",
        quote(&out.display().to_string())
    );
    let _ = writeln!(s, "#SBATCH --job-name=kestrel-sweep");
    let _ = writeln!(s, "#SBATCH --array=0-{}", shards.saturating_sub(1));
    let _ = writeln!(s, "#SBATCH --ntasks=1");
    let _ = writeln!(s, "#SBATCH --cpus-per-task=1");
    let _ = writeln!(s, "set -euo pipefail");
    let mut cmd = vec![
        quote(&exe.display().to_string()),
        "sweep".into(),
        quote(spec),
        "--shard".into(),
        format!("\"$SLURM_ARRAY_TASK_ID/{shards}\""),
        "--out".into(),
        quote(&out.display().to_string()),
        "--jobs".into(),
        "\"${SLURM_CPUS_PER_TASK:-1}\"".into(),
    ];
    cmd.extend(args.iter().map(|a| quote(a)));
    let _ = writeln!(s, "{}", cmd.join(" "));
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shards_partition_the_jobs() {
        let paper = paper("kinodynamic").unwrap();
        let jobs = paper_jobs(&paper, Mode::Quick, &Selection::default(), Path::new("/o")).unwrap();
        let mut seen: Vec<PathBuf> = Vec::new();
        for i in 0..3 {
            let shard: Shard = format!("{i}/3").parse().unwrap();
            seen.extend(shard.select(&jobs).into_iter().map(|j| j.dir));
        }
        seen.sort();
        let mut all: Vec<PathBuf> = jobs.into_iter().map(|j| j.dir).collect();
        all.sort();
        assert_eq!(seen, all);
        for bad in ["3/3", "1", "a/2", "0/0", "-1/2"] {
            assert!(bad.parse::<Shard>().is_err(), "{bad}");
        }
    }

    #[test]
    fn grids_expand_to_the_cartesian_product() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("g.toml");
        std::fs::write(
            &path,
            "name = \"g\"\nenv = \"cartpole\"\nalgo = \"dqn\"\nsteps = 100\nseeds = 2\n\
             [grid]\nlr = [0.001, 0.0005]\ngamma = [0.9, 0.99, 0.999]\n",
        )
        .unwrap();
        let Spec::Grid(g) = Spec::parse(path.to_str().unwrap()).unwrap() else {
            panic!("not a grid")
        };
        assert_eq!(g.cells().len(), 6);
        let jobs = g.jobs(Mode::Full, dir.path());
        assert_eq!(jobs.len(), 12);
        assert_eq!(jobs[0].spec.cell.preset, "cartpole");
        std::fs::write(
            &path,
            "name = \"g\"\nenv = \"nope\"\nalgo = \"dqn\"\nsteps = 100\n",
        )
        .unwrap();
        let e = Spec::parse(path.to_str().unwrap()).unwrap_err().to_string();
        assert!(e.contains("unknown env `nope`"), "{e}");
        std::fs::write(
            &path,
            "name = \"g\"\nenv = \"cartpole\"\nalgo = \"dqn\"\nsteps = 100\nevaluate = \"kinodynamic\"\n",
        )
        .unwrap();
        let e = Spec::parse(path.to_str().unwrap()).unwrap_err().to_string();
        assert!(e.contains("evaluates no cell on env `cartpole`"), "{e}");
        std::fs::write(
            &path,
            "name = \"g\"\nenv = \"di-s1\"\nalgo = \"dqn\"\nsteps = 100\nevaluate = \"kinodynamic\"\n",
        )
        .unwrap();
        let Spec::Grid(g) = Spec::parse(path.to_str().unwrap()).unwrap() else {
            panic!("not a grid")
        };
        let jobs = g.jobs(Mode::Full, dir.path());
        assert_eq!(jobs[0].spec.evaluator.as_deref(), Some("kinodynamic"));
        let e = Spec::parse("nope").unwrap_err().to_string();
        assert!(e.contains("unknown paper `nope`"), "{e}");
    }

    #[test]
    fn the_slurm_script_runs_every_shard() {
        let s = slurm_script(
            Path::new("/bin/kestrel"),
            "kinodynamic",
            &["--quick".into()],
            4,
            Path::new("/out dir"),
        );
        assert!(s.contains("#SBATCH --array=0-3"));
        assert!(s.contains("--shard \"$SLURM_ARRAY_TASK_ID/4\""));
        assert!(s.contains("'/out dir'") && s.contains("--quick"));
    }
}
