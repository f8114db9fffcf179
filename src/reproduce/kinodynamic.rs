//! §4 `kinodynamic`: DQN kinodynamic motion planning for a UAV as a double integrator
//! (docs/papers.md §4).
//!
//! Cells: DQN on scenarios 1–4 in 3-D (the paper's table) and in 2-D (our variant), and
//! the hand-written PD controller ([`kestrel_di::pd_action`]) on the same benchmarks as an
//! obstacle-unaware floor. Each trained policy is benchmarked as the paper does (seed §V):
//! instances from random starts at rest, success = the goal reached without a violation.
//! Scenario 1 keeps its fixed goal; scenarios 2–4 draw the goal (and scenario 4 its
//! obstacle) per instance; scenario 2 is benchmarked a second time with the fixed corner
//! goal of scenario 1 (the paper's 91% row).
//!
//! Seeds: training runs use seeds 100, 101, ...; the preset was tuned on seeds 0–4 and
//! benchmark seed 12 345 (`crates/rl-value/tests/di.rs`). The benchmark here draws its
//! instances from seed [`EVAL_SEED`], used by no training run and no tuning.

use std::collections::BTreeMap;
use std::path::Path;

use kestrel_di::world::Violation;
use kestrel_di::{
    BenchmarkReport, BenchmarkSpec, GoalSpec, Outcome, Scenario, SuccessMapOptions, agent_config,
    pd_policy, run_discrete,
};

use super::{Budget, Cell, Claim, EvalContext, Evaluation, Metric, Paper, Unit};
use crate::error::{BoxError, Error};

/// Root seed of the benchmark instances.
pub const EVAL_SEED: u64 = 4_000_004;

/// The training budget of a full run: the preset's tuned budget
/// ([`kestrel_value::KINODYNAMIC_SMALL_STEPS`], about 5000 episodes).
pub const FULL_STEPS: u64 = kestrel_value::KINODYNAMIC_SMALL_STEPS;

/// The training budget of a quick run.
pub const QUICK_STEPS: u64 = 100_000;

/// The fixed goal of scenario 1 (a corner), used for scenario 2's fixed-goal benchmark.
fn corner_goal<const D: usize>() -> [f64; D] {
    [kestrel_di::scenario::S1_GOAL; D]
}

fn cell(id: &str, label: &str, env: &str, algo: &str) -> Cell {
    let baseline = algo == "pd";
    let train = |steps: u64, instances: usize| Budget {
        steps: if baseline { 0 } else { steps },
        eval_every: if baseline { 0 } else { steps / 10 },
        eval_episodes: 20,
        checkpoint_every: if baseline { 0 } else { steps / 3 },
        instances,
    };
    Cell {
        id: id.into(),
        label: label.into(),
        env: env.into(),
        algo: algo.into(),
        preset: if baseline {
            "none"
        } else {
            "kinodynamic-small"
        }
        .into(),
        quick: train(QUICK_STEPS, 1000),
        full: train(FULL_STEPS, 5000),
        overrides: BTreeMap::new(),
    }
}

/// The paper's registry entry.
pub fn paper() -> Paper {
    let mut cells = Vec::new();
    for (algo, id, name) in [("dqn", "", "DQN"), ("pd", "pd-", "PD baseline")] {
        for (dim, d, prefix) in [("3-D", "3d", "di"), ("2-D", "2d", "di2d")] {
            for k in 1..=4 {
                cells.push(cell(
                    &format!("{id}s{k}-{d}"),
                    &format!("{name}, S{k}, {dim}"),
                    &format!("{prefix}-s{k}"),
                    algo,
                ));
            }
        }
    }
    let pct = |key, label| Metric {
        key,
        label,
        unit: Unit::Percent,
        higher_is_better: true,
    };
    let low = |key, label| Metric {
        key,
        label,
        unit: Unit::Percent,
        higher_is_better: false,
    };
    Paper {
        id: "kinodynamic",
        section: 4,
        title: "DQN kinodynamic motion planning (6-D double integrator)",
        cells,
        first_seed: 100,
        quick_seeds: 2,
        full_seeds: 5,
        eval_seed: EVAL_SEED,
        metrics: vec![
            pct("success", "success"),
            pct("success_fixed_goal", "success, fixed goal"),
            low("violation_speed", "speed violations"),
            low("violation_bounds", "left workspace"),
            low("violation_obstacle", "collisions"),
            low("timeout", "time limit"),
            Metric {
                key: "steps_to_goal",
                label: "steps to goal",
                unit: Unit::Steps,
                higher_is_better: false,
            },
        ],
        claims: vec![
            Claim {
                cell: "s1-3d",
                metric: "success",
                value: 0.86,
                source: "§V.A, Fig. 3",
                what: "S1: fixed start and goal",
            },
            Claim {
                cell: "s2-3d",
                metric: "success_fixed_goal",
                value: 0.91,
                source: "§V.B, Fig. 5",
                what: "S2, benchmarked with the fixed goal",
            },
            Claim {
                cell: "s2-3d",
                metric: "success",
                value: 0.97,
                source: "§V.B",
                what: "S2, random goals",
            },
            Claim {
                cell: "s3-3d",
                metric: "success",
                value: 0.91,
                source: "§V.C",
                what: "S3: 4 fixed boxes",
            },
            Claim {
                cell: "s4-3d",
                metric: "success",
                value: 0.71,
                source: "§V.D, Fig. 11",
                what: "S4: 1 random box",
            },
        ],
        quick_note: "100 000 env steps per run (about 1700 episodes), 2 seeds, 1000 benchmark \
            instances. What it shows: learning. Every cell's evaluation climbs from 0% success \
            (the random policy) to roughly 30–90% within the budget. It is not the paper's \
            table: two seeds at this budget vary widely (S1 above all, from 14% to 92% between \
            seeds), and in our runs DQN stayed below the obstacle-unaware PD controller on every \
            scenario. \
            The full run (`--full`, docs/results/kinodynamic.md) is the reference.",
        full_note: "300 000 env steps per run (about 5000 episodes; the preset's tuned budget), \
            5 seeds, 5000 benchmark instances. The paper trains 23–30 million episodes per \
            scenario (§V), about 5000 times more.",
        curve: "success_rate",
        episode_curves: Vec::new(),
        figure_seed: None,
        bars: Vec::new(),
        evaluate,
    }
}

fn scenario_of(env: &str) -> Result<(usize, Scenario), Error> {
    let name = kestrel_di::EnvName::parse(env).ok_or_else(|| Error::UnknownName {
        what: "double-integrator env",
        name: env.to_string(),
        known: kestrel_di::DISCRETE_ENV_NAMES.join(", "),
    })?;
    Ok((name.dim, name.scenario))
}

/// Fractions of the instances by outcome, and the mean steps of the successful ones.
fn outcome_metrics<const D: usize>(r: &BenchmarkReport<D>, m: &mut BTreeMap<String, f64>) {
    let n = r.instances.len().max(1) as f64;
    let count = |f: &dyn Fn(&Outcome) -> bool| {
        r.instances.iter().filter(|i| f(&i.outcome)).count() as f64 / n
    };
    m.insert("success".into(), r.success_rate());
    m.insert(
        "violation_speed".into(),
        count(&|o| matches!(o, Outcome::Violation(Violation::Speed { .. }))),
    );
    m.insert(
        "violation_bounds".into(),
        count(&|o| matches!(o, Outcome::Violation(Violation::Bounds { .. }))),
    );
    m.insert(
        "violation_obstacle".into(),
        count(&|o| matches!(o, Outcome::Violation(Violation::Obstacle { .. }))),
    );
    m.insert("timeout".into(), count(&|o| *o == Outcome::TimeLimit));
    let steps: Vec<f64> = r
        .instances
        .iter()
        .filter(|i| i.success())
        .map(|i| i.steps as f64)
        .collect();
    if !steps.is_empty() {
        m.insert("steps_to_goal".into(), kestrel_core::stats::mean(&steps));
    }
}

fn bench<const D: usize>(
    ctx: &mut EvalContext<'_>,
    scenario: Scenario,
    goal: Option<GoalSpec<D>>,
) -> Result<BenchmarkReport<D>, Error> {
    let dir = ctx.dir;
    let mut spec = BenchmarkSpec::<D>::new(ctx.instances, ctx.seed);
    if let Some(g) = goal.clone() {
        spec = spec.with_goal(g);
    }
    if let Some(policy) = ctx.policy.as_deref_mut() {
        // The agent's view: the registered env's config (normalized, relative).
        let cfg = agent_config::<D>(scenario).map_err(|e| Error::run(dir, e))?;
        let mut failure: Option<BoxError> = None;
        let report = run_discrete(&cfg, &spec, |obs| match policy.discrete(obs) {
            Ok(a) => a,
            Err(e) => {
                failure.get_or_insert(e);
                0
            }
        })
        .map_err(|e| Error::run(dir, e))?;
        match failure {
            Some(e) => Err(Error::run(dir, e)),
            None => Ok(report),
        }
    } else {
        let mut cfg = scenario.config::<D>().map_err(|e| Error::run(dir, e))?;
        if let Some(g) = goal {
            // The decoder reads the goal from the observation only for random goals.
            cfg.goal = g;
        }
        let pd = pd_policy(&cfg).map_err(|e| Error::run(dir, e))?;
        run_discrete(&cfg, &spec, pd).map_err(|e| Error::run(dir, e))
    }
}

/// The x-y projection of a benchmark for [`crate::plot::success_map_png`].
fn png_map<const D: usize>(r: &BenchmarkReport<D>, title: &str) -> crate::plot::SuccessMap {
    let ws = &r.workspace;
    let goal = r
        .instances
        .first()
        .map(|i| i.goal)
        .filter(|g| r.instances.iter().all(|i| i.goal == *g));
    crate::plot::SuccessMap {
        title: format!("{title} (x-y)"),
        x: (ws.min[0], ws.max[0], "x (m)".into()),
        y: (ws.min[1], ws.max[1], "y (m)".into()),
        points: r
            .instances
            .iter()
            .map(|i| (i.start[0], i.start[1], i.success()))
            .collect(),
        boxes: r
            .obstacles
            .iter()
            .map(|o| {
                let (c, h) = (o.center(), o.half_extents());
                (c[0] - h[0], c[1] - h[1], c[0] + h[0], c[1] + h[1])
            })
            .collect(),
        goal: goal.map(|g| (g[0], g[1], r.goal_radius)),
    }
}

fn maps<const D: usize>(
    r: &BenchmarkReport<D>,
    dir: &Path,
    stem: &str,
    title: &str,
    figures: &mut Vec<(String, String)>,
) -> Result<(), Error> {
    let mut write = |name: String, opts: SuccessMapOptions, caption: String| {
        let path = dir.join(&name);
        crate::error::write_atomic(&path, r.success_map_svg(&opts).as_bytes())?;
        figures.push((name, caption));
        Ok::<(), Error>(())
    };
    write(
        format!("{stem}.svg"),
        SuccessMapOptions::titled(format!("{title} (x-y)")),
        format!("{title}: starts projected on x-y, blue succeeded, red failed"),
    )?;
    if D == 3 {
        write(
            format!("{stem}-iso.svg"),
            SuccessMapOptions::titled(title.to_string()).isometric(),
            format!("{title}: starts in 3-D, blue succeeded, red failed"),
        )?;
    }
    let png = format!("{stem}.png");
    crate::plot::success_map_png(&dir.join(&png), &png_map(r, title))?;
    figures.push((
        png,
        format!("{title}: starts on x-y (PNG), blue succeeded, red failed"),
    ));
    Ok(())
}

fn evaluate_dim<const D: usize>(
    ctx: &mut EvalContext<'_>,
    scenario: Scenario,
) -> Result<Evaluation, Error> {
    let mut ev = Evaluation::default();
    let what = if ctx.policy.is_some() { "DQN" } else { "PD" };
    let n = scenario.number();
    let main = bench::<D>(ctx, scenario, None)?;
    outcome_metrics(&main, &mut ev.metrics);
    let dim = format!("{D}-D");
    maps(
        &main,
        ctx.dir,
        "success-map",
        &format!("{what}, S{n}, {dim}, {} instances", main.instances.len()),
        &mut ev.figures,
    )?;
    if scenario == Scenario::S1 {
        // Scenario 1's goal is the fixed corner goal: the same benchmark.
        ev.metrics
            .insert("success_fixed_goal".into(), main.success_rate());
    }
    if scenario == Scenario::S2 {
        let fixed = bench::<D>(
            ctx,
            scenario,
            Some(GoalSpec::Fixed {
                center: corner_goal::<D>(),
            }),
        )?;
        ev.metrics
            .insert("success_fixed_goal".into(), fixed.success_rate());
        maps(
            &fixed,
            ctx.dir,
            "success-map-fixed-goal",
            &format!("{what}, S2, {dim}, fixed goal"),
            &mut ev.figures,
        )?;
    }
    Ok(ev)
}

/// Benchmarks a trained DQN policy, or the PD baseline, on the cell's scenario.
fn evaluate(ctx: &mut EvalContext<'_>) -> Result<Evaluation, Error> {
    let (dim, scenario) = scenario_of(&ctx.cell.env)?;
    if let Some(p) = ctx.policy.as_deref()
        && !p.is_discrete()
    {
        return Err(Error::run(
            ctx.dir,
            "the kinodynamic benchmark needs a discrete policy",
        ));
    }
    match dim {
        2 => evaluate_dim::<2>(ctx, scenario),
        _ => evaluate_dim::<3>(ctx, scenario),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The PD baseline's success, measured through the paper's evaluate function, equals
    /// the crate's own benchmark run with the same instances.
    #[test]
    fn pd_cells_match_a_direct_benchmark() {
        let paper = paper();
        let cell = paper.cell("pd-s2-3d").unwrap().clone();
        let dir = tempfile::tempdir().unwrap();
        let mut ctx = EvalContext {
            cell: &cell,
            policy: None,
            dir: dir.path(),
            instances: 200,
            seed: 9,
        };
        let ev = (paper.evaluate)(&mut ctx).unwrap();
        let cfg = Scenario::S2.config::<3>().unwrap();
        let direct =
            run_discrete(&cfg, &BenchmarkSpec::new(200, 9), pd_policy(&cfg).unwrap()).unwrap();
        assert_eq!(ev.metrics["success"], direct.success_rate());
        // The PD decoder refuses the agent's normalized, relative view.
        assert!(pd_policy(&agent_config::<3>(Scenario::S2).unwrap()).is_err());
        let total: f64 = [
            "success",
            "violation_speed",
            "violation_bounds",
            "violation_obstacle",
            "timeout",
        ]
        .iter()
        .map(|k| ev.metrics[*k])
        .sum();
        assert!((total - 1.0).abs() < 1e-12, "outcomes sum to {total}");
        assert!(ev.metrics.contains_key("success_fixed_goal"));
        assert!(
            ev.figures
                .iter()
                .any(|f| Path::new(&f.0).extension().is_some_and(|e| e == "png"))
        );
        for (f, _) in ev
            .figures
            .iter()
            .filter(|f| Path::new(&f.0).extension().is_some_and(|e| e == "svg"))
        {
            let svg = std::fs::read_to_string(dir.path().join(f)).unwrap();
            assert!(svg.starts_with("<svg") || svg.starts_with("<?xml"), "{f}");
        }
    }
}
