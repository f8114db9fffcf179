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

// The rest of each class, found by going through every public entry point that takes a
// float, a batch or an index.

/// Class 2: provenance in every buffer type. A batch from a Uniform, from a clone, from
/// a restored dump, or one whose last sample failed is refused; the buffer's own batch
/// is applied.
#[test]
fn class2_batch_provenance_in_every_buffer() {
    let cfg = ReplayConfig::new(8, 1, 1);
    let mut p = prioritized(8, 6, PerConfig::default());
    let mut u = kestrel_replay::Uniform::new(cfg).unwrap();
    for i in 0..6 {
        u.push(&step(&[i as f32], false)).unwrap();
    }
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let mut batch = Batch::new(4, 1, 1);
    u.sample_into(&mut batch, &mut rng).unwrap();
    assert_eq!(
        p.update_priorities(&batch, &[1.0; 4]),
        Err(ReplayError::ForeignBatch)
    );
    // A clone and a restored dump are other instances.
    p.sample_into(&mut batch, &mut rng).unwrap();
    let mut c = p.clone();
    assert_eq!(c, p, "equality compares contents");
    assert_eq!(
        c.update_priorities(&batch, &[1.0; 4]),
        Err(ReplayError::ForeignBatch)
    );
    let mut r = Prioritized::from_bytes(&p.to_bytes()).unwrap();
    assert_eq!(r, p);
    assert_eq!(
        r.update_priorities(&batch, &[1.0; 4]),
        Err(ReplayError::ForeignBatch)
    );
    assert_eq!(p.update_priorities(&batch, &[1.0; 4]), Ok(4));
    // A failed sample leaves the batch unsampled.
    let mut wrong = prioritized(8, 0, PerConfig::default());
    assert_eq!(
        wrong.sample_into(&mut batch, &mut rng),
        Err(ReplayError::Empty)
    );
    assert_eq!(
        p.update_priorities(&batch, &[1.0; 4]),
        Err(ReplayError::UnsampledBatch)
    );
    // DualGoal, both success samplings.
    for cfg in [
        DualGoalConfig::gdrb(10, 1, 1),
        DualGoalConfig::itd3(10, 1, 1),
    ] {
        let mut d = DualGoal::new(cfg).unwrap();
        let mut e = DualGoal::new(cfg).unwrap();
        for b in [&mut d, &mut e] {
            for t in 0..12 {
                b.push(&step(&[t as f32], t == 11)).unwrap();
            }
            b.end_episode(true);
        }
        assert_eq!(
            d.update_priorities(&Batch::new(4, 1, 1), &[1.0; 4]),
            Err(ReplayError::UnsampledBatch)
        );
        e.sample_into(&mut batch, &mut rng).unwrap();
        assert_eq!(
            d.update_priorities(&batch, &[1.0; 4]),
            Err(ReplayError::ForeignBatch)
        );
        assert!(e.update_priorities(&batch, &[1.0; 4]).is_ok());
    }
}

/// Class 2: index entry points never panic and say what is wrong.
#[test]
fn class2_indices_out_of_range() {
    let p = prioritized(8, 3, PerConfig::default());
    let s = p.storage();
    for slot in [3, 7, 8, usize::MAX] {
        assert_eq!(s.successor(slot), None, "{slot}");
        assert!(s.get(slot).is_none() && s.stamp(slot).is_none());
        assert_eq!(p.priority(slot), None);
    }
    let mut t = SumTree::new(3).unwrap();
    assert!(matches!(
        t.set(usize::MAX, 1.0),
        Err(ReplayError::IndexOutOfRange { .. })
    ));
    assert!(Batch::try_new(usize::MAX, 2, 1).is_err());
    // A huge window is valid and reserves nothing up front.
    let mut cfg = DualGoalConfig::itd3(4, 1, 1);
    cfg.window = kestrel_replay::Window::Steps(usize::MAX);
    assert!(DualGoal::new(cfg).is_ok());
}

/// Class 1: non-finite TD errors name the value and the row, in every update path.
#[test]
fn class1_non_finite_td_errors_everywhere() {
    let mut p = prioritized(8, 4, PerConfig::default());
    let mut rng = ChaCha8Rng::seed_from_u64(6);
    let mut batch = Batch::new(3, 1, 1);
    p.sample_into(&mut batch, &mut rng).unwrap();
    let e = p
        .update_priorities(&batch, &[1.0, f32::NEG_INFINITY, 1.0])
        .unwrap_err();
    assert_eq!(e.to_string(), "non-finite TD error -inf at batch row 1");
    let st = p.storage().stamp(2).unwrap();
    let e = p.update_priority(2, st, f32::NAN).unwrap_err();
    assert_eq!(e.to_string(), "non-finite TD error NaN at slot 2");
    for bad in [f64::NAN, f64::INFINITY, -1.0, f64::NEG_INFINITY] {
        assert!(p.set_priority(2, st, bad).is_err(), "{bad}");
    }
}

/// Class 3: a TD error whose priority overflows is an error; so is a raw priority above
/// the limit; the limit itself is accepted and the total stays finite at capacity.
#[test]
fn class3_overflowing_priorities() {
    let mut p = prioritized(4, 4, per(10.0, 0.0, 0.4));
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let mut batch = Batch::new(2, 1, 1);
    p.sample_into(&mut batch, &mut rng).unwrap();
    let e = p.update_priorities(&batch, &[1e38, 1.0]).unwrap_err();
    assert!(
        matches!(e, ReplayError::PriorityTooLarge { index: 0, .. }),
        "{e}"
    );
    let limit = p.priority_limit();
    assert_eq!(limit, f64::MAX / 8.0);
    for slot in 0..4 {
        let st = p.storage().stamp(slot).unwrap();
        assert!(matches!(
            p.set_priority(slot, st, limit * 1.0000001),
            Err(ReplayError::PriorityTooLarge { .. })
        ));
        assert!(p.set_priority(slot, st, limit).unwrap());
    }
    assert!(p.total_priority().is_finite());
    assert_eq!(p.max_priority(), limit);
    // New items at the running max keep it finite too, and sampling is uniform.
    let ps = [1.0; 4]; // equal priorities (the limit itself would overflow the chi-square)
    let c = counts(&mut p, 4, 500, 8);
    assert!(chi2(&c, &ps) < 16.27, "{c:?}");
    let back = Prioritized::from_bytes(&p.to_bytes()).unwrap();
    assert_eq!(back, p);
}

/// Class 3: n-step sums of huge finite rewards saturate instead of becoming ±inf.
#[test]
fn class3_n_step_rewards_stay_finite() {
    let mut u = kestrel_replay::Uniform::new(ReplayConfig::new(4, 1, 1))
        .unwrap()
        .with_n_step(kestrel_replay::NStep::new(3, 1.0).unwrap());
    for _ in 0..4 {
        u.push(&Transition::new(
            &[0.0],
            &[0.0],
            f32::MAX,
            &[0.0],
            false,
            false,
        ))
        .unwrap();
    }
    let mut batch = Batch::new(8, 1, 1);
    u.sample_into(&mut batch, &mut ChaCha8Rng::seed_from_u64(9))
        .unwrap();
    assert!(
        batch.rewards().iter().all(|&r| r == f32::MAX),
        "{:?}",
        batch.rewards()
    );
}

/// Class 3: the β clock saturates instead of overflowing.
#[test]
fn class3_beta_clock_saturates() {
    let mut p = prioritized(4, 4, PerConfig::default());
    p.set_beta_step(u64::MAX);
    let mut batch = Batch::new(2, 1, 1);
    p.sample_into(&mut batch, &mut ChaCha8Rng::seed_from_u64(10))
        .unwrap();
    assert_eq!(p.beta_step(), u64::MAX);
    assert_eq!(p.beta(), 1.0);
}

/// Class 4/5: IS weights of ratios that underflow even in f64 (β small), and subnormal
/// priorities next to normal ones, under both normalizations.
#[test]
fn class5_extreme_weight_ratios() {
    for norm in [
        kestrel_replay::WeightNorm::BufferMax,
        kestrel_replay::WeightNorm::BatchMax,
    ] {
        let mut cfg = per(1.0, 0.0, 0.01);
        cfg.weight_norm = norm;
        let mut p = prioritized(2, 2, cfg);
        set_all(&mut p, &[5e-324, 1e300]);
        assert_eq!(p.min_priority(), Some(5e-324));
        let mut batch = Batch::new(4, 1, 1);
        p.sample_into(&mut batch, &mut ChaCha8Rng::seed_from_u64(11))
            .unwrap();
        for (&i, &w) in batch.indices().iter().zip(batch.weights()) {
            assert_eq!(i, 1);
            // BufferMax: (5e-324 / 1e300)^0.01; BatchMax: every row has p = 1e300.
            let expect = match norm {
                kestrel_replay::WeightNorm::BufferMax => {
                    (0.01 * (5e-324f64.ln() - 1e300f64.ln())).exp()
                }
                kestrel_replay::WeightNorm::BatchMax => 1.0,
            };
            assert!(
                (f64::from(w) - expect).abs() <= 1e-6 * expect,
                "{norm:?}: {w} vs {expect}"
            );
        }
    }
}

/// The API additions: Transition::new, min_priority, weight_beta in every buffer.
#[test]
fn api_rough_edges() {
    let t = Transition::new(&[1.0], &[2.0], 3.0, &[4.0], true, false);
    assert_eq!(
        t,
        Transition {
            obs: &[1.0],
            action: &[2.0],
            reward: 3.0,
            next_obs: &[4.0],
            terminated: true,
            truncated: false
        }
    );
    let mut p = prioritized(4, 0, per(1.0, 0.0, 0.4));
    assert_eq!(p.min_priority(), None);
    p.push(&t).unwrap();
    assert_eq!(p.min_priority(), Some(1.0));
    let st = p.storage().stamp(0).unwrap();
    p.set_priority(0, st, 0.0).unwrap();
    assert_eq!(p.min_priority(), None);
    assert_eq!(p.weight_beta(), Some(p.beta()));
    let u = kestrel_replay::Uniform::new(ReplayConfig::new(4, 1, 1)).unwrap();
    assert_eq!(u.weight_beta(), None);
    let mut d = DualGoal::new(DualGoalConfig::itd3(4, 1, 1)).unwrap();
    assert_eq!(d.weight_beta(), d.beta());
    assert_eq!(d.beta_step(), Some(0));
    d.set_beta_step(100_000);
    assert_eq!(d.weight_beta(), Some(1.0));
    let g = DualGoal::new(DualGoalConfig::gdrb(4, 1, 1)).unwrap();
    assert_eq!(
        (g.weight_beta(), g.beta_step(), g.min_priority()),
        (None, None, None)
    );
}
