//! Studies whose instances are still arriving: an upload, a STOW-RS request
//! or a DIMSE association that has stored some of a study's instances and
//! not yet ended. Until it ends the study is not complete, whatever its
//! grid looks like: half a zip's phases make a regular grid too.
//!
//! Kept in memory for this server's own transfers; other servers on the
//! same store learn of them from this server's row in `arrivals`, which
//! [`Archive::renew_arrivals`](crate::service::storage::archive::Archive::renew_arrivals)
//! keeps stamped while they last.

use std::collections::{HashMap, HashSet};
use std::sync::{Arc, Mutex, MutexGuard};

#[derive(Default)]
struct Held {
    /// How many transfers under way hold instances of each study.
    counts: HashMap<String, usize>,
    /// Studies whose last transfer here ended since the last renewal.
    ended: HashSet<String>,
}

/// The studies transfers under way on this server hold.
#[derive(Clone, Default)]
pub struct Arrivals(Arc<Mutex<Held>>);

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
        self.lock().counts.contains_key(study_uid)
    }

    /// The studies held now, and those let go since the last call.
    pub fn take_changes(&self) -> (Vec<String>, Vec<String>) {
        let mut held = self.lock();
        let ended = std::mem::take(&mut held.ended);
        (
            held.counts.keys().cloned().collect(),
            ended
                .into_iter()
                .filter(|u| !held.counts.contains_key(u))
                .collect(),
        )
    }

    fn lock(&self) -> MutexGuard<'_, Held> {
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
    /// Notes that this transfer stored (or met) an instance of
    /// `study_uid`; true the first time it notes that study.
    pub fn note(&self, study_uid: Option<&str>) -> bool {
        let Some(uid) = study_uid else { return false };
        let mut mine = self.studies.lock().unwrap_or_else(|e| e.into_inner());
        let first = mine.insert(uid.to_owned());
        if first {
            *self
                .arrivals
                .lock()
                .counts
                .entry(uid.to_owned())
                .or_default() += 1;
        }
        first
    }
}

impl Drop for Transfer {
    fn drop(&mut self) {
        let mine = std::mem::take(self.studies.get_mut().unwrap_or_else(|e| e.into_inner()));
        let mut held = self.arrivals.lock();
        for uid in mine {
            if let Some(n) = held.counts.get_mut(&uid) {
                *n -= 1;
                if *n == 0 {
                    held.counts.remove(&uid);
                    held.ended.insert(uid);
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
        assert!(a.note(Some("1.2")));
        assert!(!a.note(Some("1.2")));
        assert!(!a.note(None));
        assert!(b.note(Some("1.2")));
        b.note(Some("1.3"));
        assert!(arrivals.arriving("1.2") && arrivals.arriving("1.3"));
        drop(a);
        assert!(arrivals.arriving("1.2"), "b still holds it");
        let (mut held, ended) = arrivals.take_changes();
        held.sort();
        assert_eq!((held, ended), (vec!["1.2".into(), "1.3".into()], vec![]));
        drop(b);
        assert!(!arrivals.arriving("1.2") && !arrivals.arriving("1.3"));
        assert!(arrivals.lock().counts.is_empty());
        let (held, mut ended) = arrivals.take_changes();
        ended.sort();
        assert_eq!(
            (held, ended),
            (vec![], vec!["1.2".to_owned(), "1.3".into()])
        );
        assert_eq!(arrivals.take_changes(), (vec![], vec![]));
    }
}
