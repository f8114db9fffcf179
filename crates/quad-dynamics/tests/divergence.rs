//! A policy that spins the drone past the simulator's body-rate bound crashes: the episode
//! ends as a crash (terminated, the crash reward, `crashed` and `diverged` set in its
//! `Info`), and `step` never returns an error for it, so a training run goes on.

use kestrel_core::{Env, Info};
use kestrel_quad::target::{CRASHED, DIVERGED};
use kestrel_quad::{CrazyflieHoverEnv, HoverConfig, QuadTargetConfig, QuadTargetEnv};

/// Steps `env` with `action` until the episode ends; returns the last step's reward,
/// terminated flag and info, and the number of steps.
fn run_to_end<E: Env<Obs = Vec<f32>, Action = Vec<f32>>>(
    env: &mut E,
    action: &[f32],
) -> (f64, bool, Info, usize) {
    env.reset(Some(3)).unwrap();
    for t in 1..=100_000 {
        let s = env
            .step(&action.to_vec())
            .unwrap_or_else(|e| panic!("step {t}: {e}"));
        if s.done() {
            return (s.reward, s.terminated, s.info, t);
        }
    }
    panic!("the episode did not end");
}

/// Every sign pattern of full rotor commands, one of which is a pure yaw torque.
fn patterns() -> Vec<[f32; 4]> {
    (0..16)
        .map(|m| std::array::from_fn(|i| if m >> i & 1 == 1 { 1.0 } else { -1.0 }))
        .collect()
}

#[test]
fn quad_target_ends_a_diverging_episode_as_a_crash() {
    let cfg = QuadTargetConfig::default();
    let mut seen = 0;
    for a in patterns() {
        let mut env = QuadTargetEnv::new(cfg).unwrap();
        let (reward, terminated, info, _) = run_to_end(&mut env, &a);
        if info.flag(DIVERGED) == Some(true) {
            seen += 1;
            assert!(terminated, "{a:?}");
            assert_eq!(info.flag(CRASHED), Some(true), "{a:?}");
            assert_eq!(reward, cfg.crash_reward, "{a:?}");
            assert_eq!(info.success(), Some(false));
        }
    }
    assert!(seen > 0, "no pattern reached the body-rate bound");
}

#[test]
fn crazyflie_hover_ends_a_diverging_episode_as_a_crash() {
    // The env ends an episode at its own body-rate bound, and sets the simulator's at 4
    // times that (at least 100 rad/s), so a policy meets the env's first. A start that
    // already spins past the simulator's bound (up to 90 rad/s per axis, with the env's
    // bound at 25 so the simulator's is 100) diverges on the first step: the path a
    // non-finite state would take too.
    let mut cfg = HoverConfig::default();
    cfg.max_body_rate = 25.0;
    cfg.init_rates = 90.0;
    let mut seen = 0;
    for a in patterns() {
        let mut env = CrazyflieHoverEnv::new(cfg).unwrap();
        let (reward, terminated, info, _) = run_to_end(&mut env, &a);
        if info.flag(DIVERGED) == Some(true) {
            seen += 1;
            assert!(terminated && info.flag(CRASHED) == Some(true), "{a:?}");
            assert_eq!(reward, cfg.crash_reward, "{a:?}");
        }
    }
    assert!(seen > 0, "no pattern reached the body-rate bound");
}
