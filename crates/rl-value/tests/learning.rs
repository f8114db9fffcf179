//! Learning, determinism and resume tests on CartPole-v1 (fixed seeds).

use kestrel_classic::make_cartpole;
use kestrel_core::StopAtReturn;
use kestrel_core::{TrainOptions, TrainReport};
use kestrel_nn::Parameters;
use kestrel_value::{DqnConfig, TargetRule, dqn};

/// rl-zoo's tuned CartPole DQN with a 128-128 net (ours, for test speed; 64-64 failed seed 0 of DQN).
fn cartpole(rule: TargetRule) -> DqnConfig {
    let mut c = DqnConfig::cartpole();
    c.net.hidden = vec![128, 128];
    c.target = rule;
    c
}

fn solves_cartpole(rule: TargetRule) {
    for seed in 0..3 {
        let opts = TrainOptions {
            total_steps: 50_000,
            seed,
            eval_every: 1_000,
            eval_episodes: 20,
            ..TrainOptions::default()
        };
        let mut stop = StopAtReturn(475.0);
        let (_, report) = kestrel_value::train_with_callbacks(
            &cartpole(rule),
            make_cartpole(),
            make_cartpole(),
            &opts,
            &mut [&mut stop],
        )
        .unwrap();
        let best = report.best_eval_return().unwrap();
        eprintln!(
            "{rule:?} seed {seed}: best eval {best:.1} at step {} ({:.1} s)",
            report.steps, report.wall_time
        );
        assert!(
            best >= 475.0,
            "{rule:?} seed {seed}: best mean eval return {best} < 475 in {} steps",
            report.steps
        );
    }
}

#[test]
fn dqn_solves_cartpole_for_three_seeds() {
    solves_cartpole(TargetRule::Dqn);
}

#[test]
fn double_dqn_solves_cartpole_for_three_seeds() {
    solves_cartpole(TargetRule::Double);
}

/// PER + 3-step + dueling + Polyak: every piece of state a checkpoint must carry.
fn full_config() -> DqnConfig {
    let mut c = cartpole(TargetRule::Double);
    c.per = Some(kestrel_replay::PerConfig::default());
    c.n_step = 3;
    c.net.dueling = true;
    c.net.hidden = vec![32, 32];
    c.train_freq = 64;
    c.gradient_steps = 16;
    c.learning_starts = 500;
    c.target_update = kestrel_value::TargetUpdate::Polyak {
        tau: 0.5,
        every: 20,
    };
    c
}

fn opts(total: u64, seed: u64) -> TrainOptions {
    TrainOptions {
        total_steps: total,
        seed,
        eval_every: 1_000,
        eval_episodes: 3,
        ..TrainOptions::default()
    }
}

/// The learning curve without wall times.
fn curve(r: &TrainReport) -> (Vec<(u64, u64, f64, u64)>, Vec<(u64, f64, Vec<f64>)>) {
    (
        r.episodes_log
            .iter()
            .map(|e| (e.step, e.episode, e.ret, e.length))
            .collect(),
        r.evals
            .iter()
            .map(|e| (e.step, e.mean_return, e.returns.clone()))
            .collect(),
    )
}

#[test]
fn one_seed_gives_one_learning_curve() {
    let run = || {
        kestrel_value::train(
            &full_config(),
            make_cartpole(),
            make_cartpole(),
            &opts(4_000, 7),
        )
        .unwrap()
    };
    let (a1, r1) = run();
    let (a2, r2) = run();
    assert!(r1.episodes_log.len() > 20 && r1.evals.len() == 4);
    assert_eq!(curve(&r1), curve(&r2));
    assert_eq!(a1.q_network().flat_params(), a2.q_network().flat_params());
    let (_, r3) = kestrel_value::train(
        &full_config(),
        make_cartpole(),
        make_cartpole(),
        &opts(4_000, 8),
    )
    .unwrap();
    assert_ne!(curve(&r1).0, curve(&r3).0, "another seed, another curve");
}

#[test]
fn a_resumed_run_equals_an_uninterrupted_one() {
    let cfg = full_config();
    let o = opts(4_000, 3);
    let (a_full, r_full) =
        kestrel_value::train(&cfg, make_cartpole(), make_cartpole(), &o).unwrap();

    // Stop mid-episode at an odd step, checkpoint to bytes, rebuild with fresh envs.
    let mut t = kestrel_value::trainer(&cfg, make_cartpole(), make_cartpole(), &o).unwrap();
    t.run_until(2_345, &mut []).unwrap();
    let ck = t.checkpoint().unwrap();
    drop(t);
    let mut t = kestrel_value::restore(&cfg, &ck, make_cartpole(), make_cartpole(), &o).unwrap();
    assert_eq!(t.steps(), 2_345);
    t.run(&mut []).unwrap();
    let (a_res, r_res) = t.finish().unwrap();
    // Restored without a run directory, the report's episode log starts at the checkpoint
    // (the log of a run lives in its progress.csv); the evaluations are all there.
    let (eps_full, evals_full) = curve(&r_full);
    let (eps_res, evals_res) = curve(&r_res);
    assert_eq!(evals_full, evals_res);
    let tail: Vec<_> = eps_full.into_iter().filter(|e| e.0 > 2_345).collect();
    assert_eq!(tail, eps_res);
    assert_eq!(
        a_full.q_network().flat_params(),
        a_res.q_network().flat_params()
    );
    assert_eq!(
        a_full.target_network().flat_params(),
        a_res.target_network().flat_params()
    );
}

#[test]
fn resume_from_a_run_directory() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = full_config();
    let mut o = opts(3_000, 5);
    let (_, r_full) = kestrel_value::train(&cfg, make_cartpole(), make_cartpole(), &o).unwrap();
    o.run_dir = Some(dir.path().join("run"));
    let mut t = kestrel_value::trainer(&cfg, make_cartpole(), make_cartpole(), &o).unwrap();
    t.run_until(1_500, &mut []).unwrap();
    t.write_checkpoint().unwrap();
    drop(t);
    let (agent, r_res) = kestrel_value::resume(&cfg, make_cartpole(), make_cartpole(), &o).unwrap();
    assert_eq!(curve(&r_full), curve(&r_res));
    let root = dir.path().join("run");
    let evals = std::fs::read_to_string(root.join("eval.csv")).unwrap();
    assert_eq!(evals.lines().count(), 1 + 3, "{evals}");
    let progress = std::fs::read_to_string(root.join("progress.csv")).unwrap();
    assert_eq!(progress.lines().count(), 1 + r_full.episodes_log.len());
    assert!(
        std::fs::read_to_string(root.join("config.toml"))
            .unwrap()
            .contains("gamma")
    );
    // The final agent checkpoint loads back as a working agent.
    let path = root.join("checkpoint").join(dqn::AGENT_FILE);
    let mut loaded = kestrel_value::DqnAgent::load(&path).unwrap();
    let mut agent = agent;
    let obs = [0.01f32, -0.02, 0.03, 0.0];
    assert_eq!(
        loaded.q_values(&obs).unwrap(),
        agent.q_values(&obs).unwrap()
    );
    assert!(loaded.q_values(&[0.0; 3]).is_err());
}
