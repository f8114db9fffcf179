//! Optimizers, clipping, target updates and losses against scalar references.

use kestrel_nn::{
    Activation, Adam, AdamConfig, Init, Parameters, Sequential, Sgd, SgdConfig, Tensor,
    clip_grad_norm, hard_update, loss, polyak_update,
};
use proptest::prelude::*;

/// torch.optim.Adam's single-tensor update for one scalar, in f64.
struct ScalarAdam {
    m: f64,
    v: f64,
    t: i32,
}

impl ScalarAdam {
    fn step(&mut self, p: f64, g: f64, c: &AdamConfig) -> f64 {
        let (b1, b2) = (c.beta1 as f64, c.beta2 as f64);
        let g = g + c.weight_decay as f64 * p;
        self.t += 1;
        self.m = b1 * self.m + (1.0 - b1) * g;
        self.v = b2 * self.v + (1.0 - b2) * g * g;
        let bc1 = 1.0 - b1.powi(self.t);
        let bc2 = 1.0 - b2.powi(self.t);
        let step_size = c.lr as f64 / bc1;
        let denom = self.v.sqrt() / bc2.sqrt() + c.eps as f64;
        p - step_size * self.m / denom
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(32))]

    #[test]
    fn adam_matches_scalar_reference(
        lr in 1e-4f32..1e-1, beta1 in 0.0f32..0.99, beta2 in 0.9f32..0.9999,
        wd in prop_oneof![Just(0.0f32), 0.0f32..0.1], seed in 0u64..1000, steps in 1usize..12,
    ) {
        let cfg = AdamConfig { lr, beta1, beta2, eps: 1e-8, weight_decay: wd };
        let mut net = Sequential::mlp(&[3, 4, 2], Activation::Tanh, None, seed).unwrap();
        let mut adam = Adam::new(cfg, &net).unwrap();
        let mut ref_p: Vec<f64> = net.flat_params().iter().map(|&p| p as f64).collect();
        let mut ref_state: Vec<ScalarAdam> = ref_p.iter().map(|_| ScalarAdam { m: 0.0, v: 0.0, t: 0 }).collect();
        for s in 0..steps {
            // Arbitrary gradients, different every step (some of them zero).
            let g = Tensor::randn(&[net.num_params()], seed * 100 + s as u64).into_vec();
            let mut off = 0;
            for p in net.params_mut() {
                let n = p.grad.len();
                p.grad.data_mut().copy_from_slice(&g[off..off + n]);
                if s == 1 { p.grad.data_mut()[0] = 0.0; }
                off += n;
            }
            let g = net.flat_grads();
            adam.step(&mut net).unwrap();
            for ((p, st), &gi) in ref_p.iter_mut().zip(&mut ref_state).zip(&g) {
                *p = st.step(*p, gi as f64, &cfg);
            }
        }
        prop_assert_eq!(adam.steps(), steps as u64);
        for (a, b) in net.flat_params().iter().zip(&ref_p) {
            prop_assert!((*a as f64 - b).abs() < 1e-5 * (1.0 + b.abs()) + 1e-3 * lr as f64, "{} vs {}", a, b);
        }
    }

    #[test]
    fn sgd_momentum_matches_reference(lr in 1e-3f32..0.5, mom in 0.0f32..0.95, nesterov in any::<bool>(), seed in 0u64..100) {
        let cfg = SgdConfig { lr, momentum: mom, weight_decay: 0.01, nesterov };
        let mut net = Sequential::mlp(&[2, 3, 1], Activation::Tanh, None, seed).unwrap();
        let mut sgd = Sgd::new(cfg, &net).unwrap();
        let mut p: Vec<f64> = net.flat_params().iter().map(|&v| v as f64).collect();
        let mut buf = vec![0.0f64; p.len()];
        for s in 0..5u64 {
            let g = Tensor::randn(&[net.num_params()], seed + 10 * s).into_vec();
            let mut off = 0;
            for q in net.params_mut() {
                let n = q.grad.len();
                q.grad.data_mut().copy_from_slice(&g[off..off + n]);
                off += n;
            }
            sgd.step(&mut net).unwrap();
            for i in 0..p.len() {
                let mut gi = g[i] as f64 + 0.01 * p[i];
                if mom != 0.0 {
                    buf[i] = if s == 0 { gi } else { mom as f64 * buf[i] + gi };
                    gi = if nesterov { gi + mom as f64 * buf[i] } else { buf[i] };
                }
                p[i] -= lr as f64 * gi;
            }
        }
        for (a, b) in net.flat_params().iter().zip(&p) {
            prop_assert!((*a as f64 - b).abs() < 1e-4 * (1.0 + b.abs()));
        }
    }

    #[test]
    fn losses_match_finite_differences(b in 1usize..6, c in 1usize..5, which in 0usize..4, weighted in any::<bool>(), seed in 0u64..1000) {
        let pred = Tensor::randn(&[b, c], seed).scale(2.0);
        let target = Tensor::randn(&[b, c], seed + 1);
        let w = Tensor::rand_uniform(&[b], 0.1, 1.0, seed + 2).into_vec();
        let labels: Vec<usize> = (0..b).map(|i| (i * 7 + seed as usize) % c).collect();
        let f = |p: &Tensor| -> loss::Loss {
            match (which, weighted) {
                (0, false) => loss::mse(p, &target),
                (0, true) => loss::weighted_mse(p, &target, &w),
                (1, false) => loss::huber(p, &target, 1.0),
                (1, true) => loss::weighted_huber(p, &target, 1.0, &w),
                (2, false) => loss::smooth_l1(p, &target, 0.5),
                (2, true) => loss::weighted_smooth_l1(p, &target, 0.5, &w),
                (_, false) => loss::softmax_cross_entropy(p, &labels),
                (_, true) => loss::weighted_softmax_cross_entropy(p, &labels, &w),
            }.unwrap()
        };
        let l = f(&pred);
        // Closed-form value check.
        let mut expect = 0.0f64;
        for i in 0..b {
            let wi = if weighted { w[i] as f64 } else { 1.0 };
            if which == 3 {
                let r = pred.row(i);
                let m = r.iter().fold(f32::NEG_INFINITY, |a, &x| a.max(x)) as f64;
                let lse = m + r.iter().map(|&x| (x as f64 - m).exp()).sum::<f64>().ln();
                expect += wi * (lse - r[labels[i]] as f64) / b as f64;
            } else {
                for j in 0..c {
                    let d = (pred.row(i)[j] - target.row(i)[j]) as f64;
                    let li = match which {
                        0 => d * d,
                        1 => if d.abs() < 1.0 { 0.5 * d * d } else { d.abs() - 0.5 },
                        _ => if d.abs() < 0.5 { 0.5 * d * d / 0.5 } else { d.abs() - 0.25 },
                    };
                    expect += wi * li / (b * c) as f64;
                }
            }
        }
        prop_assert!((l.value as f64 - expect).abs() < 1e-5 * (1.0 + expect.abs()), "{} vs {}", l.value, expect);
        let h = 1e-3f32;
        for i in 0..pred.len() {
            let (mut p, mut m) = (pred.clone(), pred.clone());
            p.data_mut()[i] += h;
            m.data_mut()[i] -= h;
            let fd = (f(&p).value as f64 - f(&m).value as f64) / (2.0 * h as f64);
            prop_assert!((l.grad.data()[i] as f64 - fd).abs() < 2e-3 + 1e-2 * fd.abs(), "grad {}: {} vs {}", i, l.grad.data()[i], fd);
        }
    }
}

#[test]
fn clip_grad_norm_scales_to_max() {
    let mut nets = vec![
        Sequential::mlp(&[3, 4, 1], Activation::Relu, None, 1).unwrap(),
        Sequential::mlp(&[3, 4, 1], Activation::Relu, None, 2).unwrap(),
    ];
    for p in nets.params_mut() {
        p.grad.data_mut().fill(1.0);
    }
    let n = nets.num_params();
    let norm = clip_grad_norm(&mut nets, 0.5).unwrap();
    assert!((norm - (n as f32).sqrt()).abs() < 1e-4);
    assert!((nets.grad_norm() - 0.5).abs() < 1e-4);
    // Below the max: untouched.
    let before = nets.flat_grads();
    clip_grad_norm(&mut nets, 10.0).unwrap();
    assert_eq!(before, nets.flat_grads());
    assert!(clip_grad_norm(&mut nets, -1.0).is_err());
    assert_eq!(nets.param_names()[0], "0.0.weight");
    assert_eq!(nets.param_names()[4], "1.0.weight");
}

#[test]
fn polyak_and_hard_updates() {
    let online = Sequential::mlp(&[3, 4, 2], Activation::Relu, None, 1).unwrap();
    let mut target = Sequential::mlp(&[3, 4, 2], Activation::Relu, None, 2).unwrap();
    let t0 = target.flat_params();
    polyak_update(&mut target, &online, 0.005).unwrap();
    for ((a, b), c) in target
        .flat_params()
        .iter()
        .zip(&t0)
        .zip(online.flat_params())
    {
        assert!((a - (0.995 * b + 0.005 * c)).abs() < 1e-7);
    }
    hard_update(&mut target, &online).unwrap();
    assert_eq!(target.flat_params(), online.flat_params());
    let mut other = Sequential::mlp(&[3, 5, 2], Activation::Relu, None, 2).unwrap();
    assert!(polyak_update(&mut other, &online, 0.1).is_err());
    assert!(polyak_update(&mut target, &online, 1.5).is_err());
}

#[test]
fn orthogonal_init_of_mlp() {
    let mut net = Sequential::mlp(&[8, 64, 64, 2], Activation::Tanh, None, 0).unwrap();
    net.reinit(Init::Orthogonal { gain: 2f32.sqrt() }, 3);
    let w = &net.params()[2].value; // 2.weight, [64, 64]
    let wtw = w.matmul_t(true, w, false).unwrap();
    for i in 0..64 {
        for j in 0..64 {
            let e = if i == j { 2.0 } else { 0.0 };
            assert!((wtw.data()[i * 64 + j] - e).abs() < 1e-4);
        }
    }
    assert!(net.params()[3].value.data().iter().all(|&b| b == 0.0));
}

#[test]
fn adam_rejects_bad_config_and_layout() {
    let net = Sequential::mlp(&[3, 4, 2], Activation::Relu, None, 1).unwrap();
    let bad = AdamConfig {
        beta1: 1.0,
        ..AdamConfig::default()
    };
    assert!(Adam::new(bad, &net).is_err());
    let mut adam = Adam::new(AdamConfig::default(), &net).unwrap();
    let mut other = Sequential::mlp(&[3, 5, 2], Activation::Relu, None, 1).unwrap();
    assert!(adam.step(&mut other).is_err());
    assert_eq!(adam.steps(), 0);
}
