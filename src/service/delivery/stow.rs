//! STOW-RS client (PS3.18 10.5): the objects of one study in one
//! multipart/related request to `{url}` (the studies endpoint). Success is
//! a 200, or a 202 whose response names no failed instance.

use std::time::Duration;

use crate::service::delivery::{DeliveryError, SendFuture, Sender};

pub struct StowSender {
    url: reqwest::Url,
    headers: Vec<(String, String)>,
    client: Result<reqwest::Client, reqwest::Error>,
}

impl StowSender {
    pub fn new(url: reqwest::Url, headers: Vec<(String, String)>, timeout: Duration) -> Self {
        let client = reqwest::Client::builder()
            .timeout(timeout)
            .connect_timeout(timeout.min(Duration::from_secs(10)))
            .build();
        Self {
            url,
            headers,
            client,
        }
    }
}

/// A boundary that cannot occur in the objects (checked, not hoped).
fn boundary(objects: &[Vec<u8>]) -> String {
    let mut n = 0u32;
    loop {
        let b = format!("ctaflow-report-{}-{n}", uuid::Uuid::now_v7().simple());
        let needle = b.as_bytes();
        if !objects
            .iter()
            .any(|o| o.windows(needle.len()).any(|w| w == needle))
        {
            return b;
        }
        n += 1;
    }
}

pub fn multipart(objects: &[Vec<u8>]) -> (String, Vec<u8>) {
    let b = boundary(objects);
    let mut body = Vec::with_capacity(objects.iter().map(Vec::len).sum::<usize>() + 256);
    for o in objects {
        body.extend_from_slice(
            format!("--{b}\r\nContent-Type: application/dicom\r\n\r\n").as_bytes(),
        );
        body.extend_from_slice(o);
        body.extend_from_slice(b"\r\n");
    }
    body.extend_from_slice(format!("--{b}--\r\n").as_bytes());
    (
        format!("multipart/related; type=\"application/dicom\"; boundary={b}"),
        body,
    )
}

/// The Failed SOP Sequence (0008,1198) of a STOW-RS response, if any item.
fn failures(body: &str) -> Option<String> {
    let v: serde_json::Value = serde_json::from_str(body).ok()?;
    let failed = v["00081198"]["Value"].as_array()?;
    if failed.is_empty() {
        return None;
    }
    let reasons: Vec<String> = failed
        .iter()
        .map(|f| {
            let uid = f["00081155"]["Value"][0].as_str().unwrap_or("?");
            let reason = f["00081197"]["Value"][0]
                .as_u64()
                .map_or_else(|| "?".to_owned(), |r| format!("{r:04X}"));
            format!("{uid}: failure reason {reason}")
        })
        .collect();
    Some(reasons.join("; "))
}

fn excerpt(text: &str) -> String {
    let t: String = text.chars().take(300).collect();
    if t.is_empty() {
        "(empty response)".to_owned()
    } else {
        t
    }
}

impl Sender for StowSender {
    fn send<'a>(&'a self, _study_uid: &'a str, objects: &'a [Vec<u8>]) -> SendFuture<'a> {
        Box::pin(async move {
            let client = self
                .client
                .as_ref()
                .map_err(|e| DeliveryError::Transport(format!("HTTP client: {e}")))?;
            let (content_type, body) = multipart(objects);
            let mut req = client
                .post(self.url.clone())
                .header(reqwest::header::CONTENT_TYPE, content_type)
                .header(reqwest::header::ACCEPT, "application/dicom+json")
                .body(body);
            for (k, v) in &self.headers {
                req = req.header(k.as_str(), v.as_str());
            }
            let res = req.send().await.map_err(|e| {
                DeliveryError::Transport(format!("STOW-RS request to {} failed: {e}", self.url))
            })?;
            let status = res.status().as_u16();
            let text = res.text().await.unwrap_or_default();
            match status {
                200 | 202 => match failures(&text) {
                    None => Ok(()),
                    Some(detail) => Err(DeliveryError::Refused { status, detail }),
                },
                _ => Err(DeliveryError::Refused {
                    status,
                    detail: excerpt(&text),
                }),
            }
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_multipart_body_frames_every_object() {
        let objects = vec![b"DICM-one".to_vec(), b"DICM-two".to_vec()];
        let (ct, body) = multipart(&objects);
        let b = ct.rsplit("boundary=").next().unwrap();
        let text = String::from_utf8(body).unwrap();
        assert_eq!(text.matches(&format!("--{b}\r\n")).count(), 2);
        assert!(text.ends_with(&format!("--{b}--\r\n")));
        assert!(text.contains("DICM-one\r\n") && text.contains("DICM-two\r\n"));
    }

    #[test]
    fn failed_instances_in_a_stow_response_are_named() {
        let body = r#"{"00081198": {"vr": "SQ", "Value": [{"00081155": {"vr": "UI", "Value": ["1.2.3"]}, "00081197": {"vr": "US", "Value": [272]}}]}}"#;
        assert_eq!(failures(body).unwrap(), "1.2.3: failure reason 0110");
        assert_eq!(failures(r#"{"00081199": {"vr": "SQ", "Value": []}}"#), None);
    }
}
