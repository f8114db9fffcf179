//! §5 `tracking`: DQN navigation and active tracking of a moving ground target, against DDPG,
//! SAC and a PID pursuit controller (docs/papers.md §5).
//!
//! Cells: DQN on `tracking` (the paper's four discrete actions: forward, turn left, turn
//! right, hover) with the `tracking` preset; DDPG and SAC on `tracking-continuous` (`[forward
//! speed, yaw rate] ∈ [-1, 1]²`, the same limits) with the `tracking-paper` preset; and the PID
//! pursuit pilot ([`kestrel_corridor::Pursuit`]), which reads only the learners' observation, as
//! a baseline evaluated without training: once on `tracking-continuous` with its own continuous
//! commands (`pid`, the paper's "PID control" row), and once on `tracking` with its commands
//! quantized onto the four discrete actions (`pid-discrete`, the DQN's action set). The presets
//! hold the paper's hyperparameters (lr 1e-3, γ 0.99, buffer 50 000, batch 32, ε 1.0 → 0.01).
//!
//! ## Metrics
//!
//! Every trained policy (greedy) and the baseline fly the same held-out episodes, `instances`
//! of them from [`EVAL_SEED`] (episode `k` is `reset(Some(EVAL_SEED + k))`: the same arena,
//! target path and detector noise for every cell):
//!
//! - **success**: the env's success flag: the full 60 s (120 steps) without a collision, with
//!   the target held (detected within 3–8 m) on at least half of the steps. The paper says
//!   "keeping track for 60 s without collision" without a threshold; the half is the env's;
//! - **path length**: metres flown, over all episodes (and, beside it, over the successful ones
//!   only). This is the distance flown in a fixed 60 s episode (a collision ends it earlier): a
//!   drone that follows a target walking at 0.5–1.5 m/s for 60 s flies some 30–90 m. The paper's
//!   15.3 m ("average path length") is most likely something else (a path to the target, or a
//!   shorter episode, the paper does not say), so that row is not comparable;
//! - **collisions**: the fraction of episodes that ended in a collision;
//! - **time held**: the mean time the target was held (detected within 3–8 m), in seconds;
//! - **the detector's AP@0.5 and mean IoU** against ground truth over every frame of those
//!   episodes ([`kestrel_corridor::DetectorStats`], accumulated by one env made for the
//!   evaluation; the frames depend on where the policy flew, so each cell has its own). Ground
//!   truth: the frames in which the target is truly in view (its box projects into the image and
//!   the line of sight is free). The simulated detector reports at most one box per frame, only
//!   of a truly visible target, **and no confidence score**: there is no ranking to sweep, so
//!   the precision-recall curve is one point and AP@0.5 is precision × recall at IoU 0.5 (exactly
//!   the all-point interpolated AP of that single point; with one class it is also the mAP).
//!   Precision below 1 comes only from boxes the pixel noise pushed below IoU 0.5 (small, far
//!   boxes); recall below 1 from those and from the 10% misses. Precision and recall are
//!   reported beside it.
//!
//! The figure: a top-down picture of the first held-out episode, with the drone's path, the
//! target's path and the target's ground positions estimated from the detections.
//!
//! Seeds: training runs use seeds 3000, 3001, ...; the presets are the paper's values, not
//! tuned; the pursuit pilot was hand-tuned on episode seeds 9000–9019 and 9100–9199
//! (`crates/corridor-world/tests/pursuit.rs`). The evaluation episodes come from
//! [`EVAL_SEED`], used by no training run and no tuning.

use std::collections::BTreeMap;
use std::fmt::Write as _;

use kestrel_core::Env;
use kestrel_corridor::viz::{Overlay, top_down_svg_overlays};
use kestrel_corridor::{
    Detector, DetectorStats, EpisodeStats, Pursuit, Tracking, TrackingContinuous, TrackingSummary,
};
use nalgebra::Vector3;

use super::{Budget, Cell, Claim, EvalContext, Evaluation, Metric, Paper, Unit};
use crate::error::{BoxError, Error, write_atomic};

/// Root seed of the held-out evaluation episodes.
pub const EVAL_SEED: u64 = 5_000_019;

/// Env steps of a full run (about 8300 episodes of 120 steps).
pub const FULL_STEPS: u64 = 1_000_000;

/// Env steps of a quick run (about 830 episodes).
pub const QUICK_STEPS: u64 = 100_000;

/// The discrete env (DQN, `pid-discrete`).
const DISCRETE_ENV: &str = "tracking";
/// The continuous env (DDPG, SAC, `pid`).
const CONTINUOUS_ENV: &str = "tracking-continuous";

fn cell(id: &str, label: &str, env: &str, algo: &str, preset: &str) -> Cell {
    let baseline = algo == "pid";
    let budget = |steps: u64, instances: usize| Budget {
        steps: if baseline { 0 } else { steps },
        eval_every: if baseline { 0 } else { steps / 10 },
        eval_episodes: 10,
        checkpoint_every: if baseline { 0 } else { steps / 3 },
        instances,
    };
    Cell {
        id: id.into(),
        label: label.into(),
        env: env.into(),
        algo: algo.into(),
        preset: preset.into(),
        quick: budget(QUICK_STEPS, 100),
        full: budget(FULL_STEPS, 500),
        overrides: BTreeMap::new(),
    }
}

/// The paper's registry entry.
pub fn paper() -> Paper {
    let cells = vec![
        cell("dqn", "DQN", DISCRETE_ENV, "dqn", "tracking"),
        // Ours: the paper's DQN with Adam lr 1e-4. With the paper's 1e-3 the greedy success
        // swings between 0% and 80% from one evaluation to the next and ends at 27% after 1M
        // steps. Tuned on seeds 200-202 (episodes 7000-7099, not EVAL_SEED): lr 1e-4 gave 71%,
        // 43% and 41% success after 300k steps with at most 2% collisions, against 22% and 55%
        // collisions with 1e-3 (seed 200), and 87% with 4% collisions after 1M steps (seed 200).
        {
            let mut c = cell(
                "tuned-dqn",
                "DQN, lr 1e-4 (ours)",
                DISCRETE_ENV,
                "dqn",
                "tracking",
            );
            c.overrides.insert("lr".into(), toml::Value::Float(1e-4));
            c
        },
        cell("ddpg", "DDPG", CONTINUOUS_ENV, "ddpg", "tracking-paper"),
        cell("sac", "SAC", CONTINUOUS_ENV, "sac", "tracking-paper"),
        cell("pid", "PID pursuit", CONTINUOUS_ENV, "pid", "none"),
        cell(
            "pid-discrete",
            "PID pursuit, 4 discrete actions",
            DISCRETE_ENV,
            "pid",
            "none",
        ),
    ];
    let m = |key, label, unit, higher_is_better| Metric {
        key,
        label,
        unit,
        higher_is_better,
    };
    let mut claims = Vec::new();
    for (cell, what, success, path, collision) in [
        ("dqn", "DQN (ours, the paper's)", 0.92, 15.3, 0.05),
        (
            "tuned-dqn",
            "DQN, against our lr 1e-4 cell",
            0.92,
            15.3,
            0.05,
        ),
        ("ddpg", "DDPG", 0.85, 16.1, 0.08),
        ("sac", "SAC", 0.88, 15.7, 0.06),
        ("pid", "PID control", 0.75, 18.2, 0.12),
    ] {
        for (metric, value) in [
            ("success", success),
            ("path_length", path),
            ("collision", collision),
        ] {
            claims.push(Claim {
                cell,
                metric,
                value,
                source: "results table",
                what,
            });
        }
    }
    // The paper's detector numbers are YOLOv11's on its own images; ours are the simulated
    // detector's in the DQN's flights.
    claims.push(Claim {
        cell: "dqn",
        metric: "detector_ap50",
        value: 0.85,
        source: "detector table",
        what: "YOLOv11 mAP@0.5 (ours: the simulated detector in DQN's flights)",
    });
    claims.push(Claim {
        cell: "dqn",
        metric: "detector_iou",
        value: 0.78,
        source: "detector table",
        what: "YOLOv11 mean IoU (ours: the simulated detector in DQN's flights)",
    });
    Paper {
        id: "tracking",
        section: 5,
        title: "DQN navigation and active tracking (against DDPG, SAC and PID pursuit)",
        cells,
        first_seed: 3000,
        quick_seeds: 2,
        full_seeds: 5,
        eval_seed: EVAL_SEED,
        metrics: vec![
            m("success", "success", Unit::Percent, true),
            m("path_length", "path length", Unit::Metres, false),
            m(
                "path_length_success",
                "path length, successes",
                Unit::Metres,
                false,
            ),
            m("collision", "collisions", Unit::Percent, false),
            m("held_seconds", "time held", Unit::Seconds, true),
            m("detector_ap50", "detector AP@0.5", Unit::Plain, true),
            m("detector_iou", "detector mean IoU", Unit::Plain, true),
            m(
                "detector_precision",
                "detector precision",
                Unit::Plain,
                true,
            ),
            m("detector_recall", "detector recall", Unit::Plain, true),
        ],
        claims,
        quick_note: "100 000 env steps per trained run (about 830 episodes of 60 s), 2 seeds, \
            100 held-out episodes; about 11 minutes on one core. What it shows: that every cell \
            trains and is measured the same way, not the paper's table. In our quick run (seeds \
            3000-3001) SAC reached 77-84% success and DQN 58-67%, both with few collisions; DDPG \
            stayed below 10% (it flies long paths without holding the target); the PID pursuit \
            pilot, which needs no training, held the target best (96%, no collision). The path \
            length rows are not comparable with the paper's (module docs: ours is the distance \
            flown in a 60 s episode).",
        full_note: "1 000 000 env steps per trained run (about 8300 episodes of 60 s), 5 seeds, \
            500 held-out episodes. The paper gives no training budget. About 4 core-hours in \
            all (measured: about 1.6 s per 10 000 steps for DQN, 13 s for SAC and 16 s for DDPG \
            on one core).",
        curve: "success_rate",
        episode_curves: Vec::new(),
        figure_seed: None,
        bars: Vec::new(),
        evaluate,
    }
}

/// The paper's metrics of `episodes`, and the detector's over their frames.
pub fn tracking_metrics(
    episodes: &[EpisodeStats],
    detector: &DetectorStats,
) -> BTreeMap<String, f64> {
    let s = TrackingSummary::of(episodes);
    let mut m = BTreeMap::new();
    m.insert("success".into(), s.success_rate);
    m.insert("path_length".into(), s.mean_path_length);
    if episodes.iter().any(|e| e.success) {
        m.insert("path_length_success".into(), s.mean_path_length_success);
    }
    m.insert("collision".into(), s.collision_rate);
    m.insert("held_seconds".into(), s.mean_held_seconds);
    m.insert("detector_ap50".into(), detector.ap50());
    m.insert("detector_iou".into(), detector.mean_iou());
    let ratio = |a: usize, b: usize| if b == 0 { 0.0 } else { a as f64 / b as f64 };
    m.insert(
        "detector_precision".into(),
        ratio(detector.true_positives, detector.detections),
    );
    m.insert(
        "detector_recall".into(),
        ratio(detector.true_positives, detector.visible),
    );
    m
}

/// One held-out episode: its outcome (as [`kestrel_corridor::run_episode`] reads it), and the
/// drone's and the target's positions and the estimated target positions along the way.
struct Flight {
    stats: EpisodeStats,
    drone: Vec<Vector3<f64>>,
    target: Vec<Vector3<f64>>,
    detections: Vec<Vector3<f64>>,
}

/// A pilot: the action for an observation at a step of the episode (0 at its start).
type Pilot<'a, A> = dyn FnMut(&[f32], usize) -> Result<A, BoxError> + 'a;

/// Flies one episode of `env` from `reset(Some(seed))`; `world` gives the shared world, to read
/// the positions and the detection.
fn fly<E>(
    env: &mut E,
    world: fn(&E) -> &Tracking,
    seed: u64,
    act: &mut Pilot<'_, E::Action>,
) -> Result<Flight, BoxError>
where
    E: Env<Obs = Vec<f32>>,
{
    let (mut obs, _) = env.reset(Some(seed))?;
    let mut f = Flight {
        stats: EpisodeStats {
            success: false,
            collision: false,
            path_length: 0.0,
            held_seconds: 0.0,
            steps: 0,
        },
        drone: Vec::new(),
        target: Vec::new(),
        detections: Vec::new(),
    };
    let record = |env: &E, f: &mut Flight| {
        let w = world(env);
        f.drone.push(w.position());
        f.target.push(w.target());
        if let Some((_, ground)) = w.detection() {
            f.detections.push(ground);
        }
    };
    record(env, &mut f);
    loop {
        let a = act(&obs, f.stats.steps)?;
        let step = env.step(&a)?;
        f.stats.steps += 1;
        record(env, &mut f);
        if step.done() {
            let info = &step.info;
            f.stats.success = info.success() == Some(true);
            f.stats.collision = info.flag("collision") == Some(true);
            f.stats.path_length = info.get("path_length").unwrap_or(0.0);
            f.stats.held_seconds =
                info.get("held_steps").unwrap_or(0.0) * kestrel_corridor::tracking::AGENT_DT;
            return Ok(f);
        }
        obs = step.obs;
    }
}

/// The top-down picture of `flight` in `world`'s current arena: the drone's path (blue, green
/// start, red end), the target's (purple) and the detections' estimated ground positions
/// (orange crosses).
fn flight_svg(world: &Tracking, flight: &Flight) -> String {
    const CROSS: f64 = 0.35;
    let crosses: Vec<[Vector3<f64>; 2]> = flight
        .detections
        .iter()
        .flat_map(|g| {
            [
                [
                    g + Vector3::new(-CROSS, -CROSS, 0.0),
                    g + Vector3::new(CROSS, CROSS, 0.0),
                ],
                [
                    g + Vector3::new(-CROSS, CROSS, 0.0),
                    g + Vector3::new(CROSS, -CROSS, 0.0),
                ],
            ]
        })
        .collect();
    let mut overlays = vec![Overlay {
        points: &flight.target,
        color: "#8e24aa",
        width: 2.0,
        ends: false,
    }];
    overlays.extend(crosses.iter().map(|c| Overlay {
        points: c,
        color: "#ef6c00",
        width: 1.0,
        ends: false,
    }));
    overlays.push(Overlay {
        points: &flight.drone,
        color: "#1565c0",
        width: 2.0,
        ends: true,
    });
    top_down_svg_overlays(world.scene(), [-30.0, -30.0], [30.0, 30.0], &overlays, 10.0)
}

/// Flies the held-out episodes of `ctx` on `env` with `act`: the per-episode CSV and the first
/// episode's picture go into the run directory.
fn evaluate_on<E>(
    ctx: &EvalContext<'_>,
    env: &mut E,
    world: fn(&E) -> &Tracking,
    act: &mut Pilot<'_, E::Action>,
) -> Result<Evaluation, Error>
where
    E: Env<Obs = Vec<f32>>,
{
    let dir = ctx.dir;
    let mut ev = Evaluation::default();
    let mut csv = String::from("instance,seed,success,collision,path_length,held_seconds,steps\n");
    let mut episodes = Vec::with_capacity(ctx.instances);
    for k in 0..ctx.instances {
        let seed = ctx.seed + k as u64;
        let f = fly(env, world, seed, act).map_err(|e| Error::run(dir, e))?;
        let s = f.stats;
        let _ = writeln!(
            csv,
            "{k},{seed},{},{},{},{},{}",
            u8::from(s.success),
            u8::from(s.collision),
            s.path_length,
            s.held_seconds,
            s.steps
        );
        episodes.push(s);
        if k == 0 {
            // The first held-out episode for every cell: comparable pictures.
            let svg = flight_svg(world(env), &f);
            write_atomic(&dir.join("flight.svg"), svg.as_bytes())?;
            ev.figures.push((
                "flight.svg".into(),
                format!(
                    "{}: held-out episode {seed} (top-down, 60 × 60 m): the drone's path in \
                     blue (green start, red end), the target's in purple, the target positions \
                     estimated from the detections as orange crosses ({} of {} frames); {}, \
                     target held {:.1} s, {:.1} m flown",
                    ctx.cell.label,
                    f.detections.len(),
                    f.drone.len(),
                    if s.success {
                        "success"
                    } else if s.collision {
                        "collision"
                    } else {
                        "not held long enough"
                    },
                    s.held_seconds,
                    s.path_length
                ),
            ));
        }
    }
    write_atomic(&dir.join("eval-episodes.csv"), csv.as_bytes())?;
    ev.metrics = tracking_metrics(&episodes, &world(env).detector_stats());
    Ok(ev)
}

/// The PID pursuit pilot as a [`Pilot`] acting with `act`, reset at every episode's start.
fn pid_pilot<A>(
    act: fn(&mut Pursuit, &[f32]) -> Result<A, kestrel_core::EnvError>,
) -> impl FnMut(&[f32], usize) -> Result<A, BoxError> {
    let mut pilot = Pursuit::default();
    move |obs, step| {
        if step == 0 {
            pilot.reset();
        }
        Ok(act(&mut pilot, obs)?)
    }
}

/// Flies a trained policy (greedy) or the PID pursuit baseline through the held-out episodes.
fn evaluate(ctx: &mut EvalContext<'_>) -> Result<Evaluation, Error> {
    let dir = ctx.dir;
    // A fresh env: its detector statistics count the evaluation's frames only.
    let detector = Detector::default();
    match (ctx.cell.env.as_str(), ctx.policy.take()) {
        (DISCRETE_ENV, p) => {
            let mut env = Tracking::new(detector).map_err(|e| Error::run(dir, e))?;
            match p {
                Some(p) if p.is_discrete() => {
                    let r = evaluate_on(ctx, &mut env, |e| e, &mut |o, _| p.discrete(o));
                    ctx.policy = Some(p);
                    r
                }
                Some(p) => Err(Error::run(
                    dir,
                    format!(
                        "`{DISCRETE_ENV}` needs a discrete policy; this {} policy has box actions",
                        p.family()
                    ),
                )),
                None => evaluate_on(
                    ctx,
                    &mut env,
                    |e| e,
                    &mut pid_pilot(Pursuit::discrete_action),
                ),
            }
        }
        (CONTINUOUS_ENV, p) => {
            let mut env = TrackingContinuous::new(detector).map_err(|e| Error::run(dir, e))?;
            let world = TrackingContinuous::world;
            match p {
                Some(p) if !p.is_discrete() => {
                    let r = evaluate_on(ctx, &mut env, world, &mut |o, _| p.continuous(o));
                    ctx.policy = Some(p);
                    r
                }
                Some(p) => Err(Error::run(
                    dir,
                    format!(
                        "`{CONTINUOUS_ENV}` needs a policy with box actions; this {} policy is \
                         discrete",
                        p.family()
                    ),
                )),
                None => evaluate_on(
                    ctx,
                    &mut env,
                    world,
                    &mut pid_pilot(Pursuit::continuous_action),
                ),
            }
        }
        (other, _) => Err(Error::UnknownName {
            what: "tracking env",
            name: other.to_string(),
            known: format!("{DISCRETE_ENV}, {CONTINUOUS_ENV}"),
        }),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use kestrel_corridor::run_episode;

    fn ep(success: bool, collision: bool, path_length: f64, held_seconds: f64) -> EpisodeStats {
        EpisodeStats {
            success,
            collision,
            path_length,
            held_seconds,
            steps: if collision { 40 } else { 120 },
        }
    }

    /// The metrics of hand-made episodes and detector counts, computed by hand.
    #[test]
    fn metrics_of_known_episodes() {
        let eps = [
            ep(true, false, 40.0, 45.0),
            ep(true, false, 50.0, 60.0),
            ep(false, true, 12.0, 3.5),
            ep(false, false, 30.0, 20.0),
        ];
        // 20 frames with the target in view, 16 boxes reported, 12 of them at IoU >= 0.5.
        let det = DetectorStats {
            visible: 20,
            detections: 16,
            true_positives: 12,
            iou_sum: 10.4,
        };
        let m = tracking_metrics(&eps, &det);
        assert_eq!(m["success"], 0.5);
        assert_eq!(m["collision"], 0.25);
        assert_eq!(m["path_length"], 33.0); // (40 + 50 + 12 + 30) / 4
        assert_eq!(m["path_length_success"], 45.0); // (40 + 50) / 2
        assert_eq!(m["held_seconds"], 32.125); // (45 + 60 + 3.5 + 20) / 4
        assert_eq!(m["detector_precision"], 0.75); // 12 / 16
        assert_eq!(m["detector_recall"], 0.6); // 12 / 20
        assert!((m["detector_ap50"] - 0.45).abs() < 1e-12); // 0.75 × 0.6
        assert!((m["detector_iou"] - 0.65).abs() < 1e-12); // 10.4 / 16
        // No success: no path length of the successes; no detection: zeros, not NaN.
        let m = tracking_metrics(&eps[2..], &DetectorStats::default());
        assert!(!m.contains_key("path_length_success"));
        assert!(m.values().all(|v| v.is_finite()));
        assert_eq!(m["detector_ap50"], 0.0);
    }

    /// The PID cells' metrics through the paper's evaluate function equal a direct run of the
    /// pursuit baseline ([`run_episode`]) on the same episodes, on both envs.
    #[test]
    fn pid_cells_match_a_direct_run() {
        let paper = paper();
        let n = 12;
        let seed = 77;
        for id in ["pid", "pid-discrete"] {
            let cell = paper.cell(id).unwrap().clone();
            assert!(cell.is_baseline());
            let dir = tempfile::tempdir().unwrap();
            let mut ctx = EvalContext {
                cell: &cell,
                policy: None,
                dir: dir.path(),
                instances: n,
                seed,
            };
            let ev = (paper.evaluate)(&mut ctx).unwrap();
            let mut pilot = Pursuit::default();
            let (direct, det) = if cell.env == DISCRETE_ENV {
                let mut env = Tracking::paper();
                let eps: Vec<EpisodeStats> = (seed..seed + n as u64)
                    .map(|s| {
                        pilot.reset();
                        run_episode(&mut env, s, |o| pilot.discrete_action(o)).unwrap()
                    })
                    .collect();
                (eps, env.detector_stats())
            } else {
                let mut env = TrackingContinuous::paper();
                let eps: Vec<EpisodeStats> = (seed..seed + n as u64)
                    .map(|s| {
                        pilot.reset();
                        run_episode(&mut env, s, |o| pilot.continuous_action(o)).unwrap()
                    })
                    .collect();
                (eps, env.world().detector_stats())
            };
            let s = TrackingSummary::of(&direct);
            assert_eq!(ev.metrics["success"], s.success_rate, "{id}");
            assert_eq!(ev.metrics["collision"], s.collision_rate, "{id}");
            assert_eq!(ev.metrics["path_length"], s.mean_path_length, "{id}");
            assert_eq!(ev.metrics["held_seconds"], s.mean_held_seconds, "{id}");
            assert_eq!(ev.metrics["detector_ap50"], det.ap50(), "{id}");
            assert_eq!(ev.metrics["detector_iou"], det.mean_iou(), "{id}");
            assert!(
                det.detections > 0 && det.visible >= det.detections,
                "{det:?}"
            );
            // The pilot holds the target: some success, a detector that mostly works.
            assert!(s.success_rate > 0.5, "{id}: {s:?}");
            assert!(ev.metrics["detector_iou"] > 0.5, "{id}");
            let csv = std::fs::read_to_string(dir.path().join("eval-episodes.csv")).unwrap();
            assert_eq!(csv.lines().count(), n + 1);
            assert_eq!(ev.figures.len(), 1);
            let svg = std::fs::read_to_string(dir.path().join(&ev.figures[0].0)).unwrap();
            assert!(svg.starts_with("<svg") && svg.ends_with("</svg>\n"));
            // The drone's path, the target's, and a cross (two strokes) per detection.
            assert!(svg.contains("#1565c0") && svg.contains("#8e24aa"));
            assert!(
                svg.matches("#ef6c00").count() >= 2,
                "{id}: no detection drawn"
            );
        }
    }

    /// A cell on an env that is not a tracking env is an error, not a panic.
    #[test]
    fn other_envs_are_refused() {
        let mut cell = paper().cell("pid").unwrap().clone();
        cell.env = "cartpole".into();
        let dir = tempfile::tempdir().unwrap();
        let mut ctx = EvalContext {
            cell: &cell,
            policy: None,
            dir: dir.path(),
            instances: 1,
            seed: 0,
        };
        let e = evaluate(&mut ctx).unwrap_err().to_string();
        assert!(
            e.contains("cartpole") && e.contains("tracking-continuous"),
            "{e}"
        );
    }
}
