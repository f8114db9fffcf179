//! Same config and seed give a bit-identical run; a different seed gives another.

use kestrel_ac::{etgl, itd3, sac, td3};
use kestrel_core::TrainOptions;

fn opts(seed: u64) -> TrainOptions {
    TrainOptions {
        total_steps: 600,
        seed,
        eval_every: 600,
        eval_episodes: 1,
        ..TrainOptions::default()
    }
}

fn small<T>(
    mut f: impl FnMut(&mut kestrel_ac::OffPolicyConfig),
    mut c: T,
    get: impl Fn(&mut T) -> &mut kestrel_ac::OffPolicyConfig,
) -> T {
    let off = get(&mut c);
    off.learning_starts = 200;
    off.actor_hidden = vec![16];
    off.critic_hidden = vec![16];
    off.batch_size = 32;
    f(off);
    c
}

#[test]
fn td3_runs_are_bit_identical_under_a_seed() {
    let cfg = small(|_| {}, td3::Td3Config::fast(), |c| &mut c.off);
    let env = kestrel_classic::make_pendulum;
    let (mut a1, r1) = kestrel_ac::train(&cfg, env(), env(), &opts(3)).unwrap();
    let (mut a2, r2) = kestrel_ac::train(&cfg, env(), env(), &opts(3)).unwrap();
    let (_, r3) = kestrel_ac::train(&cfg, env(), env(), &opts(4)).unwrap();
    assert_eq!(
        r1.episodes_log.iter().map(|e| e.ret).collect::<Vec<_>>(),
        r2.episodes_log.iter().map(|e| e.ret).collect::<Vec<_>>()
    );
    assert_eq!(r1.evals[0].returns, r2.evals[0].returns);
    assert_ne!(r1.evals[0].returns, r3.evals[0].returns);
    let o = [0.3, -0.4, 0.5];
    assert_eq!(a1.predict(&o).unwrap(), a2.predict(&o).unwrap());
}

#[test]
fn sac_and_itd3_and_etgl_are_deterministic() {
    let env = kestrel_classic::make_pendulum;
    let s = small(|_| {}, sac::SacConfig::fast(), |c| &mut c.off);
    let a = kestrel_ac::train(&s, env(), env(), &opts(1)).unwrap().1;
    let b = kestrel_ac::train(&s, env(), env(), &opts(1)).unwrap().1;
    assert_eq!(a.evals[0].returns, b.evals[0].returns);
    let mut i = itd3::Itd3Config::default();
    i.td3 = small(|_| {}, td3::Td3Config::fast(), |c| &mut c.off);
    let a = kestrel_ac::train(&i, env(), env(), &opts(1)).unwrap().1;
    let b = kestrel_ac::train(&i, env(), env(), &opts(1)).unwrap().1;
    assert_eq!(a.evals[0].returns, b.evals[0].returns);
    let mut e = etgl::EtglConfig::fast();
    e.ddpg.off = small(|_| {}, e.ddpg.off.clone(), |c| c);
    let a = kestrel_ac::train(&e, env(), env(), &opts(1)).unwrap().1;
    let b = kestrel_ac::train(&e, env(), env(), &opts(1)).unwrap().1;
    assert_eq!(a.evals[0].returns, b.evals[0].returns);
}

#[test]
fn run_dir_gets_logs_and_a_loadable_checkpoint() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = small(|_| {}, td3::Td3Config::fast(), |c| &mut c.off);
    let o = TrainOptions {
        run_dir: Some(dir.path().join("run")),
        ..opts(0)
    };
    let env = kestrel_classic::make_pendulum;
    let (mut agent, _) = kestrel_ac::train(&cfg, env(), env(), &o).unwrap();
    let root = dir.path().join("run");
    assert!(root.join("config.toml").is_file());
    assert!(
        std::fs::read_to_string(root.join("eval.csv"))
            .unwrap()
            .lines()
            .count()
            == 2
    );
    let mut back = kestrel_ac::Agent::load(root.join("checkpoint/agent.safetensors")).unwrap();
    let obs = [1.0, 0.0, 0.2];
    assert_eq!(back.predict(&obs).unwrap(), agent.predict(&obs).unwrap());
}

#[test]
fn bad_input_is_an_error_not_a_panic() {
    let env = kestrel_classic::make_pendulum;
    let mut cfg = td3::Td3Config::fast();
    cfg.off.batch_size = 0;
    assert!(kestrel_ac::train(&cfg, env(), env(), &opts(0)).is_err());
    // A discrete action space is rejected.
    let mk = || {
        D(
            kestrel_core::Space::uniform_box(1, -1.0, 1.0).unwrap(),
            kestrel_core::Space::Discrete(2),
        )
    };
    let err = kestrel_ac::train(&td3::Td3Config::fast(), mk(), mk(), &opts(0)).unwrap_err();
    assert!(err.to_string().contains("box"), "{err}");
}

/// An env with a discrete action space.
struct D(kestrel_core::Space, kestrel_core::Space);
impl kestrel_core::Env for D {
    type Obs = Vec<f32>;
    type Action = Vec<f32>;
    fn observation_space(&self) -> &kestrel_core::Space {
        &self.0
    }
    fn action_space(&self) -> &kestrel_core::Space {
        &self.1
    }
    fn reset(
        &mut self,
        _: Option<u64>,
    ) -> Result<(Vec<f32>, kestrel_core::Info), kestrel_core::EnvError> {
        Ok((vec![0.0], kestrel_core::Info::new()))
    }
    fn step(
        &mut self,
        _: &Vec<f32>,
    ) -> Result<kestrel_core::Step<Vec<f32>>, kestrel_core::EnvError> {
        Err(kestrel_core::EnvError::NeedsReset)
    }
}
