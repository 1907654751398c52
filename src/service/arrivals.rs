//! Studies whose instances are still arriving: an upload, a STOW-RS request
//! or a DIMSE association that has stored some of a study's instances and
//! not yet ended. Until it ends the study is not complete, whatever its
//! grid looks like: half a zip's phases make a regular grid too.
//!
//! Kept in memory: it tells about this server's own transfers (a second
//! server on the same store sees only the quiet period).

use std::collections::{HashMap, HashSet};
use std::sync::{Arc, Mutex, MutexGuard};

/// How many transfers under way hold instances of each study.
#[derive(Clone, Default)]
pub struct Arrivals(Arc<Mutex<HashMap<String, usize>>>);

impl Arrivals {
    /// A transfer's handle: the studies it notes count as arriving until
    /// it is dropped.
    pub fn transfer(&self) -> Transfer {
        Transfer {
            arrivals: self.clone(),
            studies: Mutex::new(HashSet::new()),
        }
    }

    /// Whether a transfer under way holds instances of `study_uid`.
    pub fn arriving(&self, study_uid: &str) -> bool {
        self.lock().contains_key(study_uid)
    }

    fn lock(&self) -> MutexGuard<'_, HashMap<String, usize>> {
        // The map stays consistent under a panic elsewhere: every change
        // is one insert or one removal.
        self.0.lock().unwrap_or_else(|e| e.into_inner())
    }
}

/// One transfer (request or association) under way.
pub struct Transfer {
    arrivals: Arrivals,
    studies: Mutex<HashSet<String>>,
}

impl Transfer {
    /// Notes that this transfer stored (or met) an instance of `study_uid`.
    pub fn note(&self, study_uid: Option<&str>) {
        let Some(uid) = study_uid else { return };
        let mut mine = self.studies.lock().unwrap_or_else(|e| e.into_inner());
        if mine.insert(uid.to_owned()) {
            *self.arrivals.lock().entry(uid.to_owned()).or_default() += 1;
        }
    }
}

impl Drop for Transfer {
    fn drop(&mut self) {
        let mine = std::mem::take(self.studies.get_mut().unwrap_or_else(|e| e.into_inner()));
        let mut all = self.arrivals.lock();
        for uid in mine {
            if let Some(n) = all.get_mut(&uid) {
                *n -= 1;
                if *n == 0 {
                    all.remove(&uid);
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_study_arrives_until_every_transfer_holding_it_ends() {
        let arrivals = Arrivals::default();
        let a = arrivals.transfer();
        let b = arrivals.transfer();
        assert!(!arrivals.arriving("1.2"));
        a.note(Some("1.2"));
        a.note(Some("1.2"));
        a.note(None);
        b.note(Some("1.2"));
        b.note(Some("1.3"));
        assert!(arrivals.arriving("1.2") && arrivals.arriving("1.3"));
        drop(a);
        assert!(arrivals.arriving("1.2"), "b still holds it");
        drop(b);
        assert!(!arrivals.arriving("1.2") && !arrivals.arriving("1.3"));
        assert!(arrivals.lock().is_empty());
    }
}
