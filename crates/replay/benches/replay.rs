//! Replay benches at the size: capacity 10^6, obs 36, act 4, batch 64.
//!
//! Run with the cpprb anchor in the same shell command:
//! `python /work/shared/anchors/cpprb_per.py && cargo bench -p kestrel-replay --bench replay -- --warm-up-time 1 --measurement-time 3`

// Unsafe code here: the memory-floor bench (raw huge-page gathers).
#![allow(unsafe_code)]

use std::hint::black_box;

use criterion::{Criterion, criterion_group, criterion_main};
use kestrel_replay::{
    Batch, DualGoal, DualGoalConfig, FrameLayout, FrameReplay, NStep, PerConfig, Prioritized,
    ReplayConfig, SumTree, Transition, Uniform,
};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

const CAP: usize = 1_000_000;
const OBS: usize = 36;
const ACT: usize = 4;
const BATCH: usize = 64;

fn cfg() -> ReplayConfig {
    ReplayConfig::new(CAP, OBS, ACT)
}

fn rows(rng: &mut ChaCha8Rng, n: usize) -> (Vec<f32>, Vec<f32>) {
    let o = (0..n * OBS)
        .map(|_| rng.random_range(-1.0f32..1.0))
        .collect();
    let a = (0..n * ACT)
        .map(|_| rng.random_range(-1.0f32..1.0))
        .collect();
    (o, a)
}

/// Fills a buffer through `push`, with episodes of 200 steps.
fn fill(mut push: impl FnMut(&Transition<'_>), n: usize) {
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    let k = 1000;
    let (o, a) = rows(&mut rng, k);
    for i in 0..n {
        let j = i % k;
        let jn = (i + 1) % k;
        push(&Transition {
            obs: &o[j * OBS..(j + 1) * OBS],
            action: &a[j * ACT..(j + 1) * ACT],
            reward: 1.0,
            next_obs: &o[jn * OBS..(jn + 1) * OBS],
            terminated: i % 200 == 199,
            truncated: false,
        });
    }
}

fn bench_uniform(c: &mut Criterion) {
    let mut buf = Uniform::new(cfg()).unwrap();
    fill(
        |t| {
            buf.push(t).unwrap();
        },
        CAP,
    );
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let mut batch = Batch::for_config(&cfg(), BATCH);
    c.bench_function("uniform_sample64_1e6", |b| {
        b.iter(|| {
            buf.sample_into(&mut batch, &mut rng).unwrap();
            black_box(batch.rewards()[0]);
        });
    });
    let buf = buf.with_n_step(NStep::new(5, 0.99).unwrap());
    c.bench_function("uniform_sample64_nstep5_1e6", |b| {
        b.iter(|| {
            buf.sample_into(&mut batch, &mut rng).unwrap();
            black_box(batch.rewards()[0]);
        });
    });
    let mut buf = buf.with_n_step(NStep::default());
    let (o, a) = rows(&mut rng, 2);
    let t = Transition {
        obs: &o[..OBS],
        action: &a[..ACT],
        reward: 0.5,
        next_obs: &o[OBS..],
        terminated: false,
        truncated: false,
    };
    c.bench_function("uniform_push_1e6_full", |b| {
        b.iter(|| black_box(buf.push(black_box(&t)).unwrap()));
    });
}

fn bench_per(c: &mut Criterion) {
    let mut buf = Prioritized::new(cfg(), PerConfig::default()).unwrap();
    fill(
        |t| {
            buf.push(t).unwrap();
        },
        CAP,
    );
    let mut rng = ChaCha8Rng::seed_from_u64(2);
    // Spread the priorities (as after training), so searches are not trivial.
    let mut batch = Batch::for_config(&cfg(), BATCH);
    for _ in 0..2000 {
        buf.sample_into(&mut batch, &mut rng).unwrap();
        let td: Vec<f32> = (0..BATCH).map(|_| rng.random_range(0.0f32..3.0)).collect();
        buf.update_priorities(&batch, &td).unwrap();
    }
    let tds: Vec<Vec<f32>> = (0..256)
        .map(|_| (0..BATCH).map(|_| rng.random_range(0.0f32..3.0)).collect())
        .collect();
    let mut k = 0usize;
    c.bench_function("per_sample64_update64_1e6", |b| {
        b.iter(|| {
            buf.sample_into(&mut batch, &mut rng).unwrap();
            k = (k + 1) % tds.len();
            black_box(buf.update_priorities(&batch, &tds[k]).unwrap());
        });
    });
    // The two halves of the line above, apart (diagnostics).
    c.bench_function("per_sample64_1e6", |b| {
        b.iter(|| {
            buf.sample_into(&mut batch, &mut rng).unwrap();
            black_box(batch.weights()[0]);
        });
    });
    let batches: Vec<Batch> = (0..256)
        .map(|_| {
            let mut b = Batch::for_config(&cfg(), BATCH);
            buf.sample_into(&mut b, &mut rng).unwrap();
            b
        })
        .collect();
    c.bench_function("per_update64_1e6", |b| {
        b.iter(|| {
            k = (k + 1) % tds.len();
            black_box(buf.update_priorities(&batches[k], &tds[k]).unwrap());
        });
    });
    let (o, a) = rows(&mut rng, 2);
    let t = Transition {
        obs: &o[..OBS],
        action: &a[..ACT],
        reward: 0.5,
        next_obs: &o[OBS..],
        terminated: false,
        truncated: false,
    };
    c.bench_function("per_push_1e6_full", |b| {
        b.iter(|| black_box(buf.push(black_box(&t)).unwrap()));
    });
}

/// A textbook binary sum tree (power-of-two padded, f64), the layout of most public PER
/// code, to compare with the 8-ary `SumTree`.
struct BinaryTree {
    n: usize,
    t: Vec<f64>,
}

impl BinaryTree {
    fn new(size: usize) -> Self {
        let n = size.next_power_of_two();
        Self {
            n,
            t: vec![0.0; 2 * n],
        }
    }
    fn set(&mut self, i: usize, v: f64) {
        let mut j = i + self.n;
        self.t[j] = v;
        while j > 1 {
            j /= 2;
            self.t[j] = self.t[2 * j] + self.t[2 * j + 1];
        }
    }
    fn find(&self, mut u: f64) -> usize {
        let mut j = 1;
        while j < self.n {
            let l = self.t[2 * j];
            if u < l {
                j *= 2;
            } else {
                u -= l;
                j = 2 * j + 1;
            }
        }
        j - self.n
    }
}

fn bench_trees(c: &mut Criterion) {
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let mut kt = SumTree::new(CAP).unwrap();
    let mut bt = BinaryTree::new(CAP);
    for i in 0..CAP {
        let v = rng.random_range(0.1..2.0);
        kt.set(i, v).unwrap();
        bt.set(i, v);
    }
    let total = kt.total();
    c.bench_function("sumtree8_find64_set64_1e6", |b| {
        b.iter(|| {
            for k in 0..BATCH {
                let u = (k as f64 + rng.random::<f64>()) * total / BATCH as f64;
                let i = kt.find(u).unwrap();
                kt.set(i, 1.0).unwrap();
            }
        });
    });
    // The batched calls `Prioritized` makes, apart (diagnostics).
    let mut us = vec![0.0f64; BATCH];
    let mut idx = vec![0usize; BATCH];
    c.bench_function("sumtree8_find_many64_1e6", |b| {
        b.iter(|| {
            for (k, u) in us.iter_mut().enumerate() {
                *u = (k as f64 + rng.random::<f64>()) * total / BATCH as f64;
            }
            kt.find_many(&mut us, &mut idx).unwrap();
            black_box(idx[0])
        });
    });
    let vals: Vec<f64> = (0..BATCH).map(|_| rng.random_range(0.1..2.0)).collect();
    c.bench_function("sumtree8_set_many64_1e6", |b| {
        b.iter(|| {
            for i in &mut idx {
                *i = rng.random_range(0..CAP);
            }
            kt.set_many(&idx, &vals).unwrap();
        });
    });
    c.bench_function("sumtree2_find64_set64_1e6", |b| {
        b.iter(|| {
            for k in 0..BATCH {
                let u = (k as f64 + rng.random::<f64>()) * total / BATCH as f64;
                let i = bt.find(u).min(CAP - 1);
                bt.set(i, 1.0);
            }
        });
    });
}

fn bench_dual(c: &mut Criterion) {
    let mut buf = DualGoal::new(DualGoalConfig::itd3(CAP, OBS, ACT)).unwrap();
    let mut pushed = 0usize;
    fill(
        |t| {
            buf.push(t).unwrap();
            pushed += 1;
            if pushed.is_multiple_of(200) {
                // Every third episode fails.
                buf.end_episode(!pushed.is_multiple_of(600));
            }
        },
        CAP + CAP / 2,
    );
    let mut rng = ChaCha8Rng::seed_from_u64(4);
    let mut batch = Batch::for_config(&cfg(), BATCH);
    let tds: Vec<f32> = (0..BATCH).map(|_| rng.random_range(0.0f32..3.0)).collect();
    c.bench_function("itd3_dual_sample64_update64_1e6", |b| {
        b.iter(|| {
            buf.sample_into(&mut batch, &mut rng).unwrap();
            black_box(buf.update_priorities(&batch, &tds).unwrap());
        });
    });
}

/// The memory floor of `uniform_sample64_1e6` on this machine: 64 random 320-byte
/// records (the record of obs 36, act 4) out of 10^6, in 2 MiB pages, every line
/// requested first (`prefetcht2`, the best hint measured) and then copied out, with a
/// xorshift for the indices and no bookkeeping at all. No sampler that reads the data
/// from DRAM can beat it; `uniform_sample64_1e6` is reported against it.
///
/// The same gather reading only the first 1-4 lines of each record
/// (`floor_gather64_{64,128,192,256}B_1e6`) shows how the floor grows with the bytes a
/// row needs: a transition of obs 36, act 4 needs 304 bytes, 5 lines.
#[cfg(all(target_os = "linux", target_arch = "x86_64"))]
fn bench_floor(c: &mut Criterion) {
    use std::arch::x86_64::{_MM_HINT_T2, _mm_prefetch};
    const REC: usize = 80;
    const HUGE: usize = 1 << 21;
    let bytes = CAP * REC * 4;
    // SAFETY: an anonymous private mapping with no address hint; checked below.
    let base = unsafe {
        libc::mmap(
            std::ptr::null_mut(),
            bytes + HUGE,
            libc::PROT_READ | libc::PROT_WRITE,
            libc::MAP_PRIVATE | libc::MAP_ANONYMOUS,
            -1,
            0,
        )
    };
    assert_ne!(base, libc::MAP_FAILED, "mmap");
    let start = (base as usize).next_multiple_of(HUGE);
    // SAFETY: `start..start + bytes` lies inside the mapping (HUGE bytes of slack),
    // which stays mapped (never unmapped) for the rest of the process.
    let data: &mut [f32] = unsafe {
        libc::madvise(start as *mut libc::c_void, bytes, libc::MADV_HUGEPAGE);
        std::slice::from_raw_parts_mut(start as *mut f32, CAP * REC)
    };
    for (i, x) in data.iter_mut().enumerate() {
        *x = i as f32;
    }
    let mut out = vec![0.0f32; BATCH * REC];
    let mut state = 0x9E37_79B9_7F4A_7C15u64;
    let mut idx = [0usize; BATCH];
    for lines in [1, 2, 3, 4, 5] {
        // The 5-line gather copies the 76 floats of a transition; the shorter ones
        // copy the lines they read.
        let copy = (16 * lines).min(76);
        let name = format!("floor_gather64_{}B_1e6", 64 * lines);
        c.bench_function(&name, |b| {
            b.iter(|| {
                for i in &mut idx {
                    state ^= state << 13;
                    state ^= state >> 7;
                    state ^= state << 17;
                    *i = (state % CAP as u64) as usize;
                    for line in 0..lines {
                        // SAFETY: a prefetch is a hint and never faults.
                        unsafe {
                            _mm_prefetch::<_MM_HINT_T2>(
                                data[*i * REC + 16 * line..].as_ptr().cast(),
                            );
                        };
                    }
                }
                for (r, &i) in idx.iter().enumerate() {
                    out[r * REC..r * REC + copy].copy_from_slice(&data[i * REC..i * REC + copy]);
                }
                black_box(out[7])
            });
        });
    }
}

#[cfg(not(all(target_os = "linux", target_arch = "x86_64")))]
fn bench_floor(_: &mut Criterion) {}

/// Depth-image replay (docs/papers.md §3): `FrameReplay` (8-bit frames, each stored once)
/// against the `f32` layout of `Uniform`, at the corridor's sizes: 150 × 150 frames (1 for
/// `corridor-static`, 3 stacked for `corridor-dynamic`), a 69-value vector part, one
/// discrete action, batch 64. Both hold the same 2000 transitions of a stream whose end
/// frame of one step is the start frame of the next (the f32 layout of 50k such transitions
/// would need 9 or 27 GB; sampling cost does not depend on the capacity once the rows are
/// out of cache). Also reports each layout's bytes per transition.
fn bench_frames(c: &mut Criterion) {
    const N: usize = 2_000;
    const VEC: usize = 69;
    for (name, frames) in [("static150", 1usize), ("dynamic150", 3)] {
        let layout = FrameLayout::new(frames, 150, 150, VEC);
        let od = layout.obs_dim();
        let fl = layout.frame_len();
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let mut frame = || -> Vec<f32> { (0..fl).map(|_| rng.random_range(0.0f32..1.0)).collect() };
        // A stream of observations: frame k of step t+1 follows from step t as in the env.
        let mut obs = [vec![frame(); frames].concat(), vec![0.5; VEC]].concat();
        let mut fb = FrameReplay::new(N, layout, 1).unwrap();
        let mut ub = Uniform::new(ReplayConfig::new(N, od, 1)).unwrap();
        for i in 0..N {
            let mut next = obs[(frames - 1) * fl..frames * fl].to_vec();
            if frames == 1 {
                next = frame();
            }
            for _ in 1..frames {
                next.extend(frame());
            }
            next.extend(std::iter::repeat_n(i as f32 * 1e-3, VEC));
            let a = [(i % 6) as f32];
            let t = Transition::new(&obs, &a, -0.1, &next, i % 100 == 99, false);
            fb.push(&t).unwrap();
            ub.push(&t).unwrap();
            obs = next;
        }
        eprintln!(
            "frames/{name}: {} frames for {N} transitions; {:.0} bytes per transition \
             (f32 layout: {} bytes)",
            fb.frames_stored(),
            fb.memory_bytes() as f64 / N as f64,
            (2 * od + 1) * 4
        );
        let mut batch = Batch::new(BATCH, od, 1);
        let mut r = ChaCha8Rng::seed_from_u64(2);
        c.bench_function(&format!("frames/{name}_sample64_frames"), |b| {
            b.iter(|| {
                fb.sample_into(&mut batch, &mut r).unwrap();
                black_box(batch.obs()[0]);
            });
        });
        c.bench_function(&format!("frames/{name}_sample64_f32"), |b| {
            b.iter(|| {
                ub.sample_into(&mut batch, &mut r).unwrap();
                black_box(batch.obs()[0]);
            });
        });
        let last = obs.clone();
        let next = [vec![frame(); frames].concat(), vec![0.25; VEC]].concat();
        c.bench_function(&format!("frames/{name}_push_frames"), |b| {
            b.iter(|| {
                fb.push(&Transition::new(&last, &[1.0], 0.0, &next, false, false))
                    .unwrap();
            });
        });
    }
}

criterion_group!(
    benches,
    bench_trees,
    bench_floor,
    bench_uniform,
    bench_per,
    bench_dual,
    bench_frames
);
criterion_main!(benches);
