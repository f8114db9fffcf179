//! Proportional prioritized replay (Schaul et al. 2016).

use rand::Rng;
use serde::{Deserialize, Serialize};

use crate::codec::{self, KIND_PRIORITIZED, Reader, Writer};
use crate::error::{ReplayError, config_err};
use crate::nstep::NStep;
use crate::pow::{pow, pow_in_place};
use crate::storage::{Batch, BufferId, Part, ReplayConfig, SampledFrom, Storage, Transition};
use crate::tree::{MinTree, SumTree, check_priority, value_limit};

/// What the importance-sampling weights are divided by.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default, Serialize, Deserialize)]
pub enum WeightNorm {
    /// The largest weight any stored item could get, (N·P_min)^−β, from the min tree
    /// (Schaul et al. 2016, OpenAI baselines). Weights are then ≤ 1 and comparable
    /// across batches.
    #[default]
    BufferMax,
    /// The largest weight in the batch (the max is 1 in every batch).
    BatchMax,
}

/// Prioritized replay settings. Defaults: α = 0.6 and β0 = 0.4 (docs/papers.md §4, paper),
/// ε = 1e-6 (ours), β annealed linearly to 1 over 100 000 sampled batches (ours).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PerConfig {
    /// Priority exponent α in p = (|δ| + ε)^α; 0 gives uniform sampling. Finite, ≥ 0.
    pub alpha: f64,
    /// Initial IS exponent β0 in [0, 1].
    pub beta0: f64,
    /// Number of `sample_into` calls over which β goes linearly from β0 to 1
    /// (0: β = 1 from the start).
    pub beta_steps: u64,
    /// ε added to |δ|, so that no updated item has zero priority (unless ε^α
    /// underflows to 0, as for α = 60 and ε = 1e-6). Finite, ≥ 0.
    pub eps: f64,
    /// How IS weights are normalized.
    pub weight_norm: WeightNorm,
}

impl Default for PerConfig {
    fn default() -> Self {
        Self {
            alpha: 0.6,
            beta0: 0.4,
            beta_steps: 100_000,
            eps: 1e-6,
            weight_norm: WeightNorm::BufferMax,
        }
    }
}

impl PerConfig {
    /// Checks every field.
    pub fn validate(&self) -> Result<(), ReplayError> {
        if !(self.alpha.is_finite() && self.alpha >= 0.0) {
            return Err(config_err("alpha", &self.alpha, "must be finite and >= 0"));
        }
        if !(0.0..=1.0).contains(&self.beta0) {
            return Err(config_err("beta0", &self.beta0, "must be in [0, 1]"));
        }
        if !(self.eps.is_finite() && self.eps >= 0.0) {
            return Err(config_err("eps", &self.eps, "must be finite and >= 0"));
        }
        Ok(())
    }

    /// β after `step` sampled batches: β0 + (1 − β0)·min(1, step / beta_steps).
    pub fn beta_at(&self, step: u64) -> f64 {
        if self.beta_steps == 0 || step >= self.beta_steps {
            return 1.0;
        }
        self.beta0 + (1.0 - self.beta0) * (step as f64 / self.beta_steps as f64)
    }

    /// The priority of a TD error: (|δ| + ε)^α, within 2e-15 relative of the exact power
    /// for |δ| < 1e6 at the default α and ε, and exact for α = 0 and α = 1. Batched
    /// updates give the same bits on every CPU (see `per_update64_1e6`).
    pub fn priority(&self, td_error: f64) -> f64 {
        pow(td_error.abs() + self.eps, self.alpha)
    }
}

/// Leaves per sum-tree leaf group; the min tree keeps one leaf per group.
const GROUP: usize = SumTree::GROUP;

/// The priority index over one storage: sum and min trees, running max, β schedule.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct PerIndex {
    pub(crate) sum: SumTree,
    /// Leaf `g` is the smallest positive priority among slots `8g..8g + 8` (+∞ if
    /// none), read from the sum tree's leaf group, which an update has just touched.
    /// Its root is the smallest positive priority of the buffer, and it is 8× smaller
    /// than a min tree over slots (one level less to update, 1 MB instead of 8 MB of
    /// leaves at 10^6).
    pub(crate) min: MinTree,
    pub(crate) cfg: PerConfig,
    pub(crate) max_priority: f64,
    /// The largest priority accepted, `f64::MAX / (2 · capacity)` (see
    /// [`value_limit`]).
    pub(crate) limit: f64,
    pub(crate) steps: u64,
    /// Scratch for batched updates (always left empty).
    upd_slots: Vec<usize>,
    upd_sum: Vec<f64>,
    upd_min: Vec<f64>,
}

impl PerIndex {
    pub(crate) fn new(capacity: usize, cfg: PerConfig) -> Result<Self, ReplayError> {
        cfg.validate()?;
        Ok(Self {
            sum: SumTree::new(capacity)?,
            min: MinTree::new(capacity.div_ceil(GROUP))?,
            cfg,
            max_priority: 1.0,
            limit: value_limit(capacity),
            steps: 0,
            upd_slots: Vec::new(),
            upd_sum: Vec::new(),
            upd_min: Vec::new(),
        })
    }

    #[inline]
    pub(crate) fn set(&mut self, slot: usize, p: f64) {
        self.sum.set_unchecked(slot, p);
        let g = slot / GROUP;
        self.min.set_unchecked(g, self.sum.group_min_positive(g));
    }

    /// After the sum-tree leaves of `slots` changed, refreshes their groups' minima in
    /// the min tree (`slots` becomes the list of groups; `scratch` is overwritten).
    fn sync_min(&mut self, slots: &mut [usize], scratch: &mut Vec<f64>) {
        scratch.clear();
        for g in slots.iter_mut() {
            *g /= GROUP;
            scratch.push(self.sum.group_min_positive(*g));
        }
        self.min.set_many_unchecked(slots, scratch);
    }

    /// The smallest positive priority (`None` if there is none).
    pub(crate) fn min_priority(&self) -> Option<f64> {
        let m = self.min.min();
        (m < f64::INFINITY).then_some(m)
    }

    /// A new item enters at the running max priority.
    #[inline]
    pub(crate) fn on_push(&mut self, slot: usize) {
        self.set(slot, self.max_priority);
    }

    /// Stratified proportional sampling into rows `start..end`, with IS weights over the
    /// `n` stored items.
    pub(crate) fn sample_rows<R: Rng + ?Sized>(
        &mut self,
        s: &Storage,
        nstep: &NStep,
        batch: &mut Batch,
        start: usize,
        end: usize,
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
        let total = self.sum.total();
        if total <= 0.0 {
            return Err(ReplayError::ZeroTotalPriority { len: n });
        }
        let beta = self.cfg.beta_at(self.steps);
        self.steps = self.steps.saturating_add(1);
        let seg = total / m as f64;
        let p_min = self.min.min();
        if seg >= f64::MIN_POSITIVE {
            for (k, u) in batch.scratch[start..end].iter_mut().enumerate() {
                *u = (k as f64 + rng.random::<f64>()) * seg;
            }
        } else {
            tiny_queries(&mut batch.scratch[start..end], total, rng);
        }
        // Each search returns a positive-priority leaf < capacity; leaves >= len are zero.
        // Each record is requested as soon as its slot is found.
        self.sum.find_many_then(
            &mut batch.scratch[start..end],
            &mut batch.indices[start..end],
            |slot| s.prefetch_row(slot, nstep),
        )?;
        // The smallest priority the weights are normalized by: over the buffer (from the
        // min tree) or over this batch. The max weight (N·P_min)^-β belongs to it, and
        // w_i / max_j w_j = (N·P(i))^-β / (N·P_min)^-β = (p_min / p_i)^β, computed as a
        // ratio so that no power of a tiny probability overflows.
        let mut p_norm = p_min;
        for row in start..end {
            let p = self.sum.get(batch.indices[row]).unwrap_or(p_min);
            batch.scratch[row] = p;
            if self.cfg.weight_norm == WeightNorm::BatchMax && (row == start || p < p_norm) {
                p_norm = p;
            }
        }
        // The weights are f32, so the power is taken in f32 (a ratio in (0, 1] to a
        // power in [0, 1]: within a few f32 ulps of the f64 result, at less than half
        // the cost of an f64 `pow`). This runs while the records arrive. A ratio below
        // f32's normal range (which would flush to 0 or lose its digits as an f32) takes
        // the f64 path, through logarithms, so that a ratio that underflows even in f64
        // still gives its weight.
        let beta32 = beta as f32;
        for row in start..end {
            let r = p_norm / batch.scratch[row];
            batch.weights[row] = if r >= f64::from(f32::MIN_POSITIVE) {
                (r as f32).powf(beta32)
            } else {
                tiny_weight(p_norm, batch.scratch[row], beta)
            };
        }
        s.fill_rows(batch, start, end, nstep, part);
        Ok(())
    }

    /// Sets the priority of `slot` if its stamp still matches. Returns whether applied.
    /// Errors if `p` is invalid or above the limit, or `slot` is not a stored slot.
    pub(crate) fn update(
        &mut self,
        s: &Storage,
        slot: usize,
        stamp: u64,
        p: f64,
    ) -> Result<bool, ReplayError> {
        check_priority("slot", slot, p, self.limit)?;
        if slot >= s.len() {
            return Err(ReplayError::IndexOutOfRange {
                index: slot,
                len: s.len(),
            });
        }
        if s.stamp(slot) != Some(stamp) {
            return Ok(false);
        }
        // -0.0 passes the check; store +0.0.
        let p = p + 0.0;
        self.set(slot, p);
        if p > self.max_priority {
            self.max_priority = p;
        }
        Ok(true)
    }

    /// The priority of the TD error `td` for slot `index`.
    pub(crate) fn td_priority(&self, index: usize, td: f32) -> Result<f64, ReplayError> {
        if !td.is_finite() {
            return Err(ReplayError::NonFiniteTdError {
                at: "slot",
                index,
                value: td,
            });
        }
        let p = self.cfg.priority(f64::from(td));
        check_too_large("slot", index, p, self.limit)?;
        Ok(p)
    }

    /// Returns the update scratch vectors (emptied) after a failed batch update, and
    /// passes on its error.
    fn give_back(
        &mut self,
        slots: Vec<usize>,
        sums: Vec<f64>,
        mut mins: Vec<f64>,
        e: ReplayError,
    ) -> ReplayError {
        mins.clear();
        self.upd_slots = slots;
        self.upd_sum = sums;
        self.upd_min = mins;
        e
    }

    pub(crate) fn write(&self, w: &mut Writer, len: usize) {
        w.f64(self.cfg.alpha);
        w.f64(self.cfg.beta0);
        w.u64(self.cfg.beta_steps);
        w.f64(self.cfg.eps);
        w.u8(match self.cfg.weight_norm {
            WeightNorm::BufferMax => 0,
            WeightNorm::BatchMax => 1,
        });
        w.f64(self.max_priority);
        w.u64(self.steps);
        for i in 0..len {
            w.f64(self.sum.get(i).unwrap_or(0.0));
        }
    }

    pub(crate) fn read(r: &mut Reader<'_>, s: &Storage) -> Result<Self, ReplayError> {
        let corrupt = |m: String| ReplayError::Corrupt(m);
        let cfg = PerConfig {
            alpha: r.f64()?,
            beta0: r.f64()?,
            beta_steps: r.u64()?,
            eps: r.f64()?,
            weight_norm: match r.u8()? {
                0 => WeightNorm::BufferMax,
                1 => WeightNorm::BatchMax,
                b => return Err(corrupt(format!("bad weight norm tag {b}"))),
            },
        };
        cfg.validate()
            .map_err(|e| corrupt(format!("PER config: {e}")))?;
        let mut idx = Self::new(s.capacity(), cfg)?;
        idx.max_priority = r.f64()?;
        if !(idx.max_priority > 0.0 && idx.max_priority <= idx.limit) {
            return Err(corrupt(format!(
                "max priority {} (must be in (0, {}])",
                idx.max_priority, idx.limit
            )));
        }
        idx.steps = r.u64()?;
        r.ensure(s.len(), 8)?;
        let mut pr = Vec::with_capacity(s.len());
        for i in 0..s.len() {
            let p = r.f64()?;
            check_priority("slot", i, p, idx.limit).map_err(|e| corrupt(e.to_string()))?;
            pr.push(p);
        }
        idx.sum.load(&pr);
        let groups = s.capacity().div_ceil(GROUP);
        let sum = &idx.sum;
        idx.min.load((0..groups).map(|g| sum.group_min_positive(g)));
        Ok(idx)
    }
}

/// Proportional prioritized replay (Schaul et al. 2016) over a ring buffer.
///
/// * priority p_i = (|δ_i| + ε)^α, sampled with P(i) = p_i / Σ_k p_k;
/// * stratified: the mass is cut into `m` equal segments, one uniform draw in each;
/// * IS weights w_i = (N·P(i))^−β, divided by the max weight;
/// * β annealed linearly from β0 to 1 over `beta_steps` sampled batches;
/// * new transitions enter at the running max priority (1 at the start);
/// * priority updates carry the generation stamp returned with each sampled index and
///   are ignored when the slot has been overwritten since.
///
/// ```
/// use kestrel_replay::{Batch, PerConfig, Prioritized, ReplayConfig, Transition};
/// use rand::SeedableRng;
///
/// let cfg = ReplayConfig::new(100, 2, 1);
/// let mut buf = Prioritized::new(cfg, PerConfig::default())?;
/// for t in 0..20 {
///     let o = [t as f32, 0.0];
///     buf.push(&Transition {
///         obs: &o, action: &[1.0], reward: 0.0, next_obs: &o,
///         terminated: false, truncated: false,
///     })?;
/// }
/// let mut batch = Batch::for_config(&cfg, 8);
/// let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
/// buf.sample_into(&mut batch, &mut rng)?;
/// // Weight the loss by batch.weights(), then feed the new TD errors back:
/// let td_errors = vec![0.5f32; 8];
/// let applied = buf.update_priorities(&batch, &td_errors)?;
/// assert_eq!(applied, 8);
/// assert!(buf.update_priorities(&batch, &[f32::NAN; 8]).is_err());
/// # Ok::<(), kestrel_replay::ReplayError>(())
/// ```
#[derive(Debug, Clone, PartialEq)]
pub struct Prioritized {
    storage: Storage,
    index: PerIndex,
    nstep: NStep,
    id: BufferId,
}

impl Prioritized {
    /// An empty buffer with one-step targets (γ = 0.99).
    pub fn new(cfg: ReplayConfig, per: PerConfig) -> Result<Self, ReplayError> {
        let storage = Storage::new(cfg)?;
        Ok(Self {
            index: PerIndex::new(cfg.capacity, per)?,
            storage,
            nstep: NStep::default(),
            id: BufferId::fresh(),
        })
    }

    /// Uses `nstep` for the targets gathered into batches.
    pub fn with_n_step(mut self, nstep: NStep) -> Self {
        self.nstep = nstep;
        self
    }

    /// The n-step rule in use.
    pub fn n_step(&self) -> &NStep {
        &self.nstep
    }

    /// The PER settings.
    pub fn per_config(&self) -> &PerConfig {
        &self.index.cfg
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

    /// Appends a transition at the running max priority; returns its slot.
    pub fn push(&mut self, t: &Transition<'_>) -> Result<usize, ReplayError> {
        let slot = self.storage.push(t)?;
        self.index.on_push(slot);
        Ok(slot)
    }

    /// Marks the end of an episode that ended without a terminated/truncated flag.
    pub fn end_episode(&mut self) {
        self.storage.end_episode();
    }

    /// The current β (the β of the next sample's IS weights). [`weight_beta`] gives the
    /// same value as an `Option`, with the same signature in every buffer type.
    ///
    /// [`weight_beta`]: Self::weight_beta
    pub fn beta(&self) -> f64 {
        self.index.cfg.beta_at(self.index.steps)
    }

    /// The β of the next sample's IS weights: always `Some(`[`beta`](Self::beta)`())`
    /// here. [`DualGoal::weight_beta`](crate::DualGoal::weight_beta) and
    /// [`Uniform::weight_beta`](crate::Uniform::weight_beta) have the same signature, so
    /// code over any buffer reads β one way.
    pub fn weight_beta(&self) -> Option<f64> {
        Some(self.beta())
    }

    /// Number of batches sampled so far (the β schedule's clock).
    pub fn beta_step(&self) -> u64 {
        self.index.steps
    }

    /// Sets the β schedule's clock (e.g. to tie annealing to environment steps).
    pub fn set_beta_step(&mut self, step: u64) {
        self.index.steps = step;
    }

    /// Sum of all priorities.
    pub fn total_priority(&self) -> f64 {
        self.index.sum.total()
    }

    /// The running max priority given to new items.
    pub fn max_priority(&self) -> f64 {
        self.index.max_priority
    }

    /// The smallest positive priority of a stored item (`None` if every priority is 0
    /// or the buffer is empty). With [`WeightNorm::BufferMax`], the IS weights are
    /// `(min_priority / p_i)^β`.
    pub fn min_priority(&self) -> Option<f64> {
        self.index.min_priority()
    }

    /// The largest priority accepted, `f64::MAX / (2 · capacity)`: a larger one (given to
    /// [`set_priority`](Self::set_priority), or computed from a TD error) is an error
    /// ([`ReplayError::PriorityTooLarge`]), so that the total stays finite.
    pub fn priority_limit(&self) -> f64 {
        self.index.limit
    }

    /// The priority of `slot` (`None` for an empty slot).
    pub fn priority(&self, slot: usize) -> Option<f64> {
        (slot < self.storage.len()).then(|| self.index.sum.get(slot).unwrap_or(0.0))
    }

    /// Stratified proportional sampling into every row of `batch`, with IS weights.
    /// Advances the β schedule by one step.
    pub fn sample_into<R: Rng + ?Sized>(
        &mut self,
        batch: &mut Batch,
        rng: &mut R,
    ) -> Result<(), ReplayError> {
        batch.source = SampledFrom(0);
        self.nstep.validate()?;
        self.storage.check_batch(batch)?;
        let m = batch.len();
        self.index
            .sample_rows(&self.storage, &self.nstep, batch, 0, m, Part::Main, rng)?;
        self.id.stamp(batch);
        Ok(())
    }

    /// Sets each sampled row's priority to (|δ| + ε)^α. `td_errors` has one value per
    /// batch row. Rows whose slot was overwritten since sampling are skipped. Returns how
    /// many rows were applied.
    ///
    /// Errors, applying nothing: a batch that this buffer's last successful
    /// `sample_into` on it did not fill ([`ReplayError::UnsampledBatch`],
    /// [`ReplayError::ForeignBatch`]), a length other than `batch.len()`, a non-finite δ
    /// ([`ReplayError::NonFiniteTdError`]), or a priority above
    /// [`priority_limit`](Self::priority_limit).
    pub fn update_priorities(
        &mut self,
        batch: &Batch,
        td_errors: &[f32],
    ) -> Result<usize, ReplayError> {
        self.id.check(batch)?;
        update_from_batch(&mut self.index, &self.storage, batch, td_errors, Part::Main)
    }

    /// Sets the priority of one sampled item from its TD error, if `stamp` still matches;
    /// returns whether it did (`false`: the slot was overwritten since). A non-finite δ,
    /// a priority above [`priority_limit`](Self::priority_limit) or a slot `>= len()` is
    /// an error.
    pub fn update_priority(
        &mut self,
        slot: usize,
        stamp: u64,
        td_error: f32,
    ) -> Result<bool, ReplayError> {
        let p = self.index.td_priority(slot, td_error)?;
        self.index.update(&self.storage, slot, stamp, p)
    }

    /// Sets a raw priority p (already exponentiated; finite, ≥ 0, at most
    /// [`priority_limit`](Self::priority_limit)) if `stamp` still matches, and returns
    /// whether it did. An item with p = 0 is never sampled. A slot `>= len()` is an error.
    pub fn set_priority(
        &mut self,
        slot: usize,
        stamp: u64,
        priority: f64,
    ) -> Result<bool, ReplayError> {
        self.index.update(&self.storage, slot, stamp, priority)
    }

    /// A compact binary dump (with checksum) for exact resume.
    pub fn to_bytes(&self) -> Vec<u8> {
        let mut w = Writer::new(KIND_PRIORITIZED);
        codec::write_nstep(&mut w, &self.nstep);
        codec::write_storage(&mut w, &self.storage);
        self.index.write(&mut w, self.storage.len());
        w.finish()
    }

    /// Restores a buffer from [`to_bytes`](Self::to_bytes); corrupt input is an error.
    pub fn from_bytes(bytes: &[u8]) -> Result<Self, ReplayError> {
        let mut r = Reader::new(bytes, KIND_PRIORITIZED)?;
        let nstep = codec::read_nstep(&mut r)?;
        let storage = codec::read_storage(&mut r)?;
        let index = PerIndex::read(&mut r, &storage)?;
        r.done()?;
        Ok(Self {
            storage,
            index,
            nstep,
            id: BufferId::fresh(),
        })
    }
}

/// Validates all TD errors first, then applies the rows of `part` (and `Main`).
pub(crate) fn update_from_batch(
    index: &mut PerIndex,
    s: &Storage,
    batch: &Batch,
    td_errors: &[f32],
    part: Part,
) -> Result<usize, ReplayError> {
    if td_errors.len() != batch.len() {
        return Err(ReplayError::Length {
            field: "td_errors",
            expected: batch.len(),
            got: td_errors.len(),
        });
    }
    let mut slots = std::mem::take(&mut index.upd_slots);
    let mut sums = std::mem::take(&mut index.upd_sum);
    let mut mins = std::mem::take(&mut index.upd_min);
    slots.clear();
    sums.clear();
    // Validate every row first (nothing is applied on an error). Each row requests the
    // min-tree leaf its update will write, so the misses overlap the powers, which are
    // taken for the whole batch at once (`pow_in_place`, SIMD); `mins` holds them.
    for (i, &td) in td_errors.iter().enumerate() {
        if let Some(&slot) = batch.indices.get(i) {
            index.min.prefetch_leaf(slot / GROUP);
        }
        if !td.is_finite() {
            let e = ReplayError::NonFiniteTdError {
                at: "batch row",
                index: i,
                value: td,
            };
            return Err(index.give_back(slots, sums, mins, e));
        }
        mins.push(f64::from(td).abs() + index.cfg.eps);
    }
    pow_in_place(&mut mins, index.cfg.alpha);
    // Also catches +∞ (and NaN, which a finite base cannot give).
    let limit = index.limit;
    if let Some(i) = mins.iter().position(|p| !(0.0..=limit).contains(p)) {
        let e = ReplayError::PriorityTooLarge {
            at: "batch row",
            index: i,
            value: mins[i],
            limit: index.limit,
        };
        return Err(index.give_back(slots, sums, mins, e));
    }
    for (i, &p) in mins.iter().enumerate() {
        if batch.parts[i] != part && batch.parts[i] != Part::Main {
            continue;
        }
        let slot = batch.indices[i];
        if s.stamp(slot) != Some(batch.stamps[i]) {
            continue;
        }
        if p > index.max_priority {
            index.max_priority = p;
        }
        slots.push(slot);
        sums.push(p);
    }
    let applied = slots.len();
    index.sum.set_many_unchecked(&slots, &sums);
    index.sync_min(&mut slots, &mut mins);
    slots.clear();
    sums.clear();
    mins.clear();
    index.upd_slots = slots;
    index.upd_sum = sums;
    index.upd_min = mins;
    Ok(applied)
}

/// Errors if a priority computed from a TD error is above `limit` (or +∞).
fn check_too_large(at: &'static str, index: usize, p: f64, limit: f64) -> Result<(), ReplayError> {
    if p <= limit {
        Ok(())
    } else {
        Err(ReplayError::PriorityTooLarge {
            at,
            index,
            value: p,
            limit,
        })
    }
}

/// 2^537: two factors of it scale by 2^1074, the inverse of the smallest subnormal.
const TWO_537: f64 = f64::from_bits((1023 + 537) << 52);
/// 2^-537.
const TWO_M537: f64 = f64::from_bits((1023 - 537) << 52);

/// The stratified queries of a sample whose segment `total / m` is below the normal
/// range (subnormal priorities, or a tiny total and a large batch), where `(k + r) · seg`
/// would round every query to a few representable values (or all to 0, which made all
/// of `5e-324 · {1, 2, 3, 4}` draw slot 0). The queries are formed in units of the
/// smallest subnormal, 2^-1074, where they are normal numbers, and rounded *down* to
/// whole units: every priority and every prefix sum below 2^-1021 is a whole number of
/// units, exactly, so `floor` of a uniform query lands in each leaf's range with
/// probability exactly proportional to its width. Scaling back by 2^-1074 is exact.
#[cold]
#[inline(never)]
fn tiny_queries<R: Rng + ?Sized>(us: &mut [f64], total: f64, rng: &mut R) {
    let units = total * TWO_537 * TWO_537;
    let seg = units / us.len() as f64;
    for (k, u) in us.iter_mut().enumerate() {
        let q = ((k as f64 + rng.random::<f64>()) * seg).floor();
        *u = q * TWO_M537 * TWO_M537;
    }
}

/// (p_norm / p)^β as an f32, for a ratio below f32's normal range: through logarithms in
/// f64, which keep their range whatever the ratio (`p_norm` and `p` are positive).
#[cold]
#[inline(never)]
fn tiny_weight(p_norm: f64, p: f64, beta: f64) -> f32 {
    if beta == 0.0 {
        return 1.0;
    }
    (beta * (p_norm.ln() - p.ln())).exp() as f32
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    fn push_n(b: &mut Prioritized, n: usize) {
        for i in 0..n {
            let o = [i as f32];
            b.push(&Transition {
                obs: &o,
                action: &[0.0],
                reward: i as f32,
                next_obs: &o,
                terminated: false,
                truncated: false,
            })
            .unwrap();
        }
    }

    /// The min tree (one leaf per group of 8 slots) always holds the smallest positive
    /// priority of the buffer, through pushes, raw sets (zeros included), batched
    /// updates, ring overwrites and a checkpoint round trip.
    #[test]
    fn min_tree_tracks_smallest_positive_priority() {
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let cap = 37;
        let mut b = Prioritized::new(ReplayConfig::new(cap, 1, 1), per(0.6, 0.0)).unwrap();
        let brute = |b: &Prioritized| {
            (0..b.len())
                .filter_map(|i| b.priority(i))
                .filter(|&p| p > 0.0)
                .fold(f64::INFINITY, f64::min)
        };
        let mut batch = Batch::new(8, 1, 1);
        for round in 0..200 {
            push_n(&mut b, 1 + round % 3);
            let slot = rng.random_range(0..b.len());
            let stamp = b.storage().stamp(slot).unwrap();
            let p = if rng.random_bool(0.3) {
                0.0
            } else {
                rng.random_range(0.01..5.0)
            };
            b.set_priority(slot, stamp, p).unwrap();
            assert_eq!(b.index.min.min(), brute(&b), "round {round}");
            if b.total_priority() > 0.0 {
                b.sample_into(&mut batch, &mut rng).unwrap();
                let td: Vec<f32> = (0..8).map(|_| rng.random_range(0.0f32..2.0)).collect();
                b.update_priorities(&batch, &td).unwrap();
                assert_eq!(b.index.min.min(), brute(&b), "round {round}");
            }
        }
        let r = Prioritized::from_bytes(&b.to_bytes()).unwrap();
        assert_eq!(r.index.min.min(), brute(&b));
        assert_eq!(r, b);
    }

    fn per(alpha: f64, eps: f64) -> PerConfig {
        PerConfig {
            alpha,
            eps,
            ..PerConfig::default()
        }
    }

    #[test]
    fn config_validation() {
        assert!(per(-1.0, 0.0).validate().is_err());
        assert!(per(f64::NAN, 0.0).validate().is_err());
        assert!(per(0.6, -1.0).validate().is_err());
        let c = PerConfig {
            beta0: 1.5,
            ..PerConfig::default()
        };
        assert!(c.validate().is_err());
        assert!(Prioritized::new(ReplayConfig::new(4, 1, 1), c).is_err());
    }

    #[test]
    fn beta_anneals_linearly_to_one() {
        let c = PerConfig {
            beta0: 0.4,
            beta_steps: 10,
            ..PerConfig::default()
        };
        assert_eq!(c.beta_at(0), 0.4);
        assert!((c.beta_at(5) - 0.7).abs() < 1e-12);
        assert_eq!(c.beta_at(10), 1.0);
        assert_eq!(c.beta_at(1000), 1.0);
        let mut b = Prioritized::new(ReplayConfig::new(4, 1, 1), c).unwrap();
        push_n(&mut b, 4);
        let mut batch = Batch::new(2, 1, 1);
        let mut rng = ChaCha8Rng::seed_from_u64(0);
        for _ in 0..5 {
            b.sample_into(&mut batch, &mut rng).unwrap();
        }
        assert!((b.beta() - 0.7).abs() < 1e-12);
        b.set_beta_step(10);
        assert_eq!(b.beta(), 1.0);
    }

    #[test]
    fn new_items_enter_at_running_max() {
        let mut b = Prioritized::new(ReplayConfig::new(8, 1, 1), per(1.0, 0.0)).unwrap();
        push_n(&mut b, 2);
        assert_eq!(b.priority(0), Some(1.0));
        let s0 = b.storage().stamp(0).unwrap();
        assert!(b.update_priority(0, s0, 5.0).unwrap());
        assert_eq!(b.max_priority(), 5.0);
        push_n(&mut b, 1);
        assert_eq!(b.priority(2), Some(5.0));
        let s0 = b.storage().stamp(0).unwrap();
        assert!(b.update_priority(0, s0, 0.5).unwrap());
        push_n(&mut b, 1);
        assert_eq!(
            b.priority(3),
            Some(5.0),
            "max is a running max, it never decreases"
        );
        assert_eq!(b.total_priority(), 0.5 + 1.0 + 5.0 + 5.0);
    }

    /// Regression: NaN, infinite or negative priorities are errors and change nothing.
    #[test]
    fn bad_priorities_are_errors() {
        let mut b = Prioritized::new(ReplayConfig::new(4, 1, 1), PerConfig::default()).unwrap();
        push_n(&mut b, 4);
        let total = b.total_priority();
        let st = b.storage().stamp(1).unwrap();
        assert!(b.update_priority(1, st, f32::NAN).is_err());
        assert!(b.update_priority(1, st, f32::INFINITY).is_err());
        assert!(b.set_priority(1, st, -1.0).is_err());
        assert!(b.set_priority(1, st, f64::NAN).is_err());
        let mut batch = Batch::new(3, 1, 1);
        let mut rng = ChaCha8Rng::seed_from_u64(0);
        b.sample_into(&mut batch, &mut rng).unwrap();
        assert!(b.update_priorities(&batch, &[1.0, f32::NAN, 1.0]).is_err());
        assert!(b.update_priorities(&batch, &[1.0]).is_err());
        assert_eq!(b.total_priority(), total);
        // Negative TD errors are fine: |δ| is used.
        assert_eq!(b.update_priorities(&batch, &[-1.0, -2.0, -3.0]).unwrap(), 3);
    }

    /// Regression: an item with priority zero is never sampled.
    #[test]
    fn zero_priority_never_sampled() {
        let mut b = Prioritized::new(ReplayConfig::new(16, 1, 1), per(1.0, 0.0)).unwrap();
        push_n(&mut b, 16);
        for i in 0..16 {
            let st = b.storage().stamp(i).unwrap();
            let p = if i % 3 == 0 { 0.0 } else { 1.0 + i as f64 };
            b.set_priority(i, st, p).unwrap();
        }
        // Also a zero TD error with eps = 0 gives p = 0.
        let st = b.storage().stamp(4).unwrap();
        b.update_priority(4, st, 0.0).unwrap();
        assert_eq!(b.priority(4), Some(0.0));
        let mut batch = Batch::new(64, 1, 1);
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        for _ in 0..500 {
            b.sample_into(&mut batch, &mut rng).unwrap();
            for &i in batch.indices() {
                assert!(i % 3 != 0 && i != 4, "zero-priority slot {i} sampled");
            }
            assert!(
                batch
                    .weights()
                    .iter()
                    .all(|w| w.is_finite() && *w > 0.0 && *w <= 1.0)
            );
        }
        for i in 0..16 {
            let st = b.storage().stamp(i).unwrap();
            b.set_priority(i, st, 0.0).unwrap();
        }
        assert_eq!(
            b.sample_into(&mut batch, &mut rng),
            Err(ReplayError::ZeroTotalPriority { len: 16 })
        );
    }

    /// Regression: sampling never returns an empty slot or an index >= size, for a
    /// partly filled buffer whose capacity is not a power of the branching factor.
    #[test]
    fn never_returns_empty_slots() {
        let mut b = Prioritized::new(ReplayConfig::new(1000, 1, 1), per(0.6, 1e-6)).unwrap();
        push_n(&mut b, 333);
        let mut batch = Batch::new(64, 1, 1);
        let mut rng = ChaCha8Rng::seed_from_u64(6);
        let mut seen_last = false;
        for _ in 0..300 {
            b.sample_into(&mut batch, &mut rng).unwrap();
            for &i in batch.indices() {
                assert!(i < 333);
                seen_last |= i == 332;
            }
        }
        assert!(seen_last, "the last stored item must be reachable");
    }

    /// Regression: capacity 1 works (the one slot is always sampled, overwrite resets).
    #[test]
    fn capacity_one() {
        let mut b = Prioritized::new(ReplayConfig::new(1, 1, 1), PerConfig::default()).unwrap();
        let mut batch = Batch::new(4, 1, 1);
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        assert_eq!(b.sample_into(&mut batch, &mut rng), Err(ReplayError::Empty));
        push_n(&mut b, 3);
        b.sample_into(&mut batch, &mut rng).unwrap();
        assert_eq!(batch.indices(), &[0, 0, 0, 0]);
        assert_eq!(batch.rewards(), &[2.0; 4]);
        assert_eq!(batch.weights(), &[1.0; 4]);
        assert_eq!(batch.n_steps(), &[1; 4]);
    }

    /// Regression: an update for a slot overwritten after sampling is ignored.
    #[test]
    fn stale_updates_are_ignored() {
        let mut b = Prioritized::new(ReplayConfig::new(4, 1, 1), per(1.0, 0.0)).unwrap();
        push_n(&mut b, 4);
        let mut batch = Batch::new(4, 1, 1);
        let mut rng = ChaCha8Rng::seed_from_u64(8);
        b.sample_into(&mut batch, &mut rng).unwrap();
        // Overwrite two slots (the two oldest: 0 and 1).
        push_n(&mut b, 2);
        let before: Vec<f64> = (0..4).map(|i| b.priority(i).unwrap()).collect();
        let applied = b.update_priorities(&batch, &[7.0; 4]).unwrap();
        let stale = batch.indices().iter().filter(|&&i| i < 2).count();
        assert_eq!(applied, 4 - stale);
        for (row, &slot) in batch.indices().iter().enumerate() {
            let expect = if slot < 2 { before[slot] } else { 7.0 };
            assert_eq!(b.priority(slot).unwrap(), expect, "row {row} slot {slot}");
        }
        assert!(
            !b.update_priority(3, 9999, 1.0).unwrap(),
            "unknown stamp is ignored"
        );
        assert_eq!(
            b.update_priority(100, 0, 1.0),
            Err(ReplayError::IndexOutOfRange { index: 100, len: 4 }),
            "an out-of-range slot is an error (issue 21)"
        );
    }

    /// Sampling frequencies match p_i / Σp (chi-square, fixed seed).
    #[test]
    fn frequencies_match_priorities() {
        let n = 37;
        let mut b = Prioritized::new(ReplayConfig::new(n, 1, 1), per(1.0, 0.0)).unwrap();
        push_n(&mut b, n);
        let mut p = vec![0.0f64; n];
        for (i, pi) in p.iter_mut().enumerate() {
            *pi = 1.0 + ((i * 7919) % 13) as f64;
            let st = b.storage().stamp(i).unwrap();
            b.set_priority(i, st, *pi).unwrap();
        }
        let total: f64 = p.iter().sum();
        let mut counts = vec![0u64; n];
        let mut batch = Batch::new(64, 1, 1);
        let mut rng = ChaCha8Rng::seed_from_u64(9);
        let rounds = 2000;
        for _ in 0..rounds {
            b.sample_into(&mut batch, &mut rng).unwrap();
            for &i in batch.indices() {
                counts[i] += 1;
            }
        }
        let draws = (64 * rounds) as f64;
        let chi2: f64 = (0..n)
            .map(|i| {
                let e = draws * p[i] / total;
                (counts[i] as f64 - e).powi(2) / e
            })
            .sum();
        // 36 dof: p = 0.001 critical value 67.99. Stratification only lowers variance.
        assert!(chi2 < 67.99, "chi2 = {chi2}");
    }

    /// IS weights equal (N·P(i))^−β / max_j (N·P(j))^−β, both normalizations.
    #[test]
    fn weights_match_formula() {
        for norm in [WeightNorm::BufferMax, WeightNorm::BatchMax] {
            let cfg = PerConfig {
                alpha: 0.7,
                beta0: 0.4,
                beta_steps: 50,
                eps: 0.01,
                weight_norm: norm,
            };
            let mut b = Prioritized::new(ReplayConfig::new(30, 1, 1), cfg).unwrap();
            push_n(&mut b, 25);
            let mut batch = Batch::new(16, 1, 1);
            let mut rng = ChaCha8Rng::seed_from_u64(10);
            let mut td = vec![0.0f32; 16];
            for round in 0..20u64 {
                b.sample_into(&mut batch, &mut rng).unwrap();
                let beta = cfg.beta_at(round);
                let pr: Vec<f64> = (0..25).map(|i| b.priority(i).unwrap()).collect();
                let total: f64 = pr.iter().sum();
                let n = 25.0;
                let w = |p: f64| (n * p / total).powf(-beta);
                let max_w = match norm {
                    WeightNorm::BufferMax => pr.iter().map(|&p| w(p)).fold(0.0, f64::max),
                    WeightNorm::BatchMax => batch
                        .indices()
                        .iter()
                        .map(|&i| w(pr[i]))
                        .fold(0.0, f64::max),
                };
                for (row, &i) in batch.indices().iter().enumerate() {
                    let expect = w(pr[i]) / max_w;
                    let got = f64::from(batch.weights()[row]);
                    assert!(
                        (got - expect).abs() < 1e-5 * expect.max(1.0),
                        "{norm:?}: {got} vs {expect}"
                    );
                }
                for (k, t) in td.iter_mut().enumerate() {
                    *t = ((round as usize * 31 + k * 17) % 11) as f32 - 5.0;
                }
                b.update_priorities(&batch, &td).unwrap();
                for (row, &i) in batch.indices().iter().enumerate() {
                    // Later rows may hit the same slot; the last write wins.
                    let last = batch.indices().iter().rposition(|&j| j == i).unwrap();
                    if last == row {
                        let expect = (f64::from(td[row].abs()) + 0.01).powf(0.7);
                        assert!((b.priority(i).unwrap() - expect).abs() < 1e-12);
                    }
                }
            }
        }
    }

    #[test]
    fn roundtrip_resumes_exactly() {
        let mut b = Prioritized::new(ReplayConfig::new(10, 1, 1), PerConfig::default())
            .unwrap()
            .with_n_step(NStep::new(2, 0.5).unwrap());
        push_n(&mut b, 13);
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        let mut batch = Batch::new(4, 1, 1);
        b.sample_into(&mut batch, &mut rng).unwrap();
        b.update_priorities(&batch, &[0.1, 2.0, 3.0, 0.0]).unwrap();
        let bytes = b.to_bytes();
        let mut c = Prioritized::from_bytes(&bytes).unwrap();
        assert_eq!(b, c);
        let mut r1 = ChaCha8Rng::seed_from_u64(12);
        let mut r2 = r1.clone();
        let mut b1 = Batch::new(4, 1, 1);
        let mut b2 = Batch::new(4, 1, 1);
        b.sample_into(&mut b1, &mut r1).unwrap();
        c.sample_into(&mut b2, &mut r2).unwrap();
        assert_eq!(b1, b2);
        assert!(Uniform::from_bytes(&bytes).is_err(), "kind tag is checked");
        let mut bad = bytes.clone();
        let l = bad.len();
        bad[l - 12] ^= 1;
        assert!(Prioritized::from_bytes(&bad).is_err());
    }

    use crate::Uniform;
}
