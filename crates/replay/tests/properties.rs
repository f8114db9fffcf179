//! Property tests against brute-force models: n-step and longest-n-step targets over
//! random episode streams with terminals, truncations, cuts and ring wrap-around; PER
//! tree totals under random op sequences; DualGoal conservation and batch mix.

use kestrel_replay::{
    Batch, DualGoal, DualGoalConfig, NStep, Part, PerConfig, Prioritized, ReplayConfig,
    ReplayError, SuccessSampling, Transition, Uniform, Window,
};
use proptest::prelude::*;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

/// One step of a generated stream: reward, terminated, truncated, and whether the
/// caller cuts the episode (end_episode without a flag) after it.
#[derive(Debug, Clone, Copy)]
struct Step {
    reward: f32,
    terminated: bool,
    truncated: bool,
    cut: bool,
}

fn step() -> impl Strategy<Value = Step> {
    (-10.0f32..10.0, 0u8..100).prop_map(|(reward, k)| Step {
        reward,
        terminated: k < 8,
        truncated: (8..14).contains(&k),
        cut: (14..18).contains(&k),
    })
}

/// Brute-force n-step target of push number `g` in a stream of `total` pushes.
/// Returns (reward sum, n, discount, terminated, push index whose next_obs bootstraps).
fn brute(
    steps: &[Step],
    episode: &[u64],
    g: usize,
    total: usize,
    n_max: usize,
    gamma: f64,
) -> (f64, u32, f64, bool, usize) {
    let mut sum = 0.0;
    let mut k = 0;
    loop {
        let i = g + k;
        sum += gamma.powi(k as i32) * f64::from(steps[i].reward);
        let n = k + 1;
        if steps[i].terminated {
            return (sum, n as u32, 0.0, true, i);
        }
        let stop =
            steps[i].truncated || n == n_max || i + 1 >= total || episode[i + 1] != episode[i];
        if stop {
            return (sum, n as u32, gamma.powi(n as i32), false, i);
        }
        k += 1;
    }
}

/// Episode ids as the caller sees them: a new episode after a terminal, truncation or cut.
fn episode_ids(steps: &[Step]) -> Vec<u64> {
    let mut ep = 0;
    steps
        .iter()
        .map(|s| {
            let e = ep;
            if s.terminated || s.truncated || s.cut {
                ep += 1;
            }
            e
        })
        .collect()
}

fn obs_of(g: usize) -> [f32; 2] {
    [g as f32, -(g as f32)]
}

fn next_obs_of(g: usize) -> [f32; 2] {
    [g as f32 + 0.5, 7.0]
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]

    /// n-step and longest-n-step targets equal the brute-force reference, for every
    /// stored slot (via `NStep::target`) and for sampled batch rows.
    #[test]
    fn n_step_matches_brute_force(
        steps in prop::collection::vec(step(), 1..300),
        cap in 1usize..80,
        n_max in prop_oneof![1usize..=6, Just(1000usize)],
        gamma in prop_oneof![Just(1.0f32), Just(0.0f32), 0.5f32..1.0],
        seed in any::<u64>(),
    ) {
        let nstep = NStep::new(n_max, gamma).unwrap();
        let mut buf = Uniform::new(ReplayConfig::new(cap, 2, 1)).unwrap().with_n_step(nstep);
        for (g, s) in steps.iter().enumerate() {
            let (o, no) = (obs_of(g), next_obs_of(g));
            let slot = buf.push(&Transition {
                obs: &o, action: &[g as f32], reward: s.reward, next_obs: &no,
                terminated: s.terminated, truncated: s.truncated,
            }).unwrap();
            prop_assert_eq!(slot, g % cap);
            if s.cut {
                buf.end_episode();
            }
        }
        let total = steps.len();
        let episode = episode_ids(&steps);
        let g_of_slot = |slot: usize| -> usize {
            // The newest push with this slot.
            let last = total - 1;
            last - ((last + cap - slot) % cap)
        };
        let tol = |x: f64| 1e-4 * x.abs().max(1.0);
        for slot in 0..buf.len() {
            let g = g_of_slot(slot);
            let (r, n, d, term, last) = brute(&steps, &episode, g, total, n_max, f64::from(gamma));
            let t = nstep.target(buf.storage(), slot).unwrap();
            prop_assert!((f64::from(t.reward) - r).abs() <= tol(r), "slot {} g {}: {} vs {}", slot, g, t.reward, r);
            prop_assert_eq!(t.n, n);
            prop_assert_eq!(t.terminated, term);
            prop_assert!((f64::from(t.discount) - d).abs() <= 1e-5);
            prop_assert_eq!(t.last, last % cap);
            prop_assert!(n as usize <= n_max);
        }
        prop_assert!(nstep.target(buf.storage(), buf.len()).is_none());

        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut batch = Batch::new(16, 2, 1);
        buf.sample_into(&mut batch, &mut rng).unwrap();
        for row in 0..16 {
            let slot = batch.indices()[row];
            let g = g_of_slot(slot);
            let (r, n, d, term, last) = brute(&steps, &episode, g, total, n_max, f64::from(gamma));
            prop_assert_eq!(batch.obs_row(row), &obs_of(g)[..]);
            prop_assert_eq!(batch.action_row(row), &[g as f32][..]);
            prop_assert_eq!(batch.next_obs_row(row), &next_obs_of(last)[..]);
            prop_assert!((f64::from(batch.rewards()[row]) - r).abs() <= tol(r));
            prop_assert_eq!(batch.n_steps()[row], n);
            prop_assert_eq!(batch.terminated()[row], if term { 1.0 } else { 0.0 });
            prop_assert!((f64::from(batch.discounts()[row]) - d).abs() <= 1e-5);
        }
    }
}

#[derive(Debug, Clone)]
enum PerOp {
    Push,
    Sample,
    /// Update the row `r % batch` of the last batch with a TD error.
    UpdateRow(usize, f32),
    /// Update an arbitrary slot with an arbitrary stamp (mostly stale or invalid).
    UpdateRaw(usize, u64, f32),
    /// Set slot's current stamp to priority zero.
    Zero(usize),
}

/// Whether a priority is within 1e-14 relative of the model's (the buffer's `x^α`
/// is within 2e-15 of the exact power; `f64::powf` within 1 ulp).
fn close(got: Option<f64>, want: f64) -> bool {
    got.is_some_and(|g| (g - want).abs() <= 1e-14 * want)
}

fn per_op() -> impl Strategy<Value = PerOp> {
    prop_oneof![
        5 => Just(PerOp::Push),
        2 => Just(PerOp::Sample),
        3 => (0usize..64, -5.0f32..5.0).prop_map(|(r, t)| PerOp::UpdateRow(r, t)),
        1 => (0usize..80, 0u64..300, -5.0f32..5.0).prop_map(|(i, s, t)| PerOp::UpdateRaw(i, s, t)),
        1 => (0usize..80).prop_map(PerOp::Zero),
    ]
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]

    /// After random op sequences, every priority equals a brute-force model (new items
    /// at the running max, stale updates ignored) and the tree total equals its sum.
    #[test]
    fn per_totals_match_model(ops in prop::collection::vec(per_op(), 1..300), cap in 1usize..70, seed in any::<u64>()) {
        let per = PerConfig { alpha: 0.6, eps: 0.01, ..PerConfig::default() };
        let mut buf = Prioritized::new(ReplayConfig::new(cap, 1, 1), per).unwrap();
        let mut model_p: Vec<f64> = Vec::new();
        let mut model_stamp: Vec<u64> = Vec::new();
        let mut max_p = 1.0f64;
        let mut pushes = 0u64;
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut batch = Batch::new(8, 1, 1);
        let mut have_batch = false;
        for op in &ops {
            match *op {
                PerOp::Push => {
                    let o = [pushes as f32];
                    let slot = buf.push(&Transition { obs: &o, action: &[0.0], reward: 0.0, next_obs: &o, terminated: false, truncated: false }).unwrap();
                    if slot == model_p.len() { model_p.push(0.0); model_stamp.push(0); }
                    model_p[slot] = max_p;
                    model_stamp[slot] = pushes;
                    pushes += 1;
                }
                PerOp::Sample => {
                    let total: f64 = model_p.iter().sum();
                    match buf.sample_into(&mut batch, &mut rng) {
                        Ok(()) => {
                            have_batch = true;
                            for row in 0..8 {
                                let i = batch.indices()[row];
                                prop_assert!(i < model_p.len());
                                prop_assert!(model_p[i] > 0.0, "zero-priority slot sampled");
                                prop_assert_eq!(batch.stamps()[row], model_stamp[i]);
                                let w = batch.weights()[row];
                                prop_assert!(w.is_finite() && w > 0.0 && w <= 1.0 + 1e-6);
                            }
                        }
                        Err(ReplayError::Empty) => prop_assert!(model_p.is_empty()),
                        Err(ReplayError::ZeroTotalPriority { .. }) => prop_assert_eq!(total, 0.0),
                        Err(e) => prop_assert!(false, "unexpected {e}"),
                    }
                }
                PerOp::UpdateRow(r, td) => {
                    if have_batch {
                        let row = r % 8;
                        let (slot, stamp) = (batch.indices()[row], batch.stamps()[row]);
                        let applied = buf.update_priority(slot, stamp, td).unwrap();
                        let live = model_stamp[slot] == stamp;
                        prop_assert_eq!(applied, live);
                        if live {
                            let p = (f64::from(td.abs()) + 0.01).powf(0.6);
                            model_p[slot] = p;
                            max_p = max_p.max(p);
                        }
                    }
                }
                PerOp::UpdateRaw(slot, stamp, td) => {
                    let r = buf.update_priority(slot, stamp, td);
                    if slot >= model_p.len() {
                        prop_assert_eq!(r, Err(ReplayError::IndexOutOfRange { index: slot, len: model_p.len() }));
                        continue;
                    }
                    let applied = r.unwrap();
                    let live = model_stamp[slot] == stamp;
                    prop_assert_eq!(applied, live);
                    if live {
                        let p = (f64::from(td.abs()) + 0.01).powf(0.6);
                        model_p[slot] = p;
                        max_p = max_p.max(p);
                    }
                }
                PerOp::Zero(slot) => {
                    if slot < model_p.len() {
                        prop_assert!(buf.set_priority(slot, model_stamp[slot], 0.0).unwrap());
                        model_p[slot] = 0.0;
                    }
                }
            }
            let total: f64 = model_p.iter().sum();
            prop_assert!((buf.total_priority() - total).abs() <= 1e-9 * total.max(1.0));
            for (i, &p) in model_p.iter().enumerate() {
                prop_assert!(close(buf.priority(i), p), "slot {}: {:?} vs {}", i, buf.priority(i), p);
            }
            prop_assert!(close(Some(buf.max_priority()), max_p));
        }
    }
}

/// An episode of the DualGoal test: its length and outcome.
fn episodes() -> impl Strategy<Value = Vec<(u32, bool)>> {
    prop::collection::vec((1u32..40, any::<bool>()), 1..30)
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]

    /// DualGoal never loses or duplicates a transition: with capacities that do not
    /// evict, success ∪ failure ∪ window holds every pushed id exactly once, each on the
    /// side the I-TD3 / GDRB rules give; with small capacities the counts still add up.
    #[test]
    fn dual_goal_conserves_transitions(
        eps in episodes(),
        alpha in 0usize..15,
        whole_episode in any::<bool>(),
        small in any::<bool>(),
        open_tail in 0u32..20,
    ) {
        let total: u32 = eps.iter().map(|e| e.0).sum::<u32>() + open_tail;
        let cap = if small { 1 + (total as usize) / 4 } else { total as usize + 1 };
        let window = if whole_episode { Window::Episode } else { Window::Steps(alpha) };
        let cfg = DualGoalConfig {
            success_capacity: cap,
            failure_capacity: cap,
            obs_dim: 1,
            act_dim: 1,
            window,
            failure_ratio: 0.25,
            success_sampling: SuccessSampling::Prioritized(PerConfig::default()),
        };
        let mut buf = DualGoal::new(cfg).unwrap();
        let mut id = 0u32;
        let mut exp_success: Vec<u32> = Vec::new();
        let mut exp_failure: Vec<u32> = Vec::new();
        for &(len, success) in &eps {
            let start = id;
            for t in 0..len {
                let o = [t as f32];
                buf.push(&Transition { obs: &o, action: &[0.0], reward: id as f32, next_obs: &o, terminated: t + 1 == len, truncated: false }).unwrap();
                id += 1;
            }
            buf.end_episode(success);
            // Brute force of the routing rule.
            let held = match window { Window::Episode => len, Window::Steps(a) => len.min(a as u32) };
            let moved_early = len - held;
            exp_success.extend(start..start + moved_early);
            if success { exp_success.extend(start + moved_early..start + len) } else { exp_failure.extend(start + moved_early..start + len) }
        }
        // An unfinished episode at the end.
        let start = id;
        for t in 0..open_tail {
            let o = [t as f32];
            buf.push(&Transition { obs: &o, action: &[0.0], reward: id as f32, next_obs: &o, terminated: false, truncated: false }).unwrap();
            id += 1;
        }
        let held = match window { Window::Episode => open_tail, Window::Steps(a) => open_tail.min(a as u32) };
        exp_success.extend(start..start + open_tail - held);
        let exp_window: Vec<u32> = (start + open_tail - held..start + open_tail).collect();

        let c = buf.counts();
        prop_assert_eq!(c.pushed, u64::from(total));
        prop_assert_eq!(c.pushed, c.in_window + c.to_success + c.to_failure);
        prop_assert_eq!(c.to_success, exp_success.len() as u64);
        prop_assert_eq!(c.to_failure, exp_failure.len() as u64);
        prop_assert_eq!(c.in_window, exp_window.len() as u64);
        prop_assert_eq!(buf.window_len(), exp_window.len());

        let ids = |s: &kestrel_replay::Storage| -> Vec<u32> {
            let mut v: Vec<u32> = (0..s.len()).map(|i| s.get(i).unwrap().transition.reward as u32).collect();
            v.sort_unstable();
            v
        };
        let newest = |v: &[u32], cap: usize| -> Vec<u32> { v[v.len().saturating_sub(cap)..].to_vec() };
        prop_assert_eq!(ids(buf.success()), newest(&exp_success, cap));
        prop_assert_eq!(ids(buf.failure()), newest(&exp_failure, cap));
        if !small {
            let mut all = ids(buf.success());
            all.extend(ids(buf.failure()));
            all.extend(&exp_window);
            all.sort_unstable();
            prop_assert_eq!(all, (0..total).collect::<Vec<_>>());
        }
    }

    /// Each batch takes exactly round(β·m) failure rows when both sides hold data, all
    /// rows from the other side when one is empty; priority updates touch only success rows.
    #[test]
    fn dual_goal_batch_mix(beta in 0.0f64..=1.0, m in 1usize..100, seed in any::<u64>(), per in any::<bool>()) {
        let mut cfg = DualGoalConfig::itd3(500, 1, 1);
        cfg.failure_ratio = beta;
        if !per {
            cfg.success_sampling = SuccessSampling::Uniform;
        }
        let mut buf = DualGoal::new(cfg).unwrap();
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut batch = Batch::new(m, 1, 1);
        let push_ep = |buf: &mut DualGoal, len: u32, success: bool, id0: f32| {
            for t in 0..len {
                let o = [t as f32];
                buf.push(&Transition { obs: &o, action: &[0.0], reward: id0, next_obs: &o, terminated: false, truncated: false }).unwrap();
            }
            buf.end_episode(success);
        };
        push_ep(&mut buf, 5, false, -1.0);
        buf.sample_into(&mut batch, &mut rng).unwrap();
        prop_assert!(batch.parts().iter().all(|&p| p == Part::Failure));
        push_ep(&mut buf, 30, true, 1.0);
        let expect_fail = (beta * m as f64).round() as usize;
        for _ in 0..5 {
            buf.sample_into(&mut batch, &mut rng).unwrap();
            let fails = batch.parts().iter().filter(|&&p| p == Part::Failure).count();
            prop_assert_eq!(fails, expect_fail);
            for row in 0..m {
                // Rows come from the side they are labelled with (rewards mark the side).
                let from_fail = batch.rewards()[row] < 0.0;
                prop_assert_eq!(from_fail, batch.parts()[row] == Part::Failure);
                prop_assert!(batch.weights()[row] > 0.0 && batch.weights()[row] <= 1.0 + 1e-6);
            }
            let before: Vec<Option<f64>> = (0..buf.success().len()).map(|i| buf.priority(i)).collect();
            let applied = buf.update_priorities(&batch, &vec![2.0; m]).unwrap();
            if per {
                prop_assert_eq!(applied, m - expect_fail);
                let p2 = (2.0f64 + 1e-6).powf(0.6);
                for row in 0..m - expect_fail {
                    prop_assert!(close(buf.priority(batch.indices()[row]), p2));
                }
                // Slots sampled only as failure rows keep their old success priority.
                for (i, b) in before.iter().enumerate() {
                    let touched = (0..m - expect_fail).any(|r| batch.indices()[r] == i);
                    if !touched { prop_assert_eq!(buf.priority(i), *b); }
                }
            } else {
                prop_assert_eq!(applied, 0);
            }
        }
    }
}
