//! One DICOM file: its header read and checked, reduced to what the index
//! and the volume need ([`InstanceMeta`]). Pixel data is checked here (so a
//! broken file is refused when it arrives, not when a job runs) but kept on
//! disk.

use std::fs::File;
use std::io::{BufReader, Cursor, Read, Seek, SeekFrom};
use std::path::Path;

use dicom_dictionary_std::tags;
use dicom_encoding::TransferSyntaxIndex;
use dicom_object::{DefaultDicomObject, InMemDicomObject, OpenFileOptions, Tag};
use dicom_pixeldata::PixelDecoder;
use dicom_transfer_syntax_registry::TransferSyntaxRegistry;
use serde::{Deserialize, Serialize};

use super::structure::PixelData;

/// Encapsulated files up to this size have their pixel data decoded on
/// arrival; larger ones (big multi-frame objects) get the structure check
/// only, so that checking never holds more than this in memory. Native pixel
/// data is checked by its declared length, which the structure walk has
/// already held against the file.
pub const FULL_CHECK_MAX_BYTES: u64 = 64 * 1024 * 1024;
/// More frames than this in one object is not a CT series we can use.
const MAX_FRAMES: u32 = 100_000;
const MAX_SIDE: u32 = 8192;

/// Why a file was refused. The message names the tag or the check that
/// failed and never includes patient data or a file path.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum InstanceError {
    #[error("not a DICOM file: {0}")]
    NotDicom(String),
    #[error("cannot parse the DICOM data set (truncated or malformed): {0}")]
    Malformed(String),
    #[error("required tag {0} is missing or empty")]
    MissingTag(&'static str),
    #[error("tag {tag} has an invalid value: {message}")]
    InvalidTag { tag: &'static str, message: String },
    #[error("transfer syntax {0} is not supported")]
    UnsupportedTransferSyntax(String),
    #[error("pixel data is truncated: {expected} bytes expected, {found} present")]
    Truncated { expected: u64, found: u64 },
    #[error("pixel data cannot be decoded: {0}")]
    Undecodable(String),
    #[error("cannot read the file: {0}")]
    Io(String),
}

impl InstanceError {
    /// The STOW-RS Failure Reason (PS3.18 table 10.5.3-3) for this error.
    pub fn failure_reason(&self) -> u16 {
        match self {
            Self::UnsupportedTransferSyntax(_) => 0xC122,
            Self::Io(_) => 0x0110,
            _ => 0xC000,
        }
    }
}

/// What the index keeps of one instance (stored as JSON beside its UIDs).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct InstanceMeta {
    pub sop_instance_uid: String,
    pub sop_class_uid: String,
    pub study_uid: String,
    pub series_uid: String,
    /// Patient ID (0010,0020): indexed to keep studies of different patients
    /// apart; never logged and never served by the /v1 API.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub patient_id: Option<String>,
    pub transfer_syntax: String,
    pub modality: Option<String>,
    pub series_number: Option<i64>,
    pub instance_number: Option<i64>,
    pub series_description: Option<String>,
    pub frame_of_reference_uid: Option<String>,
    /// Image Type (0008,0008), e.g. ["ORIGINAL", "PRIMARY", "AXIAL"].
    pub image_type: Vec<String>,
    pub heart_rate_bpm: Option<f64>,
    /// Nominal Interval (0018,1062): the R-R interval, ms.
    pub rr_interval_ms: Option<f64>,
    /// The scanner's temporal window, ms: Temporal Resolution (0020,0110),
    /// else Revolution Time (0018,9305) × Reconstruction Angle (0018,9319) / 360°.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub temporal_window_ms: Option<f64>,
    /// None for objects without pixel data (reports, presentation states).
    pub image: Option<ImageMeta>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ImageMeta {
    pub rows: u32,
    pub columns: u32,
    pub bits_allocated: u16,
    pub bits_stored: u16,
    /// 0 unsigned, 1 two's complement.
    pub pixel_representation: u16,
    pub samples_per_pixel: u16,
    pub photometric_interpretation: String,
    /// One entry per frame (one for a classic single-frame image).
    pub frames: Vec<FrameMeta>,
}

/// Geometry, value mapping and cardiac timing of one frame.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FrameMeta {
    /// Image Position (Patient): the centre of the first pixel, mm.
    pub position_mm: Option<[f64; 3]>,
    /// Image Orientation (Patient): row direction then column direction.
    pub orientation: Option<[f64; 6]>,
    /// Pixel Spacing: between rows, then between columns, mm.
    pub pixel_spacing_mm: Option<[f64; 2]>,
    pub slice_thickness_mm: Option<f64>,
    pub rescale_slope: f64,
    pub rescale_intercept: f64,
    /// Nominal Percentage of Cardiac Phase (0020,9241).
    pub cardiac_phase_percent: Option<f64>,
    /// Trigger Time (0018,1060) or Nominal Cardiac Trigger Delay Time, ms.
    pub trigger_time_ms: Option<f64>,
}

impl ImageMeta {
    /// Bytes of native (uncompressed) pixel data, or None on overflow.
    pub fn native_bytes(&self) -> Option<u64> {
        let bits = u64::from(self.rows)
            .checked_mul(u64::from(self.columns))?
            .checked_mul(u64::from(self.samples_per_pixel))?
            .checked_mul(self.frames.len() as u64)?
            .checked_mul(u64::from(self.bits_allocated))?;
        Some(bits.div_ceil(8))
    }
}

type Obj = InMemDicomObject;

/// Reads and checks one file.
pub fn read_instance(path: &Path) -> Result<InstanceMeta, InstanceError> {
    read_instance_header(path).map(|(meta, _)| meta)
}

/// [`read_instance`], with the header it read (every element before Pixel
/// Data), so that a caller indexing the header does not parse it again.
pub fn read_instance_header(path: &Path) -> Result<(InstanceMeta, Obj), InstanceError> {
    let file = File::open(path).map_err(|e| InstanceError::Io(e.kind().to_string()))?;
    let len = file
        .metadata()
        .map_err(|e| InstanceError::Io(e.kind().to_string()))?
        .len();
    read_checked(file, len, || dicom_object::open_file(path))
}

/// [`read_instance_header`] of a file held in memory (a part of an upload
/// small enough to keep there).
pub fn read_instance_bytes(bytes: &[u8]) -> Result<(InstanceMeta, Obj), InstanceError> {
    read_checked(Cursor::new(bytes), bytes.len() as u64, || {
        let start = if bytes.get(128..132) == Some(b"DICM") {
            128
        } else {
            0
        };
        OpenFileOptions::new().from_reader(&bytes[start..])
    })
}

/// The checks of a file of `len` bytes read from `source`; `whole` opens
/// all of it, for the decoding check of encapsulated pixel data.
fn read_checked<R: Read + Seek>(
    mut source: R,
    len: u64,
    whole: impl FnOnce() -> Result<DefaultDicomObject, dicom_object::ReadError>,
) -> Result<(InstanceMeta, Obj), InstanceError> {
    skip_preamble(&mut source)?;
    let pixels = check_structure(&mut source, len)?;
    let header = OpenFileOptions::new()
        .read_until(tags::PIXEL_DATA)
        .from_reader(BufReader::new(&mut source))
        .map_err(|e| InstanceError::Malformed(chain(&e)))?;
    let ts_uid = header
        .meta()
        .transfer_syntax()
        .trim_end_matches(['\0', ' '])
        .to_owned();
    let ts = TransferSyntaxRegistry
        .get(&ts_uid)
        .ok_or_else(|| InstanceError::UnsupportedTransferSyntax(ts_uid.clone()))?;
    let meta = describe(&header, &ts_uid)?;
    let Some(image) = &meta.image else {
        return Ok((meta, header.into_inner()));
    };
    if ts.is_unsupported() || ts.is_unsupported_pixel_encapsulation() {
        return Err(InstanceError::UnsupportedTransferSyntax(format!(
            "{ts_uid} ({})",
            ts.name()
        )));
    }
    let expected = image.native_bytes().ok_or(InstanceError::InvalidTag {
        tag: "(0028,0010) Rows",
        message: "image size overflows".into(),
    })?;
    // Only uncompressed data sets can be checked against the file size.
    if ts.is_codec_free() && len < expected {
        return Err(InstanceError::Truncated {
            expected,
            found: len,
        });
    }
    match pixels {
        None => return Err(InstanceError::MissingTag("(7FE0,0010) Pixel Data")),
        Some(_) if ts.is_encapsulated_pixel_data() => {
            if len <= FULL_CHECK_MAX_BYTES {
                let obj = whole().map_err(|e| InstanceError::Malformed(chain(&e)))?;
                check_decodes(&obj, image)?;
            }
        }
        Some(PixelData::Defined(found)) if found >= expected => {}
        Some(PixelData::Defined(found)) => {
            return Err(InstanceError::Truncated { expected, found });
        }
        // Fragments where the transfer syntax says native: no frame there.
        Some(PixelData::Fragments) => {
            return Err(InstanceError::Truncated { expected, found: 0 });
        }
    }
    Ok((meta, header.into_inner()))
}

/// The SOP Class and Instance UIDs of a file that was refused, where its
/// header can be read at all (for the STOW-RS Failed SOP Sequence).
pub fn identify(path: &Path) -> (Option<String>, Option<String>) {
    let id = identity(path);
    (id.sop_class_uid, id.sop_instance_uid)
}

/// [`identify`] of a file held in memory.
pub fn identify_bytes(bytes: &[u8]) -> (Option<String>, Option<String>) {
    let id = identity_from(Cursor::new(bytes), bytes.len() as u64);
    (id.sop_class_uid, id.sop_instance_uid)
}

/// What a file's header says it is, where it can be read at all.
#[derive(Debug, Clone, Default)]
pub struct Identity {
    pub sop_class_uid: Option<String>,
    pub sop_instance_uid: Option<String>,
    /// For the audit trail, which records it hashed only.
    pub patient_id: Option<String>,
}

/// The [`Identity`] of a file.
pub fn identity(path: &Path) -> Identity {
    match File::open(path).and_then(|f| f.metadata().map(|m| (f, m.len()))) {
        Ok((f, len)) => identity_from(f, len),
        Err(_) => Identity::default(),
    }
}

fn identity_from<R: Read + Seek>(mut source: R, len: u64) -> Identity {
    let header = (|| {
        skip_preamble(&mut source).ok()?;
        check_structure(&mut source, len).ok()?;
        OpenFileOptions::new()
            .read_until(tags::PIXEL_DATA)
            .from_reader(BufReader::new(source))
            .ok()
    })();
    match header {
        Some(h) => Identity {
            sop_class_uid: text(&h, tags::SOP_CLASS_UID).filter(|u| check_uid(u, "").is_ok()),
            sop_instance_uid: text(&h, tags::SOP_INSTANCE_UID).filter(|u| check_uid(u, "").is_ok()),
            patient_id: text(&h, tags::PATIENT_ID),
        },
        None => Identity::default(),
    }
}

/// Every declared length checked against the file (so no parser allocates
/// more than the file holds); the file is left where it was.
fn check_structure<R: Read + Seek>(
    file: &mut R,
    len: u64,
) -> Result<Option<PixelData>, InstanceError> {
    let io = |e: std::io::Error| InstanceError::Io(e.kind().to_string());
    let start = file.stream_position().map_err(io)?;
    let pixels = super::structure::check(
        BufReader::with_capacity(1 << 16, &mut *file),
        Some(len.saturating_sub(start)),
    )
    .map_err(|e| InstanceError::Malformed(e.0))?;
    file.seek(SeekFrom::Start(start)).map_err(io)?;
    Ok(pixels)
}

/// Part 10 files start with a 128-byte preamble and "DICM"; the reader
/// wants the bytes after the preamble.
fn skip_preamble<R: Read + Seek>(file: &mut R) -> Result<(), InstanceError> {
    let mut head = [0u8; 132];
    let n = read_up_to(file, &mut head).map_err(|e| InstanceError::Io(e.kind().to_string()))?;
    if n == 132 && &head[128..132] == b"DICM" {
        file.seek(SeekFrom::Start(128))
            .map_err(|e| InstanceError::Io(e.kind().to_string()))?;
        return Ok(());
    }
    if n >= 4 && &head[..4] == b"DICM" {
        file.seek(SeekFrom::Start(0))
            .map_err(|e| InstanceError::Io(e.kind().to_string()))?;
        return Ok(());
    }
    Err(InstanceError::NotDicom(
        "no \"DICM\" marker after the 128-byte preamble (a DICOM Part 10 file with file meta information is required)".into(),
    ))
}

fn read_up_to(r: &mut impl Read, buf: &mut [u8]) -> std::io::Result<usize> {
    let mut n = 0;
    while n < buf.len() {
        match r.read(&mut buf[n..])? {
            0 => break,
            k => n += k,
        }
    }
    Ok(n)
}

/// An error and its causes, one line.
fn chain(e: &dyn std::error::Error) -> String {
    let mut s = e.to_string();
    let mut src = e.source();
    while let Some(c) = src {
        s.push_str(": ");
        s.push_str(&c.to_string());
        src = c.source();
    }
    s
}

/// Encapsulated pixel data decodes to the frames the header declares.
fn check_decodes(obj: &DefaultDicomObject, image: &ImageMeta) -> Result<(), InstanceError> {
    // A decoder may panic on crafted data (dicom-rs' RLE decoder indexes
    // out of bounds on some segment tables): that is a refusal too.
    let decoded =
        std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| obj.decode_pixel_data()))
            .map_err(|_| {
                InstanceError::Undecodable("the pixel data decoder failed on this data".into())
            })?
            .map_err(|e| InstanceError::Undecodable(chain(&e)))?;
    let frames = decoded.number_of_frames() as usize;
    if frames != image.frames.len() {
        return Err(InstanceError::Undecodable(format!(
            "{frames} frames decoded, {} declared",
            image.frames.len()
        )));
    }
    Ok(())
}

// ---- reading values ---------------------------------------------------

fn elem(obj: &Obj, tag: Tag) -> Option<&dicom_object::mem::InMemElement> {
    // `get`, not `element_opt`: the latter builds an error (and, under
    // RUST_BACKTRACE, a backtrace) for every tag a file does not have.
    obj.get(tag)
}

fn text(obj: &Obj, tag: Tag) -> Option<String> {
    let v = elem(obj, tag)?.to_str().ok()?;
    let v = v.trim_matches(|c: char| c == '\0' || c.is_whitespace());
    (!v.is_empty()).then(|| v.to_owned())
}

fn required_text(obj: &Obj, tag: Tag, name: &'static str) -> Result<String, InstanceError> {
    text(obj, tag).ok_or(InstanceError::MissingTag(name))
}

fn floats(obj: &Obj, tag: Tag, name: &'static str) -> Result<Option<Vec<f64>>, InstanceError> {
    let Some(e) = elem(obj, tag) else {
        return Ok(None);
    };
    if e.header().len.0 == 0 {
        return Ok(None);
    }
    let v = e
        .to_multi_float64()
        .map_err(|err| InstanceError::InvalidTag {
            tag: name,
            message: err.to_string(),
        })?;
    if v.iter().any(|x| !x.is_finite()) {
        return Err(InstanceError::InvalidTag {
            tag: name,
            message: "not a finite number".into(),
        });
    }
    Ok(Some(v))
}

fn float(obj: &Obj, tag: Tag, name: &'static str) -> Result<Option<f64>, InstanceError> {
    Ok(floats(obj, tag, name)?.and_then(|v| v.first().copied()))
}

fn fixed<const N: usize>(
    obj: &Obj,
    tag: Tag,
    name: &'static str,
) -> Result<Option<[f64; N]>, InstanceError> {
    match floats(obj, tag, name)? {
        None => Ok(None),
        Some(v) => v
            .get(..N)
            .and_then(|s| <[f64; N]>::try_from(s).ok())
            .map(Some)
            .ok_or_else(|| InstanceError::InvalidTag {
                tag: name,
                message: format!("{} values, {N} expected", v.len()),
            }),
    }
}

fn uint(obj: &Obj, tag: Tag, name: &'static str) -> Result<Option<u32>, InstanceError> {
    let Some(e) = elem(obj, tag) else {
        return Ok(None);
    };
    if e.header().len.0 == 0 {
        return Ok(None);
    }
    e.to_int::<u32>()
        .map(Some)
        .map_err(|err| InstanceError::InvalidTag {
            tag: name,
            message: err.to_string(),
        })
}

fn required_uint(obj: &Obj, tag: Tag, name: &'static str) -> Result<u32, InstanceError> {
    uint(obj, tag, name)?.ok_or(InstanceError::MissingTag(name))
}

fn int(obj: &Obj, tag: Tag) -> Option<i64> {
    elem(obj, tag)?.to_int::<i64>().ok()
}

/// The first item of a sequence.
fn item(obj: &Obj, tag: Tag) -> Option<&Obj> {
    elem(obj, tag)?.items()?.first()
}

/// A value from a functional-group macro: the per-frame item first, then the
/// shared item, each holding `seq` with the value inside.
fn grouped<'a>(groups: &[Option<&'a Obj>], seq: Tag) -> Option<&'a Obj> {
    groups.iter().flatten().find_map(|g| item(g, seq))
}

/// The acquisition's temporal window, ms, where the object records it: its
/// Temporal Resolution, else the share of a rotation reconstructed (top
/// level, or in the CT Acquisition Details / CT Reconstruction macros of the
/// shared or first per-frame functional group).
fn temporal_window_ms(obj: &Obj) -> Result<Option<f64>, InstanceError> {
    let sane = |v: f64| v.is_finite() && v > 0.0;
    if let Some(ms) = float(
        obj,
        tags::TEMPORAL_RESOLUTION,
        "(0020,0110) Temporal Resolution",
    )?
    .filter(|&v| sane(v))
    {
        return Ok(Some(ms));
    }
    let groups = [
        item(obj, tags::SHARED_FUNCTIONAL_GROUPS_SEQUENCE),
        item(obj, tags::PER_FRAME_FUNCTIONAL_GROUPS_SEQUENCE),
    ];
    let acquisition = grouped(&groups, tags::CT_ACQUISITION_DETAILS_SEQUENCE).unwrap_or(obj);
    let reconstruction = grouped(&groups, tags::CT_RECONSTRUCTION_SEQUENCE).unwrap_or(obj);
    let revolution = float(
        acquisition,
        tags::REVOLUTION_TIME,
        "(0018,9305) Revolution Time",
    )?;
    let angle = float(
        reconstruction,
        tags::RECONSTRUCTION_ANGLE,
        "(0018,9319) Reconstruction Angle",
    )?;
    Ok(match (revolution, angle) {
        (Some(t), Some(a)) if sane(t) && sane(a) => Some(1e3 * t * a / 360.0),
        _ => None,
    })
}

// ---- the instance -----------------------------------------------------

/// SOP classes whose Image Plane module is mandatory: without geometry they
/// are broken, not merely unusable.
const PLANE_REQUIRED: [&str; 4] = [
    "1.2.840.10008.5.1.4.1.1.2",   // CT Image Storage
    "1.2.840.10008.5.1.4.1.1.2.1", // Enhanced CT Image Storage
    "1.2.840.10008.5.1.4.1.1.4",   // MR Image Storage
    "1.2.840.10008.5.1.4.1.1.4.1", // Enhanced MR Image Storage
];

fn describe(obj: &Obj, ts_uid: &str) -> Result<InstanceMeta, InstanceError> {
    let sop_class_uid = required_text(obj, tags::SOP_CLASS_UID, "(0008,0016) SOP Class UID")?;
    let sop_instance_uid =
        required_text(obj, tags::SOP_INSTANCE_UID, "(0008,0018) SOP Instance UID")?;
    for (uid, name) in [
        (&sop_class_uid, "(0008,0016) SOP Class UID"),
        (&sop_instance_uid, "(0008,0018) SOP Instance UID"),
    ] {
        check_uid(uid, name)?;
    }
    let study_uid = required_text(
        obj,
        tags::STUDY_INSTANCE_UID,
        "(0020,000D) Study Instance UID",
    )?;
    check_uid(&study_uid, "(0020,000D) Study Instance UID")?;
    let series_uid = required_text(
        obj,
        tags::SERIES_INSTANCE_UID,
        "(0020,000E) Series Instance UID",
    )?;
    check_uid(&series_uid, "(0020,000E) Series Instance UID")?;

    let has_pixels = elem(obj, tags::ROWS).is_some();
    let image = if has_pixels {
        Some(describe_image(obj, &sop_class_uid)?)
    } else {
        None
    };
    let image_type = text(obj, tags::IMAGE_TYPE)
        .map(|t| t.split('\\').map(|s| s.trim().to_owned()).collect())
        .unwrap_or_default();
    Ok(InstanceMeta {
        sop_instance_uid,
        sop_class_uid,
        study_uid,
        series_uid,
        patient_id: text(obj, tags::PATIENT_ID),
        transfer_syntax: ts_uid.to_owned(),
        modality: text(obj, tags::MODALITY),
        series_number: int(obj, tags::SERIES_NUMBER),
        instance_number: int(obj, tags::INSTANCE_NUMBER),
        series_description: text(obj, tags::SERIES_DESCRIPTION),
        frame_of_reference_uid: text(obj, tags::FRAME_OF_REFERENCE_UID),
        image_type,
        heart_rate_bpm: float(obj, tags::HEART_RATE, "(0018,1088) Heart Rate")?
            .filter(|&h| h > 0.0),
        rr_interval_ms: float(obj, tags::NOMINAL_INTERVAL, "(0018,1062) Nominal Interval")?
            .filter(|&r| r > 0.0),
        temporal_window_ms: temporal_window_ms(obj)?,
        image,
    })
}

/// UIDs are at most 64 characters of digits and dots (PS3.5 9.1); they
/// become parts of URLs, so anything else is refused.
fn check_uid(uid: &str, name: &'static str) -> Result<(), InstanceError> {
    let ok = uid.len() <= 64
        && uid.chars().all(|c| c.is_ascii_digit() || c == '.')
        && !uid.starts_with('.')
        && !uid.ends_with('.')
        && !uid.contains("..");
    if ok {
        Ok(())
    } else {
        Err(InstanceError::InvalidTag {
            tag: name,
            message: "not a valid UID (up to 64 digits and dots)".into(),
        })
    }
}

fn describe_image(obj: &Obj, sop_class: &str) -> Result<ImageMeta, InstanceError> {
    let rows = required_uint(obj, tags::ROWS, "(0028,0010) Rows")?;
    let columns = required_uint(obj, tags::COLUMNS, "(0028,0011) Columns")?;
    for (v, name) in [(rows, "(0028,0010) Rows"), (columns, "(0028,0011) Columns")] {
        if v == 0 || v > MAX_SIDE {
            return Err(InstanceError::InvalidTag {
                tag: name,
                message: format!("{v} is outside 1..={MAX_SIDE}"),
            });
        }
    }
    let bits_allocated = required_uint(obj, tags::BITS_ALLOCATED, "(0028,0100) Bits Allocated")?;
    if !matches!(bits_allocated, 1 | 8 | 16 | 32 | 64) {
        return Err(InstanceError::InvalidTag {
            tag: "(0028,0100) Bits Allocated",
            message: format!("{bits_allocated} is not 1, 8, 16, 32 or 64"),
        });
    }
    let bits_stored =
        uint(obj, tags::BITS_STORED, "(0028,0101) Bits Stored")?.unwrap_or(bits_allocated);
    let pixel_representation = required_uint(
        obj,
        tags::PIXEL_REPRESENTATION,
        "(0028,0103) Pixel Representation",
    )?;
    let samples_per_pixel = uint(
        obj,
        tags::SAMPLES_PER_PIXEL,
        "(0028,0002) Samples per Pixel",
    )?
    .unwrap_or(1);
    if !(1..=4).contains(&samples_per_pixel) {
        return Err(InstanceError::InvalidTag {
            tag: "(0028,0002) Samples per Pixel",
            message: format!("{samples_per_pixel}"),
        });
    }
    let photometric_interpretation =
        text(obj, tags::PHOTOMETRIC_INTERPRETATION).unwrap_or_else(|| "MONOCHROME2".into());
    let frames = uint(obj, tags::NUMBER_OF_FRAMES, "(0028,0008) Number of Frames")?.unwrap_or(1);
    if frames == 0 || frames > MAX_FRAMES {
        return Err(InstanceError::InvalidTag {
            tag: "(0028,0008) Number of Frames",
            message: format!("{frames} is outside 1..={MAX_FRAMES}"),
        });
    }
    let frames = describe_frames(obj, frames as usize)?;
    if PLANE_REQUIRED.contains(&sop_class) {
        let f = &frames[0];
        if f.position_mm.is_none() {
            return Err(InstanceError::MissingTag(
                "(0020,0032) Image Position (Patient)",
            ));
        }
        if f.orientation.is_none() {
            return Err(InstanceError::MissingTag(
                "(0020,0037) Image Orientation (Patient)",
            ));
        }
        if f.pixel_spacing_mm.is_none() {
            return Err(InstanceError::MissingTag("(0028,0030) Pixel Spacing"));
        }
    }
    for f in &frames {
        if let Some(s) = f.pixel_spacing_mm
            && s.iter().any(|&v| v <= 0.0)
        {
            return Err(InstanceError::InvalidTag {
                tag: "(0028,0030) Pixel Spacing",
                message: "spacing must be positive".into(),
            });
        }
        if let Some(o) = f.orientation {
            let (r, c) = ([o[0], o[1], o[2]], [o[3], o[4], o[5]]);
            let norm = |v: [f64; 3]| (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
            let dot = r[0] * c[0] + r[1] * c[1] + r[2] * c[2];
            if (norm(r) - 1.0).abs() > 1e-3 || (norm(c) - 1.0).abs() > 1e-3 || dot.abs() > 1e-3 {
                return Err(InstanceError::InvalidTag {
                    tag: "(0020,0037) Image Orientation (Patient)",
                    message: "row and column directions must be orthonormal".into(),
                });
            }
        }
    }
    Ok(ImageMeta {
        rows,
        columns,
        bits_allocated: bits_allocated as u16,
        bits_stored: bits_stored as u16,
        pixel_representation: pixel_representation as u16,
        samples_per_pixel: samples_per_pixel as u16,
        photometric_interpretation,
        frames,
    })
}

/// Per-frame values: from the functional groups of an enhanced object
/// (per-frame item over shared item), else from the top-level tags.
fn describe_frames(obj: &Obj, n: usize) -> Result<Vec<FrameMeta>, InstanceError> {
    let shared = item(obj, tags::SHARED_FUNCTIONAL_GROUPS_SEQUENCE);
    let per_frame = elem(obj, tags::PER_FRAME_FUNCTIONAL_GROUPS_SEQUENCE).and_then(|e| e.items());
    if let Some(items) = per_frame
        && items.len() != n
    {
        return Err(InstanceError::InvalidTag {
            tag: "(5200,9230) Per-frame Functional Groups Sequence",
            message: format!("{} items for {n} frames", items.len()),
        });
    }
    let top = frame_from(obj, obj, obj, obj, obj)?;
    (0..n)
        .map(|k| {
            let own = per_frame.and_then(|items| items.get(k));
            if own.is_none() && shared.is_none() {
                // A classic image: frames beyond the first have no geometry of their own.
                return Ok(if k == 0 {
                    top.clone()
                } else {
                    FrameMeta {
                        position_mm: None,
                        ..top.clone()
                    }
                });
            }
            let groups = [own, shared];
            let f = frame_from(
                grouped(&groups, tags::PLANE_POSITION_SEQUENCE).unwrap_or(obj),
                grouped(&groups, tags::PLANE_ORIENTATION_SEQUENCE).unwrap_or(obj),
                grouped(&groups, tags::PIXEL_MEASURES_SEQUENCE).unwrap_or(obj),
                grouped(&groups, tags::PIXEL_VALUE_TRANSFORMATION_SEQUENCE).unwrap_or(obj),
                grouped(&groups, tags::CARDIAC_SYNCHRONIZATION_SEQUENCE).unwrap_or(obj),
            )?;
            Ok(FrameMeta {
                cardiac_phase_percent: f.cardiac_phase_percent.or(top.cardiac_phase_percent),
                trigger_time_ms: f.trigger_time_ms.or(top.trigger_time_ms),
                ..f
            })
        })
        .collect()
}

fn frame_from(
    position: &Obj,
    orientation: &Obj,
    measures: &Obj,
    values: &Obj,
    cardiac: &Obj,
) -> Result<FrameMeta, InstanceError> {
    let trigger = match float(cardiac, tags::TRIGGER_TIME, "(0018,1060) Trigger Time")? {
        Some(t) => Some(t),
        None => float(
            cardiac,
            tags::NOMINAL_CARDIAC_TRIGGER_DELAY_TIME,
            "(0020,9153) Nominal Cardiac Trigger Delay Time",
        )?,
    };
    let slope = float(values, tags::RESCALE_SLOPE, "(0028,1053) Rescale Slope")?.unwrap_or(1.0);
    if slope == 0.0 {
        return Err(InstanceError::InvalidTag {
            tag: "(0028,1053) Rescale Slope",
            message: "slope 0 maps every pixel to one value".into(),
        });
    }
    Ok(FrameMeta {
        position_mm: fixed::<3>(
            position,
            tags::IMAGE_POSITION_PATIENT,
            "(0020,0032) Image Position (Patient)",
        )?,
        orientation: fixed::<6>(
            orientation,
            tags::IMAGE_ORIENTATION_PATIENT,
            "(0020,0037) Image Orientation (Patient)",
        )?,
        pixel_spacing_mm: fixed::<2>(measures, tags::PIXEL_SPACING, "(0028,0030) Pixel Spacing")?,
        slice_thickness_mm: float(
            measures,
            tags::SLICE_THICKNESS,
            "(0018,0050) Slice Thickness",
        )?,
        rescale_slope: slope,
        rescale_intercept: float(
            values,
            tags::RESCALE_INTERCEPT,
            "(0028,1052) Rescale Intercept",
        )?
        .unwrap_or(0.0),
        cardiac_phase_percent: float(
            cardiac,
            tags::NOMINAL_PERCENTAGE_OF_CARDIAC_PHASE,
            "(0020,9241) Nominal Percentage of Cardiac Phase",
        )?,
        trigger_time_ms: trigger,
    })
}
