//! One property test per buffer type (issue 21): random push / sample / update /
//! checkpoint sequences, with extreme and non-finite values, against brute-force models.
//! Every error must leave the buffer unchanged, and nothing may panic.

use kestrel_replay::{
    Batch, DualGoal, DualGoalConfig, Part, PerConfig, Prioritized, ReplayConfig, ReplayError,
    SuccessSampling, Transition, Uniform, WeightNorm, Window,
};
use proptest::prelude::*;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

/// Observation or reward values: tame, extreme, subnormal, or not finite.
fn value() -> impl Strategy<Value = f32> {
    prop_oneof![
        8 => -100.0f32..100.0,
        1 => Just(f32::MAX),
        1 => Just(-f32::MAX),
        1 => Just(1e-45f32),
        1 => Just(f32::NAN),
        1 => Just(f32::INFINITY),
        1 => Just(f32::NEG_INFINITY),
    ]
}

/// TD errors: tame, zero, huge, subnormal, or not finite.
fn td() -> impl Strategy<Value = f32> {
    prop_oneof![
        10 => -5.0f32..5.0,
        1 => Just(0.0f32),
        1 => Just(1e38f32),
        1 => Just(f32::MAX),
        1 => Just(1e-45f32),
        1 => Just(f32::NAN),
        1 => Just(f32::INFINITY),
    ]
}

/// Raw priorities: tame, zero, subnormal, huge (some above any buffer's limit), invalid.
fn raw_priority() -> impl Strategy<Value = f64> {
    prop_oneof![
        6 => 0.0f64..10.0,
        1 => Just(0.0),
        1 => Just(-0.0),
        1 => Just(5e-324),
        1 => Just(1e-300),
        1 => Just(1e300),
        1 => Just(f64::MAX / 1.5),
        1 => Just(f64::NAN),
        1 => Just(-1.0),
        1 => Just(f64::INFINITY),
    ]
}

#[derive(Debug, Clone)]
enum Op {
    Push(f32, f32, u8),
    EndEpisode(bool),
    Sample,
    Update(Vec<f32>),
    SetRaw(usize, bool, f64),
    Foreign,
    Checkpoint,
}

fn ops() -> impl Strategy<Value = Vec<Op>> {
    let op = prop_oneof![
        6 => (value(), value(), 0u8..10).prop_map(|(o, r, f)| Op::Push(o, r, f)),
        1 => any::<bool>().prop_map(Op::EndEpisode),
        3 => Just(Op::Sample),
        3 => prop::collection::vec(td(), 6).prop_map(Op::Update),
        2 => (0usize..40, any::<bool>(), raw_priority()).prop_map(|(s, l, p)| Op::SetRaw(s, l, p)),
        1 => Just(Op::Foreign),
        1 => Just(Op::Checkpoint),
    ];
    prop::collection::vec(op, 1..150)
}

const M: usize = 6;

fn transition(o: &[f32; 1], r: f32, flags: u8) -> Transition<'_> {
    Transition::new(o, &[0.5], r, o, flags == 0, flags == 1)
}

fn finite(o: f32, r: f32) -> bool {
    o.is_finite() && r.is_finite()
}

/// The model of a stored slot: observation, reward, stamp.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Row {
    obs: f32,
    reward: f32,
    stamp: u64,
}

/// A brute-force ring: `rows[slot]`, the push counter, and the write head.
#[derive(Debug, Default)]
struct Ring {
    cap: usize,
    rows: Vec<Row>,
    pushes: u64,
}

impl Ring {
    fn push(&mut self, obs: f32, reward: f32) -> usize {
        let slot = (self.pushes % self.cap as u64) as usize;
        let row = Row {
            obs,
            reward,
            stamp: self.pushes,
        };
        if slot == self.rows.len() {
            self.rows.push(row);
        } else {
            self.rows[slot] = row;
        }
        self.pushes += 1;
        slot
    }
}

/// The weight a row with priority `p` should get, normalized by `p_norm`, in f64.
fn weight(p_norm: f64, p: f64, beta: f64) -> f64 {
    (beta * (p_norm.ln() - p.ln())).exp()
}

fn close_weight(w: f32, e: f64) -> bool {
    (f64::from(w) - e).abs() <= 2e-5 * e + 1e-44
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(48))]

    /// Uniform: every sampled row is the model's row of that slot; bad pushes change
    /// nothing; a dump restores an equal buffer that samples identically.
    #[test]
    fn uniform_matches_ring_model(ops in ops(), cap in 1usize..30, replacement in any::<bool>(), seed in any::<u64>()) {
        let cfg = ReplayConfig::new(cap, 1, 1);
        let mut buf = Uniform::new(cfg).unwrap().with_replacement(replacement);
        let mut ring = Ring { cap, ..Ring::default() };
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut batch = Batch::new(M, 1, 1);
        for op in &ops {
            match *op {
                Op::Push(o, r, f) => {
                    let res = buf.push(&transition(&[o], r, f));
                    if finite(o, r) {
                        prop_assert_eq!(res, Ok(ring.push(o, r)));
                    } else {
                        prop_assert!(matches!(res, Err(ReplayError::NonFinite { .. })), "{:?}", res);
                    }
                }
                Op::EndEpisode(_) => buf.end_episode(),
                Op::Sample => match buf.sample_into(&mut batch, &mut rng) {
                    Ok(()) => {
                        let mut seen = Vec::new();
                        for row in 0..M {
                            let slot = batch.indices()[row];
                            prop_assert!(slot < ring.rows.len());
                            let want = ring.rows[slot];
                            prop_assert_eq!(batch.obs_row(row), &[want.obs][..]);
                            prop_assert_eq!(batch.rewards()[row], want.reward);
                            prop_assert_eq!(batch.stamps()[row], want.stamp);
                            prop_assert_eq!(batch.weights()[row], 1.0);
                            seen.push(slot);
                        }
                        if !replacement {
                            seen.sort_unstable();
                            seen.dedup();
                            prop_assert_eq!(seen.len(), M);
                        }
                    }
                    Err(ReplayError::Empty) => prop_assert!(ring.rows.is_empty()),
                    Err(ReplayError::NotEnoughItems { .. }) => prop_assert!(!replacement && ring.rows.len() < M),
                    Err(e) => prop_assert!(false, "unexpected {}", e),
                },
                Op::Checkpoint => {
                    let back = Uniform::from_bytes(&buf.to_bytes()).unwrap();
                    prop_assert_eq!(&back, &buf);
                    let (mut r1, mut r2) = (rng.clone(), rng.clone());
                    let (mut b1, mut b2) = (Batch::new(M, 1, 1), Batch::new(M, 1, 1));
                    prop_assert_eq!(buf.sample_into(&mut b1, &mut r1).is_ok(), back.sample_into(&mut b2, &mut r2).is_ok());
                    prop_assert_eq!(b1, b2);
                    buf = back;
                }
                Op::Update(_) | Op::SetRaw(..) | Op::Foreign => {}
            }
            prop_assert_eq!(buf.len(), ring.rows.len());
            prop_assert_eq!(buf.storage().pushed(), ring.pushes);
        }
    }
}

/// The PER model: a priority and a stamp per slot, the running max.
struct PerModel {
    ring: Ring,
    p: Vec<f64>,
    max_p: f64,
    alpha: f64,
    eps: f64,
}

impl PerModel {
    fn priority_of(&self, td: f32) -> f64 {
        (f64::from(td).abs() + self.eps).powf(self.alpha)
    }

    fn min_positive(&self) -> Option<f64> {
        let m = self
            .p
            .iter()
            .copied()
            .filter(|&p| p > 0.0)
            .fold(f64::INFINITY, f64::min);
        (m < f64::INFINITY).then_some(m)
    }
}

/// Whether a priority is within 1e-12 relative of the model's (the buffer's power is
/// within (|α ln x| + 4) · 2^-52 of the exact one: 1.6e-13 at α = 8, x = 3.4e38).
fn close(got: Option<f64>, want: f64) -> bool {
    got.is_some_and(|g| g == want || (g - want).abs() <= 1e-12 * want)
}

/// What the last `sample_into` left in the test's batch, as the buffer will see it.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Held {
    Unsampled,
    Sampled,
    /// Sampled from the buffer this one was restored from.
    Foreign,
}

impl Held {
    fn error(self) -> Option<ReplayError> {
        match self {
            Held::Unsampled => Some(ReplayError::UnsampledBatch),
            Held::Foreign => Some(ReplayError::ForeignBatch),
            Held::Sampled => None,
        }
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(48))]

    /// Prioritized: priorities, running max, smallest positive priority and total equal
    /// the model after every op; every error (non-finite or overflowing values, foreign
    /// or unsampled batches, out-of-range slots) applies nothing; sampled rows have
    /// positive model priority and the model's IS weights; dumps restore exactly.
    #[test]
    fn prioritized_matches_model(
        ops in ops(),
        cap in 1usize..30,
        alpha in prop_oneof![Just(0.0f64), Just(0.6), Just(1.0), Just(8.0)],
        eps in prop_oneof![Just(0.0f64), Just(1e-6)],
        batch_max in any::<bool>(),
        seed in any::<u64>(),
    ) {
        let norm = if batch_max { WeightNorm::BatchMax } else { WeightNorm::BufferMax };
        let cfg = PerConfig { alpha, eps, beta0: 0.4, beta_steps: 20, weight_norm: norm };
        let mut buf = Prioritized::new(ReplayConfig::new(cap, 1, 1), cfg).unwrap();
        let limit = buf.priority_limit();
        prop_assert_eq!(limit, f64::MAX / (2.0 * cap as f64));
        let mut m = PerModel { ring: Ring { cap, ..Ring::default() }, p: Vec::new(), max_p: 1.0, alpha, eps };
        let mut other = Prioritized::new(ReplayConfig::new(cap, 1, 1), cfg).unwrap();
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut batch = Batch::new(M, 1, 1);
        let mut held = Held::Unsampled;
        for op in &ops {
            match op {
                &Op::Push(o, r, f) => {
                    let res = buf.push(&transition(&[o], r, f));
                    other.push(&transition(&[0.0], 0.0, 9)).unwrap();
                    if finite(o, r) {
                        let slot = m.ring.push(o, r);
                        prop_assert_eq!(res, Ok(slot));
                        if slot == m.p.len() { m.p.push(0.0); }
                        m.p[slot] = m.max_p;
                    } else {
                        prop_assert!(res.is_err());
                    }
                }
                &Op::EndEpisode(_) => buf.end_episode(),
                Op::Sample => {
                    let beta = buf.beta();
                    match buf.sample_into(&mut batch, &mut rng) {
                        Ok(()) => {
                            held = Held::Sampled;
                            let p_norm = match norm {
                                WeightNorm::BufferMax => m.min_positive().unwrap(),
                                WeightNorm::BatchMax => batch.indices().iter().map(|&i| m.p[i]).fold(f64::INFINITY, f64::min),
                            };
                            for row in 0..M {
                                let i = batch.indices()[row];
                                prop_assert!(i < m.p.len());
                                prop_assert!(m.p[i] > 0.0, "zero-priority slot {} sampled", i);
                                prop_assert_eq!(batch.stamps()[row], m.ring.rows[i].stamp);
                                prop_assert_eq!(batch.obs_row(row), &[m.ring.rows[i].obs][..]);
                                let w = batch.weights()[row];
                                let e = weight(p_norm, m.p[i], beta);
                                prop_assert!(close_weight(w, e), "row {}: weight {} vs {}", row, w, e);
                            }
                        }
                        Err(ReplayError::Empty) => { held = Held::Unsampled; prop_assert!(m.p.is_empty()); }
                        Err(ReplayError::ZeroTotalPriority { .. }) => { held = Held::Unsampled; prop_assert!(m.min_positive().is_none()); }
                        Err(e) => prop_assert!(false, "unexpected {}", e),
                    }
                }
                Op::Update(tds) => {
                    let res = buf.update_priorities(&batch, tds);
                    if let Some(e) = held.error() {
                        prop_assert_eq!(res, Err(e));
                        continue;
                    }
                    let bad_td = tds.iter().position(|t| !t.is_finite());
                    let ps: Vec<f64> = tds.iter().map(|&t| m.priority_of(t)).collect();
                    if let Some(row) = bad_td {
                        prop_assert!(matches!(res, Err(ReplayError::NonFiniteTdError { at: "batch row", index, value }) if index == row && value.to_bits() == tds[row].to_bits()), "{:?}", res);
                    } else if let Some(row) = ps.iter().position(|&p| p > limit * (1.0 + 1e-12)) {
                        prop_assert!(matches!(res, Err(ReplayError::PriorityTooLarge { index, .. }) if index == row), "{:?}", res);
                    } else if ps.iter().all(|&p| p < limit * (1.0 - 1e-12)) {
                        let mut applied = 0;
                        for row in 0..M {
                            let i = batch.indices()[row];
                            if m.ring.rows[i].stamp == batch.stamps()[row] {
                                m.p[i] = ps[row];
                                m.max_p = m.max_p.max(ps[row]);
                                applied += 1;
                            }
                        }
                        prop_assert_eq!(res, Ok(applied));
                    } else {
                        // A priority within rounding of the limit: either answer, as
                        // long as the checks below still hold.
                        prop_assume!(false);
                    }
                }
                &Op::SetRaw(s, live, p) => {
                    let slot = if m.p.is_empty() { s } else { s % (m.p.len() + 2) };
                    let stamp = if live && slot < m.p.len() { m.ring.rows[slot].stamp } else { u64::MAX };
                    let res = buf.set_priority(slot, stamp, p);
                    if !(p.is_finite() && p >= 0.0) {
                        prop_assert!(matches!(res, Err(ReplayError::InvalidPriority { .. })), "{:?}", res);
                    } else if p > limit {
                        prop_assert!(matches!(res, Err(ReplayError::PriorityTooLarge { .. })), "{:?}", res);
                    } else if slot >= m.p.len() {
                        prop_assert_eq!(res, Err(ReplayError::IndexOutOfRange { index: slot, len: m.p.len() }));
                    } else {
                        prop_assert_eq!(res, Ok(stamp != u64::MAX));
                        if stamp != u64::MAX {
                            m.p[slot] = p + 0.0;
                            m.max_p = m.max_p.max(p);
                        }
                    }
                }
                Op::Foreign => {
                    let mut b = Batch::new(M, 1, 1);
                    if other.sample_into(&mut b, &mut rng).is_ok() {
                        prop_assert_eq!(buf.update_priorities(&b, &[1.0; M]), Err(ReplayError::ForeignBatch));
                    }
                    prop_assert_eq!(buf.update_priorities(&Batch::new(M, 1, 1), &[1.0; M]), Err(ReplayError::UnsampledBatch));
                }
                Op::Checkpoint => {
                    let back = Prioritized::from_bytes(&buf.to_bytes()).unwrap();
                    prop_assert_eq!(&back, &buf);
                    buf = back;
                    if held == Held::Sampled {
                        held = Held::Foreign;
                    }
                    if let Some(e) = held.error() {
                        prop_assert_eq!(buf.update_priorities(&batch, &[1.0; M]), Err(e));
                    }
                }
            }
            let total: f64 = m.p.iter().sum();
            prop_assert!(buf.total_priority().is_finite());
            prop_assert!((buf.total_priority() - total).abs() <= 1e-9 * total, "total {} vs {}", buf.total_priority(), total);
            for (i, &p) in m.p.iter().enumerate() {
                prop_assert!(close(buf.priority(i), p), "slot {}: {:?} vs {}", i, buf.priority(i), p);
            }
            prop_assert!(close(Some(buf.max_priority()), m.max_p));
            match (buf.min_priority(), m.min_positive()) {
                (None, None) => {}
                (Some(a), Some(b)) => prop_assert!(close(Some(a), b)),
                (a, b) => prop_assert!(false, "min priority {:?} vs {:?}", a, b),
            }
        }
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(48))]

    /// DualGoal, both success samplings: the counts add up; rows come from the side they
    /// name, with the stored data; a priority update equals the brute-force update of a
    /// snapshot (success rows only, stale rows skipped, last write wins) and any error
    /// leaves every priority as it was; a dump restores both sides and the window.
    #[test]
    fn dual_goal_matches_model(
        ops in ops(),
        cap in 1usize..25,
        alpha in 0usize..6,
        per in any::<bool>(),
        beta in prop_oneof![Just(0.0f64), Just(0.5), Just(1.0), 0.0f64..1.0],
        seed in any::<u64>(),
    ) {
        let pc = PerConfig { alpha: 1.0, eps: 0.0, ..PerConfig::default() };
        let cfg = DualGoalConfig {
            success_capacity: cap,
            failure_capacity: cap + 3,
            obs_dim: 1,
            act_dim: 1,
            window: if alpha == 5 { Window::Episode } else { Window::Steps(alpha) },
            failure_ratio: beta,
            success_sampling: if per { SuccessSampling::Prioritized(pc) } else { SuccessSampling::Uniform },
        };
        let mut buf = DualGoal::new(cfg).unwrap();
        let mut other = DualGoal::new(cfg).unwrap();
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut batch = Batch::new(M, 1, 1);
        let mut held = Held::Unsampled;
        let mut pushed = 0u64;
        let prios = |b: &DualGoal| -> Vec<Option<f64>> { (0..b.success().len()).map(|i| b.priority(i)).collect() };
        for op in &ops {
            match op {
                &Op::Push(o, r, f) => {
                    let res = buf.push(&transition(&[o], r, f));
                    other.push(&transition(&[0.0], 0.0, 9)).unwrap();
                    prop_assert_eq!(res.is_ok(), finite(o, r));
                    pushed += u64::from(res.is_ok());
                }
                &Op::EndEpisode(s) => { buf.end_episode(s); other.end_episode(s); }
                Op::Sample => match buf.sample_into(&mut batch, &mut rng) {
                    Ok(()) => {
                        held = Held::Sampled;
                        let both = !buf.success().is_empty() && !buf.failure().is_empty();
                        let fails = batch.parts().iter().filter(|&&p| p == Part::Failure).count();
                        if both { prop_assert_eq!(fails, cfg.failure_rows(M)); }
                        for row in 0..M {
                            let part = batch.parts()[row];
                            let side = if part == Part::Failure { buf.failure() } else { buf.success() };
                            let slot = batch.indices()[row];
                            let st = side.get(slot);
                            prop_assert!(st.is_some(), "row {} slot {} of {:?}", row, slot, part);
                            let st = st.unwrap();
                            prop_assert_eq!(batch.obs_row(row), st.transition.obs);
                            prop_assert_eq!(batch.stamps()[row], st.stamp);
                            let w = batch.weights()[row];
                            prop_assert!(w.is_finite() && (0.0..=1.0).contains(&w), "weight {}", w);
                            if part == Part::Failure || !per { prop_assert_eq!(w, 1.0); }
                            if part == Part::Success && per { prop_assert!(buf.priority(slot).unwrap() > 0.0); }
                        }
                    }
                    Err(ReplayError::Empty) => { held = Held::Unsampled; prop_assert!(buf.is_empty()); }
                    Err(ReplayError::ZeroTotalPriority { .. }) => { held = Held::Unsampled; prop_assert!(per && buf.min_priority().is_none()); }
                    Err(e) => prop_assert!(false, "unexpected {}", e),
                },
                Op::Update(tds) => {
                    let before = prios(&buf);
                    let res = buf.update_priorities(&batch, tds);
                    if let Some(e) = held.error() {
                        prop_assert_eq!(res, Err(e));
                    } else if let Some(row) = tds.iter().position(|t| !t.is_finite()) {
                        prop_assert!(matches!(res, Err(ReplayError::NonFiniteTdError { at: "batch row", index, value }) if index == row && value.to_bits() == tds[row].to_bits()), "{:?}", res);
                    } else if per {
                        // α = 1, ε = 0: the priority is |δ| (always below the limit).
                        let mut want = before.clone();
                        let mut applied = 0;
                        for row in 0..M {
                            let slot = batch.indices()[row];
                            if batch.parts()[row] == Part::Success && buf.success().stamp(slot) == Some(batch.stamps()[row]) {
                                want[slot] = Some(f64::from(tds[row].abs()));
                                applied += 1;
                            }
                        }
                        prop_assert_eq!(res, Ok(applied));
                        prop_assert_eq!(prios(&buf), want);
                        continue;
                    } else {
                        prop_assert_eq!(res, Ok(0));
                    }
                    prop_assert_eq!(prios(&buf), before);
                }
                Op::SetRaw(..) => {}
                Op::Foreign => {
                    let mut b = Batch::new(M, 1, 1);
                    if other.sample_into(&mut b, &mut rng).is_ok() {
                        prop_assert_eq!(buf.update_priorities(&b, &[1.0; M]), Err(ReplayError::ForeignBatch));
                    }
                }
                Op::Checkpoint => {
                    let back = DualGoal::from_bytes(&buf.to_bytes()).unwrap();
                    prop_assert_eq!(back.counts(), buf.counts());
                    prop_assert_eq!(back.success(), buf.success());
                    prop_assert_eq!(back.failure(), buf.failure());
                    prop_assert_eq!(back.window_len(), buf.window_len());
                    prop_assert_eq!(prios(&back), prios(&buf));
                    buf = back;
                    if held == Held::Sampled {
                        held = Held::Foreign;
                    }
                    if let Some(e) = held.error() {
                        prop_assert_eq!(buf.update_priorities(&batch, &[1.0; M]), Err(e));
                    }
                }
            }
            let c = buf.counts();
            prop_assert_eq!(c.pushed, pushed);
            prop_assert_eq!(c.pushed, c.in_window + c.to_success + c.to_failure);
            prop_assert_eq!(c.in_window as usize, buf.window_len());
            if per {
                let ps: Vec<f64> = prios(&buf).into_iter().map(Option::unwrap).collect();
                let min = ps.iter().copied().filter(|&p| p > 0.0).fold(f64::INFINITY, f64::min);
                prop_assert_eq!(buf.min_priority(), (min < f64::INFINITY).then_some(min));
            }
        }
    }
}
