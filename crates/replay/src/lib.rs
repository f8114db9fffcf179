//! # kestrel-replay
//!
//! Replay buffers for off-policy reinforcement learning, standing alone (no other
//! Kestrel crate needed):
//!
//! | buffer | for | sampling |
//! |---|---|---|
//! | [`Uniform`] | DDPG, TD3, SAC | uniform, with or without replacement |
//! | [`Prioritized`] | DQN / Double DQN with PER | proportional, stratified, IS weights |
//! | [`DualGoal`] with [`DualGoalConfig::itd3`] | I-TD3 | M_success by PER + M_failure uniform |
//! | [`DualGoal`] with [`DualGoalConfig::gdrb`] | ETGL-DDPG | D+ / D− mixed by a ratio |
//! | [`FrameReplay`] | DQN / DDQN on depth images | uniform; each frame stored once, one byte per pixel |
//!
//! Every buffer stores transitions row-major ([`Storage`]): each slot's
//! `obs | action | next_obs | reward, flags, stamp` is one contiguous `f32` record
//! (line-padded when cheap: obs 36, act 4 is exactly 5 cache lines), beside a small
//! per-slot meta array that n-step windows walk, in a fixed-capacity ring whose oldest
//! row is overwritten when full. A one-step sample reads nothing but a few adjacent
//! lines of one page per row, and the large arrays ask Linux for transparent huge pages. Sampling fills a
//! [`Batch`] that the caller allocates once, so a training step allocates nothing. Every
//! buffer applies an [`NStep`] rule at sample time (one-step by default) and can be
//! dumped to bytes and restored exactly (`to_bytes` / `from_bytes`). All randomness
//! comes from the caller's RNG (any `rand::Rng`; Kestrel uses `ChaCha8Rng` seeded from a
//! `u64`), so a run is reproducible and a checkpoint of the buffer plus the RNG resumes
//! bit-exactly.
//!
//! ```
//! use kestrel_replay::{Batch, NStep, PerConfig, Prioritized, ReplayConfig, Transition};
//! use rand::SeedableRng;
//!
//! // DQN with PER and 3-step returns (docs/papers.md §4: α 0.6, β 0.4).
//! let cfg = ReplayConfig::new(10_000, 4, 1); // a discrete action is one f32
//! let mut buf = Prioritized::new(cfg, PerConfig::default())?
//!     .with_n_step(NStep::new(3, 0.9)?);
//! for t in 0..100 {
//!     let s = [t as f32; 4];
//!     let s2 = [t as f32 + 1.0; 4];
//!     buf.push(&Transition::new(&s, &[(t % 6) as f32], -1.0, &s2, t % 25 == 24, false))?;
//! }
//! let mut batch = Batch::for_config(&cfg, 32);
//! let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
//! buf.sample_into(&mut batch, &mut rng)?;
//! // y = rewards[i] + discounts[i] * max_a Q'(next_obs row i, a); loss weighted by weights[i].
//! for i in 0..batch.len() {
//!     let n = batch.n_steps()[i] as i32;
//!     let bootstrap = if batch.terminated()[i] == 1.0 { 0.0 } else { 0.9f32.powi(n) };
//!     assert!((batch.discounts()[i] - bootstrap).abs() < 1e-6);
//! }
//! let td_errors = vec![0.3f32; 32];
//! buf.update_priorities(&batch, &td_errors)?;
//!
//! // Checkpoint and resume.
//! let restored = Prioritized::from_bytes(&buf.to_bytes())?;
//! assert_eq!(restored, buf);
//! # Ok::<(), kestrel_replay::ReplayError>(())
//! ```
//!
//! ## Equations
//!
//! Prioritized replay (Schaul et al. 2016, eqs. 1–2; docs/papers.md §4):
//!
//! * p_i = (|δ_i| + ε)^α, P(i) = p_i / Σ_k p_k (the power of a batch is taken in
//!   SIMD, within 2e-15 relative of the exact value and with the same bits on every
//!   CPU; exact for α = 0 and α = 1);
//! * stratified sampling: [0, Σp) is cut into m equal segments with one uniform draw each;
//! * w_i = (N·P(i))^−β / max_j w_j, with β annealed linearly from β0 to 1;
//! * a new transition gets the running max priority (1 at the start).
//!
//! I-TD3 (docs/papers.md §1): n_failure = round(β·m), n_success = m − n_failure (the
//! `f64` product, halves rounded up: [`DualGoalConfig::failure_rows`]).
//!
//! n-step / longest n-step (ETGL, docs/papers.md §2, eq. 24), with
//! n = min(n_max, steps to the end of the stored episode):
//! y_t = Σ_{k=0}^{n−1} γ^k r_{t+k} + γ^n (1 − d) Q'(s_{t+n}). See [`nstep`].
//!
//! ## Performance
//!
//! At capacity 10^6, obs 36, act 4, batch 64 (`cargo bench -p kestrel-replay --bench
//! replay`; the figures of one idle 2-core VM, in `BENCHMARKS.md` with the cpprb anchor
//! of the same runs):
//!
//! * prioritized sample + priority update (`per_sample64_update64_1e6`): 9.2–9.5 µs,
//!   cpprb 96 µs;
//! * push (`uniform_push_1e6_full`, `per_push_1e6_full`): 60–75 ns;
//! * uniform sample (`uniform_sample64_1e6`): 3.4 µs, against 2.3 µs for the bare
//!   gather of 64 random 320-byte records (`floor_gather64_320B_1e6`), which no sampler
//!   can beat: at this size a sample is DRAM-bound.
//!
//! These times follow the machine's memory latency. On a VM whose random DRAM access is
//! 2.5–3× slower (AMD EPYC, AVX2 only), PER sample + update took 18.7–32.8 µs against
//! cpprb's 209–326 µs in the same runs (0.07–0.10× in 4 of 5), push 82–158 ns, and the
//! uniform sample 8.2–9.0 µs against a floor of 5.7–6.8 µs: compare with the anchor and
//! the floor bench of the same run, not with absolute numbers.
//!
//! ## Bugs that cannot happen here
//!
//! Each has a regression test (named in parentheses).
//!
//! 1. **Index ≥ size or an empty slot from float round-off.** The tree search only
//!    descends into children with positive mass, and a query past the end (round-off, or
//!    u ≥ total, which always selects the last positive leaf) takes the last positive
//!    child; leaves past the buffer's length have zero mass, so they are unreachable
//!    (`round_off_never_leaves_the_positive_leaves`, `never_returns_empty_slots`,
//!    `issue21_6_query_at_total_selects_last_positive_leaf`).
//! 2. **A zero-priority item sampled.** Only a child with positive mass can be chosen,
//!    at every level: a group's prefix sums are formed in order, so a zero child's sum
//!    equals its predecessor's exactly and its range is empty, whatever the rounding
//!    (`zero_leaves_are_never_found`, `zero_priority_never_sampled`,
//!    `select_versions_agree`).
//! 3. **The last leaf never sampled.** Capacities need not be powers of two; the padded
//!    tail of the tree is zero and the last real leaf owns the top of the range
//!    (`last_leaf_is_sampled`).
//! 4. **Capacity 1** works for trees and every buffer (`capacity_one`).
//! 5. **NaN, infinite or negative priorities** are errors, checked for the whole batch
//!    before any is applied, in every buffer (a uniform DualGoal success side too)
//!    (`bad_priorities_are_errors`, `bad_values_are_errors`,
//!    `issue21_1_dual_goal_uniform_rejects_non_finite_td_errors`).
//! 6. **Stale priority updates.** Every sampled row carries the generation stamp of its
//!    slot; an update whose slot has been overwritten since is ignored
//!    (`stale_updates_are_ignored`).
//! 7. **Drift of the total.** Inner nodes are recomputed from their children in `f64` on
//!    every update (never incremented by deltas), so the tree is a pure function of its
//!    leaves and no error accumulates (`totals_match_brute_force`).
//! 8. **n-step targets crossing an episode or the write head.** A step's successor is
//!    used only if its stamp is the next one and its episode id is the same; terminals
//!    zero the bootstrap and truncations keep it (`n_step_matches_brute_force`).
//! 9. **NaN entering the buffer.** Non-finite observations, actions or rewards are
//!    rejected at push (`push_rejects_bad_input`).
//! 10. **Corrupt checkpoints.** Dumps carry a checksum, and every length and invariant is
//!     checked on load (`roundtrip_and_corruption`).
//! 11. **An update from a batch this buffer did not sample.** Every buffer instance has
//!     an id, stamped into the batches it fills; a fresh batch, one whose last sample
//!     failed, or one from another buffer (or a clone, or a restored dump) is an error,
//!     and so is a slot out of range (`issue21_2_batches_carry_their_source`,
//!     `class2_batch_provenance_in_every_buffer`).
//! 12. **A total that overflows.** Priorities above `f64::MAX / (2 · capacity)` are
//!     errors, so no sum in the tree can reach +∞ (`issue21_3_total_never_overflows`).
//! 13. **Tiny priorities collapsing.** A total below the normal range is sampled in
//!     units of the smallest subnormal, exactly in proportion, and IS weights whose ratio
//!     is below f32's range are taken in f64 (`issue21_4_…`, `issue21_5_…`).
//!
//! The models behind these claims are in `tests/models.rs`: one property test per buffer
//! type, over random op sequences with extreme and non-finite values.
#![warn(missing_docs)]

mod codec;
pub mod dual;
pub mod error;
pub mod frames;
pub mod nstep;
mod pow;
pub mod prioritized;
pub mod storage;
pub mod tree;
pub mod uniform;

pub use dual::{DualGoal, DualGoalConfig, DualGoalCounts, SuccessSampling, Window};
pub use error::ReplayError;
pub use frames::{FrameLayout, FrameReplay, QUANT_ERROR_BOUND};
pub use nstep::{NStep, NStepTarget};
pub use prioritized::{PerConfig, Prioritized, WeightNorm};
pub use storage::{Batch, Part, ReplayConfig, Storage, Stored, Transition};
pub use tree::{MinTree, SumTree};
pub use uniform::Uniform;
