//! Image + vector observations (docs/papers.md §3): the policy's log-probabilities and gradients
//! through the multi-input net match finite differences, TRPO's Fisher-vector product
//! through the CNN equals an explicit Fisher, and PPO learns a small synthetic task that
//! needs both the image and the vector.

use kestrel_core::seed::rng_from_seed;
use kestrel_core::{BoxSpace, Env, EnvError, Info, KRng, Space, Step, StopAtReturn, TrainOptions};
use kestrel_nn::{Parameters, Tensor};
use kestrel_pg::rollout::clone_vec;
use kestrel_pg::trpo::{TrpoConfig, fisher_vector_product};
use kestrel_pg::{ActorCritic, Head, NetConfig, ObsLayout, PgNet, PgTrainer, PpoConfig};
use rand::Rng;

/// The smallest image the Nature CNN takes (8×8/4 → 8, 4×4/2 → 3, 3×3/1 → 1).
const S: usize = 36;
const LAYOUT: ObsLayout = ObsLayout::ImageVector {
    image: (1, S, S),
    vector_dim: 2,
};

/// Where is the bright square? Each step shows a 6×6 square in the left or right half of a
/// 36×36 image, and a vector `[flag, noise]`. The right answer is the square's side
/// (0 left, 1 right) when `flag = 0`; `flag = ±1` overrides it (1 for +1, 0 for −1). Reward
/// 1 for a right answer; episodes last 8 steps. Chance scores 4, the optimum 8.
#[derive(Debug, Clone)]
struct Spot {
    rng: KRng,
    t: usize,
    answer: usize,
    obs_space: Space,
    act_space: Space,
}

impl Spot {
    fn new() -> Self {
        Self {
            rng: rng_from_seed(0),
            t: 0,
            answer: 0,
            obs_space: Space::Tuple(vec![
                Space::Box(
                    BoxSpace::new(vec![0.0; S * S], vec![1.0; S * S], vec![1, S, S]).unwrap(),
                ),
                Space::uniform_box(2, -1.0, 1.0).unwrap(),
            ]),
            act_space: Space::Discrete(2),
        }
    }

    fn draw(&mut self) -> Vec<f32> {
        let side = self.rng.random_range(0..2usize);
        let flag: i32 = [-1, 0, 0, 1][self.rng.random_range(0..4usize)];
        self.answer = match flag {
            0 => side,
            1 => 1,
            _ => 0,
        };
        let r = self.rng.random_range(0..=S - 6);
        let c = self.rng.random_range(0..=12) + side * S / 2;
        let mut obs = vec![0.0f32; S * S + 2];
        for y in r..r + 6 {
            for x in c..c + 6 {
                obs[y * S + x] = 1.0;
            }
        }
        obs[S * S] = flag as f32;
        obs[S * S + 1] = self.rng.random_range(-1.0..1.0);
        obs
    }
}

impl Env for Spot {
    type Obs = Vec<f32>;
    type Action = usize;

    fn observation_space(&self) -> &Space {
        &self.obs_space
    }

    fn action_space(&self) -> &Space {
        &self.act_space
    }

    fn reset(&mut self, seed: Option<u64>) -> Result<(Vec<f32>, Info), EnvError> {
        if let Some(s) = seed {
            self.rng = rng_from_seed(s);
        }
        self.t = 0;
        Ok((self.draw(), Info::new()))
    }

    fn step(&mut self, a: &usize) -> Result<Step<Vec<f32>>, EnvError> {
        let reward = f64::from(u8::from(*a == self.answer));
        self.t += 1;
        Ok(Step {
            obs: self.draw(),
            reward,
            terminated: false,
            truncated: self.t == 8,
            info: Info::new(),
        })
    }
}

fn net() -> NetConfig {
    NetConfig {
        ortho_init: false,
        log_std_init: -0.4,
        ..NetConfig::default()
    }
}

/// `b` random observations: a sparse image in [0, 1] and a vector.
fn random_obs(b: usize, seed: u64) -> Tensor {
    let mut rng = rng_from_seed(seed);
    let mut v = Vec::with_capacity(b * LAYOUT.flat_dim());
    for _ in 0..b {
        for _ in 0..S * S {
            v.push(if rng.random_bool(0.3) {
                rng.random_range(0.0..1.0)
            } else {
                0.0
            });
        }
        v.push(rng.random_range(-1.0..1.0));
        v.push(rng.random_range(-1.0..1.0));
    }
    Tensor::from_vec(&[b, LAYOUT.flat_dim()], v).unwrap()
}

#[test]
fn layout_follows_the_observation_space() {
    let env = Spot::new();
    assert_eq!(
        ObsLayout::from_space(env.observation_space()).unwrap(),
        LAYOUT
    );
    assert_eq!(LAYOUT.flat_dim(), 36 * 36 + 2);
    assert_eq!(
        ObsLayout::from_space(&Space::uniform_box(5, -1.0, 1.0).unwrap()).unwrap(),
        ObsLayout::Vector { dim: 5 }
    );
    assert!(ObsLayout::from_space(&Space::Discrete(3)).is_err());
    // Both networks are multi-input nets with PyTorch names.
    let ac = ActorCritic::with_layout(&LAYOUT, Head::Categorical { n: 2 }, &net(), 1, 2).unwrap();
    assert!(matches!(ac.pi.net, PgNet::Multi(_)) && matches!(ac.vf, PgNet::Multi(_)));
    let names = ac.param_names();
    for n in [
        "pi.net.cnn.0.weight",
        "pi.net.vector.0.weight",
        "pi.net.head.0.bias",
        "vf.cnn.7.weight",
    ] {
        assert!(names.iter().any(|x| x == n), "{n} not in {names:?}");
    }
    // A wrong observation length is an error, not a panic.
    let mut ac = ac;
    assert!(ac.predict(&Tensor::zeros(&[1, 10])).is_err());
}

/// `L(θ) = Σ_i w_i log π(a_i|s_i)` through the multi-input net, in f64 from f32 outputs.
fn weighted_log_prob(ac: &mut ActorCritic, obs: &Tensor, acts: &[f32], w: &[f32]) -> f64 {
    let out = ac.pi.net.predict(obs).unwrap();
    let lp = ac.pi.head.log_prob(&out, ac.pi.log_std.value.data(), acts);
    lp.iter()
        .zip(w)
        .map(|(&l, &wi)| f64::from(l) * f64::from(wi))
        .sum()
}

fn check_gradients(head: Head, acts: &[f32], seed: u64) {
    let mut ac = ActorCritic::with_layout(&LAYOUT, head, &net(), seed, seed + 1).unwrap();
    let b = 3;
    let obs = random_obs(b, seed + 2);
    let w = [0.7f32, -1.3, 0.4];
    // Analytic: head gradient, then the network's backward pass.
    let out = ac.pi.net.forward(&obs).unwrap();
    let ls = ac.pi.log_std.value.data().to_vec();
    let (d_out, d_ls) = ac.pi.head.backward(&out, &ls, acts, &w, &[0.0; 3]);
    ac.pi.zero_grad();
    ac.pi.net.backward_params(&d_out).unwrap();
    for (g, d) in ac.pi.log_std.grad.data_mut().iter_mut().zip(&d_ls) {
        *g += d;
    }
    let grads = ac.pi.flat_grads();
    // Numeric: central differences on two coordinates of every parameter tensor.
    let theta = ac.pi.flat_params();
    let mut rng = rng_from_seed(seed + 3);
    let mut off = 0;
    let mut checked = 0;
    let mut kinks = 0;
    let sizes: Vec<usize> = ac.pi.params().iter().map(|p| p.value.len()).collect();
    for n in sizes {
        for _ in 0..2 {
            let k = off + rng.random_range(0..n);
            let mut at = |x: f32| {
                let mut tp = theta.clone();
                tp[k] = x;
                ac.pi.set_flat_params(&tp).unwrap();
                weighted_log_prob(&mut ac, &obs, acts, &w)
            };
            let eps = 1e-3f32;
            let (hi, mid, lo) = (at(theta[k] + eps), at(theta[k]), at(theta[k] - eps));
            let e = f64::from(eps);
            let fd = (hi - lo) / (2.0 * e);
            let g = f64::from(grads[k]);
            let tol = 2e-3 + 3e-2 * g.abs();
            if ((hi - mid) / e - (mid - lo) / e).abs() > tol {
                // A ReLU kink lies within the step (the one-sided quotients disagree):
                // the central quotient is not a derivative there. Rare; counted below.
                kinks += 1;
                continue;
            }
            assert!(
                (fd - g).abs() <= tol,
                "{head:?} param {k}: finite difference {fd} vs gradient {g}"
            );
            checked += 1;
        }
        off += n;
    }
    ac.pi.set_flat_params(&theta).unwrap();
    assert!(
        checked >= 16 && kinks <= 2,
        "{checked} checked, {kinks} kinks"
    );
    // log π itself: the categorical log-softmax sums to one; the Gaussian's by formula.
    let lp = ac.pi.head.log_prob(&out, &ls, acts);
    if let Head::Categorical { n } = head {
        for i in 0..b {
            let total: f64 = (0..n)
                .map(|a| {
                    let l = ac.pi.head.log_prob(
                        &Tensor::from_slice(&[1, n], out.row(i)).unwrap(),
                        &ls,
                        &[a as f32],
                    )[0];
                    f64::from(l).exp()
                })
                .sum();
            assert!((total - 1.0).abs() < 1e-5);
        }
    } else {
        let d = head.action_dim();
        for i in 0..b {
            let mut want = 0.0f64;
            for k in 0..d {
                let (mu, s) = (f64::from(out.row(i)[k]), f64::from(ls[k]).exp());
                let z = (f64::from(acts[i * d + k]) - mu) / s;
                want += -0.5 * z * z - s.ln() - 0.5 * (2.0 * std::f64::consts::PI).ln();
            }
            assert!(
                (f64::from(lp[i]) - want).abs() < 1e-4,
                "{} vs {want}",
                lp[i]
            );
        }
    }
}

#[test]
fn categorical_log_prob_gradients_match_finite_differences() {
    check_gradients(Head::Categorical { n: 3 }, &[2.0, 0.0, 1.0], 11);
}

#[test]
fn gaussian_log_prob_gradients_match_finite_differences() {
    check_gradients(
        Head::Gaussian { dim: 2 },
        &[0.3, -0.2, 1.1, 0.0, -0.7, 0.5],
        21,
    );
}

/// The explicit Fisher `F = (1/B) Σ_s J_sᵀ M_s J_s` with the rows of every `J_s` taken one
/// by one from the backward pass (no JVP involved), applied to `v`, against TRPO's
/// JVP-based product through the CNN.
fn check_fisher(head: Head, seed: u64) {
    let mut ac = ActorCritic::with_layout(&LAYOUT, head, &net(), seed, seed + 1).unwrap();
    let b = 2;
    let obs = random_obs(b, seed + 2);
    let pi = &mut ac.pi;
    let out = pi.net.forward(&obs).unwrap();
    let ls = pi.log_std.value.data().to_vec();
    let k_out = head.outputs();
    let n_net = pi.net.num_params();
    let n_all = pi.num_params();
    let v: Vec<f32> = Tensor::randn(&[n_all], seed + 4).into_vec();
    // Rows of J_s: the gradient of output k of sample s.
    let mut rows = vec![vec![Vec::new(); k_out]; b];
    for (s, row) in rows.iter_mut().enumerate() {
        for (k, r) in row.iter_mut().enumerate() {
            let mut e = Tensor::zeros(&[b, k_out]);
            e.row_mut(s)[k] = 1.0;
            pi.net.forward(&obs).unwrap();
            pi.net.zero_grad();
            pi.net.backward_params(&e).unwrap();
            *r = pi
                .net
                .flat_grads()
                .into_iter()
                .map(f64::from)
                .collect::<Vec<f64>>();
        }
    }
    let mut want = vec![0.0f64; n_all];
    for (s, row) in rows.iter().enumerate() {
        // J_s v.
        let jv: Vec<f64> = row
            .iter()
            .map(|r| r.iter().zip(&v).map(|(&a, &x)| a * f64::from(x)).sum())
            .collect();
        // M_s (J_s v): the head's Fisher in output space, written out.
        let z = out.row(s);
        let mjv: Vec<f64> = match head {
            Head::Categorical { .. } => {
                let m = z.iter().fold(f32::MIN, |a, &x| a.max(x));
                let e: Vec<f64> = z.iter().map(|&x| f64::from(x - m).exp()).collect();
                let tot: f64 = e.iter().sum();
                let p: Vec<f64> = e.iter().map(|x| x / tot).collect();
                let pjv: f64 = p.iter().zip(&jv).map(|(a, c)| a * c).sum();
                (0..k_out).map(|k| p[k] * jv[k] - p[k] * pjv).collect()
            }
            _ => (0..k_out)
                .map(|k| jv[k] * (-2.0 * f64::from(ls[k])).exp())
                .collect(),
        };
        for (k, r) in row.iter().enumerate() {
            for (w, &a) in want.iter_mut().zip(r) {
                *w += a * mjv[k] / b as f64;
            }
        }
    }
    // The log σ block of the Gaussian's Fisher is 2 I.
    for i in n_net..n_all {
        want[i] = 2.0 * f64::from(v[i]);
    }
    let got = fisher_vector_product(pi, &obs, &out, &v).unwrap();
    let scale = want.iter().fold(0.0f64, |a, x| a.max(x.abs()));
    assert!(scale > 1e-4, "degenerate Fisher");
    for (i, (&g, &w)) in got.iter().zip(&want).enumerate() {
        assert!(
            (f64::from(g) - w).abs() <= 1e-4 * scale + 1e-3 * w.abs(),
            "{head:?} element {i}: JVP Fisher {g} vs explicit {w}"
        );
    }
}

#[test]
fn fisher_vector_product_through_the_cnn_matches_explicit_fisher() {
    check_fisher(Head::Categorical { n: 3 }, 31);
    check_fisher(Head::Gaussian { dim: 2 }, 41);
}

fn spot_config() -> PpoConfig {
    let mut c = PpoConfig::default();
    c.rollout.n_envs = 4;
    c.rollout.n_steps = 64;
    c.batch_size = 64;
    c.n_epochs = 4;
    c.learning_rate = 1e-3;
    c.rollout.gamma = 0.5;
    c.rollout.net = NetConfig::default();
    c
}

fn spot_opts(total: u64, seed: u64) -> TrainOptions {
    TrainOptions {
        total_steps: total,
        seed,
        eval_every: 512,
        eval_episodes: 10,
        ..TrainOptions::default()
    }
}

#[test]
fn ppo_learns_where_the_square_is() {
    let mut stop = StopAtReturn(7.5);
    let (mut agent, r) = kestrel_pg::train_with_callbacks(
        &spot_config(),
        Spot::new(),
        Spot::new(),
        &spot_opts(6_144, 0),
        &mut [&mut stop],
    )
    .unwrap();
    let best = r.best_eval_return().unwrap();
    println!(
        "evals (step, mean return): {:?}",
        r.evals
            .iter()
            .map(|e| (e.step, e.mean_return))
            .collect::<Vec<_>>()
    );
    assert!(
        best >= 7.5,
        "best eval {best} of 8 (chance 4), evals {:?}",
        r.evals
    );
    // The agent answers fresh questions right, using both inputs.
    let mut env = Spot::new();
    let (mut obs, _) = env.reset(Some(12345)).unwrap();
    let mut right = 0;
    for _ in 0..200 {
        let a = agent.predict(&obs).unwrap();
        let s = env.step(&a).unwrap();
        right += s.reward as usize;
        obs = if s.truncated {
            env.reset(None).unwrap().0
        } else {
            s.obs
        };
    }
    assert!(right >= 180, "{right} of 200");
}

#[test]
fn trpo_runs_and_resumes_on_image_vector_observations() {
    let mut c = TrpoConfig::default();
    c.rollout.n_envs = 2;
    c.rollout.n_steps = 48;
    c.n_critic_updates = 2;
    let o = spot_opts(288, 3);
    let (a_full, r_full) = kestrel_pg::train(&c, Spot::new(), Spot::new(), &o).unwrap();
    assert_eq!(r_full.steps, 288);
    let mut t = PgTrainer::new(&c, clone_vec(Spot::new(), 2).unwrap(), Spot::new(), &o).unwrap();
    t.run_updates(1, &mut kestrel_core::harness::Callbacks(&mut []))
        .unwrap();
    let ck = t.checkpoint().unwrap();
    drop(t);
    let mut t = PgTrainer::<Spot, TrpoConfig>::restore(
        &c,
        &ck,
        clone_vec(Spot::new(), 2).unwrap(),
        Spot::new(),
        &o,
    )
    .unwrap();
    t.run(&mut kestrel_core::harness::Callbacks(&mut []))
        .unwrap();
    let (a_res, r_res) = t
        .finish(&mut kestrel_core::harness::Callbacks(&mut []))
        .unwrap();
    let bits = |v: Vec<f32>| v.into_iter().map(f32::to_bits).collect::<Vec<_>>();
    assert_eq!(
        bits(a_full.model.flat_params()),
        bits(a_res.model.flat_params())
    );
    // Restored without a run directory, the episode log starts at the checkpoint.
    let rets = |r: &kestrel_core::TrainReport| {
        r.episodes_log
            .iter()
            .map(|e| (e.step, e.ret.to_bits()))
            .collect::<Vec<_>>()
    };
    let (full, res) = (rets(&r_full), rets(&r_res));
    assert!(!res.is_empty());
    assert_eq!(full[full.len() - res.len()..], res[..]);
    // Both networks moved from their initial weights (seeded as the trainer seeds them).
    let seeds = kestrel_core::SeedStream::new(3);
    let fresh = ActorCritic::with_layout(
        &LAYOUT,
        Head::Categorical { n: 2 },
        &c.rollout.net,
        seeds.seed("policy-init"),
        seeds.seed("value-init"),
    )
    .unwrap();
    assert_ne!(
        bits(fresh.pi.flat_params()),
        bits(a_full.model.pi.flat_params())
    );
    assert_ne!(
        bits(fresh.vf.flat_params()),
        bits(a_full.model.vf.flat_params())
    );
}
