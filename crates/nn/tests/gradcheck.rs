//! Backward passes and JVPs against central finite differences; conv and matmul against naive
//! loops.

use kestrel_nn::{
    Activation, Conv2d, Layer, Linear, MultiInputConfig, MultiInputNet, Parameters, Sequential,
    Tensor,
};
use proptest::prelude::*;

/// Something with a forward, a backward and parameters.
trait Net: Parameters {
    fn fwd(&mut self, x: &Tensor) -> Tensor;
    fn bwd(&mut self, g: &Tensor) -> Tensor;
}

impl Net for Layer {
    fn fwd(&mut self, x: &Tensor) -> Tensor {
        self.forward(x).unwrap()
    }
    fn bwd(&mut self, g: &Tensor) -> Tensor {
        self.backward(g).unwrap()
    }
}

impl Net for Sequential {
    fn fwd(&mut self, x: &Tensor) -> Tensor {
        self.forward(x).unwrap()
    }
    fn bwd(&mut self, g: &Tensor) -> Tensor {
        self.backward(g).unwrap()
    }
}

/// `L = Σ r ⊙ f(x)`, accumulated in f64.
fn objective(net: &mut impl Net, x: &Tensor, r: &Tensor) -> f64 {
    let y = net.fwd(x);
    y.data()
        .iter()
        .zip(r.data())
        .map(|(&a, &b)| a as f64 * b as f64)
        .sum()
}

/// Central difference from `L(x+h), L(x), L(x-h)`, or None when the two one-sided differences
/// disagree (a ReLU kink inside `[x-h, x+h]`: no derivative to compare with).
fn central(lp: f64, l0: f64, lm: f64, h: f32) -> Option<f64> {
    let h = h as f64;
    let (fp, fm) = ((lp - l0) / h, (l0 - lm) / h);
    ((fp - fm).abs() <= 0.05 * fp.abs().max(fm.abs()) + 2e-3).then_some((lp - lm) / (2.0 * h))
}

fn close(analytic: f32, fd: f64, what: &str) {
    let tol = 3e-3 + 3e-2 * fd.abs().max(analytic.abs() as f64);
    assert!(
        (analytic as f64 - fd).abs() <= tol,
        "{what}: analytic {analytic} vs finite difference {fd}"
    );
}

/// Checks input and parameter gradients of `net` at `x` against central differences.
/// `max_params` limits how many parameters are probed (spread evenly).
fn gradcheck(net: &mut impl Net, x: &Tensor, h: f32, max_params: usize) {
    let y = net.fwd(x);
    let r = Tensor::randn(y.shape(), 99);
    net.zero_grad();
    let _ = net.fwd(x);
    let dx = net.bwd(&r);
    assert_eq!(dx.shape(), x.shape());
    // Input gradient.
    let n_in = x.len();
    let stride_in = (n_in / max_params).max(1);
    for i in (0..n_in).step_by(stride_in) {
        let mut xp = x.clone();
        xp.data_mut()[i] += h;
        let mut xm = x.clone();
        xm.data_mut()[i] -= h;
        let fd = (objective(net, &xp, &r) - objective(net, &xm, &r)) / (2.0 * h as f64);
        close(dx.data()[i], fd, &format!("input grad [{i}]"));
    }
    // Parameter gradients.
    let grads = net.flat_grads();
    let theta = net.flat_params();
    let stride = (theta.len() / max_params).max(1);
    for i in (0..theta.len()).step_by(stride) {
        let mut tp = theta.clone();
        tp[i] += h;
        net.set_flat_params(&tp).unwrap();
        let lp = objective(net, x, &r);
        tp[i] = theta[i] - h;
        net.set_flat_params(&tp).unwrap();
        let lm = objective(net, x, &r);
        net.set_flat_params(&theta).unwrap();
        close(
            grads[i],
            (lp - lm) / (2.0 * h as f64),
            &format!("param grad [{i}]"),
        );
    }
}

/// Inputs bounded away from 0 so ReLU kinks stay outside `[x - h, x + h]`.
fn away_from_zero(t: &Tensor) -> Tensor {
    t.map(|v| {
        if v.abs() < 0.1 {
            v.signum() * 0.1 + v
        } else {
            v
        }
    })
}

fn cfg() -> ProptestConfig {
    ProptestConfig::with_cases(24)
}

proptest! {
    #![proptest_config(cfg())]

    #[test]
    fn linear_backward(b in 1usize..7, n_in in 1usize..12, n_out in 1usize..10, seed in 0u64..1000) {
        let mut l = Layer::Linear(Linear::new(n_in, n_out, seed));
        let x = Tensor::randn(&[b, n_in], seed + 1);
        gradcheck(&mut l, &x, 1e-2, 400);
    }

    #[test]
    fn activation_backward(b in 1usize..5, n in 1usize..20, which in 0usize..4, seed in 0u64..1000) {
        let act = [Activation::Relu, Activation::LeakyRelu(0.1), Activation::Tanh, Activation::Sigmoid][which];
        let mut l: Layer = act.into();
        let x = away_from_zero(&Tensor::randn(&[b, n], seed));
        gradcheck(&mut l, &x, 1e-2, 400);
    }

    #[test]
    fn flatten_backward(b in 1usize..4, c in 1usize..4, h in 1usize..5, w in 1usize..5, seed in 0u64..1000) {
        let mut l = Layer::flatten();
        let x = Tensor::randn(&[b, c, h, w], seed);
        let y = l.forward(&x).unwrap();
        prop_assert_eq!(y.shape(), &[b, c * h * w]);
        gradcheck(&mut l, &x, 1e-2, 400);
    }

    #[test]
    fn conv_backward(
        b in 1usize..3, c in 1usize..4, oc in 1usize..4, k in 1usize..4, s in 1usize..3,
        p in 0usize..2, extra_h in 0usize..5, extra_w in 0usize..5, seed in 0u64..1000,
    ) {
        let (h, w) = (k + extra_h, k + extra_w);
        let mut l = Layer::Conv2d(Conv2d::new(c, oc, k, s, p, seed).unwrap());
        let x = Tensor::randn(&[b, c, h, w], seed + 1);
        gradcheck(&mut l, &x, 1e-2, 400);
    }

    #[test]
    fn mlp_backward(b in 1usize..6, sizes in prop::collection::vec(1usize..9, 2..5), which in 0usize..3, seed in 0u64..1000) {
        let act = [Activation::Tanh, Activation::Sigmoid, Activation::Tanh][which];
        let out = if which == 2 { Some(Activation::Tanh) } else { None };
        let mut net = Sequential::mlp(&sizes, act, out, seed).unwrap();
        let x = Tensor::randn(&[b, sizes[0]], seed + 1);
        gradcheck(&mut net, &x, 1e-2, 400);
    }

    #[test]
    fn small_cnn_backward(b in 1usize..3, seed in 0u64..1000) {
        let mut net = Sequential::new(vec![
            Conv2d::new(2, 3, 3, 2, 1, seed).unwrap().into(),
            Activation::Tanh.into(),
            Conv2d::new(3, 2, 2, 1, 0, seed + 1).unwrap().into(),
            Activation::Sigmoid.into(),
            Layer::flatten(),
            Linear::new(2 * 2 * 2, 3, seed + 2).into(),
        ]);
        let x = Tensor::randn(&[b, 2, 6, 6], seed + 3);
        gradcheck(&mut net, &x, 1e-2, 200);
    }

    /// The JVP equals the finite-difference directional derivative, and is the adjoint of the
    /// VJP (`<r, J v> = <Jᵀ r, v>`).
    #[test]
    fn jvp_matches_finite_differences(
        b in 1usize..6, sizes in prop::collection::vec(1usize..9, 2..5),
        with_params in any::<bool>(), with_input in any::<bool>(), seed in 0u64..1000,
    ) {
        let mut net = Sequential::mlp(&sizes, Activation::Tanh, Some(Activation::Tanh), seed).unwrap();
        let x = Tensor::randn(&[b, sizes[0]], seed + 1);
        let n = net.num_params();
        let v = Tensor::randn(&[n], seed + 2).scale(0.1).into_vec();
        let u = Tensor::randn(x.shape(), seed + 3);
        let vp = with_params.then_some(v.as_slice());
        let ui = with_input.then_some(&u);
        let (y, dy) = net.jvp(&x, vp, ui).unwrap();
        let y_ref = net.predict(&x).unwrap();
        for (a, b) in y.data().iter().zip(y_ref.data()) {
            prop_assert!((a - b).abs() < 1e-5);
        }
        let h = 1e-2f32;
        let theta = net.flat_params();
        let shifted = |sign: f32, net: &mut Sequential| {
            let t: Vec<f32> = theta.iter().zip(&v).map(|(&p, &d)| if with_params { p + sign * h * d } else { p }).collect();
            net.set_flat_params(&t).unwrap();
            let xs = if with_input { x.zip_map(&u, |a, d| a + sign * h * d).unwrap() } else { x.clone() };
            let out = net.predict(&xs).unwrap();
            net.set_flat_params(&theta).unwrap();
            out
        };
        let yp = shifted(1.0, &mut net);
        let ym = shifted(-1.0, &mut net);
        for i in 0..dy.len() {
            let fd = (yp.data()[i] as f64 - ym.data()[i] as f64) / (2.0 * h as f64);
            close(dy.data()[i], fd, &format!("jvp [{i}]"));
        }
        // Adjointness against backward.
        let r = Tensor::randn(dy.shape(), seed + 4);
        net.zero_grad();
        net.forward(&x).unwrap();
        let dx = net.backward(&r).unwrap();
        let lhs: f64 = r.data().iter().zip(dy.data()).map(|(&a, &b)| a as f64 * b as f64).sum();
        let mut rhs = 0.0f64;
        if with_params {
            rhs += net.flat_grads().iter().zip(&v).map(|(&a, &b)| a as f64 * b as f64).sum::<f64>();
        }
        if with_input {
            rhs += dx.data().iter().zip(u.data()).map(|(&a, &b)| a as f64 * b as f64).sum::<f64>();
        }
        prop_assert!((lhs - rhs).abs() < 1e-3 * (1.0 + lhs.abs()), "{} vs {}", lhs, rhs);
    }

    #[test]
    fn conv_jvp_matches_finite_differences(seed in 0u64..1000) {
        let net = Sequential::new(vec![
            Conv2d::new(2, 3, 3, 2, 1, seed).unwrap().into(),
            Activation::Tanh.into(),
            Layer::flatten(),
            Linear::new(3 * 3 * 3, 2, seed + 2).into(),
        ]);
        let x = Tensor::randn(&[2, 2, 5, 5], seed + 3);
        let v = Tensor::randn(&[net.num_params()], seed + 4).scale(0.1).into_vec();
        let u = Tensor::randn(x.shape(), seed + 5);
        let (_, dy) = net.jvp(&x, Some(&v), Some(&u)).unwrap();
        let h = 1e-2f32;
        let theta = net.flat_params();
        let mut n2 = net.clone();
        let mut eval = |sign: f32| {
            let t: Vec<f32> = theta.iter().zip(&v).map(|(&p, &d)| p + sign * h * d).collect();
            n2.set_flat_params(&t).unwrap();
            n2.predict(&x.zip_map(&u, |a, d| a + sign * h * d).unwrap()).unwrap()
        };
        let (yp, ym) = (eval(1.0), eval(-1.0));
        for i in 0..dy.len() {
            let fd = (yp.data()[i] as f64 - ym.data()[i] as f64) / (2.0 * h as f64);
            close(dy.data()[i], fd, &format!("conv jvp [{i}]"));
        }
    }

    #[test]
    fn conv_matches_naive(
        b in 1usize..3, c in 1usize..4, oc in 1usize..5, kh in 1usize..5, kw in 1usize..5,
        s in 1usize..4, p in 0usize..3, extra_h in 0usize..7, extra_w in 0usize..7, seed in 0u64..1000,
    ) {
        let (h, w) = (kh + extra_h, kw + extra_w);
        let mut conv = Conv2d::with_init(c, oc, (kh, kw), s, p, kestrel_nn::Init::UniformFanIn, seed).unwrap();
        let x = Tensor::randn(&[b, c, h, w], seed + 1);
        let y = conv.forward(&x).unwrap();
        let oh = (h + 2 * p - kh) / s + 1;
        let ow = (w + 2 * p - kw) / s + 1;
        prop_assert_eq!(y.shape(), &[b, oc, oh, ow]);
        let wt = conv.weight.value.data();
        let bias = conv.bias.value.data();
        for n in 0..b { for o in 0..oc { for oy in 0..oh { for ox in 0..ow {
            let mut acc = bias[o] as f64;
            for ci in 0..c { for i in 0..kh { for j in 0..kw {
                let iy = (oy * s + i) as isize - p as isize;
                let ix = (ox * s + j) as isize - p as isize;
                if iy >= 0 && ix >= 0 && (iy as usize) < h && (ix as usize) < w {
                    acc += wt[((o * c + ci) * kh + i) * kw + j] as f64
                        * x.data()[((n * c + ci) * h + iy as usize) * w + ix as usize] as f64;
                }
            }}}
            let got = y.data()[((n * oc + o) * oh + oy) * ow + ox] as f64;
            prop_assert!((got - acc).abs() < 1e-4 * (1.0 + acc.abs()), "{} vs {}", got, acc);
        }}}}
        // The inference path agrees.
        let yp = Sequential::new(vec![conv.clone().into()]).predict(&x).unwrap();
        for (a, b) in yp.data().iter().zip(y.data()) {
            prop_assert!((a - b).abs() < 1e-5 * (1.0 + b.abs()));
        }
    }

    #[test]
    fn matmul_matches_naive(m in 1usize..40, n in 1usize..40, k in 1usize..40, ta in any::<bool>(), tb in any::<bool>(), seed in 0u64..1000) {
        let a = Tensor::randn(&if ta { [k, m] } else { [m, k] }, seed);
        let bm = Tensor::randn(&if tb { [n, k] } else { [k, n] }, seed + 1);
        let c = a.matmul_t(ta, &bm, tb).unwrap();
        prop_assert_eq!(c.shape(), &[m, n]);
        let ga = |i: usize, l: usize| if ta { a.data()[l * m + i] } else { a.data()[i * k + l] };
        let gb = |l: usize, j: usize| if tb { bm.data()[j * k + l] } else { bm.data()[l * n + j] };
        for i in 0..m { for j in 0..n {
            let r: f64 = (0..k).map(|l| ga(i, l) as f64 * gb(l, j) as f64).sum();
            prop_assert!((c.data()[i * n + j] as f64 - r).abs() < 1e-4 * (1.0 + r.abs()));
        }}
    }

    /// predict (no cache, matvec at small batch) agrees with forward (GEMM).
    #[test]
    fn predict_matches_forward(b in 1usize..9, seed in 0u64..1000) {
        let mut net = Sequential::mlp(&[36, 64, 48, 4], Activation::Relu, Some(Activation::Tanh), seed).unwrap();
        let x = Tensor::randn(&[b, 36], seed + 1);
        let y = net.forward(&x).unwrap();
        let mut out = Tensor::default();
        net.predict_into(&x, &mut out).unwrap();
        prop_assert_eq!(out.shape(), y.shape());
        for (a, b) in out.data().iter().zip(y.data()) {
            prop_assert!((a - b).abs() < 1e-5);
        }
    }
}

#[test]
fn multi_input_backward() {
    let cfg = MultiInputConfig {
        image: (1, 36, 36),
        vector_dim: 3,
        vector_hidden: 16,
        head_hidden: vec![8],
        outputs: 2,
    };
    let mut net = MultiInputNet::new(&cfg, 5).unwrap();
    let img = Tensor::rand_uniform(&[2, 1, 36, 36], 0.0, 1.0, 6);
    let vec = Tensor::randn(&[2, 3], 7);
    let y = net.forward(&img, &vec).unwrap();
    assert_eq!(y.shape(), &[2, 2]);
    let r = Tensor::randn(&[2, 2], 8);
    net.zero_grad();
    net.forward(&img, &vec).unwrap();
    let (gi, gv) = net.backward(&r).unwrap();
    let obj = |net: &mut MultiInputNet, img: &Tensor, vec: &Tensor| -> f64 {
        let y = net.predict(img, vec).unwrap();
        y.data()
            .iter()
            .zip(r.data())
            .map(|(&a, &b)| a as f64 * b as f64)
            .sum()
    };
    let h = 1e-3f32;
    let l0 = obj(&mut net, &img, &vec);
    let mut checked = 0;
    let mut probes = 0;
    let mut probe = |analytic: f32, lp: f64, lm: f64, what: String| {
        probes += 1;
        if let Some(fd) = central(lp, l0, lm, h) {
            close(analytic, fd, &what);
            checked += 1;
        }
    };
    for i in 0..vec.len() {
        let (mut p, mut m) = (vec.clone(), vec.clone());
        p.data_mut()[i] += h;
        m.data_mut()[i] -= h;
        probe(
            gv.data()[i],
            obj(&mut net, &img, &p),
            obj(&mut net, &img, &m),
            format!("vector grad {i}"),
        );
    }
    for i in (0..img.len()).step_by(97) {
        let (mut p, mut m) = (img.clone(), img.clone());
        p.data_mut()[i] += h;
        m.data_mut()[i] -= h;
        probe(
            gi.data()[i],
            obj(&mut net, &p, &vec),
            obj(&mut net, &m, &vec),
            format!("image grad {i}"),
        );
    }
    let grads = net.flat_grads();
    let theta = net.flat_params();
    for i in (0..theta.len()).step_by(theta.len() / 60) {
        let mut t = theta.clone();
        t[i] += h;
        net.set_flat_params(&t).unwrap();
        let lp = obj(&mut net, &img, &vec);
        t[i] = theta[i] - h;
        net.set_flat_params(&t).unwrap();
        let lm = obj(&mut net, &img, &vec);
        net.set_flat_params(&theta).unwrap();
        probe(grads[i], lp, lm, format!("param {i}"));
    }
    assert!(
        checked * 10 >= probes * 9,
        "only {checked} of {probes} probes were smooth"
    );
    let names = net.param_names();
    assert_eq!(names[0], "cnn.0.weight");
    assert!(names.contains(&"cnn.7.weight".to_string()));
    assert!(names.contains(&"vector.0.bias".to_string()));
    assert_eq!(names.last().unwrap(), "head.2.bias");
}

#[test]
fn nature_cnn_shapes_and_names() {
    let net = Sequential::nature_cnn(1, 150, 150, 0).unwrap();
    assert_eq!(net.output_shape(&[2, 1, 150, 150]).unwrap(), vec![2, 256]);
    let names = net.param_names();
    assert_eq!(
        names,
        [
            "0.weight", "0.bias", "2.weight", "2.bias", "4.weight", "4.bias", "7.weight", "7.bias"
        ]
    );
    let shapes: Vec<Vec<usize>> = net
        .params()
        .iter()
        .map(|p| p.value.shape().to_vec())
        .collect();
    assert_eq!(shapes[0], vec![32, 1, 8, 8]);
    assert_eq!(shapes[6], vec![256, 14400]);
    assert!(Sequential::nature_cnn(1, 20, 20, 0).is_err());
}

#[test]
fn backward_variants_agree() {
    let mut a = Sequential::mlp(&[5, 7, 3], Activation::Relu, None, 3).unwrap();
    let mut b = a.clone();
    let x = Tensor::randn(&[4, 5], 1);
    let g = Tensor::randn(&[4, 3], 2);
    a.forward(&x).unwrap();
    let dx = a.backward(&g).unwrap();
    b.forward(&x).unwrap();
    b.backward_params(&g).unwrap();
    assert_eq!(a.flat_grads(), b.flat_grads());
    b.zero_grad();
    let dx2 = b.backward_input(&g).unwrap();
    assert_eq!(dx, dx2);
    assert_eq!(b.grad_norm(), 0.0);
    // Backward without forward is an error, not a panic.
    let mut c = Sequential::mlp(&[5, 7, 3], Activation::Relu, None, 3).unwrap();
    assert!(c.backward(&g).is_err());
    // Wrong shapes are errors.
    assert!(a.forward(&Tensor::zeros(&[4, 6])).is_err());
    assert!(a.backward(&Tensor::zeros(&[4, 2])).is_err());
}
