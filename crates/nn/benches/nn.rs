//! Criterion benches beside the PyTorch anchor `shared/anchors/torch_td3_step.py 1`.
//!
//! Throughput is reported in "elem/s" where one element is one floating-point operation, so
//! `Gelem/s` reads as GFLOP/s (single-core sgemm peak on the reference machine: ~150 GFLOP/s).
//!
//! Run: `cargo bench -p kestrel-nn --bench nn -- --warm-up-time 1 --measurement-time 3`

use std::hint::black_box;

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use kestrel_nn::{
    Activation, Adam, AdamConfig, Layer, Linear, Parameters, Sequential, Tensor, loss,
    polyak_update,
};

const S: usize = 36;
const A: usize = 4;
const B: usize = 64;

/// The anchor line of a bench: the target is a ratio to the PyTorch figure of
/// `shared/anchors/torch_td3_step.py 1` run in the same session (machines and load differ, so a
/// fixed time is meaningless); `idle` is that script's figure on an idle reference machine on
/// 2026-12-13, for orientation only.
fn anchor(idle: &str, ratio: f64) -> String {
    format!(
        "target <= {ratio:.2}x the torch anchor measured in the same session \
         (torch on the idle reference machine, 2026-12-13: {idle})"
    )
}

/// Forward FLOPs (multiply + add = 2) of `net` on an input of `in_shape`.
fn fwd_flops(net: &Sequential, in_shape: &[usize]) -> u64 {
    let mut shape = in_shape.to_vec();
    let mut f = 0u64;
    for l in net.layers() {
        let out = l.output_shape(&shape).expect("shape");
        match l {
            Layer::Linear(lin) => {
                f += 2 * (shape[0] * lin.in_features() * lin.out_features()) as u64;
            }
            Layer::Conv2d(c) => {
                let (kh, kw) = c.kernel();
                f += 2 * (out.iter().product::<usize>() * c.in_channels() * kh * kw) as u64;
            }
            _ => {}
        }
        shape = out;
    }
    f
}

/// A TD3 learner written against the public API, as the rl-ac crate would (Fujimoto et al. 2018:
/// clipped double-Q target with target-policy smoothing, delayed actor and target updates).
struct Td3 {
    actor: Sequential,
    actor_t: Sequential,
    critics: [Sequential; 2],
    critics_t: [Sequential; 2],
    actor_opt: Adam,
    critic_opt: Adam,
}

struct Batch {
    s: Tensor,
    a: Tensor,
    r: Tensor,
    s2: Tensor,
    not_done: Tensor,
}

impl Td3 {
    fn new(seed: u64) -> Self {
        let actor = Sequential::mlp(
            &[S, 400, 300, A],
            Activation::Relu,
            Some(Activation::Tanh),
            seed,
        )
        .expect("actor");
        let critic = |k| {
            Sequential::mlp(&[S + A, 400, 300, 1], Activation::Relu, None, seed + k)
                .expect("critic")
        };
        let critics = [critic(1), critic(2)];
        Self {
            actor_t: actor.clone(),
            critics_t: critics.clone(),
            actor_opt: Adam::new(AdamConfig::with_lr(1e-4), &actor).expect("adam"),
            critic_opt: Adam::new(AdamConfig::with_lr(1e-3), &critics).expect("adam"),
            actor,
            critics,
        }
    }

    fn update(&mut self, it: u64, b: &Batch) -> kestrel_nn::Result<()> {
        // Target: y = r + γ (1 - d) min_i Q'_i(s', clip(π'(s') + clip(ε, -c, c), -1, 1)).
        let noise = Tensor::randn(&[B, A], it).scale(0.2).clamp(-0.5, 0.5);
        let a2 = self.actor_t.predict(&b.s2)?.add(&noise)?.clamp(-1.0, 1.0);
        let sa2 = Tensor::concat_cols(&[&b.s2, &a2])?;
        let q1t = self.critics_t[0].predict(&sa2)?;
        let q2t = self.critics_t[1].predict(&sa2)?;
        let y = b.r.add(&q1t.minimum(&q2t)?.mul(&b.not_done)?.scale(0.99))?;
        // Critic step on both heads.
        let sa = Tensor::concat_cols(&[&b.s, &b.a])?;
        self.critics.zero_grad();
        for c in &mut self.critics {
            let q = c.forward(&sa)?;
            c.backward_params(&loss::mse(&q, &y)?.grad)?;
        }
        self.critic_opt.step(&mut self.critics)?;
        if it.is_multiple_of(2) {
            // Actor step: maximize Q1(s, π(s)); dQ/da through the critic's input gradient.
            let pi = self.actor.forward(&b.s)?;
            let q = self.critics[0].forward(&Tensor::concat_cols(&[&b.s, &pi])?)?;
            let g = Tensor::full(q.shape(), -1.0 / B as f32);
            let d_sa = self.critics[0].backward_input(&g)?;
            let d_a = &d_sa.split_cols(&[S, A])?[1];
            self.actor.zero_grad();
            self.actor.backward_params(d_a)?;
            self.actor_opt.step(&mut self.actor)?;
            polyak_update(&mut self.actor_t, &self.actor, 0.005)?;
            polyak_update(&mut self.critics_t, &self.critics, 0.005)?;
        }
        Ok(())
    }
}

fn bench_td3(c: &mut Criterion) {
    let mut td3 = Td3::new(0);
    let batch = Batch {
        s: Tensor::randn(&[B, S], 1),
        a: Tensor::rand_uniform(&[B, A], -1.0, 1.0, 2),
        r: Tensor::randn(&[B, 1], 3),
        s2: Tensor::randn(&[B, S], 4),
        not_done: Tensor::full(&[B, 1], 1.0),
    };
    let fa = fwd_flops(&td3.actor, &[B, S]);
    let fc = fwd_flops(&td3.critics[0], &[B, S + A]);
    // target (actor + 2 critics fwd), critic fwd+bwd x2, actor step every other iteration.
    let flops = fa + 8 * fc + 2 * fa + 3 * fc / 2;
    eprintln!(
        "td3_update: {:.0} MFLOP per update; single-core sgemm peak ~150 GFLOP/s; {}",
        flops as f64 / 1e6,
        anchor("4.79 ms", 0.5)
    );
    let mut g = c.benchmark_group("nn");
    g.throughput(Throughput::Elements(flops));
    let mut it = 0u64;
    g.bench_function("td3_update", |bch| {
        bch.iter(|| {
            td3.update(it, &batch).expect("update");
            it += 1;
        });
    });
    g.finish();
}

fn bench_mlp(c: &mut Criterion) {
    let mut net = Sequential::mlp(&[S + A, 400, 300, 1], Activation::Relu, None, 0).expect("mlp");
    let mut opt = Adam::new(AdamConfig::default(), &net).expect("adam");
    let x = Tensor::randn(&[B, S + A], 1);
    let flops = 3 * fwd_flops(&net, &[B, S + A]);
    eprintln!(
        "mlp400_300_fwd_bwd_adam: {:.1} MFLOP; {}",
        flops as f64 / 1e6,
        anchor("2.03 ms", 0.37)
    );
    let mut g = c.benchmark_group("nn");
    g.throughput(Throughput::Elements(flops));
    g.bench_function("mlp400_300_fwd_bwd_adam_b64", |bch| {
        bch.iter(|| {
            let y = net.forward(&x).expect("fwd");
            let grad = y.scale(2.0 / B as f32); // d mean(y²) / dy
            net.zero_grad();
            net.backward_params(&grad).expect("bwd");
            opt.step(&mut net).expect("adam");
        });
    });
    g.finish();
}

fn bench_actor_inference(c: &mut Criterion) {
    let mut actor = Sequential::mlp(
        &[S, 400, 300, A],
        Activation::Relu,
        Some(Activation::Tanh),
        0,
    )
    .expect("actor");
    let obs = Tensor::randn(&[1, S], 1);
    let mut out = Tensor::default();
    let flops = fwd_flops(&actor, &[1, S]);
    eprintln!(
        "actor_inference_b1: {} kFLOP; {}",
        flops / 1000,
        anchor("35.5 us", 0.14)
    );
    let mut g = c.benchmark_group("nn");
    g.throughput(Throughput::Elements(flops));
    g.bench_function("actor_inference_b1", |bch| {
        bch.iter(|| {
            actor
                .predict_into(black_box(&obs), &mut out)
                .expect("predict");
            black_box(out.data()[0])
        });
    });
    g.finish();
}

fn nature_cnn_with_head() -> Sequential {
    Sequential::nature_cnn(1, 150, 150, 0)
        .expect("cnn")
        .with(Linear::new(256, 6, 1))
}

fn bench_cnn(c: &mut Criterion) {
    let mut cnn = nature_cnn_with_head();
    let mut opt = Adam::new(AdamConfig::with_lr(1e-4), &cnn).expect("adam");
    let img = Tensor::rand_uniform(&[32, 1, 150, 150], 0.0, 1.0, 2);
    let flops = 3 * fwd_flops(&cnn, &[32, 1, 150, 150]);
    eprintln!(
        "nature_cnn150_b32_fwd_bwd_adam: {:.2} GFLOP; {}",
        flops as f64 / 1e9,
        anchor("72.1 ms", 1.0)
    );
    let mut g = c.benchmark_group("nn");
    g.sample_size(10);
    g.throughput(Throughput::Elements(flops));
    g.bench_function("nature_cnn150_b32_fwd_bwd_adam", |bch| {
        bch.iter(|| {
            let y = cnn.forward(&img).expect("fwd");
            let grad = y.scale(2.0 / y.len() as f32); // d mean(y²) / dy
            cnn.zero_grad();
            cnn.backward_params(&grad).expect("bwd");
            opt.step(&mut cnn).expect("adam");
        });
    });
    let mut cnn1 = nature_cnn_with_head();
    let im1 = Tensor::rand_uniform(&[1, 1, 150, 150], 0.0, 1.0, 3);
    let mut out = Tensor::default();
    let f1 = fwd_flops(&cnn1, &[1, 1, 150, 150]);
    eprintln!(
        "nature_cnn150_b1_fwd: {:.1} MFLOP; {}",
        f1 as f64 / 1e6,
        anchor("1.24 ms", 1.0)
    );
    g.sample_size(30);
    g.throughput(Throughput::Elements(f1));
    g.bench_function("nature_cnn150_b1_fwd", |bch| {
        bch.iter(|| {
            cnn1.predict_into(black_box(&im1), &mut out)
                .expect("predict");
            black_box(out.data()[0])
        });
    });
    g.finish();
}

/// Each convolution of the 150 × 150 Nature CNN alone at batch 64 (forward, then backward
/// with input and weight gradients, as in a DQN step; conv 1 also needs no input gradient
/// there, but the bench keeps the three alike), on one thread and on two
/// (`kestrel_nn::set_parallelism`: the batch split into one chunk of images per thread).
fn bench_conv_layers(c: &mut Criterion) {
    use kestrel_nn::{Conv2d, Parallelism, set_parallelism};
    let mut g = c.benchmark_group("nn");
    g.sample_size(10);
    for (name, ic, oc, k, s, hw) in [
        ("conv1_8x8s4_150", 1, 32, 8, 4, 150),
        ("conv2_4x4s2_36", 32, 64, 4, 2, 36),
        ("conv3_3x3s1_17", 64, 64, 3, 1, 17),
    ] {
        let mut conv = Conv2d::new(ic, oc, k, s, 0, 0).expect("conv");
        let x = Tensor::rand_uniform(&[64, ic, hw, hw], 0.0, 1.0, 4);
        let (oh, ow) = conv.output_size(hw, hw).expect("size");
        let gy = Tensor::rand_uniform(&[64, oc, oh, ow], -1.0, 1.0, 5);
        let flops = 3 * 2 * (64 * oc * oh * ow * ic * k * k) as u64;
        g.throughput(Throughput::Elements(flops));
        for (suffix, par) in [
            ("", Parallelism::Sequential),
            ("_2threads", Parallelism::Rayon(2)),
        ] {
            set_parallelism(par);
            g.bench_function(format!("{name}_b64_fwd_bwd{suffix}"), |bch| {
                bch.iter(|| {
                    black_box(conv.forward(&x).expect("fwd"));
                    black_box(conv.backward(&gy).expect("bwd"));
                });
            });
        }
        set_parallelism(Parallelism::Sequential);
    }
    g.finish();
}

criterion_group!(
    benches,
    bench_td3,
    bench_mlp,
    bench_actor_inference,
    bench_cnn,
    bench_conv_layers
);
criterion_main!(benches);
