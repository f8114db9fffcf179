//! Row-major ring storage and the caller-allocated [`Batch`].

// Unsafe code here: cache-line-aligned records in huge pages (raw allocation, byte views).
#![allow(unsafe_code)]

use std::sync::atomic::{AtomicU64, Ordering};

use serde::{Deserialize, Serialize};

use crate::error::{ReplayError, config_err};
use crate::nstep::NStep;

/// Sizes of a buffer: how many transitions it keeps, and the observation and action
/// lengths. Discrete actions are stored as one `f32` (`act_dim = 1`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub struct ReplayConfig {
    /// Maximum number of transitions; the oldest is overwritten when full. At least 1.
    pub capacity: usize,
    /// Observation length. At least 1.
    pub obs_dim: usize,
    /// Action length (1 for a discrete action index). At least 1.
    pub act_dim: usize,
}

impl ReplayConfig {
    /// A config with these sizes.
    pub const fn new(capacity: usize, obs_dim: usize, act_dim: usize) -> Self {
        Self {
            capacity,
            obs_dim,
            act_dim,
        }
    }

    /// Checks that every size is at least 1 and that the arrays fit in memory indices.
    pub fn validate(&self) -> Result<(), ReplayError> {
        if self.capacity == 0 {
            return Err(config_err("capacity", &0, "must be at least 1"));
        }
        if self.obs_dim == 0 {
            return Err(config_err("obs_dim", &0, "must be at least 1"));
        }
        if self.act_dim == 0 {
            return Err(config_err("act_dim", &0, "must be at least 1"));
        }
        let too_big = |d: usize| {
            self.capacity
                .checked_mul(d)
                .is_none_or(|x| x > (isize::MAX as usize) / 8)
        };
        if too_big(self.obs_dim) || too_big(self.act_dim) {
            return Err(config_err(
                "capacity",
                &self.capacity,
                "capacity * dim overflows",
            ));
        }
        Ok(())
    }
}

/// One environment step, borrowed from the caller: `(s, a, r, s', terminated, truncated)`
/// with gymnasium semantics. `next_obs` is the observation returned by the step (on a
/// truncation, the final observation before any reset).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Transition<'a> {
    /// Observation s_t.
    pub obs: &'a [f32],
    /// Action a_t (a discrete action as one value).
    pub action: &'a [f32],
    /// Reward r_t.
    pub reward: f32,
    /// Observation s_{t+1}.
    pub next_obs: &'a [f32],
    /// The episode ended in a terminal state: no bootstrap from `next_obs`.
    pub terminated: bool,
    /// The episode was cut (time limit): bootstrap from `next_obs`.
    pub truncated: bool,
}

impl<'a> Transition<'a> {
    /// A transition from the values of one environment step, in gymnasium's order:
    /// `(s, a, r, s', terminated, truncated)`.
    ///
    /// ```
    /// use kestrel_replay::Transition;
    /// let (s, a, s2) = ([0.0f32, 1.0], [0.5f32], [0.1f32, 0.9]);
    /// let t = Transition::new(&s, &a, -1.0, &s2, false, false);
    /// assert_eq!(t.next_obs, &s2);
    /// ```
    pub const fn new(
        obs: &'a [f32],
        action: &'a [f32],
        reward: f32,
        next_obs: &'a [f32],
        terminated: bool,
        truncated: bool,
    ) -> Self {
        Self {
            obs,
            action,
            reward,
            next_obs,
            terminated,
            truncated,
        }
    }

    /// Checks lengths and finiteness against a config.
    pub fn validate(&self, cfg: &ReplayConfig) -> Result<(), ReplayError> {
        check_slice("obs", self.obs, cfg.obs_dim)?;
        check_slice("action", self.action, cfg.act_dim)?;
        check_slice("next_obs", self.next_obs, cfg.obs_dim)?;
        if !self.reward.is_finite() {
            return Err(ReplayError::NonFinite {
                field: "reward",
                index: 0,
                value: self.reward,
            });
        }
        Ok(())
    }
}

fn check_slice(field: &'static str, s: &[f32], dim: usize) -> Result<(), ReplayError> {
    if s.len() != dim {
        return Err(ReplayError::Length {
            field,
            expected: dim,
            got: s.len(),
        });
    }
    // Branch-free finiteness test: x * 0 is ±0 for finite x and NaN for NaN or ±inf, so
    // the sum is nonzero exactly when some element is not finite. Then we scan for it.
    let sum: f32 = s.iter().map(|x| x * 0.0).sum();
    if sum != 0.0
        && let Some((index, &value)) = s.iter().enumerate().find(|(_, x)| !x.is_finite())
    {
        return Err(ReplayError::NonFinite {
            field,
            index,
            value,
        });
    }
    Ok(())
}

/// A cache prefetch hint for the line holding `p`, into L1 (`prefetcht0`).
#[inline]
pub(crate) fn prefetch_line(p: *const u8) {
    prefetch::<false>(p);
}

/// A cache prefetch hint for the line holding `p`, into L2 (`prefetcht2`).
#[inline]
pub(crate) fn prefetch_line_l2(p: *const u8) {
    prefetch::<true>(p);
}

#[inline]
fn prefetch<const L2: bool>(p: *const u8) {
    #[cfg(target_arch = "x86_64")]
    // SAFETY: a prefetch is only a hint: it never faults and has no effect on program
    // semantics, whatever the address. SSE is part of the x86_64 baseline.
    unsafe {
        use std::arch::x86_64::{_MM_HINT_T0, _MM_HINT_T2, _mm_prefetch};
        if L2 {
            _mm_prefetch::<_MM_HINT_T2>(p.cast());
        } else {
            _mm_prefetch::<_MM_HINT_T0>(p.cast());
        }
    }
    #[cfg(not(target_arch = "x86_64"))]
    let _ = p;
}

/// Prefetches every cache line of a slice.
#[inline]
fn prefetch_slice(col: &[f32]) {
    for line in col.chunks(16) {
        prefetch_line(line.as_ptr().cast());
    }
    if let Some(last) = col.last() {
        prefetch_line(std::ptr::from_ref(last).cast());
    }
}

/// `vec![v; n]`, with an error instead of an abort when it cannot be allocated.
fn filled<T: Clone>(n: usize, v: T) -> Result<Vec<T>, ReplayError> {
    let mut out = Vec::new();
    out.try_reserve_exact(n)
        .map_err(|_| config_err("batch size", &n, "cannot allocate a batch this large"))?;
    out.resize(n, v);
    Ok(out)
}

fn reserve<T>(n: usize) -> Result<Vec<T>, ReplayError> {
    let mut v = Vec::new();
    v.try_reserve_exact(n)
        .map_err(|_| config_err("capacity", &n, "cannot allocate a buffer this large"))?;
    advise_huge_pages(&v);
    Ok(v)
}

/// Asks the kernel to back the reserved (not yet touched) capacity of `v` with
/// transparent huge pages, where the system allows it (`madvise` mode, the common
/// default). Only the 2 MiB-aligned part is advised, so small vectors are left alone.
///
/// Random rows of a 10^6 buffer are spread over ~80 000 pages of 4 KiB, far beyond the
/// TLB, so every sampled row also costs a page walk (a nested one under a hypervisor);
/// with 2 MiB pages the whole buffer needs ~160 entries. A hint only: if the kernel
/// refuses, or on other systems, nothing changes.
pub(crate) fn advise_huge_pages<T>(v: &Vec<T>) {
    #[cfg(all(target_os = "linux", target_arch = "x86_64"))]
    {
        const HUGE: usize = 1 << 21;
        const SYS_MADVISE: usize = 28;
        const MADV_HUGEPAGE: usize = 14;
        let start = v.as_ptr() as usize;
        let end = start.saturating_add(v.capacity().saturating_mul(size_of::<T>()));
        let (a, b) = (start.next_multiple_of(HUGE), end & !(HUGE - 1));
        if b > a {
            // SAFETY: `madvise(MADV_HUGEPAGE)` on whole pages inside this vector's own
            // allocation changes only how the kernel backs them, never their contents or
            // validity; its result (0 or an error such as EINVAL when THP is disabled)
            // is ignored. Per the x86_64 Linux syscall ABI only rax, rcx and r11 are
            // clobbered, and the kernel uses its own stack.
            unsafe {
                std::arch::asm!(
                    "syscall",
                    inlateout("rax") SYS_MADVISE => _,
                    in("rdi") a,
                    in("rsi") b - a,
                    in("rdx") MADV_HUGEPAGE,
                    lateout("rcx") _,
                    lateout("r11") _,
                    options(nostack),
                );
            }
        }
    }
    #[cfg(not(all(target_os = "linux", target_arch = "x86_64")))]
    let _ = v;
}

/// A stored transition with its bookkeeping, as returned by [`Storage::get`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Stored<'a> {
    /// The transition's data.
    pub transition: Transition<'a>,
    /// Episode id (increasing; assigned by the buffer).
    pub episode: u64,
    /// Step index inside its episode, from 0.
    pub step: u32,
    /// Generation stamp: the buffer's push counter when this slot was written.
    pub stamp: u64,
}

/// Bookkeeping of one slot: reward, flags, episode id, step and generation stamp in one
/// 32-byte record (two per cache line). It lives beside the row-major data rather than
/// inside it, so that n-step windows, which walk consecutive slots, read 16 slots' meta
/// from 8 lines instead of touching one data line per step.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
#[repr(C, align(32))]
pub(crate) struct Meta {
    pub(crate) stamp: u64,
    pub(crate) episode: u64,
    pub(crate) reward: f32,
    pub(crate) step: u32,
    pub(crate) terminated: bool,
    pub(crate) truncated: bool,
}

/// Floats per cache line.
const LINE: usize = 16;

/// One cache line of record data.
#[derive(Debug, Clone, Copy, PartialEq)]
#[repr(C, align(64))]
struct Line([f32; LINE]);

/// Floats of hot bookkeeping at the end of every record: reward, the two flags, and the
/// generation stamp as two 32-bit halves (bit patterns, never used as numbers).
const HOT: usize = 4;

/// Floats per stored record: `obs | action | next_obs | hot`, padded to whole cache lines
/// when the padding costs at most 1/8 of the record (obs 36, act 4: 80 floats, exactly 5
/// lines), so that a record starts on a line and touches no more lines than it must.
fn record_stride(cfg: &ReplayConfig) -> usize {
    let raw = 2 * cfg.obs_dim + cfg.act_dim + HOT;
    let padded = raw.div_ceil(LINE) * LINE;
    if (padded - raw) * 8 <= raw {
        padded
    } else {
        raw
    }
}

/// Fixed-capacity ring of transitions, stored row-major.
///
/// Slot `s` keeps `obs | action | next_obs | reward, flags, stamp` contiguously (one
/// record, padded to whole cache lines when that is cheap), so a one-step sample is a
/// few adjacent cache lines in one page and nothing else. Every slot also keeps its full
/// bookkeeping (reward, flags, episode id, step in the episode and generation stamp, the
/// global push counter) in a separate, compact meta array, which n-step windows walk.
/// Two slots are consecutive steps of one stream exactly when
/// their stamps differ by one and their episode ids agree, which is how n-step targets
/// avoid crossing episode boundaries and the write head.
#[derive(Debug, Clone, PartialEq)]
pub struct Storage {
    cfg: ReplayConfig,
    /// Floats per record.
    stride: usize,
    /// Record data; grows (within its reservation) as slots are first written. Floats
    /// past the written records, and the padding inside records, are zero.
    data: Vec<Line>,
    pub(crate) meta: Vec<Meta>,
    pub(crate) len: usize,
    pub(crate) head: usize,
    pub(crate) next_stamp: u64,
    pub(crate) cur_episode: u64,
    pub(crate) cur_step: u32,
}

impl Storage {
    /// Empty storage for `cfg`. The record array and the meta array reserve their full
    /// capacity here, once; pages are touched only as rows are written, and a
    /// reservation the system refuses is an error rather than an abort.
    pub fn new(cfg: ReplayConfig) -> Result<Self, ReplayError> {
        cfg.validate()?;
        let c = cfg.capacity;
        let stride = record_stride(&cfg);
        let lines = c
            .checked_mul(stride)
            .ok_or_else(|| config_err("capacity", &c, "capacity * record overflows"))?
            .div_ceil(LINE);
        Ok(Self {
            cfg,
            stride,
            data: reserve(lines)?,
            meta: reserve(c)?,
            len: 0,
            head: 0,
            next_stamp: 0,
            cur_episode: 0,
            cur_step: 0,
        })
    }

    /// All record floats.
    #[inline]
    fn floats(&self) -> &[f32] {
        // SAFETY: `Line` is `repr(C)` around `[f32; 16]` with size 64 = 16 * 4 and no
        // padding, so `data.len()` lines are exactly `16 * data.len()` initialized,
        // contiguous `f32`s, borrowed for the lifetime of `&self`.
        unsafe { std::slice::from_raw_parts(self.data.as_ptr().cast(), self.data.len() * LINE) }
    }

    /// All record floats, mutably.
    #[inline]
    fn floats_mut(&mut self) -> &mut [f32] {
        // SAFETY: as in `floats`, with the unique borrow of `self.data`.
        unsafe {
            std::slice::from_raw_parts_mut(self.data.as_mut_ptr().cast(), self.data.len() * LINE)
        }
    }

    /// The record of `slot`: `obs | action | next_obs` (without padding).
    #[inline]
    pub(crate) fn record(&self, slot: usize) -> &[f32] {
        let o = slot * self.stride;
        &self.floats()[o..o + 2 * self.cfg.obs_dim + self.cfg.act_dim]
    }

    #[inline]
    pub(crate) fn record_mut(&mut self, slot: usize) -> &mut [f32] {
        let o = slot * self.stride;
        let n = 2 * self.cfg.obs_dim + self.cfg.act_dim;
        &mut self.floats_mut()[o..o + n]
    }

    /// The observation of `slot`.
    #[inline]
    pub(crate) fn obs_of(&self, slot: usize) -> &[f32] {
        &self.record(slot)[..self.cfg.obs_dim]
    }

    /// The action of `slot`.
    #[inline]
    pub(crate) fn action_of(&self, slot: usize) -> &[f32] {
        let od = self.cfg.obs_dim;
        &self.record(slot)[od..od + self.cfg.act_dim]
    }

    /// The next observation of `slot`.
    #[inline]
    pub(crate) fn next_obs_of(&self, slot: usize) -> &[f32] {
        &self.record(slot)[self.cfg.obs_dim + self.cfg.act_dim..]
    }

    /// Sets the three arrays of `slot` (which must be written already or be the next
    /// new slot) without touching its meta. For checkpoint loading.
    pub(crate) fn set_record(&mut self, slot: usize, obs: &[f32], action: &[f32], next: &[f32]) {
        self.grow_to(slot + 1);
        let (od, ad) = (self.cfg.obs_dim, self.cfg.act_dim);
        let r = self.record_mut(slot);
        r[..od].copy_from_slice(obs);
        r[od..od + ad].copy_from_slice(action);
        r[od + ad..].copy_from_slice(next);
    }

    /// Sets the meta of `slot` (which must exist in both arrays) and its hot copy in the
    /// record.
    #[inline]
    pub(crate) fn put_meta(&mut self, slot: usize, m: Meta) {
        self.meta[slot] = m;
        self.write_hot(slot);
    }

    /// Where the hot floats of `slot` start.
    #[inline]
    fn hot_offset(&self, slot: usize) -> usize {
        slot * self.stride + 2 * self.cfg.obs_dim + self.cfg.act_dim
    }

    /// Copies reward, flags and stamp of `meta[slot]` into the record's hot floats.
    #[inline]
    fn write_hot(&mut self, slot: usize) {
        let m = self.meta[slot];
        let o = self.hot_offset(slot);
        let flags = u32::from(m.terminated) | (u32::from(m.truncated) << 1);
        let hot = [
            m.reward,
            f32::from_bits(flags),
            f32::from_bits(m.stamp as u32),
            f32::from_bits((m.stamp >> 32) as u32),
        ];
        self.floats_mut()[o..o + HOT].copy_from_slice(&hot);
    }

    /// Reward, terminated, truncated and stamp of `slot`, read from its record (the
    /// lines a sample fetches anyway), equal to those of `meta[slot]`.
    #[inline]
    fn read_hot(&self, slot: usize) -> (f32, bool, bool, u64) {
        let o = self.hot_offset(slot);
        let h = &self.floats()[o..o + HOT];
        let flags = h[1].to_bits();
        let stamp = u64::from(h[2].to_bits()) | (u64::from(h[3].to_bits()) << 32);
        (h[0], flags & 1 != 0, flags & 2 != 0, stamp)
    }

    /// Makes sure the records of slots `0..slots` exist (zero-filled lines).
    #[inline]
    pub(crate) fn grow_to(&mut self, slots: usize) {
        let lines = (slots * self.stride).div_ceil(LINE);
        if lines > self.data.len() {
            self.data.resize(lines, Line([0.0; LINE]));
        }
    }

    /// The sizes.
    pub fn config(&self) -> &ReplayConfig {
        &self.cfg
    }

    /// Number of stored transitions.
    pub fn len(&self) -> usize {
        self.len
    }

    /// True when nothing is stored.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// Maximum number of transitions.
    pub fn capacity(&self) -> usize {
        self.cfg.capacity
    }

    /// The slot the next push writes.
    pub fn head(&self) -> usize {
        self.head
    }

    /// Total number of pushes so far (the next generation stamp).
    pub fn pushed(&self) -> u64 {
        self.next_stamp
    }

    /// Appends a transition, overwriting the oldest when full, and returns its slot.
    /// Episode ids advance after a terminated or truncated step, or on
    /// [`end_episode`](Self::end_episode).
    pub fn push(&mut self, t: &Transition<'_>) -> Result<usize, ReplayError> {
        t.validate(&self.cfg)?;
        let (ep, st) = (self.cur_episode, self.cur_step);
        let slot = self.write(t, ep, st);
        if t.terminated || t.truncated {
            self.cur_episode += 1;
            self.cur_step = 0;
        } else {
            self.cur_step = self.cur_step.saturating_add(1);
        }
        Ok(slot)
    }

    /// Starts a new episode for the next push (no-op right after a terminal or
    /// truncated step). Use it when a stream is cut without either flag.
    pub fn end_episode(&mut self) {
        if self.cur_step > 0 {
            self.cur_episode += 1;
            self.cur_step = 0;
        }
    }

    /// Writes a validated transition with explicit episode bookkeeping.
    #[inline]
    pub(crate) fn write(&mut self, t: &Transition<'_>, episode: u64, step: u32) -> usize {
        let s = self.head;
        let meta = Meta {
            stamp: self.next_stamp,
            episode,
            reward: t.reward,
            step,
            terminated: t.terminated,
            truncated: t.truncated,
        };
        self.set_record(s, t.obs, t.action, t.next_obs);
        if s == self.meta.len() {
            // Still filling: the arrays grow inside their reserved capacity.
            self.meta.push(meta);
            self.write_hot(s);
        } else {
            self.put_meta(s, meta);
        }
        self.next_stamp += 1;
        self.head = if s + 1 == self.cfg.capacity { 0 } else { s + 1 };
        if self.len < self.cfg.capacity {
            self.len += 1;
        }
        s
    }

    /// The transition in `slot`, or `None` if the slot is empty or out of range.
    pub fn get(&self, slot: usize) -> Option<Stored<'_>> {
        if slot >= self.len {
            return None;
        }
        let m = &self.meta[slot];
        Some(Stored {
            transition: Transition {
                obs: self.obs_of(slot),
                action: self.action_of(slot),
                reward: m.reward,
                next_obs: self.next_obs_of(slot),
                terminated: m.terminated,
                truncated: m.truncated,
            },
            episode: m.episode,
            step: m.step,
            stamp: m.stamp,
        })
    }

    /// The generation stamp of `slot`, or `None` if the slot is empty.
    pub fn stamp(&self, slot: usize) -> Option<u64> {
        // From the record: a priority update follows a sample, which fetched it.
        (slot < self.len).then(|| self.read_hot(slot).3)
    }

    /// The slot holding the step after `slot` in the same episode, if it is stored and
    /// has not been overwritten (never crosses an episode boundary or the write head).
    #[inline]
    pub fn successor(&self, slot: usize) -> Option<usize> {
        if slot >= self.len {
            return None;
        }
        let n = if slot + 1 == self.cfg.capacity {
            0
        } else {
            slot + 1
        };
        if n >= self.len {
            return None;
        }
        let (a, b) = (&self.meta[slot], &self.meta[n]);
        (b.stamp == a.stamp.wrapping_add(1) && b.episode == a.episode).then_some(n)
    }

    /// Fills batch rows `start..end` from the slots already in `batch.indices`, with the
    /// n-step targets of `nstep`: [`prefetch_rows`](Self::prefetch_rows), then
    /// [`fill_rows`](Self::fill_rows). A caller with other work to do (the IS weights of
    /// a prioritized sample) can do it between the two, while the lines arrive.
    pub(crate) fn gather_rows(
        &self,
        batch: &mut Batch,
        start: usize,
        end: usize,
        nstep: &NStep,
        part: Part,
    ) {
        self.prefetch_rows(&batch.indices[start..end], nstep);
        self.fill_rows(batch, start, end, nstep, part);
    }

    /// Requests every line the rows of `slots` will read: the records, and for n-step
    /// targets the meta of the window (up to 4 more lines).
    pub(crate) fn prefetch_rows(&self, slots: &[usize], nstep: &NStep) {
        for &slot in slots {
            self.prefetch_row(slot, nstep);
        }
    }

    /// [`prefetch_rows`](Self::prefetch_rows) for one slot (`slot < len`).
    #[inline]
    pub(crate) fn prefetch_row(&self, slot: usize, nstep: &NStep) {
        self.prefetch_record(slot);
        if nstep.n_max == 1 {
            return;
        }
        if let Some(m) = self.meta.get(slot) {
            prefetch_line(std::ptr::from_ref(m).cast());
        }
        let meta_ahead = (nstep.n_max - 1).min(8);
        let mut k = 2;
        while k <= meta_ahead {
            let j = slot + k;
            if j < self.meta.len() {
                prefetch_line(std::ptr::from_ref(&self.meta[j]).cast());
            }
            k += 2;
        }
    }

    /// Fills batch rows `start..end` after [`prefetch_rows`](Self::prefetch_rows). For
    /// n-step targets, two more passes keep the misses overlapped: compute the targets
    /// (which fixes the bootstrap rows), prefetch the bootstrap observations where they
    /// differ, then copy.
    pub(crate) fn fill_rows(
        &self,
        batch: &mut Batch,
        start: usize,
        end: usize,
        nstep: &NStep,
        part: Part,
    ) {
        if nstep.n_max == 1 {
            self.fill_one_step(batch, start, end, nstep.gamma, part);
            return;
        }
        let (od, ad) = (self.cfg.obs_dim, self.cfg.act_dim);
        let data = self.floats();
        for row in start..end {
            let slot = batch.indices[row];
            let tg = nstep.target_unchecked(self, slot);
            batch.rewards[row] = tg.reward;
            batch.terminated[row] = if tg.terminated { 1.0 } else { 0.0 };
            batch.discounts[row] = tg.discount;
            batch.n_steps[row] = tg.n;
            batch.lasts[row] = tg.last;
            batch.stamps[row] = self.meta[slot].stamp;
            batch.parts[row] = part;
        }
        for (&slot, &last) in batch.indices[start..end]
            .iter()
            .zip(&batch.lasts[start..end])
        {
            if last != slot {
                let o = last * self.stride + od + ad;
                prefetch_slice(&data[o..o + od]);
            }
        }
        for row in start..end {
            self.copy_row(batch, row, batch.indices[row], batch.lasts[row]);
        }
    }

    /// Copies obs and action of `slot`, and the next observation of `last`, into `row`.
    #[inline]
    fn copy_row(&self, batch: &mut Batch, row: usize, slot: usize, last: usize) {
        let (od, ad) = (self.cfg.obs_dim, self.cfg.act_dim);
        let data = self.floats();
        let r = &data[slot * self.stride..][..od + ad];
        batch.obs[row * od..(row + 1) * od].copy_from_slice(&r[..od]);
        batch.actions[row * ad..(row + 1) * ad].copy_from_slice(&r[od..]);
        let n = last * self.stride + od + ad;
        batch.next_obs[row * od..(row + 1) * od].copy_from_slice(&data[n..n + od]);
    }

    /// [`fill_rows`](Self::fill_rows) for one-step targets, which need nothing but the
    /// records themselves. The target is [`NStep::target_unchecked`] with `n_max = 1`:
    /// reward r, n = 1, and discount γ, or 0 after a terminal.
    fn fill_one_step(&self, batch: &mut Batch, start: usize, end: usize, gamma: f32, part: Part) {
        for row in start..end {
            let slot = batch.indices[row];
            let (reward, terminated, _, stamp) = self.read_hot(slot);
            batch.rewards[row] = reward;
            batch.terminated[row] = if terminated { 1.0 } else { 0.0 };
            batch.discounts[row] = if terminated { 0.0 } else { gamma };
            batch.n_steps[row] = 1;
            batch.lasts[row] = slot;
            batch.stamps[row] = stamp;
            batch.parts[row] = part;
            self.copy_row(batch, row, slot, slot);
        }
    }

    /// Hints the CPU to fetch every line of the record of `slot` (`slot < len`). The hint
    /// is `prefetcht2`: on `uniform_sample64_1e6` it measured
    /// 3.2-3.4 µs against 3.7 µs with `prefetcht0`, 3.5 µs with `prefetcht1` and 7 µs
    /// with `prefetchnta`; a record is 5 lines from DRAM, and the lines in flight are
    /// bounded by L2's miss queue rather than L1's fill buffers.
    #[inline]
    pub(crate) fn prefetch_record(&self, slot: usize) {
        let o = slot * self.stride;
        let rec = 2 * self.cfg.obs_dim + self.cfg.act_dim + HOT;
        for line in self.floats()[o..o + rec].chunks(LINE) {
            prefetch_line_l2(line.as_ptr().cast());
        }
    }

    pub(crate) fn check_batch(&self, batch: &Batch) -> Result<(), ReplayError> {
        if batch.obs_dim != self.cfg.obs_dim || batch.act_dim != self.cfg.act_dim {
            return Err(ReplayError::BatchShape {
                batch_obs: batch.obs_dim,
                batch_act: batch.act_dim,
                obs: self.cfg.obs_dim,
                act: self.cfg.act_dim,
            });
        }
        Ok(())
    }
}

/// The identity of one buffer instance, stamped into every [`Batch`] it fills, so that a
/// priority update can refuse a batch it did not sample (a fresh one, or one from another
/// buffer whose slots and stamps agree by chance) with a single compare.
///
/// Ids come from a process-wide counter and are never 0 (the id of "never sampled"). A
/// clone, and a buffer restored from a dump, get a fresh id: they are other instances,
/// whose contents can diverge from the original's. Ids are not part of dumps, so a dump
/// depends only on the buffer's contents (two runs from one seed give equal bytes).
/// Equality ignores the id: two buffers are equal when their contents are.
#[derive(Debug)]
pub(crate) struct BufferId(u64);

impl BufferId {
    pub(crate) fn fresh() -> Self {
        static NEXT: AtomicU64 = AtomicU64::new(1);
        Self(NEXT.fetch_add(1, Ordering::Relaxed))
    }

    /// Marks `batch` as sampled from this buffer (after a successful fill).
    #[inline]
    pub(crate) fn stamp(&self, batch: &mut Batch) {
        batch.source = SampledFrom(self.0);
    }

    /// Errors unless `batch` was last filled, successfully, by this buffer.
    #[inline]
    pub(crate) fn check(&self, batch: &Batch) -> Result<(), ReplayError> {
        if batch.source.0 == self.0 {
            Ok(())
        } else if batch.source.0 == 0 {
            Err(ReplayError::UnsampledBatch)
        } else {
            Err(ReplayError::ForeignBatch)
        }
    }
}

impl Clone for BufferId {
    fn clone(&self) -> Self {
        Self::fresh()
    }
}

impl PartialEq for BufferId {
    fn eq(&self, _: &Self) -> bool {
        true
    }
}

/// The id of the buffer whose `sample_into` last filled a batch, 0 if none (or if that
/// sample failed). Equality ignores it: two batches are equal when their rows are.
#[derive(Debug, Clone, Copy, Default)]
pub(crate) struct SampledFrom(pub(crate) u64);

impl PartialEq for SampledFrom {
    fn eq(&self, _: &Self) -> bool {
        true
    }
}

/// Which buffer a batch row was drawn from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default, Serialize, Deserialize)]
pub enum Part {
    /// A single-buffer sampler ([`Uniform`](crate::Uniform), [`Prioritized`](crate::Prioritized)).
    #[default]
    Main,
    /// The success side of a [`DualGoal`](crate::DualGoal) (M_success, D+).
    Success,
    /// The failure side of a [`DualGoal`](crate::DualGoal) (M_failure, D−).
    Failure,
}

/// A minibatch, allocated once by the caller and refilled by every `sample_into`.
///
/// Rows are laid out row-major: `obs()[i * obs_dim..(i + 1) * obs_dim]` is row `i`.
/// With an n-step target, `rewards` holds Σ_{k<n} γ^k r_{t+k}, `next_obs` the
/// bootstrap observation s_{t+n}, and `discounts` γ^n·(1 − terminal), so the TD target is
/// `rewards[i] + discounts[i] * Q'(next_obs[i])` in every case.
#[derive(Debug, Clone, PartialEq)]
pub struct Batch {
    obs_dim: usize,
    act_dim: usize,
    size: usize,
    pub(crate) obs: Vec<f32>,
    pub(crate) actions: Vec<f32>,
    pub(crate) rewards: Vec<f32>,
    pub(crate) next_obs: Vec<f32>,
    pub(crate) terminated: Vec<f32>,
    pub(crate) discounts: Vec<f32>,
    pub(crate) weights: Vec<f32>,
    pub(crate) n_steps: Vec<u32>,
    pub(crate) indices: Vec<usize>,
    /// Per-row slot whose `next_obs` is the bootstrap observation.
    pub(crate) lasts: Vec<usize>,
    pub(crate) stamps: Vec<u64>,
    pub(crate) parts: Vec<Part>,
    /// Per-row scratch for batched tree searches.
    pub(crate) scratch: Vec<f64>,
    /// The buffer that filled these rows; see [`BufferId`].
    pub(crate) source: SampledFrom,
}

impl Batch {
    /// A batch of `size` rows for the given observation and action lengths. It names no
    /// sampled rows until a `sample_into` fills it: a priority update with it is an error
    /// ([`ReplayError::UnsampledBatch`]).
    ///
    /// # Panics
    /// If `size · obs_dim` or `size · act_dim` overflows, or the allocation fails; see
    /// [`try_new`](Self::try_new) for an error instead.
    pub fn new(size: usize, obs_dim: usize, act_dim: usize) -> Self {
        match Self::try_new(size, obs_dim, act_dim) {
            Ok(b) => b,
            Err(e) => panic!("Batch::new({size}, {obs_dim}, {act_dim}): {e}"),
        }
    }

    /// [`new`](Self::new), with an error if the sizes overflow or cannot be allocated.
    pub fn try_new(size: usize, obs_dim: usize, act_dim: usize) -> Result<Self, ReplayError> {
        let elems = |d: usize, name: &'static str| {
            size.checked_mul(d)
                .ok_or_else(|| config_err(name, &d, "batch size * dim overflows"))
        };
        let (no, na) = (elems(obs_dim, "obs_dim")?, elems(act_dim, "act_dim")?);
        Ok(Self {
            obs_dim,
            act_dim,
            size,
            obs: filled(no, 0.0)?,
            actions: filled(na, 0.0)?,
            rewards: filled(size, 0.0)?,
            next_obs: filled(no, 0.0)?,
            terminated: filled(size, 0.0)?,
            discounts: filled(size, 0.0)?,
            weights: filled(size, 1.0)?,
            n_steps: filled(size, 0)?,
            indices: filled(size, 0)?,
            lasts: filled(size, 0)?,
            stamps: filled(size, 0)?,
            parts: filled(size, Part::Main)?,
            scratch: filled(size, 0.0)?,
            source: SampledFrom(0),
        })
    }

    /// A batch of `size` rows shaped for buffers built from `cfg`.
    pub fn for_config(cfg: &ReplayConfig, size: usize) -> Self {
        Self::new(size, cfg.obs_dim, cfg.act_dim)
    }

    /// Number of rows.
    pub fn len(&self) -> usize {
        self.size
    }

    /// True for a zero-row batch.
    pub fn is_empty(&self) -> bool {
        self.size == 0
    }

    /// Observation length.
    pub fn obs_dim(&self) -> usize {
        self.obs_dim
    }

    /// Action length.
    pub fn act_dim(&self) -> usize {
        self.act_dim
    }

    /// Observations s_t, `len × obs_dim`.
    pub fn obs(&self) -> &[f32] {
        &self.obs
    }

    /// Actions a_t, `len × act_dim`.
    pub fn actions(&self) -> &[f32] {
        &self.actions
    }

    /// Rewards: r_t, or the discounted n-step sum Σ_{k<n} γ^k r_{t+k} (saturating at
    /// ±`f32::MAX`, so always finite).
    pub fn rewards(&self) -> &[f32] {
        &self.rewards
    }

    /// Bootstrap observations s_{t+n}, `len × obs_dim`.
    pub fn next_obs(&self) -> &[f32] {
        &self.next_obs
    }

    /// 1.0 where the n-step window ended in a terminal state ("done" mask), else 0.0.
    pub fn terminated(&self) -> &[f32] {
        &self.terminated
    }

    /// γ^n · (1 − terminated): the factor in front of Q'(s_{t+n}).
    pub fn discounts(&self) -> &[f32] {
        &self.discounts
    }

    /// Importance-sampling weights (1.0 for uniform rows).
    pub fn weights(&self) -> &[f32] {
        &self.weights
    }

    /// The n of each row's n-step target (1 for one-step targets).
    pub fn n_steps(&self) -> &[u32] {
        &self.n_steps
    }

    /// The fixed-n replay mode (ETGL's ablation, docs/papers.md §2): the loss weights that
    /// keep a row only if its window has the full `n` steps or ends in a terminal, for a
    /// batch sampled with `NStep::new(n, γ)`. Rows whose window was shortened (by a time
    /// limit or by the end of the stored stream) get weight 0; the kept rows get
    /// `len / kept`, so that a weighted mean is the mean over the kept rows. Writes the
    /// weights into `out` and returns the number of rows kept.
    pub fn full_window_weights(&self, n: usize, out: &mut Vec<f32>) -> usize {
        let keep = |i: usize| self.n_steps()[i] as usize >= n || self.terminated()[i] != 0.0;
        let kept = (0..self.len()).filter(|&i| keep(i)).count();
        let w = if kept == 0 {
            0.0
        } else {
            self.len() as f32 / kept as f32
        };
        out.clear();
        out.extend((0..self.len()).map(|i| if keep(i) { w } else { 0.0 }));
        kept
    }

    /// Storage slots of the rows.
    pub fn indices(&self) -> &[usize] {
        &self.indices
    }

    /// Generation stamps of the rows, for stale-update detection.
    pub fn stamps(&self) -> &[u64] {
        &self.stamps
    }

    /// Which buffer each row came from.
    pub fn parts(&self) -> &[Part] {
        &self.parts
    }

    /// Row `i` of the observations.
    pub fn obs_row(&self, i: usize) -> &[f32] {
        &self.obs[i * self.obs_dim..(i + 1) * self.obs_dim]
    }

    /// Row `i` of the bootstrap observations.
    pub fn next_obs_row(&self, i: usize) -> &[f32] {
        &self.next_obs[i * self.obs_dim..(i + 1) * self.obs_dim]
    }

    /// Row `i` of the actions.
    pub fn action_row(&self, i: usize) -> &[f32] {
        &self.actions[i * self.act_dim..(i + 1) * self.act_dim]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tr<'a>(o: &'a [f32], a: &'a [f32], r: f32) -> Transition<'a> {
        Transition {
            obs: o,
            action: a,
            reward: r,
            next_obs: o,
            terminated: false,
            truncated: false,
        }
    }

    #[test]
    fn config_validation() {
        assert!(ReplayConfig::new(0, 1, 1).validate().is_err());
        assert!(ReplayConfig::new(1, 0, 1).validate().is_err());
        assert!(ReplayConfig::new(1, 1, 0).validate().is_err());
        assert!(ReplayConfig::new(usize::MAX, 2, 1).validate().is_err());
        assert!(ReplayConfig::new(1, 1, 1).validate().is_ok());
    }

    #[test]
    fn push_rejects_bad_input() {
        let mut s = Storage::new(ReplayConfig::new(4, 2, 1)).unwrap();
        let o = [0.0, 1.0];
        assert!(matches!(
            s.push(&tr(&o[..1], &[0.0], 0.0)),
            Err(ReplayError::Length {
                field: "obs",
                expected: 2,
                got: 1
            })
        ));
        assert!(matches!(
            s.push(&tr(&[0.0, f32::NAN], &[0.0], 0.0)),
            Err(ReplayError::NonFinite {
                field: "obs",
                index: 1,
                ..
            })
        ));
        assert!(matches!(
            s.push(&tr(&o, &[f32::INFINITY], 0.0)),
            Err(ReplayError::NonFinite {
                field: "action",
                ..
            })
        ));
        assert!(matches!(
            s.push(&tr(&o, &[0.0], f32::NAN)),
            Err(ReplayError::NonFinite {
                field: "reward",
                ..
            })
        ));
        // Large finite values are fine.
        s.push(&tr(&[f32::MAX, f32::MAX], &[f32::MIN], 0.0))
            .unwrap();
        assert_eq!(s.len(), 1);
    }

    /// Row-major records, padded or not, return exactly what was pushed, also after the
    /// ring wraps, and the padding stays zero.
    #[test]
    fn records_roundtrip_for_every_stride() {
        for (od, ad) in [(36, 4), (1, 1), (7, 2), (3, 10), (16, 1), (40, 3)] {
            let cap = 7;
            let cfg = ReplayConfig::new(cap, od, ad);
            let stride = record_stride(&cfg);
            assert!(stride >= 2 * od + ad + HOT);
            let mut s = Storage::new(cfg).unwrap();
            // Stamps cross 2^32, so both halves of the hot copy are exercised.
            s.next_stamp = u64::from(u32::MAX) - 5;
            let row = |i: usize, k: usize, d: usize| -> Vec<f32> {
                (0..d).map(|j| (i * 1000 + k * 100 + j) as f32).collect()
            };
            for i in 0..(2 * cap + 3) {
                let (o, a, n) = (row(i, 0, od), row(i, 1, ad), row(i, 2, od));
                let t = Transition {
                    obs: &o,
                    action: &a,
                    reward: i as f32,
                    next_obs: &n,
                    terminated: i % 3 == 0,
                    truncated: i % 3 == 1,
                };
                let slot = s.push(&t).unwrap();
                for back in 0..cap.min(i + 1) {
                    let j = i - back;
                    let g = s.get((slot + cap - back) % cap).unwrap();
                    assert_eq!(g.transition.obs, &row(j, 0, od)[..]);
                    assert_eq!(g.transition.action, &row(j, 1, ad)[..]);
                    assert_eq!(g.transition.next_obs, &row(j, 2, od)[..]);
                    assert_eq!(g.transition.reward, j as f32);
                }
            }
            let f = s.floats();
            for slot in 0..cap {
                let g = s.get(slot).unwrap();
                let t = g.transition;
                let hot = (t.reward, t.terminated, t.truncated, g.stamp);
                assert_eq!(s.read_hot(slot), hot);
                let pad = &f[slot * stride + 2 * od + ad + HOT..(slot + 1) * stride];
                assert!(pad.iter().all(|&x| x == 0.0));
            }
        }
    }

    #[test]
    fn ring_overwrites_oldest_and_tracks_episodes() {
        let mut s = Storage::new(ReplayConfig::new(3, 1, 1)).unwrap();
        for i in 0..5 {
            let o = [i as f32];
            let mut t = tr(&o, &[0.0], i as f32);
            t.terminated = i == 1;
            assert_eq!(s.push(&t).unwrap(), i % 3);
        }
        assert_eq!(s.len(), 3);
        assert_eq!(s.head(), 2);
        // slot 0 = push 3, slot 1 = push 4, slot 2 = push 2
        assert_eq!(s.get(0).unwrap().transition.reward, 3.0);
        assert_eq!(s.get(2).unwrap().stamp, 2);
        assert_eq!(s.get(2).unwrap().episode, 1);
        assert_eq!(s.get(2).unwrap().step, 0);
        assert_eq!(s.get(1).unwrap().step, 2);
        assert_eq!(s.successor(2), Some(0));
        assert_eq!(s.successor(0), Some(1));
        // slot 1 is the newest: its successor would cross the write head.
        assert_eq!(s.successor(1), None);
        assert!(s.get(3).is_none());
        s.end_episode();
        s.push(&tr(&[9.0], &[0.0], 0.0)).unwrap();
        assert_eq!(s.get(2).unwrap().episode, 2);
        assert_eq!(s.successor(1), None);
    }
}
