//! A few threads kept for the life of their owner, each running the task it is handed and
//! sleeping between tasks: what the learner's update and the Python package's `VecEnv` use
//! instead of spawning threads on every call (a scoped spawn and join costs about 60 µs on a
//! 2-core VM, 3 % of an update at batch 128). No thread spins: workers wait on a condition
//! variable for the next task, the caller on another for the last worker to finish.

use std::panic::{AssertUnwindSafe, catch_unwind, resume_unwind};
use std::sync::{Arc, Condvar, Mutex, MutexGuard};
use std::thread::JoinHandle;

/// `threads − 1` workers; the caller of [`Pool::broadcast`] is the last thread.
pub struct Pool {
    shared: Arc<Shared>,
    workers: Vec<JoinHandle<()>>,
    /// One broadcast at a time (a `Maddpg` clone shares its pool).
    caller: Mutex<()>,
}

struct Shared {
    state: Mutex<State>,
    task_ready: Condvar,
    task_done: Condvar,
}

/// The task of the current broadcast, its lifetime erased: [`Pool::broadcast`] does not return
/// while a worker may still call it.
#[derive(Clone, Copy)]
struct Task(*const (dyn Fn() + Sync));

// SAFETY: the pointee is `Sync`, and it outlives every use (see `Task`).
unsafe impl Send for Task {}

struct State {
    /// Bumped for each broadcast: a worker runs each generation's task once.
    generation: u64,
    task: Option<Task>,
    /// Workers still running the current task.
    running: usize,
    /// A worker's panic payload of the current task, raised again by the caller.
    panic: Option<Box<dyn std::any::Any + Send>>,
    shutdown: bool,
}

impl Pool {
    /// A pool of `threads` threads in all (the caller's included); 1 spawns none.
    ///
    /// # Panics
    /// If the OS refuses a thread.
    pub fn new(threads: usize) -> Pool {
        let shared = Arc::new(Shared {
            state: Mutex::new(State {
                generation: 0,
                task: None,
                running: 0,
                panic: None,
                shutdown: false,
            }),
            task_ready: Condvar::new(),
            task_done: Condvar::new(),
        });
        let workers = (1..threads.max(1))
            .map(|k| {
                let s = Arc::clone(&shared);
                std::thread::Builder::new()
                    .name(format!("uavnes-pool-{k}"))
                    .spawn(move || worker(&s))
                    .expect("spawning a pool thread")
            })
            .collect();
        Pool {
            shared,
            workers,
            caller: Mutex::new(()),
        }
    }

    /// Threads in all, the caller's included.
    pub fn threads(&self) -> usize {
        self.workers.len() + 1
    }

    /// Runs `task` once on every thread of the pool, the caller's included, and returns when
    /// all have returned. A panic in any of them is raised here, after all have returned.
    pub fn broadcast(&self, task: &(dyn Fn() + Sync)) {
        let _one = lock(&self.caller);
        if self.workers.is_empty() {
            return task();
        }
        // SAFETY: only the lifetime is erased; `task` outlives this call, and the wait below
        // does not end before every worker is done with it.
        let erased: &'static (dyn Fn() + Sync) = unsafe { std::mem::transmute(task) };
        {
            let mut st = lock(&self.shared.state);
            st.generation += 1;
            st.task = Some(Task(erased));
            st.running = self.workers.len();
            st.panic = None;
        }
        self.shared.task_ready.notify_all();
        let mine = catch_unwind(AssertUnwindSafe(task));
        let mut st = lock(&self.shared.state);
        while st.running > 0 {
            st = self
                .shared
                .task_done
                .wait(st)
                .unwrap_or_else(|e| e.into_inner());
        }
        st.task = None;
        let theirs = st.panic.take();
        drop(st);
        if let Err(p) = mine {
            resume_unwind(p);
        }
        if let Some(p) = theirs {
            resume_unwind(p);
        }
    }
}

/// A poisoned lock only means a task panicked; the state it guards stays consistent.
fn lock<T>(m: &Mutex<T>) -> MutexGuard<'_, T> {
    m.lock().unwrap_or_else(|e| e.into_inner())
}

fn worker(s: &Shared) {
    let mut seen = 0;
    loop {
        let task = {
            let mut st = lock(&s.state);
            while st.generation == seen && !st.shutdown {
                st = s.task_ready.wait(st).unwrap_or_else(|e| e.into_inner());
            }
            if st.shutdown {
                return;
            }
            seen = st.generation;
            st.task.expect("a new generation has a task")
        };
        // SAFETY: the broadcast that published `task` waits for this worker before returning.
        let r = catch_unwind(AssertUnwindSafe(|| unsafe { (*task.0)() }));
        let mut st = lock(&s.state);
        if let Err(p) = r {
            st.panic.get_or_insert(p);
        }
        st.running -= 1;
        if st.running == 0 {
            s.task_done.notify_all();
        }
    }
}

impl Drop for Pool {
    fn drop(&mut self) {
        lock(&self.shared.state).shutdown = true;
        self.shared.task_ready.notify_all();
        for w in self.workers.drain(..) {
            let _ = w.join();
        }
    }
}

impl std::fmt::Debug for Pool {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "Pool({} threads)", self.threads())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::atomic::{AtomicUsize, Ordering};

    #[test]
    fn every_thread_runs_each_task_once() {
        let pool = Pool::new(3);
        let count = AtomicUsize::new(0);
        for round in 1..=50 {
            pool.broadcast(&|| {
                count.fetch_add(1, Ordering::SeqCst);
            });
            assert_eq!(count.load(Ordering::SeqCst), 3 * round);
        }
    }

    #[test]
    fn a_task_borrows_the_callers_data_and_shares_a_queue() {
        let pool = Pool::new(2);
        let mut out = vec![0usize; 100];
        {
            let queue = Mutex::new(out.iter_mut().enumerate());
            pool.broadcast(&|| {
                while let Some((i, o)) = lock(&queue).next() {
                    *o = i * i;
                }
            });
        }
        assert!(out.iter().enumerate().all(|(i, &o)| o == i * i));
    }

    #[test]
    fn a_workers_panic_reaches_the_caller_and_the_pool_goes_on() {
        let pool = Pool::new(2);
        let caller = std::thread::current().id();
        let r = catch_unwind(AssertUnwindSafe(|| {
            pool.broadcast(&|| {
                if std::thread::current().id() != caller {
                    panic!("worker task failed");
                }
            })
        }));
        let msg = r.expect_err("the panic is raised in the caller");
        assert_eq!(msg.downcast_ref::<&str>(), Some(&"worker task failed"));
        let count = AtomicUsize::new(0);
        pool.broadcast(&|| {
            count.fetch_add(1, Ordering::SeqCst);
        });
        assert_eq!(count.load(Ordering::SeqCst), 2);
    }

    #[test]
    fn one_thread_spawns_nothing() {
        let pool = Pool::new(1);
        assert_eq!(pool.threads(), 1);
        let here = std::thread::current().id();
        pool.broadcast(&|| assert_eq!(std::thread::current().id(), here));
    }
}
