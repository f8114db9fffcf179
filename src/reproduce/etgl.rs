//! §2 `etgl`: DDPG, PPO, SAC, SD3, ETGL-DDPG and TD3 fly the seed quadcopter from (0, 0, 1)
//! to (0, 0, 10) with rotor-speed actions (docs/papers.md §2, Table 2 and Table 3).
//!
//! Cells: the six learners on `quad-target` with the paper's hyperparameters (400-300
//! networks, actor lr 1e-4, critic lr 1e-3, batch 64, OU σ 0.2 for DDPG, SD3 and ETGL); the
//! cascaded PID ([`kestrel_quad::baseline::PidAgent`], which reads the true state) as a
//! baseline evaluated without training; Table 3's ablation of ETGL-DDPG: fixed n = 5, fixed
//! n = 3, without the dual buffer, and n = 1; and, for the issue's "learning to fly in
//! seconds" (after RLtools), `hover`: TD3's `hover-r2` preset (ours) on
//! `quad-hover-crazyflie-linear-r2` (a linear distance cost, 50 Hz decisions), greedy success
//! and final distance over `instances` held-out random starts. Its wall time
//! to 95% success is measured by `examples/hover_in_seconds.rs`, not by the cell.
//!
//! Our interfaces to the same task (ours, `-ours`, `-linear`, `-hover`, `-explore` cells): the
//! paper's learners and hyperparameters with rotor speeds around hover, the body rates
//! observed, a linear distance term, and exploring starts ([`EXPLORE_ENV`]); `td3-explore`
//! sets TD3 beside ETGL-DDPG there, and `etgl-cdq-explore` ETGL-DDPG with TD3's clipped
//! double-Q target alone (`ddpg.clipped_double_q`): the tests of the single critic's
//! overestimation measured in `docs/results/etgl.md`. Whatever a cell trains from, it is evaluated from the paper's start
//! and the held-out starts around it ([`QuadTargetConfig::paper_start`]); for the `-explore`
//! cells the training success counts episodes from the whole start box.
//!
//! ## Metrics
//!
//! From the training episodes in each run's `progress.csv` (the paper's learning curves are
//! over episodes):
//!
//! - **final success**: the env's success flag (no crash, and `‖p − p*‖ < 0.5` m at every
//!   physics step of the last 3 s; ours, the paper does not define success) over the last
//!   [`WINDOW`] training episodes. This is the paper's "final success rate";
//! - **convergence episode** (Table 3): the first episode `E` (counted from 1) such that the
//!   rolling-[`WINDOW`] success rate is at least [`CONVERGED`] at `E` and at every later
//!   episode of the run. A run that never gets there has no value, and the `converged` row says
//!   how many runs did;
//! - the first success, and the episodes the step budget reached.
//!
//! From the greedy policy after training:
//!
//! - **the paper's start** (deterministic, (0, 0, 1) at rest): success, the tracking RMSE over
//!   the last 3 s and over the whole episode. The paper does not say over which window its RMSE
//!   is taken, so both are given; the PID's pair (0.001 m and 2.78 m) shows how far apart they
//!   are on this task: the whole-episode RMSE is dominated by the 9 m climb;
//! - **held-out starts**: `instances` episodes with the start perturbed by ±0.5 m per axis and
//!   ±10° in roll, pitch and yaw (reset seeds from [`EVAL_SEED`], used by no training run and
//!   no tuning): success, both RMSEs, and the share of flights that last the whole 15 s
//!   without a crash (what a learner that flies but misses the target still achieves).
//!
//! Figures: the greedy flight from the paper's start as xz, yz and xy projections
//! (`trajectory.svg`/`.png`, and its positions in `trajectory.csv`), for the cell's median
//! seed by last-3-s RMSE; bars of both RMSEs over the cells; the curves of the return and the
//! success rate over training episodes (mean ± 1σ over seeds, as the paper draws them).
//!
//! Seeds: training runs use seeds 2000, 2001, ...; the evaluation starts come from
//! [`EVAL_SEED`]. No preset of these cells was tuned on this task: they are the paper's values.

use std::collections::BTreeMap;
use std::fmt::Write as _;

use kestrel_core::Env;
use kestrel_core::harness::EpisodeRecord;
use kestrel_quad::baseline::PidAgent;
use kestrel_quad::target::{CRASHED, EPISODE_RMSE, TRACKING_RMSE};
use kestrel_quad::{CrazyflieHoverEnv, HoverConfig, QuadTargetConfig, QuadTargetEnv};

use super::episodes::{self, EpisodeCurve, EpisodeQuantity};
use super::{Budget, Cell, Claim, EvalContext, Evaluation, Metric, Paper, Unit};
use crate::error::{BoxError, Error, write_atomic};

/// Root seed of the held-out evaluation starts.
pub const EVAL_SEED: u64 = 2_000_017;

/// Env steps of a full run. Early episodes crash within 15 steps, so this covers some
/// thousands of episodes while the agents crash, and about 300 if they fly the whole 500
/// steps; the paper trains 3000 episodes (see [`Paper::full_note`]).
pub const FULL_STEPS: u64 = 150_000;

/// Env steps of a quick run.
pub const QUICK_STEPS: u64 = 20_000;

/// Env steps of SD3's quick run (see [`paper`]).
pub const SD3_QUICK_STEPS: u64 = 3_000;

/// The rolling window of the success rate and of the convergence episode.
pub const WINDOW: usize = 50;

/// The rolling success rate a run must keep from its convergence episode on.
pub const CONVERGED: f64 = 0.9;

/// Half-width of the held-out start position perturbation per axis (m).
pub const EVAL_POSITION_NOISE: f64 = 0.5;

/// Half-width of the held-out start attitude perturbation (rad): 10°.
pub const EVAL_ATTITUDE_NOISE: f64 = 10.0 * std::f64::consts::PI / 180.0;

const ENV: &str = "quad-target";

/// The env of the `hover` cell (`HoverConfig::linear_r2`).
const HOVER_ENV: &str = "quad-hover-crazyflie-linear-r2";

/// Env steps of the `hover` cell's full run (`examples/hover_in_seconds.rs`' budget).
pub const HOVER_FULL_STEPS: u64 = 200_000;

/// Env steps of the `hover` cell's quick run.
pub const HOVER_QUICK_STEPS: u64 = 30_000;

fn cell(id: &str, label: &str, algo: &str, preset: &str) -> Cell {
    let baseline = algo == "pid";
    let budget = |steps: u64, instances: usize| Budget {
        steps: if baseline { 0 } else { steps },
        eval_every: if baseline { 0 } else { steps / 15 },
        eval_episodes: 1,
        checkpoint_every: if baseline { 0 } else { steps / 3 },
        instances,
    };
    Cell {
        id: id.into(),
        label: label.into(),
        env: ENV.into(),
        algo: algo.into(),
        preset: preset.into(),
        quick: budget(QUICK_STEPS, 20),
        full: budget(FULL_STEPS, 100),
        overrides: BTreeMap::new(),
    }
}

/// The env of the `-ours` cells: the paper's task and reward with rotor speeds around hover
/// and the body rates observed ([`QuadTargetConfig::named`]).
pub const OURS_ENV: &str = "quad-target-hover-rates";

/// [`OURS_ENV`] with `−0.05·d` added to the paper's reward: a slope where eq. 30 is flat
/// near the target (0.0017 per metre at 0.5 m, see `docs/results/etgl.md`).
pub const LINEAR_ENV: &str = "quad-target-hover-rates-linear";

/// [`LINEAR_ENV`] trained from exploring starts in a box around the climb
/// ([`QuadTargetConfig::exploring_starts`]); every evaluation still starts where the paper's
/// does. On the tuning seed it is the interface on which TD3's critic ranks the positions as
/// the reward does (`examples/quad_critic_probe.rs`, `docs/results/etgl.md`).
pub const EXPLORE_ENV: &str = "quad-target-hover-rates-explore-linear";

/// [`EXPLORE_ENV`] with four times the linear weight (0.2 per metre) and each action held for
/// 2 physics steps (50 Hz decisions): the best of a tuning sweep of the weight and the
/// decision rate with TD3's small `hover-r2` preset on seed 200 (docs/results/etgl.md).
pub const PULL_ENV: &str = "quad-target-hover-rates-explore-linear4x-r2";

/// A cell of the paper's learner and hyperparameters on one of our interfaces to the same
/// task (`env`): the diagnosis of `docs/results/etgl.md` (the paper's rotor-speed range lets
/// the actor switch the rotors off; eq. 29 shows the body rates only as 10 ms differences).
fn ours(id: &str, learner: &str, algo: &str, preset: &str, env: &str) -> Cell {
    let what = match env {
        OURS_ENV => "rotors around hover + body rates",
        LINEAR_ENV => "rotors around hover + body rates + linear distance term",
        EXPLORE_ENV => "rotors around hover + body rates + linear term, exploring starts",
        PULL_ENV => {
            "rotors around hover + body rates + 4× linear term, exploring starts, 50 Hz decisions"
        }
        _ => "rotors around hover",
    };
    let mut c = cell(id, &format!("{learner}, {what} (ours)"), algo, preset);
    c.env = env.into();
    c
}

/// ETGL-DDPG with a fixed-horizon n-step target (Table 3's "fixed n" rows): the standard
/// n-step return of the literature, which leaves out the rows without n stored successors
/// (see [`kestrel_ac::etgl`]'s module docs for how this differs from the longest n-step
/// target on this time-limited task).
fn fixed_n(n: i64) -> Cell {
    let mut c = cell(
        &format!("ablation-fixed{n}"),
        &format!("ETGL-DDPG, fixed n = {n}"),
        "etgl",
        "default",
    );
    let mut inner = toml::Table::new();
    inner.insert("n".into(), toml::Value::Integer(n));
    let mut fixed = toml::Table::new();
    fixed.insert("Fixed".into(), toml::Value::Table(inner));
    c.overrides
        .insert("n_step".into(), toml::Value::Table(fixed));
    c
}

/// The paper's registry entry.
pub fn paper() -> Paper {
    let cells = vec![
        cell("ddpg", "DDPG", "ddpg", "etgl-paper"),
        cell("ppo", "PPO", "ppo", "etgl-paper"),
        cell("sac", "SAC", "sac", "etgl-paper"),
        {
            // SD3's softmax target runs the two target critics of both pairs on K = 50
            // perturbed actions per row: about 20× DDPG's gradient step (`grad_step/sd3` in
            // benches/etgl_latency.rs). Its quick run is cut to keep `--quick` in minutes.
            let mut c = cell("sd3", "SD3", "sd3", "etgl-paper");
            c.quick.steps = SD3_QUICK_STEPS;
            c.quick.eval_every = SD3_QUICK_STEPS / 3;
            c.quick.checkpoint_every = SD3_QUICK_STEPS;
            c
        },
        cell("etgl", "ETGL-DDPG", "etgl", "default"),
        cell("td3", "TD3 (extra row)", "td3", "etgl-paper"),
        ours("etgl-ours", "ETGL-DDPG", "etgl", "default", OURS_ENV),
        ours("ddpg-ours", "DDPG", "ddpg", "etgl-paper", OURS_ENV),
        ours("etgl-linear", "ETGL-DDPG", "etgl", "default", LINEAR_ENV),
        ours("etgl-explore", "ETGL-DDPG", "etgl", "default", EXPLORE_ENV),
        ours("td3-explore", "TD3", "td3", "etgl-paper", EXPLORE_ENV),
        ours(
            "td3-small-r2",
            "TD3 `hover-r2` (64-64)",
            "td3",
            "hover-r2",
            PULL_ENV,
        ),
        {
            // ETGL-DDPG with TD3's clipped double-Q target and nothing else of TD3: the
            // single critic's overestimation (docs/results/etgl.md) answered in ETGL itself.
            let mut c = ours(
                "etgl-cdq-explore",
                "ETGL-DDPG + clipped double Q",
                "etgl",
                "default",
                EXPLORE_ENV,
            );
            c.overrides
                .insert("ddpg.clipped_double_q".into(), toml::Value::Boolean(true));
            c
        },
        ours(
            "etgl-hover",
            "ETGL-DDPG",
            "etgl",
            "default",
            "quad-target-hover",
        ),
        cell("pid", "cascaded PID (true state)", "pid", "none"),
        fixed_n(5),
        fixed_n(3),
        cell(
            "ablation-no-dual",
            "ETGL-DDPG without the dual buffer",
            "etgl",
            "without-dual-buffer",
        ),
        cell("ablation-n1", "ETGL-DDPG, n = 1", "etgl", "one-step"),
        {
            // "Learning to fly in seconds" (RLtools): TD3's `hover-r2` preset on the Crazyflie
            // task with the linear distance cost and 50 Hz decisions; its wall time to 95% is
            // measured by `examples/hover_in_seconds.rs`.
            let mut c = cell(
                "hover",
                "Crazyflie hover, TD3 `hover-r2` at 50 Hz (ours)",
                "td3",
                "hover-r2",
            );
            c.env = HOVER_ENV.into();
            c.quick.steps = HOVER_QUICK_STEPS;
            c.quick.eval_every = HOVER_QUICK_STEPS / 10;
            c.quick.checkpoint_every = HOVER_QUICK_STEPS;
            c.full.steps = HOVER_FULL_STEPS;
            c.full.eval_every = HOVER_FULL_STEPS / 20;
            c.full.checkpoint_every = HOVER_FULL_STEPS / 2;
            c
        },
    ];
    let m = |key, label, unit, higher_is_better| Metric {
        key,
        label,
        unit,
        higher_is_better,
    };
    let claim = |cell, metric, value, source, what| Claim {
        cell,
        metric,
        value,
        source,
        what,
    };
    // Table 2 gives one RMSE without its window: it is set beside both of ours.
    let t2 = "Table 2";
    let t2w = "Table 2 (window not stated)";
    let t3 = "Table 3";
    let claims = vec![
        claim("ddpg", "final_success", 0.0, t2, "DDPG, success"),
        claim(
            "ddpg",
            "rmse_last3s",
            1.138,
            t2w,
            "DDPG, RMSE vs ours over the last 3 s",
        ),
        claim(
            "ddpg",
            "rmse_episode",
            1.138,
            t2w,
            "DDPG, RMSE vs ours over the episode",
        ),
        claim("ppo", "final_success", 0.405, t2, "PPO, success"),
        claim(
            "ppo",
            "rmse_last3s",
            0.556,
            t2w,
            "PPO, RMSE vs ours over the last 3 s",
        ),
        claim(
            "ppo",
            "rmse_episode",
            0.556,
            t2w,
            "PPO, RMSE vs ours over the episode",
        ),
        claim("sac", "final_success", 0.652, t2, "SAC, success"),
        claim(
            "sac",
            "rmse_last3s",
            0.493,
            t2w,
            "SAC, RMSE vs ours over the last 3 s",
        ),
        claim(
            "sac",
            "rmse_episode",
            0.493,
            t2w,
            "SAC, RMSE vs ours over the episode",
        ),
        claim("sd3", "final_success", 0.823, t2, "SD3, success"),
        claim(
            "sd3",
            "rmse_last3s",
            0.341,
            t2w,
            "SD3, RMSE vs ours over the last 3 s",
        ),
        claim(
            "sd3",
            "rmse_episode",
            0.341,
            t2w,
            "SD3, RMSE vs ours over the episode",
        ),
        claim("etgl", "final_success", 0.984, t2, "ETGL-DDPG, success"),
        claim(
            "etgl",
            "rmse_last3s",
            0.206,
            t2w,
            "ETGL-DDPG, RMSE vs ours over the last 3 s",
        ),
        claim(
            "etgl",
            "rmse_episode",
            0.206,
            t2w,
            "ETGL-DDPG, RMSE vs ours over the episode",
        ),
        claim(
            "etgl",
            "converged_episode",
            380.0,
            t3,
            "full ETGL-DDPG, convergence",
        ),
        // The same rows against the paper's learners on our interface.
        claim(
            "etgl-ours",
            "final_success",
            0.984,
            t2,
            "ETGL-DDPG, success, against our interface",
        ),
        claim(
            "etgl-ours",
            "rmse_last3s",
            0.206,
            t2w,
            "ETGL-DDPG, RMSE vs our interface's last 3 s",
        ),
        claim(
            "etgl-ours",
            "converged_episode",
            380.0,
            t3,
            "ETGL-DDPG, convergence, against our interface",
        ),
        claim(
            "etgl-linear",
            "final_success",
            0.984,
            t2,
            "ETGL-DDPG, success, against our interface with a linear distance term",
        ),
        claim(
            "etgl-linear",
            "rmse_last3s",
            0.206,
            t2w,
            "ETGL-DDPG, RMSE vs our interface (+ linear term)'s last 3 s",
        ),
        claim(
            "ddpg-ours",
            "final_success",
            0.0,
            t2,
            "DDPG, success, against our interface",
        ),
        claim(
            "ddpg-ours",
            "rmse_last3s",
            1.138,
            t2w,
            "DDPG, RMSE vs our interface's last 3 s",
        ),
        // Trained from exploring starts: their training episodes start anywhere in the box,
        // so the success beside the paper's is that of the held-out starts near its start.
        claim(
            "etgl-explore",
            "eval_success",
            0.984,
            t2,
            "ETGL-DDPG, success, against exploring starts (held-out starts)",
        ),
        claim(
            "etgl-explore",
            "rmse_last3s",
            0.206,
            t2w,
            "ETGL-DDPG, RMSE vs exploring starts' last 3 s",
        ),
        claim(
            "etgl-cdq-explore",
            "eval_success",
            0.984,
            t2,
            "ETGL-DDPG, success, against ETGL + clipped double Q from exploring starts",
        ),
        claim(
            "etgl-cdq-explore",
            "rmse_last3s",
            0.206,
            t2w,
            "ETGL-DDPG, RMSE vs ETGL + clipped double Q from exploring starts, last 3 s",
        ),
        claim(
            "td3-explore",
            "eval_success",
            0.984,
            t2,
            "ETGL-DDPG's success against TD3 from exploring starts (held-out starts)",
        ),
        claim(
            "td3-explore",
            "rmse_last3s",
            0.206,
            t2w,
            "ETGL-DDPG's RMSE against TD3 from exploring starts, last 3 s",
        ),
        claim(
            "td3-small-r2",
            "eval_success",
            0.984,
            t2,
            "ETGL-DDPG's success against small TD3 at 50 Hz with the 4× linear term (held-out starts)",
        ),
        claim(
            "td3-small-r2",
            "rmse_last3s",
            0.206,
            t2w,
            "ETGL-DDPG's RMSE against small TD3 at 50 Hz with the 4× linear term, last 3 s",
        ),
        claim(
            "ablation-fixed5",
            "final_success",
            0.926,
            t3,
            "fixed n = 5, success",
        ),
        claim(
            "ablation-fixed5",
            "converged_episode",
            440.0,
            t3,
            "fixed n = 5, convergence",
        ),
        claim(
            "ablation-fixed3",
            "final_success",
            0.863,
            t3,
            "fixed n = 3, success",
        ),
        claim(
            "ablation-fixed3",
            "converged_episode",
            510.0,
            t3,
            "fixed n = 3, convergence",
        ),
        claim(
            "ablation-no-dual",
            "final_success",
            0.891,
            t3,
            "w/o dual buffer, success",
        ),
        claim(
            "ablation-no-dual",
            "converged_episode",
            520.0,
            t3,
            "w/o dual buffer, convergence",
        ),
        claim("ablation-n1", "final_success", 0.815, t3, "n = 1, success"),
        claim(
            "ablation-n1",
            "converged_episode",
            640.0,
            t3,
            "n = 1, convergence",
        ),
    ];
    Paper {
        id: "etgl",
        section: 2,
        title: "DDPG, PPO, SAC, SD3, ETGL-DDPG and TD3 fly a quadcopter to a target",
        cells,
        first_seed: 2000,
        quick_seeds: 1,
        full_seeds: 5,
        eval_seed: EVAL_SEED,
        metrics: vec![
            m(
                "final_success",
                "success, last 50 episodes",
                Unit::Percent,
                true,
            ),
            m(
                "converged_episode",
                "convergence episode",
                Unit::Steps,
                false,
            ),
            m("converged", "runs converged", Unit::Percent, true),
            m(
                "first_success",
                "first success (episode)",
                Unit::Steps,
                false,
            ),
            m("episodes", "training episodes", Unit::Steps, true),
            m(
                "success",
                "greedy success, paper start",
                Unit::Percent,
                true,
            ),
            m(
                "rmse_last3s",
                "RMSE, last 3 s, paper start",
                Unit::Metres,
                false,
            ),
            m(
                "rmse_episode",
                "RMSE, whole episode, paper start",
                Unit::Metres,
                false,
            ),
            m(
                "eval_success",
                "greedy success, held-out starts",
                Unit::Percent,
                true,
            ),
            m(
                "eval_no_crash",
                "flown the whole 15 s, held-out starts",
                Unit::Percent,
                true,
            ),
            m(
                "eval_rmse_last3s",
                "RMSE, last 3 s, held-out starts",
                Unit::Metres,
                false,
            ),
            m(
                "eval_rmse_episode",
                "RMSE, whole episode, held-out starts",
                Unit::Metres,
                false,
            ),
            m(
                "hover_distance",
                "final distance to the set point (hover)",
                Unit::Metres,
                false,
            ),
            m(
                "flight_seconds",
                "greedy flight time, paper start",
                Unit::Seconds,
                true,
            ),
        ],
        claims,
        quick_note: "20 000 env steps per run (SD3: 3000, its gradient step is about 20 times \
            DDPG's), 1 seed, 20 held-out starts. What it shows: that every cell runs and that the metrics, curves and pictures are computed. On this \
            budget the learners still crash every episode (the paper's first successes come \
            after hundreds of episodes).",
        full_note: "150 000 env steps per run, 5 seeds, 100 held-out starts. The paper trains \
            3000 episodes of up to 500 steps (up to 1.5 M steps) per run; a full protocol for \
            the 10 trained cells would take over 20 core-hours here (about 800 env steps per \
            second with 400-300 networks on a quiet core; SD3 about 20 times slower), against \
            the issue's budget of 8. The \
            step budget covers the paper's convergence points in episodes only if the early \
            episodes are short (a crash within 15 steps is the rule before an agent learns to \
            fly): the `training episodes` row gives the count each run reached.",
        curve: "return",
        episode_curves: vec![
            EpisodeCurve {
                key: "return-rolling50",
                label: "episode return, last 50 episodes",
                quantity: EpisodeQuantity::Return,
                window: WINDOW,
            },
            EpisodeCurve {
                key: "success-rolling50",
                label: "success rate, last 50 episodes",
                quantity: EpisodeQuantity::Success,
                window: WINDOW,
            },
        ],
        figure_seed: Some("rmse_last3s"),
        bars: vec![super::BarChart {
            key: "rmse-bars",
            title: "Tracking RMSE from the paper's start (mean and 95% CI over seeds)",
            y_label: "RMSE (m)",
            metrics: vec!["rmse_last3s", "rmse_episode"],
        }],
        evaluate,
    }
}

/// The first episode (from 1) from which the rolling-`window` success rate stays at or above
/// `threshold` to the end of `eps`; `None` if the last window is below it. Windows are full
/// (`window` episodes) except at the start, where a run that succeeds from its first
/// episode on converges at episode 1.
pub fn convergence_episode(eps: &[EpisodeRecord], window: usize, threshold: f64) -> Option<usize> {
    let rates = episodes::rolling(eps, EpisodeQuantity::Success, window);
    let mut first = None;
    for (i, r) in rates.iter().enumerate().rev() {
        if r.is_some_and(|r| r >= threshold) {
            first = Some(i + 1);
        } else {
            break;
        }
    }
    first
}

/// The metrics of the training episodes: final success, convergence, first success.
pub fn training_metrics(eps: &[EpisodeRecord], m: &mut BTreeMap<String, f64>) {
    m.insert("episodes".into(), eps.len() as f64);
    if let Some(i) = eps.iter().position(|e| e.success == Some(true)) {
        m.insert("first_success".into(), (i + 1) as f64);
    }
    let tail = &eps[eps.len().saturating_sub(WINDOW)..];
    if let Some(v) = episodes::window_value(tail, EpisodeQuantity::Success) {
        m.insert("final_success".into(), v);
    }
    let conv = convergence_episode(eps, WINDOW, CONVERGED);
    m.insert("converged".into(), f64::from(u8::from(conv.is_some())));
    if let Some(e) = conv {
        m.insert("converged_episode".into(), e as f64);
    }
}

/// One greedy episode: its outcome and the positions after each agent step.
struct Flight {
    success: bool,
    crashed: bool,
    rmse_last3s: f64,
    rmse_episode: f64,
    steps: usize,
    path: Vec<[f64; 3]>,
}

/// A pilot: the action from the env (the PID reads its true state) and the observation.
type Pilot<'a> = dyn FnMut(&QuadTargetEnv, &[f32]) -> Result<Vec<f32>, BoxError> + 'a;

/// The cascaded PID as a pilot: it reads the true state and clears its integrators at
/// every episode start.
fn pid_pilot(env: &QuadTargetEnv) -> Result<Box<Pilot<'static>>, kestrel_quad::QuadError> {
    let mut pid = PidAgent::new(&env.config().params, env.agent_dt())?;
    Ok(Box::new(move |env: &QuadTargetEnv, _: &[f32]| {
        if env.episode_steps() == 0 {
            pid.reset();
        }
        Ok(pid.act(env.state(), &env.target()))
    }))
}

fn fly(env: &mut QuadTargetEnv, seed: u64, act: &mut Pilot<'_>) -> Result<Flight, BoxError> {
    let (mut obs, _) = env.reset(Some(seed))?;
    let p = |env: &QuadTargetEnv| {
        let p = env.state().position;
        [p.x, p.y, p.z]
    };
    let mut path = vec![p(env)];
    loop {
        let a = act(env, &obs)?;
        let st = env.step(&a)?;
        path.push(p(env));
        if st.done() {
            let get = |k| st.info.get(k).unwrap_or(f64::NAN);
            return Ok(Flight {
                success: st.info.success() == Some(true),
                crashed: st.info.flag(CRASHED) == Some(true),
                rmse_last3s: get(TRACKING_RMSE),
                rmse_episode: get(EPISODE_RMSE),
                steps: path.len() - 1,
                path,
            });
        }
        obs = st.obs;
    }
}

/// `trajectory.csv`: the agent-step positions of `flight`.
fn trajectory_csv(flight: &Flight, dt: f64) -> String {
    let mut s = String::from("t,x,y,z\n");
    for (k, p) in flight.path.iter().enumerate() {
        let _ = writeln!(s, "{},{},{},{}", k as f64 * dt, p[0], p[1], p[2]);
    }
    s
}

/// The `hover` cell: greedy flights from `instances` held-out random starts of the
/// Crazyflie task (reset seeds from [`EVAL_SEED`]).
fn evaluate_hover(ctx: &mut EvalContext<'_>) -> Result<Evaluation, Error> {
    let dir = ctx.dir;
    let mut ev = Evaluation::default();
    let policy = ctx
        .policy
        .as_deref_mut()
        .ok_or_else(|| Error::run(dir, "the hover cell is a trained actor"))?;
    let mut env =
        CrazyflieHoverEnv::new(HoverConfig::linear_r2()).map_err(|e| Error::run(dir, e))?;
    let mut csv = String::from("instance,seed,success,final_distance,steps\n");
    let (mut ok, mut dist) = (0usize, Vec::new());
    for k in 0..ctx.instances {
        let seed = ctx.seed + k as u64;
        let (mut obs, _) = env.reset(Some(seed)).map_err(|e| Error::run(dir, e))?;
        let mut steps = 0usize;
        loop {
            let a = policy.continuous(&obs).map_err(|e| Error::run(dir, e))?;
            let st = env.step(&a).map_err(|e| Error::run(dir, e))?;
            steps += 1;
            if st.done() {
                let success = st.info.success() == Some(true);
                let d = (env.state().position - env.target()).norm();
                let _ = writeln!(csv, "{k},{seed},{},{d},{steps}", u8::from(success));
                ok += usize::from(success);
                dist.push(d);
                break;
            }
            obs = st.obs;
        }
    }
    write_atomic(&dir.join("eval-starts.csv"), csv.as_bytes())?;
    if ctx.instances > 0 {
        ev.metrics
            .insert("eval_success".into(), ok as f64 / ctx.instances as f64);
        ev.metrics
            .insert("hover_distance".into(), kestrel_core::stats::mean(&dist));
    }
    Ok(ev)
}

fn evaluate(ctx: &mut EvalContext<'_>) -> Result<Evaluation, Error> {
    if ctx.cell.env == HOVER_ENV {
        return evaluate_hover(ctx);
    }
    let dir = ctx.dir;
    let mut ev = Evaluation::default();
    let eps = episodes::training_log(dir)?;
    if !ctx.cell.is_baseline() {
        training_metrics(&eps, &mut ev.metrics);
    }
    // Every cell is tested from the paper's start, whatever start distribution it trained on.
    let task = QuadTargetConfig::named(&ctx.cell.env)
        .ok_or_else(|| Error::run(dir, format!("`{}` is no quad-target variant", ctx.cell.env)))?
        .paper_start();
    let paper_env = QuadTargetEnv::new(task).map_err(|e| Error::run(dir, e))?;
    let mut noisy = task;
    noisy.start_position_noise = EVAL_POSITION_NOISE;
    noisy.start_attitude_noise = EVAL_ATTITUDE_NOISE;
    let held_out = QuadTargetEnv::new(noisy).map_err(|e| Error::run(dir, e))?;
    let dt = paper_env.agent_dt();
    let mut policy = ctx.policy.take();
    let mut act: Box<Pilot<'_>> = match (ctx.cell.algo.as_str(), policy.as_deref_mut()) {
        ("pid", _) => pid_pilot(&paper_env).map_err(|e| Error::run(dir, e))?,
        (_, Some(p)) => Box::new(move |_: &QuadTargetEnv, o: &[f32]| p.continuous(o)),
        (algo, None) => {
            return Err(Error::run(
                dir,
                format!("`{algo}` is neither a trained actor nor the `pid` baseline"),
            ));
        }
    };

    // The paper's start: one deterministic flight, drawn.
    let mut env = paper_env;
    let f = fly(&mut env, ctx.seed, &mut *act).map_err(|e| Error::run(dir, e))?;
    ev.metrics
        .insert("success".into(), f64::from(u8::from(f.success)));
    ev.metrics.insert("rmse_last3s".into(), f.rmse_last3s);
    ev.metrics.insert("rmse_episode".into(), f.rmse_episode);
    ev.metrics
        .insert("flight_seconds".into(), f.steps as f64 * dt);
    write_atomic(
        &dir.join("trajectory.csv"),
        trajectory_csv(&f, dt).as_bytes(),
    )?;
    let caption = format!(
        "{}: greedy flight from the paper's start (0, 0, 1) to the target (0, 0, 10), as xz, yz \
         and xy projections; {} after {:.2} s, RMSE {:.3} m over the last 3 s, {:.3} m over the \
         episode",
        ctx.cell.label,
        if f.success { "success" } else { "no success" },
        f.steps as f64 * dt,
        f.rmse_last3s,
        f.rmse_episode
    );
    crate::plot::projections(
        &dir.join("trajectory"),
        &caption_title(ctx.cell),
        &[(ctx.cell.label.clone(), f.path.clone())],
        [0.0, 0.0, 10.0],
    )?;
    ev.figures.push(("trajectory.svg".into(), caption));

    // Held-out starts.
    let mut env = held_out;
    let mut csv = String::from("instance,seed,success,rmse_last3s,rmse_episode,steps,crashed\n");
    let (mut ok, mut up, mut r3, mut re) = (0usize, 0usize, Vec::new(), Vec::new());
    for k in 0..ctx.instances {
        let seed = ctx.seed + 1 + k as u64;
        let f = fly(&mut env, seed, &mut *act).map_err(|e| Error::run(dir, e))?;
        let _ = writeln!(
            csv,
            "{k},{seed},{},{},{},{},{}",
            u8::from(f.success),
            f.rmse_last3s,
            f.rmse_episode,
            f.steps,
            u8::from(f.crashed)
        );
        ok += usize::from(f.success);
        up += usize::from(!f.crashed);
        r3.push(f.rmse_last3s);
        re.push(f.rmse_episode);
    }
    drop(act);
    ctx.policy = policy;
    write_atomic(&dir.join("eval-starts.csv"), csv.as_bytes())?;
    if ctx.instances > 0 {
        ev.metrics
            .insert("eval_success".into(), ok as f64 / ctx.instances as f64);
        ev.metrics
            .insert("eval_no_crash".into(), up as f64 / ctx.instances as f64);
        ev.metrics
            .insert("eval_rmse_last3s".into(), kestrel_core::stats::mean(&r3));
        ev.metrics
            .insert("eval_rmse_episode".into(), kestrel_core::stats::mean(&re));
    }
    Ok(ev)
}

fn caption_title(cell: &Cell) -> String {
    format!("{}: greedy flight from (0, 0, 1)", cell.label)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ep(i: u64, success: bool) -> EpisodeRecord {
        EpisodeRecord::new(i, i, 0.0, 10, Some(success), 0.0)
    }

    /// Every quad-target cell names a variant the evaluation can rebuild, and the registry's
    /// env of that name is the same task (the same observation and first reward).
    #[test]
    fn every_target_cell_env_is_a_named_variant() {
        let p = paper();
        let mut seen = 0;
        for c in p.cells.iter().filter(|c| c.env != HOVER_ENV) {
            let config = QuadTargetConfig::named(&c.env)
                .unwrap_or_else(|| panic!("{}: `{}` has no config", c.id, c.env));
            let mut direct = QuadTargetEnv::new(config).unwrap();
            let crate::registry::AnyEnv::Continuous(mut reg) =
                crate::registry::make_env(&c.env).unwrap()
            else {
                panic!("{} is not continuous", c.env);
            };
            let (a, _) = direct.reset(Some(3)).unwrap();
            let (b, _) = reg.reset(Some(3)).unwrap();
            assert_eq!(a, b, "{}", c.env);
            let act = vec![0.1f32, -0.2, 0.3, 0.0];
            assert_eq!(
                direct.step(&act).unwrap().reward,
                reg.step(&act).unwrap().reward
            );
            seen += usize::from(c.env != ENV);
        }
        assert_eq!(
            seen, 8,
            "the etgl-ours, ddpg-ours, etgl-linear, etgl-explore, etgl-cdq-explore, td3-explore, \
             td3-small-r2 and etgl-hover cells"
        );
        assert!(QuadTargetConfig::named("quad-target-nope").is_none());
    }

    /// The convergence episode of hand-made logs, found by hand.
    #[test]
    fn convergence_episode_of_known_logs() {
        // 100 failures, then 100 successes: the window ending at episode 100 + k holds k
        // successes of 50 for k ≤ 50, so it first reaches 90% at k = 45 (episode 145).
        let eps: Vec<EpisodeRecord> = (0..200).map(|i| ep(i, i >= 100)).collect();
        assert_eq!(convergence_episode(&eps, 50, 0.9), Some(145));
        // One failure at episode 180 (0-based 179) dips no window below 49/50: same answer.
        let mut dip = eps.clone();
        dip[179].success = Some(false);
        assert_eq!(convergence_episode(&dip, 50, 0.9), Some(145));
        // Six failures in a row at the end: the last window holds 44/50 < 90%.
        let mut late = eps.clone();
        for e in &mut late[194..] {
            e.success = Some(false);
        }
        assert_eq!(convergence_episode(&late, 50, 0.9), None);
        // A rate that reaches 90% and falls back counts from where it stays: successes in
        // 100..150, failures 150..170, successes after. The windows ending at 150..=169 lose
        // one success each, and 90% is regained once 45 of the last 50 succeed again, at
        // episode 170 + 45 = 215.
        let back: Vec<EpisodeRecord> = (0..300)
            .map(|i| ep(i, (100..150).contains(&i) || i >= 170))
            .collect();
        assert_eq!(convergence_episode(&back, 50, 0.9), Some(215));
        // Success from the first episode: converged at episode 1.
        let all: Vec<EpisodeRecord> = (0..10).map(|i| ep(i, true)).collect();
        assert_eq!(convergence_episode(&all, 50, 0.9), Some(1));
        assert_eq!(convergence_episode(&[], 50, 0.9), None);
    }

    /// The training metrics of a known log.
    #[test]
    fn training_metrics_of_a_known_log() {
        let eps: Vec<EpisodeRecord> = (0..200).map(|i| ep(i, i >= 100)).collect();
        let mut m = BTreeMap::new();
        training_metrics(&eps, &mut m);
        assert_eq!(m["first_success"], 101.0);
        assert_eq!(m["final_success"], 1.0);
        assert_eq!(m["converged"], 1.0);
        assert_eq!(m["converged_episode"], 145.0);
        assert_eq!(m["episodes"], 200.0);
        let mut none = BTreeMap::new();
        training_metrics(&eps[..100], &mut none);
        assert_eq!(none["converged"], 0.0);
        assert_eq!(none["final_success"], 0.0);
        assert!(!none.contains_key("first_success"));
    }

    /// The PID pilot flies the paper's start and the held-out starts as the quad crate's
    /// baseline table says (100% success, 0.001 m last-3-s RMSE, 2.78 m over the episode),
    /// and the flight's positions climb to the target.
    #[test]
    fn the_pid_pilot_reproduces_the_baseline_table() {
        let mut env = QuadTargetEnv::paper();
        let mut act = pid_pilot(&env).unwrap();
        let f = fly(&mut env, 0, &mut *act).unwrap();
        assert!(f.success);
        assert_eq!(f.steps, 500);
        assert!(f.rmse_last3s < 0.002, "{}", f.rmse_last3s);
        assert!((f.rmse_episode - 2.78).abs() < 0.01, "{}", f.rmse_episode);
        assert_eq!(f.path[0], [0.0, 0.0, 1.0]);
        let last = f.path[f.path.len() - 1];
        assert!((last[2] - 10.0).abs() < 0.01, "{last:?}");
        let csv = trajectory_csv(&f, env.agent_dt());
        assert_eq!(csv.lines().count(), 502, "a header and 501 positions");
    }

    /// The fixed-n cells override the preset's `n_step` table with the fixed rule.
    #[test]
    fn fixed_n_cells_name_the_fixed_rule() {
        let c = fixed_n(3);
        assert_eq!(c.id, "ablation-fixed3");
        let t = c.overrides["n_step"].as_table().unwrap();
        assert_eq!(t["Fixed"]["n"].as_integer(), Some(3));
    }
}
