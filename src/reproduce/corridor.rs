//! §3 `corridor`: DQN, Double DQN, PPO and TRPO flying a depth camera through the thesis
//! corridor, static and dynamic (docs/papers.md §3; seed §5.2, Tables 5.1–5.3).
//!
//! ## Cells
//!
//! - **Static corridor** (Tables 5.1 and 5.2): DDQN and DQN on `corridor-static` (the six
//!   discrete velocity actions), PPO and TRPO on `corridor-static-continuous`
//!   (`v ∈ [-1, 1]³` m/s; the thesis's "continuous algorithms"), each with its `corridor`
//!   preset (the thesis's hyperparameters: 50k steps, early stopping; ε 0.9 → 0.01 over 60%,
//!   lr 1e-4, batch 64, buffer 50k for the value learners; batch 128, lr 1e-4, PPO clip 0.1 and
//!   max grad norm 0.5 for the policy gradients).
//! - **Dynamic corridor** (Table 5.3): DDQN and DQN on `corridor-dynamic` (moving obstacles,
//!   three stacked depth frames), trained on the fixed training layout and evaluated twice: on
//!   the training layout and on the test layout whose level order is shuffled at every reset
//!   (`corridor-dynamic-shuffled`; the `shuffled_*` metrics).
//! - **Ours, beside the thesis's rows** (docs/results/corridor.md §3.1d): `trunc-*` train on
//!   the corridor whose time limit is a truncation (`corridor-static-truncated`,
//!   `corridor-static-continuous-truncated`); `nstep-ddqn` and `nstep-dqn` train the
//!   thesis's corridor with [`NSTEP_N`]-step returns, every other value the preset's.
//! - **Baselines** (ours, not trained): the uniformly random policy and the scripted gap pilot
//!   ([`kestrel_corridor::scripted::corridor_gap_action`], which knows the layout) on the static
//!   corridor: the floor and the ceiling of the static table.
//!
//! ## Budgets
//!
//! `--full` is the thesis's protocol: 50 000 env steps with its early stopping (an evaluation
//! of 5 episodes every 500 steps, stop after 10 without improvement of the mean return, never
//! before 40 000 steps; the presets' `early_stop`), on the thesis's corridor (150 × 150 depth,
//! four levels in 61.3 m). `--quick` trains [`QUICK_STEPS`] env steps on the reduced corridor
//! of [`QUICK_ENVS`] ([`kestrel_corridor::CorridorConfig::small`]: the same cross-section,
//! lattice, shifts and rewards with a 40 × 40 depth image and two levels at `x = 8` and `14`
//! m in a 20 m corridor, 120 steps to the time limit), chosen by [`quick_env`] when the jobs
//! are made; the job's cell then names the small env, and so do its `job.toml` and report.
//!
//! ## Metrics
//!
//! Every trained policy (greedy: argmax Q, or the Gaussian's mean) and each baseline flies
//! the same `instances` held-out layouts: instance `k` is `reset(Some(EVAL_SEED + k))` of the
//! cell's env (the static corridor's middle-column shifts and the start point; the dynamic
//! corridor's obstacle phases, start point and, shuffled, level order). Per layout (the
//! dynamic cells also on the shuffled test layout, with the prefix `shuffled_`):
//!
//! - **level k** (`level_1` … `level_4`): the fraction of flights that passed level `k` (the
//!   env's `level` at the episode's end is at least `k`). The thesis's tables list levels 1–3
//!   and "goal reached", the passing of the last level;
//! - **goal**: the fraction that passed the last level (the env's success flag);
//! - **collisions** and **time limits**: the fractions that ended in a collision, or at the
//!   time limit;
//! - **episode steps**: the mean steps per flight (Figure 5.3's episode length);
//! - **training wall time** (`train_seconds`, from the final checkpoint's envelope: the run's
//!   wall time over every session, evaluations during training included) and **training
//!   steps** (`train_steps`: the env step of the last logged episode or evaluation; below the
//!   budget when early stopping ended the run). Beside them the thesis's hours in AirSim
//!   (seed §5.2: DDQN 10 h, DQN 11 h 30, TRPO 11 h 40, PPO 12 h; dynamic, both 11 h) and its
//!   convergence steps (PPO 42k, TRPO 45.5k, DDQN 46.5k, DQN 50k; dynamic, both 50k). Wall
//!   times are the one metric that is not a function of the seed.
//!
//! `eval-episodes.csv` in each run directory has one row per flight.
//!
//! Seeds: training runs use seeds 5000, 5001, ...; the presets are the thesis's values, not
//! tuned. The held-out layouts come from [`EVAL_SEED`] (3 000 003 onwards), used by no
//! training run; `tests/corridor_learning.rs` evaluates on layouts 9300–9339.

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::Path;

use kestrel_core::Env;
use kestrel_corridor::viz::{Overlay, top_down_svg_overlays};
use kestrel_corridor::{
    CorridorDynamic, CorridorStatic, CorridorStaticContinuous, DISCRETE_ACTIONS,
};
use kestrel_raycast::Scene;
use nalgebra::Vector3;

use super::{Budget, Cell, Claim, EvalContext, Evaluation, Metric, Paper, Unit};
use crate::error::{BoxError, Error, read_text, write_atomic};
use crate::policy::Policy;

/// Root seed of the held-out evaluation layouts.
pub const EVAL_SEED: u64 = 3_000_003;

/// Env steps of a full run (the thesis's 50k; early stopping may end it from 40k).
pub const FULL_STEPS: u64 = 50_000;

/// Env steps of a quick run (on the reduced corridor of [`QUICK_ENVS`]).
pub const QUICK_STEPS: u64 = 10_000;

/// The env `--quick` trains and evaluates a cell on, for each full-size env of this paper.
pub const QUICK_ENVS: [(&str, &str); 5] = [
    ("corridor-static", "corridor-static-small"),
    (
        "corridor-static-continuous",
        "corridor-static-continuous-small",
    ),
    ("corridor-dynamic", "corridor-dynamic-small"),
    (
        "corridor-static-truncated",
        "corridor-static-truncated-small",
    ),
    (
        "corridor-static-continuous-truncated",
        "corridor-static-continuous-truncated-small",
    ),
];

/// The env `--quick` uses in place of `env` (`None`: the same env).
pub fn quick_env(env: &str) -> Option<&'static str> {
    QUICK_ENVS
        .iter()
        .find(|(full, _)| *full == env)
        .map(|p| p.1)
}

/// The shuffled test layout of a dynamic training env (`None` for any other env).
pub fn shuffled_env(env: &str) -> Option<&'static str> {
    match env {
        "corridor-dynamic" => Some("corridor-dynamic-shuffled"),
        "corridor-dynamic-small" => Some("corridor-dynamic-shuffled-small"),
        _ => None,
    }
}

fn cell(id: &str, label: &str, env: &str, algo: &str) -> Cell {
    let baseline = !crate::train::ALGOS.iter().any(|a| a.0 == algo);
    let budget = |steps: u64, eval_every: u64, checkpoint_every: u64| Budget {
        steps: if baseline { 0 } else { steps },
        eval_every: if baseline { 0 } else { eval_every },
        eval_episodes: 5,
        checkpoint_every: if baseline { 0 } else { checkpoint_every },
        instances: 100,
    };
    Cell {
        id: id.into(),
        label: label.into(),
        env: env.into(),
        algo: algo.into(),
        preset: if baseline { "none" } else { "corridor" }.into(),
        quick: budget(QUICK_STEPS, QUICK_STEPS / 10, QUICK_STEPS / 2),
        // The thesis's rule: an evaluation every 500 steps feeds the early stopping.
        full: budget(FULL_STEPS, 500, 10_000),
        overrides: BTreeMap::new(),
    }
}

/// The n of the `nstep-*` cells: Rainbow's 3-step return (Hessel et al. 2018), fixed before
/// any run. The thesis's learners bootstrap after one step.
pub const NSTEP_N: i64 = 3;

/// `c` with `n_step` = [`NSTEP_N`]: the target `Σ_{k<n} γ^k r_{t+k} + γ^n max Q(s_{t+n})`
/// brings a level's +20 to the states `n` steps before it in one backup instead of `n`.
fn nstep(mut c: Cell) -> Cell {
    c.overrides
        .insert("n_step".into(), toml::Value::Integer(NSTEP_N));
    c
}

/// The per-layout metrics of [`layout_metrics`]: key, label, unit, higher is better. The
/// `shuffled_` ones are the dynamic cells' shuffled test layout.
const METRICS: [(&str, &str, Unit, bool); 26] = [
    ("level_1", "level 1", Unit::Percent, true),
    ("level_2", "level 2", Unit::Percent, true),
    ("level_3", "level 3", Unit::Percent, true),
    ("level_4", "level 4", Unit::Percent, true),
    ("goal", "goal", Unit::Percent, true),
    ("collision", "collisions", Unit::Percent, false),
    ("timeout", "time limits", Unit::Percent, false),
    ("steps", "episode steps", Unit::Steps, false),
    ("shuffled_level_1", "level 1, shuffled", Unit::Percent, true),
    ("shuffled_level_2", "level 2, shuffled", Unit::Percent, true),
    ("shuffled_level_3", "level 3, shuffled", Unit::Percent, true),
    ("shuffled_level_4", "level 4, shuffled", Unit::Percent, true),
    ("shuffled_goal", "goal, shuffled", Unit::Percent, true),
    (
        "shuffled_collision",
        "collisions, shuffled",
        Unit::Percent,
        false,
    ),
    (
        "shuffled_timeout",
        "time limits, shuffled",
        Unit::Percent,
        false,
    ),
    (
        "shuffled_steps",
        "episode steps, shuffled",
        Unit::Steps,
        false,
    ),
    // The ε-test of the value learners (`eps_`, see `EPS_TEST`), on the training layout.
    ("eps_goal", "goal, ε = 0.05", Unit::Percent, true),
    ("eps_level_1", "level 1, ε = 0.05", Unit::Percent, true),
    (
        "eps_collision",
        "collisions, ε = 0.05",
        Unit::Percent,
        false,
    ),
    ("eps_timeout", "time limits, ε = 0.05", Unit::Percent, false),
    ("eps_steps", "episode steps, ε = 0.05", Unit::Steps, false),
    // The greedy test of the policy kept at the best training evaluation (`best_`, see
    // `best_metrics`), on the training layout, for runs that kept one.
    (
        "best_goal",
        "goal, best evaluation's policy",
        Unit::Percent,
        true,
    ),
    (
        "best_level_1",
        "level 1, best evaluation's policy",
        Unit::Percent,
        true,
    ),
    (
        "best_collision",
        "collisions, best evaluation's policy",
        Unit::Percent,
        false,
    ),
    (
        "best_timeout",
        "time limits, best evaluation's policy",
        Unit::Percent,
        false,
    ),
    (
        "best_steps",
        "episode steps, best evaluation's policy",
        Unit::Steps,
        false,
    ),
];

/// The probability of a uniformly random action in the second, ε-greedy test of a discrete
/// policy (the Atari test protocol of Mnih et al. 2015; ours, fixed before any run, not
/// tuned). Greedy flights of a deterministic env can loop forever in a state their argmax
/// cannot leave; the first full DDQN runs stalled so on up to 90% of the layouts, and 5%
/// noise freed them (docs/results/corridor.md §3). The tables keep the greedy rows as the
/// thesis's and show these beside them.
pub const EPS_TEST: f64 = 0.05;

/// The ε-greedy action of a flight: the greedy one, or with probability [`EPS_TEST`] the
/// uniformly random one, both drawn from a fixed function of the layout seed and the step.
fn eps_action(seed: u64, step: usize, greedy: usize) -> usize {
    let h = kestrel_core::seed::splitmix64(seed ^ 0xe95_0000_0000 ^ ((step as u64) << 20));
    let u = (h >> 11) as f64 / (1u64 << 53) as f64;
    if u < EPS_TEST {
        random_action(seed ^ 0xe95, step)
    } else {
        greedy
    }
}

/// The paper's registry entry.
pub fn paper() -> Paper {
    let cells = vec![
        cell("ddqn", "DDQN, static", "corridor-static", "ddqn"),
        cell("dqn", "DQN, static", "corridor-static", "dqn"),
        cell("ppo", "PPO, static", "corridor-static-continuous", "ppo"),
        cell("trpo", "TRPO, static", "corridor-static-continuous", "trpo"),
        cell("dynamic-ddqn", "DDQN, dynamic", "corridor-dynamic", "ddqn"),
        cell("dynamic-dqn", "DQN, dynamic", "corridor-dynamic", "dqn"),
        cell(
            "trunc-dqn",
            "DQN, static, time limit as truncation (ours)",
            "corridor-static-truncated",
            "dqn",
        ),
        cell(
            "trunc-ddqn",
            "DDQN, static, time limit as truncation (ours)",
            "corridor-static-truncated",
            "ddqn",
        ),
        cell(
            "trunc-ppo",
            "PPO, static, time limit as truncation (ours)",
            "corridor-static-continuous-truncated",
            "ppo",
        ),
        nstep(cell(
            "nstep-ddqn",
            "DDQN, static, 3-step returns (ours)",
            "corridor-static",
            "ddqn",
        )),
        nstep(cell(
            "nstep-dqn",
            "DQN, static, 3-step returns (ours)",
            "corridor-static",
            "dqn",
        )),
        cell(
            "random",
            "random actions, static (ours)",
            "corridor-static",
            "random",
        ),
        cell(
            "gap-pilot",
            "scripted gap pilot, static (ours; knows the layout)",
            "corridor-static",
            "gap-pilot",
        ),
    ];
    let m = |key, label, unit, higher_is_better| Metric {
        key,
        label,
        unit,
        higher_is_better,
    };
    let mut metrics: Vec<Metric> = METRICS
        .iter()
        .map(|&(key, label, unit, higher)| m(key, label, unit, higher))
        .collect();
    metrics.push(m(
        "train_seconds",
        "training wall time",
        Unit::Seconds,
        false,
    ));
    metrics.push(m("train_steps", "training steps", Unit::Steps, false));
    Paper {
        id: "corridor",
        section: 3,
        title: "DQN, DDQN, PPO and TRPO through the depth-camera corridor (static and dynamic)",
        cells,
        first_seed: 5000,
        quick_seeds: 1,
        full_seeds: 3,
        eval_seed: EVAL_SEED,
        metrics,
        claims: claims(),
        quick_note: "10 000 env steps per trained run on the reduced corridor \
            (`corridor-static-small`, `corridor-static-continuous-small`, `corridor-dynamic-small` \
            and its shuffled test layout): the thesis's cross-section, lattice, random shifts and \
            rewards with a 40 × 40 depth image (not 150 × 150) and two levels at x = 8 and 14 m in \
            a 20 m corridor (not four in 61.3 m), 120 steps to the time limit; 1 seed, 100 \
            held-out layouts. What it shows: that every cell trains and is measured as the full \
            run is; levels 3 and 4 do not exist in it (the `goal` column is the pass of level 2), \
            so the thesis's level-3 numbers have no value beside them, and its goal rates are \
            set beside a corridor of two levels. The training times are those of the small \
            corridor. About 10 minutes on 2 cores (21 core-minutes: TRPO 5, dynamic DDQN 3.5, \
            PPO, DQN and dynamic DQN 2.5 each, DDQN 2). In our quick run (seed 5000) DDQN \
            reached the goal on 90% of the layouts and DQN on 82%, dynamic DDQN and DQN on \
            95–97% of both layouts (the small dynamic corridor is sparse: whoever passes level 1 \
            passes level 2); PPO and TRPO, five rollouts of 2048 steps, none (they hover to the \
            time limit); random actions none, the scripted gap pilot all.",
        full_note: "The thesis's protocol: 50 000 env steps per run with its early stopping \
            (an evaluation of 5 episodes every 500 steps; stop after 10 evaluations without \
            improvement, not before 40 000 steps), on the thesis's corridor (150 × 150 depth, \
            four levels in 61.3 m, 400 steps to the time limit), 3 seeds (the issue's least), 100 \
            held-out layouts (the thesis's 100 randomized runs). The thesis trained one run per \
            algorithm. A Double DQN gradient step on 150 × 150 is the bulk of the cost: on a \
            2.0 GHz AVX2 EPYC a DDQN run took 208 ms per env step once learning had started \
            (batch 64 every 4 steps), about 3 hours per value-learner run on one core and over \
            40 core-hours for the 18 runs: run it in shards (`sweep corridor --full --shard \
            I/N`).",
        curve: "mean_return",
        episode_curves: Vec::new(),
        figure_seed: None,
        bars: Vec::new(),
        evaluate,
    }
}

/// The thesis's numbers: Tables 5.1–5.3 and the training times and steps of §5.2.
fn claims() -> Vec<Claim> {
    let mut out = Vec::new();
    // One claim per table cell; `what` names the row and the column (the tables show no
    // metric column).
    macro_rules! row {
        ($cell:literal, $src:literal, $what:literal, $pre:literal, [$a:expr, $b:expr, $c:expr, $d:expr]) => {
            [
                (
                    $cell,
                    $src,
                    concat!($what, ", level 1"),
                    concat!($pre, "level_1"),
                    $a,
                ),
                (
                    $cell,
                    $src,
                    concat!($what, ", level 2"),
                    concat!($pre, "level_2"),
                    $b,
                ),
                (
                    $cell,
                    $src,
                    concat!($what, ", level 3"),
                    concat!($pre, "level_3"),
                    $c,
                ),
                (
                    $cell,
                    $src,
                    concat!($what, ", goal"),
                    concat!($pre, "goal"),
                    $d,
                ),
            ]
        };
    }
    let rows = [
        row!(
            "ddqn",
            "Table 5.1",
            "DDQN, static",
            "",
            [0.97, 0.94, 0.93, 0.93]
        ),
        row!(
            "dqn",
            "Table 5.1",
            "DQN, static",
            "",
            [0.95, 0.93, 0.91, 0.86]
        ),
        row!(
            "ppo",
            "Table 5.2",
            "PPO, static",
            "",
            [0.97, 0.92, 0.89, 0.79]
        ),
        row!(
            "trpo",
            "Table 5.2",
            "TRPO, static",
            "",
            [0.91, 0.86, 0.77, 0.71]
        ),
        row!(
            "trunc-ddqn",
            "Table 5.1",
            "DDQN, static",
            "",
            [0.97, 0.94, 0.93, 0.93]
        ),
        row!(
            "trunc-dqn",
            "Table 5.1",
            "DQN, static",
            "",
            [0.95, 0.93, 0.91, 0.86]
        ),
        row!(
            "trunc-ppo",
            "Table 5.2",
            "PPO, static",
            "",
            [0.97, 0.92, 0.89, 0.79]
        ),
        row!(
            "nstep-ddqn",
            "Table 5.1",
            "DDQN, static",
            "",
            [0.97, 0.94, 0.93, 0.93]
        ),
        row!(
            "nstep-dqn",
            "Table 5.1",
            "DQN, static",
            "",
            [0.95, 0.93, 0.91, 0.86]
        ),
        row!(
            "dynamic-ddqn",
            "Table 5.3",
            "DDQN, dynamic, training layout",
            "",
            [0.99, 0.93, 0.87, 0.85]
        ),
        row!(
            "dynamic-ddqn",
            "Table 5.3",
            "DDQN, dynamic, shuffled test layout",
            "shuffled_",
            [0.94, 0.89, 0.86, 0.84]
        ),
        row!(
            "dynamic-dqn",
            "Table 5.3",
            "DQN, dynamic, training layout",
            "",
            [0.95, 0.91, 0.88, 0.85]
        ),
        row!(
            "dynamic-dqn",
            "Table 5.3",
            "DQN, dynamic, shuffled test layout",
            "shuffled_",
            [0.93, 0.89, 0.84, 0.81]
        ),
    ];
    for (cell, source, what, metric, value) in rows.into_iter().flatten() {
        out.push(Claim {
            cell,
            metric,
            value,
            source,
            what,
        });
    }
    // The same Table 5.1 goal and level-1 numbers against the policy kept at the best
    // training evaluation (the `best_` metrics): the model an early-stopping callback keeps,
    // which the thesis may have tested (it does not say). Runs that kept none are left out.
    macro_rules! best {
        ($cell:literal, $what:literal, $level_1:expr, $goal:expr) => {
            [
                (
                    $cell,
                    "best_level_1",
                    concat!($what, ", best evaluation's policy, level 1"),
                    $level_1,
                ),
                (
                    $cell,
                    "best_goal",
                    concat!($what, ", best evaluation's policy, goal"),
                    $goal,
                ),
            ]
        };
    }
    let best = [
        best!("ddqn", "DDQN, static", 0.97, 0.93),
        best!("dqn", "DQN, static", 0.95, 0.86),
        best!("nstep-ddqn", "DDQN, static", 0.97, 0.93),
        best!("nstep-dqn", "DQN, static", 0.95, 0.86),
        best!("trunc-ddqn", "DDQN, static", 0.97, 0.93),
        best!("trunc-dqn", "DQN, static", 0.95, 0.86),
    ];
    for (cell, metric, what, value) in best.into_iter().flatten() {
        out.push(Claim {
            cell,
            metric,
            value,
            source: "Table 5.1",
            what,
        });
    }
    // §5.2: hours to convergence in AirSim, and the env steps at which training stopped.
    macro_rules! time {
        ($cell:literal, $hours:expr, $steps:expr, $what:literal) => {
            (
                $cell,
                $hours,
                $steps,
                concat!($what, ", training time"),
                concat!($what, ", env steps to convergence"),
            )
        };
    }
    for (cell, hours, steps, what_time, what_steps) in [
        time!("ddqn", 10.0, 46_500.0, "DDQN, static"),
        time!("dqn", 11.5, 50_000.0, "DQN, static (no early stop)"),
        time!("ppo", 12.0, 42_000.0, "PPO, static"),
        time!("trpo", 11.0 + 40.0 / 60.0, 45_500.0, "TRPO, static"),
        time!(
            "dynamic-ddqn",
            11.0,
            50_000.0,
            "DDQN, dynamic (no early stop)"
        ),
        time!(
            "dynamic-dqn",
            11.0,
            50_000.0,
            "DQN, dynamic (no early stop)"
        ),
    ] {
        out.push(Claim {
            cell,
            metric: "train_seconds",
            value: hours * 3600.0,
            source: "§5.2 (AirSim)",
            what: what_time,
        });
        out.push(Claim {
            cell,
            metric: "train_steps",
            value: steps,
            source: "§5.2",
            what: what_steps,
        });
    }
    out
}

/// The outcome of one held-out flight.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Flight {
    /// Levels passed (the env's `level` at the end).
    pub levels: usize,
    /// The last level was passed (the env's success flag).
    pub goal: bool,
    /// The flight ended in a collision.
    pub collision: bool,
    /// Agent steps flown.
    pub steps: usize,
    /// Undiscounted return.
    pub ret: f64,
}

impl Flight {
    /// Neither the goal nor a collision: the time limit ended it.
    pub fn timeout(&self) -> bool {
        !self.goal && !self.collision
    }
}

/// The metrics of `flights` (Tables 5.1–5.3), each key prefixed with `prefix`: the pass
/// rate of each of `levels` levels, the goal, collision and time-limit rates and the mean
/// steps. Nothing for no flights.
pub fn layout_metrics(flights: &[Flight], levels: usize, prefix: &str) -> BTreeMap<String, f64> {
    let mut m = BTreeMap::new();
    if flights.is_empty() {
        return m;
    }
    let n = flights.len() as f64;
    let rate = |f: &dyn Fn(&Flight) -> bool| flights.iter().filter(|x| f(x)).count() as f64 / n;
    for k in 1..=levels {
        m.insert(format!("{prefix}level_{k}"), rate(&|x| x.levels >= k));
    }
    m.insert(format!("{prefix}goal"), rate(&|x| x.goal));
    m.insert(format!("{prefix}collision"), rate(&|x| x.collision));
    m.insert(format!("{prefix}timeout"), rate(&|x| x.timeout()));
    m.insert(
        format!("{prefix}steps"),
        flights.iter().map(|x| x.steps as f64).sum::<f64>() / n,
    );
    m
}

/// A pilot: the action for the env (scripted pilots look at it), its observation and the
/// step of the flight (0 at its start).
type Pilot<'a, E> = dyn FnMut(&E, &[f32], usize) -> Result<<E as Env>::Action, BoxError> + 'a;

/// What a flight picture needs from a corridor env: the drone's position, the scene and the
/// corridor's floor plan.
trait Pictured {
    fn position(&self) -> Vector3<f64>;
    fn scene(&self) -> &Scene;
    fn corridor(&self) -> &kestrel_raycast::ThesisCorridor;
}

macro_rules! pictured {
    ($t:ty, $($cfg:tt)+) => {
        impl Pictured for $t {
            fn position(&self) -> Vector3<f64> {
                <$t>::position(self)
            }
            fn scene(&self) -> &Scene {
                <$t>::scene(self)
            }
            fn corridor(&self) -> &kestrel_raycast::ThesisCorridor {
                &self.config().$($cfg)+
            }
        }
    };
}
pictured!(CorridorStatic, corridor);
pictured!(CorridorStaticContinuous, corridor);
pictured!(CorridorDynamic, base.corridor);

/// The top-down picture of one flight (x forward, to the right; the scene as it is at the
/// end of the flight: the dynamic corridor's obstacles where they stopped).
fn flight_svg<E: Pictured>(env: &E, path: &[Vector3<f64>]) -> String {
    let c = env.corridor();
    let hw = 0.5 * c.width;
    let overlays = [Overlay {
        points: path,
        color: "#1565c0",
        width: 2.0,
        ends: true,
    }];
    top_down_svg_overlays(env.scene(), [0.0, -hw], [c.length, hw], &overlays, 12.0)
}

/// Flies one episode of `env` from `reset(Some(seed))`, appending the drone's positions to
/// `path` when one is given.
fn fly<E>(
    env: &mut E,
    seed: u64,
    act: &mut Pilot<'_, E>,
    mut path: Option<&mut Vec<Vector3<f64>>>,
) -> Result<Flight, BoxError>
where
    E: Env<Obs = Vec<f32>> + Pictured,
{
    let (mut obs, _) = env.reset(Some(seed))?;
    let (mut steps, mut ret) = (0usize, 0.0);
    if let Some(p) = path.as_deref_mut() {
        p.push(env.position());
    }
    loop {
        let a = act(env, &obs, steps)?;
        let s = env.step(&a)?;
        steps += 1;
        ret += s.reward;
        if let Some(p) = path.as_deref_mut() {
            p.push(env.position());
        }
        if s.done() {
            return Ok(Flight {
                levels: s.info.get("level").unwrap_or(0.0) as usize,
                goal: s.info.success() == Some(true),
                collision: s.info.flag("collision") == Some(true),
                steps,
                ret,
            });
        }
        obs = s.obs;
    }
}

/// Flies `instances` held-out layouts of `env` from `seed`, appending one CSV row per flight;
/// the top-down picture of the first flight (the same layout for every cell) goes to `svg`.
fn fly_all<E>(
    env: &mut E,
    ctx: &EvalContext<'_>,
    layout: &str,
    act: &mut Pilot<'_, E>,
    csv: &mut String,
    svg: &mut Option<String>,
) -> Result<Vec<Flight>, Error>
where
    E: Env<Obs = Vec<f32>> + Pictured,
{
    let mut out = Vec::with_capacity(ctx.instances);
    for k in 0..ctx.instances {
        let seed = ctx.seed + k as u64;
        let mut path = Vec::new();
        let f = fly(env, seed, act, (k == 0).then_some(&mut path))
            .map_err(|e| Error::run(ctx.dir, e))?;
        if k == 0 {
            *svg = Some(flight_svg(env, &path));
        }
        let _ = writeln!(
            csv,
            "{k},{seed},{layout},{},{},{},{},{},{}",
            f.levels,
            u8::from(f.goal),
            u8::from(f.collision),
            u8::from(f.timeout()),
            f.steps,
            f.ret
        );
        out.push(f);
    }
    Ok(out)
}

/// The ε-greedy test of a discrete policy ([`EPS_TEST`]) through the same held-out layouts,
/// its rows in the CSV under the layout name `training-eps0.05` (no picture).
fn eps_flights<E>(
    env: &mut E,
    ctx: &EvalContext<'_>,
    p: &mut Policy,
    csv: &mut String,
) -> Result<Vec<Flight>, Error>
where
    E: Env<Obs = Vec<f32>, Action = usize> + Pictured,
{
    let mut layout = 0u64;
    let base = ctx.seed;
    let mut no_svg = None;
    fly_all(
        env,
        ctx,
        "training-eps0.05",
        &mut |_, o, step| {
            if step == 0 {
                layout += 1;
            }
            let g = p.discrete(o)?;
            Ok(eps_action(base + layout - 1, step, g))
        },
        csv,
        &mut no_svg,
    )
}

/// The `eps_` metrics of an ε-test: goal, level 1, collisions, time limits, steps.
fn eps_metrics(flights: &[Flight], levels: usize) -> BTreeMap<String, f64> {
    prefixed_metrics(flights, levels, "eps_")
}

/// The metrics of `flights` under `prefix` that [`METRICS`] lists (goal, level 1,
/// collisions, time limits, steps).
fn prefixed_metrics(flights: &[Flight], levels: usize, prefix: &str) -> BTreeMap<String, f64> {
    layout_metrics(flights, levels, prefix)
        .into_iter()
        .filter(|(k, _)| METRICS.iter().any(|m| m.0 == k))
        .collect()
}

/// The greedy test, through the same held-out layouts, of the policy the off-policy loop
/// kept at the run's best training evaluation (`RUN/best/`, as Stable-Baselines3's
/// `EvalCallback` keeps `best_model.zip`, the likely protocol of the thesis's test): its
/// `best_` metrics, and rows under the layout name `training-best`. Nothing for a run
/// that kept none (runs trained before the loop kept one).
fn best_metrics<E>(
    env: &mut E,
    ctx: &EvalContext<'_>,
    levels: usize,
    csv: &mut String,
) -> Result<BTreeMap<String, f64>, Error>
where
    E: Env<Obs = Vec<f32>, Action = usize> + Pictured,
{
    if !ctx.dir.join(kestrel_core::offpolicy::BEST_DIR).is_dir() {
        return Ok(BTreeMap::new());
    }
    let mut p = Policy::load_best(ctx.dir)?;
    let mut no_svg = None;
    let flights = fly_all(
        env,
        ctx,
        "training-best",
        &mut |_, o, _| p.discrete(o),
        csv,
        &mut no_svg,
    )?;
    Ok(prefixed_metrics(&flights, levels, "best_"))
}

/// The uniformly random discrete action of step `step` of the flight from layout `seed`: a
/// fixed function of both, so that the baseline is the same in every run.
pub fn random_action(seed: u64, step: usize) -> usize {
    let h = kestrel_core::seed::splitmix64(
        kestrel_core::seed::splitmix64(seed) ^ (step as u64).wrapping_mul(0x9e37_79b9_7f4a_7c15),
    );
    (h % DISCRETE_ACTIONS as u64) as usize
}

/// The training wall time (from the final checkpoint's envelope) and the env steps trained
/// (the last step `progress.csv` or `eval.csv` logged).
fn training_metrics(dir: &Path, m: &mut BTreeMap<String, f64>) -> Result<(), Error> {
    if let Ok(envelope) = kestrel_core::checkpoint::RunEnvelope::read(dir) {
        m.insert("train_seconds".into(), envelope.wall_time());
    }
    let mut last = super::episodes::training_log(dir)?
        .last()
        .map_or(0, |e| e.step);
    let eval = dir.join("eval.csv");
    if eval.is_file() {
        let text = read_text(&eval)?;
        if let Some(step) = text
            .lines()
            .skip(1)
            .filter_map(|l| l.split(',').next()?.parse::<u64>().ok())
            .last()
        {
            last = last.max(step);
        }
    }
    if last > 0 {
        m.insert("train_steps".into(), last as f64);
    }
    Ok(())
}

fn unknown_env(other: &str) -> Error {
    Error::UnknownName {
        what: "corridor env",
        name: other.to_string(),
        known: QUICK_ENVS
            .iter()
            .flat_map(|(a, b)| [*a, *b])
            .collect::<Vec<_>>()
            .join(", "),
    }
}

/// Flies a trained policy (greedy) or a baseline through the held-out layouts.
fn evaluate(ctx: &mut EvalContext<'_>) -> Result<Evaluation, Error> {
    let dir = ctx.dir;
    let name = ctx.cell.env.clone();
    let algo = ctx.cell.algo.clone();
    let build = |e: kestrel_corridor::CorridorError| Error::run(dir, e);
    let mut ev = Evaluation::default();
    let mut csv = String::from("instance,seed,layout,levels,goal,collision,timeout,steps,return\n");
    if ctx.policy.is_some() {
        training_metrics(dir, &mut ev.metrics)?;
    }
    let mut policy = ctx.policy.take();
    let (mut svg, mut pictures) = (None, Vec::new());
    let result = (|| -> Result<(), Error> {
        if let Some(cfg) = kestrel_corridor::corridor_config(&name) {
            let levels = cfg.corridor.levels;
            let flights = if name.contains("continuous") {
                let mut env = CorridorStaticContinuous::new(cfg).map_err(build)?;
                let p = match policy.as_deref_mut() {
                    Some(p) if !p.is_discrete() => p,
                    _ => {
                        return Err(Error::run(
                            dir,
                            format!("`{name}` needs a trained policy with box actions"),
                        ));
                    }
                };
                fly_all(
                    &mut env,
                    ctx,
                    "training",
                    &mut |_, o, _| p.continuous(o),
                    &mut csv,
                    &mut svg,
                )?
            } else {
                let mut env = CorridorStatic::new(cfg).map_err(build)?;
                match (policy.as_deref_mut(), algo.as_str()) {
                    (Some(p), _) if p.is_discrete() => {
                        let greedy = fly_all(
                            &mut env,
                            ctx,
                            "training",
                            &mut |_, o, _| p.discrete(o),
                            &mut csv,
                            &mut svg,
                        )?;
                        let eps = eps_flights(&mut env, ctx, p, &mut csv)?;
                        ev.metrics.extend(eps_metrics(&eps, levels));
                        ev.metrics
                            .extend(best_metrics(&mut env, ctx, levels, &mut csv)?);
                        greedy
                    }
                    (Some(p), _) => {
                        return Err(Error::run(
                            dir,
                            format!(
                                "`{name}` needs a discrete policy; this {} policy has box actions",
                                p.family()
                            ),
                        ));
                    }
                    (None, "random") => {
                        let mut layout = 0u64;
                        let base = ctx.seed;
                        fly_all(
                            &mut env,
                            ctx,
                            "training",
                            &mut |_, _, step| {
                                if step == 0 {
                                    layout += 1;
                                }
                                Ok(random_action(base + layout - 1, step))
                            },
                            &mut csv,
                            &mut svg,
                        )?
                    }
                    (None, "gap-pilot") => fly_all(
                        &mut env,
                        ctx,
                        "training",
                        &mut |e, _, _| Ok(kestrel_corridor::scripted::corridor_gap_action(e)),
                        &mut csv,
                        &mut svg,
                    )?,
                    (None, other) => {
                        return Err(Error::UnknownName {
                            what: "corridor baseline",
                            name: other.to_string(),
                            known: "random, gap-pilot".into(),
                        });
                    }
                }
            };
            ev.metrics.extend(layout_metrics(&flights, levels, ""));
            pictures.push(("training", svg.take()));
            return Ok(());
        }
        let (Some(cfg), Some(shuffled)) =
            (kestrel_corridor::dynamic_config(&name), shuffled_env(&name))
        else {
            return Err(unknown_env(&name));
        };
        let p = match policy.as_deref_mut() {
            Some(p) if p.is_discrete() => p,
            _ => {
                return Err(Error::run(
                    dir,
                    format!("`{name}` needs a trained discrete policy"),
                ));
            }
        };
        let levels = cfg.base.corridor.levels;
        for (env_name, layout, prefix) in [
            (name.as_str(), "training", ""),
            (shuffled, "shuffled", "shuffled_"),
        ] {
            let cfg =
                kestrel_corridor::dynamic_config(env_name).ok_or_else(|| unknown_env(env_name))?;
            let mut env = CorridorDynamic::new(cfg).map_err(build)?;
            let flights = fly_all(
                &mut env,
                ctx,
                layout,
                &mut |_, o, _| p.discrete(o),
                &mut csv,
                &mut svg,
            )?;
            ev.metrics.extend(layout_metrics(&flights, levels, prefix));
            pictures.push((layout, svg.take()));
            if prefix.is_empty() {
                let eps = eps_flights(&mut env, ctx, p, &mut csv)?;
                ev.metrics.extend(eps_metrics(&eps, levels));
                ev.metrics
                    .extend(best_metrics(&mut env, ctx, levels, &mut csv)?);
            }
        }
        Ok(())
    })();
    ctx.policy = policy;
    result?;
    write_atomic(&dir.join("eval-episodes.csv"), csv.as_bytes())?;
    for (layout, svg) in pictures {
        let Some(svg) = svg else { continue };
        let file = if layout == "training" {
            "trajectory.svg".to_string()
        } else {
            format!("trajectory-{layout}.svg")
        };
        write_atomic(&dir.join(&file), svg.as_bytes())?;
        let caption = format!(
            "{}: the flight through held-out layout {} ({layout} layout; top-down, x forward to \
             the right, horizontal columns drawn light)",
            ctx.cell.label, ctx.seed
        );
        ev.figures.push((file, caption));
    }
    Ok(ev)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn flight(levels: usize, goal: bool, collision: bool, steps: usize) -> Flight {
        Flight {
            levels,
            goal,
            collision,
            steps,
            ret: 0.0,
        }
    }

    /// The metrics of hand-made flights, computed by hand.
    #[test]
    fn metrics_of_known_flights() {
        let f = [
            flight(4, true, false, 100),
            flight(2, false, true, 50),
            flight(0, false, false, 400),
            flight(3, false, true, 70),
        ];
        let m = layout_metrics(&f, 4, "shuffled_");
        assert_eq!(m["shuffled_level_1"], 0.75);
        assert_eq!(m["shuffled_level_2"], 0.75);
        assert_eq!(m["shuffled_level_3"], 0.5);
        assert_eq!(m["shuffled_level_4"], 0.25);
        assert_eq!(m["shuffled_goal"], 0.25);
        assert_eq!(m["shuffled_collision"], 0.5);
        assert_eq!(m["shuffled_timeout"], 0.25);
        assert_eq!(m["shuffled_steps"], 155.0);
        assert!(layout_metrics(&[], 4, "").is_empty());
        let e = eps_metrics(&f, 4);
        let keys: Vec<&str> = e.keys().map(String::as_str).collect();
        assert_eq!(
            keys,
            [
                "eps_collision",
                "eps_goal",
                "eps_level_1",
                "eps_steps",
                "eps_timeout"
            ]
        );
    }

    /// The ε-test's noise: a random action on about 5% of the steps (a binomial 95% band over
    /// 20 000 draws), deterministic, and the greedy action otherwise.
    #[test]
    fn eps_actions_are_five_percent_random() {
        let (mut changed, n) = (0, 20_000usize);
        for step in 0..n {
            let seed = 3_000_003 + (step % 100) as u64;
            let a = eps_action(seed, step / 100, 7);
            assert_eq!(a, eps_action(seed, step / 100, 7));
            if a != 7 {
                assert!(a < DISCRETE_ACTIONS);
                changed += 1;
            }
        }
        // Every random draw differs from the impossible greedy action 7.
        let rate = changed as f64 / n as f64;
        let sd = (EPS_TEST * (1.0 - EPS_TEST) / n as f64).sqrt();
        assert!((rate - EPS_TEST).abs() < 3.0 * sd, "rate {rate}");
    }

    /// Every claim names a metric and a cell; the quick envs are registered and reduce the
    /// corridor; the dynamic envs have a shuffled test layout.
    #[test]
    fn claims_envs_and_budgets() {
        let p = paper();
        // 13 rows of four level claims (4 static cells, the 3 truncated and the 2 n-step ones
        // beside the same thesis rows, 2 dynamic cells × 2 layouts) and a training time and
        // step count for each of the thesis's 6 cells.
        // And goal and level 1 of the 6 static value-learner cells against the policy kept
        // at the best evaluation.
        assert_eq!(p.claims.len(), 13 * 4 + 6 * 2 + 6 * 2);
        for c in p.claims.iter().filter(|c| c.metric.starts_with("best_")) {
            assert!(p.metrics.iter().any(|m| m.key == c.metric), "{}", c.metric);
        }
        for id in ["nstep-ddqn", "nstep-dqn"] {
            let c = p.cells.iter().find(|c| c.id == id).unwrap();
            assert_eq!(c.overrides["n_step"].as_integer(), Some(3), "{id}");
        }
        let names: Vec<&str> = crate::registry::envs().iter().map(|e| e.name).collect();
        for c in &p.cells {
            let q = quick_env(&c.env).unwrap();
            assert!(names.contains(&q), "{q}");
            assert_eq!(c.full.instances, 100);
            if !c.is_baseline() {
                assert_eq!((c.full.steps, c.full.eval_every), (50_000, 500));
            }
        }
        assert_eq!(
            shuffled_env("corridor-dynamic"),
            Some("corridor-dynamic-shuffled")
        );
        assert!(names.contains(&shuffled_env("corridor-dynamic-small").unwrap()));
        assert_eq!(shuffled_env("corridor-static"), None);
        let small = kestrel_corridor::corridor_config("corridor-static-small").unwrap();
        assert!(small.camera.width >= 36 && small.corridor.levels < 4);
        // The random baseline is deterministic and uses every action.
        let acts: Vec<usize> = (0..600).map(|s| random_action(7, s)).collect();
        assert_eq!(
            acts,
            (0..600).map(|s| random_action(7, s)).collect::<Vec<_>>()
        );
        for a in 0..DISCRETE_ACTIONS {
            assert!(acts.iter().filter(|&&x| x == a).count() > 60, "action {a}");
        }
    }

    fn baseline(id: &str, env: &str, n: usize) -> (Evaluation, String) {
        let mut cell = paper().cell(id).unwrap().clone();
        cell.env = env.into();
        let dir = tempfile::tempdir().unwrap();
        let mut ctx = EvalContext {
            cell: &cell,
            policy: None,
            dir: dir.path(),
            instances: n,
            seed: EVAL_SEED,
        };
        let ev = evaluate(&mut ctx).unwrap();
        let csv = std::fs::read_to_string(dir.path().join("eval-episodes.csv")).unwrap();
        (ev, csv)
    }

    /// The gap pilot, which knows the layout, passes every level of the small corridor; the
    /// random policy passes few; both write one CSV row per flight.
    #[test]
    fn baselines_on_the_small_corridor() {
        let n = 10;
        let (ev, csv) = baseline("gap-pilot", "corridor-static-small", n);
        assert_eq!(csv.lines().count(), n + 1);
        assert_eq!(ev.metrics["goal"], 1.0, "{:?}", ev.metrics);
        assert_eq!(ev.metrics["level_1"], 1.0);
        assert!(!ev.metrics.contains_key("level_3"), "two levels");
        let (ev, _) = baseline("random", "corridor-static-small", n);
        assert!(ev.metrics["goal"] <= 0.2, "{:?}", ev.metrics);
        let sum = ev.metrics["goal"] + ev.metrics["collision"] + ev.metrics["timeout"];
        assert!((sum - 1.0).abs() < 1e-12);
        // Deterministic.
        assert_eq!(baseline("random", "corridor-static-small", n).0, ev);
    }

    /// Cells on other envs, baselines the module does not know and missing policies are
    /// errors, not panics.
    #[test]
    fn bad_cells_are_refused() {
        let dir = tempfile::tempdir().unwrap();
        for (id, env, want) in [
            ("random", "cartpole", "cartpole"),
            ("ddqn", "corridor-dynamic-small", "trained discrete policy"),
            ("ppo", "corridor-static-continuous-small", "box actions"),
        ] {
            let mut cell = paper().cell(id).unwrap().clone();
            cell.env = env.into();
            let mut ctx = EvalContext {
                cell: &cell,
                policy: None,
                dir: dir.path(),
                instances: 1,
                seed: 0,
            };
            let e = evaluate(&mut ctx).unwrap_err().to_string();
            assert!(e.contains(want), "{id} on {env}: {e}");
        }
        let mut cell = paper().cell("random").unwrap().clone();
        cell.algo = "hover".into();
        cell.env = "corridor-static-small".into();
        let mut ctx = EvalContext {
            cell: &cell,
            policy: None,
            dir: dir.path(),
            instances: 1,
            seed: 0,
        };
        let e = evaluate(&mut ctx).unwrap_err().to_string();
        assert!(e.contains("hover") && e.contains("gap-pilot"), "{e}");
    }
}
