//! `kestrel report DIR... --out DIR`: merges run directories into tables and figures.
//!
//! The run directories may come from one `reproduce` or from the shards of a `sweep` run
//! on many machines: the report finds every `job.toml` under the given directories, checks
//! that they all belong to one study with one config per cell, and writes:
//!
//! - `tables.md`: per cell and metric the mean over seeds with its 95% stratified-bootstrap
//!   confidence interval and the IQM, and the paper's numbers beside ours with a met / not
//!   met column. It holds no host names or paths, and no wall times except where a paper
//!   makes one a metric (§3 `corridor`'s `train_seconds`, set beside the thesis's training
//!   hours), so the tables of a sharded run and of a local one are byte-identical for every
//!   other paper;
//! - `summary.csv`: the same numbers, one row per cell and metric;
//! - `curves/<cell>.csv`, `curves.svg` and `curves.png`: the learning curves (evaluations during
//!   training), the mean over seeds with a ±1 standard deviation band;
//! - `figures/`: the paper's own figures of each cell (for §4, the success maps);
//! - `report.md`: all of it, with the budget, the runs and their wall times.

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use kestrel_core::stats::{iqm, mean, std_dev, stratified_bootstrap_ci};

use crate::error::{Error, read_text, write_atomic};
use crate::plot::Curve;
use crate::reproduce::run::{JOB_FILE, JobSpec, METRICS_FILE, RunMetrics};
use crate::reproduce::{Cell, Paper, Unit, paper};

/// Bootstrap resamples of each confidence interval.
pub const BOOTSTRAP_REPS: usize = 10_000;

/// One run directory found under the inputs.
#[derive(Debug, Clone, PartialEq)]
pub struct FoundRun {
    /// The directory.
    pub dir: PathBuf,
    /// Its `job.toml`.
    pub spec: JobSpec,
    /// Its `metrics.json`, if it finished.
    pub metrics: Option<RunMetrics>,
}

/// Every run directory (a directory with a `job.toml`) under `roots`, sorted by path.
pub fn find_runs(roots: &[PathBuf]) -> Result<Vec<FoundRun>, Error> {
    let mut dirs = Vec::new();
    for root in roots {
        if !root.is_dir() {
            return Err(Error::Invalid(format!(
                "{} is not a directory",
                root.display()
            )));
        }
        walk(root, &mut dirs)?;
    }
    dirs.sort();
    dirs.dedup();
    dirs.into_iter()
        .map(|dir| {
            let spec = JobSpec::read(&dir)?;
            let metrics = if dir.join(METRICS_FILE).is_file() {
                Some(RunMetrics::read(&dir)?)
            } else {
                None
            };
            Ok(FoundRun { dir, spec, metrics })
        })
        .collect()
}

fn walk(dir: &Path, out: &mut Vec<PathBuf>) -> Result<(), Error> {
    if dir.join(JOB_FILE).is_file() {
        out.push(dir.to_path_buf());
        return Ok(());
    }
    let entries = std::fs::read_dir(dir).map_err(Error::io("read directory", dir))?;
    let mut subdirs: Vec<PathBuf> = entries
        .filter_map(Result::ok)
        .map(|e| e.path())
        .filter(|p| p.is_dir())
        .collect();
    subdirs.sort();
    for d in subdirs {
        walk(&d, out)?;
    }
    Ok(())
}

/// Statistics of one metric of one cell over seeds.
#[derive(Debug, Clone, PartialEq)]
#[non_exhaustive]
pub struct CellStat {
    /// Seeds with a value.
    pub n: usize,
    /// Mean.
    pub mean: f64,
    /// 95% bootstrap interval of the mean.
    pub low: f64,
    /// Upper end.
    pub high: f64,
    /// Interquartile mean.
    pub iqm: f64,
    /// Smallest value.
    pub min: f64,
    /// Largest value.
    pub max: f64,
}

impl CellStat {
    /// The statistics of `values` (seeds in order).
    pub fn of(values: &[f64]) -> Self {
        let ci = stratified_bootstrap_ci(&[values.to_vec()], mean, BOOTSTRAP_REPS, 0.95, 0);
        Self {
            n: values.len(),
            mean: mean(values),
            low: ci.low,
            high: ci.high,
            iqm: iqm(values),
            min: values.iter().copied().fold(f64::INFINITY, f64::min),
            max: values.iter().copied().fold(f64::NEG_INFINITY, f64::max),
        }
    }

    fn show(&self, unit: Unit) -> String {
        if self.n > 1 {
            format!(
                "{} [{}, {}]",
                unit.format(self.mean),
                unit.format(self.low),
                unit.format(self.high)
            )
        } else {
            unit.format(self.mean)
        }
    }
}

/// What a report found and wrote.
#[derive(Debug, Clone, PartialEq)]
pub struct ReportSummary {
    /// The study.
    pub study: String,
    /// Finished runs.
    pub finished: usize,
    /// Runs without metrics yet.
    pub unfinished: Vec<PathBuf>,
    /// `report.md`.
    pub report: PathBuf,
    /// `tables.md`.
    pub tables: PathBuf,
    /// Claims of the paper, met / total.
    pub claims_met: (usize, usize),
}

/// The cells of the study, in table order, with their runs (sorted by seed).
struct Grouped<'a> {
    study: String,
    paper: Option<Paper>,
    cells: Vec<(Cell, Vec<&'a FoundRun>)>,
}

fn group(runs: &[FoundRun]) -> Result<Grouped<'_>, Error> {
    let first = runs
        .first()
        .ok_or_else(|| Error::Invalid("no run directories (no job.toml) found".into()))?;
    if let Some(other) = runs.iter().find(|r| r.spec.study != first.spec.study) {
        return Err(Error::Mismatch(format!(
            "run directories of different studies: `{}` ({}) and `{}` ({}); report them separately",
            first.spec.study,
            first.dir.display(),
            other.spec.study,
            other.dir.display()
        )));
    }
    let study = first.spec.study.clone();
    let paper = if study.starts_with(crate::reproduce::run::GRID_PREFIX) {
        None
    } else {
        Some(paper(&study)?)
    };
    let mut by_cell: BTreeMap<String, Vec<&FoundRun>> = BTreeMap::new();
    for r in runs {
        by_cell.entry(r.spec.cell.id.clone()).or_default().push(r);
    }
    let mut cells = Vec::new();
    for (id, mut rs) in by_cell {
        rs.sort_by_key(|r| r.spec.seed);
        let a = rs[0];
        let config_a = a.dir.join("config.toml");
        let text_a = if config_a.is_file() {
            Some(read_text(&config_a)?)
        } else {
            None
        };
        for b in &rs[1..] {
            let mut bs = b.spec.clone();
            bs.seed = a.spec.seed;
            if let Some(d) = a.spec.difference(&bs) {
                return Err(Error::Mismatch(format!(
                    "cell {id}: {} and {} are runs of different configs ({d})",
                    a.dir.display(),
                    b.dir.display()
                )));
            }
            let config_b = b.dir.join("config.toml");
            if let Some(text_a) = &text_a
                && config_b.is_file()
                && *text_a != read_text(&config_b)?
            {
                return Err(Error::Mismatch(format!(
                    "cell {id}: {} and {} differ (different learner configs)",
                    config_a.display(),
                    config_b.display()
                )));
            }
        }
        for pair in rs.windows(2) {
            if pair[0].spec.seed == pair[1].spec.seed {
                return Err(Error::Mismatch(format!(
                    "cell {id}, seed {} appears twice: {} and {}",
                    pair[0].spec.seed,
                    pair[0].dir.display(),
                    pair[1].dir.display()
                )));
            }
        }
        cells.push((a.spec.cell.clone(), rs));
    }
    if let Some(p) = &paper {
        let order = |c: &Cell| {
            p.cells
                .iter()
                .position(|x| x.id == c.id)
                .unwrap_or(usize::MAX)
        };
        cells.sort_by_key(|(c, _)| order(c));
    }
    Ok(Grouped {
        study,
        paper,
        cells,
    })
}

/// A column of the table.
struct Column {
    key: String,
    label: String,
    unit: Unit,
}

/// The metrics of the table: the paper's, or for a grid every key the runs report.
fn columns(g: &Grouped<'_>) -> Vec<Column> {
    if let Some(p) = &g.paper {
        return p
            .metrics
            .iter()
            .map(|m| Column {
                key: m.key.to_string(),
                label: m.label.to_string(),
                unit: m.unit,
            })
            .collect();
    }
    let mut keys: Vec<String> = g
        .cells
        .iter()
        .flat_map(|(_, rs)| rs.iter())
        .filter_map(|r| r.metrics.as_ref())
        .flat_map(|m| m.evaluation.metrics.keys().cloned())
        .collect();
    keys.sort();
    keys.dedup();
    keys.into_iter()
        .map(|k| Column {
            label: k.clone(),
            key: k,
            unit: Unit::Plain,
        })
        .collect()
}

fn values(rs: &[&FoundRun], key: &str) -> Vec<f64> {
    rs.iter()
        .filter_map(|r| r.metrics.as_ref())
        .filter_map(|m| m.evaluation.metrics.get(key).copied())
        .collect()
}

/// Reads `eval.csv` of a run: `(step, value of column)`.
fn eval_curve(dir: &Path, column: &str) -> Result<Vec<(f64, f64)>, Error> {
    let path = dir.join("eval.csv");
    if !path.is_file() {
        return Ok(Vec::new());
    }
    let text = read_text(&path)?;
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap_or("").split(',').collect();
    // `column` is one of kestrel-core's EVAL_HEADER columns.
    let Some(col) = header.iter().position(|h| *h == column) else {
        return Ok(Vec::new());
    };
    let mut out = Vec::new();
    for line in lines {
        let f: Vec<&str> = line.split(',').collect();
        let (Some(s), Some(v)) = (f.first(), f.get(col)) else {
            continue;
        };
        if let (Ok(s), Ok(v)) = (s.parse::<f64>(), v.parse::<f64>()) {
            out.push((s, v));
        }
    }
    Ok(out)
}

/// Whether `s` meets the paper's `claim` (`higher` is better, or lower), and the verdict in
/// words: "above" and "below" say where our CI lies against the paper's number, whichever
/// direction is better; one seed has no CI.
pub fn verdict(s: &CellStat, claim: f64, higher: bool) -> (bool, String) {
    let (ok, sure, refuted) = if higher {
        (s.mean >= claim, s.low >= claim, s.high < claim)
    } else {
        (s.mean <= claim, s.high <= claim, s.low > claim)
    };
    let (better, worse) = if higher {
        ("above", "below")
    } else {
        ("below", "above")
    };
    let v = match (s.n, ok, sure, refuted) {
        (1, true, ..) => "met (one seed, no CI)".to_string(),
        (1, false, ..) => "not met (one seed, no CI)".to_string(),
        (_, true, true, _) => format!("met (CI {better})"),
        (_, true, false, _) => "met (CI overlaps)".to_string(),
        (_, false, _, true) => format!("not met (CI {worse})"),
        (_, false, _, false) => "not met (CI overlaps)".to_string(),
    };
    (ok, v)
}

/// The mean of `v` over seeds, its standard deviation, and the ±1 sd band; a rate's band
/// (`rate`) stays inside [0, 1].
fn band(v: &[f64], rate: bool) -> (f64, f64, f64, f64) {
    let (m, sd) = (mean(v), if v.len() > 1 { std_dev(v) } else { 0.0 });
    if rate {
        (m, sd, (m - sd).max(0.0), (m + sd).min(1.0))
    } else {
        (m, sd, m - sd, m + sd)
    }
}

/// The curve `ec` over training episodes for every cell: `curves/<cell>-<key>.csv`, and
/// `episodes-<key>.svg`/`.png`. Returns the SVG's name, or `None` if no run logged episodes.
fn episode_curve(
    g: &Grouped<'_>,
    ec: &crate::reproduce::episodes::EpisodeCurve,
    out: &Path,
) -> Result<Option<String>, Error> {
    use crate::reproduce::episodes::{rolling, training_log};
    let mut curves = Vec::new();
    for (cell, rs) in &g.cells {
        let per_seed: Vec<Vec<Option<f64>>> = rs
            .iter()
            .map(|r| Ok(rolling(&training_log(&r.dir)?, ec.quantity, ec.window)))
            .collect::<Result<_, Error>>()?;
        let len = per_seed.iter().map(Vec::len).min().unwrap_or(0);
        if len == 0 {
            continue;
        }
        let mut points = Vec::new();
        let mut c = String::from("episode,mean,std,low,high,seeds\n");
        for i in 0..len {
            let v: Vec<f64> = per_seed.iter().filter_map(|s| s[i]).collect();
            if v.is_empty() {
                continue;
            }
            let (m, sd, lo, hi) = band(
                &v,
                ec.quantity == crate::reproduce::episodes::EpisodeQuantity::Success,
            );
            // Episodes are counted from 1, as papers do.
            let _ = writeln!(c, "{},{m},{sd},{lo},{hi},{}", i + 1, v.len());
            points.push(((i + 1) as f64, m, lo, hi));
        }
        write_atomic(
            &out.join("curves")
                .join(format!("{}-{}.csv", cell.id, ec.key)),
            c.as_bytes(),
        )?;
        curves.push(Curve {
            label: cell.label.clone(),
            points,
        });
    }
    if curves.is_empty() {
        return Ok(None);
    }
    let stem = format!("episodes-{}", ec.key);
    crate::plot::curves(
        &out.join(&stem),
        &format!("{}: {} (mean ± 1 sd over seeds)", g.study, ec.label),
        "training episode",
        ec.label,
        &curves,
    )?;
    Ok(Some(format!("{stem}.svg")))
}

/// The run whose figures stand for a cell: the median seed by `key` (the lower median for
/// an even count; runs without the metric are skipped), else the first finished one.
fn figure_run<'a>(rs: &[&'a FoundRun], key: Option<&str>) -> Option<&'a FoundRun> {
    let finished = || rs.iter().copied().filter(|r| r.metrics.is_some());
    if let Some(key) = key {
        let mut ranked: Vec<(f64, &FoundRun)> = finished()
            .filter_map(|r| {
                let v = r.metrics.as_ref()?.evaluation.metrics.get(key).copied()?;
                v.is_finite().then_some((v, r))
            })
            .collect();
        if !ranked.is_empty() {
            ranked.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.spec.seed.cmp(&b.1.spec.seed)));
            return Some(ranked[(ranked.len() - 1) / 2].1);
        }
    }
    finished().next()
}

/// Draws `chart` into `<key>.svg`/`.png` in `out`; `None` if no cell has any of its metrics.
fn bar_chart(
    g: &Grouped<'_>,
    paper: &crate::reproduce::Paper,
    chart: &crate::reproduce::BarChart,
    stats: &BTreeMap<(String, String), CellStat>,
    out: &Path,
) -> Result<Option<String>, Error> {
    let cells: Vec<&crate::reproduce::Cell> = g
        .cells
        .iter()
        .map(|(c, _)| c)
        .filter(|c| {
            chart
                .metrics
                .iter()
                .any(|m| stats.contains_key(&(c.id.clone(), m.to_string())))
        })
        .collect();
    if cells.is_empty() {
        return Ok(None);
    }
    let mut series: Vec<(String, Vec<crate::plot::Bar>)> = Vec::new();
    for key in &chart.metrics {
        let label = paper.metric(key).map_or(*key, |m| m.label).to_string();
        let bars = cells
            .iter()
            .map(|c| match stats.get(&(c.id.clone(), key.to_string())) {
                Some(s) => (c.id.clone(), s.mean, s.low, s.high),
                None => (c.id.clone(), f64::NAN, f64::NAN, f64::NAN),
            })
            .collect();
        series.push((label, bars));
    }
    if let Some(first) = chart.metrics.first() {
        let bars: Vec<crate::plot::Bar> = cells
            .iter()
            .map(|c| {
                let v = paper
                    .claims
                    .iter()
                    .find(|cl| cl.cell == c.id && cl.metric == *first)
                    .map_or(f64::NAN, |cl| cl.value);
                (c.id.clone(), v, f64::NAN, f64::NAN)
            })
            .collect();
        if bars.iter().any(|b| b.1.is_finite()) {
            series.push(("paper".into(), bars));
        }
    }
    crate::plot::bars(&out.join(chart.key), chart.title, chart.y_label, &series)?;
    Ok(Some(format!("{}.svg", chart.key)))
}

/// Writes the report of the runs under `roots` into `out`.
pub fn report(roots: &[PathBuf], out: &Path) -> Result<ReportSummary, Error> {
    let runs = find_runs(roots)?;
    let g = group(&runs)?;
    let metrics = columns(&g);
    std::fs::create_dir_all(out).map_err(Error::io("create directory", out))?;

    // Statistics per cell and metric.
    let mut stats: BTreeMap<(String, String), CellStat> = BTreeMap::new();
    for (cell, rs) in &g.cells {
        for m in &metrics {
            let v = values(rs, &m.key);
            if !v.is_empty() {
                stats.insert((cell.id.clone(), m.key.clone()), CellStat::of(&v));
            }
        }
    }

    // tables.md and summary.csv: deterministic, no times or paths.
    let mut tables = String::new();
    let title = g.paper.as_ref().map_or_else(
        || format!("Sweep `{}`", g.study),
        |p| format!("§{} `{}`: {}", p.section, p.id, p.title),
    );
    let first = &g.cells[0].1[0].spec;
    let _ = writeln!(tables, "# {title}\n");
    let _ = writeln!(
        tables,
        "Mode `{}`. Means over training seeds with 95% stratified-bootstrap confidence \
         intervals ({BOOTSTRAP_REPS} resamples) in brackets; evaluation instances from seed {}.\n",
        first.mode.name(),
        first.eval_seed
    );
    let mut met = (0, 0);
    let finished_runs = |cell: &str| {
        g.cells
            .iter()
            .find(|(c, _)| c.id == cell)
            .map_or(0, |(_, rs)| {
                rs.iter().filter(|r| r.metrics.is_some()).count()
            })
    };
    if let Some(p) = &g.paper {
        let _ = writeln!(tables, "## Against the paper\n");
        let _ = writeln!(
            tables,
            "| paper's row | source | cell | paper | ours: mean [95% CI] | IQM | seeds | met |\n|---|---|---|---|---|---|---|---|"
        );
        for c in &p.claims {
            let m = p.metric(c.metric).copied();
            let unit = m.map_or(Unit::Plain, |m| m.unit);
            let higher = m.is_none_or(|m| m.higher_is_better);
            let label = p.cell(c.cell).map_or(c.cell, |x| x.label.as_str());
            let (ours, iq, n, verdict) =
                match stats.get(&(c.cell.to_string(), c.metric.to_string())) {
                    Some(s) => {
                        met.1 += 1;
                        let (ok, v) = verdict(s, c.value, higher);
                        if ok {
                            met.0 += 1;
                        }
                        // A metric some runs never reached (a first success) is averaged
                        // over the runs that reached it: say how many.
                        let runs = finished_runs(c.cell);
                        let n = if runs > s.n {
                            format!("{} of {runs}", s.n)
                        } else {
                            s.n.to_string()
                        };
                        (s.show(unit), unit.format(s.iqm), n, v)
                    }
                    // Finished runs without the metric: a first success never reached.
                    None if finished_runs(c.cell) > 0 => (
                        "—".into(),
                        "—".into(),
                        format!("0 of {}", finished_runs(c.cell)),
                        "not reached in any finished run".into(),
                    ),
                    None => ("—".into(), "—".into(), "0".into(), "no runs".into()),
                };
            let _ = writeln!(
                tables,
                "| {} | {} | {label} | {} | {ours} | {iq} | {n} | {verdict} |",
                c.what,
                c.source,
                unit.format(c.value)
            );
        }
        let _ = writeln!(tables);
    }
    let _ = writeln!(tables, "## Every cell\n");
    let shown: Vec<&Column> = metrics
        .iter()
        .filter(|m| stats.keys().any(|(_, k)| *k == m.key))
        .collect();
    let _ = write!(tables, "| cell | seeds |");
    for m in &shown {
        let _ = write!(tables, " {} |", m.label);
    }
    let _ = write!(tables, "\n|---|---|");
    for _ in &shown {
        let _ = write!(tables, "---|");
    }
    let _ = writeln!(tables);
    let mut csv = String::from("study,cell,label,metric,n,mean,ci_low,ci_high,iqm,min,max\n");
    for (cell, rs) in &g.cells {
        let n = rs.iter().filter(|r| r.metrics.is_some()).count();
        let _ = write!(tables, "| {} | {n} |", cell.label);
        for m in &shown {
            match stats.get(&(cell.id.clone(), m.key.clone())) {
                Some(s) => {
                    let _ = write!(tables, " {} |", s.show(m.unit));
                    let _ = writeln!(
                        csv,
                        "{},{},\"{}\",{},{},{},{},{},{},{},{}",
                        g.study,
                        cell.id,
                        cell.label,
                        m.key,
                        s.n,
                        s.mean,
                        s.low,
                        s.high,
                        s.iqm,
                        s.min,
                        s.max
                    );
                }
                None => {
                    let _ = write!(tables, " — |");
                }
            }
        }
        let _ = writeln!(tables);
    }
    let tables_path = out.join("tables.md");
    write_atomic(&tables_path, tables.as_bytes())?;
    write_atomic(&out.join("summary.csv"), csv.as_bytes())?;

    // Learning curves.
    let column = g.paper.as_ref().map_or("mean_return", |p| p.curve);
    let mut curves = Vec::new();
    for (cell, rs) in &g.cells {
        let per_seed: Vec<Vec<(f64, f64)>> = rs
            .iter()
            .map(|r| eval_curve(&r.dir, column))
            .collect::<Result<_, _>>()?;
        let len = per_seed.iter().map(Vec::len).min().unwrap_or(0);
        if len == 0 {
            continue;
        }
        let mut points = Vec::new();
        let mut c = String::from("step,mean,std,low,high,seeds\n");
        for i in 0..len {
            let step = per_seed[0][i].0;
            let v: Vec<f64> = per_seed.iter().map(|s| s[i].1).collect();
            let (m, sd, lo, hi) = band(&v, column.ends_with("rate"));
            let _ = writeln!(c, "{step},{m},{sd},{lo},{hi},{}", v.len());
            points.push((step, m, lo, hi));
        }
        write_atomic(
            &out.join("curves").join(format!("{}.csv", cell.id)),
            c.as_bytes(),
        )?;
        curves.push(Curve {
            label: cell.label.clone(),
            points,
        });
    }
    let curve_figure = if curves.is_empty() {
        None
    } else {
        crate::plot::curves(
            &out.join("curves"),
            &format!(
                "{}: evaluation during training (mean ± 1 sd over seeds)",
                g.study
            ),
            "env steps",
            column,
            &curves,
        )?;
        Some("curves.svg")
    };

    // Learning curves over training episodes (papers that plot per-episode metrics).
    let mut episode_figures: Vec<(String, &'static str)> = Vec::new();
    if let Some(p) = &g.paper {
        for ec in &p.episode_curves {
            if let Some(f) = episode_curve(&g, ec, out)? {
                episode_figures.push((f, ec.label));
            }
        }
    }

    // Bar charts over the cells.
    let mut bar_figures: Vec<(String, &'static str)> = Vec::new();
    if let Some(p) = &g.paper {
        for chart in &p.bars {
            if let Some(f) = bar_chart(&g, p, chart, &stats, out)? {
                bar_figures.push((f, chart.title));
            }
        }
    }

    // The paper's figures: those of each cell's median seed by the paper's figure metric,
    // else of its first finished seed.
    let mut figures: Vec<(String, String)> = Vec::new();
    for (cell, rs) in &g.cells {
        let key = g.paper.as_ref().and_then(|p| p.figure_seed);
        if let Some(r) = figure_run(rs, key)
            && let Some(m) = &r.metrics
        {
            for (name, caption) in &m.evaluation.figures {
                let src = r.dir.join(name);
                let dst_name = format!("{}-seed{}-{name}", cell.id, r.spec.seed);
                let dst = out.join("figures").join(&dst_name);
                let bytes = std::fs::read(&src).map_err(Error::io("read", &src))?;
                write_atomic(&dst, &bytes)?;
                figures.push((format!("figures/{dst_name}"), caption.clone()));
            }
        }
    }

    // report.md: the tables plus notes, figures and the runs.
    let unfinished: Vec<PathBuf> = runs
        .iter()
        .filter(|r| r.metrics.is_none())
        .map(|r| r.dir.clone())
        .collect();
    let mut md = tables.clone();
    if let Some(p) = &g.paper {
        let note = match first.mode {
            crate::reproduce::Mode::Quick => p.quick_note,
            crate::reproduce::Mode::Full => p.full_note,
        };
        let _ = writeln!(md, "## Budget\n\n{note}\n");
        let b = first.budget;
        let _ = writeln!(
            md,
            "Per trained run: {} env steps, an evaluation of {} episodes every {} steps, \
             {} final evaluation instances. Specification: `docs/papers.md` §{}.\n",
            b.steps, b.eval_episodes, b.eval_every, b.instances, p.section
        );
    }
    if let Some(f) = curve_figure {
        let _ = writeln!(
            md,
            "## Learning curves\n\n![learning curves]({f})\n\n(Also as `curves.png`.)\n"
        );
        let _ = writeln!(md, "Per-cell CSVs are in `curves/`.\n");
    }
    if !episode_figures.is_empty() {
        let _ = writeln!(
            md,
            "## Learning curves over training episodes\n\nMean ± 1 sd over seeds, up to the \
             fewest episodes any seed of the cell reached. Per-cell CSVs are in `curves/`.\n"
        );
        for (f, label) in &episode_figures {
            let _ = writeln!(md, "![{label}]({f})\n");
        }
    }
    if !bar_figures.is_empty() {
        let _ = writeln!(md, "## Bars\n");
        for (f, title) in &bar_figures {
            let _ = writeln!(md, "![{title}]({f})\n\n*{title}* (also as PNG)\n");
        }
    }
    if !figures.is_empty() {
        let _ = writeln!(md, "## Figures\n");
        for (f, caption) in &figures {
            let _ = writeln!(md, "![{caption}]({f})\n\n*{caption}*\n");
        }
    }
    let _ = writeln!(
        md,
        "## Runs\n\n| run | steps | training s | evaluation s |\n|---|---|---|---|"
    );
    let mut total = 0.0;
    for r in &runs {
        if let Some(m) = &r.metrics {
            total += m.train_seconds + m.eval_seconds;
            let _ = writeln!(
                md,
                "| {} | {} | {:.1} | {:.1} |",
                r.spec.label(),
                m.steps,
                m.train_seconds,
                m.eval_seconds
            );
        }
    }
    let _ = writeln!(
        md,
        "\nSum of run times: {total:.1} s (core-seconds; runs ran in parallel).\n"
    );
    if !unfinished.is_empty() {
        let _ = writeln!(md, "## Unfinished runs (not in the tables)\n");
        for d in &unfinished {
            let _ = writeln!(md, "- `{}`", d.display());
        }
    }
    let report_path = out.join("report.md");
    write_atomic(&report_path, md.as_bytes())?;
    Ok(ReportSummary {
        study: g.study,
        finished: runs.len() - unfinished.len(),
        unfinished,
        report: report_path,
        tables: tables_path,
        claims_met: met,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The verdict's words follow the metric's direction: a collision rate whose whole CI lies
    /// under the paper's is "met (CI below)", a success rate's over it "met (CI above)".
    #[test]
    fn verdicts_name_where_the_ci_lies() {
        let stat = |values: &[f64]| CellStat::of(values);
        let low = stat(&[0.01, 0.02, 0.03]);
        assert_eq!(verdict(&low, 0.05, false), (true, "met (CI below)".into()));
        assert_eq!(
            verdict(&low, 0.005, false),
            (false, "not met (CI above)".into())
        );
        let high = stat(&[0.8, 0.85, 0.9]);
        assert_eq!(verdict(&high, 0.7, true), (true, "met (CI above)".into()));
        assert_eq!(
            verdict(&high, 0.95, true),
            (false, "not met (CI below)".into())
        );
        assert_eq!(
            verdict(&high, 0.84, true),
            (true, "met (CI overlaps)".into())
        );
        assert_eq!(
            verdict(&stat(&[0.5]), 0.4, true),
            (true, "met (one seed, no CI)".into())
        );
    }
}
