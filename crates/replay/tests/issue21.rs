//! Regression tests for the six failures of issue 21, found by an outside black-box
//! suite. Each failed on the code before the fix (see the commit that added this file).

use kestrel_replay::{
    Batch, DualGoal, DualGoalConfig, PerConfig, Prioritized, ReplayConfig, ReplayError, SumTree,
    Transition,
};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

fn step(o: &[f32], terminated: bool) -> Transition<'_> {
    Transition {
        obs: o,
        action: &[0.0],
        reward: 1.0,
        next_obs: o,
        terminated,
        truncated: false,
    }
}

fn per(alpha: f64, eps: f64, beta0: f64) -> PerConfig {
    PerConfig {
        alpha,
        eps,
        beta0,
        beta_steps: u64::MAX,
        ..PerConfig::default()
    }
}

fn prioritized(cap: usize, n: usize, cfg: PerConfig) -> Prioritized {
    let mut b = Prioritized::new(ReplayConfig::new(cap, 1, 1), cfg).unwrap();
    for i in 0..n {
        b.push(&step(&[i as f32], false)).unwrap();
    }
    b
}

fn set_all(b: &mut Prioritized, ps: &[f64]) {
    for (i, &p) in ps.iter().enumerate() {
        let st = b.storage().stamp(i).unwrap();
        assert!(b.set_priority(i, st, p).unwrap());
    }
}

/// Draw counts per slot over `rounds` batches of `m`.
fn counts(b: &mut Prioritized, m: usize, rounds: usize, seed: u64) -> Vec<u64> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut batch = Batch::new(m, 1, 1);
    let mut c = vec![0u64; b.len()];
    for _ in 0..rounds {
        b.sample_into(&mut batch, &mut rng).unwrap();
        for &i in batch.indices() {
            c[i] += 1;
        }
    }
    c
}

/// Pearson chi-square of `counts` against probabilities proportional to `p`.
fn chi2(counts: &[u64], p: &[f64]) -> f64 {
    let draws: u64 = counts.iter().sum();
    let total: f64 = p.iter().sum();
    counts
        .iter()
        .zip(p)
        .map(|(&c, &pi)| {
            let e = draws as f64 * pi / total;
            (c as f64 - e).powi(2) / e
        })
        .sum()
}

/// 1. A non-finite TD error is an error in every buffer, also when DualGoal's success
///    side is uniform and no priority is kept.
#[test]
fn issue21_1_dual_goal_uniform_rejects_non_finite_td_errors() {
    let mut b = DualGoal::new(DualGoalConfig::gdrb(10, 2, 1)).unwrap();
    for success in [true, false] {
        for t in 0..3 {
            b.push(&step(&[t as f32, 0.0], t == 2)).unwrap();
        }
        b.end_episode(success);
    }
    let mut batch = Batch::new(4, 2, 1);
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    b.sample_into(&mut batch, &mut rng).unwrap();
    for bad in [f32::NAN, f32::INFINITY, f32::NEG_INFINITY] {
        let r = b.update_priorities(&batch, &[bad, 1.0, 1.0, 1.0]);
        assert!(r.is_err(), "{bad}: {r:?}");
        let msg = r.unwrap_err().to_string();
        assert!(msg.contains("row 0"), "{msg}");
    }
    assert_eq!(b.update_priorities(&batch, &[1.0; 4]), Ok(0));
}

/// 2. A batch that was never sampled, or was sampled from another buffer, is an error,
///    and so is a single update of an out-of-range slot.
#[test]
fn issue21_2_batches_carry_their_source() {
    let mut a = prioritized(8, 4, PerConfig::default());
    let before = a.priority(0);
    let fresh = Batch::new(3, 1, 1);
    let r = a.update_priorities(&fresh, &[5.0; 3]);
    assert!(r.is_err(), "{r:?}");
    assert_eq!(a.priority(0), before);

    // Same config, same push count: stamps agree, but the batch is not this buffer's.
    let mut other = prioritized(8, 4, PerConfig::default());
    let mut batch = Batch::new(3, 1, 1);
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    other.sample_into(&mut batch, &mut rng).unwrap();
    let total = a.total_priority();
    let r = a.update_priorities(&batch, &[5.0; 3]);
    assert!(r.is_err(), "{r:?}");
    assert_eq!(a.total_priority(), total);
    assert_eq!(other.update_priorities(&batch, &[5.0; 3]), Ok(3));

    assert!(matches!(
        a.update_priority(100, 0, 1.0),
        Err(ReplayError::IndexOutOfRange { index: 100, .. })
    ));
    assert!(matches!(
        a.set_priority(4, 0, 1.0),
        Err(ReplayError::IndexOutOfRange { index: 4, .. })
    ));
}

/// 3. Priorities whose sum would overflow are rejected, or sampling stays proportional.
#[test]
fn issue21_3_total_never_overflows() {
    let mut b = prioritized(2, 2, per(1.0, 0.0, 0.4));
    for slot in 0..2 {
        let st = b.storage().stamp(slot).unwrap();
        let _ = b.set_priority(slot, st, f64::MAX / 1.5);
    }
    assert!(b.total_priority().is_finite(), "{}", b.total_priority());
    let p = [b.priority(0).unwrap(), b.priority(1).unwrap()];
    let c = counts(&mut b, 2, 1000, 2);
    // 1 dof, p = 0.001: 10.83.
    assert!(chi2(&c, &p) < 10.83, "counts {c:?} for priorities {p:?}");
}

/// 4. Subnormal priorities are sampled in proportion, not all from slot 0.
#[test]
fn issue21_4_subnormal_priorities_sample_proportionally() {
    let mut b = prioritized(4, 4, per(1.0, 0.0, 0.4));
    let p: Vec<f64> = (1..=4).map(|k| 5e-324 * f64::from(k)).collect();
    set_all(&mut b, &p);
    let c = counts(&mut b, 64, 200, 3);
    // 3 dof, p = 0.001: 16.27.
    assert!(chi2(&c, &p) < 16.27, "counts {c:?}");
}

/// 5. IS weights keep their f64 range before they are rounded to f32.
#[test]
fn issue21_5_tiny_weights_do_not_flush_to_zero() {
    let mut b = prioritized(2, 2, per(1.0, 0.0, 0.5));
    set_all(&mut b, &[1e-30, 1e30]);
    let mut batch = Batch::new(8, 1, 1);
    let mut rng = ChaCha8Rng::seed_from_u64(4);
    b.sample_into(&mut batch, &mut rng).unwrap();
    for (&i, &w) in batch.indices().iter().zip(batch.weights()) {
        let expect = if i == 0 { 1.0 } else { 1e-30 };
        assert!(
            (f64::from(w) - expect).abs() <= 1e-6 * expect,
            "slot {i}: {w}"
        );
    }
}

/// 6. A query at (or above) the total selects the last positive leaf, as documented.
#[test]
fn issue21_6_query_at_total_selects_last_positive_leaf() {
    let mut t = SumTree::new(8).unwrap();
    t.set(0, 1e8).unwrap();
    for i in 1..8 {
        t.set(i, 1e-8).unwrap();
    }
    assert_eq!(t.find(t.total()), Some(7));
    assert_eq!(t.find(t.total() * (1.0 + 1e-15)), Some(7));
    assert_eq!(t.find(f64::INFINITY), Some(7));
    let mut us = [t.total(), f64::MAX, 0.0];
    let mut out = [0; 3];
    t.find_many(&mut us, &mut out).unwrap();
    assert_eq!(out, [7, 7, 0]);
}
