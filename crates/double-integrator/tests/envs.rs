//! Env behaviour: eq. 3 rewards on hand-computed states, episode ends, the observation
//! layouts of eq. 4 and 5, seeding, `check_env` on every scenario, and the benchmark.

use kestrel_core::{Env, EnvError, Info, check_env};
use kestrel_di::{
    Aabb, BenchmarkSpec, Continuous, Discrete, GoalSpec, INFO_VIOLATION, KinoConfig, KinoEnv,
    KinoEnv2, KinoEnv3, Obstacle, Outcome, ResetOptions, Scenario, StartSpec, State,
    SuccessMapOptions, Violation, run_continuous, run_discrete,
};

fn s1_with_start(state: State<3>) -> KinoEnv3 {
    let mut cfg = Scenario::S1.config::<3>().unwrap();
    cfg.start = StartSpec::Fixed { state };
    let mut env = KinoEnv3::new(cfg).unwrap();
    env.reset(Some(0)).unwrap();
    env
}

#[test]
fn distance_reward_matches_eq3_by_hand() {
    let mut env = KinoEnv3::scenario(Scenario::S1).unwrap();
    let (obs, _) = env.reset(Some(0)).unwrap();
    assert_eq!(obs, vec![1.0, 1.0, 1.0, 0.0, 0.0, 0.0]);
    // +x from rest: p' = (1.005, 1, 1); goal (9, 9, 9):
    // dist² = 7.995² + 8² + 8² = 63.920025 + 128.
    let step = env.step(&0).unwrap();
    assert!(
        (step.reward + 191.920025f64.sqrt()).abs() < 1e-12,
        "{}",
        step.reward
    );
    assert!(!step.terminated && !step.truncated && step.info.is_empty());
    assert_eq!(step.obs, vec![1.005, 1.0, 1.0, 0.1, 0.0, 0.0]);
    // −z next: p' = (1.015, 1, 0.995), v' = (0.1, 0, −0.1).
    let step = env.step(&5).unwrap();
    let d2 = 7.985f64.powi(2) + 64.0 + 8.005f64.powi(2);
    assert!((step.reward + d2.sqrt()).abs() < 1e-12);
    assert_eq!(env.state().v, [0.1, 0.0, -0.1]);
}

#[test]
fn reaching_the_goal_gives_plus_1000_and_success() {
    // From x = 8.4 at 2 m/s toward the goal at x = 9: p' = 8.4 + 0.2 + 0.005 = 8.605,
    // 0.395 m from the centre, inside the 0.5 m ball.
    let mut env = s1_with_start(State::new([8.4, 9.0, 9.0], [2.0, 0.0, 0.0]));
    let step = env.step(&1).unwrap(); // −x: p' = 8.4 + 0.2 − 0.005 = 8.595
    assert_eq!(step.reward, 1000.0);
    assert!(step.terminated && !step.truncated);
    assert_eq!(step.info.success(), Some(true));
    assert_eq!(step.info.flag(INFO_VIOLATION), Some(false));
    assert_eq!(env.outcome(), Some(Outcome::Goal));
    assert_eq!(env.step(&0), Err(EnvError::NeedsReset));
}

#[test]
fn leaving_the_workspace_gives_minus_1000() {
    // x = 0.05 moving out at 1 m/s, pushed back: p' = 0.05 − 0.1 + 0.005 < 0.
    let mut env = s1_with_start(State::new([0.05, 5.0, 5.0], [-1.0, 0.0, 0.0]));
    let step = env.step(&0).unwrap();
    assert_eq!(step.reward, -1000.0);
    assert!(step.terminated && !step.truncated);
    assert_eq!(step.info.success(), Some(false));
    assert_eq!(step.info.flag(INFO_VIOLATION), Some(true));
    assert_eq!(
        env.outcome(),
        Some(Outcome::Violation(Violation::Bounds { axis: 0 }))
    );
}

#[test]
fn the_speed_bound_is_a_constraint() {
    // 1.95 + 0.1 = 2.05 > 2: a violation; braking instead is fine.
    let mut env = s1_with_start(State::new([5.0, 5.0, 5.0], [0.0, 1.95, 0.0]));
    assert_eq!(env.step(&2).unwrap().reward, -1000.0);
    assert_eq!(
        env.outcome(),
        Some(Outcome::Violation(Violation::Speed { axis: 1 }))
    );
    let mut env = s1_with_start(State::new([5.0, 5.0, 5.0], [0.0, 1.95, 0.0]));
    assert!(env.step(&3).unwrap().reward < 0.0);
    // Exactly 2 m/s, reached by 20 pushes of 0.1 m/s (2.0000000000000004 in floating
    // point), is allowed; the 21st push is not. x after 20 steps: 1 + ½·1·2² = 3.
    let mut env = s1_with_start(State::at_rest([1.0, 5.0, 5.0]));
    for _ in 0..20 {
        assert!(env.step(&0).unwrap().reward > -1000.0);
    }
    assert!((env.state().v[0] - 2.0).abs() < 1e-12);
    assert!((env.state().p[0] - 3.0).abs() < 1e-12);
    assert_eq!(env.step(&0).unwrap().reward, -1000.0);
}

#[test]
fn a_step_through_a_thin_wall_is_a_collision() {
    // A 1 cm wall at x ∈ [5, 5.01]; from x = 4.9 at 2 m/s, p' = 5.105: both ends free.
    let wall = Obstacle::Box(Aabb::new([5.0, 0.0, 0.0], [5.01, 10.0, 10.0]).unwrap());
    let start = State::new([4.9, 5.0, 5.0], [2.0, 0.0, 0.0]);
    let mut cfg = Scenario::S1.config::<3>().unwrap();
    cfg.start = StartSpec::Fixed { state: start };
    cfg.goal = GoalSpec::Fixed {
        center: [9.0, 9.0, 9.0],
    };
    cfg.obstacles = vec![wall];
    let mut env = KinoEnv3::new(cfg).unwrap();
    env.reset(None).unwrap();
    let step = env.step(&1).unwrap();
    assert!(!wall.contains(&start.p) && !wall.contains(&env.state().p));
    assert_eq!(step.reward, -1000.0);
    assert_eq!(
        env.outcome(),
        Some(Outcome::Violation(Violation::Obstacle { index: 0 }))
    );
}

#[test]
fn the_step_cap_truncates() {
    let mut cfg = Scenario::S1.config::<2>().unwrap();
    cfg.max_steps = 3;
    let mut env = KinoEnv2::new(cfg).unwrap();
    assert_eq!(env.step(&0), Err(EnvError::NeedsReset));
    env.reset(Some(1)).unwrap();
    for k in 1..=3 {
        let step = env.step(&0).unwrap();
        assert_eq!(step.truncated, k == 3);
        assert!(!step.terminated);
        if k == 3 {
            assert_eq!(step.info.get(Info::SUCCESS), Some(0.0));
        }
    }
    assert_eq!(env.outcome(), Some(Outcome::TimeLimit));
    assert_eq!(env.step(&0), Err(EnvError::NeedsReset));
}

#[test]
fn bad_actions_are_rejected() {
    let mut env = KinoEnv3::scenario(Scenario::S2).unwrap();
    env.reset(Some(3)).unwrap();
    assert_eq!(
        env.step(&6),
        Err(EnvError::InvalidDiscreteAction { action: 6, n: 6 })
    );
    let mut env = KinoEnv::<2, Continuous>::scenario(Scenario::S2).unwrap();
    env.reset(Some(3)).unwrap();
    assert!(matches!(
        env.step(&vec![0.0]),
        Err(EnvError::ActionShape {
            expected: 2,
            got: 1
        })
    ));
    assert!(matches!(
        env.step(&vec![0.0, f32::NAN]),
        Err(EnvError::NonFiniteAction { index: 1, .. })
    ));
    assert!(matches!(
        env.step(&vec![1.5, 0.0]),
        Err(EnvError::ActionOutOfBounds { index: 0, .. })
    ));
    assert!(matches!(
        env.step_accel(&[0.0, 2.0]),
        Err(EnvError::ActionOutOfBounds { index: 1, .. })
    ));
    // Continuous −0.5 on y: a = (0.3, −0.5)·1 m/s².
    let p = env.state().p;
    env.step(&vec![0.3, -0.5]).unwrap();
    assert!((env.state().p[0] - (p[0] + 0.5 * f64::from(0.3f32) * 0.01)).abs() < 1e-12);
    assert!((env.state().v[1] + 0.1 * f64::from(0.5f32)).abs() < 1e-12);
}

#[test]
fn observation_layouts_follow_eq4_and_eq5() {
    let mut env = KinoEnv3::scenario(Scenario::S4).unwrap();
    let (obs, _) = env.reset(Some(11)).unwrap();
    assert_eq!(obs.len(), 12);
    let s = *env.state();
    let g = env.goal();
    let o = env.random_obstacles()[0].center();
    let expect: Vec<f32> =
        s.p.iter()
            .chain(&s.v)
            .chain(&g)
            .chain(&o)
            .map(|&x| x as f32)
            .collect();
    assert_eq!(obs, expect);
    assert_eq!(s.v, [0.0; 3]);
    // The start is valid and outside the goal; the goal ball is clear of the obstacle.
    assert!(env.world().check_state(&s).is_ok());
    assert!(kestrel_di::geometry::dist(&s.p, &g) > 0.5);
    assert!(env.world().obstacles()[0].distance(&g) > 0.5);
    // Obstacles move between episodes.
    env.reset(None).unwrap();
    assert_ne!(env.random_obstacles()[0].center(), o);
    // Scenario 3 in 2-D: (x, y, ẋ, ẏ, gx, gy), with the four fixed boxes.
    let mut env = KinoEnv2::scenario(Scenario::S3).unwrap();
    let (obs, _) = env.reset(Some(2)).unwrap();
    assert_eq!(obs.len(), 6);
    assert_eq!(env.world().obstacles().len(), 4);
    assert_eq!(obs[4..], [env.goal()[0] as f32, env.goal()[1] as f32]);
}

#[test]
fn normalized_observations_lie_near_the_unit_box() {
    let mut cfg: KinoConfig<3> = Scenario::S4.config().unwrap();
    cfg.normalize_obs = true;
    let mut env = KinoEnv3::new(cfg).unwrap();
    let (obs, _) = env.reset(Some(5)).unwrap();
    let p = env.state().p;
    for i in 0..3 {
        assert!((f64::from(obs[i]) - (p[i] - 5.0) / 5.0).abs() < 1e-6);
    }
    assert!(obs.iter().all(|x| x.abs() <= 1.0));
    check_env(&mut env, 9).unwrap();
    let b = env.observation_space().as_box().unwrap();
    assert!(b.low().iter().all(|&l| l > -1.1) && b.high().iter().all(|&h| h < 1.1));
}

#[test]
fn relative_targets_are_centre_minus_position() {
    let mut cfg: KinoConfig<2> = Scenario::S4.config().unwrap();
    cfg.relative_targets = true;
    let mut env = KinoEnv2::new(cfg.clone()).unwrap();
    let (obs, _) = env.reset(Some(4)).unwrap();
    let p = env.state().p;
    let (g, o) = (env.goal(), env.random_obstacles()[0].center());
    let expect = [g[0] - p[0], g[1] - p[1], o[0] - p[0], o[1] - p[1]];
    for (k, e) in expect.iter().enumerate() {
        assert!(
            (f64::from(obs[4 + k]) - e).abs() < 1e-5,
            "{k}: {} vs {e}",
            obs[4 + k]
        );
    }
    check_env(&mut env, 3).unwrap();
    cfg.normalize_obs = true;
    check_env(&mut KinoEnv::<2, Continuous>::new(cfg).unwrap(), 3).unwrap();
}

#[test]
fn resets_are_deterministic_under_a_seed() {
    for s in Scenario::ALL {
        let mut a = KinoEnv3::scenario(s).unwrap();
        let mut b = KinoEnv3::scenario(s).unwrap();
        let (oa, _) = a.reset(Some(42)).unwrap();
        let (ob, _) = b.reset(Some(42)).unwrap();
        assert_eq!(oa, ob);
        let (oc, _) = b.reset(Some(43)).unwrap();
        assert_eq!(oc == oa, s == Scenario::S1, "{s:?}");
    }
}

#[test]
fn check_env_passes_on_every_scenario() {
    for s in Scenario::ALL {
        check_env(&mut KinoEnv::<3, Discrete>::scenario(s).unwrap(), 1).unwrap();
        check_env(&mut KinoEnv::<2, Discrete>::scenario(s).unwrap(), 2).unwrap();
        check_env(&mut KinoEnv::<3, Continuous>::scenario(s).unwrap(), 3).unwrap();
        check_env(&mut KinoEnv::<2, Continuous>::scenario(s).unwrap(), 4).unwrap();
    }
    for name in kestrel_di::DISCRETE_ENV_NAMES {
        check_env(&mut kestrel_di::make_discrete(name).unwrap(), 5).unwrap();
    }
    for name in kestrel_di::CONTINUOUS_ENV_NAMES {
        check_env(&mut kestrel_di::make_continuous(name).unwrap(), 6).unwrap();
    }
}

#[test]
fn reset_overrides_are_checked() {
    let mut env = KinoEnv3::scenario(Scenario::S3).unwrap();
    let inside = ResetOptions {
        start: Some(StartSpec::Fixed {
            state: State::at_rest([3.0, 3.0, 3.0]),
        }),
        goal: None,
    };
    assert!(matches!(
        env.reset_with(Some(0), &inside),
        Err(EnvError::Invalid(_))
    ));
    let fast = ResetOptions {
        start: Some(StartSpec::Random { max_speed: 5.0 }),
        goal: None,
    };
    assert!(matches!(
        env.reset_with(Some(0), &fast),
        Err(EnvError::Config(_))
    ));
    assert_eq!(env.step(&0), Err(EnvError::NeedsReset));
    let pinned = ResetOptions {
        start: None,
        goal: Some(GoalSpec::Fixed {
            center: [5.0, 5.0, 5.0],
        }),
    };
    env.reset_with(Some(0), &pinned).unwrap();
    assert_eq!(env.goal(), [5.0, 5.0, 5.0]);
}

/// A hand-written planner: per axis, the acceleration a PD law asks for toward the
/// goal; apply the axis with the largest demand.
fn pd_policy<const D: usize>(obs: &[f32], goal: [f64; D]) -> usize {
    let mut best = (0, 0.0f64);
    for i in 0..D {
        let want = 1.0 * (goal[i] - f64::from(obs[i])) - 2.0 * f64::from(obs[D + i]);
        if want.abs() > best.1.abs() {
            best = (i, want);
        }
    }
    2 * best.0 + usize::from(best.1 < 0.0)
}

#[test]
fn benchmark_reports_instances_that_replay_identically() {
    let cfg = Scenario::S1.config::<2>().unwrap();
    let spec = BenchmarkSpec::new(40, 9);
    let report = run_discrete(&cfg, &spec, |obs| pd_policy::<2>(obs, [9.0, 9.0])).unwrap();
    assert_eq!(report.instances.len(), 40);
    // Replay each instance by hand through the env with the documented seeds.
    let mut env = KinoEnv2::new(cfg.clone()).unwrap();
    let root = kestrel_core::SeedStream::new(9);
    let opts = ResetOptions {
        start: Some(StartSpec::Random { max_speed: 0.0 }),
        goal: None,
    };
    let mut starts = Vec::new();
    for (i, inst) in report.instances.iter().enumerate() {
        let (mut obs, _) = env
            .reset_with(Some(root.index(i as u64).root()), &opts)
            .unwrap();
        assert_eq!(env.state().v, [0.0, 0.0]);
        assert_eq!(env.state().p, inst.start);
        let mut steps = 0;
        let success = loop {
            let step = env.step(&pd_policy::<2>(&obs, [9.0, 9.0])).unwrap();
            steps += 1;
            obs = step.obs;
            if step.terminated || step.truncated {
                break step.info.success().unwrap();
            }
        };
        assert_eq!((success, steps), (inst.success(), inst.steps));
        assert_eq!(inst.goal, [9.0, 9.0]);
        starts.push(inst.start);
    }
    starts.dedup();
    assert_eq!(starts.len(), 40);
    // The PD planner solves the empty 2-D scenario from most starts.
    assert!(report.success_rate() > 0.5, "{}", report.success_rate());
    // The SVG success map draws every start once, in the colour of its outcome.
    let svg = report.success_map_svg(&SuccessMapOptions::titled("S1 <2-D>"));
    assert!(svg.starts_with("<svg") && svg.trim_end().ends_with("</svg>"));
    assert_eq!(svg.matches(r#"class="ok""#).count(), report.successes());
    assert_eq!(
        svg.matches(r#"class="fail""#).count(),
        40 - report.successes()
    );
    assert_eq!(
        svg.matches(r##"fill="#1f77b4" fill-opacity"##).count(),
        report.successes()
    );
    assert_eq!(svg.matches(r#"class="goal""#).count(), 1);
    assert!(svg.contains("S1 &lt;2-D&gt;"));
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("map.svg");
    report
        .write_success_map(&path, &SuccessMapOptions::default())
        .unwrap();
    assert!(std::fs::read_to_string(&path).unwrap().contains("<circle"));
}

#[test]
fn continuous_benchmark_with_scenario_4_obstacles() {
    let cfg = Scenario::S4.config::<3>().unwrap();
    let spec = BenchmarkSpec::new(10, 1);
    // Push +x always: every instance ends in a violation (a wall, the obstacle) or, if
    // the goal lies on the way, in the goal; none runs out of time.
    let report = run_continuous(&cfg, &spec, |_| vec![1.0, 0.0, 0.0]).unwrap();
    assert_eq!(report.instances.len(), 10);
    for inst in &report.instances {
        assert_eq!(inst.random_obstacles.len(), 1);
        assert_ne!(inst.outcome, Outcome::TimeLimit);
    }
    let svg = report.success_map_svg(&SuccessMapOptions::default().with_axes(0, 2));
    assert_eq!(
        svg.matches("<circle").count(),
        10 + usize::from(report.instances.windows(2).all(|w| w[0].goal == w[1].goal))
    );
    let iso = report.success_map_svg(&SuccessMapOptions::titled("S4").isometric());
    assert_eq!(
        iso.matches(r#"class="ok""#).count() + iso.matches(r#"class="fail""#).count(),
        10
    );
    // 12 edges of the workspace cube; scenario 4 has no fixed obstacles.
    assert_eq!(iso.matches('M').count(), 12);
    // A policy that returns a malformed action is an error, not a panic.
    assert!(run_continuous(&cfg, &spec, |_| vec![0.0]).is_err());
    let fixed_goal = BenchmarkSpec::new(5, 2).with_goal(GoalSpec::Fixed {
        center: [5.0, 5.0, 9.0],
    });
    let report = run_discrete(&Scenario::S2.config::<3>().unwrap(), &fixed_goal, |_| 4).unwrap();
    assert!(report.instances.iter().all(|i| i.goal == [5.0, 5.0, 9.0]));
}

mod eq3_property {
    use super::*;
    use proptest::prelude::*;

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(96))]

        /// In scenario 3 (3-D), from arbitrary valid states, every action's reward equals
        /// eq. 3 evaluated independently: the closed-form next state, validity by dense
        /// sampling of the step's path against the workspace, the four boxes and the speed
        /// bound, and the distance to the goal centre. Ambiguous (grazing) steps are skipped.
        #[test]
        fn rewards_equal_eq3(
            p in prop::collection::vec(0.0f64..10.0, 3),
            v in prop::collection::vec(-2.0f64..2.0, 3),
            g in prop::collection::vec(0.5f64..9.5, 3),
            action in 0usize..6,
        ) {
            let (p, v, g) = ([p[0], p[1], p[2]], [v[0], v[1], v[2]], [g[0], g[1], g[2]]);
            let mut cfg: KinoConfig<3> = Scenario::S3.config().unwrap();
            let boxes: Vec<Aabb<3>> = cfg.obstacles.iter().map(|o| match o {
                Obstacle::Box(b) => *b,
                _ => unreachable!("scenario 3 has boxes"),
            }).collect();
            prop_assume!(boxes.iter().all(|b| b.distance(&p) > 0.0 && b.distance(&g) > 0.5));
            cfg.start = StartSpec::Fixed { state: State::new(p, v) };
            cfg.goal = GoalSpec::Fixed { center: g };
            let mut env = KinoEnv3::new(cfg).unwrap();
            env.reset(Some(0)).unwrap();
            let step = env.step(&action).unwrap();

            let mut a = [0.0; 3];
            a[action / 2] = if action % 2 == 0 { 1.0 } else { -1.0 };
            let dt = 0.1;
            let at = |t: f64| -> [f64; 3] {
                let mut q = [0.0; 3];
                for i in 0..3 {
                    q[i] = p[i] + v[i] * t + 0.5 * a[i] * t * t;
                }
                q
            };
            let n = 2000;
            let (mut outside, mut inside_box, mut margin) = (false, false, f64::INFINITY);
            for k in 0..=n {
                let q = at(dt * k as f64 / n as f64);
                for i in 0..3 {
                    outside |= q[i] < 0.0 || q[i] > 10.0;
                    margin = margin.min(q[i].abs().min((10.0 - q[i]).abs()));
                }
                for b in &boxes {
                    inside_box |= b.contains(&q);
                    margin = margin.min(b.distance(&q));
                }
            }
            let v1: Vec<f64> = (0..3).map(|i| v[i] + a[i] * dt).collect();
            let too_fast = v1.iter().any(|x| x.abs() > 2.0 + 1e-9);
            let step_len = (3.0f64.sqrt() * 2.0 + 1.0 * dt) * 0.5 * dt / n as f64;
            let q1 = at(dt);
            let d = ((q1[0] - g[0]).powi(2) + (q1[1] - g[1]).powi(2) + (q1[2] - g[2]).powi(2)).sqrt();
            if outside || inside_box || too_fast {
                prop_assert_eq!(step.reward, -1000.0);
                prop_assert!(step.terminated);
            } else if margin > step_len + 1e-6 {
                let expected = if d <= 0.5 { 1000.0 } else { -d };
                prop_assert!((step.reward - expected).abs() < 1e-9, "{} vs {}", step.reward, expected);
                prop_assert_eq!(step.terminated, d <= 0.5);
            }
        }
    }
}
