//! The collision classifier of docs/papers.md §3 (thesis §4.2 and §5.1): can a depth frame
//! tell that a collision is coming?
//!
//! 1. **Data** (thesis §4.2): fly episodes through the corridor, keep every depth frame (three
//!    stacked in the dynamic corridor), and label the last `k = 3` frames of each episode that
//!    ends in a collision `1`, the rest `0` ([`kestrel_corridor::dataset`]).
//! 2. **Split**: 80/10/10, **by episode** (ours): training, validation and test sets are flown
//!    from disjoint episode seeds. The thesis splits its 10 392 images without saying how; a
//!    split by image puts neighbouring frames of one approach, 0.5 s apart and nearly equal,
//!    on both sides, which a split by episode cannot.
//! 3. **Model**: the Nature CNN ([`Sequential::nature_cnn`]) with a 2-way linear head, trained
//!    with softmax cross-entropy and Adam; the epoch with the best validation accuracy is kept
//!    (thesis Fig. 5.1 reports the best validation accuracy over 30 epochs).
//! 4. **Metrics** (thesis eqs. 3.1–3.4) on the test set: the confusion matrix, accuracy,
//!    precision, recall and F1, with Wilson 95% intervals for the three proportions.
//!
//! ```no_run
//! use kestrel::classifier::{ClassifierConfig, run};
//! let report = run(&ClassifierConfig::quick(false))?;
//! println!("recall {:.3}", report.test.recall());
//! # Ok::<(), kestrel::error::BoxError>(())
//! ```

use std::time::Instant;

use kestrel_corridor::dataset::{CollisionDataset, GenerationReport};
use kestrel_corridor::{CorridorConfig, CorridorDynamic, CorridorStatic, DynamicConfig};
use kestrel_nn::{Adam, AdamConfig, Linear, Parameters, Sequential, Tensor};
use rand::SeedableRng;
use rand::seq::SliceRandom;
use serde::Serialize;

use crate::error::BoxError;

/// How a classifier run is set up. [`ClassifierConfig::paper`] is the thesis's where it says
/// (150 × 150 frames, k = 3, 500 episodes, 30 epochs) and ours elsewhere (marked).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ClassifierConfig {
    /// The dynamic corridor (3 stacked frames) instead of the static one.
    pub dynamic: bool,
    /// Frame width and height (paper: 150).
    pub resolution: usize,
    /// Frames before a collision labelled 1 (paper: 3).
    pub k: usize,
    /// Episodes flown for the training, validation and test sets (paper: 500 in all, split
    /// 80/10/10; ours: by episode, 400/50/50).
    pub episodes: [usize; 3],
    /// Probability of a reckless action instead of the data pilot's (ours). The thesis flew
    /// "the UAV forward" and 482 of its 500 static episodes ended in a collision (1 445
    /// positives with k = 3), so the default is reckless flight: static 1.0 (forward half the
    /// time, otherwise a random action; the gap pilot never), dynamic 0.2 (a random action
    /// instead of forward). With the gap pilot at 0.5, 4 of 128 static episodes collided.
    pub noise: f64,
    /// Training epochs (paper: 30).
    pub epochs: usize,
    /// Minibatch size (ours: 64).
    pub batch: usize,
    /// Adam learning rate (ours: 1e-4, the thesis's learning rate for its agents).
    pub lr: f32,
    /// Seed of the data (sets flown from `seed`, `seed + 1`, `seed + 2`), the network init
    /// and the minibatch order.
    pub seed: u64,
    /// Split by image instead of by episode (a diagnostic): the three sets are pooled,
    /// shuffled and cut 80/10/10 by sample, so neighbouring frames of one approach can land
    /// on both sides, as they can in the thesis's split of its image set.
    pub by_image: bool,
    /// Weight of a collision frame in the cross-entropy (ours; 1 = the plain loss). Our
    /// reckless flights are longer than the thesis's, so positives are about 4% of the
    /// frames against its 14% (1 445 of 10 392); a weight of 3.5 gives them the thesis's
    /// share of the loss. The loss stays the batch mean of the weighted terms.
    pub positive_weight: f32,
}

impl ClassifierConfig {
    /// The thesis's setup (see the field docs).
    pub fn paper(dynamic: bool) -> Self {
        Self {
            dynamic,
            resolution: 150,
            k: 3,
            episodes: [400, 50, 50],
            noise: if dynamic { 0.2 } else { 1.0 },
            epochs: 30,
            batch: 64,
            lr: 1e-4,
            seed: 6000,
            by_image: false,
            positive_weight: 1.0,
        }
    }

    /// Minutes instead of an hour: 48 × 48 frames, 160 episodes (128/16/16), 8 epochs.
    pub fn quick(dynamic: bool) -> Self {
        Self {
            resolution: 48,
            episodes: [128, 16, 16],
            epochs: 8,
            ..Self::paper(dynamic)
        }
    }

    fn validate(&self) -> Result<(), BoxError> {
        let bad = |what: &str| -> BoxError { format!("classifier config: {what}").into() };
        if self.resolution < 36 {
            return Err(bad(
                "resolution must be at least 36 (the Nature CNN's smallest input)",
            ));
        }
        if self.k == 0 || self.epochs == 0 || self.batch == 0 {
            return Err(bad("k, epochs and batch must be at least 1"));
        }
        if self.episodes.contains(&0) {
            return Err(bad("every split needs at least one episode"));
        }
        if !(self.lr.is_finite() && self.lr > 0.0) {
            return Err(bad("lr must be positive"));
        }
        if !(self.positive_weight.is_finite() && self.positive_weight > 0.0) {
            return Err(bad("positive_weight must be positive and finite"));
        }
        Ok(())
    }
}

/// A binary confusion matrix, class 1 = "collision ahead".
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize)]
pub struct Confusion {
    /// Collision frames predicted as collision.
    pub tp: usize,
    /// Safe frames predicted as collision.
    pub fp: usize,
    /// Safe frames predicted as safe.
    pub tn: usize,
    /// Collision frames predicted as safe.
    pub fn_: usize,
}

/// `a / b`, 0 when `b = 0`.
fn ratio(a: usize, b: usize) -> f64 {
    if b == 0 { 0.0 } else { a as f64 / b as f64 }
}

/// The Wilson score interval (95%, z = 1.96) of `k` successes in `n` trials.
pub fn wilson(k: usize, n: usize) -> (f64, f64) {
    if n == 0 {
        return (0.0, 1.0);
    }
    let (z, n_f) = (1.959_963_984_540_054_f64, n as f64);
    let p = k as f64 / n_f;
    let d = 1.0 + z * z / n_f;
    let c = (p + z * z / (2.0 * n_f)) / d;
    let h = z * (p * (1.0 - p) / n_f + z * z / (4.0 * n_f * n_f)).sqrt() / d;
    ((c - h).max(0.0), (c + h).min(1.0))
}

impl Confusion {
    /// Adds one prediction.
    pub fn add(&mut self, label: bool, predicted: bool) {
        match (label, predicted) {
            (true, true) => self.tp += 1,
            (false, true) => self.fp += 1,
            (false, false) => self.tn += 1,
            (true, false) => self.fn_ += 1,
        }
    }

    /// Samples counted.
    pub fn total(&self) -> usize {
        self.tp + self.fp + self.tn + self.fn_
    }

    /// Eq. 3.1: (TP + TN) / all.
    pub fn accuracy(&self) -> f64 {
        ratio(self.tp + self.tn, self.total())
    }

    /// Eq. 3.2: TP / (TP + FP).
    pub fn precision(&self) -> f64 {
        ratio(self.tp, self.tp + self.fp)
    }

    /// Eq. 3.3: TP / (TP + FN).
    pub fn recall(&self) -> f64 {
        ratio(self.tp, self.tp + self.fn_)
    }

    /// Eq. 3.4: the harmonic mean of precision and recall (0 when both are 0).
    pub fn f1(&self) -> f64 {
        let (p, r) = (self.precision(), self.recall());
        if p + r == 0.0 {
            0.0
        } else {
            2.0 * p * r / (p + r)
        }
    }

    /// Wilson 95% intervals of accuracy, precision and recall.
    pub fn intervals(&self) -> [(f64, f64); 3] {
        [
            wilson(self.tp + self.tn, self.total()),
            wilson(self.tp, self.tp + self.fp),
            wilson(self.tp, self.tp + self.fn_),
        ]
    }
}

/// One dataset split's size.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub struct SplitStats {
    /// Episodes flown.
    pub episodes: usize,
    /// Episodes that ended in a collision.
    pub collisions: usize,
    /// Samples.
    pub samples: usize,
    /// Samples labelled 1.
    pub positives: usize,
}

impl SplitStats {
    fn of(d: &CollisionDataset, g: &GenerationReport) -> Self {
        Self {
            episodes: g.episodes,
            collisions: g.collisions,
            samples: d.len(),
            positives: g.positives,
        }
    }
}

/// What a run measured.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ClassifierReport {
    /// The setup.
    pub config: ClassifierConfig,
    /// Training, validation and test set sizes.
    pub splits: [SplitStats; 3],
    /// Validation accuracy after each epoch.
    pub val_accuracy: Vec<f64>,
    /// Mean training loss of each epoch.
    pub train_loss: Vec<f64>,
    /// The epoch kept (1-based): the best validation accuracy, the earliest on ties.
    pub best_epoch: usize,
    /// The kept network on the test set.
    pub test: Confusion,
    /// Accuracy of always answering "safe" on the test set (the majority class).
    pub test_majority_accuracy: f64,
    /// Seconds spent flying the data.
    pub data_seconds: f64,
    /// Seconds spent training and evaluating.
    pub train_seconds: f64,
}

/// Flies the three splits.
fn datasets(cfg: &ClassifierConfig) -> Result<[(CollisionDataset, GenerationReport); 3], BoxError> {
    let r = cfg.resolution;
    let mut out = Vec::with_capacity(3);
    for (i, &episodes) in cfg.episodes.iter().enumerate() {
        let seed = cfg.seed + i as u64;
        out.push(if cfg.dynamic {
            let mut env = CorridorDynamic::new(DynamicConfig::default().with_resolution(r, r))?;
            kestrel_corridor::dataset::generate_dynamic(&mut env, episodes, cfg.k, cfg.noise, seed)?
        } else {
            let mut env = CorridorStatic::new(CorridorConfig::default().with_resolution(r, r))?;
            kestrel_corridor::dataset::generate_static(&mut env, episodes, cfg.k, cfg.noise, seed)?
        });
    }
    if cfg.by_image {
        out = resplit_by_image(&out, cfg.seed + 3);
    }
    let [a, b, c]: [_; 3] = out.try_into().map_err(|_| "three splits")?;
    Ok([a, b, c])
}

/// Pools the samples of `sets`, shuffles them with `seed` and cuts them 80/10/10. The
/// reports keep only the positive counts (an image split has no episodes of its own).
fn resplit_by_image(
    sets: &[(CollisionDataset, GenerationReport)],
    seed: u64,
) -> Vec<(CollisionDataset, GenerationReport)> {
    let all: Vec<(&CollisionDataset, usize)> = sets
        .iter()
        .flat_map(|(d, _)| (0..d.len()).map(move |i| (d, i)))
        .collect();
    let mut order: Vec<usize> = (0..all.len()).collect();
    order.shuffle(&mut kestrel_core::KRng::seed_from_u64(seed));
    let n = all.len();
    let cuts = [0, n * 8 / 10, n * 9 / 10, n];
    let d0 = &sets[0].0;
    (0..3)
        .map(|s| {
            let mut d = CollisionDataset::new(d0.width, d0.height, d0.channels);
            for &j in &order[cuts[s]..cuts[s + 1]] {
                let (src, i) = all[j];
                if let Some((levels, label)) = src.sample(i) {
                    d.frames.extend_from_slice(levels);
                    d.labels.push(label);
                }
            }
            let positives = d.labels.iter().map(|&l| usize::from(l)).sum();
            let report = GenerationReport {
                episodes: 0,
                collisions: 0,
                positives,
            };
            (d, report)
        })
        .collect()
}

/// The samples `idx` of `d` as a `[n, c, h, w]` tensor in [0, 1], and their labels.
fn batch(d: &CollisionDataset, idx: &[usize]) -> Result<(Tensor, Vec<usize>), BoxError> {
    let len = d.sample_len();
    let mut x = Vec::with_capacity(idx.len() * len);
    let mut y = Vec::with_capacity(idx.len());
    for &i in idx {
        let (levels, label) = d.sample(i).ok_or("sample index out of range")?;
        x.extend(levels.iter().map(|&q| f32::from(q) / 255.0));
        y.push(usize::from(label));
    }
    let shape = [idx.len(), d.channels, d.height, d.width];
    Ok((Tensor::from_vec(&shape, x)?, y))
}

/// The network's confusion matrix on `d`.
fn evaluate(net: &mut Sequential, d: &CollisionDataset, bs: usize) -> Result<Confusion, BoxError> {
    let mut c = Confusion::default();
    let all: Vec<usize> = (0..d.len()).collect();
    for chunk in all.chunks(bs) {
        let (x, y) = batch(d, chunk)?;
        let logits = net.predict(&x)?;
        for (row, &label) in logits.data().chunks(2).zip(&y) {
            c.add(label == 1, row[1] > row[0]);
        }
    }
    Ok(c)
}

/// Flies the data, trains the classifier and measures it on the test set.
pub fn run(cfg: &ClassifierConfig) -> Result<ClassifierReport, BoxError> {
    cfg.validate()?;
    let t0 = Instant::now();
    let [(train, gt), (val, gv), (test, gs)] = datasets(cfg)?;
    let data_seconds = t0.elapsed().as_secs_f64();
    let t1 = Instant::now();
    let r = cfg.resolution;
    let channels = if cfg.dynamic { 3 } else { 1 };
    let mut net =
        Sequential::nature_cnn(channels, r, r, cfg.seed)?.with(Linear::new(256, 2, cfg.seed + 1));
    let mut adam = Adam::new(AdamConfig::with_lr(cfg.lr), &net)?;
    let mut rng = kestrel_core::KRng::seed_from_u64(cfg.seed + 2);
    let mut order: Vec<usize> = (0..train.len()).collect();
    let (mut val_accuracy, mut train_loss) = (Vec::new(), Vec::new());
    let (mut best, mut best_epoch, mut best_params) = (-1.0f64, 0, net.flat_params());
    for epoch in 1..=cfg.epochs {
        order.shuffle(&mut rng);
        let (mut sum, mut n) = (0.0f64, 0usize);
        for chunk in order.chunks(cfg.batch) {
            let (x, y) = batch(&train, chunk)?;
            net.zero_grad();
            let logits = net.forward(&x)?;
            let loss = if cfg.positive_weight == 1.0 {
                kestrel_nn::loss::softmax_cross_entropy(&logits, &y)?
            } else {
                let w: Vec<f32> = y
                    .iter()
                    .map(|&l| if l == 1 { cfg.positive_weight } else { 1.0 })
                    .collect();
                kestrel_nn::loss::weighted_softmax_cross_entropy(&logits, &y, &w)?
            };
            net.backward_params(&loss.grad)?;
            adam.step(&mut net)?;
            sum += f64::from(loss.value) * chunk.len() as f64;
            n += chunk.len();
        }
        train_loss.push(sum / n.max(1) as f64);
        let acc = evaluate(&mut net, &val, cfg.batch)?.accuracy();
        val_accuracy.push(acc);
        if acc > best {
            (best, best_epoch, best_params) = (acc, epoch, net.flat_params());
        }
    }
    net.set_flat_params(&best_params)?;
    let confusion = evaluate(&mut net, &test, cfg.batch)?;
    let safe = test.len() - gs.positives;
    Ok(ClassifierReport {
        config: cfg.clone(),
        splits: [
            SplitStats::of(&train, &gt),
            SplitStats::of(&val, &gv),
            SplitStats::of(&test, &gs),
        ],
        val_accuracy,
        train_loss,
        best_epoch,
        test: confusion,
        test_majority_accuracy: ratio(safe, test.len()),
        data_seconds,
        train_seconds: t1.elapsed().as_secs_f64(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Eqs. 3.1–3.4 on a matrix worked by hand: TP 8, FP 2, TN 85, FN 5.
    #[test]
    fn metrics_of_a_known_matrix() {
        let c = Confusion {
            tp: 8,
            fp: 2,
            tn: 85,
            fn_: 5,
        };
        assert_eq!(c.total(), 100);
        assert!((c.accuracy() - 0.93).abs() < 1e-12);
        assert!((c.precision() - 0.8).abs() < 1e-12);
        assert!((c.recall() - 8.0 / 13.0).abs() < 1e-12);
        let f1 = 2.0 * 0.8 * (8.0 / 13.0) / (0.8 + 8.0 / 13.0);
        assert!((c.f1() - f1).abs() < 1e-12);
        assert_eq!(Confusion::default().f1(), 0.0);
    }

    /// Wilson's interval against values computed by hand (statsmodels' `proportion_confint`
    /// with `method="wilson"` gives the same: 0.2366–0.7634 for 5 of 10).
    #[test]
    fn wilson_interval() {
        let (lo, hi) = wilson(5, 10);
        assert!(
            (lo - 0.236_593).abs() < 1e-5 && (hi - 0.763_407).abs() < 1e-5,
            "{lo} {hi}"
        );
        let (lo, hi) = wilson(0, 20);
        assert_eq!(lo, 0.0);
        assert!((hi - 0.161_125).abs() < 1e-5, "{hi}");
        assert_eq!(wilson(0, 0), (0.0, 1.0));
    }

    #[test]
    fn bad_configs_are_errors() {
        let mut c = ClassifierConfig::quick(false);
        c.resolution = 20;
        assert!(run(&c).is_err());
        let mut c = ClassifierConfig::quick(false);
        c.episodes = [10, 0, 2];
        assert!(run(&c).is_err());
        for w in [0.0, -1.0, f32::NAN, f32::INFINITY] {
            let mut c = ClassifierConfig::quick(false);
            c.positive_weight = w;
            let e = run(&c).unwrap_err().to_string();
            assert!(e.contains("positive_weight"), "{e}");
        }
    }
}
