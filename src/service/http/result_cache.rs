//! Finished analyses' responses, kept ready to send. A dashboard polling a
//! finished study analysis (its result up to a megabyte of JSON) then costs
//! one version lookup and a copy, not a read, a serialisation and a
//! compression per request. An entry is keyed by the analysis and its ETag,
//! so a change (a delivery, a stale mark) is a miss.
//!
//! The version itself is asked of the store at most once per `revalidate`
//! per analysis: a change made through this server is seen at once (the
//! store counts them), one made through another server of a cluster within
//! `revalidate`.

use std::collections::{HashMap, VecDeque};
use std::io::Write;
use std::sync::{Arc, Mutex, OnceLock};
use std::time::{Duration, Instant};

use bytes::Bytes;

/// A content coding the cache keeps bodies in.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Coding {
    Br,
    Gzip,
}

impl Coding {
    pub fn as_str(self) -> &'static str {
        match self {
            Self::Br => "br",
            Self::Gzip => "gzip",
        }
    }

    fn index(self) -> usize {
        self as usize
    }

    fn compress(self, body: &[u8]) -> std::io::Result<Vec<u8>> {
        match self {
            Self::Gzip => {
                let mut enc =
                    flate2::write::GzEncoder::new(Vec::new(), flate2::Compression::default());
                enc.write_all(body)?;
                enc.finish()
            }
            Self::Br => {
                // Quality 5: most of brotli's gain at a small part of its cost.
                let mut enc = brotli::CompressorWriter::new(Vec::new(), 64 * 1024, 5, 22);
                enc.write_all(body)?;
                enc.flush()?;
                Ok(enc.into_inner())
            }
        }
    }
}

/// One response body, as JSON and (once asked for) compressed.
pub struct Cached {
    pub tag: String,
    pub identity: Bytes,
    encoded: [OnceLock<Bytes>; 2],
    /// When the store last confirmed `tag`, and its count of changes then.
    confirmed: Mutex<(Instant, u64)>,
}

impl Cached {
    /// The body in `coding`, compressed once, off the async threads; empty
    /// if it could not be (then the identity body is served).
    pub async fn encoded(self: &Arc<Self>, coding: Coding) -> Bytes {
        let slot = &self.encoded[coding.index()];
        if let Some(b) = slot.get() {
            return b.clone();
        }
        let me = self.clone();
        let compressed = tokio::task::spawn_blocking(move || coding.compress(&me.identity))
            .await
            .ok()
            .and_then(Result::ok)
            .map(Bytes::from)
            .unwrap_or_default();
        slot.get_or_init(|| compressed).clone()
    }
}

#[derive(Default)]
struct Inner {
    entries: HashMap<String, Arc<Cached>>,
    /// Insertion order, oldest first, for eviction.
    order: VecDeque<String>,
    bytes: usize,
}

/// At most `budget` bytes of bodies (the gzip copies counted when made).
pub struct ResultCache {
    inner: Mutex<Inner>,
    budget: usize,
    revalidate: Duration,
}

impl ResultCache {
    pub fn new(budget: usize, revalidate: Duration) -> Self {
        Self {
            inner: Mutex::default(),
            budget,
            revalidate,
        }
    }

    /// The cached response of analysis `id` without asking the store: its
    /// version was confirmed within `revalidate` and `changes` (the store's
    /// count now) has not moved since.
    pub fn current(&self, id: &str, changes: u64) -> Option<Arc<Cached>> {
        let entry = self.inner.lock().ok()?.entries.get(id).cloned()?;
        let (at, seen) = *entry.confirmed.lock().ok()?;
        (seen == changes && at.elapsed() < self.revalidate).then_some(entry)
    }

    /// The cached response of analysis `id` if it is still at `tag`, which
    /// the store gave when its count of changes was `changes`.
    pub fn get(&self, id: &str, tag: &str, changes: u64) -> Option<Arc<Cached>> {
        let entry = {
            let inner = self.inner.lock().ok()?;
            inner.entries.get(id).filter(|c| c.tag == tag).cloned()?
        };
        if let Ok(mut c) = entry.confirmed.lock() {
            *c = (Instant::now(), changes);
        }
        Some(entry)
    }

    /// Keeps `body` as analysis `id`'s response at `tag` (read when the
    /// store's count of changes was `changes`), evicting the oldest
    /// entries beyond the budget.
    pub fn put(&self, id: &str, tag: &str, changes: u64, body: Bytes) -> Arc<Cached> {
        let entry = Arc::new(Cached {
            tag: tag.to_owned(),
            identity: body,
            encoded: Default::default(),
            confirmed: Mutex::new((Instant::now(), changes)),
        });
        let Ok(mut inner) = self.inner.lock() else {
            return entry;
        };
        if let Some(old) = inner.entries.insert(id.to_owned(), entry.clone()) {
            inner.bytes -= size(&old).min(inner.bytes);
            inner.order.retain(|k| k != id);
        }
        inner.order.push_back(id.to_owned());
        inner.bytes += entry.identity.len();
        while inner.bytes > self.budget && inner.order.len() > 1 {
            let Some(oldest) = inner.order.pop_front() else {
                break;
            };
            if let Some(gone) = inner.entries.remove(&oldest) {
                inner.bytes -= size(&gone).min(inner.bytes);
            }
        }
        entry
    }
}

fn size(c: &Cached) -> usize {
    c.identity.len()
        + c.encoded
            .iter()
            .filter_map(OnceLock::get)
            .map(Bytes::len)
            .sum::<usize>()
}

/// The coding an Accept-Encoding header prefers among br and gzip: the
/// highest weight (a q of 0 refuses), br on a tie; None for neither.
pub fn preferred(accept_encoding: &str) -> Option<Coding> {
    let mut best: Option<(f64, Coding)> = None;
    for item in accept_encoding.split(',') {
        let mut parts = item.split(';').map(str::trim);
        let coding = match parts
            .next()
            .unwrap_or_default()
            .to_ascii_lowercase()
            .as_str()
        {
            "br" => Coding::Br,
            "gzip" | "x-gzip" => Coding::Gzip,
            _ => continue,
        };
        let q = parts
            .find_map(|p| p.strip_prefix("q="))
            .and_then(|q| q.parse::<f64>().ok())
            .unwrap_or(1.0);
        let better = match best {
            None => true,
            Some((bq, bc)) => q > bq || (q == bq && coding == Coding::Br && bc != Coding::Br),
        };
        if q > 0.0 && better {
            best = Some((q, coding));
        }
    }
    best.map(|(_, c)| c)
}

#[cfg(test)]
mod tests {
    use super::*;

    const LONG: Duration = Duration::from_secs(60);

    #[test]
    fn an_entry_serves_only_its_own_version_and_the_oldest_go_first() {
        let cache = ResultCache::new(25, LONG);
        cache.put("a", "\"1\"", 0, Bytes::from_static(b"0123456789"));
        assert!(cache.get("a", "\"1\"", 0).is_some());
        assert!(
            cache.get("a", "\"2\"", 0).is_none(),
            "another version is a miss"
        );
        cache.put("b", "\"1\"", 0, Bytes::from_static(b"0123456789"));
        cache.put("c", "\"1\"", 0, Bytes::from_static(b"0123456789"));
        assert!(
            cache.get("a", "\"1\"", 0).is_none(),
            "over budget: the oldest goes"
        );
        assert!(cache.get("b", "\"1\"", 0).is_some() && cache.get("c", "\"1\"", 0).is_some());
        cache.put("b", "\"2\"", 0, Bytes::from_static(b"x"));
        assert_eq!(cache.get("b", "\"2\"", 0).unwrap().identity, "x");
    }

    #[test]
    fn an_entry_is_current_until_a_change_or_the_revalidation_time() {
        let cache = ResultCache::new(1 << 20, LONG);
        cache.put("a", "t", 3, Bytes::from_static(b"x"));
        assert!(
            cache.current("a", 3).is_some(),
            "confirmed, nothing changed"
        );
        assert!(cache.current("a", 4).is_none(), "a change here: ask again");
        assert!(cache.current("b", 3).is_none(), "never cached");
        assert!(cache.get("a", "t", 4).is_some(), "the store confirms t");
        assert!(cache.current("a", 4).is_some(), "current again");

        let brief = ResultCache::new(1 << 20, Duration::from_millis(20));
        brief.put("a", "t", 0, Bytes::from_static(b"x"));
        assert!(brief.current("a", 0).is_some());
        std::thread::sleep(Duration::from_millis(30));
        assert!(
            brief.current("a", 0).is_none(),
            "another server may have changed it: ask again"
        );
    }

    #[tokio::test]
    async fn both_codings_round_trip() {
        use std::io::Read;
        let cache = ResultCache::new(1 << 20, LONG);
        let body = Bytes::from("{\"x\":1}".repeat(1000));
        let c = cache.put("a", "t", 0, body.clone());
        let g = c.encoded(Coding::Gzip).await;
        assert!(g.len() < body.len() / 10, "{} bytes", g.len());
        let mut out = Vec::new();
        flate2::read::GzDecoder::new(&g[..])
            .read_to_end(&mut out)
            .unwrap();
        assert_eq!(out, &body[..]);
        let b = c.encoded(Coding::Br).await;
        let mut out = Vec::new();
        brotli::Decompressor::new(&b[..], 4096)
            .read_to_end(&mut out)
            .unwrap();
        assert_eq!(out, &body[..]);
    }

    #[test]
    fn accept_encoding_is_read_with_its_weights() {
        assert_eq!(preferred("gzip"), Some(Coding::Gzip));
        assert_eq!(preferred("gzip, deflate, br"), Some(Coding::Br));
        assert_eq!(preferred("br;q=0.5, gzip;q=0.8"), Some(Coding::Gzip));
        assert_eq!(preferred("br;q=1.0, gzip;q=0.5"), Some(Coding::Br));
        assert_eq!(preferred("gzip;q=0"), None);
        assert_eq!(preferred("deflate, identity"), None);
        assert_eq!(preferred(""), None);
    }
}
