//! Q-networks: an MLP for vector observations and the multi-input Nature-CNN net for
//! image + vector observations (docs/papers.md §3), with an optional dueling head.
//!
//! The observation layout is declared by the env's observation space ([`ObsLayout::from_space`]):
//! a plain `Box` is a vector and gets an MLP; `Tuple([Box [c, h, w], Box [d]])` is an image
//! followed by a vector in one flat `Vec<f32>` and gets the [`MultiInputNet`].
//!
//! Dueling (Wang et al. 2016, eq. 9): the network's last linear layer has `1 + |A|` outputs,
//! the value stream V(s) in column 0 and the advantage stream A(s, ·) in columns 1..,
//! aggregated as
//!
//! ```text
//! Q(s, a) = V(s) + A(s, a) − (1/|A|) Σ_a' A(s, a')
//! ```

use kestrel_nn::{
    Activation, MultiInputConfig, MultiInputNet, Param, Parameters, Sequential, Tensor,
};
use serde::{Deserialize, Serialize};

use crate::error::{ValueError, config_err};

pub use kestrel_core::ObsLayout;

/// Sizes of a Q-network.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct QNetConfig {
    /// Hidden widths of the MLP for vector observations (§4, paper: 4 × 512).
    pub hidden: Vec<usize>,
    /// Width of the vector branch of the multi-input net (§3, paper: 16).
    pub vector_hidden: usize,
    /// Hidden widths of the head after the image/vector concatenation (§3, paper: none).
    pub cnn_head_hidden: Vec<usize>,
    /// Dueling head (Wang et al. 2016, eq. 9), mean-subtracted (ours: off).
    pub dueling: bool,
}

impl Default for QNetConfig {
    fn default() -> Self {
        Self {
            hidden: vec![512; 4],
            vector_hidden: 16,
            cnn_head_hidden: Vec::new(),
            dueling: false,
        }
    }
}

#[derive(Debug, Clone, PartialEq)]
#[allow(clippy::large_enum_variant)] // a network is built once, never moved in a hot loop
enum Body {
    Mlp(Sequential),
    Multi(MultiInputNet),
}

/// A Q-network `s ↦ Q(s, ·) ∈ ℝ^|A|`, MLP or multi-input, with an optional dueling head.
#[derive(Debug, Clone, PartialEq)]
pub struct QNetwork {
    body: Body,
    layout: ObsLayout,
    n_actions: usize,
    dueling: bool,
}

/// Dueling aggregation (Wang et al. 2016, eq. 9): `raw` is `[b, 1 + n]` with V in column 0
/// and A in columns 1..=n; returns `Q = V + A − mean(A)`, `[b, n]`.
pub fn dueling_aggregate(raw: &Tensor, n: usize) -> Result<Tensor, ValueError> {
    if raw.ndim() != 2 || raw.cols() != n + 1 || n == 0 {
        return Err(ValueError::Nn(kestrel_nn::NnError::ShapeMismatch {
            op: "dueling_aggregate".into(),
            expected: vec![raw.rows(), n + 1],
            got: raw.shape().to_vec(),
        }));
    }
    let b = raw.rows();
    let mut q = Tensor::zeros(&[b, n]);
    for i in 0..b {
        let r = raw.row(i);
        let mean_a = r[1..].iter().sum::<f32>() / n as f32;
        for (o, &a) in q.row_mut(i).iter_mut().zip(&r[1..]) {
            *o = r[0] + a - mean_a;
        }
    }
    Ok(q)
}

/// The gradient of the dueling aggregation: from `dL/dQ` (`[b, n]`) to `dL/d raw`
/// (`[b, 1 + n]`): `dL/dV = Σ_a g_a`, `dL/dA_k = g_k − (1/n) Σ_a g_a`.
pub fn dueling_backward(grad_q: &Tensor) -> Tensor {
    let (b, n) = (grad_q.rows(), grad_q.cols());
    let mut g = Tensor::zeros(&[b, n + 1]);
    for i in 0..b {
        let gq = grad_q.row(i);
        let s: f32 = gq.iter().sum();
        let row = g.row_mut(i);
        row[0] = s;
        for (o, &v) in row[1..].iter_mut().zip(gq) {
            *o = v - s / n as f32;
        }
    }
    g
}

/// Splits flat `[b, c·h·w + d]` observations into an image `[b, c, h, w]` and a vector `[b, d]`.
fn split_obs(layout: &ObsLayout, obs: &Tensor) -> Result<(Tensor, Tensor), ValueError> {
    let ObsLayout::ImageVector {
        image: (c, h, w),
        vector_dim,
    } = *layout
    else {
        return Err(ValueError::Space(format!(
            "layout {layout:?} has no image part"
        )));
    };
    let mut parts = obs.split_cols(&[c * h * w, vector_dim])?.into_iter();
    let (Some(img), Some(vec)) = (parts.next(), parts.next()) else {
        return Err(ValueError::ObsShape {
            expected: layout.flat_dim(),
            got: obs.cols(),
        });
    };
    Ok((img.reshape(&[obs.rows(), c, h, w])?, vec))
}

impl QNetwork {
    /// Builds a Q-network for `layout` and `n_actions`, seeded.
    pub fn new(
        layout: &ObsLayout,
        n_actions: usize,
        cfg: &QNetConfig,
        seed: u64,
    ) -> Result<Self, ValueError> {
        if n_actions == 0 {
            return Err(config_err("n_actions", &n_actions, "must be at least 1"));
        }
        let outputs = n_actions + usize::from(cfg.dueling);
        let body = match *layout {
            ObsLayout::Vector { dim } => {
                let mut sizes = vec![dim];
                sizes.extend_from_slice(&cfg.hidden);
                sizes.push(outputs);
                Body::Mlp(Sequential::mlp(&sizes, Activation::Relu, None, seed)?)
            }
            ObsLayout::ImageVector { image, vector_dim } => {
                let mc = MultiInputConfig {
                    image,
                    vector_dim,
                    vector_hidden: cfg.vector_hidden,
                    head_hidden: cfg.cnn_head_hidden.clone(),
                    outputs,
                };
                Body::Multi(MultiInputNet::new(&mc, seed)?)
            }
            ref other => {
                return Err(ValueError::Space(format!(
                    "observation layout {other:?} has no Q-network"
                )));
            }
        };
        Ok(Self {
            body,
            layout: layout.clone(),
            n_actions,
            dueling: cfg.dueling,
        })
    }

    /// Wraps a hand-built vector network (for tests and custom architectures): its output
    /// width must be `n_actions` (or `n_actions + 1` when dueling).
    pub fn from_sequential(
        net: Sequential,
        obs_dim: usize,
        n_actions: usize,
        dueling: bool,
    ) -> Result<Self, ValueError> {
        let out = net.output_shape(&[1, obs_dim])?;
        let want = n_actions + usize::from(dueling);
        if out != [1, want] || n_actions == 0 {
            return Err(ValueError::Space(format!(
                "network maps [1, {obs_dim}] to {out:?}, expected [1, {want}]"
            )));
        }
        Ok(Self {
            body: Body::Mlp(net),
            layout: ObsLayout::Vector { dim: obs_dim },
            n_actions,
            dueling,
        })
    }

    /// The observation layout.
    pub fn layout(&self) -> &ObsLayout {
        &self.layout
    }

    /// Number of actions |A|.
    pub fn n_actions(&self) -> usize {
        self.n_actions
    }

    /// True with a dueling head.
    pub fn dueling(&self) -> bool {
        self.dueling
    }

    /// The MLP body, if this is a vector network.
    pub fn mlp(&self) -> Option<&Sequential> {
        match &self.body {
            Body::Mlp(s) => Some(s),
            Body::Multi(_) => None,
        }
    }

    /// The MLP body, mutable (to set weights by hand).
    pub fn mlp_mut(&mut self) -> Option<&mut Sequential> {
        match &mut self.body {
            Body::Mlp(s) => Some(s),
            Body::Multi(_) => None,
        }
    }

    fn check_obs(&self, obs: &Tensor) -> Result<(), ValueError> {
        let d = self.layout.flat_dim();
        if obs.ndim() != 2 || obs.cols() != d {
            return Err(ValueError::ObsShape {
                expected: d,
                got: if obs.ndim() == 2 {
                    obs.cols()
                } else {
                    obs.len()
                },
            });
        }
        Ok(())
    }

    fn head(&self, raw: Tensor) -> Result<Tensor, ValueError> {
        if self.dueling {
            dueling_aggregate(&raw, self.n_actions)
        } else {
            Ok(raw)
        }
    }

    /// Training forward pass (caches for [`QNetwork::backward`]): `obs` is `[b, flat_dim]`,
    /// the result `Q(s, ·)` is `[b, n_actions]`.
    pub fn forward(&mut self, obs: &Tensor) -> Result<Tensor, ValueError> {
        self.check_obs(obs)?;
        let raw = match &mut self.body {
            Body::Mlp(s) => s.forward(obs)?,
            Body::Multi(m) => {
                let (img, vec) = split_obs(&self.layout, obs)?;
                m.forward(&img, &vec)?
            }
        };
        self.head(raw)
    }

    /// Backward pass from `dL/dQ` (`[b, n_actions]`), accumulating parameter gradients.
    pub fn backward(&mut self, grad_q: &Tensor) -> Result<(), ValueError> {
        let g = if self.dueling {
            dueling_backward(grad_q)
        } else {
            grad_q.clone()
        };
        match &mut self.body {
            Body::Mlp(s) => s.backward_params(&g)?,
            Body::Multi(m) => m.backward_params(&g)?,
        }
        Ok(())
    }

    /// Inference `Q(s, ·)` without touching the training caches.
    pub fn predict(&mut self, obs: &Tensor) -> Result<Tensor, ValueError> {
        self.check_obs(obs)?;
        let raw = match &mut self.body {
            Body::Mlp(s) => s.predict(obs)?,
            Body::Multi(m) => {
                let (img, vec) = split_obs(&self.layout, obs)?;
                m.predict(&img, &vec)?
            }
        };
        self.head(raw)
    }
}

impl Parameters for QNetwork {
    fn params(&self) -> Vec<&Param> {
        match &self.body {
            Body::Mlp(s) => s.params(),
            Body::Multi(m) => m.params(),
        }
    }

    fn params_mut(&mut self) -> Vec<&mut Param> {
        match &mut self.body {
            Body::Mlp(s) => s.params_mut(),
            Body::Multi(m) => m.params_mut(),
        }
    }

    fn param_names(&self) -> Vec<String> {
        match &self.body {
            Body::Mlp(s) => s.param_names(),
            Body::Multi(m) => m.param_names(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn dueling_aggregation_is_mean_subtracted() {
        // V = 2, A = (1, 2, 6): mean 3, Q = 2 + A - 3 = (0, 1, 5).
        let raw = Tensor::from_vec(&[2, 4], vec![2.0, 1.0, 2.0, 6.0, -1.0, 0.0, 0.0, 3.0]).unwrap();
        let q = dueling_aggregate(&raw, 3).unwrap();
        assert_eq!(q.data(), &[0.0, 1.0, 5.0, -2.0, -2.0, 1.0]);
        // The mean of Q over actions equals V.
        for i in 0..2 {
            let m: f32 = q.row(i).iter().sum::<f32>() / 3.0;
            assert!((m - raw.row(i)[0]).abs() < 1e-6);
        }
        assert!(dueling_aggregate(&raw, 2).is_err());
    }

    #[test]
    fn dueling_backward_matches_finite_differences() {
        let raw = Tensor::from_vec(&[1, 4], vec![0.3, -0.2, 0.7, 0.1]).unwrap();
        let w = [0.5f32, -1.0, 2.0]; // L = Σ w_a Q_a
        let loss = |r: &Tensor| -> f32 {
            let q = dueling_aggregate(r, 3).unwrap();
            q.data().iter().zip(&w).map(|(a, b)| a * b).sum()
        };
        let g = dueling_backward(&Tensor::from_vec(&[1, 3], w.to_vec()).unwrap());
        // Closed form: dL/dV = Σ w = 1.5; dL/dA_k = w_k − 0.5.
        assert_eq!(g.data(), &[1.5, 0.0, -1.5, 1.5]);
        for k in 0..4 {
            let (mut p, mut m) = (raw.clone(), raw.clone());
            p.data_mut()[k] += 1e-2;
            m.data_mut()[k] -= 1e-2;
            let fd = (loss(&p) - loss(&m)) / 2e-2;
            assert!(
                (fd - g.data()[k]).abs() < 1e-3,
                "{k}: {fd} vs {}",
                g.data()[k]
            );
        }
    }

    #[test]
    fn multi_input_net_runs_on_flat_observations() {
        let layout = ObsLayout::ImageVector {
            image: (1, 36, 36),
            vector_dim: 3,
        };
        let cfg = QNetConfig {
            dueling: true,
            ..QNetConfig::default()
        };
        let mut q = QNetwork::new(&layout, 6, &cfg, 0).unwrap();
        let obs = Tensor::rand_uniform(&[2, 36 * 36 + 3], 0.0, 1.0, 1);
        let a = q.forward(&obs).unwrap();
        let b = q.predict(&obs).unwrap();
        assert_eq!(a.shape(), &[2, 6]);
        for (x, y) in a.data().iter().zip(b.data()) {
            assert!((x - y).abs() < 1e-4);
        }
        q.backward(&Tensor::full(&[2, 6], 1.0)).unwrap();
        assert!(q.grad_norm() > 0.0);
        assert!(q.predict(&Tensor::zeros(&[1, 5])).is_err());
    }
}
