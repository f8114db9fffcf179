//! The acting path allocates nothing once warm (counted by a global allocator).

// Unsafe code here: a counting global allocator.
#![allow(unsafe_code)]

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicUsize, Ordering};

use kestrel_nn::{Activation, Linear, Sequential, Tensor};

struct Counting;

static ALLOCS: AtomicUsize = AtomicUsize::new(0);

// SAFETY: forwards to the system allocator unchanged, only counting calls.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        ALLOCS.fetch_add(1, Ordering::Relaxed);
        // SAFETY: same contract as the caller's.
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: same contract as the caller's.
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        ALLOCS.fetch_add(1, Ordering::Relaxed);
        // SAFETY: same contract as the caller's.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

fn allocations_during(f: impl FnOnce()) -> usize {
    let before = ALLOCS.load(Ordering::SeqCst);
    f();
    ALLOCS.load(Ordering::SeqCst) - before
}

#[test]
fn predict_into_allocates_nothing_once_warm() {
    let mut actor = Sequential::mlp(
        &[36, 400, 300, 4],
        Activation::Relu,
        Some(Activation::Tanh),
        0,
    )
    .unwrap();
    let obs = Tensor::randn(&[1, 36], 1);
    let mut out = Tensor::default();
    actor.predict_into(&obs, &mut out).unwrap();
    let n = allocations_during(|| {
        for _ in 0..10 {
            actor.predict_into(&obs, &mut out).unwrap();
        }
    });
    assert_eq!(n, 0, "MLP predict_into allocated {n} times");

    let mut cnn = Sequential::nature_cnn(1, 36, 36, 0)
        .unwrap()
        .with(Linear::new(256, 6, 1));
    let img = Tensor::rand_uniform(&[1, 1, 36, 36], 0.0, 1.0, 2);
    cnn.predict_into(&img, &mut out).unwrap();
    let n = allocations_during(|| {
        for _ in 0..10 {
            cnn.predict_into(&img, &mut out).unwrap();
        }
    });
    assert_eq!(n, 0, "CNN predict_into allocated {n} times");
    assert_eq!(out.shape(), &[1, 6]);
}
