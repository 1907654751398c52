//! A streaming multipart/related reader (RFC 2046 section 5.1, RFC 2387,
//! PS3.18 section 8.6.1). It pulls one chunk of the body at a time and keeps
//! at most one chunk plus a delimiter's length buffered, whatever the
//! request's framing, so a 1 GB STOW-RS request never sits in memory.
//! Its errors say what was wrong with the body, where.

use axum::body::Bytes;
use bytes::{Buf, BytesMut};
use futures_util::{Stream, StreamExt};

/// RFC 2046 allows 70 characters; real peers send more (Orthanc: 73).
pub const MAX_BOUNDARY_CHARS: usize = 256;
/// Bytes of the body's start kept to say what it begins with.
const HEAD_BYTES: usize = 120;
/// The headers of one part, up to their empty line.
const MAX_HEADER_BYTES: usize = 16 * 1024;

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum MultipartError {
    #[error(
        "no boundary line '--{boundary}' found in the body{hint} (does the body use the boundary its Content-Type declares?)"
    )]
    NoFirstBoundary { boundary: String, hint: String },
    #[error(
        "part {part}: a boundary line must end with CRLF, found {found:?} after '--{boundary}'"
    )]
    BadDelimiter {
        part: usize,
        boundary: String,
        found: String,
    },
    #[error(
        "part {part}: its headers do not end with an empty line (CRLF CRLF) within {MAX_HEADER_BYTES} bytes"
    )]
    HeadersTooLong { part: usize },
    #[error("part {part}: the header line {line:?} is not 'Name: value'")]
    BadHeader { part: usize, line: String },
    #[error(
        "the body ended inside part {part}, {bytes} bytes into it, without the closing boundary '--{boundary}--'"
    )]
    Truncated {
        part: usize,
        bytes: u64,
        boundary: String,
    },
    #[error("the body ended after part {part} without the closing boundary '--{boundary}--'")]
    NoClose { part: usize, boundary: String },
    #[error("the upload exceeds the limit of {0} bytes")]
    TooLarge(u64),
    #[error("cannot read the request body: {0}")]
    Body(String),
}

/// Why a Content-Type's boundary parameter cannot be used.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum BoundaryError {
    #[error("{0} without a boundary parameter")]
    Missing(String),
    #[error("the boundary parameter of {0} is empty")]
    Empty(String),
    #[error(
        "the boundary parameter is {0} characters long; at most {MAX_BOUNDARY_CHARS} are accepted"
    )]
    TooLong(usize),
    #[error("the boundary parameter holds a control character or CR/LF")]
    Control,
}

/// Parameters of a Content-Type value, names lower-cased, quoted strings
/// unquoted (with backslash escapes), so a `;` inside quotes is kept.
pub fn content_type_params(content_type: &str) -> Vec<(String, String)> {
    let mut out = Vec::new();
    let Some((_, mut rest)) = content_type.split_once(';') else {
        return out;
    };
    loop {
        rest = rest.trim_start_matches([' ', '\t', ';']);
        if rest.is_empty() {
            return out;
        }
        let Some(eq) = rest.find('=') else {
            return out;
        };
        let name = rest[..eq].trim().to_ascii_lowercase();
        let after = rest[eq + 1..].trim_start();
        let (value, tail) = if let Some(q) = after.strip_prefix('"') {
            let mut v = String::new();
            let mut chars = q.char_indices();
            let mut end = q.len();
            while let Some((i, c)) = chars.next() {
                match c {
                    '\\' => {
                        if let Some((_, n)) = chars.next() {
                            v.push(n);
                        }
                    }
                    '"' => {
                        end = i + 1;
                        break;
                    }
                    c => v.push(c),
                }
            }
            (v, &q[end.min(q.len())..])
        } else {
            let end = after.find(';').unwrap_or(after.len());
            (after[..end].trim().to_owned(), &after[end..])
        };
        out.push((name, value));
        rest = tail;
    }
}

/// One parameter of a Content-Type value (name case-insensitive).
pub fn content_type_param(content_type: &str, name: &str) -> Option<String> {
    content_type_params(content_type)
        .into_iter()
        .find(|(k, _)| k.eq_ignore_ascii_case(name))
        .map(|(_, v)| v)
}

/// The boundary of a multipart Content-Type, checked.
pub fn boundary(content_type: &str) -> Result<String, BoundaryError> {
    let media = content_type
        .split(';')
        .next()
        .unwrap_or("")
        .trim()
        .to_ascii_lowercase();
    let b = content_type_param(content_type, "boundary")
        .ok_or_else(|| BoundaryError::Missing(media.clone()))?;
    if b.is_empty() {
        return Err(BoundaryError::Empty(media));
    }
    let n = b.chars().count();
    if n > MAX_BOUNDARY_CHARS {
        return Err(BoundaryError::TooLong(n));
    }
    if b.chars().any(char::is_control) {
        return Err(BoundaryError::Control);
    }
    Ok(b)
}

/// The headers of one part that STOW-RS looks at.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct PartHeaders {
    /// 1-based position of the part in the body.
    pub index: usize,
    /// The Content-Type value as sent (None when the part has none).
    pub content_type: Option<String>,
    pub content_location: Option<String>,
}

impl PartHeaders {
    /// The media type without parameters, lower-cased.
    pub fn media_type(&self) -> Option<String> {
        self.content_type.as_deref().map(|c| {
            c.split(';')
                .next()
                .unwrap_or("")
                .trim()
                .to_ascii_lowercase()
        })
    }
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum State {
    Preamble,
    AfterDelimiter,
    Body,
    Done,
}

pub struct Reader<S> {
    stream: S,
    buf: BytesMut,
    /// CRLF "--" boundary: what ends a part's body.
    delimiter: Vec<u8>,
    boundary: String,
    state: State,
    eof: bool,
    part: usize,
    part_bytes: u64,
    total: u64,
    limit: u64,
    /// The body's first bytes, kept for the error when no boundary is found.
    head: Vec<u8>,
}

impl<S, E> Reader<S>
where
    S: Stream<Item = Result<Bytes, E>> + Unpin,
    E: std::fmt::Display,
{
    /// A reader of `stream` split at `boundary`, reading at most `limit` bytes.
    pub fn new(stream: S, boundary: &str, limit: u64) -> Self {
        let mut buf = BytesMut::with_capacity(64 * 1024);
        // The first boundary may open the body without a CRLF before it.
        buf.extend_from_slice(b"\r\n");
        Self {
            stream,
            buf,
            delimiter: format!("\r\n--{boundary}").into_bytes(),
            boundary: boundary.to_owned(),
            state: State::Preamble,
            eof: false,
            part: 0,
            part_bytes: 0,
            total: 0,
            limit,
            head: Vec::new(),
        }
    }

    /// Reads one more chunk of the body; false at its end.
    async fn fill(&mut self) -> Result<bool, MultipartError> {
        if self.eof {
            return Ok(false);
        }
        match self.stream.next().await {
            Some(Ok(chunk)) => {
                self.total += chunk.len() as u64;
                if self.total > self.limit {
                    return Err(MultipartError::TooLarge(self.limit));
                }
                if self.head.len() < HEAD_BYTES {
                    let n = chunk.len().min(HEAD_BYTES - self.head.len());
                    self.head.extend_from_slice(&chunk[..n]);
                }
                self.buf.extend_from_slice(&chunk);
                Ok(true)
            }
            Some(Err(e)) => {
                let m = e.to_string();
                if m.contains("length limit") || m.contains("size limit") {
                    Err(MultipartError::TooLarge(self.limit))
                } else {
                    Err(MultipartError::Body(m))
                }
            }
            None => {
                self.eof = true;
                Ok(false)
            }
        }
    }

    fn find(&self, needle: &[u8]) -> Option<usize> {
        memchr::memmem::find(&self.buf, needle)
    }

    /// Moves to the next part and returns its headers; None after the
    /// closing boundary. An unread rest of the current part is skipped.
    pub async fn next_part(&mut self) -> Result<Option<PartHeaders>, MultipartError> {
        loop {
            match self.state {
                State::Done => return Ok(None),
                State::Body => while self.read_chunk().await?.is_some() {},
                State::Preamble => self.skip_preamble().await?,
                State::AfterDelimiter => {
                    if !self.end_delimiter_line().await? {
                        self.state = State::Done;
                        return Ok(None);
                    }
                    self.part += 1;
                    let headers = self.headers().await?;
                    self.state = State::Body;
                    self.part_bytes = 0;
                    return Ok(Some(headers));
                }
            }
        }
    }

    async fn skip_preamble(&mut self) -> Result<(), MultipartError> {
        loop {
            if let Some(i) = self.find(&self.delimiter) {
                self.buf.advance(i + self.delimiter.len());
                self.state = State::AfterDelimiter;
                return Ok(());
            }
            let keep = self.delimiter.len() - 1;
            if self.buf.len() > keep {
                let drop = self.buf.len() - keep;
                self.buf.advance(drop);
            }
            if !self.fill().await? {
                let first = (!self.head.is_empty()).then(|| {
                    let line = self.head.split(|&b| b == b'\r' || b == b'\n').next();
                    String::from_utf8_lossy(line.unwrap_or_default()).into_owned()
                });
                let hint = match first.as_deref() {
                    Some(l) if l.starts_with("--") && l.is_ascii() => {
                        format!(
                            "; its first line is '{}'",
                            l.chars().take(100).collect::<String>()
                        )
                    }
                    Some(_) => "; it does not start with a boundary line".to_owned(),
                    None => "; the body is empty".to_owned(),
                };
                return Err(MultipartError::NoFirstBoundary {
                    boundary: self.boundary.clone(),
                    hint,
                });
            }
        }
    }

    /// After "--boundary": "--" closes the body (false), optional
    /// whitespace then CRLF opens a part (true).
    async fn end_delimiter_line(&mut self) -> Result<bool, MultipartError> {
        loop {
            if self.buf.starts_with(b"--") {
                return Ok(false);
            }
            let pad = self
                .buf
                .iter()
                .position(|&b| b != b' ' && b != b'\t')
                .unwrap_or(self.buf.len());
            if self.buf.len() >= pad + 2 {
                if &self.buf[pad..pad + 2] == b"\r\n" {
                    self.buf.advance(pad + 2);
                    return Ok(true);
                }
                let found: String =
                    String::from_utf8_lossy(&self.buf[..self.buf.len().min(pad + 16)])
                        .chars()
                        .take(16)
                        .collect();
                return Err(MultipartError::BadDelimiter {
                    part: self.part + 1,
                    boundary: self.boundary.clone(),
                    found,
                });
            }
            if pad > 1024 {
                return Err(MultipartError::BadDelimiter {
                    part: self.part + 1,
                    boundary: self.boundary.clone(),
                    found: "a long run of spaces".into(),
                });
            }
            if !self.fill().await? {
                return Err(if self.part == 0 {
                    MultipartError::Truncated {
                        part: 1,
                        bytes: 0,
                        boundary: self.boundary.clone(),
                    }
                } else {
                    MultipartError::NoClose {
                        part: self.part,
                        boundary: self.boundary.clone(),
                    }
                });
            }
        }
    }

    async fn headers(&mut self) -> Result<PartHeaders, MultipartError> {
        let part = self.part;
        let end = loop {
            if self.buf.starts_with(b"\r\n") {
                break 0;
            }
            if let Some(i) = self.find(b"\r\n\r\n") {
                break i + 2;
            }
            if self.buf.len() > MAX_HEADER_BYTES {
                return Err(MultipartError::HeadersTooLong { part });
            }
            if !self.fill().await? {
                return Err(MultipartError::Truncated {
                    part,
                    bytes: 0,
                    boundary: self.boundary.clone(),
                });
            }
        };
        if end > MAX_HEADER_BYTES {
            return Err(MultipartError::HeadersTooLong { part });
        }
        let block = self.buf.split_to(end);
        self.buf.advance(2);
        let mut h = PartHeaders {
            index: part,
            ..PartHeaders::default()
        };
        let text = String::from_utf8_lossy(&block);
        for line in text.split("\r\n").filter(|l| !l.is_empty()) {
            let Some((name, value)) = line.split_once(':') else {
                return Err(MultipartError::BadHeader {
                    part,
                    line: line.chars().take(80).collect(),
                });
            };
            let value = value.trim().to_owned();
            match name.trim().to_ascii_lowercase().as_str() {
                "content-type" => h.content_type = Some(value),
                "content-location" => h.content_location = Some(value),
                _ => {}
            }
        }
        Ok(h)
    }

    /// The next chunk of the current part's body; None at its end.
    pub async fn read_chunk(&mut self) -> Result<Option<Bytes>, MultipartError> {
        if self.state != State::Body {
            return Ok(None);
        }
        loop {
            if let Some(i) = self.find(&self.delimiter) {
                if i > 0 {
                    self.part_bytes += i as u64;
                    return Ok(Some(self.buf.split_to(i).freeze()));
                }
                self.buf.advance(self.delimiter.len());
                self.state = State::AfterDelimiter;
                return Ok(None);
            }
            let keep = self.delimiter.len() - 1;
            if self.buf.len() > keep {
                let n = self.buf.len() - keep;
                self.part_bytes += n as u64;
                return Ok(Some(self.buf.split_to(n).freeze()));
            }
            if !self.fill().await? {
                return Err(MultipartError::Truncated {
                    part: self.part,
                    bytes: self.part_bytes + self.buf.len() as u64,
                    boundary: self.boundary.clone(),
                });
            }
        }
    }

    /// Reads and drops the rest of the body, at most `max` more bytes, and
    /// says how many: a client refused mid-body then reads its answer
    /// instead of a reset connection.
    pub async fn drain(&mut self, max: u64) -> u64 {
        self.buf.clear();
        let mut dropped = 0u64;
        while !self.eof && dropped < max {
            match self.stream.next().await {
                Some(Ok(chunk)) => dropped += chunk.len() as u64,
                _ => self.eof = true,
            }
        }
        dropped
    }

    /// The current part's body as a stream of chunks.
    pub fn part_body(&mut self) -> impl Stream<Item = Result<Bytes, MultipartError>> + '_ {
        futures_util::stream::unfold(self, |r| async move {
            match r.read_chunk().await {
                Ok(Some(b)) => Some((Ok(b), r)),
                Ok(None) => None,
                Err(e) => {
                    // Nothing more can be read after a broken body.
                    r.state = State::Done;
                    Some((Err(e), r))
                }
            }
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    type Chunks = futures_util::stream::Iter<std::vec::IntoIter<Result<Bytes, String>>>;

    fn chunks(body: &[u8], size: usize) -> Chunks {
        let v: Vec<Result<Bytes, String>> = body
            .chunks(size.max(1))
            .map(|c| Ok(Bytes::copy_from_slice(c)))
            .collect();
        futures_util::stream::iter(v)
    }

    async fn parts(
        body: &[u8],
        boundary: &str,
        size: usize,
    ) -> Result<Vec<(PartHeaders, Vec<u8>)>, MultipartError> {
        let mut r = Reader::new(chunks(body, size), boundary, u64::MAX);
        let mut out = Vec::new();
        while let Some(h) = r.next_part().await? {
            let mut data = Vec::new();
            while let Some(c) = r.read_chunk().await? {
                data.extend_from_slice(&c);
            }
            out.push((h, data));
        }
        Ok(out)
    }

    fn body(boundary: &str, parts: &[(&str, &[u8])]) -> Vec<u8> {
        let mut b = b"preamble to ignore\r\n".to_vec();
        for (ct, data) in parts {
            b.extend_from_slice(format!("--{boundary}\r\n").as_bytes());
            if !ct.is_empty() {
                b.extend_from_slice(format!("Content-Type: {ct}\r\n").as_bytes());
            }
            b.extend_from_slice(b"\r\n");
            b.extend_from_slice(data);
            b.extend_from_slice(b"\r\n");
        }
        b.extend_from_slice(format!("--{boundary}--\r\nepilogue").as_bytes());
        b
    }

    #[tokio::test]
    async fn splits_parts_at_every_chunk_size() {
        // 73 characters, as Orthanc sends.
        let boundary = "a".repeat(60) + "-0123456789ab";
        assert_eq!(boundary.len(), 73);
        let tricky: &[u8] = b"\r\n--aaaa not the boundary\r\n-";
        let b = body(
            &boundary,
            &[
                ("application/dicom", tricky),
                ("", b""),
                ("application/octet-stream", b"xyz"),
            ],
        );
        for size in [1, 2, 3, 7, 64, 100_000] {
            let p = parts(&b, &boundary, size).await.unwrap();
            assert_eq!(p.len(), 3, "chunk size {size}");
            assert_eq!(p[0].1, tricky);
            assert_eq!(p[0].0.media_type().as_deref(), Some("application/dicom"));
            assert_eq!(p[1].0.content_type, None);
            assert!(p[1].1.is_empty());
            assert_eq!(p[2].1, b"xyz");
            assert_eq!(p[2].0.index, 3);
        }
    }

    #[tokio::test]
    async fn errors_say_what_is_wrong() {
        let e = parts(b"--other\r\n\r\nx\r\n--other--", "mine", 5)
            .await
            .unwrap_err();
        assert!(e.to_string().contains("first line is '--other'"), "{e}");
        let e = parts(
            b"--b\r\nContent-Type: application/dicom\r\n\r\nDICM...",
            "b",
            4,
        )
        .await
        .unwrap_err();
        assert_eq!(
            e,
            MultipartError::Truncated {
                part: 1,
                bytes: 7,
                boundary: "b".into()
            }
        );
        let e = parts(b"--b\r\n\r\nx\r\n--b", "b", 4).await.unwrap_err();
        assert!(matches!(e, MultipartError::NoClose { part: 1, .. }), "{e}");
        let e = parts(b"--b\r\nno colon here\r\n\r\nx\r\n--b--", "b", 4)
            .await
            .unwrap_err();
        assert!(
            matches!(e, MultipartError::BadHeader { part: 1, .. }),
            "{e}"
        );
        let e = parts(b"--bX\r\n\r\nx\r\n--b--", "b", 4).await.unwrap_err();
        assert!(
            matches!(e, MultipartError::BadDelimiter { part: 1, .. }),
            "{e}"
        );
        let mut r = Reader::new(chunks(&body("b", &[("", &[0u8; 1000])]), 100), "b", 500);
        let _ = r.next_part().await.unwrap();
        let mut err = None;
        while err.is_none() {
            match r.read_chunk().await {
                Ok(Some(_)) => {}
                Ok(None) => break,
                Err(e) => err = Some(e),
            }
        }
        assert_eq!(err, Some(MultipartError::TooLarge(500)));
    }

    #[tokio::test]
    async fn memory_stays_bounded_by_a_chunk() {
        let data = vec![7u8; 3 << 20];
        let b = body("bound", &[("application/dicom", &data)]);
        let mut r = Reader::new(chunks(&b, 64 * 1024), "bound", u64::MAX);
        let _ = r.next_part().await.unwrap();
        let mut n = 0;
        while let Some(c) = r.read_chunk().await.unwrap() {
            assert!(
                r.buf.capacity() <= 256 * 1024,
                "buffer grew to {}",
                r.buf.capacity()
            );
            n += c.len();
        }
        assert_eq!(n, data.len());
    }

    #[test]
    fn boundary_parameters() {
        let long = "x".repeat(73);
        let ct = format!("multipart/related; type=\"application/dicom\"; boundary={long}");
        assert_eq!(boundary(&ct).unwrap(), long);
        assert_eq!(
            content_type_param(&ct, "TYPE").as_deref(),
            Some("application/dicom")
        );
        assert_eq!(
            boundary("multipart/related; boundary=\"a;b \\\"c\"").unwrap(),
            "a;b \"c"
        );
        assert_eq!(
            boundary("multipart/related; type=x").unwrap_err(),
            BoundaryError::Missing("multipart/related".into())
        );
        assert!(matches!(
            boundary("multipart/related; boundary=\"\""),
            Err(BoundaryError::Empty(_))
        ));
        let e = boundary(&format!("multipart/related; boundary={}", "y".repeat(300))).unwrap_err();
        assert_eq!(e, BoundaryError::TooLong(300));
    }
}
