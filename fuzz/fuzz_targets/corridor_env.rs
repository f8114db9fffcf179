//! Arbitrary corridor configs, start positions, shifts and action sequences through
//! `CorridorStatic` / `CorridorStaticContinuous`, and arbitrary bytes through the collision
//! dataset parser: every call gives a finite observation or a typed error, never a panic.
#![no_main]

use kestrel_core::Env;
use kestrel_corridor::dataset::CollisionDataset;
use kestrel_corridor::{CorridorConfig, CorridorStatic, CorridorStaticContinuous};
use kestrel_raycast::LevelShift;
use libfuzzer_sys::fuzz_target;

struct Bytes<'a>(&'a [u8]);

impl Bytes<'_> {
    fn f64(&mut self) -> f64 {
        if self.0.len() < 8 {
            return 0.0;
        }
        let (head, tail) = self.0.split_at(8);
        self.0 = tail;
        f64::from_le_bytes(head.try_into().expect("8 bytes"))
    }

    fn byte(&mut self) -> u8 {
        match self.0.split_first() {
            Some((&b, tail)) => {
                self.0 = tail;
                b
            }
            None => 0,
        }
    }
}

fuzz_target!(|data: &[u8]| {
    let _ = CollisionDataset::from_bytes(data);
    let mut b = Bytes(data);
    let mode = b.byte();
    let mut cfg = CorridorConfig::default()
        .with_resolution(usize::from(b.byte() % 9), usize::from(b.byte() % 9))
        .with_max_steps(usize::from(b.byte() % 50))
        .with_substeps(usize::from(b.byte() % 40));
    if mode & 1 != 0 {
        cfg = cfg.with_speed(b.f64()).with_drone_radius(b.f64());
    }
    if mode & 2 != 0 {
        cfg.tau = b.f64();
        cfg.agent_dt = b.f64();
    }
    if mode & 4 != 0 {
        cfg.start_min = [b.f64(), b.f64(), b.f64()];
        cfg.start_max = [b.f64(), b.f64(), b.f64()];
    }
    let seed = u64::from(b.byte());
    if mode & 8 == 0 {
        let Ok(mut env) = CorridorStatic::new(cfg) else {
            return;
        };
        if mode & 16 != 0 {
            let shifts: Vec<LevelShift> = (0..usize::from(b.byte() % 6))
                .map(|_| LevelShift {
                    vertical: b.f64(),
                    horizontal: b.f64(),
                })
                .collect();
            let start = [b.f64(), b.f64(), b.f64()];
            if env.reset_to(&shifts, start).is_err() {
                return;
            }
        } else if env.reset(Some(seed)).is_err() {
            return;
        }
        for _ in 0..64 {
            match env.step(&usize::from(b.byte() % 8)) {
                Ok(s) => {
                    assert!(s.obs.iter().all(|v| v.is_finite()) && s.reward.is_finite());
                    if s.done() {
                        break;
                    }
                }
                Err(_) => break,
            }
        }
    } else {
        let Ok(mut env) = CorridorStaticContinuous::new(cfg) else {
            return;
        };
        if env.reset(Some(seed)).is_err() {
            return;
        }
        for _ in 0..64 {
            let a = vec![b.f64() as f32, b.f64() as f32, b.f64() as f32];
            match env.step(&a) {
                Ok(s) => {
                    assert!(s.obs.iter().all(|v| v.is_finite()) && s.reward.is_finite());
                    if s.done() {
                        break;
                    }
                }
                Err(_) => break,
            }
        }
    }
});
