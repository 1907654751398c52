//! Who is calling and what they may do: bearer tokens (static ones from
//! the configuration, or JWTs from an OpenID Connect provider), the role
//! each operation needs, and the audit record of every guarded request.

pub mod jwt;
pub mod roles;
pub mod tokens;
mod trail;

use std::sync::Arc;

use axum::extract::{MatchedPath, Request, State};
use axum::http::{HeaderMap, StatusCode, header};
use axum::middleware::Next;
use axum::response::{IntoResponse, Response};

use crate::service::audit::Audit;
use crate::service::error::Problem;
use crate::service::http::listen::ClientAddr;
use crate::service::storage::archive::{Archive, FileReport};

pub use jwt::JwtVerifier;
pub use roles::{Role, Roles};
pub use tokens::Tokens;

/// The guard's configuration: the credentials it accepts and the trail it
/// writes. With neither tokens nor a JWT issuer, every caller (on loopback:
/// the server refuses to listen elsewhere so) holds every role.
#[derive(Clone, Default)]
pub struct Auth {
    pub tokens: Tokens,
    pub jwt: Option<Arc<JwtVerifier>>,
    pub audit: Audit,
    /// The index in which the audit trail looks up the patient of a study
    /// or analysis a request names.
    pub index: Option<Archive>,
}

/// The Patient IDs of the instances a request stored, in its response's
/// extensions for the guard (taken out there, hashed in the record).
#[derive(Debug, Clone, Default)]
pub struct StoredPatients(pub Vec<String>);

impl StoredPatients {
    /// The distinct patients of the files accepted.
    pub fn of(files: &[FileReport]) -> Self {
        let mut ids: Vec<String> = Vec::new();
        for id in files
            .iter()
            .filter(|f| f.accepted())
            .filter_map(|f| f.patient_id.as_ref())
        {
            if !ids.contains(id) {
                ids.push(id.clone());
            }
        }
        Self(ids)
    }
}

impl Auth {
    pub fn is_on(&self) -> bool {
        !self.tokens.is_empty() || self.jwt.is_some()
    }
}

/// A caller whose credential was accepted.
#[derive(Debug, Clone)]
pub struct Principal {
    /// A JWT's `sub`, a static token's label, or `anonymous`.
    pub user: String,
    /// A JWT's `preferred_username`.
    pub name: Option<String>,
    pub roles: Roles,
}

/// The token of an `Authorization: Bearer <token>` value; the scheme is
/// case-insensitive (RFC 9110 section 11.1).
fn bearer(value: &str) -> Option<&str> {
    let (scheme, token) = value.split_once(' ')?;
    scheme.eq_ignore_ascii_case("bearer").then(|| token.trim())
}

/// The caller, or the problem that refuses them.
async fn authenticate(auth: &Auth, headers: &HeaderMap) -> Result<Principal, Problem> {
    if !auth.is_on() {
        return Ok(Principal {
            user: "anonymous".to_owned(),
            name: None,
            roles: Roles::all(),
        });
    }
    // Which of two credentials counts is for no intermediary to decide.
    if headers.get_all(header::AUTHORIZATION).iter().count() > 1 {
        return Err(Problem::bad_request(
            "the request carries more than one Authorization header; send exactly one",
        )
        .with_field("Authorization"));
    }
    let Some(token) = headers
        .get(header::AUTHORIZATION)
        .and_then(|v| v.to_str().ok())
        .and_then(bearer)
    else {
        return Err(Problem::new(
            StatusCode::UNAUTHORIZED,
            "this route needs an API token: send 'Authorization: Bearer <token>'",
        ));
    };
    if let Some(roles) = auth.tokens.roles_of(token) {
        return Ok(Principal {
            user: tokens::label(token),
            name: None,
            roles,
        });
    }
    match &auth.jwt {
        Some(verifier) if jwt::looks_like_jwt(token) => match verifier.verify(token).await {
            Ok(s) => Ok(Principal {
                user: s.user,
                name: s.name,
                roles: s.roles,
            }),
            Err(e) => Err(Problem::new(StatusCode::UNAUTHORIZED, e.to_string())),
        },
        _ => Err(Problem::new(
            StatusCode::UNAUTHORIZED,
            "the bearer token is not valid",
        )),
    }
}

/// Middleware of every guarded route: 401 without a valid credential, 403
/// without the operation's role, and an audit record of the outcome, on
/// disk before the answer leaves.
pub async fn guard(State(auth): State<Auth>, req: Request, next: Next) -> Response {
    let route = req
        .extensions()
        .get::<MatchedPath>()
        .map(|m| m.as_str().to_owned())
        .unwrap_or_default();
    let client = req
        .extensions()
        .get::<ClientAddr>()
        .map_or(std::net::Ipv4Addr::UNSPECIFIED.into(), |c| c.0.ip());
    let method = req.method().clone();
    let (mut parts, body) = req.into_parts();
    let mut event = trail::Event::of(&mut parts, &route, &auth.audit).await;
    // Looked up before the handler runs, so that a deleted study's
    // patient is still found.
    let mut patients = named_patients(&auth, &event).await;
    let req = Request::from_parts(parts, body);
    let principal = match authenticate(&auth, req.headers()).await {
        Ok(p) => p,
        Err(problem) => {
            let record = event.refused(client, &problem);
            return answer(&auth, &record, problem.into_response()).await;
        }
    };
    let need = Role::required(&method, &route);
    if !principal.roles.has(need) {
        let problem = Problem::new(
            StatusCode::FORBIDDEN,
            format!(
                "this operation needs the role {need}; the token holds {}",
                principal.roles.describe()
            ),
        );
        let record = event.done(&principal, client, StatusCode::FORBIDDEN, None);
        return answer(&auth, &record, problem.into_response()).await;
    }
    let mut res = next.run(req).await;
    let created = res
        .headers()
        .get(header::LOCATION)
        .and_then(|v| v.to_str().ok())
        .map(str::to_owned);
    if let Some(stored) = res.extensions_mut().remove::<StoredPatients>() {
        patients.extend(stored.0);
    }
    if let (Some(index), Some(id)) = (
        auth.index.as_ref().filter(|_| auth.audit.is_on()),
        created
            .as_deref()
            .and_then(|l| l.strip_prefix("/v1/analyses/")),
    ) {
        patients.extend(index.patients_of_analysis(id).await.unwrap_or_default());
    }
    event.add_patients(&auth.audit, patients);
    let record = event.done(&principal, client, res.status(), created.as_deref());
    answer(&auth, &record, res).await
}

/// The Patient IDs of the studies and analyses the request's path names,
/// from the index (none when the trail is off or the index cannot say).
async fn named_patients(auth: &Auth, event: &trail::Event) -> Vec<String> {
    let Some(index) = auth.index.as_ref().filter(|_| auth.audit.is_on()) else {
        return Vec::new();
    };
    let mut ids = Vec::new();
    if let Some(study) = event.named("StudyInstanceUID") {
        ids.extend(index.patients_of_study(study).await.unwrap_or_default());
    }
    if let Some(analysis) = event.named("AnalysisID") {
        ids.extend(
            index
                .patients_of_analysis(analysis)
                .await
                .unwrap_or_default(),
        );
    }
    ids
}

/// `res`, once its record is on disk; 503 when the trail cannot be written
/// (an access that cannot be recorded is not answered as if it were).
async fn answer(
    auth: &Auth,
    record: &Option<crate::service::audit::Record>,
    res: Response,
) -> Response {
    let Some(record) = record else {
        return res;
    };
    match auth.audit.record(record).await {
        Ok(()) => res,
        Err(e) => Problem::new(StatusCode::SERVICE_UNAVAILABLE, e.to_string()).into_response(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_scheme_is_case_insensitive() {
        for v in ["Bearer abc", "bearer abc", "BEARER abc", "bEaReR  abc "] {
            assert_eq!(bearer(v), Some("abc"), "{v}");
        }
        assert_eq!(bearer("Basic abc"), None);
        assert_eq!(bearer("Bearerabc"), None);
    }
}
