//! Uniform replay: a ring buffer sampled uniformly, with or without replacement.

use rand::Rng;

use crate::codec::{self, KIND_UNIFORM, Reader, Writer};
use crate::error::ReplayError;
use crate::nstep::NStep;
use crate::storage::{Batch, BufferId, Part, ReplayConfig, SampledFrom, Storage, Transition};

/// Fills `batch` rows `start..end` with uniform draws from `s`. Without replacement the
/// rows are distinct (Floyd's algorithm; a linear membership scan, no allocation).
pub(crate) fn sample_uniform_rows<R: Rng + ?Sized>(
    s: &Storage,
    nstep: &NStep,
    batch: &mut Batch,
    start: usize,
    end: usize,
    replacement: bool,
    part: Part,
    rng: &mut R,
) -> Result<(), ReplayError> {
    let m = end - start;
    if m == 0 {
        return Ok(());
    }
    let n = s.len();
    if n == 0 {
        return Err(ReplayError::Empty);
    }
    if replacement {
        for row in start..end {
            batch.indices[row] = rng.random_range(0..n);
        }
    } else {
        if m > n {
            return Err(ReplayError::NotEnoughItems { batch: m, len: n });
        }
        for (k, j) in (n - m..n).enumerate() {
            let row = start + k;
            let t = rng.random_range(0..=j);
            batch.indices[row] = if batch.indices[start..row].contains(&t) {
                j
            } else {
                t
            };
        }
    }
    s.gather_rows(batch, start, end, nstep, part);
    batch.weights[start..end].fill(1.0);
    Ok(())
}

/// A uniform replay buffer (DDPG, TD3, SAC).
///
/// ```
/// use kestrel_replay::{Batch, NStep, ReplayConfig, Transition, Uniform};
/// use rand::SeedableRng;
///
/// let cfg = ReplayConfig::new(1000, 3, 1);
/// let mut buf = Uniform::new(cfg)?.with_n_step(NStep::new(1, 0.99)?);
/// for t in 0..10 {
///     let o = [t as f32; 3];
///     buf.push(&Transition {
///         obs: &o, action: &[0.5], reward: 1.0, next_obs: &o,
///         terminated: t == 9, truncated: false,
///     })?;
/// }
/// let mut batch = Batch::for_config(&cfg, 4);
/// let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
/// buf.sample_into(&mut batch, &mut rng)?;
/// assert_eq!(batch.obs().len(), 4 * 3);
/// assert!(batch.weights().iter().all(|&w| w == 1.0));
/// // TD target: rewards[i] + discounts[i] * Q'(next_obs row i).
/// assert!(batch.discounts().iter().all(|&d| d == 0.0 || (d - 0.99).abs() < 1e-6));
/// # Ok::<(), kestrel_replay::ReplayError>(())
/// ```
#[derive(Debug, Clone, PartialEq)]
pub struct Uniform {
    storage: Storage,
    nstep: NStep,
    replacement: bool,
    id: BufferId,
}

impl Uniform {
    /// An empty buffer sampling with replacement, with one-step targets (γ = 0.99).
    pub fn new(cfg: ReplayConfig) -> Result<Self, ReplayError> {
        Ok(Self {
            storage: Storage::new(cfg)?,
            nstep: NStep::default(),
            replacement: true,
            id: BufferId::fresh(),
        })
    }

    /// Uses `nstep` for the targets gathered into batches.
    pub fn with_n_step(mut self, nstep: NStep) -> Self {
        self.nstep = nstep;
        self
    }

    /// Samples with (`true`, the default) or without replacement within a batch.
    pub fn with_replacement(mut self, replacement: bool) -> Self {
        self.replacement = replacement;
        self
    }

    /// The n-step rule in use.
    pub fn n_step(&self) -> &NStep {
        &self.nstep
    }

    /// The underlying storage (read-only).
    pub fn storage(&self) -> &Storage {
        &self.storage
    }

    /// Number of stored transitions.
    pub fn len(&self) -> usize {
        self.storage.len()
    }

    /// True when empty.
    pub fn is_empty(&self) -> bool {
        self.storage.is_empty()
    }

    /// Maximum number of transitions.
    pub fn capacity(&self) -> usize {
        self.storage.capacity()
    }

    /// Appends a transition (overwriting the oldest when full); returns its slot.
    pub fn push(&mut self, t: &Transition<'_>) -> Result<usize, ReplayError> {
        self.storage.push(t)
    }

    /// Marks the end of an episode that ended without a terminated/truncated flag.
    pub fn end_episode(&mut self) {
        self.storage.end_episode();
    }

    /// Fills every row of `batch` with a uniform draw. Errors on an empty buffer, a batch
    /// of the wrong shape, or (without replacement) a batch larger than the buffer.
    pub fn sample_into<R: Rng + ?Sized>(
        &self,
        batch: &mut Batch,
        rng: &mut R,
    ) -> Result<(), ReplayError> {
        batch.source = SampledFrom(0);
        self.nstep.validate()?;
        self.storage.check_batch(batch)?;
        let m = batch.len();
        sample_uniform_rows(
            &self.storage,
            &self.nstep,
            batch,
            0,
            m,
            self.replacement,
            Part::Main,
            rng,
        )?;
        self.id.stamp(batch);
        Ok(())
    }

    /// Always `None`: uniform rows carry weight 1. The same signature as
    /// [`Prioritized::weight_beta`](crate::Prioritized::weight_beta), so code over any
    /// buffer reads β one way.
    pub fn weight_beta(&self) -> Option<f64> {
        None
    }

    /// A compact binary dump (with checksum) for exact resume.
    pub fn to_bytes(&self) -> Vec<u8> {
        let mut w = Writer::new(KIND_UNIFORM);
        codec::write_nstep(&mut w, &self.nstep);
        w.bool(self.replacement);
        codec::write_storage(&mut w, &self.storage);
        w.finish()
    }

    /// Restores a buffer from [`to_bytes`](Self::to_bytes); corrupt input is an error.
    pub fn from_bytes(bytes: &[u8]) -> Result<Self, ReplayError> {
        let mut r = Reader::new(bytes, KIND_UNIFORM)?;
        let nstep = codec::read_nstep(&mut r)?;
        let replacement = r.bool()?;
        let storage = codec::read_storage(&mut r)?;
        r.done()?;
        Ok(Self {
            storage,
            nstep,
            replacement,
            id: BufferId::fresh(),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    fn filled(cap: usize, n: usize) -> Uniform {
        let mut b = Uniform::new(ReplayConfig::new(cap, 2, 1)).unwrap();
        for i in 0..n {
            let o = [i as f32, -(i as f32)];
            b.push(&Transition {
                obs: &o,
                action: &[i as f32],
                reward: i as f32,
                next_obs: &o,
                terminated: false,
                truncated: false,
            })
            .unwrap();
        }
        b
    }

    #[test]
    fn empty_and_shape_errors() {
        let b = filled(4, 0);
        let mut rng = ChaCha8Rng::seed_from_u64(0);
        let mut batch = Batch::new(2, 2, 1);
        assert_eq!(b.sample_into(&mut batch, &mut rng), Err(ReplayError::Empty));
        let b = filled(4, 2);
        let mut wrong = Batch::new(2, 3, 1);
        assert!(matches!(
            b.sample_into(&mut wrong, &mut rng),
            Err(ReplayError::BatchShape { .. })
        ));
        let b = b.with_replacement(false);
        let mut big = Batch::new(3, 2, 1);
        assert_eq!(
            b.sample_into(&mut big, &mut rng),
            Err(ReplayError::NotEnoughItems { batch: 3, len: 2 })
        );
    }

    /// Regression: capacity 1, with and without replacement and with n-step targets.
    #[test]
    fn capacity_one() {
        let b = filled(1, 5).with_n_step(NStep::new(3, 0.5).unwrap());
        let mut rng = ChaCha8Rng::seed_from_u64(9);
        let mut batch = Batch::new(3, 2, 1);
        b.sample_into(&mut batch, &mut rng).unwrap();
        assert_eq!(batch.indices(), &[0, 0, 0]);
        assert_eq!(batch.rewards(), &[4.0; 3]);
        assert_eq!(
            batch.n_steps(),
            &[1; 3],
            "the only slot has no stored successor"
        );
        assert_eq!(batch.discounts(), &[0.5; 3]);
        let b = b.with_replacement(false);
        let mut one = Batch::new(1, 2, 1);
        b.sample_into(&mut one, &mut rng).unwrap();
        assert_eq!(one.indices(), &[0]);
        assert!(b.sample_into(&mut batch, &mut rng).is_err());
    }

    #[test]
    fn rows_are_consistent_gathers() {
        let b = filled(50, 120);
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let mut batch = Batch::new(16, 2, 1);
        b.sample_into(&mut batch, &mut rng).unwrap();
        for i in 0..16 {
            let slot = batch.indices()[i];
            let st = b.storage().get(slot).unwrap();
            assert_eq!(batch.obs_row(i), st.transition.obs);
            assert_eq!(batch.action_row(i), st.transition.action);
            assert_eq!(batch.rewards()[i], st.transition.reward);
            assert_eq!(batch.stamps()[i], st.stamp);
            assert!(st.stamp >= 70, "only the newest 50 pushes are stored");
        }
    }

    #[test]
    fn without_replacement_is_distinct_and_covers_all() {
        let b = filled(10, 10).with_replacement(false);
        let mut rng = ChaCha8Rng::seed_from_u64(2);
        let mut batch = Batch::new(10, 2, 1);
        for _ in 0..20 {
            b.sample_into(&mut batch, &mut rng).unwrap();
            let mut idx = batch.indices().to_vec();
            idx.sort_unstable();
            assert_eq!(idx, (0..10).collect::<Vec<_>>());
        }
        // Each slot is equally likely in a 3-subset: 3/10 over many draws.
        let mut counts = [0u32; 10];
        let mut small = Batch::new(3, 2, 1);
        let draws = 20_000;
        for _ in 0..draws {
            b.sample_into(&mut small, &mut rng).unwrap();
            let mut s = small.indices().to_vec();
            s.sort_unstable();
            s.dedup();
            assert_eq!(s.len(), 3);
            for &i in &s {
                counts[i] += 1;
            }
        }
        let expected = f64::from(draws) * 0.3;
        let chi2: f64 = counts
            .iter()
            .map(|&c| (f64::from(c) - expected).powi(2) / expected)
            .sum();
        // 9 dof, p = 0.001 critical value 27.9 (counts are not independent; conservative).
        assert!(chi2 < 27.9, "chi2 = {chi2}, counts {counts:?}");
    }

    #[test]
    fn with_replacement_is_uniform() {
        let b = filled(8, 8);
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let mut batch = Batch::new(64, 2, 1);
        let mut counts = [0u32; 8];
        let rounds = 500;
        for _ in 0..rounds {
            b.sample_into(&mut batch, &mut rng).unwrap();
            for &i in batch.indices() {
                counts[i] += 1;
            }
        }
        let expected = f64::from(64 * rounds) / 8.0;
        let chi2: f64 = counts
            .iter()
            .map(|&c| (f64::from(c) - expected).powi(2) / expected)
            .sum();
        assert!(chi2 < 24.3, "chi2 = {chi2} (7 dof, p = 0.001)");
    }

    #[test]
    fn roundtrip_and_corruption() {
        let b = filled(7, 11)
            .with_replacement(false)
            .with_n_step(NStep::new(3, 0.9).unwrap());
        let bytes = b.to_bytes();
        let c = Uniform::from_bytes(&bytes).unwrap();
        assert_eq!(b, c);
        let mut rng1 = ChaCha8Rng::seed_from_u64(4);
        let mut rng2 = ChaCha8Rng::seed_from_u64(4);
        let (mut b1, mut b2) = (Batch::new(5, 2, 1), Batch::new(5, 2, 1));
        b.sample_into(&mut b1, &mut rng1).unwrap();
        c.sample_into(&mut b2, &mut rng2).unwrap();
        assert_eq!(b1, b2);
        for cut in [0, 5, bytes.len() / 2, bytes.len() - 1] {
            assert!(matches!(
                Uniform::from_bytes(&bytes[..cut]),
                Err(ReplayError::Corrupt(_))
            ));
        }
        for pos in [0, 9, 30, bytes.len() - 20] {
            let mut bad = bytes.clone();
            bad[pos] ^= 0x10;
            assert!(
                matches!(Uniform::from_bytes(&bad), Err(ReplayError::Corrupt(_))),
                "flip at {pos}"
            );
        }
    }
}
