//! Bearer JWTs from an OpenID Connect provider, checked against its JSON
//! Web Key Set (a file, or a URL fetched and cached). Only public-key
//! signatures count: `none` and the HMAC algorithms are refused whatever
//! the key set holds, so a public key can never serve as an HMAC secret.
//! An unknown `kid` re-reads the key set (at most once a second), which is
//! how a rotated key is picked up.

use std::path::PathBuf;
use std::time::{Duration, Instant};

use jsonwebtoken::jwk::{AlgorithmParameters, Jwk};
use jsonwebtoken::{Algorithm, DecodingKey, Validation, errors::ErrorKind};
use serde::Deserialize;
use tokio::sync::Mutex;

use super::roles::{Role, Roles};

/// Leeway for `exp` and `nbf`: clocks of the provider and ours differ a little.
const CLOCK_SKEW_SECONDS: u64 = 60;
/// The key set is re-read on an unknown `kid` at most this often.
const REFRESH_MIN: Duration = Duration::from_secs(1);
/// Largest key set accepted from a URL.
const MAX_JWKS_BYTES: usize = 1 << 20;
const FETCH_TIMEOUT: Duration = Duration::from_secs(10);

/// The signature algorithms accepted: public-key ones only.
const ACCEPTED: [Algorithm; 9] = [
    Algorithm::RS256,
    Algorithm::RS384,
    Algorithm::RS512,
    Algorithm::PS256,
    Algorithm::PS384,
    Algorithm::PS512,
    Algorithm::ES256,
    Algorithm::ES384,
    Algorithm::EdDSA,
];

#[derive(Debug, thiserror::Error)]
pub enum JwksError {
    #[error("cannot read the JWKS file {path}: {error}")]
    Read { path: String, error: std::io::Error },
    #[error("cannot fetch the JWKS from {url}: {error}")]
    Fetch { url: String, error: String },
    #[error("the JWKS of {origin} is not a JSON Web Key Set: {error}")]
    Parse { origin: String, error: String },
    #[error("the JWKS of {origin} has no usable public key (RSA, EC or OKP)")]
    NoKeys { origin: String },
    #[error("--jwt-jwks {0}: a key set over plain http is accepted from loopback only; use https")]
    PlainHttp(String),
}

/// Why a bearer JWT is refused (the 401's detail).
#[derive(Debug, thiserror::Error, PartialEq, Eq)]
pub enum JwtError {
    #[error("the token is not a JWT")]
    Malformed,
    #[error(
        "the token's algorithm is not accepted (public-key signatures only: RS*, PS*, ES256, ES384, EdDSA)"
    )]
    Algorithm,
    #[error("the token's key (kid) is not in the provider's key set")]
    UnknownKey,
    #[error("the token's signature is not valid")]
    Signature,
    #[error("the token has expired")]
    Expired,
    #[error("the token is not valid yet (nbf)")]
    NotYetValid,
    #[error("the token is from another issuer")]
    Issuer,
    #[error("the token is for another audience")]
    Audience,
    #[error("the token lacks the claim {0}")]
    MissingClaim(String),
    #[error("the token's claims are not valid")]
    Claims,
    #[error("the provider's key set cannot be read")]
    KeySet,
}

/// Where the key set comes from.
#[derive(Debug, Clone)]
enum Source {
    File(PathBuf),
    Url(axum::http::Uri),
}

impl Source {
    fn parse(value: &str) -> Result<Self, JwksError> {
        if !value.starts_with("https://") && !value.starts_with("http://") {
            return Ok(Source::File(PathBuf::from(value)));
        }
        let uri: axum::http::Uri = value.parse().map_err(|e| JwksError::Fetch {
            url: value.to_owned(),
            error: format!("not a URL: {e}"),
        })?;
        if uri.scheme_str() == Some("http") {
            let host = uri.host().unwrap_or_default().trim_matches(['[', ']']);
            let loopback = host == "localhost"
                || host
                    .parse::<std::net::IpAddr>()
                    .is_ok_and(|ip| ip.is_loopback());
            if !loopback {
                return Err(JwksError::PlainHttp(value.to_owned()));
            }
        }
        Ok(Source::Url(uri))
    }

    fn origin(&self) -> String {
        match self {
            Source::File(p) => p.display().to_string(),
            Source::Url(u) => u.to_string(),
        }
    }

    async fn load(&self) -> Result<Vec<(Option<String>, Jwk)>, JwksError> {
        let bytes = match self {
            Source::File(path) => tokio::fs::read(path)
                .await
                .map_err(|error| JwksError::Read {
                    path: path.display().to_string(),
                    error,
                })?,
            Source::Url(uri) => fetch(uri).await.map_err(|error| JwksError::Fetch {
                url: uri.to_string(),
                error,
            })?,
        };
        parse_set(&bytes, &self.origin())
    }
}

/// The usable keys of a JWKS document: public RSA, EC and OKP keys; the
/// others (symmetric `oct` keys, unknown types) are left out.
fn parse_set(bytes: &[u8], origin: &str) -> Result<Vec<(Option<String>, Jwk)>, JwksError> {
    #[derive(Deserialize)]
    struct Set {
        keys: Vec<serde_json::Value>,
    }
    let set: Set = serde_json::from_slice(bytes).map_err(|e| JwksError::Parse {
        origin: origin.to_owned(),
        error: e.to_string(),
    })?;
    let keys: Vec<(Option<String>, Jwk)> = set
        .keys
        .into_iter()
        .filter_map(|v| serde_json::from_value::<Jwk>(v).ok())
        .filter(|k| {
            matches!(
                k.algorithm,
                AlgorithmParameters::RSA(_)
                    | AlgorithmParameters::EllipticCurve(_)
                    | AlgorithmParameters::OctetKeyPair(_)
            )
        })
        .map(|k| (k.common.key_id.clone(), k))
        .collect();
    if keys.is_empty() {
        return Err(JwksError::NoKeys {
            origin: origin.to_owned(),
        });
    }
    Ok(keys)
}

/// GET of a key set over https (the system's CA store) or loopback http,
/// bounded in size and time.
async fn fetch(uri: &axum::http::Uri) -> Result<Vec<u8>, String> {
    use http_body_util::{BodyExt, Empty, Limited};
    use hyper_util::client::legacy::Client;
    use hyper_util::rt::TokioExecutor;
    let https = hyper_rustls::HttpsConnectorBuilder::new()
        .with_provider_and_native_roots(crate::service::tls::provider())
        .map_err(|e| format!("no CA certificates: {e}"))?
        .https_or_http()
        .enable_http1()
        .build();
    let client: Client<_, Empty<bytes::Bytes>> = Client::builder(TokioExecutor::new()).build(https);
    let request = async {
        let res = client.get(uri.clone()).await.map_err(|e| e.to_string())?;
        if !res.status().is_success() {
            return Err(format!("HTTP {}", res.status()));
        }
        let body = Limited::new(res.into_body(), MAX_JWKS_BYTES)
            .collect()
            .await
            .map_err(|e| format!("reading the body: {e}"))?;
        Ok(body.to_bytes().to_vec())
    };
    tokio::time::timeout(FETCH_TIMEOUT, request)
        .await
        .map_err(|_| format!("no answer in {} s", FETCH_TIMEOUT.as_secs()))?
}

/// A caller proven by a JWT.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Subject {
    /// `sub`.
    pub user: String,
    /// `preferred_username`, where present.
    pub name: Option<String>,
    pub roles: Roles,
}

#[derive(Deserialize)]
struct Claims {
    sub: String,
    #[serde(default)]
    preferred_username: Option<String>,
    /// Space-separated scopes.
    #[serde(default)]
    scope: Option<String>,
    /// A list of role names (or one).
    #[serde(default)]
    roles: Option<serde_json::Value>,
}

impl Claims {
    fn roles(&self) -> Roles {
        let from_scope = self.scope.iter().flat_map(|s| s.split_whitespace());
        let from_roles: Vec<&str> = match &self.roles {
            Some(serde_json::Value::String(s)) => vec![s.as_str()],
            Some(serde_json::Value::Array(a)) => a.iter().filter_map(|v| v.as_str()).collect(),
            _ => Vec::new(),
        };
        // Only the namespaced names: a provider's bare "admin" is not ours.
        from_scope
            .chain(from_roles)
            .filter(|n| n.starts_with("ctaflow."))
            .filter_map(Role::parse)
            .collect()
    }
}

struct Cache {
    keys: Vec<(Option<String>, Jwk)>,
    loaded: Instant,
}

pub struct JwtVerifier {
    issuer: String,
    audience: String,
    source: Source,
    cache: Mutex<Cache>,
}

impl JwtVerifier {
    /// Loads the key set once: a server that cannot check tokens does not start.
    pub async fn new(issuer: &str, audience: &str, jwks: &str) -> Result<Self, JwksError> {
        let source = Source::parse(jwks)?;
        let keys = source.load().await?;
        Ok(Self {
            issuer: issuer.to_owned(),
            audience: audience.to_owned(),
            source,
            cache: Mutex::new(Cache {
                keys,
                loaded: Instant::now(),
            }),
        })
    }

    /// The key for `kid` (or the only key, for a token without one),
    /// re-reading the set once when it is not known.
    async fn key(&self, kid: Option<&str>) -> Result<Jwk, JwtError> {
        let mut cache = self.cache.lock().await;
        if let Some(k) = pick(&cache.keys, kid) {
            return Ok(k);
        }
        if cache.loaded.elapsed() < REFRESH_MIN {
            return Err(JwtError::UnknownKey);
        }
        cache.loaded = Instant::now();
        match self.source.load().await {
            Ok(keys) => cache.keys = keys,
            Err(e) => {
                tracing::warn!(error = %e, "cannot refresh the JWKS; keeping the keys held");
                return Err(JwtError::KeySet);
            }
        }
        pick(&cache.keys, kid).ok_or(JwtError::UnknownKey)
    }

    /// Checks a compact JWT: algorithm, key, signature, `exp`, `nbf`, `iss`, `aud`.
    pub async fn verify(&self, token: &str) -> Result<Subject, JwtError> {
        if !ACCEPTED
            .iter()
            .any(|a| Some(format!("{a:?}")) == header_alg(token))
        {
            return Err(JwtError::Algorithm);
        }
        let header = jsonwebtoken::decode_header(token).map_err(|e| match e.kind() {
            // `none` (and anything unknown) does not parse as an algorithm.
            ErrorKind::InvalidAlgorithmName | ErrorKind::UnsupportedAlgorithm => {
                JwtError::Algorithm
            }
            _ => JwtError::Malformed,
        })?;
        if !ACCEPTED.contains(&header.alg) {
            return Err(JwtError::Algorithm);
        }
        let jwk = self.key(header.kid.as_deref()).await?;
        if let Some(alg) = &jwk.common.key_algorithm
            && format!("{alg:?}") != format!("{:?}", header.alg)
        {
            return Err(JwtError::Algorithm);
        }
        let key = DecodingKey::from_jwk(&jwk).map_err(|_| JwtError::KeySet)?;
        let mut validation = Validation::new(header.alg);
        validation.leeway = CLOCK_SKEW_SECONDS;
        validation.validate_nbf = true;
        validation.set_issuer(&[&self.issuer]);
        validation.set_audience(&[&self.audience]);
        validation.set_required_spec_claims(&["exp", "iss", "aud", "sub"]);
        let data = jsonwebtoken::decode::<Claims>(token, &key, &validation).map_err(|e| match e
            .kind()
        {
            ErrorKind::ExpiredSignature => JwtError::Expired,
            ErrorKind::ImmatureSignature => JwtError::NotYetValid,
            ErrorKind::InvalidIssuer => JwtError::Issuer,
            ErrorKind::InvalidAudience => JwtError::Audience,
            ErrorKind::MissingRequiredClaim(c) => JwtError::MissingClaim(c.clone()),
            ErrorKind::InvalidAlgorithm => JwtError::Algorithm,
            ErrorKind::InvalidSignature
            | ErrorKind::InvalidEcdsaKey
            | ErrorKind::InvalidEddsaKey
            | ErrorKind::InvalidRsaKey(_) => JwtError::Signature,
            ErrorKind::InvalidToken | ErrorKind::Base64(_) | ErrorKind::Utf8(_) => {
                JwtError::Malformed
            }
            _ => JwtError::Claims,
        })?;
        let roles = data.claims.roles();
        Ok(Subject {
            user: data.claims.sub,
            name: data.claims.preferred_username,
            roles,
        })
    }
}

/// The `alg` of a compact JWS's header, read before anything else (the
/// library's header type cannot even express `none`).
fn header_alg(token: &str) -> Option<String> {
    use base64::Engine;
    #[derive(Deserialize)]
    struct Head {
        alg: String,
    }
    let head = token.split('.').next()?;
    let bytes = base64::engine::general_purpose::URL_SAFE_NO_PAD
        .decode(head)
        .ok()?;
    serde_json::from_slice::<Head>(&bytes).ok().map(|h| h.alg)
}

fn pick(keys: &[(Option<String>, Jwk)], kid: Option<&str>) -> Option<Jwk> {
    match kid {
        Some(kid) => keys
            .iter()
            .find(|(k, _)| k.as_deref() == Some(kid))
            .map(|(_, j)| j.clone()),
        None if keys.len() == 1 => Some(keys[0].1.clone()),
        None => None,
    }
}

/// True when `token` has the shape of a compact JWS (three base64url parts).
pub fn looks_like_jwt(token: &str) -> bool {
    token.split('.').count() == 3
        && token.len() < 16 * 1024
        && token
            .bytes()
            .all(|b| b.is_ascii_alphanumeric() || matches!(b, b'-' | b'_' | b'.'))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn roles_come_from_scope_and_roles_claims_namespaced_only() {
        let c: Claims = serde_json::from_str(
            r#"{"sub":"u","scope":"openid ctaflow.read profile","roles":["ctaflow.admin","write"]}"#,
        )
        .unwrap();
        let r = c.roles();
        assert!(r.has(Role::Read) && r.has(Role::Admin) && !r.has(Role::Write));
        let c: Claims = serde_json::from_str(r#"{"sub":"u","roles":"ctaflow.write"}"#).unwrap();
        assert_eq!(c.roles(), [Role::Write].into_iter().collect());
    }

    #[test]
    fn key_sets_keep_public_keys_only() {
        let set = br#"{"keys":[{"kty":"oct","k":"c2VjcmV0","kid":"h"},{"kty":"OKP","crv":"Ed25519","x":"11qYAYKxCrfVS_7TyWQHOg7hcvPapiMlrwIaaPcHURo","kid":"e"},{"kty":"weird"}]}"#;
        let keys = parse_set(set, "t").unwrap();
        assert_eq!(keys.len(), 1);
        assert_eq!(keys[0].0.as_deref(), Some("e"));
        let only_secret = br#"{"keys":[{"kty":"oct","k":"c2VjcmV0"}]}"#;
        assert!(matches!(
            parse_set(only_secret, "t"),
            Err(JwksError::NoKeys { .. })
        ));
        assert!(matches!(
            parse_set(b"[]", "t"),
            Err(JwksError::Parse { .. })
        ));
    }

    #[test]
    fn plain_http_key_sets_only_from_loopback() {
        assert!(matches!(
            Source::parse("http://127.0.0.1:9/jwks"),
            Ok(Source::Url(_))
        ));
        assert!(matches!(
            Source::parse("http://localhost/jwks"),
            Ok(Source::Url(_))
        ));
        assert!(matches!(
            Source::parse("https://idp.example/jwks"),
            Ok(Source::Url(_))
        ));
        assert!(matches!(
            Source::parse("http://idp.example/jwks"),
            Err(JwksError::PlainHttp(_))
        ));
        assert!(matches!(
            Source::parse("/etc/jwks.json"),
            Ok(Source::File(_))
        ));
    }

    #[test]
    fn none_and_hmac_are_refused_before_any_key_is_looked_at() {
        // {"alg":"none"} and {"alg":"HS256"}
        assert_eq!(header_alg("eyJhbGciOiJub25lIn0.e30."), Some("none".into()));
        assert_eq!(
            header_alg("eyJhbGciOiJIUzI1NiJ9.e30.x"),
            Some("HS256".into())
        );
        let accepted = |t: &str| {
            ACCEPTED
                .iter()
                .any(|a| Some(format!("{a:?}")) == header_alg(t))
        };
        assert!(!accepted("eyJhbGciOiJub25lIn0.e30."));
        assert!(!accepted("eyJhbGciOiJIUzI1NiJ9.e30.x"));
        // {"alg":"RS256"}
        assert!(accepted("eyJhbGciOiJSUzI1NiJ9.e30.x"));
    }

    #[test]
    fn jwt_shape() {
        assert!(looks_like_jwt("eyJh.eyJz.c2ln"));
        assert!(!looks_like_jwt("plain-static-token"));
        assert!(!looks_like_jwt("a.b.c d"));
    }
}
