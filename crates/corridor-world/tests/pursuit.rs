//! The PID pursuit baseline ([`kestrel_corridor::pursuit`]) on `tracking`, and the
//! continuous-action `tracking-continuous` (docs/papers.md §5).

use kestrel_core::{Env, EnvError, KRng, check_env};
use kestrel_corridor::tracking::{AGENT_DT, FORWARD_SPEED, TURN_RATE};
use kestrel_corridor::{
    CONTINUOUS_ENV_NAMES, EpisodeStats, Pursuit, Tracking, TrackingContinuous, TrackingSummary,
    make_continuous_env, run_episode,
};
use rand::{Rng, SeedableRng};

/// The fixed seeds of the checks below.
const SEEDS: std::ops::Range<u64> = 9000..9020;

fn pursuit_discrete(seeds: std::ops::Range<u64>) -> Vec<EpisodeStats> {
    let mut env = Tracking::paper();
    let mut pilot = Pursuit::default();
    seeds
        .map(|seed| {
            pilot.reset();
            run_episode(&mut env, seed, |o| pilot.discrete_action(o)).unwrap()
        })
        .collect()
}

fn pursuit_continuous(seeds: std::ops::Range<u64>) -> Vec<EpisodeStats> {
    let mut env = TrackingContinuous::paper();
    let mut pilot = Pursuit::default();
    seeds
        .map(|seed| {
            pilot.reset();
            run_episode(&mut env, seed, |o| pilot.continuous_action(o)).unwrap()
        })
        .collect()
}

/// A regression pin, not a quality bar: the pursuit baseline's successes on the discrete env
/// over seeds 9000..9020, measured once when the baseline was written (19 of 20, no collision).
/// The episode is fully determined by the seed (world, target path, detector noise and misses)
/// and the pilot is deterministic, so the count is exact: any change to the env's dynamics,
/// detector, RNG streams or to the pilot's gains and rules moves it. If such a change is
/// intended, re-measure (and re-run the 100-seed report below) and update the number.
#[test]
fn pursuit_success_on_seeds_9000_to_9020_is_pinned() {
    let eps = pursuit_discrete(SEEDS);
    let successes = eps.iter().filter(|e| e.success).count();
    let collisions = eps.iter().filter(|e| e.collision).count();
    assert_eq!((successes, collisions), (19, 0), "{eps:?}");
}

/// The pursuit pilot holds the target far longer than a uniformly random discrete policy on the
/// same seeds (mean held time, the quantity success is made of).
#[test]
fn pursuit_beats_random_tracking_time() {
    let pursuit = TrackingSummary::of(&pursuit_discrete(SEEDS));
    let mut env = Tracking::paper();
    let mut rng = KRng::seed_from_u64(17);
    let random: Vec<EpisodeStats> = SEEDS
        .map(|seed| run_episode(&mut env, seed, |_| Ok(rng.random_range(0..4))).unwrap())
        .collect();
    let random = TrackingSummary::of(&random);
    eprintln!(
        "held: pursuit {:.1} s, random {:.1} s",
        pursuit.mean_held_seconds, random.mean_held_seconds
    );
    assert!(
        pursuit.mean_held_seconds > 2.0 * random.mean_held_seconds + 5.0,
        "pursuit {pursuit:?} random {random:?}"
    );
}

#[test]
fn continuous_env_passes_check_env() {
    let mut env = TrackingContinuous::paper();
    check_env(&mut env, 3).unwrap();
    assert_eq!(env.observation_space().flat_dim(), 17);
    assert_eq!(env.action_space().flat_dim(), 2);
}

#[test]
fn continuous_env_is_registered() {
    assert!(CONTINUOUS_ENV_NAMES.contains(&"tracking-continuous"));
    let mut env = make_continuous_env("tracking-continuous").unwrap();
    let (obs, _) = env.reset(Some(1)).unwrap();
    assert_eq!(obs.len(), 17);
    assert!(env.step(&vec![1.0, 0.0]).is_ok());
}

#[test]
fn bad_continuous_actions_are_errors() {
    let mut env = TrackingContinuous::paper();
    assert!(matches!(
        env.step(&vec![0.0, 0.0]),
        Err(EnvError::NeedsReset)
    ));
    env.reset(Some(0)).unwrap();
    for a in [vec![f32::NAN, 0.0], vec![0.0, f32::INFINITY]] {
        assert!(matches!(
            env.step(&a),
            Err(EnvError::NonFiniteAction { .. })
        ));
    }
    for a in [vec![], vec![0.0], vec![0.0, 0.0, 0.0]] {
        assert!(matches!(env.step(&a), Err(EnvError::ActionShape { .. })));
    }
    for a in [vec![1.01, 0.0], vec![0.0, -1.5], vec![-2.0, 0.0]] {
        assert!(matches!(
            env.step(&a),
            Err(EnvError::ActionOutOfBounds { .. })
        ));
    }
    // The rejected actions did not move the episode on.
    assert_eq!(env.world().path_length(), 0.0);
    assert!(env.step(&vec![0.0, 0.0]).is_ok());
}

/// `[1, 0]` flies straight ahead at `FORWARD_SPEED` (the start is kept clear of obstacles):
/// `Δp = 1.5 m/s · 0.5 s = 0.75 m` along the heading, heading and altitude unchanged; `[-1, 1]`
/// turns in place by `TURN_RATE · Δt`; `[1, 1]` follows the arc in 5 segments.
#[test]
fn continuous_action_moves_at_the_documented_speed() {
    let mut env = TrackingContinuous::paper();
    env.reset(Some(5)).unwrap();
    let p0 = env.world().position();
    assert_eq!(env.world().yaw(), 0.0);
    env.step(&vec![1.0, 0.0]).unwrap();
    let dp = env.world().position() - p0;
    let expected = FORWARD_SPEED * AGENT_DT;
    assert!(
        (dp.x - expected).abs() < 1e-12 && dp.y == 0.0 && dp.z == 0.0,
        "{dp:?}"
    );
    assert!((env.world().path_length() - 0.75).abs() < 1e-12);
    assert_eq!(env.world().yaw(), 0.0);
    // The observed velocity is the forward speed, normalized by it.
    let step = env.step(&vec![-1.0, 1.0]).unwrap();
    assert_eq!(step.obs[2], 0.0, "turning in place has no velocity");
    assert!((env.world().yaw() - TURN_RATE * AGENT_DT).abs() < 1e-12);
    assert!((env.world().position() - p0 - dp).norm() < 1e-12);
    // The arc: 5 segments of 0.15 m, each after a turn of 22.5° / 5.
    let (p1, y1) = (env.world().position(), env.world().yaw());
    env.step(&vec![1.0, 1.0]).unwrap();
    let h = AGENT_DT / 5.0;
    let (mut x, mut y) = (0.0, 0.0);
    for k in 1..=5 {
        let psi = y1 + TURN_RATE * h * k as f64;
        x += FORWARD_SPEED * h * psi.cos();
        y += FORWARD_SPEED * h * psi.sin();
    }
    let d = env.world().position() - p1;
    assert!(
        (d.x - x).abs() < 1e-9 && (d.y - y).abs() < 1e-9,
        "{d:?} vs ({x}, {y})"
    );
    assert!((env.world().yaw() - y1 - TURN_RATE * AGENT_DT).abs() < 1e-12);
    // The map itself: a0 = -1 hovers, a0 = 0 is half speed.
    assert_eq!(TrackingContinuous::command([-1.0, 0.0]), (0.0, 0.0));
    assert_eq!(TrackingContinuous::command([0.0, -1.0]), (0.75, -TURN_RATE));
}

/// The corners of the continuous action space are the discrete actions, step for step: the two
/// envs share one set of dynamics, detector and reward.
#[test]
fn continuous_corners_replay_the_discrete_actions() {
    let mut discrete = Tracking::paper();
    let mut continuous = TrackingContinuous::paper();
    let corners = [
        vec![1.0, 0.0],
        vec![-1.0, 1.0],
        vec![-1.0, -1.0],
        vec![-1.0, 0.0],
    ];
    let mut rng = KRng::seed_from_u64(3);
    for seed in [11, 12] {
        let (a, _) = discrete.reset(Some(seed)).unwrap();
        let (b, _) = continuous.reset(Some(seed)).unwrap();
        assert_eq!(a, b);
        loop {
            let k: usize = rng.random_range(0..4);
            let a = discrete.step(&k).unwrap();
            let b = continuous.step(&corners[k]).unwrap();
            assert_eq!(a.obs, b.obs);
            assert_eq!(a.reward, b.reward);
            assert_eq!((a.terminated, a.truncated), (b.terminated, b.truncated));
            assert_eq!(a.info.success(), b.info.success());
            if a.done() {
                break;
            }
        }
    }
}

/// Same seed, same episode: the whole trajectory (observations, rewards, ends) repeats, on
/// both envs, with the pursuit pilot reset in between.
#[test]
fn same_seed_same_episode() {
    fn trajectory<E: Env<Obs = Vec<f32>>>(
        env: &mut E,
        seed: u64,
        act: &mut dyn FnMut(&mut Pursuit, &[f32]) -> E::Action,
    ) -> Vec<(Vec<f32>, f64, bool)> {
        let mut pilot = Pursuit::default();
        let (mut obs, _) = env.reset(Some(seed)).unwrap();
        let mut out = vec![(obs.clone(), 0.0, false)];
        loop {
            let step = env.step(&act(&mut pilot, &obs)).unwrap();
            let done = step.done();
            out.push((step.obs.clone(), step.reward, step.terminated));
            obs = step.obs;
            if done {
                return out;
            }
        }
    }
    let mut d = Tracking::paper();
    let mut pick = |p: &mut Pursuit, o: &[f32]| p.discrete_action(o).unwrap();
    let first = trajectory(&mut d, 9001, &mut pick);
    trajectory(&mut d, 4, &mut pick);
    assert_eq!(first, trajectory(&mut d, 9001, &mut pick));
    let mut c = TrackingContinuous::paper();
    let mut pick = |p: &mut Pursuit, o: &[f32]| p.continuous_action(o).unwrap();
    let first = trajectory(&mut c, 9001, &mut pick);
    trajectory(&mut c, 4, &mut pick);
    assert_eq!(first, trajectory(&mut c, 9001, &mut pick));
}

#[test]
fn pursuit_rejects_bad_observations() {
    let mut pilot = Pursuit::default();
    assert!(pilot.discrete_action(&[]).is_err());
    assert!(pilot.continuous_action(&[0.0; 16]).is_err());
    let mut obs = vec![0.0f32; 17];
    obs[3] = f32::NAN;
    assert!(pilot.discrete_action(&obs).is_err());
    // A valid observation with nothing seen and nothing near: search by turning in place.
    let mut obs = vec![0.0f32; 17];
    obs[5] = 1.0;
    obs[9..].fill(1.0);
    assert_eq!(pilot.discrete_action(&obs).unwrap(), 1);
    assert_eq!(pilot.continuous_action(&obs).unwrap(), vec![-1.0, 1.0]);
}

/// The 100-seed report (seeds 9100..9200, both envs). Run it with
/// `cargo test -p kestrel-corridor --release --test pursuit -- --ignored --nocapture`.
#[test]
#[ignore = "a report, not a check"]
fn pursuit_report_100_seeds() {
    for (name, eps) in [
        ("tracking", pursuit_discrete(9100..9200)),
        ("tracking-continuous", pursuit_continuous(9100..9200)),
    ] {
        eprintln!("{name}: {:?}", TrackingSummary::of(&eps));
    }
}
