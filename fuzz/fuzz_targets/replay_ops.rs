//! Random op sequences on every kestrel-replay buffer: push (with arbitrary floats,
//! NaN included), sample, priority updates with random indices, stamps and values,
//! episode ends, dump/restore, and decoding of arbitrary bytes. Bad input must give an
//! error; nothing may panic, and sampled rows must always be valid stored slots.
#![no_main]

use kestrel_replay::{
    Batch, DualGoal, DualGoalConfig, FrameLayout, FrameReplay, NStep, Part, PerConfig,
    Prioritized, ReplayConfig, SuccessSampling, Transition, Uniform, Window,
};
use libfuzzer_sys::fuzz_target;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

struct Bytes<'a> {
    d: &'a [u8],
}

impl Bytes<'_> {
    fn u8(&mut self) -> u8 {
        match self.d.split_first() {
            Some((&b, rest)) => {
                self.d = rest;
                b
            }
            None => 0,
        }
    }
    fn u32(&mut self) -> u32 {
        u32::from_le_bytes([self.u8(), self.u8(), self.u8(), self.u8()])
    }
    fn f32(&mut self) -> f32 {
        // Mostly tame values, sometimes raw bit patterns (NaN, inf, subnormals).
        if self.u8() % 8 == 0 {
            f32::from_bits(self.u32())
        } else {
            f32::from(self.u8()) / 16.0 - 8.0
        }
    }
    fn is_empty(&self) -> bool {
        self.d.is_empty()
    }
}

const OBS: usize = 3;
const ACT: usize = 2;

fn check_batch(batch: &Batch, len_of: impl Fn(Part) -> usize) {
    for row in 0..batch.len() {
        let i = batch.indices()[row];
        assert!(i < len_of(batch.parts()[row]), "row {row} slot {i} out of range");
        let w = batch.weights()[row];
        assert!(w.is_finite() && w >= 0.0, "weight {w}");
        assert!(batch.n_steps()[row] >= 1);
        assert!(batch.discounts()[row].is_finite());
    }
}

fuzz_target!(|data: &[u8]| {
    let mut b = Bytes { d: data };
    let cap = 1 + usize::from(b.u8() % 40);
    let n_max = 1 + usize::from(b.u8() % 6);
    let gamma = f32::from(b.u8()) / 255.0;
    let alpha = f64::from(b.u8() % 12);
    let beta = f64::from(b.u8()) / 255.0;
    let nstep = NStep::new(n_max, gamma).expect("valid n-step");
    let cfg = ReplayConfig::new(cap, OBS, ACT);
    let per = PerConfig {
        alpha: alpha / 10.0,
        eps: if b.u8() % 2 == 0 { 0.0 } else { 1e-3 },
        beta_steps: u64::from(b.u8()),
        ..PerConfig::default()
    };
    let mut uni = Uniform::new(cfg)
        .unwrap()
        .with_n_step(nstep)
        .with_replacement(b.u8() % 2 == 0);
    let mut pri = Prioritized::new(cfg, per).unwrap().with_n_step(nstep);
    let window = if b.u8() % 3 == 0 {
        Window::Episode
    } else {
        Window::Steps(usize::from(b.u8() % 12))
    };
    let dcfg = DualGoalConfig {
        success_capacity: cap,
        failure_capacity: 1 + usize::from(b.u8() % 40),
        obs_dim: OBS,
        act_dim: ACT,
        window,
        failure_ratio: beta,
        success_sampling: if b.u8() % 2 == 0 {
            SuccessSampling::Prioritized(per)
        } else {
            SuccessSampling::Uniform
        },
    };
    let mut dual = DualGoal::new(dcfg).unwrap().with_n_step(nstep);
    // A 1 x 2 "depth frame" and one vector value: the same obs length as the others.
    let mut frames = FrameReplay::new(cap, FrameLayout::new(1, 1, 2, 1), ACT)
        .unwrap()
        .with_n_step(nstep);
    let mut rng = ChaCha8Rng::seed_from_u64(u64::from(b.u32()));
    let mut batch = Batch::for_config(&cfg, 1 + usize::from(b.u8() % 16));

    while !b.is_empty() {
        match b.u8() % 9 {
            0..=2 => {
                let obs = [b.f32(), b.f32(), b.f32()];
                let next = [b.f32(), b.f32(), b.f32()];
                let act = [b.f32(), b.f32()];
                let flags = b.u8();
                // Sometimes a wrong length.
                let obs_s: &[f32] = if flags & 0x80 != 0 { &obs[..2] } else { &obs };
                let t = Transition {
                    obs: obs_s,
                    action: &act,
                    reward: b.f32(),
                    next_obs: &next,
                    terminated: flags & 1 != 0,
                    truncated: flags & 2 != 0,
                };
                let r1 = uni.push(&t);
                let r2 = pri.push(&t);
                let r3 = dual.push(&t);
                assert_eq!(r1.is_ok(), r2.is_ok());
                assert_eq!(r1.is_ok(), r3.is_ok());
                // Stricter than the others: pixels must be in [0, 1].
                let before = frames.len();
                match frames.push(&t) {
                    Ok(_) => assert!(r1.is_ok()),
                    Err(_) => assert_eq!(frames.len(), before),
                }
            }
            3 => {
                if uni.sample_into(&mut batch, &mut rng).is_ok() {
                    check_batch(&batch, |_| uni.len());
                }
                if pri.sample_into(&mut batch, &mut rng).is_ok() {
                    check_batch(&batch, |_| pri.len());
                    for row in 0..batch.len() {
                        assert!(pri.priority(batch.indices()[row]).unwrap() > 0.0);
                    }
                }
                if frames.sample_into(&mut batch, &mut rng).is_ok() {
                    check_batch(&batch, |_| frames.len());
                    assert!(batch.obs().iter().all(|x| x.is_finite()));
                }
                if dual.sample_into(&mut batch, &mut rng).is_ok() {
                    check_batch(&batch, |p| match p {
                        Part::Failure => dual.failure().len(),
                        _ => dual.success().len(),
                    });
                }
            }
            4 => {
                let tds: Vec<f32> = (0..batch.len()).map(|_| b.f32()).collect();
                let _ = pri.update_priorities(&batch, &tds);
                let _ = dual.update_priorities(&batch, &tds);
                let _ = pri.update_priorities(&batch, &tds[..tds.len() / 2]);
            }
            5 => {
                let slot = usize::from(b.u8());
                let stamp = u64::from(b.u8());
                let v = b.f32();
                let _ = pri.update_priority(slot, stamp, v);
                let _ = pri.set_priority(slot, stamp, f64::from(v));
            }
            6 => {
                let success = b.u8() % 2 == 0;
                uni.end_episode();
                pri.end_episode();
                frames.end_episode();
                dual.end_episode(success);
            }
            7 => {
                let u2 = Uniform::from_bytes(&uni.to_bytes()).expect("uniform roundtrip");
                assert_eq!(u2, uni);
                let p2 = Prioritized::from_bytes(&pri.to_bytes()).expect("per roundtrip");
                assert_eq!(p2, pri);
                let f2 = FrameReplay::from_bytes(&frames.to_bytes()).expect("frames roundtrip");
                assert_eq!(f2, frames);
                let mut fb = frames.to_bytes();
                let k = usize::from(b.u8()) % fb.len();
                fb[k] ^= 1 | b.u8();
                assert!(FrameReplay::from_bytes(&fb).is_err());
                let _ = FrameReplay::from_bytes(&fb[..k]);
                let d2 = DualGoal::from_bytes(&dual.to_bytes()).expect("dual roundtrip");
                assert_eq!(d2.counts(), dual.counts());
                // A corrupted dump is an error, never a panic.
                let mut bytes = pri.to_bytes();
                let k = usize::from(b.u8()) % bytes.len();
                bytes[k] ^= 1 | b.u8();
                assert!(Prioritized::from_bytes(&bytes).is_err());
                let _ = DualGoal::from_bytes(&bytes[..k]);
            }
            _ => {
                let n = usize::from(b.u8());
                let raw: Vec<u8> = (0..n).map(|_| b.u8()).collect();
                let _ = Uniform::from_bytes(&raw);
                let _ = Prioritized::from_bytes(&raw);
                let _ = DualGoal::from_bytes(&raw);
                let _ = FrameReplay::from_bytes(&raw);
            }
        }
        let c = dual.counts();
        assert_eq!(c.pushed, c.in_window + c.to_success + c.to_failure);
        let total: f64 = (0..pri.len()).map(|i| pri.priority(i).unwrap()).sum();
        assert!((pri.total_priority() - total).abs() <= 1e-9 * total.max(1.0));
    }
});
