use serde::{Deserialize, Serialize};

use crate::env::{Env, Info, Step};
use crate::error::{EnvError, Result};
use crate::space::{BoxSpace, Space};

/// Running mean and variance of vectors (Welford's algorithm, in f64). Serializable,
/// so that a normalizer's state is saved with a checkpoint.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RunningMeanStd {
    count: u64,
    mean: Vec<f64>,
    m2: Vec<f64>,
}

impl RunningMeanStd {
    /// Empty statistics for vectors of `dim` elements.
    pub fn new(dim: usize) -> Self {
        Self {
            count: 0,
            mean: vec![0.0; dim],
            m2: vec![0.0; dim],
        }
    }

    /// Adds one sample. Errors on a wrong length.
    pub fn update(&mut self, x: &[f32]) -> Result<()> {
        if x.len() != self.mean.len() {
            return Err(EnvError::Invalid(format!(
                "RunningMeanStd: sample has length {}, expected {}",
                x.len(),
                self.mean.len()
            )));
        }
        self.count += 1;
        let n = self.count as f64;
        for ((m, s), &v) in self.mean.iter_mut().zip(&mut self.m2).zip(x) {
            let v = f64::from(v);
            let d = v - *m;
            *m += d / n;
            *s += d * (v - *m);
        }
        Ok(())
    }

    /// Samples seen.
    pub fn count(&self) -> u64 {
        self.count
    }

    /// The running mean.
    pub fn mean(&self) -> &[f64] {
        &self.mean
    }

    /// The population variance of element `i` (0 before two samples).
    pub fn var(&self, i: usize) -> f64 {
        if self.count < 2 {
            0.0
        } else {
            self.m2[i] / self.count as f64
        }
    }

    /// The population variances.
    pub fn variances(&self) -> Vec<f64> {
        (0..self.mean.len()).map(|i| self.var(i)).collect()
    }
}

/// Normalizes observations to `(x − mean) / sqrt(var + ε)`, clipped to `±clip`, with
/// running statistics updated at every observation while training. Freeze the
/// statistics for evaluation with [`set_training(false)`](Self::set_training).
#[derive(Debug, Clone)]
pub struct NormalizeObservation<E> {
    env: E,
    stats: RunningMeanStd,
    epsilon: f64,
    clip: f64,
    training: bool,
    space: Space,
}

impl<E: Env<Obs = Vec<f32>>> NormalizeObservation<E> {
    /// Wraps `env` with ε = 1e-8 and clip 10 (gymnasium's and SB3's defaults).
    pub fn new(env: E) -> Result<Self> {
        Self::with_params(env, 1e-8, 10.0)
    }

    /// Wraps `env` with explicit ε and clip.
    pub fn with_params(env: E, epsilon: f64, clip: f64) -> Result<Self> {
        if !(epsilon > 0.0 && clip > 0.0) {
            return Err(EnvError::Config(format!(
                "NormalizeObservation needs epsilon > 0 and clip > 0, got {epsilon}, {clip}"
            )));
        }
        let n = env.observation_space().flat_dim();
        let shape = env
            .observation_space()
            .as_box()
            .map_or_else(|| vec![n], |b| b.shape().to_vec());
        let space = Space::Box(BoxSpace::new(vec![-clip; n], vec![clip; n], shape)?);
        Ok(Self {
            env,
            stats: RunningMeanStd::new(n),
            epsilon,
            clip,
            training: true,
            space,
        })
    }

    /// Whether observations update the statistics.
    pub fn set_training(&mut self, training: bool) {
        self.training = training;
    }

    /// The running statistics.
    pub fn stats(&self) -> &RunningMeanStd {
        &self.stats
    }

    /// Replaces the statistics (for resuming). Errors on a dimension mismatch.
    pub fn set_stats(&mut self, stats: RunningMeanStd) -> Result<()> {
        if stats.mean.len() != self.stats.mean.len() || stats.m2.len() != stats.mean.len() {
            return Err(EnvError::Invalid(format!(
                "normalizer state has dimension {}, expected {}",
                stats.mean.len(),
                self.stats.mean.len()
            )));
        }
        self.stats = stats;
        Ok(())
    }

    /// Normalizes `obs` with the current statistics.
    pub fn normalize(&self, obs: &[f32]) -> Vec<f32> {
        obs.iter()
            .enumerate()
            .map(|(i, &x)| {
                let z =
                    (f64::from(x) - self.stats.mean[i]) / (self.stats.var(i) + self.epsilon).sqrt();
                z.clamp(-self.clip, self.clip) as f32
            })
            .collect()
    }

    fn process(&mut self, obs: &[f32]) -> Result<Vec<f32>> {
        if self.training {
            self.stats.update(obs)?;
        }
        Ok(self.normalize(obs))
    }

    /// The wrapped env.
    pub fn inner(&self) -> &E {
        &self.env
    }
}

impl<E: Env<Obs = Vec<f32>>> Env for NormalizeObservation<E> {
    type Obs = Vec<f32>;
    type Action = E::Action;

    fn observation_space(&self) -> &Space {
        &self.space
    }

    fn action_space(&self) -> &Space {
        self.env.action_space()
    }

    fn reset(&mut self, seed: Option<u64>) -> Result<(Vec<f32>, Info)> {
        let (obs, info) = self.env.reset(seed)?;
        Ok((self.process(&obs)?, info))
    }

    fn step(&mut self, action: &E::Action) -> Result<Step<Vec<f32>>> {
        let step = self.env.step(action)?;
        let obs = self.process(&step.obs)?;
        Ok(Step { obs, ..step })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::env::{Info, Step};
    use crate::seed::rng_from_seed;
    use crate::space::Space;
    use rand_distr::{Distribution, Normal, Uniform};

    /// Emits i.i.d. observations: x0 ~ N(3, 2²), x1 ~ U(-1, 5).
    struct Noise {
        rng: crate::KRng,
        o: Space,
        a: Space,
    }

    impl Noise {
        fn new() -> Self {
            Self {
                rng: rng_from_seed(1),
                o: Space::uniform_box(2, f64::NEG_INFINITY, f64::INFINITY).unwrap(),
                a: Space::Discrete(1),
            }
        }
        fn draw(&mut self) -> Vec<f32> {
            let n = Normal::new(3.0f32, 2.0).unwrap();
            let u = Uniform::new(-1.0f32, 5.0).unwrap();
            vec![n.sample(&mut self.rng), u.sample(&mut self.rng)]
        }
    }

    impl Env for Noise {
        type Obs = Vec<f32>;
        type Action = usize;
        fn observation_space(&self) -> &Space {
            &self.o
        }
        fn action_space(&self) -> &Space {
            &self.a
        }
        fn reset(&mut self, _: Option<u64>) -> Result<(Vec<f32>, Info)> {
            Ok((self.draw(), Info::new()))
        }
        fn step(&mut self, _: &usize) -> Result<Step<Vec<f32>>> {
            Ok(Step {
                obs: self.draw(),
                reward: 0.0,
                terminated: false,
                truncated: false,
                info: Info::new(),
            })
        }
    }

    #[test]
    fn converges_to_the_analytic_mean_and_variance() {
        let mut env = NormalizeObservation::new(Noise::new()).unwrap();
        env.reset(None).unwrap();
        for _ in 0..200_000 {
            env.step(&0).unwrap();
        }
        let s = env.stats();
        // N(3, 4): mean 3, var 4. U(-1, 5): mean 2, var 36/12 = 3.
        assert!((s.mean()[0] - 3.0).abs() < 0.02, "{:?}", s.mean());
        assert!((s.mean()[1] - 2.0).abs() < 0.02);
        assert!((s.var(0) - 4.0).abs() < 0.05, "{}", s.var(0));
        assert!((s.var(1) - 3.0).abs() < 0.05, "{}", s.var(1));
        // Normalized output has mean ≈ 0 and var ≈ 1 under frozen statistics.
        env.set_training(false);
        let (mut m, mut v) = ([0.0f64; 2], [0.0f64; 2]);
        let n = 50_000;
        for _ in 0..n {
            let o = env.step(&0).unwrap().obs;
            for i in 0..2 {
                m[i] += f64::from(o[i]) / n as f64;
                v[i] += f64::from(o[i]).powi(2) / n as f64;
            }
        }
        for i in 0..2 {
            assert!(m[i].abs() < 0.03, "{m:?}");
            assert!((v[i] - m[i] * m[i] - 1.0).abs() < 0.05, "{v:?}");
        }
    }

    #[test]
    fn welford_matches_two_pass_on_fixed_data() {
        let xs = [
            [1.0f32, -2.0],
            [4.0, 0.5],
            [-3.0, 8.0],
            [2.5, 2.5],
            [0.0, -1.0],
        ];
        let mut s = RunningMeanStd::new(2);
        for x in &xs {
            s.update(x).unwrap();
        }
        for i in 0..2 {
            let mean: f64 = xs.iter().map(|x| f64::from(x[i])).sum::<f64>() / 5.0;
            let var: f64 = xs
                .iter()
                .map(|x| (f64::from(x[i]) - mean).powi(2))
                .sum::<f64>()
                / 5.0;
            assert!((s.mean()[i] - mean).abs() < 1e-12);
            assert!((s.var(i) - var).abs() < 1e-12);
        }
        assert!(s.update(&[1.0]).is_err());
    }

    #[test]
    fn state_round_trips_through_json() {
        let mut s = RunningMeanStd::new(3);
        s.update(&[1.0, 2.0, 3.0]).unwrap();
        s.update(&[0.5, -2.0, 9.0]).unwrap();
        let back: RunningMeanStd =
            serde_json::from_str(&serde_json::to_string(&s).unwrap()).unwrap();
        assert_eq!(back, s);
    }
}
