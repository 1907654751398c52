//! What an HTTP request is, in the audit trail's terms: its event, its
//! action and the objects its path names.

use std::net::IpAddr;

use axum::extract::{FromRequestParts, RawPathParams};
use axum::http::{Method, StatusCode, request::Parts};

use super::Principal;
use crate::service::audit::{Action, Audit, EventId, Object, Participant, Record, outcome_of_http};
use crate::service::error::Problem;

pub(super) struct Event {
    /// None: an operation on no patient data (metrics).
    kind: Option<(EventId, Action)>,
    request: String,
    objects: Vec<Object>,
}

/// The event and action of an operation, by method and route.
fn kind(method: &Method, route: &str) -> Option<(EventId, Action)> {
    let searches = [
        "/v1/studies",
        "/v1/analyses",
        "/dicomweb/studies",
        "/dicomweb/series",
        "/dicomweb/instances",
        "/dicomweb/studies/{study_uid}/series",
        "/dicomweb/studies/{study_uid}/instances",
        "/dicomweb/studies/{study_uid}/series/{series_uid}/instances",
    ];
    Some(match *method {
        _ if route == "/metrics" => return None,
        Method::DELETE if route.starts_with("/v1/studies") => {
            (EventId::DicomStudyDeleted, Action::D)
        }
        Method::DELETE => (EventId::DicomInstancesAccessed, Action::D),
        Method::POST if route == "/v1/studies" || route.starts_with("/dicomweb/") => {
            (EventId::DataImport, Action::C)
        }
        Method::POST if route.ends_with("/cancel") => (EventId::DicomInstancesAccessed, Action::U),
        Method::POST => (EventId::DicomInstancesAccessed, Action::C),
        _ if searches.contains(&route) => (EventId::Query, Action::E),
        _ if route.ends_with("/report.pdf")
            || route.ends_with("/report.dcm")
            || route.ends_with("/report-pdf.dcm") =>
        {
            (EventId::Export, Action::R)
        }
        _ => (EventId::DicomInstancesAccessed, Action::R),
    })
}

/// The objects named by the path's parameters.
fn objects(params: &RawPathParams) -> Vec<Object> {
    params
        .iter()
        .filter_map(|(name, value)| match name {
            "study_uid" => Some(Object::study(value)),
            "series_uid" => Some(Object::series(value)),
            "sop_instance_uid" => Some(Object::instance(value)),
            "id" => Some(Object::analysis(value)),
            _ => None,
        })
        .collect()
}

impl Event {
    /// `audit` names a patient of the path by its salted digest, never by
    /// the Patient ID.
    pub(super) async fn of(
        parts: &mut Parts,
        route: &str,
        audit: &crate::service::audit::Audit,
    ) -> Self {
        let objects = match RawPathParams::from_request_parts(parts, &()).await {
            Ok(p) => {
                let mut o = objects(&p);
                o.extend(
                    p.iter()
                        .filter(|(name, _)| *name == "patient_id")
                        .filter_map(|(_, value)| audit.patient(value)),
                );
                o
            }
            Err(_) => Vec::new(),
        };
        Self {
            kind: kind(&parts.method, route),
            request: format!("{} {route}", parts.method),
            objects,
        }
    }

    /// The ID of the object of `id_type` the path names.
    pub(super) fn named(&self, id_type: &str) -> Option<&str> {
        self.objects
            .iter()
            .find(|o| o.id_type == id_type)
            .map(|o| o.id.as_str())
    }

    /// The patients of the objects touched, as salted digests, once each.
    pub(super) fn add_patients(&mut self, audit: &Audit, ids: Vec<String>) {
        for id in ids {
            if let Some(p) = audit.patient(&id)
                && !self.objects.iter().any(|o| o.id == p.id)
            {
                self.objects.push(p);
            }
        }
    }

    /// The record of a refused credential (every one, whatever the route).
    pub(super) fn refused(&self, client: IpAddr, problem: &Problem) -> Option<Record> {
        let who = Participant::new("unknown".to_owned(), None, client);
        let mut r = Record::new(
            EventId::UserAuthentication,
            Action::E,
            who,
            self.request.clone(),
        )
        .outcome(4, format!("login-failure: {}", problem.detail));
        r.participant_object_identification = self.objects.clone();
        Some(r)
    }

    /// The record of an answered request; `created` is the Location of a
    /// new analysis.
    pub(super) fn done(
        &self,
        who: &Principal,
        client: IpAddr,
        status: StatusCode,
        created: Option<&str>,
    ) -> Option<Record> {
        let (event, action) = self.kind?;
        let participant = Participant::new(who.user.clone(), who.name.clone(), client);
        let mut r = Record::new(event, action, participant, self.request.clone()).outcome(
            outcome_of_http(status.as_u16()),
            format!("HTTP {}", status.as_u16()),
        );
        r.participant_object_identification = self.objects.clone();
        if let Some(id) = created.and_then(|l| l.strip_prefix("/v1/analyses/")) {
            r.participant_object_identification
                .push(Object::analysis(id));
        }
        Some(r)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn operations_map_to_their_events() {
        let cases = [
            (Method::GET, "/dicomweb/studies", EventId::Query, Action::E),
            (
                Method::POST,
                "/dicomweb/studies",
                EventId::DataImport,
                Action::C,
            ),
            (Method::POST, "/v1/studies", EventId::DataImport, Action::C),
            (
                Method::DELETE,
                "/v1/studies/{study_uid}",
                EventId::DicomStudyDeleted,
                Action::D,
            ),
            (
                Method::POST,
                "/v1/analyses/{id}/cancel",
                EventId::DicomInstancesAccessed,
                Action::U,
            ),
            (
                Method::GET,
                "/v1/analyses/{id}/report.pdf",
                EventId::Export,
                Action::R,
            ),
            (
                Method::GET,
                "/v1/studies/{study_uid}",
                EventId::DicomInstancesAccessed,
                Action::R,
            ),
        ];
        for (m, route, e, a) in cases {
            assert_eq!(kind(&m, route), Some((e, a)), "{m} {route}");
        }
        assert_eq!(kind(&Method::GET, "/metrics"), None);
    }
}
