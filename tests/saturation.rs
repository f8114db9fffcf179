//! The failure issue 18 found: on `channel`, the actor of I-TD3 (and of TD3 and DDPG) moves to a
//! corner of the action box within a few thousand steps, where the tanh gradient vanishes
//! and the actor stops learning (every later evaluation returns the same 16 digits). Scaling
//! the state (`ChannelConfig::normalize_obs`) did not prevent it (91–100% of states at a
//! bound after 6000 steps, scaled or not); the `channel` presets' action penalty
//! (`action_l2 = 1`) does (0%). The test fails if an actor trained briefly with a `channel`
//! preset sits at the action bounds (|a| > 0.995, pre-tanh beyond ±3) for 10% of states,
//! and it checks that the paper's configuration still shows the failure.

use kestrel_ac::{ddpg, itd3};
use kestrel_core::{Env, TrainOptions};
use kestrel_corridor::{Channel, ChannelConfig};

/// Observations the actor meets: random-action rollouts from 40 seeded starts.
fn states(cfg: &ChannelConfig) -> Vec<Vec<f32>> {
    let mut env = Channel::new(*cfg).unwrap();
    let mut out = Vec::new();
    for k in 0..40 {
        let (mut obs, _) = env.reset(Some(1_000 + k)).unwrap();
        for _ in 0..10 {
            out.push(obs.clone());
            // A fixed spread of actions (no rng needed): the four signs of the step index.
            let t = out.len();
            let a: Vec<f32> = (0..4)
                .map(|j| if (t >> j) & 1 == 1 { 0.8 } else { -0.8 })
                .collect();
            let s = env.step(&a).unwrap();
            if s.done() {
                break;
            }
            obs = s.obs;
        }
    }
    out
}

/// The fraction of states at which some action element is within 0.005 of a bound.
fn saturated(agent: &mut kestrel_ac::Agent, states: &[Vec<f32>]) -> f64 {
    let n = states
        .iter()
        .filter(|o| agent.predict(o).unwrap().iter().any(|a| a.abs() > 0.995))
        .count();
    n as f64 / states.len() as f64
}

fn opts() -> TrainOptions {
    TrainOptions {
        total_steps: 6_000,
        seed: 0,
        eval_every: 0,
        eval_episodes: 1,
        ..TrainOptions::default()
    }
}

/// Trains `config` briefly on the paper's channel and returns the saturated fraction.
fn saturation_after_training<C>(config: &C, states: &[Vec<f32>]) -> f64
where
    C: kestrel_core::offpolicy::BuildOffPolicy<Channel, Algorithm = kestrel_ac::ActorCritic<C>>
        + Clone
        + serde::Serialize,
{
    let (mut agent, _) = kestrel_ac::train(config, Channel::paper(), Channel::paper(), &opts())
        .unwrap_or_else(|e| panic!("{e}"));
    saturated(&mut agent, states)
}

#[test]
fn the_channel_presets_keep_the_actors_off_the_bounds() {
    let s = states(&ChannelConfig::default());
    // The paper's I-TD3, without the penalty: the failure itself, so that the test can fail.
    let mut paper = itd3::Itd3Config::default();
    paper.td3.off.learning_starts = 1_000;
    let at_bounds = saturation_after_training(&paper, &s);
    assert!(at_bounds > 0.5, "the paper's I-TD3: {at_bounds}");
    // The channel presets (action_l2 = 1): off the bounds.
    let mut ours = itd3::Itd3Config::channel();
    ours.td3.off.learning_starts = 1_000;
    let f = saturation_after_training(&ours, &s);
    assert!(f < 0.1, "I-TD3 channel preset: {f} of states at a bound");
    let mut d = ddpg::DdpgConfig::channel();
    d.off.learning_starts = 1_000;
    let f = saturation_after_training(&d, &s);
    assert!(f < 0.1, "DDPG channel preset: {f} of states at a bound");
}
