//! Dual-goal buffers: the I-TD3 temp window with success PER and failure uniform
//! (docs/papers.md §1), and ETGL's goal-conditioned dual replay buffer, GDRB (docs/papers.md §2).

use std::collections::VecDeque;

use rand::Rng;
use serde::{Deserialize, Serialize};

use crate::codec::{self, KIND_DUAL, Reader, Writer};
use crate::error::{ReplayError, config_err};
use crate::nstep::NStep;
use crate::prioritized::{PerConfig, PerIndex, update_from_batch};
use crate::storage::{Batch, BufferId, Part, ReplayConfig, SampledFrom, Storage, Transition};
use crate::uniform::sample_uniform_rows;

/// How long transitions wait before they are assigned to a side.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub enum Window {
    /// I-TD3's M_temp: a FIFO of the α most recent steps. When a step arrives and the
    /// FIFO is full, its oldest step moves to the success side. At episode end the
    /// whole FIFO goes to the side of the outcome. `Steps(0)` sends every step to the
    /// success side at once.
    Steps(usize),
    /// ETGL's GDRB: the whole episode waits and goes to D+ or D− by its outcome.
    Episode,
}

/// How the success side is sampled.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub enum SuccessSampling {
    /// Proportional prioritized replay (I-TD3's M_success).
    Prioritized(PerConfig),
    /// Uniform with replacement.
    Uniform,
}

/// Configuration of a [`DualGoal`] buffer.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DualGoalConfig {
    /// Capacity of the success side (M_success, D+), at least 1.
    pub success_capacity: usize,
    /// Capacity of the failure side (M_failure, D−), at least 1.
    pub failure_capacity: usize,
    /// Observation length.
    pub obs_dim: usize,
    /// Action length.
    pub act_dim: usize,
    /// The holding window.
    pub window: Window,
    /// Fraction β of each batch drawn from the failure side: n_failure = round(β·m), see
    /// [`failure_rows`](Self::failure_rows) for the exact rounding.
    pub failure_ratio: f64,
    /// Sampling of the success side.
    pub success_sampling: SuccessSampling,
}

impl DualGoalConfig {
    /// I-TD3 (docs/papers.md §1, paper values): window α = 10, failure ratio β = 0.05, PER
    /// on the success side with the default [`PerConfig`]; each side holds `capacity`.
    pub fn itd3(capacity: usize, obs_dim: usize, act_dim: usize) -> Self {
        Self {
            success_capacity: capacity,
            failure_capacity: capacity,
            obs_dim,
            act_dim,
            window: Window::Steps(10),
            failure_ratio: 0.05,
            success_sampling: SuccessSampling::Prioritized(PerConfig::default()),
        }
    }

    /// ETGL GDRB (docs/papers.md §2): whole episodes to D+ or D− by episode success, both
    /// sampled uniformly, half of each batch from D− (ratio 0.5 is ours; the paper says
    /// only "a dynamic mixed distribution").
    pub fn gdrb(capacity: usize, obs_dim: usize, act_dim: usize) -> Self {
        Self {
            success_capacity: capacity,
            failure_capacity: capacity,
            obs_dim,
            act_dim,
            window: Window::Episode,
            failure_ratio: 0.5,
            success_sampling: SuccessSampling::Uniform,
        }
    }

    /// Checks every field.
    pub fn validate(&self) -> Result<(), ReplayError> {
        self.success_config().validate()?;
        self.failure_config().validate()?;
        if !(0.0..=1.0).contains(&self.failure_ratio) {
            return Err(config_err(
                "failure_ratio",
                &self.failure_ratio,
                "must be in [0, 1]",
            ));
        }
        if let SuccessSampling::Prioritized(p) = &self.success_sampling {
            p.validate()?;
        }
        Ok(())
    }

    fn success_config(&self) -> ReplayConfig {
        ReplayConfig::new(self.success_capacity, self.obs_dim, self.act_dim)
    }

    fn failure_config(&self) -> ReplayConfig {
        ReplayConfig::new(self.failure_capacity, self.obs_dim, self.act_dim)
    }

    /// n_failure = round(β·m), the failure rows of a batch of `m` when both sides hold data.
    ///
    /// Exactly: β·m is the `f64` product `failure_ratio * (m as f64)`, rounded once, and
    /// the rounding to a whole row is [`f64::round`], which takes halves away from zero
    /// (up, here): β = 0.5 gives 2 failure rows of 3, and β = 0.05 gives 2 of 30
    /// (β·m = 1.5). Since β is a binary fraction, a product meant to be a half can land
    /// just off it: 0.29 · 50 is 14.499999999999998 in `f64`, so 14 rows, not 15, and
    /// 0.07 · 50 is 3.5000000000000004, so 4. The result is at most `m`.
    ///
    /// ```
    /// use kestrel_replay::DualGoalConfig;
    /// let mut c = DualGoalConfig::gdrb(100, 1, 1);
    /// c.failure_ratio = 0.5;
    /// assert_eq!(c.failure_rows(3), 2);
    /// c.failure_ratio = 0.29;
    /// assert_eq!(c.failure_rows(50), 14);
    /// c.failure_ratio = 0.07;
    /// assert_eq!(c.failure_rows(50), 4);
    /// ```
    pub fn failure_rows(&self, m: usize) -> usize {
        ((self.failure_ratio * m as f64).round() as usize).min(m)
    }
}

/// One transition waiting in the window, owned.
#[derive(Debug, Clone, PartialEq)]
struct Pending {
    /// obs ‖ action ‖ next_obs.
    data: Vec<f32>,
    reward: f32,
    terminated: bool,
    truncated: bool,
    episode: u64,
    step: u32,
}

/// Where transitions went: `pushed == in_window + to_success + to_failure` always.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default, Serialize, Deserialize)]
pub struct DualGoalCounts {
    /// Transitions pushed.
    pub pushed: u64,
    /// Transitions waiting in the window.
    pub in_window: u64,
    /// Transitions moved to the success side (some may since be overwritten by its ring).
    pub to_success: u64,
    /// Transitions moved to the failure side (likewise).
    pub to_failure: u64,
}

/// A success/failure pair of buffers with a holding window.
///
/// Call [`push`](Self::push) for every step and [`end_episode`](Self::end_episode) with
/// the outcome after the last step of each episode. A batch of m rows takes
/// n_failure = round(β·m) rows uniformly from the failure side and the rest from the
/// success side (by PER or uniformly); the product is taken in `f64` and halves round up
/// ([`DualGoalConfig::failure_rows`] has the exact rule). If one side is empty, all rows come from the
/// other. Priority updates go only to success rows.
///
/// Episode boundaries are kept on each side, so n-step targets never join the part of
/// an episode moved to the success side with its tail moved to the failure side: the
/// success part ends like a truncation (bootstrap from its last stored `next_obs`).
///
/// ```
/// use kestrel_replay::{Batch, DualGoal, DualGoalConfig, Part, Transition};
/// use rand::SeedableRng;
///
/// let cfg = DualGoalConfig::itd3(10_000, 2, 1); // α = 10, β = 0.05
/// let mut buf = DualGoal::new(cfg)?;
/// for episode in 0..4 {
///     for t in 0..30 {
///         let o = [t as f32, episode as f32];
///         let last = t == 29;
///         buf.push(&Transition {
///             obs: &o, action: &[0.0], reward: -1.0, next_obs: &o,
///             terminated: last, truncated: false,
///         })?;
///     }
///     buf.end_episode(episode % 2 == 0);
/// }
/// let c = buf.counts();
/// assert_eq!(c.pushed, c.in_window + c.to_success + c.to_failure);
/// assert_eq!(c.to_failure, 20); // the last α = 10 steps of the 2 failed episodes
///
/// let mut batch = Batch::new(64, 2, 1);
/// let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
/// buf.sample_into(&mut batch, &mut rng)?;
/// let fails = batch.parts().iter().filter(|&&p| p == Part::Failure).count();
/// assert_eq!(fails, 3); // round(0.05 * 64)
/// let applied = buf.update_priorities(&batch, &vec![0.1; 64])?;
/// assert!(applied <= 61); // failure rows are never updated
/// # Ok::<(), kestrel_replay::ReplayError>(())
/// ```
#[derive(Debug, Clone, PartialEq)]
pub struct DualGoal {
    cfg: DualGoalConfig,
    success: Storage,
    failure: Storage,
    per: Option<PerIndex>,
    window: VecDeque<Pending>,
    spare: Vec<Pending>,
    nstep: NStep,
    episode: u64,
    step: u32,
    counts: DualGoalCounts,
    id: BufferId,
}

impl DualGoal {
    /// Empty buffers with one-step targets (γ = 0.99).
    pub fn new(cfg: DualGoalConfig) -> Result<Self, ReplayError> {
        cfg.validate()?;
        let per = match cfg.success_sampling {
            SuccessSampling::Prioritized(p) => Some(PerIndex::new(cfg.success_capacity, p)?),
            SuccessSampling::Uniform => None,
        };
        let window = match cfg.window {
            // A window of any size is valid; only a small one is reserved up front.
            Window::Steps(a) => VecDeque::with_capacity(a.min(1024)),
            Window::Episode => VecDeque::new(),
        };
        Ok(Self {
            success: Storage::new(cfg.success_config())?,
            failure: Storage::new(cfg.failure_config())?,
            per,
            window,
            spare: Vec::new(),
            nstep: NStep::default(),
            episode: 0,
            step: 0,
            counts: DualGoalCounts::default(),
            cfg,
            id: BufferId::fresh(),
        })
    }

    /// Uses `nstep` for the targets gathered into batches (on each side separately).
    pub fn with_n_step(mut self, nstep: NStep) -> Self {
        self.nstep = nstep;
        self
    }

    /// The configuration.
    pub fn config(&self) -> &DualGoalConfig {
        &self.cfg
    }

    /// The n-step rule in use.
    pub fn n_step(&self) -> &NStep {
        &self.nstep
    }

    /// The success side (M_success, D+).
    pub fn success(&self) -> &Storage {
        &self.success
    }

    /// The failure side (M_failure, D−).
    pub fn failure(&self) -> &Storage {
        &self.failure
    }

    /// Number of transitions waiting in the window.
    pub fn window_len(&self) -> usize {
        self.window.len()
    }

    /// Transition counts (conservation: pushed = in_window + to_success + to_failure).
    pub fn counts(&self) -> DualGoalCounts {
        self.counts
    }

    /// Number of sampleable transitions (both sides).
    pub fn len(&self) -> usize {
        self.success.len() + self.failure.len()
    }

    /// True when neither side holds a transition (the window may).
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// The success-side priority of `slot` (`None` without PER or for an empty slot).
    pub fn priority(&self, slot: usize) -> Option<f64> {
        let per = self.per.as_ref()?;
        (slot < self.success.len()).then(|| per.sum.get(slot).unwrap_or(0.0))
    }

    /// The current β of the success-side PER (`None` without PER).
    pub fn beta(&self) -> Option<f64> {
        self.per.as_ref().map(|p| p.cfg.beta_at(p.steps))
    }

    /// The β of the next sample's IS weights (`None` without PER): the same value as
    /// [`beta`](Self::beta), under the name and signature every buffer type shares
    /// ([`Prioritized::weight_beta`](crate::Prioritized::weight_beta)).
    pub fn weight_beta(&self) -> Option<f64> {
        self.beta()
    }

    /// Number of success-side PER samples so far, the β schedule's clock (`None`
    /// without PER).
    pub fn beta_step(&self) -> Option<u64> {
        self.per.as_ref().map(|p| p.steps)
    }

    /// Sets the β schedule's clock of the success-side PER (no effect without PER).
    pub fn set_beta_step(&mut self, step: u64) {
        if let Some(p) = &mut self.per {
            p.steps = step;
        }
    }

    /// The smallest positive success-side priority (`None` without PER, or if no
    /// stored success priority is positive).
    pub fn min_priority(&self) -> Option<f64> {
        self.per.as_ref()?.min_priority()
    }

    /// Adds a step of the current episode to the window (moving the window's oldest
    /// step to the success side when the window is full).
    pub fn push(&mut self, t: &Transition<'_>) -> Result<(), ReplayError> {
        t.validate(&self.success_config())?;
        let (ep, st) = (self.episode, self.step);
        if t.terminated || t.truncated {
            // Later steps belong to a new episode even before `end_episode` is called.
            self.episode += 1;
            self.step = 0;
        } else {
            self.step = self.step.saturating_add(1);
        }
        self.counts.pushed += 1;
        if let Window::Steps(a) = self.cfg.window {
            if a == 0 {
                self.move_to_success(t, ep, st);
                return Ok(());
            }
            if self.window.len() >= a {
                self.flush_one(true);
            }
        }
        let mut p = self.spare.pop().unwrap_or_else(|| Pending {
            data: Vec::with_capacity(2 * self.cfg.obs_dim + self.cfg.act_dim),
            reward: 0.0,
            terminated: false,
            truncated: false,
            episode: 0,
            step: 0,
        });
        p.data.clear();
        p.data.extend_from_slice(t.obs);
        p.data.extend_from_slice(t.action);
        p.data.extend_from_slice(t.next_obs);
        p.reward = t.reward;
        p.terminated = t.terminated;
        p.truncated = t.truncated;
        p.episode = ep;
        p.step = st;
        self.window.push_back(p);
        self.counts.in_window += 1;
        Ok(())
    }

    fn success_config(&self) -> ReplayConfig {
        self.cfg.success_config()
    }

    fn move_to_success(&mut self, t: &Transition<'_>, ep: u64, st: u32) {
        let slot = self.success.write(t, ep, st);
        if let Some(per) = &mut self.per {
            per.on_push(slot);
        }
        self.counts.to_success += 1;
    }

    /// Moves the oldest window entry to the success (`true`) or failure side.
    fn flush_one(&mut self, success: bool) {
        let Some(p) = self.window.pop_front() else {
            return;
        };
        let (od, ad) = (self.cfg.obs_dim, self.cfg.act_dim);
        let t = Transition {
            obs: &p.data[..od],
            action: &p.data[od..od + ad],
            next_obs: &p.data[od + ad..],
            reward: p.reward,
            terminated: p.terminated,
            truncated: p.truncated,
        };
        self.counts.in_window -= 1;
        if success {
            self.move_to_success(&t, p.episode, p.step);
        } else {
            self.failure.write(&t, p.episode, p.step);
            self.counts.to_failure += 1;
        }
        self.spare.push(p);
    }

    /// Ends the current episode: the window goes to the success side if `success`,
    /// else to the failure side. The next push starts a new episode. (Terminated or
    /// truncated steps already start a new episode id, but the window is only flushed
    /// here, because only the caller knows the outcome.)
    pub fn end_episode(&mut self, success: bool) {
        while !self.window.is_empty() {
            self.flush_one(success);
        }
        if self.step > 0 {
            self.episode += 1;
            self.step = 0;
        }
    }

    /// Fills every row of `batch`: rows `0..m − n_failure` from the success side, the rest
    /// from the failure side, with n_failure = round(β·m) when both sides hold data.
    /// Success rows carry PER weights (or 1.0); failure rows have weight 1.0.
    pub fn sample_into<R: Rng + ?Sized>(
        &mut self,
        batch: &mut Batch,
        rng: &mut R,
    ) -> Result<(), ReplayError> {
        batch.source = SampledFrom(0);
        self.nstep.validate()?;
        self.success.check_batch(batch)?;
        let m = batch.len();
        if m == 0 {
            self.id.stamp(batch);
            return Ok(());
        }
        let n_fail = match (self.success.is_empty(), self.failure.is_empty()) {
            (true, true) => return Err(ReplayError::Empty),
            (true, false) => m,
            (false, true) => 0,
            (false, false) => self.cfg.failure_rows(m),
        };
        let n_succ = m - n_fail;
        if n_succ > 0 {
            match &mut self.per {
                Some(per) => per.sample_rows(
                    &self.success,
                    &self.nstep,
                    batch,
                    0,
                    n_succ,
                    Part::Success,
                    rng,
                )?,
                None => sample_uniform_rows(
                    &self.success,
                    &self.nstep,
                    batch,
                    0,
                    n_succ,
                    true,
                    Part::Success,
                    rng,
                )?,
            }
        }
        sample_uniform_rows(
            &self.failure,
            &self.nstep,
            batch,
            n_succ,
            m,
            true,
            Part::Failure,
            rng,
        )?;
        self.id.stamp(batch);
        Ok(())
    }

    /// Updates the success-side priorities of the success rows from their TD errors
    /// (one per batch row; failure rows are skipped, stale rows ignored). Returns the
    /// number applied; 0 when the success side is uniform.
    ///
    /// The same errors as [`Prioritized::update_priorities`](crate::Prioritized::update_priorities),
    /// also when the success side is uniform and no priority is kept: a batch this
    /// buffer did not sample, a wrong length, or a non-finite δ in any row (failure rows
    /// included) is an error, and nothing is applied.
    pub fn update_priorities(
        &mut self,
        batch: &Batch,
        td_errors: &[f32],
    ) -> Result<usize, ReplayError> {
        self.id.check(batch)?;
        if let Some(per) = &mut self.per {
            return update_from_batch(per, &self.success, batch, td_errors, Part::Success);
        }
        if td_errors.len() != batch.len() {
            return Err(ReplayError::Length {
                field: "td_errors",
                expected: batch.len(),
                got: td_errors.len(),
            });
        }
        match td_errors.iter().position(|td| !td.is_finite()) {
            Some(index) => Err(ReplayError::NonFiniteTdError {
                at: "batch row",
                index,
                value: td_errors[index],
            }),
            None => Ok(0),
        }
    }

    /// A compact binary dump (with checksum) for exact resume, window included.
    pub fn to_bytes(&self) -> Vec<u8> {
        let mut w = Writer::new(KIND_DUAL);
        let c = &self.cfg;
        match c.window {
            Window::Steps(a) => {
                w.u8(0);
                w.usize(a);
            }
            Window::Episode => {
                w.u8(1);
                w.usize(0);
            }
        }
        w.f64(c.failure_ratio);
        codec::write_nstep(&mut w, &self.nstep);
        w.u64(self.episode);
        w.u32(self.step);
        w.u64(self.counts.pushed);
        w.u64(self.counts.to_success);
        w.u64(self.counts.to_failure);
        codec::write_storage(&mut w, &self.success);
        codec::write_storage(&mut w, &self.failure);
        match &self.per {
            Some(per) => {
                w.u8(1);
                per.write(&mut w, self.success.len());
            }
            None => w.u8(0),
        }
        w.usize(self.window.len());
        for p in &self.window {
            w.f32s(&p.data);
            w.f32(p.reward);
            w.bool(p.terminated);
            w.bool(p.truncated);
            w.u64(p.episode);
            w.u32(p.step);
        }
        w.finish()
    }

    /// Restores a buffer from [`to_bytes`](Self::to_bytes); corrupt input is an error.
    pub fn from_bytes(bytes: &[u8]) -> Result<Self, ReplayError> {
        let corrupt = |m: String| ReplayError::Corrupt(m);
        let mut r = Reader::new(bytes, KIND_DUAL)?;
        let tag = r.u8()?;
        let a = r.usize()?;
        let window = match tag {
            0 => Window::Steps(a),
            1 => Window::Episode,
            t => return Err(corrupt(format!("bad window tag {t}"))),
        };
        let failure_ratio = r.f64()?;
        let nstep = codec::read_nstep(&mut r)?;
        let episode = r.u64()?;
        let step = r.u32()?;
        let pushed = r.u64()?;
        let to_success = r.u64()?;
        let to_failure = r.u64()?;
        let success = codec::read_storage(&mut r)?;
        let failure = codec::read_storage(&mut r)?;
        let (sc, fc) = (*success.config(), *failure.config());
        if (sc.obs_dim, sc.act_dim) != (fc.obs_dim, fc.act_dim) {
            return Err(corrupt(
                "success and failure sides have different dims".into(),
            ));
        }
        let per = match r.u8()? {
            0 => None,
            1 => Some(PerIndex::read(&mut r, &success)?),
            t => return Err(corrupt(format!("bad PER tag {t}"))),
        };
        let cfg = DualGoalConfig {
            success_capacity: sc.capacity,
            failure_capacity: fc.capacity,
            obs_dim: sc.obs_dim,
            act_dim: sc.act_dim,
            window,
            failure_ratio,
            success_sampling: match &per {
                Some(p) => SuccessSampling::Prioritized(p.cfg),
                None => SuccessSampling::Uniform,
            },
        };
        cfg.validate()
            .map_err(|e| corrupt(format!("config: {e}")))?;
        let n = r.usize()?;
        let width = 2 * sc.obs_dim + sc.act_dim;
        r.ensure(n, width * 4 + 4 + 2 + 8 + 4)?;
        if let Window::Steps(a) = window
            && n > a
        {
            return Err(corrupt(format!("window holds {n} > alpha = {a}")));
        }
        let mut q = VecDeque::with_capacity(n);
        for _ in 0..n {
            let mut data = vec![0.0; width];
            r.f32s_into(&mut data, "window")?;
            let reward = r.f32()?;
            if !reward.is_finite() {
                return Err(corrupt("non-finite window reward".into()));
            }
            q.push_back(Pending {
                data,
                reward,
                terminated: r.bool()?,
                truncated: r.bool()?,
                episode: r.u64()?,
                step: r.u32()?,
            });
        }
        r.done()?;
        let counts = DualGoalCounts {
            pushed,
            in_window: n as u64,
            to_success,
            to_failure,
        };
        if to_success
            .checked_add(to_failure)
            .and_then(|x| x.checked_add(n as u64))
            != Some(pushed)
            || to_success != success.pushed()
            || to_failure != failure.pushed()
        {
            return Err(corrupt("transition counts do not add up".into()));
        }
        Ok(Self {
            cfg,
            success,
            failure,
            per,
            window: q,
            spare: Vec::new(),
            nstep,
            episode,
            step,
            counts,
            id: BufferId::fresh(),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    /// Pushes an episode of `len` steps whose rewards are unique ids starting at `id0`.
    fn episode(b: &mut DualGoal, id0: u32, len: u32, success: bool) {
        for t in 0..len {
            let o = [t as f32];
            b.push(&Transition {
                obs: &o,
                action: &[0.0],
                reward: (id0 + t) as f32,
                next_obs: &o,
                terminated: t + 1 == len && !success,
                truncated: false,
            })
            .unwrap();
        }
        b.end_episode(success);
    }

    fn rewards(s: &Storage) -> Vec<u32> {
        (0..s.len())
            .map(|i| s.get(i).unwrap().transition.reward as u32)
            .collect()
    }

    #[test]
    fn itd3_window_moves_oldest_then_flushes_by_outcome() {
        let mut b = DualGoal::new(DualGoalConfig::itd3(100, 1, 1)).unwrap();
        episode(&mut b, 0, 25, false);
        // 25 steps, α = 10: steps 0..15 moved to success as the window filled, 15..25 fail.
        assert_eq!(rewards(b.success()), (0..15).collect::<Vec<_>>());
        assert_eq!(rewards(b.failure()), (15..25).collect::<Vec<_>>());
        episode(&mut b, 100, 5, true);
        assert_eq!(rewards(b.success()).len(), 20);
        assert_eq!(b.window_len(), 0);
        // Short failed episode: everything stays in the window and goes to failure.
        episode(&mut b, 200, 4, false);
        assert_eq!(rewards(b.failure())[10..], [200, 201, 202, 203]);
        let c = b.counts();
        assert_eq!(
            (c.pushed, c.to_success, c.to_failure, c.in_window),
            (34, 20, 14, 0)
        );
    }

    #[test]
    fn window_zero_sends_everything_to_success() {
        let mut cfg = DualGoalConfig::itd3(100, 1, 1);
        cfg.window = Window::Steps(0);
        let mut b = DualGoal::new(cfg).unwrap();
        episode(&mut b, 0, 7, false);
        assert_eq!(b.success().len(), 7);
        assert!(b.failure().is_empty());
    }

    #[test]
    fn gdrb_routes_whole_episodes() {
        let mut b = DualGoal::new(DualGoalConfig::gdrb(100, 1, 1)).unwrap();
        episode(&mut b, 0, 30, true);
        episode(&mut b, 30, 12, false);
        assert_eq!(rewards(b.success()), (0..30).collect::<Vec<_>>());
        assert_eq!(rewards(b.failure()), (30..42).collect::<Vec<_>>());
    }

    /// Regression: capacity 1 on both sides.
    #[test]
    fn capacity_one() {
        let mut b = DualGoal::new(DualGoalConfig {
            success_capacity: 1,
            failure_capacity: 1,
            ..DualGoalConfig::itd3(1, 1, 1)
        })
        .unwrap();
        episode(&mut b, 0, 15, false);
        episode(&mut b, 100, 15, true);
        assert_eq!(rewards(b.success()), [114]);
        assert_eq!(rewards(b.failure()), [14]);
        let mut batch = Batch::new(20, 1, 1);
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        b.sample_into(&mut batch, &mut rng).unwrap();
        assert_eq!(
            batch
                .parts()
                .iter()
                .filter(|&&p| p == Part::Failure)
                .count(),
            1
        );
        assert!(batch.indices().iter().all(|&i| i == 0));
        assert_eq!(b.update_priorities(&batch, &[1.0; 20]).unwrap(), 19);
    }

    #[test]
    fn empty_side_falls_back() {
        let mut rng = ChaCha8Rng::seed_from_u64(0);
        let mut batch = Batch::new(10, 1, 1);
        let mut b = DualGoal::new(DualGoalConfig::gdrb(100, 1, 1)).unwrap();
        assert_eq!(b.sample_into(&mut batch, &mut rng), Err(ReplayError::Empty));
        episode(&mut b, 0, 5, false);
        b.sample_into(&mut batch, &mut rng).unwrap();
        assert!(batch.parts().iter().all(|&p| p == Part::Failure));
        let mut b = DualGoal::new(DualGoalConfig::itd3(100, 1, 1)).unwrap();
        episode(&mut b, 0, 5, true);
        b.sample_into(&mut batch, &mut rng).unwrap();
        assert!(batch.parts().iter().all(|&p| p == Part::Success));
        assert_eq!(b.update_priorities(&batch, &[1.0; 10]).unwrap(), 10);
    }

    #[test]
    fn episode_boundaries_are_kept_for_n_step() {
        let mut b = DualGoal::new(DualGoalConfig::itd3(100, 1, 1))
            .unwrap()
            .with_n_step(NStep::new(5, 1.0).unwrap());
        episode(&mut b, 0, 12, false); // success side: ids 0, 1; failure: 2..12
        episode(&mut b, 100, 3, true); // success side: 100, 101, 102
        let s = b.success();
        let t = b.n_step().target(s, 0).unwrap();
        assert_eq!(
            (t.n, t.reward, t.terminated),
            (2, 1.0, false),
            "stops at the moved part's end"
        );
        let t = b.n_step().target(s, 2).unwrap();
        assert_eq!((t.n, t.reward), (3, 303.0));
        let f = b.failure();
        let t = b.n_step().target(f, 6).unwrap(); // ids 8..12, the last one terminal
        assert_eq!(
            (t.n, t.reward, t.terminated, t.discount),
            (4, 8.0 + 9.0 + 10.0 + 11.0, true, 0.0)
        );
    }

    #[test]
    fn bad_config_and_input() {
        let mut c = DualGoalConfig::itd3(10, 1, 1);
        c.failure_ratio = 1.5;
        assert!(DualGoal::new(c).is_err());
        c.failure_ratio = f64::NAN;
        assert!(DualGoal::new(c).is_err());
        let mut c = DualGoalConfig::gdrb(10, 1, 1);
        c.failure_capacity = 0;
        assert!(DualGoal::new(c).is_err());
        let mut b = DualGoal::new(DualGoalConfig::gdrb(10, 1, 1)).unwrap();
        let bad = Transition {
            obs: &[f32::NAN],
            action: &[0.0],
            reward: 0.0,
            next_obs: &[0.0],
            terminated: false,
            truncated: false,
        };
        assert!(b.push(&bad).is_err());
        assert_eq!(b.counts().pushed, 0);
    }

    #[test]
    fn roundtrip_with_window() {
        let mut b = DualGoal::new(DualGoalConfig::itd3(50, 1, 1)).unwrap();
        episode(&mut b, 0, 20, true);
        episode(&mut b, 20, 20, false);
        for t in 0..6 {
            let o = [t as f32];
            b.push(&Transition {
                obs: &o,
                action: &[1.0],
                reward: 0.5,
                next_obs: &o,
                terminated: false,
                truncated: false,
            })
            .unwrap();
        }
        let bytes = b.to_bytes();
        let mut c = DualGoal::from_bytes(&bytes).unwrap();
        assert_eq!(b.counts(), c.counts());
        assert_eq!(b.success(), c.success());
        let (mut r1, mut r2) = (ChaCha8Rng::seed_from_u64(1), ChaCha8Rng::seed_from_u64(1));
        let (mut b1, mut b2) = (Batch::new(8, 1, 1), Batch::new(8, 1, 1));
        b.sample_into(&mut b1, &mut r1).unwrap();
        c.sample_into(&mut b2, &mut r2).unwrap();
        assert_eq!(b1, b2);
        b.end_episode(false);
        c.end_episode(false);
        assert_eq!(b.failure(), c.failure());
        let mut bad = bytes.clone();
        bad[20] ^= 4;
        assert!(DualGoal::from_bytes(&bad).is_err());
        assert!(DualGoal::from_bytes(&bytes[..bytes.len() - 9]).is_err());
    }
}
