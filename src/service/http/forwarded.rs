//! X-Forwarded-For and X-Forwarded-Proto from the proxies the operator
//! trusts (`--trusted-proxies`), and from no one else. Behind a trusted
//! proxy the client is the rightmost address of X-Forwarded-For that is
//! not itself a trusted proxy (the hops to its right were appended by
//! proxies we trust; what is to its left the client could have written),
//! and the scheme is the rightmost X-Forwarded-Proto. From any other peer
//! both headers are removed before a handler sees them.

use std::net::{IpAddr, SocketAddr};
use std::sync::Arc;

use axum::extract::{Request, State};
use axum::http::{HeaderMap, HeaderName};
use axum::middleware::Next;
use axum::response::Response;

use crate::service::http::listen::ClientAddr;

const FORWARDED_FOR: HeaderName = HeaderName::from_static("x-forwarded-for");
pub const FORWARDED_PROTO: HeaderName = HeaderName::from_static("x-forwarded-proto");

/// A `--trusted-proxies` entry that is not an address or CIDR block.
#[derive(Debug, thiserror::Error)]
#[error(
    "--trusted-proxies: '{0}' is not an IP address or CIDR block (e.g. 10.0.0.5, 10.0.0.0/24, fd00::/8)"
)]
pub struct CidrError(String);

/// An address block: an address and the length of its prefix.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Cidr {
    addr: IpAddr,
    prefix: u8,
}

impl Cidr {
    pub fn parse(text: &str) -> Result<Self, CidrError> {
        let bad = || CidrError(text.chars().take(64).collect());
        let (addr, prefix) = match text.trim().split_once('/') {
            Some((a, p)) => (a, Some(p)),
            None => (text.trim(), None),
        };
        let addr: IpAddr = addr.parse().map_err(|_| bad())?;
        let max = if addr.is_ipv4() { 32 } else { 128 };
        let prefix = match prefix {
            Some(p) => p.parse::<u8>().ok().filter(|p| *p <= max).ok_or_else(bad)?,
            None => max,
        };
        Ok(Self { addr, prefix })
    }

    pub fn contains(&self, ip: IpAddr) -> bool {
        let ip = match ip {
            IpAddr::V6(v6) => v6.to_ipv4_mapped().map_or(ip, IpAddr::V4),
            v4 => v4,
        };
        match (self.addr, ip) {
            (IpAddr::V4(net), IpAddr::V4(ip)) => {
                let mask = u32::MAX
                    .checked_shl(32 - u32::from(self.prefix))
                    .unwrap_or(0);
                u32::from(net) & mask == u32::from(ip) & mask
            }
            (IpAddr::V6(net), IpAddr::V6(ip)) => {
                let mask = u128::MAX
                    .checked_shl(128 - u32::from(self.prefix))
                    .unwrap_or(0);
                u128::from(net) & mask == u128::from(ip) & mask
            }
            _ => false,
        }
    }
}

/// The proxies whose forwarded headers count; empty: none do.
#[derive(Debug, Clone, Default)]
pub struct TrustedProxies(Arc<Vec<Cidr>>);

impl TrustedProxies {
    /// `--trusted-proxies` entries, each one or more comma-separated blocks.
    pub fn parse(entries: &[String]) -> Result<Self, CidrError> {
        let blocks = entries
            .iter()
            .flat_map(|e| e.split(','))
            .filter(|e| !e.trim().is_empty())
            .map(Cidr::parse)
            .collect::<Result<Vec<_>, _>>()?;
        Ok(Self(Arc::new(blocks)))
    }

    pub fn trusts(&self, ip: IpAddr) -> bool {
        self.0.iter().any(|c| c.contains(ip))
    }

    /// The client behind `peer` by the X-Forwarded-For values: the
    /// rightmost untrusted address; the leftmost when all are trusted; the
    /// last trusted hop when an entry does not parse (nothing left of a
    /// forged entry is believed).
    pub fn client(&self, peer: IpAddr, headers: &HeaderMap) -> IpAddr {
        let hops: Vec<&str> = headers
            .get_all(FORWARDED_FOR)
            .iter()
            .filter_map(|v| v.to_str().ok())
            .flat_map(|v| v.split(','))
            .map(str::trim)
            .collect();
        let mut client = peer;
        for hop in hops.iter().rev() {
            let Some(ip) = parse_hop(hop) else {
                return client;
            };
            client = ip;
            if !self.trusts(ip) {
                return ip;
            }
        }
        client
    }
}

/// An X-Forwarded-For entry: an address, `[v6]:port` or `v4:port`.
fn parse_hop(hop: &str) -> Option<IpAddr> {
    hop.parse::<IpAddr>()
        .ok()
        .or_else(|| hop.parse::<SocketAddr>().ok().map(|s| s.ip()))
}

/// The rightmost X-Forwarded-Proto value, when it is http or https.
pub fn forwarded_proto(headers: &HeaderMap) -> Option<&'static str> {
    let last = headers
        .get_all(FORWARDED_PROTO)
        .iter()
        .filter_map(|v| v.to_str().ok())
        .flat_map(|v| v.split(','))
        .next_back()?;
    match last.trim().to_ascii_lowercase().as_str() {
        "https" => Some("https"),
        "http" => Some("http"),
        _ => None,
    }
}

/// Middleware: the client address of a request behind a trusted proxy in
/// its [`ClientAddr`], and no forwarded header from anyone else.
pub async fn resolve(
    State(trusted): State<TrustedProxies>,
    mut req: Request,
    next: Next,
) -> Response {
    let peer = req.extensions().get::<ClientAddr>().map(|c| c.0);
    match peer {
        Some(peer) if trusted.trusts(peer.ip()) => {
            let client = trusted.client(peer.ip(), req.headers());
            req.extensions_mut()
                .insert(ClientAddr(SocketAddr::new(client, 0)));
        }
        _ => {
            let headers = req.headers_mut();
            headers.remove(FORWARDED_FOR);
            headers.remove(FORWARDED_PROTO);
        }
    }
    next.run(req).await
}

#[cfg(test)]
mod tests {
    use super::*;

    fn headers(xff: &[&str]) -> HeaderMap {
        let mut h = HeaderMap::new();
        for v in xff {
            h.append(FORWARDED_FOR, v.parse().unwrap());
        }
        h
    }

    #[test]
    fn blocks_contain_their_addresses_only() {
        let c = Cidr::parse("10.1.0.0/16").unwrap();
        assert!(c.contains("10.1.255.3".parse().unwrap()));
        assert!(!c.contains("10.2.0.1".parse().unwrap()));
        assert!(c.contains("::ffff:10.1.0.9".parse().unwrap()));
        let one = Cidr::parse("127.0.0.1").unwrap();
        assert!(one.contains("127.0.0.1".parse().unwrap()));
        assert!(!one.contains("127.0.0.2".parse().unwrap()));
        assert!(
            Cidr::parse("0.0.0.0/0")
                .unwrap()
                .contains("8.8.8.8".parse().unwrap())
        );
        assert!(
            Cidr::parse("fd00::/8")
                .unwrap()
                .contains("fd12::1".parse().unwrap())
        );
        for bad in ["10.0.0.0/33", "10.0.0", "fd00::/129", "x/8", "10.0.0.0/"] {
            assert!(Cidr::parse(bad).is_err(), "{bad}");
        }
    }

    #[test]
    fn the_client_is_the_rightmost_untrusted_hop() {
        let t = TrustedProxies::parse(&["10.0.0.0/8,127.0.0.1/32".into()]).unwrap();
        let peer: IpAddr = "127.0.0.1".parse().unwrap();
        let ip = |s: &str| s.parse::<IpAddr>().unwrap();
        // A client's forged entry on the left is not believed.
        let h = headers(&["6.6.6.6, 192.0.2.7, 10.0.0.3"]);
        assert_eq!(t.client(peer, &h), ip("192.0.2.7"));
        // Across several header lines, in order.
        let h = headers(&["6.6.6.6", "192.0.2.7:5123", "10.0.0.3"]);
        assert_eq!(t.client(peer, &h), ip("192.0.2.7"));
        // All trusted: the leftmost.
        assert_eq!(
            t.client(peer, &headers(&["10.0.0.9, 10.0.0.3"])),
            ip("10.0.0.9")
        );
        // Garbage: the last hop that parsed.
        assert_eq!(
            t.client(peer, &headers(&["junk, 10.0.0.3"])),
            ip("10.0.0.3")
        );
        assert_eq!(t.client(peer, &headers(&[])), peer);
    }
}
