//! The element structure of a DICOM file walked before any parser reads it:
//! every value a file declares must be there. A DICOM parser allocates a
//! value's declared length before reading it, so a 133 KB file whose Pixel
//! Data declares 0xFFFFFFF0 bytes would cost 4 GB; here each defined length
//! is checked against what its container (the file, an item, a sequence)
//! still holds, sequences and items are descended into, and nesting is
//! bounded. Values are skipped, never held.

use std::io::{self, BufRead, Read};

use dicom_core::Tag;
use dicom_core::dictionary::{DataDictionary, DataDictionaryEntry};
use dicom_dictionary_std::StandardDataDictionary;

/// Deeper nesting of sequences than any CT object needs.
const MAX_DEPTH: usize = 32;
const UNDEFINED: u32 = 0xFFFF_FFFF;
const EXPLICIT_LE: &str = "1.2.840.10008.1.2.1";
const IMPLICIT_LE: &str = "1.2.840.10008.1.2";
const EXPLICIT_BE: &str = "1.2.840.10008.1.2.2";
const DEFLATED: [&str; 2] = ["1.2.840.10008.1.2.1.99", "1.2.840.10008.1.2.4.95"];

/// What is wrong with a file's structure.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{0}")]
pub struct StructureError(pub String);

/// The top-level Pixel Data as the walk found it, for the checks that
/// would otherwise parse the whole file again to find it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PixelData {
    /// A value of this declared length (native pixel data).
    Defined(u64),
    /// Fragments up to a delimiter (encapsulated pixel data).
    Fragments,
}

fn err(m: impl Into<String>) -> StructureError {
    StructureError(m.into())
}

#[derive(Debug, Clone, Copy)]
struct Encoding {
    explicit: bool,
    big_endian: bool,
}

/// A reader that counts what it consumed.
struct Counted<R> {
    inner: R,
    pos: u64,
}

impl<R: BufRead> Counted<R> {
    fn at_end(&mut self) -> io::Result<bool> {
        Ok(self.inner.fill_buf()?.is_empty())
    }

    fn bytes<const N: usize>(&mut self) -> Result<[u8; N], StructureError> {
        let mut b = [0u8; N];
        self.inner.read_exact(&mut b).map_err(|_| {
            err(format!(
                "the file ends inside an element header at byte {}",
                self.pos
            ))
        })?;
        self.pos += N as u64;
        Ok(b)
    }

    fn u16(&mut self, e: Encoding) -> Result<u16, StructureError> {
        let b = self.bytes::<2>()?;
        Ok(if e.big_endian {
            u16::from_be_bytes(b)
        } else {
            u16::from_le_bytes(b)
        })
    }

    fn u32(&mut self, e: Encoding) -> Result<u32, StructureError> {
        let b = self.bytes::<4>()?;
        Ok(if e.big_endian {
            u32::from_be_bytes(b)
        } else {
            u32::from_le_bytes(b)
        })
    }

    /// Skips `n` bytes that must be there.
    fn skip(&mut self, n: u64, what: &str) -> Result<(), StructureError> {
        let got = io::copy(&mut (&mut self.inner).take(n), &mut io::sink())
            .map_err(|e| err(format!("cannot read {what}: {e}")))?;
        self.pos += got;
        if got < n {
            return Err(err(format!(
                "{what} declares {n} bytes but the file holds only {got} more"
            )));
        }
        Ok(())
    }

    /// Reads a short value (the transfer syntax UID) of at most 64 bytes.
    fn text(&mut self, n: u32) -> Result<String, StructureError> {
        if n > 64 {
            return Err(err(format!(
                "(0002,0010) Transfer Syntax UID is {n} bytes long"
            )));
        }
        let mut b = vec![0u8; n as usize];
        self.inner
            .read_exact(&mut b)
            .map_err(|_| err("the file ends inside its meta information"))?;
        self.pos += u64::from(n);
        Ok(String::from_utf8_lossy(&b)
            .trim_end_matches(['\0', ' '])
            .to_owned())
    }
}

/// VRs whose explicit header has a 4-byte length.
pub(crate) fn long_vr(vr: [u8; 2]) -> bool {
    matches!(
        &vr,
        b"OB"
            | b"OD"
            | b"OF"
            | b"OL"
            | b"OV"
            | b"OW"
            | b"SQ"
            | b"UC"
            | b"UR"
            | b"UT"
            | b"UN"
            | b"SV"
            | b"UV"
    )
}

/// The value representations of PS3.5 table 6.2-1. A parser reads any
/// other pair of bytes in a VR's place by rules of its own (a 4-byte
/// length, say, where this walk would read 2), so a file with one is
/// refused rather than walked differently from how it will be parsed.
fn known_vr(vr: [u8; 2]) -> bool {
    matches!(
        &vr,
        b"AE"
            | b"AS"
            | b"AT"
            | b"CS"
            | b"DA"
            | b"DS"
            | b"DT"
            | b"FD"
            | b"FL"
            | b"IS"
            | b"LO"
            | b"LT"
            | b"PN"
            | b"SH"
            | b"SL"
            | b"SS"
            | b"ST"
            | b"TM"
            | b"UI"
            | b"UL"
            | b"US"
    ) || long_vr(vr)
}

/// The size of one value of a binary VR: its length must be a multiple
/// (PS3.5 6.2). A parser that reads whole values would otherwise step past
/// the element's end and read what follows as a header.
fn value_size(vr: [u8; 2]) -> u32 {
    match &vr {
        b"SS" | b"US" | b"OW" => 2,
        b"SL" | b"UL" | b"FL" | b"AT" | b"OL" | b"OF" => 4,
        b"FD" | b"SV" | b"UV" | b"OD" | b"OV" => 8,
        _ => 1,
    }
}

fn is_sequence_tag(tag: Tag) -> bool {
    StandardDataDictionary
        .by_tag(tag)
        .is_some_and(|e| e.vr().relaxed() == dicom_core::VR::SQ)
}

fn tag_name(tag: Tag) -> String {
    format!("({:04X},{:04X})", tag.group(), tag.element())
}

/// Walks a DICOM Part 10 stream positioned after the 128-byte preamble (at
/// "DICM"), `len` bytes long (None when unknown).
///
/// Returns what the data set's top level holds as Pixel Data, if anything.
pub fn check<R: BufRead>(reader: R, len: Option<u64>) -> Result<Option<PixelData>, StructureError> {
    let mut r = Counted {
        inner: reader,
        pos: 0,
    };
    if &r.bytes::<4>()? != b"DICM" {
        return Err(err("no DICM marker"));
    }
    let ts = meta(&mut r, len)?;
    let encoding = Encoding {
        explicit: ts != IMPLICIT_LE,
        big_endian: ts == EXPLICIT_BE,
    };
    if DEFLATED.contains(&ts.as_str()) {
        // The data set is deflated: walk what it inflates to, which holds
        // each value a parser will allocate.
        let inflated = io::BufReader::new(flate2::bufread::DeflateDecoder::new(r.inner));
        let mut d = Counted {
            inner: inflated,
            pos: 0,
        };
        let mut pixels = None;
        walk(&mut d, encoding, None, 0, &mut pixels)?;
        return Ok(pixels);
    }
    let mut pixels = None;
    walk(&mut r, encoding, len, 0, &mut pixels)?;
    Ok(pixels)
}

/// The file meta group (always explicit VR little endian); returns the
/// transfer syntax.
fn meta<R: BufRead>(r: &mut Counted<R>, len: Option<u64>) -> Result<String, StructureError> {
    let le = Encoding {
        explicit: true,
        big_endian: false,
    };
    let mut ts = EXPLICIT_LE.to_owned();
    // Where (0002,0000) File Meta Information Group Length says the group
    // ends: a parser starts the data set there, so the walk must too.
    let mut group_end: Option<u64> = None;
    loop {
        let peek = r
            .inner
            .fill_buf()
            .map_err(|e| err(format!("cannot read the file: {e}")))?;
        if peek.len() < 2 || u16::from_le_bytes([peek[0], peek[1]]) != 0x0002 {
            if let Some(end) = group_end
                && end != r.pos
            {
                return Err(err(format!(
                    "(0002,0000) File Meta Information Group Length says the meta group ends at byte {end}, its elements end at byte {}",
                    r.pos
                )));
            }
            return Ok(ts);
        }
        let (_, element) = (r.u16(le)?, r.u16(le)?);
        let vr = r.bytes::<2>()?;
        if !known_vr(vr) {
            return Err(err(format!(
                "meta element {} has no valid value representation",
                tag_name(Tag(0x0002, element))
            )));
        }
        let n = if long_vr(vr) {
            r.bytes::<2>()?;
            r.u32(le)?
        } else {
            u32::from(r.u16(le)?)
        };
        if element == 0x0010 {
            ts = r.text(n)?;
        } else if element == 0x0000 && n == 4 && group_end.is_none() {
            let length = r.u32(le)?;
            group_end = Some(r.pos + u64::from(length));
        } else {
            fits(r.pos, n, len, Tag(0x0002, element))?;
            r.skip(u64::from(n), &tag_name(Tag(0x0002, element)))?;
        }
    }
}

fn fits(pos: u64, n: u32, end: Option<u64>, tag: Tag) -> Result<(), StructureError> {
    if let Some(end) = end
        && pos.saturating_add(u64::from(n)) > end
    {
        return Err(err(format!(
            "element {} declares {n} bytes but only {} remain in its {}",
            tag_name(tag),
            end.saturating_sub(pos),
            "container"
        )));
    }
    Ok(())
}

/// Refuses sequences nested beyond [`MAX_DEPTH`] (a hostile file's
/// recursion).
fn within_depth(depth: usize) -> Result<(), StructureError> {
    if depth > MAX_DEPTH {
        return Err(err(format!("sequences nested deeper than {MAX_DEPTH}")));
    }
    Ok(())
}

/// Elements up to `end` (None: up to an item delimiter or the end of the stream).
fn walk<R: BufRead>(
    r: &mut Counted<R>,
    e: Encoding,
    end: Option<u64>,
    depth: usize,
    pixels: &mut Option<PixelData>,
) -> Result<(), StructureError> {
    within_depth(depth)?;
    loop {
        if end.is_some_and(|end| r.pos >= end) {
            return Ok(());
        }
        if end.is_none() && depth == 0 && r.at_end().map_err(|x| err(x.to_string()))? {
            return Ok(());
        }
        let tag = Tag(r.u16(e)?, r.u16(e)?);
        if tag.group() == 0xFFFE {
            // An item delimiter ends an undefined-length item's data set.
            let _ = r.u32(e)?;
            if tag.element() == 0xE00D && depth > 0 {
                return Ok(());
            }
            return Err(err(format!(
                "unexpected delimiter {} at byte {}",
                tag_name(tag),
                r.pos
            )));
        }
        let (vr, n) = if e.explicit {
            let vr = r.bytes::<2>()?;
            if !known_vr(vr) {
                return Err(err(format!(
                    "element {} at byte {} has no valid value representation ({:?})",
                    tag_name(tag),
                    r.pos - 6,
                    String::from_utf8_lossy(&vr)
                )));
            }
            if long_vr(vr) {
                r.bytes::<2>()?;
                (Some(vr), r.u32(e)?)
            } else {
                (Some(vr), u32::from(r.u16(e)?))
            }
        } else {
            (None, r.u32(e)?)
        };
        let sequence = match vr {
            Some(vr) => &vr == b"SQ",
            None => is_sequence_tag(tag),
        };
        if let Some(v) = vr
            && n != UNDEFINED
            && n % value_size(v) != 0
        {
            return Err(err(format!(
                "element {} ({}) is {n} bytes long, not a multiple of its value size {}",
                tag_name(tag),
                String::from_utf8_lossy(&v),
                value_size(v)
            )));
        }
        if n == UNDEFINED {
            if tag == Tag(0x7FE0, 0x0010) {
                fragments(r, e, end)?;
                if depth == 0 {
                    *pixels = Some(PixelData::Fragments);
                }
            } else if sequence || vr.is_none_or(|v| &v == b"UN") {
                // An undefined-length UN is an implicit-VR sequence.
                let inner = match vr {
                    Some(v) if &v == b"UN" => Encoding {
                        explicit: false,
                        big_endian: false,
                    },
                    _ => e,
                };
                items(r, inner, None, depth + 1)?;
            } else {
                return Err(err(format!(
                    "element {} has an undefined length",
                    tag_name(tag)
                )));
            }
        } else {
            fits(r.pos, n, end, tag)?;
            if depth == 0 && tag == Tag(0x7FE0, 0x0010) {
                *pixels = Some(PixelData::Defined(u64::from(n)));
            }
            if sequence {
                let stop = r.pos + u64::from(n);
                items(r, e, Some(stop), depth + 1)?;
            } else {
                r.skip(u64::from(n), &format!("element {}", tag_name(tag)))?;
            }
        }
    }
}

/// The items of a sequence, up to `end` or its sequence delimiter.
fn items<R: BufRead>(
    r: &mut Counted<R>,
    e: Encoding,
    end: Option<u64>,
    depth: usize,
) -> Result<(), StructureError> {
    within_depth(depth)?;
    loop {
        if end.is_some_and(|end| r.pos >= end) {
            return Ok(());
        }
        let tag = Tag(r.u16(e)?, r.u16(e)?);
        let n = r.u32(e)?;
        match (tag.group(), tag.element()) {
            (0xFFFE, 0xE0DD) => return Ok(()),
            (0xFFFE, 0xE000) if n == UNDEFINED => walk(r, e, None, depth, &mut None)?,
            (0xFFFE, 0xE000) => {
                fits(r.pos, n, end, tag)?;
                let stop = r.pos + u64::from(n);
                walk(r, e, Some(stop), depth, &mut None)?;
                if r.pos != stop {
                    return Err(err("an item's elements overrun its length"));
                }
            }
            _ => {
                return Err(err(format!(
                    "{} where a sequence item was expected",
                    tag_name(tag)
                )));
            }
        }
    }
}

/// Encapsulated pixel data: items of raw fragments up to the delimiter.
fn fragments<R: BufRead>(
    r: &mut Counted<R>,
    e: Encoding,
    end: Option<u64>,
) -> Result<(), StructureError> {
    loop {
        let tag = Tag(r.u16(e)?, r.u16(e)?);
        let n = r.u32(e)?;
        match (tag.group(), tag.element()) {
            (0xFFFE, 0xE0DD) => return Ok(()),
            (0xFFFE, 0xE000) if n != UNDEFINED => {
                fits(r.pos, n, end, tag)?;
                r.skip(u64::from(n), "a pixel data fragment")?;
            }
            _ => {
                return Err(err(format!(
                    "{} where a pixel data fragment was expected",
                    tag_name(tag)
                )));
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn explicit(tag: (u16, u16), vr: &[u8; 2], value: &[u8], declared: Option<u32>) -> Vec<u8> {
        let mut b = Vec::new();
        b.extend(tag.0.to_le_bytes());
        b.extend(tag.1.to_le_bytes());
        b.extend(vr);
        let n = declared.unwrap_or(value.len() as u32);
        if long_vr(*vr) {
            b.extend([0, 0]);
            b.extend(n.to_le_bytes());
        } else {
            b.extend((n as u16).to_le_bytes());
        }
        b.extend(value);
        b
    }

    fn file(body: &[u8]) -> Vec<u8> {
        let mut f = b"DICM".to_vec();
        f.extend(explicit((2, 0x10), b"UI", b"1.2.840.10008.1.2.1\0", None));
        f.extend(body);
        f
    }

    fn run(bytes: &[u8]) -> Result<Option<PixelData>, StructureError> {
        check(bytes, Some(bytes.len() as u64))
    }

    #[test]
    fn declared_lengths_must_fit_in_what_holds_them() {
        let ok = file(&explicit((0x7FE0, 0x10), b"OW", &[0; 16], None));
        assert_eq!(run(&ok), Ok(Some(PixelData::Defined(16))));
        let bomb = file(&explicit(
            (0x7FE0, 0x10),
            b"OW",
            &[0; 16],
            Some(0xFFFF_FFF0),
        ));
        let e = run(&bomb).unwrap_err();
        assert!(e.0.contains("(7FE0,0010) declares 4294967280 bytes"), "{e}");
        // Inside a sequence item: the item's length bounds it, not the file.
        let inner = explicit((0x0008, 0x0100), b"SH", b"ABCD", None);
        let mut item = Vec::new();
        item.extend(0xFFFEu16.to_le_bytes());
        item.extend(0xE000u16.to_le_bytes());
        item.extend(4u32.to_le_bytes());
        item.extend(&inner);
        let seq = explicit((0x0008, 0x1115), b"SQ", &item, None);
        let e = run(&file(&seq)).unwrap_err();
        assert!(e.0.contains("(FFFE,E000)") || e.0.contains("remain"), "{e}");
        // Deep nesting is refused before any recursion limit of a parser.
        let mut nested = explicit((0x0008, 0x0100), b"SH", b"AB", None);
        for _ in 0..40 {
            let mut item = Vec::new();
            item.extend(0xFFFEu16.to_le_bytes());
            item.extend(0xE000u16.to_le_bytes());
            item.extend((nested.len() as u32).to_le_bytes());
            item.extend(&nested);
            nested = explicit((0x0008, 0x1115), b"SQ", &item, None);
        }
        let e = run(&file(&nested)).unwrap_err();
        assert!(e.0.contains("nested deeper"), "{e}");
    }

    #[test]
    fn only_the_top_level_pixel_data_is_reported() {
        // Pixel Data inside an item (an icon image) is not the image's.
        let icon = explicit((0x7FE0, 0x10), b"OB", &[0; 4], None);
        let mut item = Vec::new();
        item.extend(0xFFFEu16.to_le_bytes());
        item.extend(0xE000u16.to_le_bytes());
        item.extend((icon.len() as u32).to_le_bytes());
        item.extend(&icon);
        let seq = explicit((0x0088, 0x0200), b"SQ", &item, None);
        assert_eq!(run(&file(&seq)), Ok(None));
        // Encapsulated: an offset table and one fragment, then the delimiter.
        let mut frags = explicit((0x7FE0, 0x10), b"OB", &[], Some(UNDEFINED));
        for n in [0u32, 6] {
            frags.extend(0xFFFEu16.to_le_bytes());
            frags.extend(0xE000u16.to_le_bytes());
            frags.extend(n.to_le_bytes());
            frags.extend(std::iter::repeat_n(7u8, n as usize));
        }
        frags.extend(0xFFFEu16.to_le_bytes());
        frags.extend(0xE0DDu16.to_le_bytes());
        frags.extend(0u32.to_le_bytes());
        let mut both = seq.clone();
        both.extend(&frags);
        assert_eq!(run(&file(&both)), Ok(Some(PixelData::Fragments)));
    }

    #[test]
    fn a_binary_value_of_a_broken_length_is_refused() {
        let ok = file(&explicit((0x0028, 0x0010), b"US", &[0, 1], None));
        assert_eq!(run(&ok), Ok(None));
        let bad = file(&explicit((0x0018, 0x0085), b"SL", &[0, 1], None));
        let e = run(&bad).unwrap_err();
        assert!(e.0.contains("(0018,0085) (SL) is 2 bytes"), "{e}");
    }

    #[test]
    fn the_meta_group_ends_where_its_length_says() {
        let ts = explicit((2, 0x10), b"UI", b"1.2.840.10008.1.2.1\0", None);
        let with_length = |n: u32| {
            let mut f = b"DICM".to_vec();
            f.extend(explicit((2, 0), b"UL", &n.to_le_bytes(), None));
            f.extend(&ts);
            f.extend(explicit((0x0010, 0x0020), b"LO", b"ID", None));
            f
        };
        assert_eq!(run(&with_length(ts.len() as u32)), Ok(None));
        let e = run(&with_length(ts.len() as u32 + 8)).unwrap_err();
        assert!(e.0.contains("Group Length"), "{e}");
    }

    #[test]
    fn an_unknown_value_representation_is_refused() {
        // "C\"": a parser may read a 4-byte length here, this walk a 2-byte one.
        let mut body = explicit((0x0010, 0x0020), b"LO", b"ID", None);
        body.extend(explicit((0x0010, 0x0022), b"C\"", &[0; 4], None));
        let e = run(&file(&body)).unwrap_err();
        assert!(
            e.0.contains("(0010,0022)") && e.0.contains("value representation"),
            "{e}"
        );
    }
}
