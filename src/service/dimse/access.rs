//! Who may associate: the called AE title must be ours, and the calling AE
//! title and the caller's address must be on `--dicom-allow` (loopback
//! callers only, under any AE title, when it is not set).

use std::net::IpAddr;

#[derive(Debug, thiserror::Error)]
pub enum AccessError {
    #[error("invalid AE title '{0}': 1 to 16 characters, printable ASCII without a backslash")]
    AeTitle(String),
    #[error("invalid --dicom-allow entry '{0}': expected AE_TITLE@host")]
    Entry(String),
    #[error("cannot resolve the host of --dicom-allow entry '{entry}': {message}")]
    Resolve { entry: String, message: String },
}

/// Checks an AE title (PS3.5 AE: at most 16 characters, no backslash or
/// control characters, not only spaces) and returns it without padding.
pub fn check_ae_title(title: &str) -> Result<String, AccessError> {
    let t = title.trim_matches(' ');
    let ok = !t.is_empty()
        && t.len() <= 16
        && t.bytes().all(|b| (0x20..0x7f).contains(&b) && b != b'\\');
    if ok {
        Ok(t.to_owned())
    } else {
        Err(AccessError::AeTitle(title.to_owned()))
    }
}

/// The calling AE titles and hosts allowed to associate.
#[derive(Debug, Clone, Default)]
pub struct AllowList {
    /// None: loopback callers only.
    entries: Option<Vec<(String, IpAddr)>>,
}

/// IPv4 callers on a dual-stack socket appear as ::ffff:a.b.c.d.
fn canonical(ip: IpAddr) -> IpAddr {
    match ip {
        IpAddr::V6(v6) => v6.to_ipv4_mapped().map_or(ip, IpAddr::V4),
        v4 => v4,
    }
}

impl AllowList {
    /// Loopback callers only.
    pub fn loopback() -> Self {
        Self { entries: None }
    }

    /// Parses `AE_TITLE@host` entries, resolving host names once (now);
    /// no entries gives [`AllowList::loopback`].
    pub async fn resolve(specs: &[String]) -> Result<Self, AccessError> {
        let specs: Vec<&str> = specs
            .iter()
            .map(|s| s.trim())
            .filter(|s| !s.is_empty())
            .collect();
        if specs.is_empty() {
            return Ok(Self::loopback());
        }
        let mut entries = Vec::new();
        for spec in specs {
            let (ae, host) = spec
                .rsplit_once('@')
                .ok_or_else(|| AccessError::Entry(spec.to_owned()))?;
            let ae = check_ae_title(ae)?;
            let host = host.trim_start_matches('[').trim_end_matches(']');
            if host.is_empty() {
                return Err(AccessError::Entry(spec.to_owned()));
            }
            if let Ok(ip) = host.parse::<IpAddr>() {
                entries.push((ae, canonical(ip)));
                continue;
            }
            let addrs =
                tokio::net::lookup_host((host, 0))
                    .await
                    .map_err(|e| AccessError::Resolve {
                        entry: spec.to_owned(),
                        message: e.to_string(),
                    })?;
            for a in addrs {
                entries.push((ae.clone(), canonical(a.ip())));
            }
        }
        Ok(Self {
            entries: Some(entries),
        })
    }

    pub fn allows(&self, calling_ae: &str, ip: IpAddr) -> bool {
        let ip = canonical(ip);
        match &self.entries {
            None => ip.is_loopback(),
            Some(list) => list
                .iter()
                .any(|(ae, host)| ae == calling_ae && *host == ip),
        }
    }

    /// Whether `ip` is on the list under any AE title: checked when a
    /// connection is accepted, before anything is read from it.
    pub fn allows_host(&self, ip: IpAddr) -> bool {
        let ip = canonical(ip);
        match &self.entries {
            None => ip.is_loopback(),
            Some(list) => list.iter().any(|(_, host)| *host == ip),
        }
    }

    /// For the logs: how the list was configured.
    pub fn describe(&self) -> String {
        match &self.entries {
            None => "loopback callers only".into(),
            Some(list) => format!("{} AE title/host pairs", list.len()),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ae_titles_are_checked() {
        assert_eq!(check_ae_title(" CTAFLOW ").unwrap(), "CTAFLOW");
        assert!(check_ae_title("").is_err());
        assert!(check_ae_title("    ").is_err());
        assert!(check_ae_title("SEVENTEEN_CHARSXX").is_err());
        assert!(check_ae_title("A\\B").is_err());
    }

    #[tokio::test]
    async fn the_allow_list_matches_title_and_host() {
        let ip = |s: &str| s.parse::<IpAddr>().unwrap();
        let lo = AllowList::resolve(&[]).await.unwrap();
        assert!(lo.allows("ANY", ip("127.0.0.1")));
        assert!(lo.allows("ANY", ip("::ffff:127.0.0.1")));
        assert!(!lo.allows("ANY", ip("10.0.0.1")));

        let list = AllowList::resolve(&["PACS@10.0.0.5".into(), "MOD@[::1]".into()])
            .await
            .unwrap();
        assert!(list.allows("PACS", ip("10.0.0.5")));
        assert!(list.allows("PACS", ip("::ffff:10.0.0.5")));
        assert!(!list.allows("PACS", ip("10.0.0.6")));
        assert!(!list.allows("OTHER", ip("10.0.0.5")));
        assert!(list.allows("MOD", ip("::1")));
        // With a list, loopback is not implicitly allowed.
        assert!(!list.allows("PACS", ip("127.0.0.1")));

        assert!(matches!(
            AllowList::resolve(&["NOHOST".into()]).await,
            Err(AccessError::Entry(_))
        ));
        assert!(matches!(
            AllowList::resolve(&["@10.0.0.1".into()]).await,
            Err(AccessError::AeTitle(_))
        ));
    }
}
