//! `kestrel_nn::join2` on two cores against the same two closures in order: an empty pair
//! (the hand-over's own cost) and two halves of spin work the size of a 64-64 critic's pass
//! at batch 64 (about 20 µs each). A rayon `join` from outside the pool is timed beside them,
//! the alternative that `join2` replaced.
//!
//! `cargo bench -p kestrel-nn --bench join2`

use std::hint::black_box;
use std::time::{Duration, Instant};

use criterion::{Criterion, criterion_group, criterion_main};
use kestrel_nn::{Parallelism, join2, set_parallelism};

/// Spins for `us` microseconds and returns a count, so the work cannot be optimized away.
fn work(us: u64) -> u64 {
    let t = Instant::now();
    let mut n = 0u64;
    while t.elapsed() < Duration::from_micros(us) {
        n = black_box(n.wrapping_add(1));
    }
    n
}

fn bench(c: &mut Criterion) {
    let mut g = c.benchmark_group("join2");
    for us in [0u64, 20] {
        set_parallelism(Parallelism::Sequential);
        g.bench_function(format!("in_order_{us}us_each"), |b| {
            b.iter(|| join2(|| work(us), || work(us)));
        });
        set_parallelism(Parallelism::Pair);
        g.bench_function(format!("pair_{us}us_each"), |b| {
            b.iter(|| join2(|| work(us), || work(us)));
        });
        set_parallelism(Parallelism::Sequential);
        g.bench_function(format!("rayon_join_{us}us_each"), |b| {
            b.iter(|| rayon::join(|| work(us), || work(us)));
        });
    }
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
