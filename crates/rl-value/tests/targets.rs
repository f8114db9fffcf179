//! Hand-computed checks of the update: DQN vs Double-DQN targets, n-step targets through a
//! terminal and a truncation, and PER-weighted loss gradients.

use kestrel_nn::{Activation, Parameters, Sequential, Tensor};
use kestrel_replay::{Batch, NStep, PerConfig, Prioritized, ReplayConfig, Transition};
use kestrel_value::{
    DqnAgent, DqnConfig, QNetwork, TargetRule, TdLoss, double_dqn_target, dqn_target,
};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

/// A linear Q-network `Q(s) = W s + b` with the given weights (rows = actions).
fn linear_q(w: &[&[f32]], b: &[f32]) -> QNetwork {
    let (n, d) = (w.len(), w[0].len());
    let mut net = Sequential::mlp(&[d, n], Activation::Relu, None, 0).unwrap();
    let mut flat: Vec<f32> = w.iter().flat_map(|r| r.iter().copied()).collect();
    flat.extend_from_slice(b);
    net.set_flat_params(&flat).unwrap();
    QNetwork::from_sequential(net, d, n, false).unwrap()
}

fn agent(rule: TargetRule, loss: TdLoss, online: QNetwork, target: QNetwork) -> DqnAgent {
    let mut cfg = DqnConfig::default();
    cfg.target = rule;
    cfg.loss = loss;
    cfg.max_grad_norm = None;
    cfg.lr = 1e-6;
    let mut a = DqnAgent::from_network(&cfg, online, 0).unwrap();
    *a.target_network_mut() = target;
    a
}

/// A PER buffer in which only `keep` slots have positive priority, so that every sampled
/// row is one of them.
fn buffer_with(
    obs_dim: usize,
    nstep: NStep,
    steps: &[(Vec<f32>, usize, f32, Vec<f32>, bool, bool)],
) -> Prioritized {
    let cfg = ReplayConfig::new(64, obs_dim, 1);
    let per = PerConfig {
        alpha: 1.0,
        beta0: 1.0,
        beta_steps: 0,
        ..PerConfig::default()
    };
    let mut buf = Prioritized::new(cfg, per).unwrap().with_n_step(nstep);
    for (s, a, r, s2, term, trunc) in steps {
        buf.push(&Transition {
            obs: s,
            action: &[*a as f32],
            reward: *r,
            next_obs: s2,
            terminated: *term,
            truncated: *trunc,
        })
        .unwrap();
    }
    buf
}

fn only(buf: &mut Prioritized, keep: &[(usize, f64)]) {
    for slot in 0..buf.len() {
        let stamp = buf.storage().stamp(slot).unwrap();
        let p = keep.iter().find(|k| k.0 == slot).map_or(0.0, |k| k.1);
        buf.set_priority(slot, stamp, p).unwrap();
    }
}

#[test]
fn dqn_and_double_dqn_targets_differ_as_the_equations_say() {
    let online = Tensor::from_vec(&[2, 3], vec![1.0, 3.0, 2.0, 0.0, -1.0, 5.0]).unwrap();
    let target = Tensor::from_vec(&[2, 3], vec![4.0, 0.5, 6.0, 2.0, 7.0, 1.0]).unwrap();
    let (r, d) = ([1.0, -1.0], [0.9, 0.5]);
    // DQN: y = r + d · max_a Q⁻(s', a) = (1 + 0.9·6, −1 + 0.5·7).
    let y = dqn_target(&r, &d, &target).unwrap();
    assert!(
        (y[0] - 6.4).abs() < 1e-6 && (y[1] - 2.5).abs() < 1e-6,
        "{y:?}"
    );
    // Double DQN: a* = argmax Q(s', ·) = (1, 2); y = r + d · Q⁻(s', a*) = (1 + 0.9·0.5, −1 + 0.5·1).
    let y = double_dqn_target(&r, &d, &online, &target).unwrap();
    assert!(
        (y[0] - 1.45).abs() < 1e-6 && (y[1] + 0.5).abs() < 1e-6,
        "{y:?}"
    );
    // When online and target nets agree, the two rules coincide.
    let same = double_dqn_target(&r, &d, &target, &target).unwrap();
    assert_eq!(same, dqn_target(&r, &d, &target).unwrap());
    assert!(dqn_target(&r, &d[..1], &target).is_err());
    assert!(double_dqn_target(&r, &d, &online, &target.slice_rows(0, 1).unwrap()).is_err());
}

#[test]
fn the_update_uses_the_online_net_to_select_and_the_target_net_to_evaluate() {
    // s = (1, 0), a = 0, r = 1, s' = (0, 1), γ = 0.9, not terminal.
    // Online:  Q(s') = (0, 2, 1)  -> argmax 1;  Q(s, 0) = 1.
    // Target:  Q⁻(s') = (5, 1, 3) -> max 5, and Q⁻(s', 1) = 1.
    // DQN:  y = 1 + 0.9·5 = 5.5, δ = 1 − 5.5 = −4.5.   DDQN: y = 1 + 0.9·1 = 1.9, δ = −0.9.
    let online = || linear_q(&[&[1.0, 0.0], &[0.0, 2.0], &[0.0, 1.0]], &[0.0; 3]);
    let target = || linear_q(&[&[0.0, 5.0], &[0.0, 1.0], &[0.0, 3.0]], &[0.0; 3]);
    let step = (vec![1.0, 0.0], 0, 1.0, vec![0.0, 1.0], false, false);
    let mut buf = buffer_with(2, NStep::new(1, 0.9).unwrap(), &[step]);
    let mut batch = Batch::new(4, 2, 1);
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    buf.sample_into(&mut batch, &mut rng).unwrap();
    for (rule, want) in [(TargetRule::Dqn, -4.5f32), (TargetRule::Double, -0.9)] {
        let mut a = agent(rule, TdLoss::Mse, online(), target());
        let mut td = Vec::new();
        let s = a.update(&batch, &mut td, 0).unwrap();
        assert_eq!(td.len(), 4);
        for d in &td {
            assert!((d - want).abs() < 1e-5, "{rule:?}: {d} vs {want}");
        }
        // MSE of a constant δ is δ².
        assert!(
            (s.loss - want * want).abs() < 1e-4,
            "{rule:?}: loss {}",
            s.loss
        );
    }
}

#[test]
fn n_step_target_stops_at_a_terminal_and_bootstraps_after_a_truncation() {
    // Episode A: t0 (r 1), t1 (r 2, terminated). Episode B: t2..t5 with r 4, 8, 16, 32,
    // t5 truncated. s_t = (t), next_obs = (t + 1). n = 3, γ = 0.5.
    let rewards = [1.0, 2.0, 4.0, 8.0, 16.0, 32.0];
    let steps: Vec<_> = (0..6)
        .map(|t| {
            (
                vec![t as f32],
                0,
                rewards[t],
                vec![t as f32 + 1.0],
                t == 1,
                t == 5,
            )
        })
        .collect();
    let mut buf = buffer_with(1, NStep::new(3, 0.5).unwrap(), &steps);
    // Online Q(s, 0) = 0.5 s; target Q⁻(s) = (s, 2s), so max Q⁻(s) = 2s for s > 0.
    let online = || linear_q(&[&[0.5], &[0.0]], &[0.0; 2]);
    let target = || linear_q(&[&[1.0], &[2.0]], &[0.0; 2]);
    let mut batch = Batch::new(8, 1, 1);
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    // Slot 0: the window hits the terminal at t1: n = 2, y = 1 + 0.5·2 = 2, no bootstrap.
    // Slot 2: n = 3, y = 4 + 0.5·8 + 0.25·16 + 0.125·max Q⁻(s5 = 5) = 12 + 0.125·10 = 13.25.
    // Slot 4: truncated at t5: n = 2, y = 16 + 0.5·32 + 0.25·max Q⁻(s6 = 6) = 32 + 3 = 35.
    for (slot, y) in [(0usize, 2.0f32), (2, 13.25), (4, 35.0)] {
        only(&mut buf, &[(slot, 1.0)]);
        buf.sample_into(&mut batch, &mut rng).unwrap();
        assert!(batch.indices().iter().all(|&i| i == slot));
        let mut a = agent(TargetRule::Dqn, TdLoss::Mse, online(), target());
        let mut td = Vec::new();
        a.update(&batch, &mut td, 0).unwrap();
        let q = 0.5 * slot as f32;
        for d in &td {
            assert!(
                (d - (q - y)).abs() < 1e-4,
                "slot {slot}: δ {d}, want {}",
                q - y
            );
        }
    }
}

#[test]
fn per_weights_scale_each_samples_gradient() {
    // Two transitions with priorities 1 and 3 (α = 1, β = 1): P = (1/4, 3/4), so
    // w ∝ (N·P)^−1 = (2, 2/3), normalized by the max: (1, 1/3).
    let steps = vec![
        (vec![1.0, 2.0], 0, 1.0, vec![0.0, 0.0], true, false),
        (vec![-1.0, 0.5], 1, -2.0, vec![0.0, 0.0], true, false),
    ];
    let mut buf = buffer_with(2, NStep::new(1, 0.9).unwrap(), &steps);
    only(&mut buf, &[(0, 1.0), (1, 3.0)]);
    let w0 = [0.3f32, -0.2, 0.1, 0.4];
    let b0 = [0.05f32, -0.1];
    let mk = || linear_q(&[&w0[..2], &w0[2..]], &b0);
    let mut batch = Batch::new(16, 2, 1);
    let mut rng = ChaCha8Rng::seed_from_u64(2);
    buf.sample_into(&mut batch, &mut rng).unwrap();
    let rows = batch.indices().to_vec();
    assert!(rows.contains(&0) && rows.contains(&1), "{rows:?}");
    for (i, &slot) in rows.iter().enumerate() {
        let want = if slot == 0 { 1.0 } else { 1.0 / 3.0 };
        assert!(
            (batch.weights()[i] - want).abs() < 1e-5,
            "{:?}",
            batch.weights()
        );
    }
    for loss in [TdLoss::Mse, TdLoss::Huber { delta: 1.0 }] {
        let mut a = agent(TargetRule::Dqn, loss, mk(), mk());
        let mut td = Vec::new();
        a.update(&batch, &mut td, 0).unwrap();
        // Closed form: L = (1/B) Σ_i w_i ℓ(δ_i) with δ_i = Q(s_i, a_i) − r_i (terminal), so
        // dL/dW[a_i, :] += w_i ℓ'(δ_i) s_i / B and dL/db[a_i] += w_i ℓ'(δ_i) / B.
        let bsz = batch.len() as f32;
        let mut want = [0.0f32; 6]; // W (2 × 2) then b (2)
        for i in 0..batch.len() {
            let s = batch.obs_row(i);
            let act = batch.actions()[i] as usize;
            let q = w0[2 * act] * s[0] + w0[2 * act + 1] * s[1] + b0[act];
            let delta = q - batch.rewards()[i];
            assert!((td[i] - delta).abs() < 1e-5);
            let dl = match loss {
                TdLoss::Mse => 2.0 * delta,
                _ => delta.clamp(-1.0, 1.0),
            };
            let g = batch.weights()[i] * dl / bsz;
            want[2 * act] += g * s[0];
            want[2 * act + 1] += g * s[1];
            want[4 + act] += g;
        }
        let got = a.q_network().flat_grads();
        for (g, w) in got.iter().zip(&want) {
            assert!(
                (g - w).abs() < 1e-5,
                "{loss:?}: grads {got:?}, want {want:?}"
            );
        }
        // And the same by finite differences of the weighted loss.
        let wl = |p: &[f32]| -> f64 {
            (0..batch.len())
                .map(|i| {
                    let s = batch.obs_row(i);
                    let act = batch.actions()[i] as usize;
                    let q = p[2 * act] * s[0] + p[2 * act + 1] * s[1] + p[4 + act];
                    let d = f64::from(q - batch.rewards()[i]);
                    let l = match loss {
                        TdLoss::Mse => d * d,
                        _ if d.abs() < 1.0 => 0.5 * d * d,
                        _ => d.abs() - 0.5,
                    };
                    f64::from(batch.weights()[i]) * l
                })
                .sum::<f64>()
                / f64::from(bsz)
        };
        let p0: Vec<f32> = w0.iter().chain(&b0).copied().collect();
        for k in 0..6 {
            let (mut hi, mut lo) = (p0.clone(), p0.clone());
            hi[k] += 1e-3;
            lo[k] -= 1e-3;
            let fd = (wl(&hi) - wl(&lo)) / 2e-3;
            assert!(
                (fd as f32 - got[k]).abs() < 1e-3,
                "{loss:?} param {k}: fd {fd}, grad {}",
                got[k]
            );
        }
    }
    // The priorities were set from |δ|: p = |δ| + ε (α = 1).
    let mut a = agent(TargetRule::Dqn, TdLoss::Mse, mk(), mk());
    let mut td = Vec::new();
    a.update(&batch, &mut td, 0).unwrap();
    buf.update_priorities(&batch, &td).unwrap();
    let i0 = rows.iter().position(|&s| s == 0).unwrap();
    assert!((buf.priority(0).unwrap() - f64::from(td[i0].abs())).abs() < 1e-5);
}

#[test]
fn a_nan_in_training_is_an_error_naming_the_step() {
    let online = linear_q(&[&[1.0], &[0.0]], &[0.0; 2]);
    let target = linear_q(&[&[f32::NAN], &[0.0]], &[0.0; 2]);
    let steps = vec![(vec![1.0], 0, 1.0, vec![2.0], false, false)];
    let mut buf = buffer_with(1, NStep::new(1, 0.9).unwrap(), &steps);
    let mut batch = Batch::new(2, 1, 1);
    buf.sample_into(&mut batch, &mut ChaCha8Rng::seed_from_u64(0))
        .unwrap();
    let mut a = agent(TargetRule::Dqn, TdLoss::Mse, online, target);
    let err = a.update(&batch, &mut Vec::new(), 1234).unwrap_err();
    let msg = err.to_string();
    assert!(
        msg.contains("target-network Q-values") && msg.contains("1234"),
        "{msg}"
    );
}

#[test]
fn bad_configs_and_inputs_are_errors() {
    let obs = kestrel_core::Space::uniform_box(2, -1.0, 1.0).unwrap();
    let act = kestrel_core::Space::Discrete(3);
    let mut c = DqnConfig::default();
    c.gamma = 1.5;
    let e = DqnAgent::new(&c, &obs, &act, 0).unwrap_err().to_string();
    assert!(e.contains("gamma"), "{e}");
    let mut c = DqnConfig::default();
    c.batch_size = 0;
    assert!(DqnAgent::new(&c, &obs, &act, 0).is_err());
    let cont = kestrel_core::Space::uniform_box(1, -1.0, 1.0).unwrap();
    assert!(DqnAgent::new(&DqnConfig::default(), &obs, &cont, 0).is_err());
    let mut c = DqnConfig::default();
    c.net.hidden = vec![8];
    let mut a = DqnAgent::new(&c, &obs, &act, 0).unwrap();
    assert!(a.predict(&[0.0]).is_err());
    assert!(a.predict(&[0.0, f32::NAN]).is_err());
    assert!(a.act(&[0.0, 0.5], 1.0).unwrap() < 3);
    assert!(DqnAgent::load("/nonexistent/agent.safetensors").is_err());
}
