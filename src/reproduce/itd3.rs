//! §1 `itd3`: I-TD3 against TD3 and DDPG in the narrow obstacle channel (docs/papers.md §1).
//!
//! Cells: I-TD3 (dual buffers + the shaped reward) on `channel`; TD3 and DDPG with the
//! baselines' symmetric progress reward on `channel-progress`; and the two halves of I-TD3
//! alone, the dual buffers with the progress reward and TD3 with the shaped reward.
//!
//! The paper's four metrics (seed §3.2) come from the training episodes in each run's
//! `progress.csv`: the episode of the first success, the steps of the successful episodes
//! (mean and variance), the success rate over a rolling window of 50 episodes, and the
//! crow-fly distance toward the goal per episode. The learning curves over episodes are the
//! report's episode curves. Beside them, ours: each trained actor flies greedily through
//! [`EVAL_SEED`]'s held-out layouts, seeds no training run or tuning used.
//!
//! Seeds: training runs use seeds 1000, 1001, ...; the `channel` presets and the env's
//! observation were settled on seeds 200–202 (issue 18).

use std::collections::BTreeMap;
use std::fmt::Write as _;

use kestrel_core::Env;
use kestrel_core::harness::EpisodeRecord;
use kestrel_corridor::Channel;
use kestrel_corridor::viz::{Overlay, top_down_svg_overlays};
use nalgebra::Vector3;

use super::episodes::{self, EpisodeCurve, EpisodeQuantity};
use super::{Budget, Cell, Claim, EvalContext, Evaluation, Metric, Paper, Unit};
use crate::error::{BoxError, Error, write_atomic};

/// Root seed of the held-out evaluation layouts.
pub const EVAL_SEED: u64 = 1_800_018;

/// Env steps of a full run: about 1000–1500 episodes (the episodes each run reached are
/// reported), against the paper's 2000. It covers the paper's first successes (episode 260
/// for I-TD3, about 1100 for TD3 and DDPG), not its final plateau (from episode 1500).
pub const FULL_STEPS: u64 = 100_000;

/// Env steps of a quick run.
pub const QUICK_STEPS: u64 = 30_000;

/// The paper's rolling window (seed §3.2).
pub const WINDOW: usize = 50;

fn cell(id: &str, label: &str, env: &str, algo: &str) -> Cell {
    let budget = |steps: u64, instances: usize| Budget {
        steps,
        eval_every: steps / 10,
        eval_episodes: 10,
        checkpoint_every: steps / 3,
        instances,
    };
    Cell {
        id: id.into(),
        label: label.into(),
        env: env.into(),
        algo: algo.into(),
        preset: "channel".into(),
        quick: budget(QUICK_STEPS, 20),
        full: budget(FULL_STEPS, 100),
        overrides: BTreeMap::new(),
    }
}

/// The paper's registry entry.
pub fn paper() -> Paper {
    let cells = vec![
        cell("itd3", "I-TD3", "channel", "itd3"),
        cell("td3", "TD3", "channel-progress", "td3"),
        cell("ddpg", "DDPG", "channel-progress", "ddpg"),
        cell(
            "ablation-buffers",
            "dual buffers alone (progress reward)",
            "channel-progress",
            "itd3",
        ),
        cell(
            "ablation-reward",
            "shaped reward alone (TD3's buffer)",
            "channel",
            "td3",
        ),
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
    Paper {
        id: "itd3",
        section: 1,
        title: "I-TD3 against TD3 and DDPG in the narrow obstacle channel",
        cells,
        first_seed: 1000,
        // One seed: five cells of 30k steps are about eight minutes on two cores.
        quick_seeds: 1,
        full_seeds: 5,
        eval_seed: EVAL_SEED,
        metrics: vec![
            m(
                "first_success",
                "first success (episode)",
                Unit::Steps,
                false,
            ),
            m("any_success", "runs with a success", Unit::Percent, true),
            m("steps_per_success", "steps per success", Unit::Steps, false),
            m(
                "steps_per_success_var",
                "variance of steps per success",
                Unit::Plain,
                false,
            ),
            m(
                "final_success",
                "success, last 50 episodes",
                Unit::Percent,
                true,
            ),
            m(
                "crow_fly",
                "crow-fly distance, last 50 episodes",
                Unit::Metres,
                true,
            ),
            m("episodes", "training episodes", Unit::Steps, true),
            m(
                "eval_success",
                "greedy success, held-out layouts",
                Unit::Percent,
                true,
            ),
            m("eval_steps", "greedy steps per success", Unit::Steps, false),
            m(
                "eval_crow_fly",
                "greedy crow-fly distance",
                Unit::Metres,
                true,
            ),
        ],
        claims: vec![
            claim("itd3", "first_success", 260.0, "§3.2 (1)", "I-TD3"),
            claim("td3", "first_success", 1100.0, "§3.2 (1)", "TD3"),
            claim("ddpg", "first_success", 1150.0, "§3.2 (1)", "DDPG"),
            claim(
                "itd3",
                "steps_per_success",
                60.0,
                "§3.2 (1)",
                "I-TD3, stabilized",
            ),
            claim(
                "itd3",
                "final_success",
                0.70,
                "§3.2 (2), table",
                "I-TD3, > 70%",
            ),
            claim(
                "td3",
                "final_success",
                0.55,
                "§3.2 (2), table",
                "TD3, 50–60%",
            ),
            claim(
                "ddpg",
                "final_success",
                0.50,
                "§3.2 (2), table",
                "DDPG, < 50% (an upper bound)",
            ),
        ],
        quick_note: "30 000 env steps per run (roughly 500 episodes), 1 seed, 20 held-out \
            layouts. What it shows: that every cell runs and that the metrics and curves are \
            computed; the paper's first successes (episode 260 for I-TD3, about 1100 for the \
            baselines) lie beyond this budget.",
        full_note: "100 000 env steps per run (about 1000–1500 episodes), 5 seeds, 100 held-out \
            layouts. The paper trains 2000 episodes per algorithm; this budget covers its first \
            successes (I-TD3 at episode 260, TD3 and DDPG near 1100) but not its final plateau \
            (from episode 1500), so the `success, last 50 episodes` row is the rate the runs \
            reached by the end of the budget, not the paper's final rate. A step budget ends \
            each seed at a different episode count (the `training episodes` row).",
        curve: "success_rate",
        episode_curves: vec![
            EpisodeCurve {
                key: "success-rolling50",
                label: "success rate, last 50 episodes",
                quantity: EpisodeQuantity::Success,
                window: WINDOW,
            },
            EpisodeCurve {
                key: "crow-fly-rolling50",
                label: "crow-fly distance (m), last 50 episodes",
                quantity: EpisodeQuantity::Progress,
                window: WINDOW,
            },
            EpisodeCurve {
                key: "steps-per-success-rolling50",
                label: "steps per success, last 50 episodes",
                quantity: EpisodeQuantity::SuccessLength,
                window: WINDOW,
            },
        ],
        figure_seed: None,
        bars: Vec::new(),
        evaluate,
    }
}

/// The paper's four metrics from the training episodes (seed §3.2).
pub fn training_metrics(eps: &[EpisodeRecord], m: &mut BTreeMap<String, f64>) {
    m.insert("episodes".into(), eps.len() as f64);
    let first = eps.iter().position(|e| e.success == Some(true));
    m.insert("any_success".into(), f64::from(u8::from(first.is_some())));
    if let Some(i) = first {
        // The paper counts episodes from 1.
        m.insert("first_success".into(), (i + 1) as f64);
    }
    let tail = &eps[eps.len().saturating_sub(WINDOW)..];
    if let Some(v) = episodes::window_value(tail, EpisodeQuantity::Success) {
        m.insert("final_success".into(), v);
    }
    if let Some(v) = episodes::window_value(tail, EpisodeQuantity::Progress) {
        m.insert("crow_fly".into(), v);
    }
    // Steps per success over the last quarter of the episodes: the paper's "stabilized"
    // value, not the long first successes.
    let quarter = &eps[eps.len() - eps.len().div_ceil(4)..];
    let steps: Vec<f64> = quarter
        .iter()
        .filter(|e| e.success == Some(true))
        .map(|e| e.length as f64)
        .collect();
    if !steps.is_empty() {
        let mu = kestrel_core::stats::mean(&steps);
        let var = steps.iter().map(|s| (s - mu).powi(2)).sum::<f64>() / steps.len() as f64;
        m.insert("steps_per_success".into(), mu);
        m.insert("steps_per_success_var".into(), var);
    }
}

/// One greedy flight: the outcome, and the positions and observations along the way.
struct Flight {
    success: bool,
    steps: usize,
    progress: f64,
    path: Vec<Vector3<f64>>,
    obs: Vec<Vec<f32>>,
}

/// A pilot: the action for the env (scripted pilots look at it) and its observation.
type Pilot<'a> = dyn FnMut(&Channel, &[f32]) -> Result<Vec<f32>, BoxError> + 'a;

fn fly(env: &mut Channel, seed: u64, act: &mut Pilot<'_>) -> Result<Flight, BoxError> {
    let (mut obs, _) = env.reset(Some(seed))?;
    let mut f = Flight {
        success: false,
        steps: 0,
        progress: 0.0,
        path: vec![env.state().position],
        obs: vec![obs.clone()],
    };
    loop {
        let a = act(env, &obs)?;
        let st = env.step(&a)?;
        f.steps += 1;
        f.path.push(env.state().position);
        if st.done() {
            f.success = st.info.success() == Some(true);
            f.progress = st.info.get(kestrel_core::Info::PROGRESS).unwrap_or(0.0);
            return Ok(f);
        }
        obs = st.obs;
        f.obs.push(obs.clone());
    }
}

/// The top-down picture of `flight` on `env`'s current layout, with the ray fan drawn at the
/// step `at`.
fn flight_svg(env: &Channel, flight: &Flight, at: usize) -> String {
    let cfg = env.config();
    let hw = 0.5 * cfg.width;
    let at = at.min(flight.obs.len() - 1);
    let p = flight.path[at];
    let obs = &flight.obs[at];
    let yaw = f64::from(obs[22]).atan2(f64::from(obs[23]));
    let fan = env.fan();
    let rays: Vec<[Vector3<f64>; 2]> = (0..fan.len())
        .filter_map(|k| {
            let d = fan.direction(k, yaw)?;
            Some([p, p + d * f64::from(obs[6 + k]) * fan.range()])
        })
        .collect();
    let mut overlays: Vec<Overlay<'_>> = rays
        .iter()
        .map(|r| Overlay {
            points: r,
            color: "#f9a825",
            width: 1.0,
            ends: false,
        })
        .collect();
    overlays.push(Overlay {
        points: &flight.path,
        color: "#1565c0",
        width: 2.0,
        ends: true,
    });
    top_down_svg_overlays(
        env.scene(),
        [-hw - 0.5, -1.5],
        [hw + 0.5, cfg.length + 1.0],
        &overlays,
        15.0,
    )
}

/// The paper's metrics from the training log, and greedy flights through the held-out
/// layouts.
fn evaluate(ctx: &mut EvalContext<'_>) -> Result<Evaluation, Error> {
    let dir = ctx.dir;
    let mut ev = Evaluation::default();
    let eps = episodes::training_log(dir)?;
    training_metrics(&eps, &mut ev.metrics);
    let policy = ctx
        .policy
        .as_deref_mut()
        .ok_or_else(|| Error::run(dir, "every itd3 cell is a trained actor"))?;
    let mut env = kestrel_corridor::make_channel(&ctx.cell.env)
        .ok_or_else(|| Error::run(dir, format!("`{}` is not a channel env", ctx.cell.env)))?;
    let mut act = |_: &Channel, o: &[f32]| policy.continuous(o);
    let mut csv = String::from("instance,seed,success,steps,crow_fly\n");
    let (mut ok, mut steps, mut crow) = (0usize, Vec::new(), Vec::new());
    for k in 0..ctx.instances {
        let seed = ctx.seed + k as u64;
        let f = fly(&mut env, seed, &mut act).map_err(|e| Error::run(dir, e))?;
        let _ = writeln!(
            csv,
            "{k},{seed},{},{},{}",
            u8::from(f.success),
            f.steps,
            f.progress
        );
        ok += usize::from(f.success);
        crow.push(f.progress);
        if f.success {
            steps.push(f.steps as f64);
        }
        if k == 0 {
            // The same layout for every cell (the first held-out seed): comparable pictures.
            let svg = flight_svg(&env, &f, f.steps / 3);
            write_atomic(&dir.join("flight.svg"), svg.as_bytes())?;
            ev.figures.push((
                "flight.svg".into(),
                format!(
                    "{}: greedy flight through held-out layout {seed} (top-down, start at the \
                     bottom; the 16-ray fan drawn at step {}; {})",
                    ctx.cell.label,
                    f.steps / 3,
                    if f.success {
                        "reached the exit"
                    } else {
                        "failed"
                    }
                ),
            ));
        }
    }
    write_atomic(&dir.join("eval-flights.csv"), csv.as_bytes())?;
    let n = ctx.instances.max(1) as f64;
    ev.metrics.insert("eval_success".into(), ok as f64 / n);
    ev.metrics
        .insert("eval_crow_fly".into(), kestrel_core::stats::mean(&crow));
    if !steps.is_empty() {
        ev.metrics
            .insert("eval_steps".into(), kestrel_core::stats::mean(&steps));
    }
    Ok(ev)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ep(i: u64, success: bool, length: u64) -> EpisodeRecord {
        EpisodeRecord::new(i, i, 0.0, length, Some(success), 0.0).with_progress(Some(i as f64))
    }

    /// The metrics of a hand-made log, computed by hand.
    #[test]
    fn training_metrics_of_a_known_log() {
        // 100 episodes; successes at episodes 9 (1-based 10), 80, 90 and 99.
        let eps: Vec<EpisodeRecord> = (0..100)
            .map(|i| {
                let s = [9, 80, 90, 99].contains(&i);
                ep(i, s, if s { 40 + i } else { 5 })
            })
            .collect();
        let mut m = BTreeMap::new();
        training_metrics(&eps, &mut m);
        assert_eq!(m["first_success"], 10.0);
        assert_eq!(m["any_success"], 1.0);
        assert_eq!(m["episodes"], 100.0);
        // Last 50 episodes (50..=99): 3 successes; mean progress of 50..=99 is 74.5.
        assert_eq!(m["final_success"], 3.0 / 50.0);
        assert_eq!(m["crow_fly"], 74.5);
        // Last quarter (75..=99): lengths 120, 130, 139.
        let mu = (120.0 + 130.0 + 139.0) / 3.0;
        assert!((m["steps_per_success"] - mu).abs() < 1e-12);
        let var = [120.0f64, 130.0, 139.0]
            .iter()
            .map(|s| (s - mu).powi(2))
            .sum::<f64>()
            / 3.0;
        assert!((m["steps_per_success_var"] - var).abs() < 1e-9);
        // No success at all: no first-success entry, and the run counts as without one.
        let mut none = BTreeMap::new();
        training_metrics(&eps[..5], &mut none);
        assert_eq!(none["any_success"], 0.0);
        assert!(!none.contains_key("first_success"));
        assert!(!none.contains_key("steps_per_success"));
    }

    /// A scripted pilot that knows the layout flies through the held-out layouts, and the
    /// picture shows the scene, the path and 16 rays.
    #[test]
    fn the_gap_pilot_flies_the_held_out_layouts() {
        let mut env = kestrel_corridor::make_channel("channel").unwrap();
        let mut ok = 0;
        let mut pilot = |env: &Channel, _: &[f32]| -> Result<Vec<f32>, BoxError> {
            Ok(kestrel_corridor::scripted::channel_gap_action(env))
        };
        for k in 0..5 {
            let f = fly(&mut env, EVAL_SEED + k, &mut pilot).unwrap();
            ok += usize::from(f.success);
            assert_eq!(f.path.len(), f.steps + 1);
            assert!(f.progress > 0.0, "layout {k}: progress {}", f.progress);
            if k == 0 {
                let svg = flight_svg(&env, &f, f.steps / 3);
                assert_eq!(svg.matches("#f9a825").count(), 16, "16 rays");
                assert!(svg.contains("<polyline"));
            }
        }
        // The pilot flies every layout it is given in tests/scripted.rs; these too.
        assert_eq!(ok, 5);
    }
}
