//! Optimizers (Adam, SGD), global gradient-norm clipping and target-network updates.

// Unsafe code here: the AVX2 Adam step (a target_feature function).
#![allow(unsafe_code)]

use crate::error::{NnError, Result, shape_err};
use crate::params::{Param, Parameters};

/// Adam hyper-parameters. `Default` is `torch.optim.Adam`'s: lr 1e-3, betas (0.9, 0.999),
/// eps 1e-8, no weight decay.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct AdamConfig {
    /// Learning rate.
    pub lr: f32,
    /// Decay of the first-moment average.
    pub beta1: f32,
    /// Decay of the second-moment average.
    pub beta2: f32,
    /// Added to the denominator.
    pub eps: f32,
    /// L2 penalty added to the gradient (`g + wd * p`), as in `torch.optim.Adam` (not AdamW).
    pub weight_decay: f32,
}

impl Default for AdamConfig {
    fn default() -> Self {
        Self {
            lr: 1e-3,
            beta1: 0.9,
            beta2: 0.999,
            eps: 1e-8,
            weight_decay: 0.0,
        }
    }
}

impl AdamConfig {
    /// The default config with learning rate `lr`.
    pub fn with_lr(lr: f32) -> Self {
        Self {
            lr,
            ..Self::default()
        }
    }

    fn validate(&self) -> Result<()> {
        let ok = self.lr >= 0.0
            && self.lr.is_finite()
            && (0.0..1.0).contains(&self.beta1)
            && (0.0..1.0).contains(&self.beta2)
            && self.eps >= 0.0
            && self.eps.is_finite()
            && self.weight_decay >= 0.0
            && self.weight_decay.is_finite();
        if ok {
            Ok(())
        } else {
            Err(NnError::InvalidArgument(format!(
                "AdamConfig out of range (lr >= 0, betas in [0, 1), eps >= 0, wd >= 0): {self:?}"
            )))
        }
    }
}

fn check_layout(
    names: &[String],
    shapes: &[Vec<usize>],
    ps: &[&mut Param],
    op: &str,
) -> Result<()> {
    if ps.len() != shapes.len() {
        return Err(NnError::InvalidArgument(format!(
            "{op}: optimizer was built for {} parameter tensors, model has {}",
            shapes.len(),
            ps.len()
        )));
    }
    for ((p, s), n) in ps.iter().zip(shapes).zip(names) {
        if p.value.shape() != s.as_slice() {
            return Err(shape_err(
                format!("{op} parameter `{n}`"),
                s,
                p.value.shape(),
            ));
        }
    }
    Ok(())
}

/// Adam (Kingma & Ba 2015), with bias correction computed exactly as `torch.optim.Adam`
/// (single-tensor path, `amsgrad=False`):
///
/// ```text
/// g  = grad + weight_decay * p
/// m  = m + (1 - β1) (g - m)                 # torch's lerp
/// v  = β2 v + (1 - β2) g²
/// p -= (lr / (1 - β1^t)) * m / (sqrt(v) / sqrt(1 - β2^t) + eps)
/// ```
///
/// The bias corrections are computed in f64 (as Python floats in torch), everything per element
/// in f32. One deviation: moments that underflow to subnormal floats are set to zero. Their
/// contribution to an update is below `lr * 1e-30`, invisible to any normal f32 parameter, and
/// subnormal arithmetic would otherwise double the cost of every later step.
#[derive(Debug, Clone, PartialEq)]
pub struct Adam {
    config: AdamConfig,
    pub(crate) step: u64,
    pub(crate) names: Vec<String>,
    pub(crate) shapes: Vec<Vec<usize>>,
    pub(crate) m: Vec<Vec<f32>>,
    pub(crate) v: Vec<Vec<f32>>,
}

impl Adam {
    /// An optimizer for `net`'s parameters (zero moments, step 0).
    pub fn new(config: AdamConfig, net: &(impl Parameters + ?Sized)) -> Result<Self> {
        config.validate()?;
        let ps = net.params();
        Ok(Self {
            config,
            step: 0,
            names: net.param_names(),
            shapes: ps.iter().map(|p| p.value.shape().to_vec()).collect(),
            m: ps.iter().map(|p| vec![0.0; p.value.len()]).collect(),
            v: ps.iter().map(|p| vec![0.0; p.value.len()]).collect(),
        })
    }

    /// The hyper-parameters.
    pub fn config(&self) -> &AdamConfig {
        &self.config
    }

    /// Changes the learning rate (for schedules).
    pub fn set_lr(&mut self, lr: f32) -> Result<()> {
        let c = AdamConfig { lr, ..self.config };
        c.validate()?;
        self.config = c;
        Ok(())
    }

    /// Number of steps taken.
    pub fn steps(&self) -> u64 {
        self.step
    }

    /// One update of every parameter of `net` from its accumulated gradients. Does not zero
    /// the gradients. Errors if `net`'s layout differs from the one the optimizer was built for.
    pub fn step(&mut self, net: &mut (impl Parameters + ?Sized)) -> Result<()> {
        let mut ps = net.params_mut();
        check_layout(&self.names, &self.shapes, &ps, "Adam::step")?;
        self.step += 1;
        let t = self.step as f64;
        let c = self.config;
        let bc1 = 1.0 - (c.beta1 as f64).powf(t);
        let bc2 = 1.0 - (c.beta2 as f64).powf(t);
        let step_size = (c.lr as f64 / bc1) as f32;
        let bc2_sqrt = bc2.sqrt() as f32;
        for ((p, m), v) in ps.iter_mut().zip(&mut self.m).zip(&mut self.v) {
            let Param { value, grad } = &mut **p;
            adam_kernel(
                value.data_mut(),
                grad.data(),
                m,
                v,
                &AdamScalars {
                    one_minus_b1: 1.0 - c.beta1,
                    b2: c.beta2,
                    one_minus_b2: 1.0 - c.beta2,
                    wd: c.weight_decay,
                    eps: c.eps,
                    step_size,
                    bc2_sqrt,
                },
            );
        }
        Ok(())
    }
}

struct AdamScalars {
    one_minus_b1: f32,
    b2: f32,
    one_minus_b2: f32,
    wd: f32,
    eps: f32,
    step_size: f32,
    bc2_sqrt: f32,
}

fn adam_kernel(p: &mut [f32], g: &[f32], m: &mut [f32], v: &mut [f32], s: &AdamScalars) {
    #[cfg(target_arch = "x86_64")]
    {
        if std::arch::is_x86_feature_detected!("avx2") {
            // SAFETY: the CPU supports AVX2, checked just above.
            unsafe { adam_avx2(p, g, m, v, s) };
            return;
        }
    }
    adam_body(p, g, m, v, s);
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn adam_avx2(p: &mut [f32], g: &[f32], m: &mut [f32], v: &mut [f32], s: &AdamScalars) {
    adam_body(p, g, m, v, s);
}

#[allow(clippy::inline_always)] // must inline into the target_feature wrappers
#[inline(always)]
fn adam_body(p: &mut [f32], g: &[f32], m: &mut [f32], v: &mut [f32], s: &AdamScalars) {
    for (((p, &g), m), v) in p.iter_mut().zip(g).zip(m.iter_mut()).zip(v.iter_mut()) {
        let g = if s.wd == 0.0 { g } else { g + s.wd * *p };
        let mn = *m + s.one_minus_b1 * (g - *m);
        let vn = *v * s.b2 + s.one_minus_b2 * g * g;
        // Subnormal moments are flushed to zero: they change no f32 parameter (their update is
        // below lr * 1e-30) but make every later step ~2x slower on x86.
        *m = if mn.abs() < f32::MIN_POSITIVE {
            0.0
        } else {
            mn
        };
        *v = if vn < f32::MIN_POSITIVE { 0.0 } else { vn };
        let denom = v.sqrt() / s.bc2_sqrt + s.eps;
        *p -= s.step_size * (*m / denom);
    }
}

/// SGD hyper-parameters (`torch.optim.SGD` with `dampening = 0`).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct SgdConfig {
    /// Learning rate.
    pub lr: f32,
    /// Momentum factor (0 = plain SGD).
    pub momentum: f32,
    /// L2 penalty added to the gradient.
    pub weight_decay: f32,
    /// Nesterov momentum.
    pub nesterov: bool,
}

impl Default for SgdConfig {
    fn default() -> Self {
        Self {
            lr: 1e-2,
            momentum: 0.0,
            weight_decay: 0.0,
            nesterov: false,
        }
    }
}

/// Stochastic gradient descent with optional (Nesterov) momentum, as `torch.optim.SGD`:
/// `g += wd p; b = μ b + g (b = g on the first step); g = g + μ b if nesterov else b; p -= lr g`.
#[derive(Debug, Clone, PartialEq)]
pub struct Sgd {
    config: SgdConfig,
    names: Vec<String>,
    shapes: Vec<Vec<usize>>,
    buf: Vec<Vec<f32>>,
    started: bool,
}

impl Sgd {
    /// An optimizer for `net`'s parameters.
    pub fn new(config: SgdConfig, net: &(impl Parameters + ?Sized)) -> Result<Self> {
        if !(config.lr >= 0.0 && config.momentum >= 0.0 && config.weight_decay >= 0.0) {
            return Err(NnError::InvalidArgument(format!(
                "SgdConfig out of range: {config:?}"
            )));
        }
        let ps = net.params();
        Ok(Self {
            config,
            names: net.param_names(),
            shapes: ps.iter().map(|p| p.value.shape().to_vec()).collect(),
            buf: ps.iter().map(|p| vec![0.0; p.value.len()]).collect(),
            started: false,
        })
    }

    /// The hyper-parameters.
    pub fn config(&self) -> &SgdConfig {
        &self.config
    }

    /// One update from the accumulated gradients.
    pub fn step(&mut self, net: &mut (impl Parameters + ?Sized)) -> Result<()> {
        let mut ps = net.params_mut();
        check_layout(&self.names, &self.shapes, &ps, "Sgd::step")?;
        let c = self.config;
        for (p, b) in ps.iter_mut().zip(&mut self.buf) {
            let Param { value, grad } = &mut **p;
            for ((p, &g), b) in value
                .data_mut()
                .iter_mut()
                .zip(grad.data())
                .zip(b.iter_mut())
            {
                let mut g = g + c.weight_decay * *p;
                if c.momentum != 0.0 {
                    *b = if self.started { c.momentum * *b + g } else { g };
                    g = if c.nesterov { g + c.momentum * *b } else { *b };
                }
                *p -= c.lr * g;
            }
        }
        self.started = true;
        Ok(())
    }
}

/// Scales all gradients of `net` so that their global L2 norm is at most `max_norm`, as
/// `torch.nn.utils.clip_grad_norm_`: `g *= max_norm / (norm + 1e-6)` when that factor is below 1.
/// Returns the norm before clipping. To clip several nets together, put them in one slice or
/// `Vec` (which implements [`Parameters`]).
pub fn clip_grad_norm(net: &mut (impl Parameters + ?Sized), max_norm: f32) -> Result<f32> {
    if max_norm.is_nan() || max_norm < 0.0 {
        return Err(NnError::InvalidArgument(format!(
            "clip_grad_norm: max_norm must be >= 0, got {max_norm}"
        )));
    }
    let norm = net.grad_norm();
    let coef = max_norm / (norm + 1e-6);
    if coef < 1.0 {
        for p in net.params_mut() {
            p.grad.scale_inplace(coef);
        }
    }
    Ok(norm)
}

fn check_pair(
    target: &mut (impl Parameters + ?Sized),
    online: &(impl Parameters + ?Sized),
    op: &str,
) -> Result<()> {
    let (t, o) = (target.params(), online.params());
    if t.len() != o.len() {
        return Err(NnError::InvalidArgument(format!(
            "{op}: target has {} parameter tensors, online has {}",
            t.len(),
            o.len()
        )));
    }
    for ((a, b), n) in t.iter().zip(&o).zip(online.param_names()) {
        if a.value.shape() != b.value.shape() {
            return Err(shape_err(
                format!("{op} parameter `{n}`"),
                b.value.shape(),
                a.value.shape(),
            ));
        }
    }
    Ok(())
}

/// Soft target update `θ' ← (1 - τ) θ' + τ θ` (Polyak averaging, as in DDPG/TD3/SAC).
pub fn polyak_update(
    target: &mut (impl Parameters + ?Sized),
    online: &(impl Parameters + ?Sized),
    tau: f32,
) -> Result<()> {
    if !(0.0..=1.0).contains(&tau) {
        return Err(NnError::InvalidArgument(format!(
            "polyak_update: tau must be in [0, 1], got {tau}"
        )));
    }
    check_pair(target, online, "polyak_update")?;
    let keep = 1.0 - tau;
    for (t, o) in target.params_mut().into_iter().zip(online.params()) {
        for (a, &b) in t.value.data_mut().iter_mut().zip(o.value.data()) {
            *a = *a * keep + b * tau;
        }
    }
    Ok(())
}

/// Hard target update `θ' ← θ` (DQN).
pub fn hard_update(
    target: &mut (impl Parameters + ?Sized),
    online: &(impl Parameters + ?Sized),
) -> Result<()> {
    check_pair(target, online, "hard_update")?;
    for (t, o) in target.params_mut().into_iter().zip(online.params()) {
        t.value.data_mut().copy_from_slice(o.value.data());
    }
    Ok(())
}
