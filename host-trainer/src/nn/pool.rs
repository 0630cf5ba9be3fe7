//! A persistent thread pool for running independent networks side by side (twin critics, ensemble
//! members), written on `std::thread` + `std::sync` so no extra crate is needed.
//!
//! Determinism: a job is a whole closure, always executed start to finish on ONE thread, and jobs
//! share no mutable state, so results do not depend on which thread ran which job or in what order.
//! Every worker copies the FTZ/DAZ mode of the thread that created the pool, so all threads round
//! subnormals the same way (call [`flush_denormals`](super::flush_denormals) before [`Pool::new`]).
//!
//! Why persistent: the issue measured two critic updates at 490/s sequentially and about 850/s with
//! a persistent pool; spawning threads per update costs tens of microseconds each time
//! (`benches/nn.rs` compares it with `std::thread::scope`).

use std::collections::VecDeque;
use std::panic::{catch_unwind, resume_unwind, AssertUnwindSafe};
use std::sync::{mpsc, Arc, Condvar, Mutex};
use std::thread::JoinHandle;

type Job = Box<dyn FnOnce() + Send + 'static>;

/// A job borrowed for the duration of one [`Pool::run`] call.
pub type ScopedJob<'a> = Box<dyn FnOnce() + Send + 'a>;

/// One call's work: a queue of jobs and a count of those not yet finished.
struct Batch {
    queue: Mutex<VecDeque<Job>>,
    remaining: Mutex<usize>,
    all_done: Condvar,
    panic: Mutex<Option<Box<dyn std::any::Any + Send>>>,
}

impl Batch {
    /// Runs queued jobs until the queue is empty; called by the workers and by the caller.
    fn drain(&self) {
        loop {
            // Take the job out before running it so the lock is not held during the work.
            let job = lock(&self.queue).pop_front();
            let Some(job) = job else { return };
            if let Err(p) = catch_unwind(AssertUnwindSafe(job)) {
                lock(&self.panic).get_or_insert(p);
            }
            let mut left = lock(&self.remaining);
            *left -= 1;
            if *left == 0 {
                self.all_done.notify_all();
            }
        }
    }
}

fn lock<T>(m: &Mutex<T>) -> std::sync::MutexGuard<'_, T> {
    // Jobs run under catch_unwind, so no lock is ever poisoned by a job; recover anyway.
    m.lock().unwrap_or_else(std::sync::PoisonError::into_inner)
}

/// A fixed set of worker threads; the calling thread works too, so `Pool::new(2)` uses two cores.
pub struct Pool {
    senders: Vec<mpsc::Sender<Arc<Batch>>>,
    handles: Vec<JoinHandle<()>>,
}

impl Pool {
    /// A pool of `threads` threads in total (the caller plus `threads - 1` workers). `threads <= 1`
    /// runs everything on the caller, in order.
    pub fn new(threads: usize) -> Self {
        let flush = super::denormals_flushed();
        let mut senders = Vec::new();
        let mut handles = Vec::new();
        for i in 1..threads.max(1) {
            let (tx, rx) = mpsc::channel::<Arc<Batch>>();
            let handle = std::thread::Builder::new()
                .name(format!("nn-pool-{i}"))
                .spawn(move || {
                    if flush {
                        super::flush_denormals();
                    }
                    while let Ok(batch) = rx.recv() {
                        batch.drain();
                    }
                })
                .expect("nn::Pool: cannot spawn a worker thread");
            senders.push(tx);
            handles.push(handle);
        }
        Pool { senders, handles }
    }

    /// Total threads, the caller included.
    pub fn threads(&self) -> usize {
        self.senders.len() + 1
    }

    /// Runs every job to completion, spreading them over the pool, and returns when all are done.
    /// A panic in a job is re-raised here after the others have finished.
    pub fn run<'a>(&self, jobs: Vec<ScopedJob<'a>>) {
        if jobs.len() <= 1 || self.senders.is_empty() {
            jobs.into_iter().for_each(|j| j());
            return;
        }
        let n = jobs.len();
        let queue: VecDeque<Job> = jobs
            .into_iter()
            .map(|j| {
                // SAFETY: the closure may borrow data living for 'a. We erase that lifetime only to
                // pass it through the channel; `run` does not return (not even by unwinding: every
                // job runs under catch_unwind) until `remaining` is zero, i.e. until every job has
                // been called and dropped, so no borrow outlives 'a.
                unsafe { std::mem::transmute::<ScopedJob<'a>, Job>(j) }
            })
            .collect();
        let batch = Arc::new(Batch {
            queue: Mutex::new(queue),
            remaining: Mutex::new(n),
            all_done: Condvar::new(),
            panic: Mutex::new(None),
        });
        for tx in self.senders.iter().take(n - 1) {
            // A worker that is gone leaves its share in the queue; the caller drains it below.
            let _ = tx.send(Arc::clone(&batch));
        }
        batch.drain();
        let mut left = lock(&batch.remaining);
        while *left > 0 {
            left = batch
                .all_done
                .wait(left)
                .unwrap_or_else(std::sync::PoisonError::into_inner);
        }
        drop(left);
        let panic = lock(&batch.panic).take();
        if let Some(p) = panic {
            resume_unwind(p);
        }
    }

    /// Runs `a` and `b` side by side and returns both results.
    pub fn join<A, B, RA, RB>(&self, a: A, b: B) -> (RA, RB)
    where
        A: FnOnce() -> RA + Send,
        B: FnOnce() -> RB + Send,
        RA: Send,
        RB: Send,
    {
        let (mut ra, mut rb) = (None, None);
        self.run(vec![
            Box::new(|| ra = Some(a())),
            Box::new(|| rb = Some(b())),
        ]);
        (
            ra.expect("join: first job did not run"),
            rb.expect("join: second job did not run"),
        )
    }

    /// Calls `f(i, &mut items[i])` for every item, items spread over the pool.
    pub fn for_each_mut<T, F>(&self, items: &mut [T], f: F)
    where
        T: Send,
        F: Fn(usize, &mut T) + Sync,
    {
        let f = &f;
        let jobs: Vec<ScopedJob<'_>> = items
            .iter_mut()
            .enumerate()
            .map(|(i, item)| Box::new(move || f(i, item)) as ScopedJob<'_>)
            .collect();
        self.run(jobs);
    }
}

impl Drop for Pool {
    fn drop(&mut self) {
        // Closing the channels ends the workers' loops.
        self.senders.clear();
        for h in self.handles.drain(..) {
            let _ = h.join();
        }
    }
}

impl std::fmt::Debug for Pool {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Pool")
            .field("threads", &self.threads())
            .finish()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_job_runs_once_and_results_match_sequential() {
        let work = |i: usize, v: &mut Vec<f32>| {
            let mut x = i as f32 + 0.5;
            for k in 0..10_000 {
                x = (x * 1.000_1 + k as f32 * 1e-4).sin();
                v.push(x);
            }
        };
        let mut seq: Vec<Vec<f32>> = vec![Vec::new(); 7];
        Pool::new(1).for_each_mut(&mut seq, work);
        let pool = Pool::new(3);
        for _ in 0..20 {
            let mut par: Vec<Vec<f32>> = vec![Vec::new(); 7];
            pool.for_each_mut(&mut par, work);
            assert_eq!(par, seq);
        }
    }

    #[test]
    fn join_returns_both_results() {
        let pool = Pool::new(2);
        let data = [1, 2, 3];
        let (a, b) = pool.join(|| data.iter().sum::<i32>(), || data.len());
        assert_eq!((a, b), (6, 3));
    }

    #[test]
    fn a_panicking_job_is_reraised_after_the_others_finish() {
        let pool = Pool::new(2);
        let mut done = [false; 4];
        let r = catch_unwind(AssertUnwindSafe(|| {
            pool.for_each_mut(&mut done, |i, d| {
                if i == 1 {
                    panic!("job one fails");
                }
                *d = true;
            })
        }));
        assert!(r.is_err());
        assert_eq!(done, [true, false, true, true]);
        // The pool still works afterwards.
        let (a, b) = pool.join(|| 1, || 2);
        assert_eq!(a + b, 3);
    }

    #[cfg(target_arch = "x86_64")]
    #[test]
    fn workers_copy_the_creators_denormal_mode() {
        std::thread::spawn(|| {
            crate::nn::flush_denormals();
            let pool = Pool::new(2);
            let mut flags = [false; 4];
            // Each job sleeps, so the caller cannot take them all and the worker runs some.
            pool.for_each_mut(&mut flags, |_, f| {
                std::thread::sleep(std::time::Duration::from_millis(5));
                *f = crate::nn::denormals_flushed();
            });
            assert_eq!(flags, [true; 4]);
        })
        .join()
        .unwrap();
    }
}
