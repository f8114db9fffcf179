//! The paper registry: one module per reproduced paper, each a [`Paper`] value.
//!
//! A paper is data. It lists its cells (env × algorithm × preset, with a budget for
//! `--quick` and one for `--full`), its training seeds, the metrics it reports, and the
//! paper's own numbers with the table or figure they come from. The code that turns a
//! trained policy into the paper's metrics (a planning benchmark, a rolling success rate,
//! an RMSE) is the paper's [`Paper::evaluate`] function. Everything else (running the
//! cells in parallel, restarting, sharding, reports, figures) is shared, in
//! [`run`], [`crate::report`] and [`crate::sweep`].
//!
//! Adding a paper means adding one module here and one line to [`papers`]. Presets stay
//! in the learner crates; a cell names one.
//!
//! ```
//! use kestrel::reproduce;
//!
//! let paper = reproduce::paper("kinodynamic")?;
//! assert_eq!(paper.section, 4);
//! assert!(paper.cells.iter().any(|c| c.env == "di-s2" && c.algo == "dqn"));
//! // `kestrel train --preset auto` is a lookup in the registry.
//! assert_eq!(reproduce::auto_preset("dqn", "di-s2"), "kinodynamic-small");
//! # Ok::<(), kestrel::Error>(())
//! ```

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::error::Error;
use crate::policy::Policy;

pub mod corridor;
pub mod episodes;
pub mod etgl;
pub mod itd3;
pub mod kinodynamic;
pub mod run;
pub mod tracking;

/// How long a reproduction runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Mode {
    /// Minutes: every cell on a reduced budget that still shows learning.
    Quick,
    /// The paper's protocol, or the reduced budget the paper module states.
    Full,
}

impl Mode {
    /// `quick` or `full`.
    pub fn name(self) -> &'static str {
        match self {
            Mode::Quick => "quick",
            Mode::Full => "full",
        }
    }
}

/// The budget of one run of a cell.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Budget {
    /// Env steps of training (0 for a baseline that is not trained).
    pub steps: u64,
    /// Evaluate every this many steps during training (0: never), for the learning curves.
    pub eval_every: u64,
    /// Episodes per evaluation during training.
    pub eval_episodes: usize,
    /// Checkpoint every this many steps (0: only at the end), so that an interrupted
    /// run resumes from there.
    pub checkpoint_every: u64,
    /// Instances (or episodes) of the final evaluation that gives the paper's metrics.
    pub instances: usize,
}

/// Overrides of a [`Budget`] from the command line (smoke runs, tests).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct BudgetOverrides {
    /// Replaces [`Budget::steps`] of trained cells.
    pub steps: Option<u64>,
    /// Replaces [`Budget::instances`].
    pub instances: Option<usize>,
    /// Replaces [`Budget::checkpoint_every`].
    pub checkpoint_every: Option<u64>,
    /// Replaces [`Budget::eval_every`].
    pub eval_every: Option<u64>,
}

impl BudgetOverrides {
    /// True if nothing is overridden.
    pub fn is_empty(&self) -> bool {
        *self == Self::default()
    }

    /// `budget` with the overrides applied. Training budgets scale down with `steps`:
    /// `eval_every` and `checkpoint_every` keep their share of the run unless given.
    pub fn apply(&self, budget: Budget) -> Budget {
        let mut b = budget;
        if let Some(steps) = self.steps
            && b.steps > 0
        {
            let scale = |every: u64| {
                if every == 0 {
                    0
                } else {
                    ((every as u128 * steps as u128) / b.steps as u128).max(1) as u64
                }
            };
            b.eval_every = scale(b.eval_every);
            b.checkpoint_every = scale(b.checkpoint_every);
            b.steps = steps;
        }
        if let Some(n) = self.instances {
            b.instances = n;
        }
        if let Some(e) = self.eval_every {
            b.eval_every = e;
        }
        if let Some(c) = self.checkpoint_every {
            b.checkpoint_every = c;
        }
        b
    }
}

/// One cell of a paper's table: an env, an algorithm (or a baseline) and a preset.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Cell {
    /// Short id, unique within the paper; the run directory's name (`s2-3d`).
    pub id: String,
    /// The row label in the report (`S2, 3-D`).
    pub label: String,
    /// Registered env name (see `kestrel list`).
    pub env: String,
    /// Algorithm name (`kestrel train --algo`), or a baseline the paper module evaluates
    /// without training (`pd`).
    pub algo: String,
    /// The learner crate's preset (ignored by baselines).
    pub preset: String,
    /// The `--quick` budget.
    pub quick: Budget,
    /// The `--full` budget.
    pub full: Budget,
    /// Config fields replaced on top of the preset (dotted keys; sweeps over a grid).
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    pub overrides: BTreeMap<String, toml::Value>,
}

impl Cell {
    /// The budget of `mode`.
    pub fn budget(&self, mode: Mode) -> Budget {
        match mode {
            Mode::Quick => self.quick,
            Mode::Full => self.full,
        }
    }

    /// True for a baseline that is evaluated without training.
    pub fn is_baseline(&self) -> bool {
        !crate::train::ALGOS.iter().any(|a| a.0 == self.algo)
    }
}

/// How a metric is shown.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Unit {
    /// A fraction, shown as a percentage.
    Percent,
    /// Metres.
    Metres,
    /// Steps.
    Steps,
    /// Seconds.
    Seconds,
    /// A plain number.
    Plain,
}

impl Unit {
    /// `value` formatted in this unit.
    pub fn format(self, value: f64) -> String {
        if !value.is_finite() {
            return "—".into();
        }
        match self {
            Unit::Percent => format!("{:.1}%", 100.0 * value),
            Unit::Metres => format!("{value:.3} m"),
            Unit::Steps => format!("{value:.1}"),
            Unit::Seconds => format!("{value:.1} s"),
            Unit::Plain => format!("{value:.3}"),
        }
    }
}

/// A metric a paper reports.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Metric {
    /// Key in `metrics.json`.
    pub key: &'static str,
    /// Column label.
    pub label: &'static str,
    /// How it is shown.
    pub unit: Unit,
    /// True if larger is better (success), false if smaller is (RMSE, collisions).
    pub higher_is_better: bool,
}

/// A number the paper itself reports, to be set beside ours.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Claim {
    /// The cell it belongs to.
    pub cell: &'static str,
    /// The metric's key.
    pub metric: &'static str,
    /// The paper's value (fractions for percentages).
    pub value: f64,
    /// Where the paper reports it (`§V.B, Fig. 5`).
    pub source: &'static str,
    /// What it is, in words (`S2, fixed goal`).
    pub what: &'static str,
}

/// What a paper's evaluation receives.
pub struct EvalContext<'a> {
    /// The cell.
    pub cell: &'a Cell,
    /// The trained policy (`None` for a baseline cell).
    pub policy: Option<&'a mut Policy>,
    /// The run directory, for per-instance files and figures.
    pub dir: &'a Path,
    /// The number of evaluation instances.
    pub instances: usize,
    /// The root seed of the evaluation instances (never a training seed).
    pub seed: u64,
}

impl std::fmt::Debug for EvalContext<'_> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("EvalContext")
            .field("cell", &self.cell.id)
            .field("trained", &self.policy.is_some())
            .field("dir", &self.dir)
            .field("instances", &self.instances)
            .field("seed", &self.seed)
            .finish()
    }
}

/// What a paper's evaluation returns: its metrics and the figures it drew.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Evaluation {
    /// Metric values by key.
    pub metrics: BTreeMap<String, f64>,
    /// Figure files written into the run directory (names relative to it), with a caption.
    pub figures: Vec<(String, String)>,
}

/// A reproduced paper.
#[derive(Debug, Clone)]
pub struct Paper {
    /// The id `kestrel reproduce` takes (`kinodynamic`).
    pub id: &'static str,
    /// The section of `docs/papers.md`.
    pub section: u8,
    /// The paper, in words.
    pub title: &'static str,
    /// The cells, in table order.
    pub cells: Vec<Cell>,
    /// Training seed of run `k` is `first_seed + k`.
    pub first_seed: u64,
    /// Seeds per cell for `--quick`.
    pub quick_seeds: usize,
    /// Seeds per cell for `--full`.
    pub full_seeds: usize,
    /// Root seed of the evaluation instances (disjoint from training and tuning).
    pub eval_seed: u64,
    /// The metrics of the table, in column order.
    pub metrics: Vec<Metric>,
    /// The paper's own numbers.
    pub claims: Vec<Claim>,
    /// What `--quick` shows, for the report.
    pub quick_note: &'static str,
    /// The full budget against the paper's, for the report.
    pub full_note: &'static str,
    /// The metric of the learning curves (a column of `eval.csv`).
    pub curve: &'static str,
    /// Learning curves over training episodes (from `progress.csv`), for papers that plot
    /// per-episode metrics.
    pub episode_curves: Vec<episodes::EpisodeCurve>,
    /// The metric whose median seed gives each cell's figures in the report (`None`: the
    /// first finished seed).
    pub figure_seed: Option<&'static str>,
    /// Bar charts over the cells, drawn by the report.
    pub bars: Vec<BarChart>,
    /// Turns a trained policy (or a baseline) into the paper's metrics.
    pub evaluate: fn(&mut EvalContext<'_>) -> Result<Evaluation, Error>,
}

/// A bar chart of metrics over a paper's cells: one group per cell with a value, one bar
/// per metric (mean over seeds with its 95% CI), and the paper's value of the first metric
/// beside them where it has one.
#[derive(Debug, Clone, PartialEq)]
pub struct BarChart {
    /// File stem in the report directory (`rmse-bars`).
    pub key: &'static str,
    /// Title.
    pub title: &'static str,
    /// The y-axis label.
    pub y_label: &'static str,
    /// The metrics, one bar each.
    pub metrics: Vec<&'static str>,
}

impl Paper {
    /// Seeds per cell in `mode`.
    pub fn seeds(&self, mode: Mode) -> usize {
        match mode {
            Mode::Quick => self.quick_seeds,
            Mode::Full => self.full_seeds,
        }
    }

    /// The cell with this id.
    pub fn cell(&self, id: &str) -> Option<&Cell> {
        self.cells.iter().find(|c| c.id == id)
    }

    /// The metric with this key.
    pub fn metric(&self, key: &str) -> Option<&Metric> {
        self.metrics.iter().find(|m| m.key == key)
    }
}

/// Every reproduced paper, in section order.
pub fn papers() -> Vec<Paper> {
    vec![
        itd3::paper(),
        etgl::paper(),
        corridor::paper(),
        kinodynamic::paper(),
        tracking::paper(),
    ]
}

/// The env that a paper's `--quick` runs train and evaluate a cell on in place of the
/// cell's own (`None`: the cell's own env). `--quick` budgets usually shrink only the steps;
/// §3 `corridor` also shrinks the corridor and the depth image
/// ([`corridor::QUICK_ENVS`]), so that a quick cell takes minutes, not an hour.
pub fn quick_env(paper: &str, env: &str) -> Option<&'static str> {
    match paper {
        "corridor" => corridor::quick_env(env),
        _ => None,
    }
}

/// The ids of [`papers`].
pub fn paper_ids() -> Vec<&'static str> {
    papers().iter().map(|p| p.id).collect()
}

/// The paper with this id; an unknown id is an error that lists the known ones.
pub fn paper(id: &str) -> Result<Paper, Error> {
    papers()
        .into_iter()
        .find(|p| p.id == id)
        .ok_or_else(|| Error::UnknownName {
            what: "paper",
            name: id.to_string(),
            known: paper_ids().join(", "),
        })
}

/// Tuned presets for envs whose paper has no module yet (or that belong to no paper):
/// `(env, algorithm, preset)`. As each paper's module lands, its rows move into its cells.
const TUNED: &[(&str, &str, &str)] = &[
    ("cartpole", "dqn", "cartpole"),
    ("cartpole", "ddqn", "cartpole"),
    ("cartpole", "ppo", "cartpole"),
    ("cartpole", "trpo", "cartpole"),
    ("pendulum", "ppo", "pendulum"),
    ("pendulum", "ddpg", "fast"),
    ("pendulum", "td3", "fast"),
    ("pendulum", "sd3", "fast"),
    ("pendulum", "etgl", "fast"),
    ("pendulum", "sac", "fast"),
    ("mountain-car-continuous", "ddpg", "fast"),
    ("mountain-car-continuous", "td3", "fast"),
    ("mountain-car-continuous", "sd3", "fast"),
    ("mountain-car-continuous", "etgl", "fast"),
    ("mountain-car-continuous", "sac", "fast"),
    ("tracking", "ddqn", "tracking"),
    // §2's `hover` cell trains `hover-r2` on quad-hover-crazyflie-linear-r2; the plain task
    // keeps the preset tuned for it.
    ("quad-hover-crazyflie", "td3", "hover"),
    // §3's cells name corridor-static (DQN, DDQN), corridor-static-continuous (PPO, TRPO)
    // and corridor-dynamic (DQN, DDQN); the rest, and the reduced envs of `--quick`, here.
    ("corridor-static", "ppo", "corridor"),
    ("corridor-static", "trpo", "corridor"),
    ("corridor-static-small", "dqn", "corridor"),
    ("corridor-static-small", "ddqn", "corridor"),
    ("corridor-static-small", "ppo", "corridor"),
    ("corridor-static-small", "trpo", "corridor"),
    ("corridor-static-continuous-small", "ppo", "corridor"),
    ("corridor-static-continuous-small", "trpo", "corridor"),
    ("corridor-dynamic-small", "dqn", "corridor"),
    ("corridor-dynamic-small", "ddqn", "corridor"),
    ("corridor-dynamic-shuffled-small", "dqn", "corridor"),
    ("corridor-dynamic-shuffled-small", "ddqn", "corridor"),
    ("corridor-dynamic", "ppo", "corridor"),
    ("corridor-dynamic", "trpo", "corridor"),
    ("corridor-dynamic-shuffled", "dqn", "corridor"),
    ("corridor-dynamic-shuffled", "ddqn", "corridor"),
    ("corridor-dynamic-shuffled", "ppo", "corridor"),
    ("corridor-dynamic-shuffled", "trpo", "corridor"),
    ("channel", "ddpg", "channel"),
    ("di-s1", "ddqn", "kinodynamic-small"),
    ("di-s2", "ddqn", "kinodynamic-small"),
    ("di-s3", "ddqn", "kinodynamic-small"),
    ("di-s4", "ddqn", "kinodynamic-small"),
    ("di2d-s1", "ddqn", "kinodynamic-small"),
    ("di2d-s2", "ddqn", "kinodynamic-small"),
    ("di2d-s3", "ddqn", "kinodynamic-small"),
    ("di2d-s4", "ddqn", "kinodynamic-small"),
];

/// The preset `kestrel train --preset auto` picks: the preset of the first paper cell
/// that trains `algo` on `env`, else the tuned-preset table, else `default` (the paper or
/// author values).
pub fn auto_preset(algo: &str, env: &str) -> &'static str {
    for paper in papers() {
        if let Some(c) = paper
            .cells
            .iter()
            .find(|c| c.env == env && c.algo == algo && c.overrides.is_empty())
        {
            // Presets are static names in the learner crates; find the static copy.
            if let Some(p) = crate::train::preset_names(algo)
                .iter()
                .find(|p| **p == c.preset)
            {
                return p;
            }
        }
    }
    TUNED
        .iter()
        .find(|t| t.0 == env && t.1 == algo)
        .map_or("default", |t| t.2)
}

/// What [`reproduce`] did: the batch's outcome and each paper's report.
#[derive(Debug)]
pub struct Reproduction {
    /// The runs' statuses, or the failures (the reports then cover the finished runs).
    pub batch: Result<run::BatchSummary, Error>,
    /// Each paper's report (or why it could not be written).
    pub reports: Vec<(&'static str, Result<crate::report::ReportSummary, Error>)>,
}

/// Runs every cell × seed of the papers `ids` (`["all"]` for every paper) in `mode`,
/// `jobs` at a time, into `out`, then writes each paper's report into
/// `out/<paper>/report/`. This is `kestrel reproduce` and the examples' entry point.
pub fn reproduce(
    ids: &[&str],
    mode: Mode,
    sel: &run::Selection,
    workers: run::Workers,
    out: &Path,
    progress: &crate::progress::Progress,
) -> Result<Reproduction, Error> {
    let papers: Vec<Paper> = if ids == ["all"] {
        papers()
    } else {
        ids.iter().map(|id| paper(id)).collect::<Result<_, _>>()?
    };
    let mut all = Vec::new();
    for p in &papers {
        all.extend(run::paper_jobs(p, mode, sel, out)?);
    }
    progress.set_total(all.len());
    progress.println(&format!(
        "{} run(s) of {} ({}), {} at a time ({} thread(s) each), into {}",
        all.len(),
        papers.iter().map(|p| p.id).collect::<Vec<_>>().join(", "),
        mode.name(),
        workers.jobs,
        workers.threads.max(1),
        out.display()
    ));
    let batch = run::run_jobs(&all, workers, progress);
    let reports = papers
        .iter()
        .map(|p| {
            let dir = out.join(p.id);
            (
                p.id,
                crate::report::report(std::slice::from_ref(&dir), &dir.join("report")),
            )
        })
        .collect();
    Ok(Reproduction { batch, reports })
}

/// The directory of one run of a reproduction: `OUT/<paper>/<cell>/seed-<seed>`.
pub fn run_dir(out: &Path, paper: &str, cell: &str, seed: u64) -> PathBuf {
    out.join(paper).join(cell).join(format!("seed-{seed}"))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn paper_ids_and_cells_are_unique_and_valid() {
        let ids = paper_ids();
        let mut sorted = ids.clone();
        sorted.sort_unstable();
        sorted.dedup();
        assert_eq!(sorted.len(), ids.len());
        let envs: Vec<&str> = crate::registry::envs().iter().map(|e| e.name).collect();
        for p in papers() {
            let mut cells: Vec<&str> = p.cells.iter().map(|c| c.id.as_str()).collect();
            cells.sort_unstable();
            cells.dedup();
            assert_eq!(cells.len(), p.cells.len(), "{}", p.id);
            for c in &p.cells {
                assert!(envs.contains(&c.env.as_str()), "{}: env {}", c.id, c.env);
                if let Some(q) = quick_env(p.id, &c.env) {
                    assert!(envs.contains(&q), "{}: quick env {q}", c.id);
                }
                if !c.is_baseline() {
                    assert!(
                        crate::train::preset_names(&c.algo).contains(&c.preset.as_str()),
                        "{}: preset {} of {}",
                        c.id,
                        c.preset,
                        c.algo
                    );
                    assert!(
                        c.quick.steps > 0 && c.full.steps >= c.quick.steps,
                        "{}",
                        c.id
                    );
                }
                assert!(c.quick.instances > 0 && c.full.instances >= c.quick.instances);
            }
            for claim in &p.claims {
                assert!(p.cell(claim.cell).is_some(), "{}: {}", p.id, claim.cell);
                assert!(
                    p.metric(claim.metric).is_some(),
                    "{}: {}",
                    p.id,
                    claim.metric
                );
            }
            assert!(p.quick_seeds >= 1 && p.full_seeds >= p.quick_seeds);
        }
    }

    #[test]
    fn unknown_papers_list_the_known_ones() {
        let e = paper("nope").unwrap_err().to_string();
        assert!(
            e.contains("unknown paper `nope`") && e.contains("kinodynamic"),
            "{e}"
        );
    }

    #[test]
    fn overrides_scale_the_schedule_with_the_budget() {
        let b = Budget {
            steps: 100_000,
            eval_every: 10_000,
            eval_episodes: 5,
            checkpoint_every: 50_000,
            instances: 5000,
        };
        let o = BudgetOverrides {
            steps: Some(1_000),
            instances: Some(20),
            ..BudgetOverrides::default()
        };
        let r = o.apply(b);
        assert_eq!(
            (r.steps, r.eval_every, r.checkpoint_every),
            (1_000, 100, 500)
        );
        assert_eq!(r.instances, 20);
        assert_eq!(BudgetOverrides::default().apply(b), b);
    }

    #[test]
    fn auto_presets_come_from_paper_cells_then_the_table() {
        assert_eq!(auto_preset("dqn", "di2d-s3"), "kinodynamic-small");
        assert_eq!(auto_preset("dqn", "cartpole"), "cartpole");
        assert_eq!(auto_preset("td3", "channel"), "channel");
        assert_eq!(auto_preset("sac", "quad-target"), "etgl-paper");
        // §5's cells; Double DQN, which no cell trains, from the table.
        assert_eq!(auto_preset("dqn", "tracking"), "tracking");
        assert_eq!(auto_preset("ddpg", "tracking-continuous"), "tracking-paper");
        assert_eq!(auto_preset("sac", "tracking-continuous"), "tracking-paper");
        assert_eq!(auto_preset("ddqn", "tracking"), "tracking");
        // §3's cells and the reduced envs of its `--quick`.
        assert_eq!(auto_preset("ddqn", "corridor-static"), "corridor");
        assert_eq!(
            auto_preset("trpo", "corridor-static-continuous"),
            "corridor"
        );
        assert_eq!(auto_preset("dqn", "corridor-dynamic-small"), "corridor");
    }

    #[test]
    fn papers_are_listed_in_section_order() {
        let sections: Vec<u8> = papers().iter().map(|p| p.section).collect();
        assert!(sections.windows(2).all(|w| w[0] < w[1]), "{sections:?}");
    }
}
