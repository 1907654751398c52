//! A dedicated pool of threads for the engine's CPU work, at a lower
//! scheduling priority than the async runtime, so the API keeps answering
//! while every worker computes.

use std::sync::mpsc;
use std::sync::{Arc, Mutex};

type Task = Box<dyn FnOnce() + Send>;

#[derive(Clone)]
pub struct CpuPool {
    tx: mpsc::Sender<Task>,
}

/// Nice value of the pool's threads (0 is normal, 19 the lowest).
const NICE: i32 = 19;

#[cfg(target_os = "linux")]
fn lower_priority() {
    // On Linux, PRIO_PROCESS with who = 0 applies to the calling thread only.
    // SAFETY: setpriority has no memory-safety preconditions.
    let rc = unsafe { libc::setpriority(libc::PRIO_PROCESS, 0, NICE) };
    if rc != 0 {
        tracing::debug!("could not lower the priority of an analysis thread");
    }
}

#[cfg(not(target_os = "linux"))]
fn lower_priority() {}

impl CpuPool {
    pub fn new(threads: usize) -> Self {
        let (tx, rx) = mpsc::channel::<Task>();
        let rx = Arc::new(Mutex::new(rx));
        for n in 0..threads.max(1) {
            let rx = rx.clone();
            let spawned = std::thread::Builder::new()
                .name(format!("analysis-{n}"))
                .spawn(move || {
                    lower_priority();
                    loop {
                        let task = match rx.lock() {
                            Ok(guard) => guard.recv(),
                            Err(_) => return,
                        };
                        match task {
                            Ok(task) => task(),
                            Err(_) => return,
                        }
                    }
                });
            if let Err(e) = spawned {
                tracing::error!(error = %e, "cannot start an analysis thread");
            }
        }
        Self { tx }
    }

    /// Runs `f` on the pool; the answer arrives on the returned channel
    /// (closed without an answer if `f` panicked).
    pub fn run<T: Send + 'static>(
        &self,
        f: impl FnOnce() -> T + Send + 'static,
    ) -> tokio::sync::oneshot::Receiver<T> {
        let (tx, rx) = tokio::sync::oneshot::channel();
        let task: Task = Box::new(move || {
            if let Ok(v) = std::panic::catch_unwind(std::panic::AssertUnwindSafe(f)) {
                let _ = tx.send(v);
            }
        });
        if self.tx.send(task).is_err() {
            tracing::error!("the analysis pool has stopped");
        }
        rx
    }
}
