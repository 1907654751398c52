//! The three roles and which one each operation needs. One rule, by method
//! and path, so that every route has a role without a table to forget a
//! row in (a test checks it against openapi.yaml's `security` scopes).

use std::fmt;

use axum::http::Method;

/// A role a caller holds: from a JWT's `scope` or `roles` claim
/// (`ctaflow.read`), or from a line of the token file (`read`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Role {
    /// Read studies, analyses, reports, images.
    Read,
    /// Upload, analyse, cancel.
    Write,
    /// Delete, metrics, deliveries.
    Admin,
}

impl Role {
    pub const ALL: [Role; 3] = [Role::Read, Role::Write, Role::Admin];

    /// The scope's name, as in tokens, problem documents and openapi.yaml.
    pub fn scope(self) -> &'static str {
        match self {
            Role::Read => "ctaflow.read",
            Role::Write => "ctaflow.write",
            Role::Admin => "ctaflow.admin",
        }
    }

    /// `ctaflow.read` from a JWT, or `read` / `ctaflow.read` from the token file.
    pub fn parse(name: &str) -> Option<Role> {
        let short = name.strip_prefix("ctaflow.").unwrap_or(name);
        match short {
            "read" => Some(Role::Read),
            "write" => Some(Role::Write),
            "admin" => Some(Role::Admin),
            _ => None,
        }
    }

    /// The role an operation needs: deletions, deliveries and metrics are
    /// administration; other changes (POST) are writes; the rest reads. A
    /// protocol's plan is posted but changes nothing: a read.
    pub fn required(method: &Method, path: &str) -> Role {
        if method == Method::DELETE || path.ends_with("/deliveries") || path == "/metrics" {
            Role::Admin
        } else if method == Method::POST && path != "/v1/plan" {
            Role::Write
        } else {
            Role::Read
        }
    }
}

impl fmt::Display for Role {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.scope())
    }
}

/// The roles a caller holds.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Roles(u8);

impl Roles {
    pub fn all() -> Self {
        Role::ALL.into_iter().collect()
    }

    pub fn has(self, role: Role) -> bool {
        self.0 & (1 << role as u8) != 0
    }

    pub fn is_empty(self) -> bool {
        self.0 == 0
    }

    pub(super) fn bits(self) -> u8 {
        self.0
    }

    pub(super) fn from_bits(bits: u8) -> Self {
        Roles(bits & 0b111)
    }

    /// The scopes held, space-separated (for a 403's detail).
    pub fn describe(self) -> String {
        let held: Vec<&str> = Role::ALL
            .into_iter()
            .filter(|r| self.has(*r))
            .map(Role::scope)
            .collect();
        if held.is_empty() {
            "none".to_owned()
        } else {
            held.join(" ")
        }
    }
}

impl FromIterator<Role> for Roles {
    fn from_iter<I: IntoIterator<Item = Role>>(iter: I) -> Self {
        Roles(iter.into_iter().fold(0, |acc, r| acc | (1 << r as u8)))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn each_kind_of_operation_needs_its_role() {
        let cases = [
            (Method::GET, "/v1/studies/{study_uid}", Role::Read),
            (Method::HEAD, "/v1/analyses/{id}/report.pdf", Role::Read),
            (Method::GET, "/dicomweb/studies", Role::Read),
            (Method::POST, "/dicomweb/studies", Role::Write),
            (Method::POST, "/v1/analyses/{id}/cancel", Role::Write),
            (Method::POST, "/v1/plan", Role::Read),
            (Method::DELETE, "/v1/studies/{study_uid}", Role::Admin),
            (Method::GET, "/v1/analyses/{id}/deliveries", Role::Admin),
            (Method::GET, "/metrics", Role::Admin),
        ];
        for (m, p, r) in cases {
            assert_eq!(Role::required(&m, p), r, "{m} {p}");
        }
    }

    #[test]
    fn names_parse_short_and_long() {
        assert_eq!(Role::parse("read"), Some(Role::Read));
        assert_eq!(Role::parse("ctaflow.admin"), Some(Role::Admin));
        assert_eq!(Role::parse("ctaflow.delete"), None);
        assert_eq!(Role::parse("Read"), None);
        let r: Roles = [Role::Read, Role::Admin].into_iter().collect();
        assert!(r.has(Role::Read) && !r.has(Role::Write) && r.has(Role::Admin));
        assert_eq!(r.describe(), "ctaflow.read ctaflow.admin");
        assert_eq!(Roles::default().describe(), "none");
    }
}
