//! Policy heads: the categorical distribution over logits (Discrete actions) and the
//! diagonal Gaussian with a state-independent log-std (Box actions), as in PPO and TRPO.
//!
//! The network outputs `out: [batch, k]` (logits, or means); the Gaussian's `log σ` is one
//! learned vector shared by all states. Each function works on a whole batch and returns
//! per-sample values, plus the exact gradients the learners backpropagate:
//!
//! - categorical: `log π(a|s) = z_a − logsumexp(z)`, `∂/∂z_j = 1[j=a] − p_j`;
//!   `H = −Σ p log p`, `∂H/∂z_j = −p_j (log p_j + H)`;
//!   `KL(p‖q) = Σ p (log p − log q)`; Fisher in logit space `diag(p) − p pᵀ`.
//! - Gaussian: `log π(a|s) = Σ_k −(a_k−μ_k)²/(2σ_k²) − log σ_k − ½ log 2π`,
//!   `∂/∂μ = (a−μ)/σ²`, `∂/∂log σ = (a−μ)²/σ² − 1`; `H = Σ_k ½ + ½ log 2π + log σ_k`;
//!   `KL = Σ log(σ_q/σ_p) + (σ_p² + (μ_p−μ_q)²)/(2σ_q²) − ½`; Fisher `diag(1/σ²)` in `μ`
//!   and `2` in each `log σ_k`.

use kestrel_nn::Tensor;
use rand::Rng;
use rand_distr::StandardNormal;
use serde::{Deserialize, Serialize};

const HALF_LOG_2PI: f32 = 0.918_938_5;

/// Which distribution a policy outputs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[non_exhaustive]
pub enum Head {
    /// Categorical over `n` actions; the network outputs `n` logits.
    Categorical {
        /// Number of actions.
        n: usize,
    },
    /// Diagonal Gaussian over `dim` action elements; the network outputs `dim` means and
    /// `log σ` is a separate state-independent parameter.
    Gaussian {
        /// Action dimension.
        dim: usize,
    },
}

impl Head {
    /// Number of network outputs (logits or means).
    pub fn outputs(&self) -> usize {
        match *self {
            Head::Categorical { n } => n,
            Head::Gaussian { dim } => dim,
        }
    }

    /// Number of `f32` elements of one stored action (1 for a categorical index).
    pub fn action_dim(&self) -> usize {
        match *self {
            Head::Categorical { .. } => 1,
            Head::Gaussian { dim } => dim,
        }
    }

    /// True for the Gaussian head (which has a `log σ` parameter).
    pub fn is_gaussian(&self) -> bool {
        matches!(self, Head::Gaussian { .. })
    }

    /// `log π(a|s)` per sample. `actions` is `[batch * action_dim]` (a categorical action is
    /// its index as an `f32`).
    pub fn log_prob(&self, out: &Tensor, log_std: &[f32], actions: &[f32]) -> Vec<f32> {
        let b = out.rows();
        match *self {
            Head::Categorical { .. } => (0..b)
                .map(|i| {
                    let z = out.row(i);
                    z[actions[i] as usize] - logsumexp(z)
                })
                .collect(),
            Head::Gaussian { dim } => (0..b)
                .map(|i| {
                    let mu = out.row(i);
                    let a = &actions[i * dim..(i + 1) * dim];
                    let mut lp = 0.0;
                    for k in 0..dim {
                        let inv = (-log_std[k]).exp();
                        let u = (a[k] - mu[k]) * inv;
                        lp += -0.5 * u * u - log_std[k] - HALF_LOG_2PI;
                    }
                    lp
                })
                .collect(),
        }
    }

    /// Entropy per sample.
    pub fn entropy(&self, out: &Tensor, log_std: &[f32]) -> Vec<f32> {
        let b = out.rows();
        match *self {
            Head::Categorical { .. } => (0..b)
                .map(|i| {
                    let z = out.row(i);
                    let lse = logsumexp(z);
                    -z.iter()
                        .map(|&v| {
                            let lp = v - lse;
                            lp.exp() * lp
                        })
                        .sum::<f32>()
                })
                .collect(),
            Head::Gaussian { dim } => {
                let h: f32 = (0..dim).map(|k| 0.5 + HALF_LOG_2PI + log_std[k]).sum();
                vec![h; b]
            }
        }
    }

    /// Gradients of `L = Σ_i (g_lp[i] · log π(a_i|s_i) + g_h[i] · H(s_i))`: returns
    /// `(∂L/∂out, ∂L/∂log σ)` (the latter empty for the categorical head).
    pub fn backward(
        &self,
        out: &Tensor,
        log_std: &[f32],
        actions: &[f32],
        g_lp: &[f32],
        g_h: &[f32],
    ) -> (Tensor, Vec<f32>) {
        let b = out.rows();
        let mut d = Tensor::zeros(out.shape());
        match *self {
            Head::Categorical { n } => {
                for i in 0..b {
                    let z = out.row(i);
                    let lse = logsumexp(z);
                    let lp: Vec<f32> = z.iter().map(|&v| v - lse).collect();
                    let h: f32 = -lp.iter().map(|&l| l.exp() * l).sum::<f32>();
                    let a = actions[i] as usize;
                    let dr = d.row_mut(i);
                    for j in 0..n {
                        let p = lp[j].exp();
                        let onehot = if j == a { 1.0 } else { 0.0 };
                        dr[j] = g_lp[i] * (onehot - p) - g_h[i] * p * (lp[j] + h);
                    }
                }
                (d, Vec::new())
            }
            Head::Gaussian { dim } => {
                let mut dls = vec![0.0f32; dim];
                for i in 0..b {
                    let mu = out.row(i);
                    let a = &actions[i * dim..(i + 1) * dim];
                    let dr = d.row_mut(i);
                    for k in 0..dim {
                        let inv = (-log_std[k]).exp();
                        let u = (a[k] - mu[k]) * inv;
                        dr[k] = g_lp[i] * u * inv;
                        dls[k] += g_lp[i] * (u * u - 1.0) + g_h[i];
                    }
                }
                (d, dls)
            }
        }
    }

    /// `KL(old ‖ new)` per sample.
    pub fn kl(&self, old: &Tensor, old_ls: &[f32], new: &Tensor, new_ls: &[f32]) -> Vec<f32> {
        let b = old.rows();
        match *self {
            Head::Categorical { .. } => (0..b)
                .map(|i| {
                    let (p, q) = (old.row(i), new.row(i));
                    let (lp, lq) = (logsumexp(p), logsumexp(q));
                    p.iter()
                        .zip(q)
                        .map(|(&zp, &zq)| {
                            let a = zp - lp;
                            a.exp() * (a - (zq - lq))
                        })
                        .sum::<f32>()
                        .max(0.0)
                })
                .collect(),
            Head::Gaussian { dim } => (0..b)
                .map(|i| {
                    let (mp, mq) = (old.row(i), new.row(i));
                    let mut kl = 0.0;
                    for k in 0..dim {
                        let vp = (2.0 * old_ls[k]).exp();
                        let vq = (2.0 * new_ls[k]).exp();
                        let dm = mp[k] - mq[k];
                        kl += new_ls[k] - old_ls[k] + (vp + dm * dm) / (2.0 * vq) - 0.5;
                    }
                    kl.max(0.0)
                })
                .collect(),
        }
    }

    /// The Fisher metric of the distribution in output space applied to a tangent `d_out`
    /// (`[batch, k]`), at `out`: `(diag(p) − p pᵀ) d` for the categorical head, `d / σ²` for
    /// the Gaussian one. (The `log σ` block of the Gaussian Fisher is `2 I`.)
    pub fn fisher_out(&self, out: &Tensor, log_std: &[f32], d_out: &Tensor) -> Tensor {
        let b = out.rows();
        let mut r = Tensor::zeros(out.shape());
        match *self {
            Head::Categorical { n } => {
                for i in 0..b {
                    let z = out.row(i);
                    let lse = logsumexp(z);
                    let p: Vec<f32> = z.iter().map(|&v| (v - lse).exp()).collect();
                    let dv = d_out.row(i);
                    let pd: f32 = p.iter().zip(dv).map(|(a, b)| a * b).sum();
                    let rr = r.row_mut(i);
                    for j in 0..n {
                        rr[j] = p[j] * (dv[j] - pd);
                    }
                }
            }
            Head::Gaussian { dim } => {
                for i in 0..b {
                    let dv = d_out.row(i);
                    let rr = r.row_mut(i);
                    for k in 0..dim {
                        rr[k] = dv[k] * (-2.0 * log_std[k]).exp();
                    }
                }
            }
        }
        r
    }

    /// Draws an action from the distribution of one output row (a categorical index is
    /// returned as one `f32`).
    pub fn sample(&self, out_row: &[f32], log_std: &[f32], rng: &mut impl Rng) -> Vec<f32> {
        match *self {
            Head::Categorical { .. } => {
                let lse = logsumexp(out_row);
                let u: f32 = rng.random();
                let mut acc = 0.0;
                let mut pick = out_row.len() - 1;
                for (j, &z) in out_row.iter().enumerate() {
                    acc += (z - lse).exp();
                    if u < acc {
                        pick = j;
                        break;
                    }
                }
                vec![pick as f32]
            }
            Head::Gaussian { dim } => (0..dim)
                .map(|k| {
                    let e: f32 = rng.sample(StandardNormal);
                    out_row[k] + log_std[k].exp() * e
                })
                .collect(),
        }
    }

    /// The most likely action of one output row (argmax, or the mean).
    pub fn mode(&self, out_row: &[f32]) -> Vec<f32> {
        match *self {
            Head::Categorical { .. } => {
                let mut best = 0;
                for (j, &z) in out_row.iter().enumerate() {
                    if z > out_row[best] {
                        best = j;
                    }
                }
                vec![best as f32]
            }
            Head::Gaussian { .. } => out_row.to_vec(),
        }
    }
}

/// `log Σ exp(z)`, stabilized by the maximum.
pub(crate) fn logsumexp(z: &[f32]) -> f32 {
    let m = z.iter().copied().fold(f32::NEG_INFINITY, f32::max);
    m + z.iter().map(|&v| (v - m).exp()).sum::<f32>().ln()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn t(rows: &[Vec<f32>]) -> Tensor {
        Tensor::from_rows(rows).unwrap()
    }

    #[test]
    fn categorical_log_prob_and_entropy_closed_form() {
        let h = Head::Categorical { n: 3 };
        let out = t(&[vec![0.0, 1.0, 2.0], vec![-1.0, -1.0, 3.0]]);
        for (i, row) in [[0.0f64, 1.0, 2.0], [-1.0, -1.0, 3.0]].iter().enumerate() {
            let e: Vec<f64> = row.iter().map(|v| v.exp()).collect();
            let s: f64 = e.iter().sum();
            let p: Vec<f64> = e.iter().map(|v| v / s).collect();
            let ent: f64 = -p.iter().map(|q| q * q.ln()).sum::<f64>();
            for a in 0..3 {
                let mut acts = vec![0.0f32; 2];
                acts[i] = a as f32;
                let lp = h.log_prob(&out, &[], &acts);
                assert!((f64::from(lp[i]) - p[a].ln()).abs() < 1e-6);
            }
            let hh = h.entropy(&out, &[]);
            assert!((f64::from(hh[i]) - ent).abs() < 1e-6);
        }
        // Uniform logits: entropy ln 3.
        let u = t(&[vec![5.0, 5.0, 5.0]]);
        assert!((h.entropy(&u, &[])[0] - 3f32.ln()).abs() < 1e-6);
    }

    #[test]
    fn gaussian_log_prob_and_entropy_closed_form() {
        let h = Head::Gaussian { dim: 2 };
        let mu = t(&[vec![0.5, -1.0]]);
        let ls = [0.3f32, -0.7];
        let a = [1.2f32, -0.4];
        let mut e = 0.0f64;
        let mut ent = 0.0f64;
        for k in 0..2 {
            let s = f64::from(ls[k]).exp();
            let x = f64::from(a[k]);
            let m = f64::from(mu.data()[k]);
            // Normal density, then its log.
            let pdf = (-(x - m).powi(2) / (2.0 * s * s)).exp()
                / (s * (2.0 * std::f64::consts::PI).sqrt());
            e += pdf.ln();
            ent += 0.5 * (2.0 * std::f64::consts::PI * std::f64::consts::E * s * s).ln();
        }
        assert!((f64::from(h.log_prob(&mu, &ls, &a)[0]) - e).abs() < 1e-5);
        assert!((f64::from(h.entropy(&mu, &ls)[0]) - ent).abs() < 1e-5);
    }

    /// `backward` against central finite differences of `log_prob` and `entropy`.
    #[test]
    fn gradients_match_finite_differences() {
        for head in [Head::Categorical { n: 4 }, Head::Gaussian { dim: 4 }] {
            let out = Tensor::randn(&[3, 4], 11);
            let ls = vec![0.2f32, -0.3, 0.0, 0.5];
            let acts: Vec<f32> = match head {
                Head::Categorical { .. } => vec![0.0, 3.0, 1.0],
                Head::Gaussian { .. } => Tensor::randn(&[12], 5).into_vec(),
            };
            let (glp, gh) = ([0.7f32, -1.1, 0.4], [0.3f32, 0.2, -0.5]);
            let f = |o: &Tensor, l: &[f32]| -> f64 {
                let lp = head.log_prob(o, l, &acts);
                let en = head.entropy(o, l);
                (0..3)
                    .map(|i| f64::from(glp[i] * lp[i] + gh[i] * en[i]))
                    .sum()
            };
            let (d, dls) = head.backward(&out, &ls, &acts, &glp, &gh);
            let eps = 1e-2f32;
            for j in 0..out.len() {
                let mut p = out.clone();
                p.data_mut()[j] += eps;
                let mut m = out.clone();
                m.data_mut()[j] -= eps;
                let fd = (f(&p, &ls) - f(&m, &ls)) / f64::from(2.0 * eps);
                assert!(
                    (fd - f64::from(d.data()[j])).abs() < 2e-3,
                    "{head:?} out {j}"
                );
            }
            if head.is_gaussian() {
                for k in 0..4 {
                    let mut p = ls.clone();
                    p[k] += eps;
                    let mut m = ls.clone();
                    m[k] -= eps;
                    let fd = (f(&out, &p) - f(&out, &m)) / f64::from(2.0 * eps);
                    assert!((fd - f64::from(dls[k])).abs() < 2e-3, "log_std {k}");
                }
            }
        }
    }

    #[test]
    fn kl_is_zero_at_equality_and_matches_closed_form() {
        let h = Head::Gaussian { dim: 1 };
        let p = t(&[vec![0.0]]);
        let q = t(&[vec![1.0]]);
        // KL(N(0,1) ‖ N(1, e²)) = 1 + (1 + 1)/(2 e²) − ½.
        let kl = h.kl(&p, &[0.0], &q, &[1.0])[0];
        let e2 = std::f32::consts::E.powi(2);
        assert!((kl - (1.0 + 2.0 / (2.0 * e2) - 0.5)).abs() < 1e-6);
        assert_eq!(h.kl(&p, &[0.0], &p, &[0.0])[0], 0.0);
        let c = Head::Categorical { n: 2 };
        let a = t(&[vec![0.0, 0.0]]);
        let b = t(&[vec![0.0, 3f32.ln()]]);
        // KL([½, ½] ‖ [¼, ¾]) = ½ ln 2 + ½ ln(2/3).
        let e = 0.5 * 2f32.ln() + 0.5 * (2.0f32 / 3.0).ln();
        assert!((c.kl(&a, &[], &b, &[])[0] - e).abs() < 1e-6);
    }

    #[test]
    fn sampling_matches_probabilities() {
        let h = Head::Categorical { n: 3 };
        let row = [0.0f32, 1.0, 2.0];
        let mut rng = kestrel_core::seed::rng_from_seed(3);
        let mut counts = [0usize; 3];
        let n = 20_000;
        for _ in 0..n {
            counts[h.sample(&row, &[], &mut rng)[0] as usize] += 1;
        }
        let s: f32 = row.iter().map(|v| v.exp()).sum();
        for j in 0..3 {
            let p = row[j].exp() / s;
            let f = counts[j] as f32 / n as f32;
            assert!((f - p).abs() < 0.015, "{j}: {f} vs {p}");
        }
        assert_eq!(h.mode(&row), vec![2.0]);
        let g = Head::Gaussian { dim: 1 };
        let xs: Vec<f32> = (0..n)
            .map(|_| g.sample(&[1.0], &[0.5f32.ln()], &mut rng)[0])
            .collect();
        let m = xs.iter().sum::<f32>() / n as f32;
        let v = xs.iter().map(|x| (x - m).powi(2)).sum::<f32>() / n as f32;
        assert!((m - 1.0).abs() < 0.02 && (v - 0.25).abs() < 0.02, "{m} {v}");
    }
}
