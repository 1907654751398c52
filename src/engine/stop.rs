//! Stopping a running reconstruction: a cancel flag and a deadline, given as
//! plain values by whoever runs the engine (the engine reads no clock of its
//! own accord and does no I/O).
//!
//! The long loops (the alpha scan, the bootstrap, the likelihood grids) call
//! [`checkpoint`]. When the flag is set or the deadline has passed, the
//! checkpoint unwinds to [`run`], which returns [`Stopped`]: threading a
//! `Result` through every numeric routine for a condition that only ends the
//! whole computation would touch every signature for no gain. The unwind
//! uses `resume_unwind`, so no panic hook runs and nothing is printed.

use std::cell::RefCell;
use std::panic::{AssertUnwindSafe, catch_unwind, resume_unwind};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Instant;

/// When a computation must stop.
#[derive(Debug, Clone, Default)]
pub struct Control {
    /// Set by another thread to stop (a cancel, a lost lease).
    pub cancel: Option<Arc<AtomicBool>>,
    /// The time limit.
    pub deadline: Option<Instant>,
}

/// Why a computation stopped before its end.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum Stopped {
    #[error("canceled")]
    Canceled,
    #[error("the time limit was reached")]
    TimeLimit,
}

impl Control {
    /// Why the computation should stop now, if it should.
    pub fn stopped(&self) -> Option<Stopped> {
        if self
            .cancel
            .as_ref()
            .is_some_and(|c| c.load(Ordering::Relaxed))
        {
            return Some(Stopped::Canceled);
        }
        if self.deadline.is_some_and(|d| Instant::now() >= d) {
            return Some(Stopped::TimeLimit);
        }
        None
    }
}

thread_local! {
    static CURRENT: RefCell<Option<Control>> = const { RefCell::new(None) };
}

/// Restores the previous control when `run` ends, however it ends.
struct Installed(Option<Control>);

impl Drop for Installed {
    fn drop(&mut self) {
        let previous = self.0.take();
        CURRENT.with(|c| *c.borrow_mut() = previous);
    }
}

/// Runs `f` under `control` on this thread: [`checkpoint`]s inside stop it.
/// Panics that are not a stop propagate unchanged.
pub fn run<T>(control: &Control, f: impl FnOnce() -> T) -> Result<T, Stopped> {
    if let Some(s) = control.stopped() {
        return Err(s);
    }
    let previous = CURRENT.with(|c| c.borrow_mut().replace(control.clone()));
    let _restore = Installed(previous);
    match catch_unwind(AssertUnwindSafe(f)) {
        Ok(v) => Ok(v),
        Err(payload) => match payload.downcast::<Stopped>() {
            Ok(s) => Err(*s),
            Err(other) => resume_unwind(other),
        },
    }
}

/// Stops the computation if its control says so; free outside [`run`].
#[inline]
pub fn checkpoint() {
    let stop = CURRENT.with(|c| c.borrow().as_ref().and_then(Control::stopped));
    if let Some(s) = stop {
        resume_unwind(Box::new(s));
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::time::Duration;

    #[test]
    fn a_set_flag_stops_at_the_next_checkpoint() {
        let flag = Arc::new(AtomicBool::new(false));
        let control = Control {
            cancel: Some(flag.clone()),
            deadline: None,
        };
        let mut reached = 0;
        let r = run(&control, || {
            for i in 0..100 {
                if i == 10 {
                    flag.store(true, Ordering::Relaxed);
                }
                checkpoint();
                reached = i;
            }
        });
        assert_eq!(r, Err(Stopped::Canceled));
        assert_eq!(reached, 9);
        // Outside run, checkpoints do nothing.
        checkpoint();
    }

    #[test]
    fn a_passed_deadline_stops_and_others_panics_pass_through() {
        let control = Control {
            cancel: None,
            deadline: Some(Instant::now() + Duration::from_millis(20)),
        };
        let r = run(&control, || {
            loop {
                checkpoint();
                std::thread::sleep(Duration::from_millis(1));
            }
        });
        assert_eq!(r, Err(Stopped::TimeLimit));
        assert_eq!(run(&Control::default(), || 7), Ok(7));
        let other = catch_unwind(|| run(&Control::default(), || panic!("boom")));
        assert!(other.is_err());
    }
}
