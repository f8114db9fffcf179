//! The loop's guarantees, written once and run against every learner of all three
//! families: DQN and Double DQN (kestrel-value), DDPG, TD3, I-TD3, SD3, ETGL-DDPG and SAC
//! (kestrel-ac) through kestrel-core's one off-policy loop, and PPO and TRPO (kestrel-pg)
//! through the rollout loop that shares its checkpoint envelope.
//!
//! For each learner:
//! - **exact resume**: a run checkpointed mid-episode, run on past the checkpoint (a crash
//!   after it), and resumed from its run directory ends with the same checkpoint parts,
//!   byte for byte (networks, targets, optimizers, replay, generators), and the same
//!   report as the uninterrupted run;
//! - **the identity check on restore**: another seed or another config is refused, naming
//!   it; a checkpoint folder of the previous format says the format changed;
//! - **non-finite rewards** are an error naming the reward and the step;
//! - **config range errors** name the field;
//! - **unknown config keys**, at the top or nested, name the key.

use std::path::Path;

use kestrel_ac::{ddpg, etgl, itd3, sac, sd3, td3};
use kestrel_classic::{make_cartpole, make_pendulum};
use kestrel_core::wrappers::TimeLimit;

type Pendulum = TimeLimit<kestrel_classic::Pendulum>;
use kestrel_core::checkpoint::RunCheckpoint;
use kestrel_core::offpolicy::{self, BuildOffPolicy, OffPolicyAlgorithm};
use kestrel_core::{Env, EnvError, Info, Space, Step, TrainOptions, TrainReport};
use kestrel_pg::{PpoConfig, TrpoConfig};
use kestrel_value::{DqnConfig, ddqn};
use serde::Serialize;
use serde::de::DeserializeOwned;

// ---------------------------------------------------------------------------------------
// Helpers
// ---------------------------------------------------------------------------------------

/// An env whose reward at step `at` (counted over the whole run) is NaN.
#[derive(Debug, Clone)]
struct NanRewardAt<E> {
    inner: E,
    at: u64,
    t: u64,
}

impl<E: Env> Env for NanRewardAt<E> {
    type Obs = E::Obs;
    type Action = E::Action;
    fn observation_space(&self) -> &Space {
        self.inner.observation_space()
    }
    fn action_space(&self) -> &Space {
        self.inner.action_space()
    }
    fn reset(&mut self, seed: Option<u64>) -> Result<(E::Obs, Info), EnvError> {
        self.inner.reset(seed)
    }
    fn step(&mut self, a: &E::Action) -> Result<Step<E::Obs>, EnvError> {
        self.t += 1;
        let mut s = self.inner.step(a)?;
        if self.t == self.at {
            s.reward = f64::NAN;
        }
        Ok(s)
    }
}

fn nan_at<E>(inner: E, at: u64) -> NanRewardAt<E> {
    NanRewardAt { inner, at, t: 0 }
}

fn opts(total: u64, seed: u64, dir: Option<&Path>) -> TrainOptions {
    TrainOptions {
        total_steps: total,
        seed,
        eval_every: 200,
        eval_episodes: 1,
        run_dir: dir.map(Path::to_path_buf),
        checkpoint_every: 0,
        verbose: false,
    }
}

/// The report without wall times, floats as bits.
fn curve(r: &TrainReport) -> (Vec<(u64, u64, u64, u64, Option<bool>)>, Vec<(u64, u64)>) {
    (
        r.episodes_log
            .iter()
            .map(|e| (e.step, e.episode, e.ret.to_bits(), e.length, e.success))
            .collect(),
        r.evals
            .iter()
            .map(|e| (e.step, e.mean_return.to_bits()))
            .collect(),
    )
}

/// Every part of the final checkpoint of a run directory, and the envelope's loop state.
fn final_state(dir: &Path) -> (Vec<(String, Vec<u8>)>, serde_json::Value) {
    let ck = RunCheckpoint::read(dir).unwrap();
    let parts = ck
        .part_names()
        .map(|n| (n.to_string(), ck.part(n).unwrap().to_vec()))
        .collect();
    (parts, ck.envelope().unwrap().state)
}

fn assert_same_final_state(name: &str, a: &Path, b: &Path) {
    let (pa, sa) = final_state(a);
    let (pb, sb) = final_state(b);
    assert_eq!(
        pa.iter().map(|p| &p.0).collect::<Vec<_>>(),
        pb.iter().map(|p| &p.0).collect::<Vec<_>>(),
        "{name}"
    );
    for ((n, x), (_, y)) in pa.iter().zip(&pb) {
        if n.ends_with(".safetensors") {
            // Equal tensors (bit for bit: no weight is NaN) and metadata; the header's
            // metadata order is the safetensors crate's (a HashMap), not ours.
            let x = kestrel_nn::Checkpoint::from_bytes(x).unwrap();
            let y = kestrel_nn::Checkpoint::from_bytes(y).unwrap();
            assert!(
                x == y,
                "{name}: checkpoint part {n} differs after the resume"
            );
        } else {
            assert!(
                x == y,
                "{name}: checkpoint part {n} differs after the resume"
            );
        }
    }
    assert_eq!(sa, sb, "{name}: loop state differs after the resume");
}

/// A config's TOML with `key = 3` added to the table at `table` (empty: the top).
fn with_unknown_key<C: Serialize>(config: &C, table: &[&str], key: &str) -> String {
    let mut v = toml::Value::try_from(config).unwrap();
    let mut t = v.as_table_mut().unwrap();
    for k in table {
        t = t.get_mut(*k).unwrap().as_table_mut().unwrap();
    }
    t.insert(key.into(), toml::Value::Integer(3));
    toml::to_string(&v).unwrap()
}

fn assert_unknown_keys_named<C: Serialize + DeserializeOwned>(name: &str, c: &C, nested: &[&str]) {
    let top = kestrel_core::config::from_toml::<C>(&with_unknown_key(c, &[], "bogus_top"));
    let e = top
        .err()
        .unwrap_or_else(|| panic!("{name}: an unknown key was accepted"));
    assert!(e.to_string().contains("bogus_top"), "{name}: {e}");
    if !nested.is_empty() {
        let deep = kestrel_core::config::from_toml::<C>(&with_unknown_key(c, nested, "lrr"));
        let e = deep
            .err()
            .unwrap_or_else(|| panic!("{name}: an unknown nested key was accepted"));
        let path = format!("{}.lrr", nested.join("."));
        assert!(e.to_string().contains(&path), "{name}: {e}");
    }
    // And the config itself reads back unchanged.
    let text = toml::to_string(c).unwrap();
    let back: C = kestrel_core::config::from_toml(&text).unwrap();
    assert_eq!(toml::to_string(&back).unwrap(), text, "{name}");
}

// ---------------------------------------------------------------------------------------
// The off-policy family (value and actor-critic learners)
// ---------------------------------------------------------------------------------------

fn off_policy_suite<C, E>(name: &str, config: &C, make: fn() -> E, bad: &[(C, &str)])
where
    C: BuildOffPolicy<E> + BuildOffPolicy<NanRewardAt<E>> + Clone,
    E: Env<Obs = Vec<f32>> + Clone,
{
    let (total, cut, crash) = (600, 333, 351);
    let root = tempfile::tempdir().unwrap();
    let (full_dir, cut_dir) = (root.path().join("full"), root.path().join("cut"));

    // ---- exact resume, with a crash after the checkpoint
    let (_, full) = offpolicy::train(config, make(), make(), &opts(total, 5, Some(&full_dir)))
        .unwrap_or_else(|e| panic!("{name}: {e}"));
    let o = opts(total, 5, Some(&cut_dir));
    let mut t = offpolicy::trainer(config, make(), make(), &o).unwrap();
    t.run_until(cut, &mut []).unwrap();
    t.write_checkpoint().unwrap();
    t.run_until(crash, &mut []).unwrap(); // logs rows past the checkpoint, then "crashes"
    drop(t);
    let (_, resumed) = offpolicy::resume(config, make(), make(), &o).unwrap();
    assert_eq!(curve(&full), curve(&resumed), "{name}: report after resume");
    assert_eq!(resumed.steps, total);
    assert_same_final_state(name, &full_dir, &cut_dir);
    let rows = std::fs::read_to_string(cut_dir.join("progress.csv")).unwrap();
    assert_eq!(rows.lines().count(), 1 + full.episodes_log.len(), "{name}");

    // ---- identity checks on restore
    let ck = RunCheckpoint::read(&cut_dir).unwrap();
    let e = offpolicy::restore(config, &ck, make(), make(), &opts(total, 6, None))
        .err()
        .unwrap_or_else(|| panic!("{name}: another seed was accepted"));
    assert!(e.to_string().contains("seed is 5"), "{name}: {e}");
    let old = root.path().join("old");
    std::fs::create_dir_all(old.join("checkpoint")).unwrap();
    std::fs::write(old.join("checkpoint/agent.safetensors"), b"old").unwrap();
    let e = offpolicy::resume(config, make(), make(), &opts(total, 5, Some(&old)))
        .err()
        .unwrap_or_else(|| panic!("{name}: an old-format checkpoint was accepted"));
    assert!(e.to_string().contains("format changed"), "{name}: {e}");

    // ---- non-finite rewards
    let e = offpolicy::train(
        config,
        nan_at(make(), 7),
        nan_at(make(), 0),
        &opts(50, 0, None),
    )
    .err()
    .unwrap_or_else(|| panic!("{name}: a NaN reward was accepted"));
    let msg = e.to_string();
    assert!(
        msg.contains("reward") && msg.contains("step 7"),
        "{name}: {msg}"
    );

    // ---- config range errors name the field
    for (c, field) in bad {
        let e = offpolicy::train(c, make(), make(), &opts(10, 0, None))
            .err()
            .unwrap_or_else(|| panic!("{name}: {field} out of range was accepted"));
        assert!(e.to_string().contains(field), "{name}: {field}: {e}");
        assert!(
            e.to_string().contains("invalid config"),
            "{name}: {field}: {e}"
        );
    }
}

/// A config mismatch on restore names the key that differs.
fn config_mismatch_is_named<C, E>(name: &str, config: &C, other: &C, key: &str, make: fn() -> E)
where
    C: BuildOffPolicy<E>,
    E: Env<Obs = Vec<f32>>,
{
    let o = opts(120, 1, None);
    let mut t = offpolicy::trainer(config, make(), make(), &o).unwrap();
    t.run_until(60, &mut []).unwrap();
    let ck = t.checkpoint().unwrap();
    let e = offpolicy::restore(other, &ck, make(), make(), &o)
        .err()
        .unwrap_or_else(|| panic!("{name}: another config was accepted"));
    assert!(e.to_string().contains(key), "{name}: {e}");
}

fn small_dqn() -> DqnConfig {
    let mut c = DqnConfig::cartpole();
    c.net.hidden = vec![16];
    c.learning_starts = 100;
    c.batch_size = 16;
    c
}

#[test]
fn dqn_and_double_dqn_keep_the_loop_guarantees() {
    for (name, c) in [("dqn", small_dqn()), ("ddqn", ddqn::config(&small_dqn()))] {
        let mut bad_gamma = c.clone();
        bad_gamma.gamma = 1.5;
        let mut bad_lr = c.clone();
        bad_lr.lr = -1.0;
        let mut no_steps = c.clone();
        no_steps.gradient_steps = 0;
        off_policy_suite(
            name,
            &c,
            make_cartpole,
            &[
                (bad_gamma, "gamma"),
                (bad_lr, "lr"),
                (no_steps, "gradient_steps"),
            ],
        );
        let mut other = c.clone();
        other.lr *= 2.0;
        config_mismatch_is_named(name, &c, &other, "lr", make_cartpole);
        assert_unknown_keys_named(name, &c, &["net"]);
    }
}

/// The actor-critic configs, small: 8-unit nets, 50 random steps, batch 16.
fn small_ac<C: AcKnobs>(mut c: C) -> C {
    let off = c.off_mut();
    off.learning_starts = 50;
    off.batch_size = 16;
    off.actor_hidden = vec![8];
    off.critic_hidden = vec![8];
    c
}

fn ac_suite<C>(name: &str, c: &C, off_path: &[&str])
where
    C: BuildOffPolicy<Pendulum>
        + BuildOffPolicy<NanRewardAt<Pendulum>>
        + Clone
        + Serialize
        + DeserializeOwned
        + AcKnobs,
    <C as BuildOffPolicy<Pendulum>>::Algorithm: OffPolicyAlgorithm,
{
    let mut bad_gamma = c.clone();
    bad_gamma.off_mut().gamma = 1.5;
    let mut bad_batch = c.clone();
    bad_batch.off_mut().batch_size = 0;
    let mut no_steps = c.clone();
    no_steps.off_mut().gradient_steps = 0;
    off_policy_suite(
        name,
        c,
        make_pendulum,
        &[
            (bad_gamma, "gamma"),
            (bad_batch, "batch_size"),
            (no_steps, "gradient_steps"),
        ],
    );
    let mut other = c.clone();
    other.off_mut().gamma = 0.5;
    let key = format!("{}.gamma", off_path.join("."));
    config_mismatch_is_named(name, c, &other, &key, make_pendulum);
    assert_unknown_keys_named(name, c, off_path);
}

/// Access to the shared loop settings of an actor-critic config.
trait AcKnobs {
    fn off_mut(&mut self) -> &mut kestrel_ac::OffPolicyConfig;
}

macro_rules! knobs {
    ($($t:ty => $($field:ident).+),*) => {$(
        impl AcKnobs for $t {
            fn off_mut(&mut self) -> &mut kestrel_ac::OffPolicyConfig {
                &mut self.$($field).+
            }
        }
    )*};
}
knobs!(
    ddpg::DdpgConfig => off,
    td3::Td3Config => off,
    itd3::Itd3Config => td3.off,
    sd3::Sd3Config => off,
    etgl::EtglConfig => ddpg.off,
    sac::SacConfig => off
);

#[test]
fn ddpg_keeps_the_loop_guarantees() {
    ac_suite("ddpg", &small_ac(ddpg::DdpgConfig::fast()), &["off"]);
}

#[test]
fn td3_keeps_the_loop_guarantees() {
    ac_suite("td3", &small_ac(td3::Td3Config::fast()), &["off"]);
}

#[test]
fn itd3_keeps_the_loop_guarantees() {
    ac_suite(
        "itd3",
        &small_ac(itd3::Itd3Config::default()),
        &["td3", "off"],
    );
}

#[test]
fn sd3_keeps_the_loop_guarantees() {
    ac_suite("sd3", &small_ac(sd3::Sd3Config::fast()), &["off"]);
}

#[test]
fn etgl_keeps_the_loop_guarantees() {
    ac_suite(
        "etgl",
        &small_ac(etgl::EtglConfig::fast()),
        &["ddpg", "off"],
    );
}

#[test]
fn etgl_with_clipped_double_q_keeps_the_loop_guarantees() {
    let mut c = etgl::EtglConfig::fast();
    c.ddpg.clipped_double_q = true;
    ac_suite("etgl-cdq", &small_ac(c), &["ddpg", "off"]);
}

#[test]
fn sac_keeps_the_loop_guarantees() {
    ac_suite("sac", &small_ac(sac::SacConfig::fast()), &["off"]);
}

// ---------------------------------------------------------------------------------------
// The rollout family (PPO, TRPO): its own loop, the same envelope and guarantees
// ---------------------------------------------------------------------------------------

fn rollout_suite<C, E>(name: &str, config: &C, make: fn() -> E, bad: &[(C, &str)])
where
    C: kestrel_pg::Algorithm,
    E: Env<Obs = Vec<f32>> + Clone + Send,
    E::Action: kestrel_pg::PgAction,
{
    let total = 640; // 10 rollouts of 2 × 32
    let root = tempfile::tempdir().unwrap();
    let (full_dir, cut_dir) = (root.path().join("full"), root.path().join("cut"));
    let (_, full) = kestrel_pg::train(config, make(), make(), &opts(total, 5, Some(&full_dir)))
        .unwrap_or_else(|e| panic!("{name}: {e}"));
    let o = opts(total, 5, Some(&cut_dir));
    let mut none = kestrel_core::harness::Callbacks(&mut []);
    let mut t = kestrel_pg::trainer(config, make(), make(), &o).unwrap();
    t.run_updates(4, &mut none).unwrap();
    t.write_checkpoint().unwrap();
    t.run_updates(1, &mut none).unwrap(); // past the checkpoint, then "crashes"
    drop(t);
    let (_, resumed) = kestrel_pg::resume(config, make(), make(), &o).unwrap();
    assert_eq!(curve(&full), curve(&resumed), "{name}: report after resume");
    assert_same_final_state(name, &full_dir, &cut_dir);

    let ck = RunCheckpoint::read(&cut_dir).unwrap();
    let e = kestrel_pg::restore(config, &ck, make(), make(), &opts(total, 6, None))
        .err()
        .unwrap_or_else(|| panic!("{name}: another seed was accepted"));
    assert!(e.to_string().contains("seed is 5"), "{name}: {e}");
    let old = root.path().join("old");
    std::fs::create_dir_all(old.join("checkpoint")).unwrap();
    std::fs::write(old.join("checkpoint/model.safetensors"), b"old").unwrap();
    let e = kestrel_pg::resume(config, make(), make(), &opts(total, 5, Some(&old)))
        .err()
        .unwrap_or_else(|| panic!("{name}: an old-format checkpoint was accepted"));
    assert!(e.to_string().contains("format changed"), "{name}: {e}");

    let e = kestrel_pg::train(
        config,
        nan_at(make(), 7),
        nan_at(make(), 0),
        &opts(64, 0, None),
    )
    .err()
    .unwrap_or_else(|| panic!("{name}: a NaN reward was accepted"));
    assert!(e.to_string().contains("reward"), "{name}: {e}");

    for (c, field) in bad {
        let e = kestrel_pg::train(c, make(), make(), &opts(64, 0, None))
            .err()
            .unwrap_or_else(|| panic!("{name}: {field} out of range was accepted"));
        assert!(e.to_string().contains(field), "{name}: {field}: {e}");
        assert!(
            e.to_string().contains("invalid config"),
            "{name}: {field}: {e}"
        );
    }
    assert_unknown_keys_named(name, config, &["rollout", "net"]);
}

#[test]
fn ppo_keeps_the_loop_guarantees() {
    let mut c = PpoConfig::cartpole();
    c.rollout.n_envs = 2;
    c.rollout.n_steps = 32;
    c.batch_size = 16;
    c.rollout.net.hidden = vec![8];
    let mut bad_gamma = c.clone();
    bad_gamma.rollout.gamma = 1.5;
    let mut bad_lr = c.clone();
    bad_lr.learning_rate = 0.0;
    rollout_suite(
        "ppo",
        &c,
        make_cartpole,
        &[(bad_gamma, "gamma"), (bad_lr, "learning_rate")],
    );
}

#[test]
fn trpo_keeps_the_loop_guarantees() {
    let mut c = TrpoConfig::cartpole();
    c.rollout.n_envs = 2;
    c.rollout.n_steps = 32;
    c.rollout.net.hidden = vec![8];
    let mut bad_gamma = c.clone();
    bad_gamma.rollout.gamma = 1.5;
    rollout_suite("trpo", &c, make_cartpole, &[(bad_gamma, "gamma")]);
}
