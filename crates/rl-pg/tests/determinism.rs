//! Same seed, same curve; save and load give the same policy.

use kestrel_classic::{make_cartpole, make_pendulum};
use kestrel_core::TrainOptions;
use kestrel_nn::Parameters;
use kestrel_pg::ppo::PpoConfig;
use kestrel_pg::trpo::TrpoConfig;
use kestrel_pg::{PgAgent, PgError};

fn opts(seed: u64) -> TrainOptions {
    TrainOptions {
        total_steps: 2048,
        seed,
        eval_every: 1024,
        eval_episodes: 2,
        ..TrainOptions::default()
    }
}

#[test]
fn same_seed_gives_identical_curves() {
    let mut cfg = PpoConfig::pendulum();
    cfg.rollout.n_steps = 128;
    cfg.rollout.normalize_obs = true;
    let run =
        |seed| kestrel_pg::train(&cfg, make_pendulum(), make_pendulum(), &opts(seed)).unwrap();
    let (a1, r1) = run(3);
    let (a2, r2) = run(3);
    let (a3, r3) = run(4);
    let rets =
        |r: &kestrel_core::TrainReport| r.episodes_log.iter().map(|e| e.ret).collect::<Vec<_>>();
    assert_eq!(rets(&r1), rets(&r2));
    assert_eq!(
        r1.evals.iter().map(|e| e.mean_return).collect::<Vec<_>>(),
        r2.evals.iter().map(|e| e.mean_return).collect::<Vec<_>>()
    );
    assert_eq!(a1.model.flat_params(), a2.model.flat_params());
    assert_ne!(a1.model.flat_params(), a3.model.flat_params());
    assert_ne!(rets(&r1), rets(&r3));

    let mut tc = TrpoConfig::cartpole();
    tc.rollout.n_steps = 256;
    let t = |seed| kestrel_pg::train(&tc, make_cartpole(), make_cartpole(), &opts(seed)).unwrap();
    let (b1, s1) = t(5);
    let (b2, s2) = t(5);
    assert_eq!(rets(&s1), rets(&s2));
    assert_eq!(b1.model.flat_params(), b2.model.flat_params());
}

#[test]
fn save_and_load_round_trip() {
    let dir = tempfile::tempdir().unwrap();
    let o = TrainOptions {
        run_dir: Some(dir.path().join("run")),
        ..opts(1)
    };
    let mut cfg = PpoConfig::pendulum();
    cfg.rollout.n_steps = 256;
    cfg.rollout.normalize_obs = true;
    let (mut agent, _) = kestrel_pg::train(&cfg, make_pendulum(), make_pendulum(), &o).unwrap();
    let path = dir.path().join("agent.safetensors");
    agent.save(&path).unwrap();
    let mut back: PgAgent<Vec<f32>> = PgAgent::load(&path).unwrap();
    assert_eq!(back.model.flat_params(), agent.model.flat_params());
    assert_eq!(back.model.param_names(), agent.model.param_names());
    assert_eq!(back.obs_norm, agent.obs_norm);
    for x in [[1.0f32, 0.0, 0.5], [0.0, 1.0, -3.0]] {
        assert_eq!(back.predict(&x).unwrap(), agent.predict(&x).unwrap());
    }
    // The run directory has its logs and a checkpoint that loads too.
    let ck = dir.path().join("run/checkpoint/model.safetensors");
    let mut from_run: PgAgent<Vec<f32>> = PgAgent::load(&ck).unwrap();
    assert_eq!(
        from_run.predict(&[1.0, 0.0, 0.0]).unwrap(),
        agent.predict(&[1.0, 0.0, 0.0]).unwrap()
    );
    assert!(dir.path().join("run/eval.csv").exists());
    // A discrete agent cannot be loaded as a continuous one.
    assert!(matches!(
        PgAgent::<usize>::load(&path),
        Err(PgError::Space(_))
    ));
    // Bad input is an error, not a panic.
    assert!(matches!(agent.predict(&[1.0]), Err(PgError::Length { .. })));
    let mut bad = PpoConfig::default();
    bad.clip_range = -1.0;
    assert!(matches!(
        kestrel_pg::train(&bad, make_pendulum(), make_pendulum(), &opts(0)),
        Err(PgError::Config(kestrel_core::ConfigError::Range {
            field: "clip_range",
            ..
        }))
    ));
    assert!(matches!(
        kestrel_pg::train(
            &PpoConfig::default(),
            make_pendulum(),
            make_pendulum(),
            &TrainOptions {
                total_steps: 0,
                ..opts(0)
            }
        )
        .map(|r| r.1.steps),
        Ok(0)
    ));
}
