//! Seeded parameter initialization, following `torch.nn.init`.

use rand::Rng;
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;

use crate::tensor::Tensor;

/// How to initialize a layer's weight and bias. `fan_in` is the number of inputs of one output
/// unit: `in_features` for Linear, `in_channels * kh * kw` for Conv2d.
#[derive(Debug, Clone, Copy, PartialEq, Default, serde::Serialize, serde::Deserialize)]
#[non_exhaustive]
pub enum Init {
    /// PyTorch's default for `nn.Linear` and `nn.Conv2d`: weight and bias both
    /// `U(-1/sqrt(fan_in), 1/sqrt(fan_in))`.
    #[default]
    UniformFanIn,
    /// `kaiming_uniform_(nonlinearity="relu")`: weight `U(-b, b)` with `b = sqrt(6 / fan_in)`;
    /// bias zero.
    KaimingUniform,
    /// `kaiming_normal_(nonlinearity="relu")`: weight `N(0, 2 / fan_in)`; bias zero.
    KaimingNormal,
    /// `orthogonal_(gain)` on the weight flattened to `[out, fan_in]`; bias zero. This is the
    /// PPO init (SB3: gain `sqrt(2)` for hidden layers, 0.01 for the policy head, 1 for the value).
    Orthogonal {
        /// Scale applied to the orthogonal matrix.
        gain: f32,
    },
}

/// Fills `weight` (`[out, ...]`, fan-in = elements per row) and `bias` (`[out]`).
pub(crate) fn init_params(
    init: Init,
    weight: &mut Tensor,
    bias: &mut Tensor,
    rng: &mut ChaCha8Rng,
) {
    let fan_in = weight.cols().max(1);
    match init {
        Init::UniformFanIn => {
            let bound = 1.0 / (fan_in as f32).sqrt();
            uniform(weight, bound, rng);
            uniform(bias, bound, rng);
        }
        Init::KaimingUniform => {
            let bound = (6.0 / fan_in as f32).sqrt();
            uniform(weight, bound, rng);
            bias.data_mut().fill(0.0);
        }
        Init::KaimingNormal => {
            let std = (2.0 / fan_in as f32).sqrt();
            for w in weight.data_mut() {
                *w = std * rng.sample::<f32, _>(StandardNormal);
            }
            bias.data_mut().fill(0.0);
        }
        Init::Orthogonal { gain } => {
            let rows = weight.rows();
            orthogonal(weight.data_mut(), rows, fan_in, gain, rng);
            bias.data_mut().fill(0.0);
        }
    }
}

fn uniform(t: &mut Tensor, bound: f32, rng: &mut ChaCha8Rng) {
    for w in t.data_mut() {
        *w = rng.random_range(-bound..=bound);
    }
}

/// A `rows x cols` matrix with orthonormal rows (if `rows <= cols`) or columns, times `gain`.
/// Same construction as torch: QR of a Gaussian matrix with the signs of R's diagonal folded in
/// (here: twice-iterated modified Gram-Schmidt in f64, which yields exactly that Q).
fn orthogonal(out: &mut [f32], rows: usize, cols: usize, gain: f32, rng: &mut ChaCha8Rng) {
    let g: Vec<f64> = (0..rows * cols)
        .map(|_| rng.sample::<f64, _>(StandardNormal))
        .collect();
    // Work on the tall orientation: n vectors of length len, n <= len.
    let (n, len, transposed) = if rows <= cols {
        (rows, cols, false)
    } else {
        (cols, rows, true)
    };
    let mut vecs: Vec<Vec<f64>> = (0..n)
        .map(|i| {
            (0..len)
                .map(|j| {
                    if transposed {
                        g[j * cols + i]
                    } else {
                        g[i * cols + j]
                    }
                })
                .collect()
        })
        .collect();
    for i in 0..n {
        for _pass in 0..2 {
            for k in 0..i {
                let d: f64 = vecs[i].iter().zip(&vecs[k]).map(|(a, b)| a * b).sum();
                let (head, tail) = vecs.split_at_mut(i);
                for (a, b) in tail[0].iter_mut().zip(&head[k]) {
                    *a -= d * b;
                }
            }
        }
        let norm = vecs[i].iter().map(|a| a * a).sum::<f64>().sqrt();
        let inv = if norm > 0.0 { 1.0 / norm } else { 0.0 };
        for a in &mut vecs[i] {
            *a *= inv;
        }
    }
    for (i, v) in vecs.iter().enumerate() {
        for (j, &a) in v.iter().enumerate() {
            let idx = if transposed {
                j * cols + i
            } else {
                i * cols + j
            };
            out[idx] = (a * gain as f64) as f32;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn orthogonal_rows_and_columns() {
        for (r, c) in [(3, 5), (5, 3), (4, 4), (64, 36)] {
            let mut w = Tensor::zeros(&[r, c]);
            let mut b = Tensor::zeros(&[r]);
            let mut rng = ChaCha8Rng::seed_from_u64(7);
            init_params(Init::Orthogonal { gain: 2.0 }, &mut w, &mut b, &mut rng);
            let wt = w.transpose().unwrap();
            // Gram matrix of the short side is gain^2 * I.
            let gram = if r <= c {
                w.matmul(&wt).unwrap()
            } else {
                wt.matmul(&w).unwrap()
            };
            let n = r.min(c);
            for i in 0..n {
                for j in 0..n {
                    let e = if i == j { 4.0 } else { 0.0 };
                    assert!((gram.data()[i * n + j] - e).abs() < 1e-4);
                }
            }
            assert!(b.data().iter().all(|&x| x == 0.0));
        }
    }

    #[test]
    fn uniform_fan_in_bounds() {
        let mut w = Tensor::zeros(&[50, 100]);
        let mut b = Tensor::zeros(&[50]);
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        init_params(Init::UniformFanIn, &mut w, &mut b, &mut rng);
        let bound = 0.1;
        assert!(w.data().iter().chain(b.data()).all(|x| x.abs() <= bound));
        // Variance of U(-b, b) is b^2 / 3.
        let var = w.data().iter().map(|x| x * x).sum::<f32>() / w.len() as f32;
        assert!((var - bound * bound / 3.0).abs() < 0.0005, "{var}");
    }
}
