//! DICOMweb requests to the server under test, each answer checked against
//! openapi.yaml: any request with headers, a GET with an Accept, STOW-RS of
//! typed or untyped parts in a multipart/related body.

use std::io::Write;

use crate::support::app::{App, Response};
use crate::support::openapi;

/// A request with extra headers; the response is checked against openapi.yaml.
pub async fn request(
    app: &App,
    method: reqwest::Method,
    template: &str,
    path: &str,
    headers: &[(&str, &str)],
    body: Option<Vec<u8>>,
) -> Response {
    let mut req = app
        .client
        .request(method.clone(), format!("{}{path}", app.base));
    if let Some(t) = &app.token {
        req = req.bearer_auth(t);
    }
    for (k, v) in headers {
        req = req.header(*k, *v);
    }
    if let Some(b) = body {
        req = req.body(b);
    }
    let res = req.send().await.expect("request");
    let status = res.status().as_u16();
    let headers = res.headers().clone();
    let text = res.text().await.unwrap_or_default();
    let r = Response {
        status,
        headers,
        text,
    };
    openapi::check_response(method.as_str(), template, &r);
    r
}

pub fn related(boundary: &str, parts: &[(Option<&str>, &[u8])]) -> Vec<u8> {
    let mut body = Vec::new();
    for (ct, p) in parts {
        write!(body, "--{boundary}\r\n").unwrap();
        if let Some(ct) = ct {
            write!(body, "Content-Type: {ct}\r\n").unwrap();
        }
        body.extend_from_slice(b"\r\n");
        body.extend_from_slice(p);
        body.extend_from_slice(b"\r\n");
    }
    write!(body, "--{boundary}--\r\n").unwrap();
    body
}

pub async fn stow(app: &App, boundary: &str, parts: &[(Option<&str>, &[u8])]) -> Response {
    let ct = format!("multipart/related; type=\"application/dicom\"; boundary=\"{boundary}\"");
    request(
        app,
        reqwest::Method::POST,
        "/dicomweb/studies",
        "/dicomweb/studies",
        &[("content-type", &ct)],
        Some(related(boundary, parts)),
    )
    .await
}

pub async fn get(app: &App, template: &str, path: &str, accept: Option<&str>) -> Response {
    let h: Vec<(&str, &str)> = accept.map(|a| ("accept", a)).into_iter().collect();
    request(app, reqwest::Method::GET, template, path, &h, None).await
}
