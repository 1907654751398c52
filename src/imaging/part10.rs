//! The layout of a DICOM Part 10 file: where its file meta information
//! (group 0002, always explicit VR little endian) ends and the data set
//! begins. The data set is what DIMSE sends and what tells two copies of an
//! instance apart; the meta header is written by whoever stored the file.

use std::io::{self, Read};

use super::structure::long_vr;

/// The largest meta element accepted; real ones are a UID or a short name.
const MAX_META_ELEMENT: u32 = 64 * 1024;

/// The byte offset of the data set in a Part 10 file (after the preamble,
/// "DICM" and every group 0002 element), or None when `r` does not start
/// like one or its meta group is malformed.
pub fn dataset_offset(mut r: impl Read) -> io::Result<Option<u64>> {
    let mut head = [0u8; 132];
    if !read_full(&mut r, &mut head)? || &head[128..] != b"DICM" {
        return Ok(None);
    }
    let mut pos = 132u64;
    loop {
        let mut tag = [0u8; 4];
        if !read_full(&mut r, &mut tag)? {
            // A file of meta information only: an empty data set.
            return Ok(Some(pos));
        }
        if u16::from_le_bytes([tag[0], tag[1]]) != 0x0002 {
            return Ok(Some(pos));
        }
        let mut vr = [0u8; 2];
        if !read_full(&mut r, &mut vr)? {
            return Ok(None);
        }
        let (len, header) = if long_vr(vr) {
            let mut b = [0u8; 6];
            if !read_full(&mut r, &mut b)? {
                return Ok(None);
            }
            (u32::from_le_bytes([b[2], b[3], b[4], b[5]]), 12)
        } else {
            let mut b = [0u8; 2];
            if !read_full(&mut r, &mut b)? {
                return Ok(None);
            }
            (u32::from(u16::from_le_bytes(b)), 8)
        };
        if len > MAX_META_ELEMENT {
            return Ok(None);
        }
        let skipped = io::copy(&mut (&mut r).take(u64::from(len)), &mut io::sink())?;
        if skipped != u64::from(len) {
            return Ok(None);
        }
        pos += header + u64::from(len);
    }
}

/// Fills `buf`; false at a clean or partial end of input.
fn read_full(r: &mut impl Read, buf: &mut [u8]) -> io::Result<bool> {
    let mut n = 0;
    while n < buf.len() {
        match r.read(&mut buf[n..]) {
            Ok(0) => return Ok(false),
            Ok(k) => n += k,
            Err(e) if e.kind() == io::ErrorKind::Interrupted => {}
            Err(e) => return Err(e),
        }
    }
    Ok(true)
}

#[cfg(test)]
mod tests {
    use super::*;
    use dicom_object::FileMetaTableBuilder;

    fn file_with(meta_ts: &str, dataset: &[u8]) -> Vec<u8> {
        let meta = FileMetaTableBuilder::new()
            .media_storage_sop_class_uid("1.2.840.10008.5.1.4.1.1.2")
            .media_storage_sop_instance_uid("1.2.3.4")
            .transfer_syntax(meta_ts)
            .build()
            .unwrap();
        let mut out = vec![0u8; 128];
        out.extend_from_slice(b"DICM");
        meta.write(&mut out).unwrap();
        out.extend_from_slice(dataset);
        out
    }

    #[test]
    fn finds_the_data_set_after_the_meta_group() {
        let dataset = [0x08, 0x00, 0x16, 0x00, b'U', b'I', 2, 0, b'1', 0];
        let bytes = file_with("1.2.840.10008.1.2.1", &dataset);
        let off = dataset_offset(&bytes[..]).unwrap().unwrap() as usize;
        assert_eq!(&bytes[off..], &dataset);
        // The group length element agrees with the walk.
        let group_len = u32::from_le_bytes(bytes[140..144].try_into().unwrap()) as usize;
        assert_eq!(off, 144 + group_len);
    }

    #[test]
    fn an_empty_data_set_and_non_part10_input() {
        let bytes = file_with("1.2.840.10008.1.2", &[]);
        assert_eq!(
            dataset_offset(&bytes[..]).unwrap(),
            Some(bytes.len() as u64)
        );
        assert_eq!(dataset_offset(&b"not dicom"[..]).unwrap(), None);
        assert_eq!(dataset_offset(&bytes[..150]).unwrap(), None);
    }
}
