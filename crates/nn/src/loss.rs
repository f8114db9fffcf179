//! Losses with their gradients, matching `torch.nn.functional` with `reduction="mean"`.
//!
//! Each returns a [`Loss`]: the scalar value and `dLoss/dPred`, ready for `backward`. The weighted
//! variants take one weight per batch row (PER importance-sampling weights): the loss is
//! `(1/N) Σ_i w_i Σ_j l_ij` with `N` the same count as the unweighted mean, so all-ones weights
//! give exactly the unweighted loss. (This is not torch's per-class `weight=` of
//! `cross_entropy`.)

use crate::error::{NnError, Result, shape_err};
use crate::tensor::Tensor;

/// A loss value and its gradient with respect to the prediction (same shape as the prediction).
#[derive(Debug, Clone, PartialEq)]
pub struct Loss {
    /// The scalar loss.
    pub value: f32,
    /// `dLoss / dPrediction`.
    pub grad: Tensor,
}

fn check_pair(pred: &Tensor, target: &Tensor, op: &str) -> Result<()> {
    if pred.shape() == target.shape() {
        Ok(())
    } else {
        Err(shape_err(op, pred.shape(), target.shape()))
    }
}

fn check_weights(pred: &Tensor, weights: Option<&[f32]>, op: &str) -> Result<()> {
    match weights {
        Some(w) if w.len() != pred.rows() => Err(shape_err(op, &[pred.rows()], &[w.len()])),
        _ => Ok(()),
    }
}

/// Element-wise loss `l(d)` and derivative `l'(d)` of `d = pred - target`, averaged.
fn elementwise(
    pred: &Tensor,
    target: &Tensor,
    weights: Option<&[f32]>,
    op: &str,
    f: impl Fn(f32) -> (f32, f32),
) -> Result<Loss> {
    check_pair(pred, target, op)?;
    check_weights(pred, weights, op)?;
    let n = pred.len().max(1);
    let c = pred.cols().max(1);
    let inv = 1.0 / n as f32;
    let mut grad = Tensor::zeros(pred.shape());
    let mut total = 0.0f64;
    for (i, ((g, &p), &t)) in grad
        .data_mut()
        .iter_mut()
        .zip(pred.data())
        .zip(target.data())
        .enumerate()
    {
        let w = weights.map_or(1.0, |w| w[i / c]);
        let (l, d) = f(p - t);
        total += (w * l) as f64;
        *g = w * d * inv;
    }
    Ok(Loss {
        value: (total / n as f64) as f32,
        grad,
    })
}

/// Mean squared error `mean((pred - target)²)`.
pub fn mse(pred: &Tensor, target: &Tensor) -> Result<Loss> {
    elementwise(pred, target, None, "mse", |d| (d * d, 2.0 * d))
}

/// MSE with one weight per batch row.
pub fn weighted_mse(pred: &Tensor, target: &Tensor, weights: &[f32]) -> Result<Loss> {
    elementwise(pred, target, Some(weights), "weighted_mse", |d| {
        (d * d, 2.0 * d)
    })
}

fn huber_fn(delta: f32) -> impl Fn(f32) -> (f32, f32) {
    move |d| {
        let a = d.abs();
        if a < delta {
            (0.5 * d * d, d)
        } else {
            (delta * (a - 0.5 * delta), delta * d.signum())
        }
    }
}

fn check_positive(v: f32, name: &str) -> Result<()> {
    if v > 0.0 && v.is_finite() {
        Ok(())
    } else {
        Err(NnError::InvalidArgument(format!(
            "{name} must be positive, got {v}"
        )))
    }
}

/// `torch.nn.HuberLoss(delta)`: `0.5 d²` if `|d| < delta`, else `delta (|d| - 0.5 delta)`.
pub fn huber(pred: &Tensor, target: &Tensor, delta: f32) -> Result<Loss> {
    check_positive(delta, "huber delta")?;
    elementwise(pred, target, None, "huber", huber_fn(delta))
}

/// Huber loss with one weight per batch row.
pub fn weighted_huber(pred: &Tensor, target: &Tensor, delta: f32, weights: &[f32]) -> Result<Loss> {
    check_positive(delta, "huber delta")?;
    elementwise(
        pred,
        target,
        Some(weights),
        "weighted_huber",
        huber_fn(delta),
    )
}

/// `torch.nn.functional.smooth_l1_loss(beta)` (what SB3's DQN uses, with `beta = 1`):
/// `0.5 d² / beta` if `|d| < beta`, else `|d| - 0.5 beta`. Equals `huber(delta = beta) / beta`.
pub fn smooth_l1(pred: &Tensor, target: &Tensor, beta: f32) -> Result<Loss> {
    check_positive(beta, "smooth_l1 beta")?;
    let h = huber_fn(beta);
    elementwise(pred, target, None, "smooth_l1", move |d| {
        let (l, g) = h(d);
        (l / beta, g / beta)
    })
}

/// Smooth L1 with one weight per batch row.
pub fn weighted_smooth_l1(
    pred: &Tensor,
    target: &Tensor,
    beta: f32,
    weights: &[f32],
) -> Result<Loss> {
    check_positive(beta, "smooth_l1 beta")?;
    let h = huber_fn(beta);
    elementwise(
        pred,
        target,
        Some(weights),
        "weighted_smooth_l1",
        move |d| {
            let (l, g) = h(d);
            (l / beta, g / beta)
        },
    )
}

/// Row-wise softmax of `[batch, classes]` logits (numerically stable).
pub fn softmax(logits: &Tensor) -> Tensor {
    let c = logits.cols().max(1);
    let mut out = logits.clone();
    for r in out.data_mut().chunks_exact_mut(c) {
        let m = r.iter().copied().fold(f32::NEG_INFINITY, f32::max);
        let mut s = 0.0f32;
        for v in r.iter_mut() {
            *v = (*v - m).exp();
            s += *v;
        }
        for v in r.iter_mut() {
            *v /= s;
        }
    }
    out
}

/// Row-wise log-softmax of `[batch, classes]` logits (numerically stable).
pub fn log_softmax(logits: &Tensor) -> Tensor {
    let c = logits.cols().max(1);
    let mut out = logits.clone();
    for r in out.data_mut().chunks_exact_mut(c) {
        let m = r.iter().copied().fold(f32::NEG_INFINITY, f32::max);
        let lse = m + r.iter().map(|&v| (v - m).exp()).sum::<f32>().ln();
        for v in r.iter_mut() {
            *v -= lse;
        }
    }
    out
}

fn cross_entropy_impl(logits: &Tensor, labels: &[usize], weights: Option<&[f32]>) -> Result<Loss> {
    if logits.ndim() != 2 {
        return Err(NnError::InvalidArgument(format!(
            "cross entropy needs [batch, classes] logits, got {:?}",
            logits.shape()
        )));
    }
    let (b, c) = (logits.rows(), logits.cols());
    if labels.len() != b {
        return Err(shape_err("cross entropy labels", &[b], &[labels.len()]));
    }
    check_weights(logits, weights, "cross entropy weights")?;
    if let Some((i, &l)) = labels.iter().enumerate().find(|&(_, &l)| l >= c) {
        return Err(NnError::InvalidArgument(format!(
            "label {l} at row {i} out of range for {c} classes"
        )));
    }
    let logp = log_softmax(logits);
    let mut grad = logp.map(f32::exp);
    let inv = 1.0 / b.max(1) as f32;
    let mut total = 0.0f64;
    for (i, &l) in labels.iter().enumerate() {
        let w = weights.map_or(1.0, |w| w[i]);
        total += -(w * logp.data()[i * c + l]) as f64;
        let r = &mut grad.data_mut()[i * c..(i + 1) * c];
        r[l] -= 1.0;
        for g in r.iter_mut() {
            *g *= w * inv;
        }
    }
    Ok(Loss {
        value: (total / b.max(1) as f64) as f32,
        grad,
    })
}

/// `torch.nn.functional.cross_entropy(logits, labels)`: mean of `-log softmax(logits)[label]`.
pub fn softmax_cross_entropy(logits: &Tensor, labels: &[usize]) -> Result<Loss> {
    cross_entropy_impl(logits, labels, None)
}

/// Softmax cross-entropy with one weight per batch row.
pub fn weighted_softmax_cross_entropy(
    logits: &Tensor,
    labels: &[usize],
    weights: &[f32],
) -> Result<Loss> {
    cross_entropy_impl(logits, labels, Some(weights))
}
