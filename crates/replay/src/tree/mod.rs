//! Segment trees over priorities: [`SumTree`] (prefix-sum search) and [`MinTree`].
//!
//! Both use a K-ary layout with K = 8: every group of 8 siblings is one 64-byte aligned
//! block of `f64`, so one level of a search or an update touches exactly one cache line.
//! A capacity of 10^6 needs 7 levels above the leaves instead of the 20 of a binary
//! tree. Any capacity ≥ 1 works; the last group of each level is padded with the
//! identity (0 for sums, +∞ for minima).
//!
//! Inner sums are never updated by adding a delta. After a leaf changes, each ancestor is
//! recomputed as the sum of its K children, in `f64`. A node's value is therefore a pure
//! function of the current leaves: round-off cannot accumulate over millions of
//! updates, and a node is exactly zero if and only if all leaves below it are zero.

// Unsafe code here: calls into the SIMD select of `simd.rs`.
#![allow(unsafe_code)]

use crate::error::ReplayError;

#[cfg(target_arch = "x86_64")]
mod simd;
#[cfg(target_arch = "x86_64")]
use simd::has_avx2_fma;

/// The branching factor.
pub(crate) const K: usize = 8;

/// One group of K siblings, aligned to a cache line.
#[derive(Debug, Clone, Copy, PartialEq)]
#[repr(C, align(64))]
struct Group([f64; K]);

trait Op {
    const IDENTITY: f64;
    /// True for sums, which have an AVX-512 [`combine`](Op::combine).
    const SUM: bool;
    fn combine(g: &[f64; K]) -> f64;
}

#[derive(Debug, Clone, PartialEq)]
struct SumOp;
impl Op for SumOp {
    const IDENTITY: f64 = 0.0;
    const SUM: bool = true;
    #[inline]
    fn combine(g: &[f64; K]) -> f64 {
        // Pairwise order: fixed, so the result depends only on the leaves.
        ((g[0] + g[1]) + (g[2] + g[3])) + ((g[4] + g[5]) + (g[6] + g[7]))
    }
}

#[derive(Debug, Clone, PartialEq)]
struct MinOp;
impl Op for MinOp {
    const IDENTITY: f64 = f64::INFINITY;
    const SUM: bool = false;
    #[inline]
    fn combine(g: &[f64; K]) -> f64 {
        g.iter().copied().fold(f64::INFINITY, f64::min)
    }
}

/// The K-ary tree shared by both public trees.
#[derive(Debug, Clone, PartialEq)]
struct KTree<O: Op> {
    size: usize,
    /// `levels[0]` holds the leaves; `levels[l + 1][g / K].0[g % K]` is the combined
    /// value of group `g` of level `l`. The last level has a single group.
    levels: Vec<Vec<Group>>,
    top: f64,
    /// Scratch for `set_many` (always left empty).
    scratch: Vec<usize>,
    _op: std::marker::PhantomData<O>,
}

impl<O: Op> KTree<O> {
    fn new(size: usize) -> Result<Self, ReplayError> {
        if size == 0 {
            return Err(crate::error::config_err(
                "tree size",
                &0,
                "must be at least 1",
            ));
        }
        let mut levels = Vec::new();
        let mut n = size;
        loop {
            let groups = n.div_ceil(K);
            let mut level = Vec::new();
            level.try_reserve_exact(groups).map_err(|_| {
                crate::error::config_err("tree size", &size, "cannot allocate a tree this large")
            })?;
            crate::storage::advise_huge_pages(&level);
            level.resize(groups, Group([O::IDENTITY; K]));
            levels.push(level);
            if groups == 1 {
                break;
            }
            n = groups;
        }
        Ok(Self {
            size,
            levels,
            top: O::IDENTITY,
            scratch: Vec::new(),
            _op: std::marker::PhantomData,
        })
    }

    #[inline]
    fn get(&self, i: usize) -> Option<f64> {
        (i < self.size).then(|| self.levels[0][i / K].0[i % K])
    }

    /// Requests the cache line of leaf `i` (no-op past the end).
    #[inline]
    fn prefetch_leaf(&self, i: usize) {
        if let Some(g) = self.levels[0].get(i / K) {
            crate::storage::prefetch_line(std::ptr::from_ref(g).cast());
        }
    }

    /// Sets leaf `i` (must be `< size`) and recomputes its ancestors.
    #[inline]
    fn set_unchecked(&mut self, i: usize, v: f64) {
        let mut g = i / K;
        self.levels[0][g].0[i % K] = v;
        for l in 1..self.levels.len() {
            let c = O::combine(&self.levels[l - 1][g].0);
            let parent = &mut self.levels[l][g / K].0[g % K];
            if *parent == c {
                // Every ancestor is a function of this unchanged value: nothing above moves.
                return;
            }
            *parent = c;
            g /= K;
        }
        self.top = O::combine(&self.levels[self.levels.len() - 1][0].0);
    }

    /// Sets leaves `slots[j] = vals[j]` (later entries win), then recomputes the
    /// ancestors level by level: the misses of all updates of a level overlap. A leaf
    /// whose value does not change, or an ancestor whose recomputed value equals the old
    /// one, drops out: nothing above it can move. (Most min-tree updates stop within a
    /// level or two.)
    fn set_many(&mut self, slots: &[usize], vals: &[f64]) {
        #[cfg(target_arch = "x86_64")]
        if O::SUM && std::arch::is_x86_feature_detected!("avx512f") {
            // SAFETY: the CPU supports AVX-512F, checked just above.
            unsafe { self.set_many_avx512(slots, vals) };
            return;
        }
        self.update(slots, vals, |g| O::combine(&g.0));
    }

    /// The body of [`set_many`](Self::set_many), with `combine` equal to `O::combine`.
    // Always inlined: inside `set_many_avx512` it must be compiled with AVX-512 enabled.
    #[allow(clippy::inline_always)]
    #[inline(always)]
    fn update(&mut self, slots: &[usize], vals: &[f64], combine: impl Fn(&Group) -> f64) {
        let mut gs = std::mem::take(&mut self.scratch);
        gs.clear();
        for (&i, &v) in slots.iter().zip(vals) {
            let leaf = &mut self.levels[0][i / K].0[i % K];
            if *leaf != v {
                *leaf = v;
                gs.push(i / K);
            }
        }
        for l in 1..self.levels.len() {
            if gs.is_empty() {
                break;
            }
            let (lower, upper) = self.levels.split_at_mut(l);
            let (lower, upper) = (&lower[l - 1], &mut upper[0]);
            for &g in &gs {
                crate::storage::prefetch_line(std::ptr::from_ref(&upper[g / K]).cast());
            }
            // Runs of equal groups (a sorted batch shares its upper ancestors) are
            // recomputed once; every leaf is already written, so that is exact.
            let mut prev = usize::MAX;
            let mut kept = 0;
            for j in 0..gs.len() {
                let g = gs[j];
                if g == prev {
                    continue;
                }
                prev = g;
                let c = combine(&lower[g]);
                let parent = &mut upper[g / K].0[g % K];
                if *parent != c {
                    *parent = c;
                    gs[kept] = g / K;
                    kept += 1;
                }
            }
            gs.truncate(kept);
        }
        gs.clear();
        self.scratch = gs;
        self.top = O::combine(&self.levels[self.levels.len() - 1][0].0);
    }

    fn clear(&mut self) {
        for level in &mut self.levels {
            level.fill(Group([O::IDENTITY; K]));
        }
        self.top = O::IDENTITY;
    }

    /// Rebuilds every inner level from the leaves in O(n).
    fn rebuild(&mut self) {
        for l in 1..self.levels.len() {
            let (lower, upper) = self.levels.split_at_mut(l);
            let lower = &lower[l - 1];
            for g in &mut upper[0] {
                g.0 = [O::IDENTITY; K];
            }
            for (g, grp) in lower.iter().enumerate() {
                upper[0][g / K].0[g % K] = O::combine(&grp.0);
            }
        }
        self.top = O::combine(&self.levels[self.levels.len() - 1][0].0);
    }
}

/// A sum tree: O(log_8 n) leaf update and prefix-sum search over non-negative values.
///
/// [`find`](SumTree::find) never returns an index `>= len()` and never returns a leaf
/// whose value is zero, whatever the float round-off in the query.
///
/// ```
/// use kestrel_replay::SumTree;
/// let mut t = SumTree::new(3)?;
/// t.set(0, 1.0)?;
/// t.set(2, 3.0)?;
/// assert_eq!(t.total(), 4.0);
/// assert_eq!(t.find(0.5), Some(0));
/// assert_eq!(t.find(1.0), Some(2)); // leaf 1 has zero mass and is skipped
/// assert_eq!(t.find(99.0), Some(2)); // out-of-range queries clamp to the last positive leaf
/// assert!(t.set(1, f64::NAN).is_err());
/// # Ok::<(), kestrel_replay::ReplayError>(())
/// ```
#[derive(Debug, Clone, PartialEq)]
pub struct SumTree {
    t: KTree<SumOp>,
}

impl SumTree {
    /// Leaves per leaf group (one cache line).
    pub(crate) const GROUP: usize = K;

    /// The smallest positive leaf of leaf group `g` (leaves `8g..8g + 8`), or +∞ if none
    /// is positive. `g` must be `< len().div_ceil(8)`.
    #[inline]
    pub(crate) fn group_min_positive(&self, g: usize) -> f64 {
        self.t.levels[0][g]
            .0
            .iter()
            .fold(f64::INFINITY, |m, &v| if v > 0.0 && v < m { v } else { m })
    }

    /// A tree of `size` leaves, all zero. `size` must be at least 1.
    pub fn new(size: usize) -> Result<Self, ReplayError> {
        Ok(Self {
            t: KTree::new(size)?,
        })
    }

    /// Number of leaves.
    pub fn len(&self) -> usize {
        self.t.size
    }

    /// Always false: a tree has at least one leaf.
    pub fn is_empty(&self) -> bool {
        false
    }

    /// Sum of all leaves.
    #[inline]
    pub fn total(&self) -> f64 {
        self.t.top
    }

    /// The value of leaf `i`, or `None` if `i >= len()`.
    pub fn get(&self, i: usize) -> Option<f64> {
        self.t.get(i)
    }

    /// The largest leaf value accepted, `f64::MAX / (2 · len())`, so that the total (and
    /// every inner sum) stays finite: at 10^6 leaves, about 9e301.
    pub fn value_limit(&self) -> f64 {
        value_limit(self.t.size)
    }

    /// Sets leaf `i` to `v`. `v` must be finite, `>= 0` and at most
    /// [`value_limit`](Self::value_limit).
    pub fn set(&mut self, i: usize, v: f64) -> Result<(), ReplayError> {
        check_priority("leaf", i, v, self.value_limit())?;
        if i >= self.t.size {
            return Err(ReplayError::IndexOutOfRange {
                index: i,
                len: self.t.size,
            });
        }
        self.t.set_unchecked(i, v);
        Ok(())
    }

    #[inline]
    pub(crate) fn set_unchecked(&mut self, i: usize, v: f64) {
        self.t.set_unchecked(i, v);
    }

    /// Sets many leaves at once (later entries win for repeated indices). Faster than
    /// repeated [`set`](Self::set) for a batch, because the updates of each level are
    /// done together. Nothing is changed if any value or index is invalid.
    pub fn set_many(&mut self, indices: &[usize], values: &[f64]) -> Result<(), ReplayError> {
        check_many(self.t.size, indices, values)?;
        let limit = self.value_limit();
        for (&i, &v) in indices.iter().zip(values) {
            check_priority("leaf", i, v, limit)?;
        }
        self.t.set_many(indices, values);
        Ok(())
    }

    #[inline]
    pub(crate) fn set_many_unchecked(&mut self, indices: &[usize], values: &[f64]) {
        self.t.set_many(indices, values);
    }

    /// [`find`](Self::find) for a batch of queries: `out[j] = find(us[j])`. The
    /// searches advance level by level, so their cache misses overlap. `us` is used as
    /// scratch (overwritten). Errors if the lengths differ or the total is zero.
    pub fn find_many(&self, us: &mut [f64], out: &mut [usize]) -> Result<(), ReplayError> {
        self.find_many_then(us, out, |_| {})
    }

    /// [`find_many`](Self::find_many), calling `found(leaf)` for each result as soon as
    /// it is known (in query order), so a caller can start fetching what it will read
    /// for that leaf while the other searches finish.
    pub(crate) fn find_many_then(
        &self,
        us: &mut [f64],
        out: &mut [usize],
        found: impl FnMut(usize),
    ) -> Result<(), ReplayError> {
        if us.len() != out.len() {
            return Err(ReplayError::Length {
                field: "out",
                expected: us.len(),
                got: out.len(),
            });
        }
        if self.t.top <= 0.0 {
            return Err(ReplayError::ZeroTotalPriority { len: self.t.size });
        }
        let top = self.t.top;
        for (u, o) in us.iter_mut().zip(out.iter_mut()) {
            *o = 0;
            *u = clamp_query(*u, top);
        }
        #[cfg(target_arch = "x86_64")]
        if std::arch::is_x86_feature_detected!("avx512f") {
            // SAFETY: the CPU supports AVX-512F, checked just above.
            unsafe { self.descend_avx512(us, out, found) };
            return Ok(());
        }
        #[cfg(target_arch = "x86_64")]
        if has_avx2_fma() {
            // SAFETY: the CPU supports AVX2 and FMA, checked just above.
            unsafe { self.descend_avx2(us, out, found) };
            return Ok(());
        }
        self.descend(us, out, |g, u| select(&g.0, u), found);
        Ok(())
    }

    /// Advances every query one level at a time, prefetching the group each will read
    /// next, so the cache misses of all queries at a level overlap.
    // Always inlined: inside `descend_avx512` it must be compiled with AVX-512 enabled,
    // or each `select_avx512` becomes a call.
    #[allow(clippy::inline_always)]
    #[inline(always)]
    fn descend(
        &self,
        us: &mut [f64],
        out: &mut [usize],
        select: impl Fn(&Group, f64) -> (usize, f64),
        mut found: impl FnMut(usize),
    ) {
        for l in (0..self.t.levels.len()).rev() {
            let level = &self.t.levels[l];
            for (u, g) in us.iter_mut().zip(out.iter_mut()) {
                let (chosen, rest) = select(&level[*g], *u);
                *u = rest;
                *g = *g * K + chosen;
                if l > 0 {
                    crate::storage::prefetch_line(
                        std::ptr::from_ref(&self.t.levels[l - 1][*g]).cast(),
                    );
                } else {
                    found(*g);
                }
            }
        }
    }

    /// Sets all leaves to zero.
    pub fn clear(&mut self) {
        self.t.clear();
    }

    /// Sets the first `values.len()` leaves and rebuilds the tree in O(n).
    pub(crate) fn load(&mut self, values: &[f64]) {
        self.t.clear();
        for (i, &v) in values.iter().enumerate() {
            self.t.levels[0][i / K].0[i % K] = v;
        }
        self.t.rebuild();
    }

    /// The leaf `i` whose cumulative range `[sum_{j<i} v_j, sum_{j<=i} v_j)` contains
    /// `u`, among leaves with a positive value; `None` when the total is zero.
    ///
    /// Exactly:
    /// * the leaf returned has a positive value and an index `< len()`, for every `u`;
    /// * a `u` below 0 (or NaN) is read as 0, and selects the first positive leaf;
    /// * a `u` at or above [`total`](Self::total) (or +∞) selects the last positive leaf;
    /// * for `0 < u < total`, the sums above are formed by the descent: at each node, the
    ///   running sums of its 8 children, in order, each rounded once. They can differ
    ///   from the node's own value (a pairwise sum) by a few ulps of it. A leaf whose range
    ///   is that narrow can therefore be unreachable (in `[1e8, 1e-8 × 7]`, the last
    ///   three leaves are), and a `u` in the gap between a node's running sum and its value
    ///   selects the last positive leaf below that node. A zero leaf has an empty range at
    ///   every level, whatever the rounding.
    #[inline]
    pub fn find(&self, u: f64) -> Option<usize> {
        if self.t.top <= 0.0 {
            return None;
        }
        let u = clamp_query(u, self.t.top);
        #[cfg(target_arch = "x86_64")]
        if std::arch::is_x86_feature_detected!("avx512f") {
            // SAFETY: the CPU supports AVX-512F, checked just above.
            return Some(unsafe { self.descend_one_avx512(u) });
        }
        #[cfg(target_arch = "x86_64")]
        if has_avx2_fma() {
            // SAFETY: the CPU supports AVX2 and FMA, checked just above.
            return Some(unsafe { self.descend_one_avx2(u) });
        }
        Some(self.descend_one(u, |g, u| select(&g.0, u)))
    }

    // Always inlined, as `descend`.
    #[allow(clippy::inline_always)]
    #[inline(always)]
    fn descend_one(&self, mut u: f64, select: impl Fn(&Group, f64) -> (usize, f64)) -> usize {
        let mut g = 0usize;
        for l in (0..self.t.levels.len()).rev() {
            let (chosen, rest) = select(&self.t.levels[l][g], u);
            u = rest;
            g = g * K + chosen;
        }
        debug_assert!(g < self.t.size);
        g
    }
}

/// A query as the descent reads it: NaN and negative values become 0, and values at or
/// above the total become `f64::MAX`, which every node passes to its last positive child
/// (the sums are finite: see [`value_limit`]).
#[inline]
fn clamp_query(u: f64, total: f64) -> f64 {
    if u >= total {
        f64::MAX
    } else if u > 0.0 {
        u
    } else {
        0.0
    }
}

/// One step of a descent: the child of a positive node whose range holds `u` (not NaN,
/// not negative), and the query relative to that child.
///
/// The ranges come from the inclusive prefix sums of the group, summed in order:
/// `P_0 = s_0`, `P_c = P_{c-1} + s_c`. Since every `s_c ≥ 0`, rounding keeps them
/// non-decreasing, and a zero-mass child has `P_c = P_{c-1}` exactly, so it can never
/// be the first child with `u < P_c`, which is the one taken. The query relative to it
/// is `u - P_{c-1}`, clamped at 0. If no child qualifies (the parent's value is the
/// group's pairwise sum, which can round above `P_7`, or a query at the total), the last
/// positive child is taken and the query set to `f64::MAX`, which selects the last
/// positive leaf below it; the node is positive, so such a child exists.
///
/// There is no data-dependent branch: a scan that branches on each child mispredicts
/// about once per level. [`simd::select_avx512`] and [`simd::select_avx2`] are the same arithmetic,
/// every lane forming its `P_c` in the same order, so results are bit for bit those of this version and do
/// not depend on the CPU.
#[inline]
fn select(grp: &[f64; K], u: f64) -> (usize, f64) {
    let (mut p, mut before, mut chosen) = (0.0, 0.0, 0);
    for &v in grp {
        p += v;
        // Monotone P: the children with P_c <= u are exactly those before the chosen one.
        let passed = p <= u;
        before = if passed { p } else { before };
        chosen += usize::from(passed);
    }
    pick(grp, chosen, u, before)
}

/// The end of a select: `chosen` (`>= K` when no child qualified) and `P_{chosen-1}`.
/// Always inlined: as a call from `select_avx512` it costs a `vzeroupper` and spills.
#[allow(clippy::inline_always)]
#[inline(always)]
fn pick(grp: &[f64; K], chosen: usize, u: f64, before: f64) -> (usize, f64) {
    if chosen >= K {
        return past_the_end(grp);
    }
    let rest = u - before;
    (chosen, if rest < 0.0 { 0.0 } else { rest })
}

/// The rare end of a select where no child's range holds the query: the last positive
/// child, and `f64::MAX` as the query below it. Out of line, so that the common path
/// does not load the group's values for it.
#[cold]
#[inline(never)]
fn past_the_end(grp: &[f64; K]) -> (usize, f64) {
    let last = grp.iter().rposition(|&v| v > 0.0).unwrap_or(K - 1);
    (last, f64::MAX)
}

/// A min tree: O(log_8 n) leaf update and the minimum over all leaves in O(1).
/// Unset leaves hold +∞.
///
/// ```
/// use kestrel_replay::MinTree;
/// let mut t = MinTree::new(5)?;
/// assert_eq!(t.min(), f64::INFINITY);
/// t.set(4, 2.0)?;
/// t.set(1, 0.5)?;
/// assert_eq!(t.min(), 0.5);
/// t.reset(1)?;
/// assert_eq!(t.min(), 2.0);
/// # Ok::<(), kestrel_replay::ReplayError>(())
/// ```
#[derive(Debug, Clone, PartialEq)]
pub struct MinTree {
    t: KTree<MinOp>,
}

impl MinTree {
    /// A tree of `size` leaves, all +∞. `size` must be at least 1.
    pub fn new(size: usize) -> Result<Self, ReplayError> {
        Ok(Self {
            t: KTree::new(size)?,
        })
    }

    /// Number of leaves.
    pub fn len(&self) -> usize {
        self.t.size
    }

    /// Always false: a tree has at least one leaf.
    pub fn is_empty(&self) -> bool {
        false
    }

    /// Minimum over all leaves (+∞ if none is set).
    #[inline]
    pub fn min(&self) -> f64 {
        self.t.top
    }

    /// The value of leaf `i`, or `None` if `i >= len()`.
    pub fn get(&self, i: usize) -> Option<f64> {
        self.t.get(i)
    }

    /// Sets leaf `i` to `v`, which must not be NaN.
    pub fn set(&mut self, i: usize, v: f64) -> Result<(), ReplayError> {
        if v.is_nan() {
            return Err(ReplayError::InvalidPriority { index: i, value: v });
        }
        if i >= self.t.size {
            return Err(ReplayError::IndexOutOfRange {
                index: i,
                len: self.t.size,
            });
        }
        self.t.set_unchecked(i, v);
        Ok(())
    }

    /// Resets leaf `i` to +∞.
    pub fn reset(&mut self, i: usize) -> Result<(), ReplayError> {
        self.set(i, f64::INFINITY)
    }

    /// Requests the cache line of leaf `i`, ahead of an update (no-op past the end).
    #[inline]
    pub(crate) fn prefetch_leaf(&self, i: usize) {
        self.t.prefetch_leaf(i);
    }

    #[inline]
    pub(crate) fn set_unchecked(&mut self, i: usize, v: f64) {
        self.t.set_unchecked(i, v);
    }

    /// Sets many leaves at once (later entries win). Nothing is changed if any value is
    /// NaN or any index is out of range.
    pub fn set_many(&mut self, indices: &[usize], values: &[f64]) -> Result<(), ReplayError> {
        check_many(self.t.size, indices, values)?;
        if let Some((&i, &v)) = indices.iter().zip(values).find(|(_, v)| v.is_nan()) {
            return Err(ReplayError::InvalidPriority { index: i, value: v });
        }
        self.t.set_many(indices, values);
        Ok(())
    }

    #[inline]
    pub(crate) fn set_many_unchecked(&mut self, indices: &[usize], values: &[f64]) {
        self.t.set_many(indices, values);
    }

    /// Resets all leaves to +∞.
    pub fn clear(&mut self) {
        self.t.clear();
    }

    pub(crate) fn load(&mut self, values: impl Iterator<Item = f64>) {
        self.t.clear();
        for (i, v) in values.enumerate() {
            self.t.levels[0][i / K].0[i % K] = v;
        }
        self.t.rebuild();
    }
}

fn check_many(size: usize, indices: &[usize], values: &[f64]) -> Result<(), ReplayError> {
    if indices.len() != values.len() {
        return Err(ReplayError::Length {
            field: "values",
            expected: indices.len(),
            got: values.len(),
        });
    }
    if let Some(&i) = indices.iter().find(|&&i| i >= size) {
        return Err(ReplayError::IndexOutOfRange {
            index: i,
            len: size,
        });
    }
    Ok(())
}

/// The largest value a sum tree of `size` leaves (or a buffer of that capacity) accepts:
/// `f64::MAX / (2 · size)`. The exact sum of `size` such values is at most `f64::MAX / 2`,
/// and a rounded sum of nonnegative values exceeds the exact one by far less than a factor
/// of 2, so no node of the tree, and no query formed from the total, can overflow.
pub(crate) fn value_limit(size: usize) -> f64 {
    f64::MAX / (2.0 * size as f64)
}

/// Checks a priority for `at` `index`: finite, `>= 0` and `<= limit`.
#[inline]
pub(crate) fn check_priority(
    at: &'static str,
    index: usize,
    v: f64,
    limit: f64,
) -> Result<(), ReplayError> {
    if (0.0..=limit).contains(&v) {
        Ok(())
    } else if v > limit && v.is_finite() {
        Err(ReplayError::PriorityTooLarge {
            at,
            index,
            value: v,
            limit,
        })
    } else {
        Err(ReplayError::InvalidPriority { index, value: v })
    }
}

#[cfg(test)]
mod tests {
    #[cfg(target_arch = "x86_64")]
    use super::simd::{select_avx2, select_avx512, sum_avx512};
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn capacity_zero_is_an_error() {
        assert!(SumTree::new(0).is_err());
        assert!(MinTree::new(0).is_err());
    }

    #[test]
    fn capacity_one() {
        let mut t = SumTree::new(1).unwrap();
        assert_eq!(t.find(0.0), None);
        t.set(0, 0.25).unwrap();
        for u in [0.0, 0.1, 0.25, 1.0, -1.0, f64::NAN, f64::INFINITY] {
            assert_eq!(t.find(u), Some(0));
        }
        assert!(t.set(1, 1.0).is_err());
    }

    #[test]
    fn bad_values_are_errors() {
        let mut t = SumTree::new(4).unwrap();
        for v in [f64::NAN, -1.0, f64::INFINITY, -0.0 - 1e-300] {
            assert!(
                matches!(t.set(1, v), Err(ReplayError::InvalidPriority { .. })),
                "{v}"
            );
        }
        assert!(matches!(
            t.set(4, 1.0),
            Err(ReplayError::IndexOutOfRange { index: 4, len: 4 })
        ));
        assert_eq!(t.total(), 0.0);
    }

    /// Regression: the last leaf must be reachable, also for sizes that are not powers
    /// of K and for queries at (or rounded to) the total.
    #[test]
    fn last_leaf_is_sampled() {
        for n in [1usize, 2, 7, 8, 9, 63, 64, 65, 100, 513] {
            let mut t = SumTree::new(n).unwrap();
            for i in 0..n {
                t.set(i, 1.0).unwrap();
            }
            assert_eq!(t.find(n as f64 - 0.5), Some(n - 1));
            assert_eq!(t.find(t.total()), Some(n - 1));
            assert_eq!(t.find(f64::from_bits(t.total().to_bits() - 1)), Some(n - 1));
        }
    }

    /// Regression: a query at the total, or pushed above a subtree's sum by round-off,
    /// must never land in padding or on a zero leaf at the end.
    #[test]
    fn round_off_never_leaves_the_positive_leaves() {
        let n = 1000;
        let mut t = SumTree::new(n).unwrap();
        // Irregular values whose float sums round.
        for i in 0..n {
            t.set(i, 0.1 + (i as f64) * 1e-7).unwrap();
        }
        // Zero the tail so the end of the tree is empty mass.
        for i in 990..n {
            t.set(i, 0.0).unwrap();
        }
        for u in [
            t.total(),
            t.total() * (1.0 + 1e-15),
            f64::MAX,
            f64::INFINITY,
        ] {
            assert_eq!(t.find(u), Some(989));
        }
    }

    /// Regression: zero-priority leaves are never returned, even at their boundary.
    #[test]
    fn zero_leaves_are_never_found() {
        let mut t = SumTree::new(10).unwrap();
        t.set(3, 1.0).unwrap();
        t.set(7, 1.0).unwrap();
        for k in 0..=200 {
            let u = k as f64 * 0.01;
            let i = t.find(u).unwrap();
            assert!(i == 3 || i == 7, "u = {u} gave {i}");
        }
        assert_eq!(t.find(1.0), Some(7));
        assert_eq!(t.find(0.999_999), Some(3));
    }

    #[test]
    fn min_tree_tracks_minimum() {
        let mut t = MinTree::new(20).unwrap();
        assert!(t.set(0, f64::NAN).is_err());
        for i in 0..20 {
            t.set(i, 10.0 + i as f64).unwrap();
        }
        assert_eq!(t.min(), 10.0);
        t.set(19, 1.0).unwrap();
        assert_eq!(t.min(), 1.0);
        t.reset(19).unwrap();
        assert_eq!(t.min(), 10.0);
        t.clear();
        assert_eq!(t.min(), f64::INFINITY);
    }

    #[derive(Debug, Clone)]
    enum Op {
        Set(usize, f64),
        Zero(usize),
    }

    fn ops() -> impl Strategy<Value = (usize, Vec<Op>)> {
        (1usize..300).prop_flat_map(|n| {
            let op = prop_oneof![
                4 => (0..n, 0.0f64..100.0).prop_map(|(i, v)| Op::Set(i, v)),
                1 => (0..n).prop_map(Op::Zero),
            ];
            (Just(n), prop::collection::vec(op, 0..400))
        })
    }

    /// A group value: often zero, sometimes tiny, so that zero-mass children and
    /// round-off at the ends of ranges are exercised.
    fn child() -> impl Strategy<Value = f64> {
        prop_oneof![
            2 => Just(0.0),
            1 => 1e-300f64..1e-290,
            5 => 0.0f64..10.0,
        ]
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(512))]

        /// The AVX-512 and AVX2 selects equal the portable one bit for bit, and all pick a
        /// positive child whose range holds the query (the first positive child whose
        /// running sum exceeds it, by a sequential brute-force scan, away from ties).
        #[test]
        fn select_versions_agree(
            g in prop::array::uniform8(child()),
            q in prop_oneof![0.0f64..1.0, Just(0.0), Just(1.0), 1.0f64..2.0],
        ) {
            prop_assume!(g.iter().any(|&v| v > 0.0));
            let total: f64 = g.iter().sum();
            let u = q * total;
            let (c, rest) = select(&g, u);
            prop_assert!(g[c] > 0.0);
            prop_assert!(rest >= 0.0);
            // Brute force: sequential running sums, skipping near-ties.
            let mut run = 0.0;
            for (i, &v) in g.iter().enumerate() {
                let (lo, hi) = (run, run + v);
                if v > 0.0 && u > lo * (1.0 + 1e-12) && u < hi * (1.0 - 1e-12) {
                    prop_assert_eq!(c, i);
                }
                run = hi;
            }
            #[cfg(target_arch = "x86_64")]
            if std::arch::is_x86_feature_detected!("avx512f") {
                // SAFETY: AVX-512F is available, checked just above.
                let (c2, rest2) = unsafe { select_avx512(&Group(g), u) };
                prop_assert_eq!(c2, c);
                prop_assert_eq!(rest2.to_bits(), rest.to_bits());
            }
            #[cfg(target_arch = "x86_64")]
            if has_avx2_fma() {
                // SAFETY: AVX2 and FMA are available, checked just above.
                let (c3, rest3) = unsafe { select_avx2(&Group(g), u) };
                prop_assert_eq!(c3, c);
                prop_assert_eq!(rest3.to_bits(), rest.to_bits());
            }
        }
    }

    proptest! {
        /// The AVX-512 group sum equals the pairwise scalar sum bit for bit.
        #[test]
        fn sum_versions_agree(g in prop::array::uniform8(child())) {
            #[cfg(target_arch = "x86_64")]
            if std::arch::is_x86_feature_detected!("avx512f") {
                // SAFETY: AVX-512F is available, checked just above.
                let v = unsafe { sum_avx512(&Group(g)) };
                prop_assert_eq!(v.to_bits(), <SumOp as super::Op>::combine(&g).to_bits());
            }
        }
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(64))]

        /// After random op sequences the totals equal the brute-force sum and minimum,
        /// and every search lands on the leaf a linear scan finds.
        #[test]
        fn totals_match_brute_force((n, ops) in ops(), qs in prop::collection::vec(0.0f64..1.0, 20)) {
            let mut s = SumTree::new(n).unwrap();
            let mut m = MinTree::new(n).unwrap();
            prop_assert!(s.set_many(&[0], &[f64::NAN]).is_err());
            prop_assert!(s.set_many(&[n], &[1.0]).is_err());
            prop_assert!(m.set_many(&[0, 1], &[1.0]).is_err());
            let mut brute = vec![0.0f64; n];
            for op in &ops {
                match *op {
                    Op::Set(i, v) => { s.set(i, v).unwrap(); m.set(i, v).unwrap(); brute[i] = v; }
                    Op::Zero(i) => { s.set(i, 0.0).unwrap(); m.reset(i).unwrap(); brute[i] = 0.0; }
                }
            }
            let total: f64 = brute.iter().sum();
            prop_assert!((s.total() - total).abs() <= 1e-9 * total.max(1.0));
            // MinTree holds every set value (zeros included); `Zero` resets to +inf.
            let mut bm = vec![f64::INFINITY; n];
            for op in &ops {
                match *op { Op::Set(i, v) => bm[i] = v, Op::Zero(i) => bm[i] = f64::INFINITY }
            }
            let bmin = bm.iter().copied().fold(f64::INFINITY, f64::min);
            prop_assert_eq!(m.min(), bmin);
            // Batched search and batched updates agree with the single versions.
            if s.total() > 0.0 {
                let mut us: Vec<f64> = qs.iter().map(|q| q * s.total()).collect();
                let mut out = vec![0usize; us.len()];
                s.find_many(&mut us, &mut out).unwrap();
                for (q, &o) in qs.iter().zip(&out) {
                    prop_assert_eq!(Some(o), s.find(q * s.total()));
                }
            }
            let idx: Vec<usize> = (0..n).step_by(3).collect();
            let vals: Vec<f64> = idx.iter().map(|&i| brute[i] * 0.5).collect();
            let (mut s2, mut m2) = (s.clone(), m.clone());
            s2.set_many(&idx, &vals).unwrap();
            m2.set_many(&idx, &vals).unwrap();
            for (&i, &v) in idx.iter().zip(&vals) {
                s.set(i, v).unwrap();
                m.set(i, v).unwrap();
            }
            prop_assert_eq!(&s2, &s);
            prop_assert_eq!(&m2, &m);
            for (&i, &v) in idx.iter().zip(&vals) {
                brute[i] = v;
            }
            let total: f64 = brute.iter().sum();
            for q in qs {
                let u = q * s.total();
                match s.find(u) {
                    None => prop_assert_eq!(s.total(), 0.0),
                    Some(i) => {
                        prop_assert!(i < n);
                        prop_assert!(brute[i] > 0.0);
                        // Brute-force cumulative bounds, with slack for round-off.
                        let lo: f64 = brute[..i].iter().sum();
                        let hi = lo + brute[i];
                        let tol = 1e-9 * total.max(1.0);
                        prop_assert!(u >= lo - tol && u <= hi + tol, "u {} not in [{}, {}]", u, lo, hi);
                    }
                }
            }
        }
    }
}
