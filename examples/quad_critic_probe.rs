//! What a trained actor-critic on `quad-target` believes: its critic's `Q(s, μ(s))` and
//! `Q(s, 0)` (hover thrust) at rest and level on a line of positions, beside the return of
//! hovering there for ever, `R(d) / (1 − γ)`, and the actor's collective command.
//!
//! ```text
//! cargo run --release --example quad_critic_probe -- RUN_DIR
//! ```
//!
//! `RUN_DIR` is a run of `kestrel train` (or `reproduce etgl`) of DDPG, TD3 or ETGL-DDPG on a
//! `quad-target` variant, with its checkpoint. A critic that has learned the paper's reward
//! ranks the positions as `R(d)` does: highest at the target (0, 0, 10), falling by about 17
//! between the target and the start (0, 0, 1) at γ = 0.99. If it does, and the actor still
//! does not climb, the actor is where the learning stops; if it does not, the critic is.
//! `docs/results/etgl.md` has what it printed for the runs there.

use std::error::Error;
use std::path::PathBuf;

use kestrel_ac::Critic;
use kestrel_core::Env;
use kestrel_nn::{Checkpoint, Tensor};
use kestrel_quad::{QuadTargetConfig, QuadTargetEnv};

/// The first value of `key` anywhere in `v` (configs nest the learner's table).
fn find<'a>(v: &'a toml::Value, key: &str) -> Option<&'a toml::Value> {
    match v {
        toml::Value::Table(t) => t
            .get(key)
            .or_else(|| t.values().find_map(|child| find(child, key))),
        _ => None,
    }
}

fn main() -> Result<(), Box<dyn Error>> {
    let dir = PathBuf::from(
        std::env::args()
            .nth(1)
            .ok_or("usage: quad_critic_probe RUN_DIR")?,
    );
    let env_name = kestrel::train::RunSpec::read(&dir)
        .map_err(|e| e.to_string())?
        .env;
    let config: toml::Value = toml::from_str(&std::fs::read_to_string(dir.join("config.toml"))?)?;
    let hidden: Vec<usize> = find(&config, "critic_hidden")
        .and_then(toml::Value::as_array)
        .ok_or("config.toml has no critic_hidden (not an actor-critic run)")?
        .iter()
        .map(|v| v.as_integer().and_then(|i| usize::try_from(i).ok()))
        .collect::<Option<_>>()
        .ok_or("critic_hidden holds a value that is no layer size")?;
    let gamma = find(&config, "gamma")
        .and_then(toml::Value::as_float)
        .ok_or("config.toml has no gamma")?;
    let task = QuadTargetConfig::named(&env_name)
        .ok_or_else(|| format!("{env_name} is no quad-target variant"))?
        .paper_start();

    let agent_file = dir
        .join("checkpoint")
        .join(kestrel_ac::offpolicy::AGENT_FILE);
    let mut actor = kestrel_ac::Agent::load(&agent_file)?;
    let ck = Checkpoint::load(&agent_file)?;
    let obs_dim = QuadTargetEnv::new(task)?.observation_space().flat_dim();
    // DDPG and ETGL-DDPG keep one critic (and a second with `clipped_double_q`); TD3, SD3
    // and SAC a pair, of which the smaller value is the one their targets use.
    let one = Critic::new(obs_dim, 4, &hidden, 0)?;
    let mut critics = vec![one.clone()];
    if ck.restore_params("train.critic.", &mut critics[0]).is_ok() {
        let mut second = one;
        if ck.restore_params("train.critic2.", &mut second).is_ok() {
            critics.push(second);
        }
    } else {
        let mut pair = [one.clone(), one];
        ck.restore_params("train.critics.", &mut pair)
            .map_err(|e| format!("the checkpoint holds neither a critic nor a pair: {e}"))?;
        critics = pair.to_vec();
    }

    let reward =
        |d: f64| (1.0 - task.distance_weight * d * d).tanh() - task.linear_distance_weight * d;
    let n_critics = critics.len();
    let mut probe = |p: [f64; 3]| -> Result<[f64; 5], Box<dyn Error>> {
        let mut c = task;
        c.start = p;
        let mut env = QuadTargetEnv::new(c)?;
        let (obs, _) = env.reset(Some(0))?;
        let a = actor.predict(&obs)?;
        let s = Tensor::from_vec(&[1, obs.len()], obs.clone())?;
        let mut q = |a: &[f32]| -> Result<f64, Box<dyn Error>> {
            let at = Tensor::from_vec(&[1, 4], a.to_vec())?;
            let mut min = f64::INFINITY;
            for critic in &mut critics {
                min = min.min(f64::from(critic.predict(&s, &at)?.data()[0]));
            }
            Ok(min)
        };
        let q_pi = q(&a)?;
        let q_0 = q(&[0.0; 4])?;
        let d = (nalgebra::Vector3::from(p) - env.target()).norm();
        let collective = a.iter().map(|v| f64::from(*v)).sum::<f64>() / 4.0;
        Ok([d, q_pi, q_0, reward(d) / (1.0 - gamma), collective])
    };
    println!(
        "{} ({env_name}, {} critic(s) {hidden:?}, gamma {gamma}; Q is their minimum), at rest \
         and level:",
        dir.display(),
        n_critics
    );
    println!(
        "| position (m) | d (m) | Q(s, mu(s)) | Q(s, 0) | R(d)/(1-gamma) | actor's mean command |"
    );
    println!("|---|---|---|---|---|---|");
    let line = |p: [f64; 3], r: [f64; 5]| {
        println!(
            "| ({:.0}, {:.0}, {:.0}) | {:.1} | {:.2} | {:.2} | {:.2} | {:+.3} |",
            p[0], p[1], p[2], r[0], r[1], r[2], r[3], r[4]
        );
    };
    for z in [1.0, 2.0, 4.0, 6.0, 8.0, 9.0, 10.0, 11.0, 12.0, 14.0] {
        let p = [0.0, 0.0, z];
        line(p, probe(p)?);
    }
    for x in [1.0, 2.0, 4.0, 6.0] {
        let p = [x, 0.0, 10.0];
        line(p, probe(p)?);
    }

    // One greedy flight from the paper's start: where the actor ends up.
    let mut env = QuadTargetEnv::new(task)?;
    let (mut obs, _) = env.reset(Some(0))?;
    let mut steps = 0usize;
    let info = loop {
        let step = env.step(&actor.predict(&obs)?)?;
        steps += 1;
        obs = step.obs;
        if step.terminated || step.truncated {
            break step.info;
        }
    };
    let get = |k: &str| info.get(k).unwrap_or(f64::NAN);
    let p = env.state().position;
    println!(
        "greedy flight from the paper's start: {steps} steps, ends at ({:.2}, {:.2}, {:.2}), \
         RMSE {:.3} m over the last {} s and {:.3} m over the episode, success {}, crashed {}",
        p.x,
        p.y,
        p.z,
        get(kestrel_quad::target::TRACKING_RMSE),
        task.success_window,
        get(kestrel_quad::target::EPISODE_RMSE),
        info.flag(kestrel_core::Info::SUCCESS).unwrap_or(false),
        info.flag(kestrel_quad::target::CRASHED).unwrap_or(false),
    );
    Ok(())
}
