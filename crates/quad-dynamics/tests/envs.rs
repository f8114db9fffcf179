//! The `quad-target` and `quad-hover-crazyflie` tasks.

use kestrel_core::{Env, EnvError, Info, check_env};
use kestrel_quad::target::{CRASHED, EPISODE_RMSE, TRACKING_ERROR, TRACKING_RMSE};
use kestrel_quad::{
    CommandPolicy, CrazyflieHoverEnv, HoverConfig, QuadSim, QuadState, QuadTargetConfig,
    QuadTargetEnv, RotorMapping, SimConfig, evaluate_pid_on_hover, evaluate_pid_on_target,
    seed_quadcopter,
};
use nalgebra::Vector3;

#[test]
fn both_tasks_pass_check_env() {
    for seed in [0, 1, 2] {
        check_env(&mut QuadTargetEnv::paper(), seed).unwrap();
        check_env(&mut CrazyflieHoverEnv::standard(), seed).unwrap();
    }
    let mut c = QuadTargetConfig::default();
    c.start_position_noise = 0.3;
    c.start_attitude_noise = 0.1;
    check_env(&mut QuadTargetEnv::new(c).unwrap(), 3).unwrap();
    check_env(
        &mut QuadTargetEnv::new(QuadTargetConfig::around_hover()).unwrap(),
        4,
    )
    .unwrap();
}

#[test]
fn every_named_env_builds_and_passes_check_env() {
    for name in kestrel_quad::ENV_NAMES {
        let mut env = kestrel_quad::make_env(name).unwrap_or_else(|| panic!("{name}"));
        check_env(&mut env, 0).unwrap_or_else(|e| panic!("{name}: {e}"));
        if !name.starts_with("quad-hover-crazyflie") {
            assert!(QuadTargetConfig::named(name).is_some(), "{name}");
        }
    }
}

#[test]
fn around_hover_zero_action_hovers_and_full_authority_is_the_stated_thrust() {
    let params = seed_quadcopter();
    // ω_hover = √(m·g / 4k_t) = √(1.25·9.81 / (4·2.98e-5)) = 320.73.
    let w_h = (1.25f64 * 9.81 / (4.0 * 2.98e-5)).sqrt();
    let m = RotorMapping::AroundHover { authority: 0.1 };
    assert!((m.speed(0.0, &params) - w_h).abs() < 1e-9);
    assert!((m.speed(1.0, &params) - 1.1 * w_h).abs() < 1e-9);
    assert!((m.speed(-0.5, &params) - 0.95 * w_h).abs() < 1e-9);
    // The paper's mapping puts hover at 2·320.73/900 − 1 = −0.2873.
    let a_h = RotorMapping::Range.normalize(w_h, &params);
    assert!((f64::from(a_h) + 0.28727).abs() < 1e-4, "{a_h}");
    for a in [-1.0f32, -0.3, 0.0, 0.7, 1.0] {
        for mapping in [m, RotorMapping::Range] {
            let back = mapping.normalize(mapping.speed(f64::from(a), &params), &params);
            assert!((back - a).abs() < 1e-6, "{mapping:?} {a} -> {back}");
        }
    }
    // Zero action: thrust equals the weight, no torque, so the drone stays at its start
    // for the whole episode and the episode ends truncated, not crashed.
    let mut env = QuadTargetEnv::new(QuadTargetConfig::around_hover()).unwrap();
    env.reset(Some(0)).unwrap();
    let last = loop {
        let s = env.step(&vec![0.0; 4]).unwrap();
        if s.done() {
            break s;
        }
    };
    assert!(last.truncated && !last.terminated);
    assert!((env.state().position - Vector3::new(0.0, 0.0, 1.0)).norm() < 1e-6);
    // Full authority on all four: thrust 1.21 mg, so a_z = 0.21·g less drag; after 1 s
    // (33 agent steps of 30 ms = 0.99 s) z − 1 ≈ ½·0.21·9.81·0.99² = 1.01 m without drag;
    // the drag (0.15/1.25 = 0.12 per s) takes about 4% off that.
    env.reset(Some(0)).unwrap();
    for _ in 0..33 {
        env.step(&vec![1.0; 4]).unwrap();
    }
    let dz = env.state().position.z - 1.0;
    let no_drag = 0.5 * 0.21 * 9.81 * 0.99f64.powi(2);
    assert!(dz < no_drag && dz > 0.9 * no_drag, "{dz} vs {no_drag}");
}

#[test]
fn body_rates_are_appended_to_each_stacked_state() {
    let mut plain = QuadTargetEnv::paper();
    let mut rates = QuadTargetEnv::new(QuadTargetConfig::default().with_body_rates(true)).unwrap();
    assert_eq!(rates.observation_space().flat_dim(), 45);
    check_env(&mut rates, 5).unwrap();
    let (o, _) = rates.reset(Some(0)).unwrap();
    plain.reset(Some(0)).unwrap();
    assert_eq!(o.len(), 45);
    assert!(o[12..15].iter().all(|&w| w == 0.0), "at rest: {o:?}");
    // A roll differential (rotor 2 fast, rotor 4 slow) spins the drone about x: the rates
    // of each slot are the simulator's, and the rest of the slot is eq. 29's.
    let a = vec![-0.2, 0.0, -0.2, -0.4];
    let p = plain.step(&a).unwrap();
    let r = rates.step(&a).unwrap();
    for k in 0..3 {
        assert_eq!(r.obs[15 * k..15 * k + 12], p.obs[12 * k..12 * k + 12]);
    }
    let w = rates.state().body_rates;
    close(&r.obs[42..45], &[w.x as f32, w.y as f32, w.z as f32]);
    assert!(w.x.abs() > 0.1, "{w:?}");
    assert_eq!(r.reward, p.reward);
}

#[test]
fn the_linear_distance_term_subtracts_w_times_the_distance() {
    let mut paper = QuadTargetEnv::new(QuadTargetConfig::around_hover()).unwrap();
    let mut c = QuadTargetConfig::around_hover();
    c.linear_distance_weight = 0.05;
    let mut linear = QuadTargetEnv::new(c).unwrap();
    paper.reset(Some(1)).unwrap();
    linear.reset(Some(1)).unwrap();
    for t in 0..60 {
        let a = vec![0.5, 0.5, 0.5, 0.5 - 0.01 * (t % 3) as f32];
        let (p, l) = (paper.step(&a).unwrap(), linear.step(&a).unwrap());
        let d = p.info.get(TRACKING_ERROR).unwrap();
        // The start is 9 m below the target: the climb brings d down from 9.
        assert!(d > 0.0 && d < 9.0);
        assert!((p.reward - l.reward - 0.05 * d).abs() < 1e-12, "step {t}");
        assert_eq!(p.obs, l.obs);
    }
    c.linear_distance_weight = -1.0;
    assert!(QuadTargetEnv::new(c).is_err());
}

#[test]
fn the_precision_bonus_adds_b_exp_of_minus_d_over_sigma_squared() {
    let mut paper = QuadTargetEnv::new(QuadTargetConfig::around_hover()).unwrap();
    let mut c = QuadTargetConfig::around_hover();
    (c.precision_bonus, c.precision_scale) = (0.7, 2.0);
    let mut bonus = QuadTargetEnv::new(c).unwrap();
    paper.reset(Some(2)).unwrap();
    bonus.reset(Some(2)).unwrap();
    for _ in 0..40 {
        let a = vec![0.6, 0.6, 0.6, 0.6];
        let (p, b) = (paper.step(&a).unwrap(), bonus.step(&a).unwrap());
        let d = p.info.get(TRACKING_ERROR).unwrap();
        let want = 0.7 * (-(d / 2.0) * (d / 2.0)).exp();
        assert!((b.reward - p.reward - want).abs() < 1e-12);
        assert_eq!(p.obs, b.obs);
    }
    // Older configs without the fields read as the paper's (no bonus, σ = 1).
    let mut old = toml::Value::try_from(QuadTargetConfig::default()).unwrap();
    let t = old.as_table_mut().unwrap();
    t.remove("precision_bonus");
    t.remove("precision_scale");
    let back: QuadTargetConfig = old.try_into().unwrap();
    assert_eq!(back, QuadTargetConfig::default());
    c.precision_scale = 0.0;
    assert!(QuadTargetEnv::new(c).is_err());
    c.precision_scale = 1.0;
    c.precision_bonus = f64::NAN;
    assert!(QuadTargetEnv::new(c).is_err());
}

#[test]
fn the_alive_bonus_adds_c_to_every_step_but_the_crash() {
    let mut paper = QuadTargetEnv::new(QuadTargetConfig::default()).unwrap();
    let mut c = QuadTargetConfig::default();
    c.alive_bonus = 2.5;
    let mut alive = QuadTargetEnv::new(c).unwrap();
    paper.reset(Some(4)).unwrap();
    alive.reset(Some(4)).unwrap();
    // Rotors off (the paper's mapping): a free fall that ends in a crash within a second.
    let off = vec![-1.0; 4];
    for t in 0.. {
        let (p, a) = (paper.step(&off).unwrap(), alive.step(&off).unwrap());
        assert_eq!(p.obs, a.obs);
        if p.terminated {
            assert!(a.terminated);
            assert_eq!((p.reward, a.reward), (-100.0, -100.0), "step {t}");
            break;
        }
        assert!((a.reward - p.reward - 2.5).abs() < 1e-12, "step {t}");
        assert!(t < 100, "no crash");
    }
    let mut old = toml::Value::try_from(QuadTargetConfig::default()).unwrap();
    old.as_table_mut().unwrap().remove("alive_bonus");
    let back: QuadTargetConfig = old.try_into().unwrap();
    assert_eq!(back, QuadTargetConfig::default());
    c.alive_bonus = -1.0;
    assert!(QuadTargetEnv::new(c).is_err());
}

#[test]
fn the_relative_observation_is_the_absolute_one_minus_the_target() {
    let mut base = QuadTargetConfig::around_hover();
    base.start_position_noise = 0.4;
    let mut c = base;
    c.observe_relative = true;
    let (mut abs, mut rel) = (
        QuadTargetEnv::new(base).unwrap(),
        QuadTargetEnv::new(c).unwrap(),
    );
    let (oa, _) = abs.reset(Some(6)).unwrap();
    let (or, _) = rel.reset(Some(6)).unwrap();
    let slot = 12;
    let check = |oa: &[f32], or: &[f32]| {
        for k in 0..oa.len() / slot {
            for i in 0..slot {
                let (a, r) = (oa[k * slot + i], or[k * slot + i]);
                let want = if i < 3 { a - base.target[i] as f32 } else { a };
                assert!(
                    (r - want).abs() < 1e-5,
                    "slot {k}, element {i}: {r} vs {want}"
                );
            }
        }
    };
    check(&oa, &or);
    for _ in 0..30 {
        let a = vec![0.3, 0.2, 0.3, 0.2];
        let (sa, sr) = (abs.step(&a).unwrap(), rel.step(&a).unwrap());
        check(&sa.obs, &sr.obs);
        assert_eq!(sa.reward, sr.reward);
    }
    // At the start, 9 m below the target: z − z* ≈ −9.
    assert!((or[2] + 9.0).abs() < 0.5, "{}", or[2]);
}

#[test]
fn around_hover_authority_is_validated() {
    for bad in [0.0, -0.1, 1.5, f64::NAN] {
        let c = QuadTargetConfig::default()
            .with_rotor_mapping(RotorMapping::AroundHover { authority: bad });
        let err = QuadTargetEnv::new(c).unwrap_err().to_string();
        assert!(err.contains("authority"), "{err}");
    }
}

fn eq29(s: &QuadState) -> [f32; 12] {
    let (r, p, y) = s.euler_angles();
    [
        s.position.x,
        s.position.y,
        s.position.z,
        r.sin(),
        r.cos(),
        p.sin(),
        p.cos(),
        y.sin(),
        y.cos(),
        s.velocity.x,
        s.velocity.y,
        s.velocity.z,
    ]
    .map(|v| v as f32)
}

fn close(a: &[f32], b: &[f32]) {
    assert_eq!(a.len(), b.len());
    for (x, y) in a.iter().zip(b) {
        assert!((x - y).abs() <= 1e-6, "{a:?} vs {b:?}");
    }
}

#[test]
fn target_observation_is_three_stacked_eq29_states() {
    let mut env = QuadTargetEnv::paper();
    let (obs, info) = env.reset(Some(7)).unwrap();
    let start = [0.0, 0.0, 1.0, 0.0, 1.0, 0.0, 1.0, 0.0, 1.0, 0.0, 0.0, 0.0];
    assert_eq!(obs.len(), 36);
    for k in 0..3 {
        assert_eq!(obs[12 * k..12 * (k + 1)], start);
    }
    assert_eq!(info.get(TRACKING_ERROR), Some(9.0));
    // The same physics, stepped by hand, fills the three slots in order.
    let action = vec![0.2f32, -0.1, 0.3, 0.0];
    let omega: [f64; 4] = std::array::from_fn(|i| (f64::from(action[i]) + 1.0) * 450.0);
    let sim = QuadSim::new(seed_quadcopter(), SimConfig::default()).unwrap();
    let mut s = QuadState::at_rest(Vector3::new(0.0, 0.0, 1.0));
    let step = env.step(&action).unwrap();
    for k in 0..3 {
        sim.step(&mut s, &omega).unwrap();
        close(&step.obs[12 * k..12 * (k + 1)], &eq29(&s));
    }
    // Reward eq. 31–35 at the final state.
    let (r, p, y) = s.euler_angles();
    let d = (s.position - Vector3::new(0.0, 0.0, 10.0)).norm();
    let a = (r * r + p * p + y * y).sqrt();
    assert_eq!(step.reward, (1.0 - (0.004 * d * d + 0.008 * a)).tanh());
    assert_eq!(step.info.get(TRACKING_ERROR), Some(d));
    assert!(!step.done());
}

#[test]
fn zero_thrust_crashes_with_minus_100() {
    let mut env = QuadTargetEnv::paper();
    env.reset(Some(0)).unwrap();
    let mut steps = 0;
    let last = loop {
        steps += 1;
        let s = env.step(&vec![-1.0; 4]).unwrap();
        if s.done() {
            break s;
        }
        assert!(s.reward > 0.0);
    };
    // Free fall from 1 m to 0.15 m takes √(2·0.85/9.81) ≈ 0.416 s (with drag, a bit more):
    // the 42nd physics step, the last one of agent step 14.
    let sim = QuadSim::new(seed_quadcopter(), SimConfig::default()).unwrap();
    let mut s = QuadState::at_rest(Vector3::new(0.0, 0.0, 1.0));
    let mut k = 0;
    while s.position.z >= 0.15 {
        sim.step(&mut s, &[0.0; 4]).unwrap();
        k += 1;
    }
    assert_eq!(k, 42);
    assert_eq!(steps, 14);
    close(&last.obs[24..36], &eq29(&s));
    assert!(last.terminated && !last.truncated);
    assert_eq!(last.reward, -100.0);
    assert_eq!(last.info.success(), Some(false));
    assert_eq!(last.info.flag(CRASHED), Some(true));
    // A start at 0.1506 m crashes in the 2nd physics step: slot 3 repeats slot 2.
    let mut c = QuadTargetConfig::default();
    c.start = [0.0, 0.0, 0.1506];
    let mut low = QuadTargetEnv::new(c).unwrap();
    low.reset(Some(0)).unwrap();
    let s = low.step(&vec![-1.0; 4]).unwrap();
    assert!(s.terminated);
    assert!(s.obs[2] >= 0.15 && s.obs[14] < 0.15);
    assert_eq!(s.obs[24..36], s.obs[12..24]);
    assert_eq!(env.step(&vec![0.0; 4]), Err(EnvError::NeedsReset));
}

#[test]
fn roll_differential_crashes_on_tilt() {
    let mut env = QuadTargetEnv::paper();
    env.reset(None).unwrap();
    // + layout: rotor 1 fast, rotor 3 slow → positive roll past π/3.
    let last = loop {
        let s = env.step(&vec![-0.2, 0.0, -0.2, -0.4]).unwrap();
        if s.done() {
            break s;
        }
    };
    assert!(last.terminated && last.reward == -100.0);
    let (roll, _, _) = env.state().euler_angles();
    assert!(roll > std::f64::consts::FRAC_PI_3 && env.state().position.z > 0.15);
}

#[test]
fn malformed_actions_are_rejected_or_clipped() {
    let mut env = QuadTargetEnv::paper();
    assert_eq!(env.step(&vec![0.0; 4]), Err(EnvError::NeedsReset));
    env.reset(Some(0)).unwrap();
    assert_eq!(
        env.step(&vec![0.0; 3]),
        Err(EnvError::ActionShape {
            expected: 4,
            got: 3
        })
    );
    assert!(matches!(
        env.step(&vec![0.0, f32::NAN, 0.0, 0.0]),
        Err(EnvError::NonFiniteAction { index: 1, .. })
    ));
    assert!(matches!(
        env.step(&vec![0.0, 0.0, 1.5, 0.0]),
        Err(EnvError::ActionOutOfBounds { index: 2, .. })
    ));
    let mut c = QuadTargetConfig::default();
    c.action_policy = CommandPolicy::Clip;
    let mut clip = QuadTargetEnv::new(c).unwrap();
    clip.reset(Some(0)).unwrap();
    let a = clip.step(&vec![2.0, -3.0, 1.0, 0.0]).unwrap();
    env.reset(Some(0)).unwrap();
    let b = env.step(&vec![1.0, -1.0, 1.0, 0.0]).unwrap();
    assert_eq!(a, b);
    let mut hover = CrazyflieHoverEnv::standard();
    hover.reset(Some(0)).unwrap();
    assert!(hover.step(&vec![0.0; 5]).is_err());
    assert!(hover.step(&vec![f32::INFINITY, 0.0, 0.0, 0.0]).is_err());
}

#[test]
fn pid_baseline_on_quad_target() {
    // The paper's fixed start (deterministic: every episode is the same) and a randomized
    // start (±0.5 m per axis, ±10° per angle), 100 episodes each.
    let mut env = QuadTargetEnv::paper();
    let paper = evaluate_pid_on_target(&mut env, 100, 0).unwrap();
    let mut c = QuadTargetConfig::default();
    c.start_position_noise = 0.5;
    c.start_attitude_noise = 10f64.to_radians();
    let mut env = QuadTargetEnv::new(c).unwrap();
    let random = evaluate_pid_on_target(&mut env, 100, 0).unwrap();
    println!("PID on quad-target, paper start: {paper:?}");
    println!("PID on quad-target, randomized start: {random:?}");
    for r in [paper, random] {
        assert_eq!(r.episodes, 100);
        assert!(r.success_rate >= 0.95, "{r:?}");
        assert!(r.tracking_rmse < 0.05, "{r:?}");
        // The climb of 9 m dominates the whole-episode RMSE.
        assert!(r.episode_rmse > 1.0 && r.episode_rmse < 4.0, "{r:?}");
    }
}

#[test]
fn target_episode_is_truncated_at_15_s_with_success() {
    let mut env = QuadTargetEnv::paper();
    assert_eq!(env.max_episode_steps(), 500);
    let mut agent = kestrel_quad::PidAgent::new(&env.config().params, env.agent_dt()).unwrap();
    env.reset(Some(0)).unwrap();
    let mut n = 0;
    let last = loop {
        n += 1;
        let a = agent.act(env.state(), &env.target());
        let s = env.step(&a).unwrap();
        if s.done() {
            break s;
        }
        assert!(s.info.success().is_none());
    };
    assert_eq!(n, 500);
    assert!(last.truncated && !last.terminated);
    assert_eq!(last.info.success(), Some(true));
    assert!(last.info.get(TRACKING_RMSE).unwrap() < 0.05);
    assert!(last.info.get(EPISODE_RMSE).unwrap() > 1.0);
    // A target placed out of reach within 15 s is a failure without a crash.
    let mut c = QuadTargetConfig::default();
    c.target = [0.0, 0.0, 60.0];
    let mut far = QuadTargetEnv::new(c).unwrap();
    far.reset(Some(0)).unwrap();
    agent.reset();
    let last = loop {
        let a = agent.act(far.state(), &far.target());
        let s = far.step(&a).unwrap();
        if s.done() {
            break s;
        }
    };
    assert!(last.truncated);
    assert_eq!(last.info.success(), Some(false));
    assert_eq!(last.info.flag(CRASHED), Some(false));
}

#[test]
fn hover_resets_are_seeded_and_randomized() {
    let mut env = CrazyflieHoverEnv::standard();
    let (a, _) = env.reset(Some(5)).unwrap();
    let (b, _) = env.reset(Some(5)).unwrap();
    let (c, _) = env.reset(Some(6)).unwrap();
    let (d, _) = env.reset(None).unwrap();
    assert_eq!(a, b);
    assert_ne!(a, c);
    assert_ne!(c, d);
    assert_eq!(a.len(), 22);
    let cfg = HoverConfig::default();
    for _ in 0..50 {
        env.reset(None).unwrap();
        let s = env.state();
        let e = s.position - env.target();
        assert!(e.amax() <= cfg.init_position);
        let (r, p, _) = s.euler_angles();
        assert!(r.abs() <= cfg.init_tilt + 1e-9 && p.abs() <= cfg.init_tilt + 1e-9);
    }
}

#[test]
fn hover_reward_is_highest_at_the_set_point() {
    let mut c = HoverConfig::default();
    c.init_position = 0.0;
    c.init_velocity = 0.0;
    c.init_tilt = 0.0;
    c.init_yaw = 0.0;
    c.init_rates = 0.0;
    let mut env = CrazyflieHoverEnv::new(c).unwrap();
    env.reset(Some(0)).unwrap();
    let hover = env.action_for(&[c.params.hover_omega(); 4]);
    let s = env.step(&hover).unwrap();
    // At the set point with the hover action every cost term is (nearly) zero.
    assert!((s.reward - 1.0).abs() < 1e-6, "{}", s.reward);
    assert!(s.obs[..3].iter().all(|v| v.abs() < 1e-6));
    c.init_position = 0.5;
    let mut off = CrazyflieHoverEnv::new(c).unwrap();
    off.reset(Some(0)).unwrap();
    let e2 = (off.state().position - off.target()).norm_squared();
    let s = off.step(&hover).unwrap();
    assert!(s.reward < 1.0 - 0.9 * e2);
}

#[test]
fn hover_action_repeat_holds_each_action_for_that_many_physics_steps() {
    // One decision of the repeat-2 env is two physics steps of the repeat-1 env under the
    // same command: the same state, the same previous action, half the decisions.
    let mut c = HoverConfig::default();
    c.action_repeat = 2;
    let mut held = CrazyflieHoverEnv::new(c).unwrap();
    let mut fine = CrazyflieHoverEnv::standard();
    let (o1, _) = held.reset(Some(3)).unwrap();
    let (o2, _) = fine.reset(Some(3)).unwrap();
    assert_eq!(o1, o2);
    assert_eq!(held.max_episode_steps(), 250);
    assert_eq!(fine.max_episode_steps(), 500);
    let hover = held.action_for(&[c.params.hover_omega() * 1.01; 4]);
    let mut decisions = 0;
    let last = loop {
        let s = held.step(&hover).unwrap();
        let mut f = fine.step(&hover).unwrap();
        // A crash on the first physics step ends the held decision there too.
        if !f.done() {
            f = fine.step(&hover).unwrap();
        }
        decisions += 1;
        assert_eq!(s.obs, f.obs);
        assert_eq!(held.state(), fine.state());
        assert_eq!((s.terminated, s.truncated), (f.terminated, f.truncated));
        assert_eq!(s.reward, f.reward);
        if s.done() {
            break s;
        }
    };
    assert!(decisions <= 250);
    assert_eq!(last.info.success(), Some(false));
    c.action_repeat = 0;
    assert!(CrazyflieHoverEnv::new(c).is_err());
}

#[test]
fn hover_linear_term_subtracts_w_times_the_distance_and_configs_parse_partially() {
    let c: HoverConfig = toml::from_str("position_linear = 2.0\ninit_yaw = 0.0").unwrap();
    assert_eq!((c.position_linear, c.init_yaw), (2.0, 0.0));
    assert_eq!(c.weights, HoverConfig::default().weights);
    assert!(toml::from_str::<HoverConfig>("position_linar = 2.0").is_err());
    let mut b = c;
    b.position_linear = 0.0;
    let mut base = CrazyflieHoverEnv::new(b).unwrap();
    let mut lin = CrazyflieHoverEnv::new(c).unwrap();
    base.reset(Some(9)).unwrap();
    lin.reset(Some(9)).unwrap();
    let a = vec![0.1, 0.1, 0.1, 0.1];
    let (sb, sl) = (base.step(&a).unwrap(), lin.step(&a).unwrap());
    assert_eq!(base.state(), lin.state());
    let d = (lin.state().position - lin.target()).norm();
    assert!((sb.reward - 2.0 * d - sl.reward).abs() < 1e-12);
    let mut bad = HoverConfig::default();
    bad.position_linear = -1.0;
    assert!(CrazyflieHoverEnv::new(bad).is_err());
}

#[test]
fn hover_precision_bonus_adds_b_exp_of_minus_d_over_sigma_squared() {
    let c: HoverConfig = toml::from_str("precision_bonus = 0.8\nprecision_scale = 0.2").unwrap();
    let mut base = CrazyflieHoverEnv::new(HoverConfig::default()).unwrap();
    let mut bonus = CrazyflieHoverEnv::new(c).unwrap();
    base.reset(Some(4)).unwrap();
    bonus.reset(Some(4)).unwrap();
    for _ in 0..20 {
        let a = vec![0.05, 0.05, 0.05, 0.05];
        let (sb, sp) = (base.step(&a).unwrap(), bonus.step(&a).unwrap());
        assert_eq!(base.state(), bonus.state());
        if sb.done() {
            break;
        }
        let d = (bonus.state().position - bonus.target()).norm();
        let want = 0.8 * (-(d / 0.2) * (d / 0.2)).exp();
        assert!((sp.reward - sb.reward - want).abs() < 1e-12);
    }
    for (b, sigma) in [
        (-1.0, 0.1),
        (f64::NAN, 0.1),
        (1.0, 0.0),
        (1.0, f64::INFINITY),
    ] {
        let mut bad = HoverConfig::default();
        (bad.precision_bonus, bad.precision_scale) = (b, sigma);
        assert!(CrazyflieHoverEnv::new(bad).is_err(), "{b} {sigma}");
    }
}

#[test]
fn pid_baseline_on_crazyflie_hover() {
    let mut env = CrazyflieHoverEnv::standard();
    let r = evaluate_pid_on_hover(&mut env, 100, 0).unwrap();
    println!("PID on quad-hover-crazyflie: {r:?}");
    assert!(r.success_rate >= 0.9, "{r:?}");
    // Random actions crash quickly.
    let mut env = CrazyflieHoverEnv::standard();
    env.reset(Some(1)).unwrap();
    let mut steps = 0;
    loop {
        steps += 1;
        let s = env.step(&vec![1.0, -1.0, 1.0, -1.0]).unwrap();
        if s.done() {
            assert!(s.terminated && s.info.success() == Some(false));
            assert_eq!(s.info.get(Info::SUCCESS), Some(0.0));
            break;
        }
    }
    assert!(steps < 100);
}

mod trig {
    use kestrel_quad::target::euler_sin_cos;
    use nalgebra::UnitQuaternion;
    use proptest::prelude::*;

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(256))]

        #[test]
        fn euler_sin_cos_matches_the_angles(w in -1.0f64..1.0, x in -1.0f64..1.0, y in -1.0f64..1.0, z in -1.0f64..1.0) {
            let q = nalgebra::Quaternion::new(w, x, y, z);
            prop_assume!(q.norm() > 1e-3);
            let q = UnitQuaternion::from_quaternion(q);
            let (r, p, yw) = q.euler_angles();
            let expect = [r.sin(), r.cos(), p.sin(), p.cos(), yw.sin(), yw.cos()];
            let got = euler_sin_cos(&q);
            for (a, b) in got.iter().zip(&expect) {
                prop_assert!((a - b).abs() < 1e-7, "{got:?} vs {expect:?}");
            }
        }
    }

    #[test]
    fn gimbal_lock_falls_back() {
        let q = UnitQuaternion::from_euler_angles(0.3, std::f64::consts::FRAC_PI_2, -0.2);
        let t = euler_sin_cos(&q);
        assert!((t[2] - 1.0).abs() < 1e-9 && t[3].abs() < 1e-6);
        assert!(t.iter().all(|v| v.is_finite()));
    }
}

/// Exploring starts fill the stated box (at rest, within ±10° of level) and reach both the
/// paper's start and the target's neighbourhood; `paper_start` gives back the fixed start.
#[test]
fn exploring_starts_fill_their_box_and_paper_start_undoes_them() {
    let c = QuadTargetConfig::named("quad-target-hover-rates-explore").unwrap();
    let mut env = QuadTargetEnv::new(c).unwrap();
    let (mut lo, mut hi) = ([f64::INFINITY; 3], [f64::NEG_INFINITY; 3]);
    let (mut near_start, mut near_target) = (0, 0);
    for seed in 0..2000 {
        env.reset(Some(seed)).unwrap();
        let s = env.state();
        assert_eq!(s.velocity, Vector3::zeros(), "seed {seed}");
        let (roll, pitch, yaw) = s.attitude.euler_angles();
        for a in [roll, pitch, yaw] {
            assert!(a.abs() <= 10f64.to_radians() + 1e-12, "seed {seed}: {a}");
        }
        let p = s.position;
        for k in 0..3 {
            lo[k] = lo[k].min(p[k]);
            hi[k] = hi[k].max(p[k]);
        }
        near_start += usize::from((p - Vector3::new(0.0, 0.0, 1.0)).norm() < 2.0);
        near_target += usize::from((p - env.target()).norm() < 2.0);
    }
    // The box x, y ∈ [−5.5, 5.5], z ∈ [1, 12]: 2000 uniform draws come within 0.05 m of
    // every face (a miss has probability (1 − 0.05/11)^2000 ≈ 1e-4 per face).
    let (box_lo, box_hi) = ([-5.5, -5.5, 1.0], [5.5, 5.5, 12.0]);
    for k in 0..3 {
        assert!(
            lo[k] >= box_lo[k] && lo[k] < box_lo[k] + 0.05,
            "axis {k}: {lo:?}"
        );
        assert!(
            hi[k] <= box_hi[k] && hi[k] > box_hi[k] - 0.05,
            "axis {k}: {hi:?}"
        );
    }
    // A 2 m ball is 33.5 m³ of the 1331 m³ box: 2.5%, about 50 of 2000 draws, around the
    // target; half of it lies inside around the start (z ≥ 1), about 25.
    assert!(
        (10..=45).contains(&near_start),
        "{near_start} near the start"
    );
    assert!(
        (30..=75).contains(&near_target),
        "{near_target} near the target"
    );

    let mut paper = QuadTargetEnv::new(c.paper_start()).unwrap();
    let reference = QuadTargetConfig::named("quad-target-hover-rates").unwrap();
    let mut fixed = QuadTargetEnv::new(reference).unwrap();
    for seed in [0, 9, 77] {
        assert_eq!(
            paper.reset(Some(seed)).unwrap().0,
            fixed.reset(Some(seed)).unwrap().0
        );
        assert_eq!(paper.state().position, Vector3::new(0.0, 0.0, 1.0));
    }
}

/// The `-r10` variant holds each action for 10 physics steps (0.1 s): ten stacked states of
/// 15 values, 150 agent steps per 15 s episode; one agent step reaches the state (and the
/// newest stacked observation) of ten agent steps of the same task with `action_repeat = 1`
/// and the same action.
#[test]
fn r10_holds_each_action_for_a_tenth_of_a_second() {
    let c = QuadTargetConfig::named("quad-target-hover-rates-explore-linear-r10").unwrap();
    let base = QuadTargetConfig::named("quad-target-hover-rates-explore-linear").unwrap();
    assert_eq!(c.action_repeat, 10);
    let mut env = QuadTargetEnv::new(c.paper_start()).unwrap();
    assert!((env.agent_dt() - 0.1).abs() < 1e-12);
    assert_eq!(env.max_episode_steps(), 150);
    assert_eq!(env.observation_space().flat_dim(), 150);
    let (obs, _) = env.reset(Some(1)).unwrap();
    assert_eq!(obs.len(), 150);
    let a = vec![0.5f32, 0.2, 0.5, 0.2];
    let step = env.step(&a).unwrap();
    // The 1-repeat version of the base task, stepped 10 times with the same action.
    let mut one = base.paper_start();
    one.action_repeat = 1;
    let mut fine = QuadTargetEnv::new(one).unwrap();
    fine.reset(Some(1)).unwrap();
    let mut last = Vec::new();
    for _ in 0..10 {
        last = fine.step(&a).unwrap().obs;
    }
    assert_eq!(env.state().position, fine.state().position);
    assert_eq!(&step.obs[135..], &last[..], "the newest stacked state");
    assert!(env.state().position.z > 1.0, "0.5/0.2 climbs");
}
