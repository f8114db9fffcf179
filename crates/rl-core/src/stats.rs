//! Statistics for runs: mean, standard deviation, interquartile mean, stratified
//! bootstrap confidence intervals (as in rliable, Agarwal et al. 2021), rolling windows.
//!
//! Scores of several runs on several tasks are given per task: `scores[task][run]`.
//! The stratified bootstrap resamples runs with replacement within each task, so every
//! resample keeps the number of runs per task.

use std::collections::VecDeque;

use rand::Rng;

use crate::seed::rng_from_seed;

/// Arithmetic mean (NaN for an empty slice).
pub fn mean(x: &[f64]) -> f64 {
    x.iter().sum::<f64>() / x.len() as f64
}

/// Sample standard deviation (n − 1 in the denominator; 0 for fewer than two values).
pub fn std_dev(x: &[f64]) -> f64 {
    if x.len() < 2 {
        return 0.0;
    }
    let m = mean(x);
    (x.iter().map(|v| (v - m).powi(2)).sum::<f64>() / (x.len() - 1) as f64).sqrt()
}

/// Interquartile mean: the mean of the middle 50% of the values, cutting
/// `floor(0.25·n)` values from each end (as `scipy.stats.trim_mean(x, 0.25)`, which
/// rliable uses). NaN for an empty slice.
pub fn iqm(x: &[f64]) -> f64 {
    let mut v = x.to_vec();
    v.sort_by(f64::total_cmp);
    let cut = v.len() / 4;
    mean(&v[cut..v.len() - cut])
}

/// The `q`-quantile (0 ≤ q ≤ 1) by linear interpolation between order statistics
/// (NumPy's default `linear` method).
pub fn quantile(x: &[f64], q: f64) -> f64 {
    let mut v = x.to_vec();
    v.sort_by(f64::total_cmp);
    quantile_sorted(&v, q)
}

fn quantile_sorted(v: &[f64], q: f64) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    let h = q.clamp(0.0, 1.0) * (v.len() - 1) as f64;
    let lo = h.floor() as usize;
    let hi = (lo + 1).min(v.len() - 1);
    v[lo] + (h - lo as f64) * (v[hi] - v[lo])
}

/// A point estimate with a confidence interval.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Interval {
    /// The statistic on the original data.
    pub point: f64,
    /// Lower end of the interval.
    pub low: f64,
    /// Upper end of the interval.
    pub high: f64,
}

/// A stratified bootstrap percentile interval of `stat` over `scores[task][run]`.
///
/// `stat` receives all scores of a resample, flattened task by task. With
/// `confidence = 0.95` the interval spans the 2.5% and 97.5% quantiles of the
/// `reps` bootstrap statistics. Deterministic under `seed`.
pub fn stratified_bootstrap_ci(
    scores: &[Vec<f64>],
    stat: impl Fn(&[f64]) -> f64,
    reps: usize,
    confidence: f64,
    seed: u64,
) -> Interval {
    let flat: Vec<f64> = scores.iter().flatten().copied().collect();
    let point = stat(&flat);
    let mut rng = rng_from_seed(seed);
    let mut sample = Vec::with_capacity(flat.len());
    let mut stats = Vec::with_capacity(reps);
    for _ in 0..reps {
        sample.clear();
        for task in scores {
            for _ in 0..task.len() {
                sample.push(task[rng.random_range(0..task.len())]);
            }
        }
        stats.push(stat(&sample));
    }
    stats.sort_by(f64::total_cmp);
    let alpha = (1.0 - confidence) / 2.0;
    Interval {
        point,
        low: quantile_sorted(&stats, alpha),
        high: quantile_sorted(&stats, 1.0 - alpha),
    }
}

/// The mean of the last `window` values pushed.
#[derive(Debug, Clone, PartialEq)]
pub struct Rolling {
    window: usize,
    values: VecDeque<f64>,
    sum: f64,
}

impl Rolling {
    /// A window of `window` values (at least 1).
    pub fn new(window: usize) -> Self {
        let window = window.max(1);
        Self {
            window,
            values: VecDeque::with_capacity(window),
            sum: 0.0,
        }
    }

    /// Adds a value, dropping the oldest when the window is full.
    pub fn push(&mut self, v: f64) {
        if self.values.len() == self.window {
            self.values.pop_front();
        }
        self.values.push_back(v);
        // Re-summing keeps the mean exact (no drift from subtracting floats); windows
        // are small.
        self.sum = self.values.iter().sum();
    }

    /// The mean of the window (NaN when empty).
    pub fn mean(&self) -> f64 {
        self.sum / self.values.len() as f64
    }

    /// Values in the window.
    pub fn len(&self) -> usize {
        self.values.len()
    }

    /// True before the first push.
    pub fn is_empty(&self) -> bool {
        self.values.is_empty()
    }

    /// True once the window holds `window` values.
    pub fn is_full(&self) -> bool {
        self.values.len() == self.window
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    /// Every stratified resample of `scores`, each with its probability (the exact
    /// bootstrap distribution), by enumeration.
    fn exact_bootstrap(scores: &[Vec<f64>], stat: &dyn Fn(&[f64]) -> f64) -> Vec<f64> {
        let sizes: Vec<usize> = scores.iter().map(Vec::len).collect();
        let slots: usize = sizes.iter().sum();
        let total: usize = sizes.iter().map(|&n| n.pow(n as u32)).product();
        let mut out = Vec::with_capacity(total);
        for mut code in 0..total {
            let mut sample = Vec::with_capacity(slots);
            for task in scores {
                for _ in 0..task.len() {
                    sample.push(task[code % task.len()]);
                    code /= task.len();
                }
            }
            out.push(stat(&sample));
        }
        out
    }

    #[test]
    fn iqm_matches_brute_force_definition() {
        // n = 8: cut 2 from each end.
        let x = [9.0, 1.0, 3.0, 7.0, 5.0, 100.0, -50.0, 4.0];
        assert_eq!(iqm(&x), (3.0 + 4.0 + 5.0 + 7.0) / 4.0);
        // n = 5: cut 1 from each end.
        assert_eq!(iqm(&[5.0, 1.0, 2.0, 3.0, 4.0]), 3.0);
        // n = 3: nothing cut.
        assert_eq!(iqm(&[1.0, 2.0, 6.0]), 3.0);
    }

    #[test]
    fn mean_std_and_quantiles_by_hand() {
        let x = [2.0, 4.0, 4.0, 4.0, 5.0, 5.0, 7.0, 9.0];
        assert_eq!(mean(&x), 5.0);
        assert!((std_dev(&x) - (32.0f64 / 7.0).sqrt()).abs() < 1e-12);
        assert_eq!(quantile(&[1.0, 2.0, 3.0, 4.0], 0.5), 2.5);
        assert_eq!(quantile(&[1.0, 2.0, 3.0, 4.0], 0.0), 1.0);
        assert_eq!(quantile(&[1.0, 2.0, 3.0, 4.0], 1.0), 4.0);
    }

    #[test]
    fn bootstrap_matches_the_exact_distribution_on_small_samples() {
        // Two tasks of 4 runs: 4^4 · 4^4 = 65536 equally likely resamples.
        let scores = vec![vec![0.1, 0.5, 0.9, 0.3], vec![2.0, 1.0, 1.5, 3.0]];
        for stat in [mean as fn(&[f64]) -> f64, iqm] {
            let exact = exact_bootstrap(&scores, &stat);
            let ci = stratified_bootstrap_ci(&scores, stat, 40_000, 0.95, 3);
            let flat: Vec<f64> = scores.iter().flatten().copied().collect();
            assert_eq!(ci.point, stat(&flat));
            // The bootstrap distribution is discrete: the Monte Carlo quantile x_q must
            // satisfy P(T < x_q) <= q <= P(T <= x_q) under the exact distribution, up to
            // sampling error.
            for (x, q) in [(ci.low, 0.025), (ci.high, 0.975)] {
                let n = exact.len() as f64;
                let below = exact.iter().filter(|&&t| t < x - 1e-12).count() as f64 / n;
                let at_or_below = exact.iter().filter(|&&t| t <= x + 1e-12).count() as f64 / n;
                assert!(
                    below <= q + 0.005 && at_or_below >= q - 0.005,
                    "x {x}: P(<) {below}, P(<=) {at_or_below}, q {q}"
                );
            }
        }
    }

    #[test]
    fn stratification_keeps_tasks_apart() {
        // Task 0 is all zeros, task 1 all ones: every stratified resample has mean 0.5.
        let scores = vec![vec![0.0; 3], vec![1.0; 3]];
        let ci = stratified_bootstrap_ci(&scores, mean, 500, 0.95, 0);
        assert_eq!((ci.low, ci.high), (0.5, 0.5));
    }

    proptest! {
        #[test]
        fn rolling_mean_equals_the_mean_of_the_last_window(xs in proptest::collection::vec(-1e3f64..1e3, 1..60), w in 1usize..10) {
            let mut r = Rolling::new(w);
            for (i, &x) in xs.iter().enumerate() {
                r.push(x);
                let start = (i + 1).saturating_sub(w);
                let m = mean(&xs[start..=i]);
                prop_assert!((r.mean() - m).abs() < 1e-9);
            }
        }
    }
}
