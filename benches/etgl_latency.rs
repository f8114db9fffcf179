//! `etgl_latency`: the latencies of the ETGL-DDPG quadcopter paper (docs/papers.md §2,
//! issue 17) on `quad-target` (`QuadTargetEnv::paper()`: 36-D observation, 4-D action in
//! `[-1, 1]`), with the paper's networks (400-300 ReLU actor and critics, batch 64) and the
//! presets `kestrel train` uses there (`etgl-paper` for DDPG, TD3, SD3 and SAC,
//! `EtglConfig::default()` for ETGL-DDPG). Single-threaded (kestrel-nn's default).
//!
//! `cargo bench --bench etgl_latency` (short criterion times are set below; pass
//! `-- <filter>` to run a part, e.g. `-- inference/`).
//!
//! Groups, one benchmark per algorithm (`ddpg`, `td3`, `sd3`, `sac`, `etgl`, `ppo`):
//!
//! - `grad_step/<algo>`: the training update the loop runs per env step (all presets have
//!   `train_freq = 1`): `schedule().gradient_steps` calls of `OffPolicyAlgorithm::learn`,
//!   each exactly the loop's gradient step (sample a 64-row minibatch from the replay buffer,
//!   the algorithm's update, priorities). The buffer is filled first with 10 000 transitions
//!   of the env through the loop's own warm-up path (`act` with `Tick::warmup`, uniform
//!   random actions; `observe`; `end_episode` with the env's success flag; `start_episode`).
//!   - DDPG, ETGL, SAC: one call (critic, actor, targets; SAC also α).
//!   - TD3: one call; the actor and targets move every second call (policy delay 2), so the
//!     figure is the mean over the delay cycle. `grad_step/td3-critic` times only the calls
//!     that update the critics alone, `grad_step/td3-critic-actor` only the calls that also
//!     update the actor and the targets.
//!   - SD3: two calls (the loop runs `2 × gradient_steps`): each trains one actor-critic pair
//!     (critic i on the softmax target over K = 50 noisy target actions, actor i, targets of
//!     pair i), so the two are one SD3 iteration. `grad_step/sd3-one-pair` times one call.
//!   - PPO (400-300 ReLU, batch 64, otherwise SB3's defaults): `ppo::ppo_update` with one
//!     epoch over a 64-transition rollout of the env, i.e. one Adam step on one 64-row
//!     minibatch (clipped surrogate, value loss, gradient clipping) plus its GAE and
//!     advantage normalization over those 64 rows. PPO does not update per env step: with
//!     SB3's 2048-step rollouts and 10 epochs it runs 320 such steps per 2048 env steps.
//! - `inference/<algo>`: one greedy action of the trained-agent type on one observation
//!   (`Agent::predict` / `PgAgent::predict`: the observation check, the actor's forward pass,
//!   the rescaling to the env's bounds). SD3's greedy action runs both actors and both
//!   critics (the authors' `select_action`); SAC's is the tanh of the mean.
//! - `control_cycle/<algo>`: one env step plus one greedy action, what an onboard loop
//!   does every 0.03 s agent step (3 physics steps of 0.01 s); the env is reset whenever an
//!   episode ends, as in an evaluation.
//! - `env_step/quad-target`: one env step alone (uniform random actions, reset on episode
//!   end), to split the control cycle.
//!
//! The networks are the freshly initialized ones of a fixed seed (the cost of a dense
//! forward or backward pass does not depend on the weights).
//!
//! Clock: wall time (criterion's default). With `KESTREL_BENCH_CPU_TIME=1` every benchmark
//! measures the CPU time of the benchmarking thread instead (`CLOCK_THREAD_CPUTIME_ID`),
//! which leaves out the time the thread waits for a core on a machine shared with other
//! jobs (it still includes their cache and memory-bandwidth interference).
#![allow(unsafe_code)] // one libc::clock_gettime call, see `thread_cpu_time`

use std::hint::black_box;
use std::time::Duration;

use criterion::measurement::{Measurement, ValueFormatter, WallTime};
use criterion::{BenchmarkGroup, Criterion, SamplingMode};
use kestrel::ac::ddpg::DdpgConfig;
use kestrel::ac::etgl::EtglConfig;
use kestrel::ac::sac::SacConfig;
use kestrel::ac::sd3::Sd3Config;
use kestrel::ac::td3::Td3Config;
use kestrel::ac::{ActorCritic, Agent};
use kestrel::core::offpolicy::{BuildOffPolicy, Experience, OffPolicyAlgorithm, Tick};
use kestrel::core::seed::rng_from_seed;
use kestrel::core::{Env, SeedStream, Space, SpaceValue};
use kestrel::nn::{Activation, Adam, AdamConfig, Tensor};
use kestrel::pg::ppo::{PpoConfig, ppo_update};
use kestrel::pg::{ActorCritic as PgModel, Head, NetConfig, PgAgent, Rollout};
use kestrel::quad::QuadTargetEnv;
use serde::Serialize;

/// Transitions in the replay buffer before the gradient steps are timed.
const FILL: u64 = 10_000;
/// The seed of every network, buffer and env stream here.
const SEED: u64 = 17;

fn env() -> QuadTargetEnv {
    QuadTargetEnv::paper()
}

/// CPU time of the calling thread.
fn thread_cpu_time() -> Duration {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: `ts` is a valid, writable timespec; CLOCK_THREAD_CPUTIME_ID is supported on
    // every Linux the workspace builds for.
    let rc = unsafe { libc::clock_gettime(libc::CLOCK_THREAD_CPUTIME_ID, &raw mut ts) };
    assert_eq!(rc, 0, "clock_gettime(CLOCK_THREAD_CPUTIME_ID)");
    Duration::new(ts.tv_sec as u64, ts.tv_nsec as u32)
}

/// Criterion measurement: the benchmarking thread's CPU time (formatted as wall time is).
struct ThreadCpuTime;

static WALL: WallTime = WallTime;

impl Measurement for ThreadCpuTime {
    type Intermediate = Duration;
    type Value = Duration;
    fn start(&self) -> Duration {
        thread_cpu_time()
    }
    fn end(&self, i: Duration) -> Duration {
        thread_cpu_time().saturating_sub(i)
    }
    fn add(&self, v1: &Duration, v2: &Duration) -> Duration {
        *v1 + *v2
    }
    fn zero(&self) -> Duration {
        Duration::ZERO
    }
    fn to_f64(&self, v: &Duration) -> f64 {
        v.as_nanos() as f64
    }
    fn formatter(&self) -> &dyn ValueFormatter {
        WALL.formatter()
    }
}

fn criterion_config<M: Measurement>(m: M) -> Criterion<M> {
    Criterion::default()
        .with_measurement(m)
        .warm_up_time(Duration::from_secs(1))
        .measurement_time(Duration::from_secs(3))
        .configure_from_args()
}

/// An off-policy algorithm with its replay buffer filled by the loop's warm-up path, and
/// the number of `learn` calls made so far (TD3's delay phase).
struct Filled<C> {
    algo: ActorCritic<C>,
    calls: u64,
    /// The last observation of the fill (a state of the env, for the inference bench).
    obs: Vec<f32>,
}

impl<C: Serialize> Filled<C> {
    fn learn(&mut self) {
        self.calls += 1;
        self.algo.learn(FILL + self.calls).expect("learn");
    }
}

fn fill<C>(name: &str, cfg: &C) -> Filled<C>
where
    C: BuildOffPolicy<QuadTargetEnv, Algorithm = ActorCritic<C>> + Serialize + Clone,
{
    let mut env = env();
    let mut algo = cfg.build(&env, SeedStream::new(SEED)).expect("build");
    let sched = algo.schedule();
    assert_eq!(
        sched.train_freq, 1,
        "{name}: the bench assumes train_freq = 1"
    );
    let (mut episode, mut successes) = (0u64, 0u64);
    let (mut obs, _) = env.reset(Some(SEED)).expect("reset");
    algo.start_episode();
    for t in 1..=FILL {
        let tick = Tick {
            step: t,
            total_steps: FILL,
            warmup: true,
        };
        let action = algo.act(&obs, tick).expect("act");
        let st = env.step(&action).expect("step");
        algo.observe(&Experience {
            obs: &obs,
            action: &action,
            reward: st.reward,
            next_obs: &st.obs,
            terminated: st.terminated,
            truncated: st.truncated,
        })
        .expect("observe");
        obs = if st.done() {
            let success = st.info.success();
            successes += u64::from(success == Some(true));
            algo.end_episode(success);
            episode += 1;
            let (o, _) = env.reset(Some(SEED + episode)).expect("reset");
            algo.start_episode();
            o
        } else {
            st.obs
        };
    }
    eprintln!(
        "{name}: {FILL} random-action transitions, {episode} episodes ({successes} successful), \
         {} in the replay buffer, {} learn call(s) per env step",
        algo.buffer_len(),
        sched.gradient_steps
    );
    Filled {
        algo,
        calls: 0,
        obs,
    }
}

/// `inference/<name>` and `control_cycle/<name>` for a greedy `act`.
fn bench_acting<M: Measurement>(
    c: &mut Criterion<M>,
    name: &str,
    obs: &[f32],
    mut act: impl FnMut(&[f32]) -> Vec<f32>,
) {
    let mut g = c.benchmark_group("inference");
    g.bench_function(name, |b| b.iter(|| act(black_box(obs))));
    g.finish();

    let mut env = env();
    let (mut o, _) = env.reset(Some(SEED)).expect("reset");
    let mut g = c.benchmark_group("control_cycle");
    g.bench_function(name, |b| {
        b.iter(|| {
            let a = act(&o);
            let st = env.step(&a).expect("step");
            o = if st.done() {
                env.reset(None).expect("reset").0
            } else {
                st.obs
            };
            st.reward
        });
    });
    g.finish();
}

fn grad_group<M: Measurement>(c: &mut Criterion<M>) -> BenchmarkGroup<'_, M> {
    let mut g = c.benchmark_group("grad_step");
    // Milliseconds per iteration: flat sampling keeps the 3 s budget.
    g.sampling_mode(SamplingMode::Flat);
    g.sample_size(20);
    g
}

/// `grad_step/<name>` (one env step's worth of updates), then inference and control cycle.
fn bench_off_policy<C, M: Measurement>(c: &mut Criterion<M>, name: &str, cfg: &C) -> Filled<C>
where
    C: BuildOffPolicy<QuadTargetEnv, Algorithm = ActorCritic<C>> + Serialize + Clone,
{
    let mut f = fill(name, cfg);
    let per_step = f.algo.schedule().gradient_steps;
    let mut g = grad_group(c);
    g.bench_function(name, |b| {
        b.iter(|| {
            for _ in 0..per_step {
                f.learn();
            }
        });
    });
    g.finish();
    let mut agent: Agent = f.algo.agent();
    let obs = f.obs.clone();
    bench_acting(c, name, &obs, |o| agent.predict(o).expect("predict"));
    f
}

/// Times only the second (`second = true`) or the first call of each pair of `learn` calls,
/// the pairs aligned on TD3's delay phase (the actor moves on every even call).
fn bench_td3_phase<C: Serialize, M: Measurement>(
    c: &mut Criterion<M>,
    m: &M,
    name: &str,
    f: &mut Filled<C>,
    second: bool,
) {
    let mut g = grad_group(c);
    g.bench_function(name, |b| {
        b.iter_custom(|iters| {
            if f.calls % 2 == 1 {
                f.learn();
            }
            let mut timed = m.zero();
            for _ in 0..iters {
                if second {
                    f.learn();
                }
                let t0 = m.start();
                f.learn();
                timed = m.add(&timed, &m.end(t0));
                if !second {
                    f.learn();
                }
            }
            timed
        });
    });
    g.finish();
}

fn off_policy<M: Measurement>(c: &mut Criterion<M>, m: &M) {
    bench_off_policy(c, "ddpg", &DdpgConfig::etgl_paper());
    let mut td3 = bench_off_policy(c, "td3", &Td3Config::etgl_paper());
    bench_td3_phase(c, m, "td3-critic", &mut td3, false);
    bench_td3_phase(c, m, "td3-critic-actor", &mut td3, true);
    drop(td3);
    let mut sd3 = bench_off_policy(c, "sd3", &Sd3Config::etgl_paper());
    let mut g = grad_group(c);
    g.bench_function("sd3-one-pair", |b| b.iter(|| sd3.learn()));
    g.finish();
    drop(sd3);
    bench_off_policy(c, "sac", &SacConfig::etgl_paper());
    bench_off_policy(c, "etgl", &EtglConfig::default());
}

/// PPO with the paper's networks: 400-300 ReLU policy and value nets, batch 64.
fn ppo<M: Measurement>(c: &mut Criterion<M>) {
    let net = NetConfig {
        hidden: vec![400, 300],
        activation: Activation::Relu,
        ..NetConfig::default()
    };
    let mut cfg = PpoConfig::default();
    cfg.rollout.net = net.clone();
    cfg.batch_size = 64;
    cfg.n_epochs = 1;
    cfg.validate().expect("ppo config");
    let mut env = env();
    let (od, ad) = (env.observation_space().flat_dim(), 4);
    let mut model =
        PgModel::new(od, Head::Gaussian { dim: ad }, &net, SEED, SEED + 1).expect("ppo model");
    let mut adam = Adam::new(AdamConfig::with_lr(cfg.learning_rate), &model).expect("adam");

    // A 64-step rollout of the env with the policy's own samples.
    let len = cfg.batch_size;
    let mut rng = rng_from_seed(SEED);
    let mut r = Rollout {
        n_envs: 1,
        obs_dim: od,
        act_dim: ad,
        ..Rollout::default()
    };
    let value = |m: &mut PgModel, o: &[f32]| {
        m.values(&Tensor::from_slice(&[1, od], o).expect("row"))
            .expect("value")
            .data()[0]
    };
    let (mut obs, _) = env.reset(Some(SEED)).expect("reset");
    let mut episode = 0;
    for _ in 0..len {
        let x = Tensor::from_slice(&[1, od], &obs).expect("row");
        let out = model.pi.net.predict(&x).expect("forward");
        let ls = model.pi.log_std.value.data().to_vec();
        let a = model.pi.head.sample(out.row(0), &ls, &mut rng);
        let lp = model.pi.head.log_prob(&out, &ls, &a)[0];
        let v = value(&mut model, &obs);
        let clipped: Vec<f32> = a.iter().map(|v| v.clamp(-1.0, 1.0)).collect();
        let st = env.step(&clipped).expect("step");
        r.obs.extend_from_slice(&obs);
        r.actions.extend_from_slice(&a);
        r.log_probs.push(lp);
        r.values.push(v);
        r.rewards.push(st.reward as f32);
        r.terminated.push(st.terminated);
        r.truncated.push(st.truncated);
        r.final_values.push(if st.truncated && !st.terminated {
            value(&mut model, &st.obs)
        } else {
            0.0
        });
        obs = if st.done() {
            episode += 1;
            env.reset(Some(SEED + episode)).expect("reset").0
        } else {
            st.obs
        };
    }
    r.last_values = vec![value(&mut model, &obs)];
    eprintln!("ppo: a {len}-step rollout of {episode} episode end(s)");

    let mut g = grad_group(c);
    g.bench_function("ppo", |b| {
        b.iter(|| ppo_update(&cfg, &mut model, &mut adam, &r, &mut rng, 0).expect("ppo update"));
    });
    g.finish();

    let mut agent: PgAgent<Vec<f32>> =
        PgAgent::new(model, None, env.action_space().clone(), "ppo", SEED).expect("agent");
    bench_acting(c, "ppo", &obs, |o| agent.predict(o).expect("predict"));
}

fn env_step<M: Measurement>(c: &mut Criterion<M>) {
    let mut env = env();
    let space: Space = env.action_space().clone();
    let mut rng = rng_from_seed(SEED);
    let actions: Vec<Vec<f32>> = (0..1024)
        .map(|_| Vec::<f32>::sample_from(&space, &mut rng).expect("matching space"))
        .collect();
    env.reset(Some(SEED)).expect("reset");
    let mut i = 0usize;
    let mut g = c.benchmark_group("env_step");
    g.bench_function("quad-target", |b| {
        b.iter(|| {
            let s = env.step(&actions[i & 1023]).expect("step");
            i += 1;
            if s.done() {
                env.reset(None).expect("reset");
            }
            s.reward
        });
    });
    g.finish();
}

fn run<M: Measurement>(m: M, timer: &M) {
    let mut c = criterion_config(m);
    env_step(&mut c);
    off_policy(&mut c, timer);
    ppo(&mut c);
    c.final_summary();
}

fn main() {
    if std::env::var_os("KESTREL_BENCH_CPU_TIME").is_some_and(|v| v != "0") {
        run(ThreadCpuTime, &ThreadCpuTime);
    } else {
        run(WallTime, &WallTime);
    }
}
