//! [`join2`]: two closures on two cores with a latency of well under a microsecond, for the
//! small networks of a twin-critic learner, whose passes take tens of microseconds each.
//!
//! A thread pool's `join` from a thread outside the pool queues the work and sleeps on a
//! condition variable until it is done: two wake-ups per call, tens of microseconds, as long
//! as the passes it was to overlap (a 64-64 critic's forward and backward pass at batch 64).
//! [`join2`] instead hands the second closure to a helper thread that belongs to the calling
//! thread and spins while work is likely to come (it parks after about 200 µs without any),
//! runs the first closure itself, and takes the second one back if the helper has not
//! started it by then. So it is never much slower than running both in order, and when the
//! helper is awake the two overlap.
//!
//! Both closures run their matrix products sequentially ([`crate::sequentially`]), so their
//! results are bitwise those of running them one after the other on one thread.

// Unsafe code here: the helper thread runs a closure that borrows the caller's stack. The
// lifetime is erased for the hand-over, and `join2` does not return (or unwind) before the
// helper has finished with it; each unsafe block says why it holds.
#![allow(unsafe_code)]

use std::any::Any;
use std::cell::{RefCell, UnsafeCell};
use std::panic::{AssertUnwindSafe, catch_unwind, resume_unwind};
use std::sync::atomic::{AtomicBool, AtomicU8, Ordering};
use std::sync::{Arc, Mutex, PoisonError};
use std::thread::{self, JoinHandle};
use std::time::{Duration, Instant};

use crate::linalg::{Parallelism, parallelism, sequentially};

/// How long an idle helper spins before it parks.
const SPIN: Duration = Duration::from_micros(200);

const IDLE: u8 = 0;
const PENDING: u8 = 1;
const RUNNING: u8 = 2;
const DONE: u8 = 3;
const STOP: u8 = 4;

type Job = *mut (dyn FnMut() + Send + 'static);

struct Shared {
    /// `IDLE` → `PENDING` (the caller posted a job) → `RUNNING` (the helper took it) → `DONE`
    /// → `IDLE` (the caller saw it); or `PENDING` → `IDLE` (the caller took it back).
    state: AtomicU8,
    /// The posted job. Written by the caller only while the state is `IDLE` (before it
    /// publishes `PENDING` with a release store), read by the helper only after it moved the
    /// state from `PENDING` to `RUNNING` (acquire).
    job: UnsafeCell<Option<Job>>,
    /// The helper is about to park or parked (the caller then unparks it).
    sleeping: AtomicBool,
    /// A panic of the job on the helper, handed back to the caller.
    panic: Mutex<Option<Box<dyn Any + Send>>>,
}

// SAFETY: `job` is accessed by one thread at a time, handed over through `state` with
// release/acquire ordering (see the field's comment); everything else is atomic or locked.
unsafe impl Sync for Shared {}
// SAFETY: the pointer in `job` refers to a `Send` closure; see `Sync` above.
unsafe impl Send for Shared {}

/// A helper thread for [`join2`], owned by one calling thread.
struct Pair {
    shared: Arc<Shared>,
    helper: Option<JoinHandle<()>>,
}

impl Pair {
    fn new() -> std::io::Result<Self> {
        let shared = Arc::new(Shared {
            state: AtomicU8::new(IDLE),
            job: UnsafeCell::new(None),
            sleeping: AtomicBool::new(false),
            panic: Mutex::new(None),
        });
        let s = Arc::clone(&shared);
        let helper = thread::Builder::new()
            .name("kestrel-nn-pair".into())
            .spawn(move || helper_loop(&s))?;
        Ok(Self {
            shared,
            helper: Some(helper),
        })
    }

    fn join<RA, RB>(&self, a: impl FnOnce() -> RA, b: impl FnOnce() -> RB + Send) -> (RA, RB)
    where
        RB: Send,
    {
        let sh = &*self.shared;
        let mut b = Some(b);
        let mut rb = None;
        let mut job = || {
            if let Some(f) = b.take() {
                rb = Some(sequentially(f));
            }
        };
        let ptr: *mut (dyn FnMut() + Send + '_) = &mut job;
        // SAFETY: only the lifetime is changed. The helper calls the job only between its
        // PENDING → RUNNING exchange and its DONE store, and this function does not return
        // or unwind (`a` runs under `catch_unwind`) before it has either taken the job back
        // (PENDING → IDLE, so the helper never saw it) or seen DONE.
        // (An `as` cast may not lengthen a trait object's lifetime.)
        #[allow(clippy::transmute_ptr_to_ptr)]
        let ptr: Job = unsafe { std::mem::transmute(ptr) };
        // SAFETY: the state is IDLE (every join leaves it so), so the helper does not touch
        // `job` until the release store below publishes it.
        unsafe { *sh.job.get() = Some(ptr) };
        sh.state.store(PENDING, Ordering::SeqCst);
        if sh.sleeping.load(Ordering::SeqCst)
            && let Some(h) = &self.helper
        {
            h.thread().unpark();
        }
        let ra = catch_unwind(AssertUnwindSafe(|| sequentially(a)));
        if sh
            .state
            .compare_exchange(PENDING, IDLE, Ordering::AcqRel, Ordering::Acquire)
            .is_ok()
        {
            // Taken back before the helper started it: run it here.
            // SAFETY: the helper never took the job (the state went PENDING → IDLE), so the
            // slot is ours again.
            unsafe { *sh.job.get() = None };
            job();
        } else {
            while sh.state.load(Ordering::Acquire) != DONE {
                std::hint::spin_loop();
            }
            sh.state.store(IDLE, Ordering::Release);
        }
        let helper_panic = sh
            .panic
            .lock()
            .unwrap_or_else(PoisonError::into_inner)
            .take();
        let ra = match ra {
            Ok(v) => v,
            Err(p) => resume_unwind(p),
        };
        if let Some(p) = helper_panic {
            resume_unwind(p);
        }
        match rb {
            Some(v) => (ra, v),
            // `job` ran to its end on one thread or the other, or its panic was resumed.
            None => unreachable!("join2: the second closure did not run"),
        }
    }
}

impl Drop for Pair {
    fn drop(&mut self) {
        self.shared.state.store(STOP, Ordering::SeqCst);
        if let Some(h) = self.helper.take() {
            h.thread().unpark();
            // A helper panic was already handed over; nothing is left to report.
            let _ = h.join();
        }
    }
}

fn helper_loop(sh: &Shared) {
    let mut idle_since = Instant::now();
    let mut spins = 0u32;
    loop {
        match sh.state.load(Ordering::Acquire) {
            STOP => return,
            PENDING => {
                if sh
                    .state
                    .compare_exchange(PENDING, RUNNING, Ordering::AcqRel, Ordering::Acquire)
                    .is_ok()
                {
                    // SAFETY: the exchange made the job ours until the DONE store; the
                    // caller wrote the slot before publishing PENDING.
                    let job = unsafe { (*sh.job.get()).take() };
                    if let Some(f) = job {
                        // SAFETY: the caller keeps the closure alive until it sees DONE.
                        let r = catch_unwind(AssertUnwindSafe(|| unsafe { (*f)() }));
                        if let Err(p) = r {
                            *sh.panic.lock().unwrap_or_else(PoisonError::into_inner) = Some(p);
                        }
                    }
                    sh.state.store(DONE, Ordering::Release);
                    idle_since = Instant::now();
                }
                continue;
            }
            _ => {}
        }
        std::hint::spin_loop();
        spins = spins.wrapping_add(1);
        if spins.is_multiple_of(256) && idle_since.elapsed() > SPIN {
            sh.sleeping.store(true, Ordering::SeqCst);
            let s = sh.state.load(Ordering::SeqCst);
            if s != PENDING && s != STOP {
                thread::park_timeout(Duration::from_millis(50));
            }
            sh.sleeping.store(false, Ordering::SeqCst);
            idle_since = Instant::now();
        }
    }
}

thread_local! {
    static PAIR: RefCell<Option<Pair>> = const { RefCell::new(None) };
}

/// Runs `a` and `b` and returns both results: on two cores when the calling thread's
/// [`Parallelism`] is [`Parallelism::Pair`] or allows more than one thread of the pool,
/// otherwise `a` then `b`.
///
/// On two cores `b` goes to a helper thread of the calling thread (started at the first call
/// and kept until the thread ends), which spins while calls come and parks after about
/// 200 µs without any; if the helper has not started `b` when `a` is done, the caller runs
/// it. Both run their matrix products sequentially, so the results are bitwise those of the
/// sequential order. A panic in either is resumed on the caller after both have finished.
/// Nested calls (from inside `a` or `b`) run sequentially.
///
/// ```
/// use kestrel_nn::{Parallelism, join2, set_parallelism};
/// set_parallelism(Parallelism::Pair);
/// let (x, y) = join2(|| (0..1000u64).sum::<u64>(), || (0..10u64).product::<u64>());
/// assert_eq!((x, y), (499_500, 0));
/// set_parallelism(Parallelism::Sequential);
/// ```
pub fn join2<RA, RB>(a: impl FnOnce() -> RA, b: impl FnOnce() -> RB + Send) -> (RA, RB)
where
    RB: Send,
{
    let two = match parallelism() {
        Parallelism::Sequential | Parallelism::Rayon(1) => false,
        Parallelism::Rayon(_) | Parallelism::Pair => true,
    };
    if !two {
        let ra = a();
        return (ra, b());
    }
    PAIR.with(|cell| {
        let Ok(mut slot) = cell.try_borrow_mut() else {
            // A join2 of this thread is in progress (unreachable: its closures run
            // sequentially, which never comes here); run in order.
            let ra = a();
            return (ra, b());
        };
        if slot.is_none() {
            // Without a helper thread (the system refused one) run in order.
            *slot = Pair::new().ok();
        }
        if let Some(p) = slot.as_ref() {
            p.join(a, b)
        } else {
            let ra = sequentially(a);
            (ra, sequentially(b))
        }
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::set_parallelism;

    fn on_two<R>(f: impl FnOnce() -> R) -> R {
        set_parallelism(Parallelism::Pair);
        let r = catch_unwind(AssertUnwindSafe(f));
        set_parallelism(Parallelism::Sequential);
        r.unwrap_or_else(|p| resume_unwind(p))
    }

    #[test]
    fn both_results_come_back_on_two_threads_and_on_one() {
        for two in [false, true] {
            let run = || {
                let mut acc = Vec::new();
                for i in 0..2000u64 {
                    let v: Vec<u64> = (0..i % 50).collect();
                    let (x, y) = join2(|| i * 3, || v.iter().sum::<u64>());
                    acc.push((x, y));
                }
                acc
            };
            let got = if two { on_two(run) } else { run() };
            let want: Vec<(u64, u64)> = (0..2000u64)
                .map(|i| (i * 3, (0..i % 50).sum::<u64>()))
                .collect();
            assert_eq!(got, want, "two threads: {two}");
        }
    }

    #[test]
    fn the_second_closure_runs_on_the_helper_when_it_is_awake() {
        on_two(|| {
            let me = thread::current().id();
            let mut elsewhere = 0;
            for _ in 0..200 {
                // The first closure waits long enough for a spinning helper to take the
                // second one.
                let ((), id) = join2(
                    || {
                        let t = Instant::now();
                        while t.elapsed() < Duration::from_micros(50) {
                            std::hint::spin_loop();
                        }
                    },
                    || thread::current().id(),
                );
                elsewhere += usize::from(id != me);
            }
            // On a machine with one core the helper may never get to run; with two it
            // takes nearly all of them. Either way every result came back.
            if thread::available_parallelism().map_or(1, usize::from) >= 2 {
                assert!(elsewhere > 0, "the helper never ran a job");
            }
        });
    }

    #[test]
    fn a_panic_on_either_side_reaches_the_caller_after_both_ran() {
        for side in ["a", "b"] {
            let r = catch_unwind(AssertUnwindSafe(|| {
                on_two(|| {
                    join2(
                        || assert_ne!(side, "a", "side a"),
                        || assert_ne!(side, "b", "side b"),
                    )
                })
            }));
            let msg = r.expect_err("the panic must propagate");
            let text = msg.downcast_ref::<String>().cloned().unwrap_or_default();
            assert!(text.contains(&format!("side {side}")), "{text}");
            // The pair is still usable after a panic.
            assert_eq!(on_two(|| join2(|| 1, || 2)), (1, 2));
        }
    }

    #[test]
    fn the_closures_multiply_sequentially() {
        on_two(|| {
            let (pa, pb) = join2(parallelism, parallelism);
            assert_eq!(pa, Parallelism::Sequential);
            assert_eq!(pb, Parallelism::Sequential);
            assert_eq!(parallelism(), Parallelism::Pair);
        });
    }
}
