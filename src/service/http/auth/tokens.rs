//! Static bearer tokens, each with its roles. Tokens are kept and compared
//! as SHA-256 digests in constant time, so neither their content nor their
//! length leaks; they are never logged. A token is named in the audit trail
//! by the first bytes of its digest.

use std::sync::Arc;

use sha2::{Digest, Sha256};
use subtle::{ConditionallySelectable, ConstantTimeEq};

use super::roles::{Role, Roles};

/// A line of the token file, or a token of `--api-tokens`, that cannot be used.
#[derive(Debug, thiserror::Error)]
pub enum TokenError {
    #[error(
        "{source_name} line {line}: unknown role {role:?} (the roles are read, write and admin)"
    )]
    UnknownRole {
        source_name: String,
        line: usize,
        role: String,
    },
    #[error("{source_name} line {line}: more than a token and its roles")]
    Extra { source_name: String, line: usize },
}

struct Entry {
    digest: [u8; 32],
    roles: Roles,
}

#[derive(Clone, Default)]
pub struct Tokens(Arc<Vec<Entry>>);

fn digest(token: &str) -> [u8; 32] {
    Sha256::digest(token.as_bytes()).into()
}

/// The name of a token in the audit trail: `token:` and 8 hex digits of
/// its digest (the token itself is never written anywhere).
pub fn label(token: &str) -> String {
    format!("token:{}", hex::encode(&digest(token)[..4]))
}

/// One configured token: `TOKEN` (every role) or `TOKEN read,write`.
fn parse_line(text: &str, source_name: &str, line: usize) -> Result<(String, Roles), TokenError> {
    let mut words = text.split_whitespace();
    let token = words.next().unwrap_or_default().to_owned();
    let Some(list) = words.next() else {
        return Ok((token, Roles::all()));
    };
    if words.next().is_some() {
        return Err(TokenError::Extra {
            source_name: source_name.to_owned(),
            line,
        });
    }
    let roles = list
        .split(',')
        .filter(|r| !r.is_empty())
        .map(|r| {
            Role::parse(r).ok_or_else(|| TokenError::UnknownRole {
                source_name: source_name.to_owned(),
                line,
                role: r.to_owned(),
            })
        })
        .collect::<Result<Roles, _>>()?;
    Ok((token, roles))
}

impl Tokens {
    /// Tokens of `--api-tokens` (every role) and the lines of the token
    /// file (`TOKEN` or `TOKEN read,write`; blanks and `#` comments skipped).
    pub fn parse(flag: &[String], file: Option<(&str, &str)>) -> Result<Self, TokenError> {
        let mut entries: Vec<Entry> = flag
            .iter()
            .map(|t| t.trim())
            .filter(|t| !t.is_empty())
            .map(|t| Entry {
                digest: digest(t),
                roles: Roles::all(),
            })
            .collect();
        if let Some((name, text)) = file {
            for (n, line) in text.lines().enumerate() {
                let line = line.trim();
                if line.is_empty() || line.starts_with('#') {
                    continue;
                }
                let (token, roles) = parse_line(line, name, n + 1)?;
                entries.push(Entry {
                    digest: digest(&token),
                    roles,
                });
            }
        }
        Ok(Self(Arc::new(entries)))
    }

    pub fn is_empty(&self) -> bool {
        self.0.is_empty()
    }

    /// The roles of `token` when it is one of ours; every stored token is
    /// compared, and which one matched is chosen in constant time.
    pub fn roles_of(&self, token: &str) -> Option<Roles> {
        let d = digest(token);
        let mut found = subtle::Choice::from(0u8);
        let mut bits = 0u8;
        for e in self.0.iter() {
            let hit = e.digest.ct_eq(&d);
            bits = u8::conditional_select(&bits, &e.roles.bits(), hit & !found);
            found |= hit;
        }
        bool::from(found).then_some(Roles::from_bits(bits))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn accepts_only_configured_tokens_with_their_roles() {
        let file = "# staff\nalpha-token\nreader read\nclerk read,write\n\n";
        let t = Tokens::parse(&["beta".to_owned()], Some(("tokens.txt", file))).unwrap();
        assert_eq!(t.roles_of("alpha-token"), Some(Roles::all()));
        assert_eq!(t.roles_of("beta"), Some(Roles::all()));
        assert_eq!(
            t.roles_of("reader"),
            Some([Role::Read].into_iter().collect())
        );
        assert_eq!(
            t.roles_of("clerk"),
            Some([Role::Read, Role::Write].into_iter().collect())
        );
        for wrong in ["alpha-toke", "", "beta ", "read", "# staff"] {
            assert_eq!(t.roles_of(wrong), None, "{wrong:?}");
        }
    }

    #[test]
    fn a_bad_line_is_named_without_its_token() {
        let e = Tokens::parse(&[], Some(("t.txt", "ok\nsecret99 read,delete\n")))
            .err()
            .unwrap()
            .to_string();
        assert!(
            e.contains("t.txt line 2") && e.contains("\"delete\""),
            "{e}"
        );
        assert!(!e.contains("secret99"), "{e}");
        let e = Tokens::parse(&[], Some(("t.txt", "a read b\n")))
            .err()
            .unwrap();
        assert!(e.to_string().contains("line 1"), "{e}");
    }

    #[test]
    fn labels_do_not_show_the_token() {
        let l = label("s3cret-token");
        assert!(l.starts_with("token:") && l.len() == 14 && !l.contains("s3cret"));
    }
}
