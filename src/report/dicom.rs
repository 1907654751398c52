//! What the SR and the Encapsulated PDF share as DICOM objects: the stable
//! UIDs of a report, the patient and study attributes copied from the
//! source study, the series and equipment modules, and Part 10 encoding.
//! Built with dicom-object's in-memory objects; no HTTP, no SQL.

use std::path::Path;

use dicom_core::value::DataSetSequence;
use dicom_core::{DataElement, PrimitiveValue, Tag, VR};
use dicom_dictionary_std::{tags, uids};
use dicom_object::{FileMetaTableBuilder, InMemDicomObject, OpenFileOptions};
use sha2::{Digest, Sha256};

#[derive(Debug, thiserror::Error)]
pub enum ReportDicomError {
    #[error("cannot read the source instance's header: {0}")]
    Source(String),
    #[error("cannot encode the report object: {0}")]
    Encode(String),
}

/// The object of one report: the SR or the Encapsulated PDF.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ReportObject {
    Sr,
    Pdf,
}

impl ReportObject {
    fn role(self) -> &'static str {
        match self {
            Self::Sr => "sr",
            Self::Pdf => "pdf",
        }
    }
}

/// A UID under 2.25 (PS3.5 B.2) from a UUID derived from `name`: the first
/// 128 bits of SHA-256, marked as a version 8 (custom) UUID. The same
/// analysis always gets the same report UIDs, so a report served or sent
/// twice is the same instance, and a resend is a duplicate, not a copy.
pub fn stable_uid(name: &str) -> String {
    let digest = Sha256::digest(name.as_bytes());
    let mut b = [0u8; 16];
    b.copy_from_slice(&digest[..16]);
    b[6] = (b[6] & 0x0f) | 0x80; // version 8
    b[8] = (b[8] & 0x3f) | 0x80; // RFC 9562 variant
    format!("2.25.{}", u128::from_be_bytes(b))
}

/// The series and instance UIDs of one report object of an analysis.
pub fn report_uids(analysis_id: &str, object: ReportObject) -> (String, String) {
    let base = format!("ctaflow-report:{analysis_id}:{}", object.role());
    (
        stable_uid(&format!("{base}:series")),
        stable_uid(&format!("{base}:instance")),
    )
}

/// One referenced series of the source study.
#[derive(Debug, Clone, PartialEq)]
pub struct SeriesRef {
    pub series_uid: String,
    /// (SOP Class UID, SOP Instance UID) of each instance used.
    pub instances: Vec<(String, String)>,
}

/// The source study as the report objects need it.
#[derive(Debug, Clone)]
pub struct SourceStudy {
    pub study_uid: String,
    /// Patient and study attributes copied from one stored instance.
    pub attributes: InMemDicomObject,
    pub series: Vec<SeriesRef>,
}

/// Patient and General Study attributes copied from the source; the
/// type 2 ones are written empty when the source lacks them.
const COPIED: [(Tag, VR, bool); 12] = [
    (tags::PATIENT_NAME, VR::PN, true),
    (tags::PATIENT_ID, VR::LO, true),
    (tags::ISSUER_OF_PATIENT_ID, VR::LO, false),
    (tags::PATIENT_BIRTH_DATE, VR::DA, true),
    (tags::PATIENT_SEX, VR::CS, true),
    (tags::STUDY_INSTANCE_UID, VR::UI, true),
    (tags::STUDY_DATE, VR::DA, true),
    (tags::STUDY_TIME, VR::TM, true),
    (tags::REFERRING_PHYSICIAN_NAME, VR::PN, true),
    (tags::STUDY_ID, VR::SH, true),
    (tags::ACCESSION_NUMBER, VR::SH, true),
    (tags::STUDY_DESCRIPTION, VR::LO, false),
];

impl SourceStudy {
    /// Reads the patient and study attributes from the header of one stored
    /// instance of the study (pixel data not read).
    pub fn read(
        study_uid: &str,
        header_of: &Path,
        series: Vec<SeriesRef>,
    ) -> Result<Self, ReportDicomError> {
        let obj = OpenFileOptions::new()
            .read_until(tags::PIXEL_DATA)
            .open_file(header_of)
            .map_err(|e| ReportDicomError::Source(e.to_string()))?;
        let mut attributes = InMemDicomObject::new_empty();
        for (tag, vr, type2) in COPIED {
            match obj.get(tag) {
                Some(e) => {
                    let text = e.to_str().map(|s| s.into_owned()).unwrap_or_default();
                    attributes.put(DataElement::new(tag, vr, text.trim_end().to_owned()));
                }
                None if type2 => {
                    attributes.put(DataElement::new(tag, vr, PrimitiveValue::Empty));
                }
                None => {}
            }
        }
        attributes.put(el(tags::STUDY_INSTANCE_UID, VR::UI, study_uid));
        Ok(Self {
            study_uid: study_uid.to_owned(),
            attributes,
            series,
        })
    }
}

pub fn el(tag: Tag, vr: VR, value: impl Into<PrimitiveValue>) -> DataElement<InMemDicomObject> {
    DataElement::new(tag, vr, value.into())
}

pub fn seq(tag: Tag, items: Vec<InMemDicomObject>) -> DataElement<InMemDicomObject> {
    DataElement::new(tag, VR::SQ, DataSetSequence::from(items))
}

/// A coded entry (Code Sequence Macro).
pub fn code(value: &str, scheme: &str, meaning: &str) -> InMemDicomObject {
    InMemDicomObject::from_element_iter([
        el(tags::CODE_VALUE, VR::SH, value),
        el(tags::CODING_SCHEME_DESIGNATOR, VR::SH, scheme),
        el(tags::CODE_MEANING, VR::LO, meaning),
    ])
}

/// DICOM DA and TM of a unix time in milliseconds (UTC).
pub fn date_time(ms: i64) -> (String, String) {
    let t = time::OffsetDateTime::from_unix_timestamp_nanos(i128::from(ms) * 1_000_000)
        .unwrap_or(time::OffsetDateTime::UNIX_EPOCH);
    (
        format!("{:04}{:02}{:02}", t.year(), u8::from(t.month()), t.day()),
        format!("{:02}{:02}{:02}", t.hour(), t.minute(), t.second()),
    )
}

/// What every report object carries: SOP Common, Patient, General Study
/// (copied), its own series, General Equipment.
pub struct Header<'a> {
    pub sop_class_uid: &'a str,
    pub series_uid: &'a str,
    pub instance_uid: &'a str,
    pub modality: &'a str,
    pub series_number: i32,
    pub series_description: &'a str,
    /// When the analysis finished (unix ms): content and series date/time.
    pub finished_ms: i64,
}

pub const MANUFACTURER: &str = "ctaflow";

pub fn header(source: &SourceStudy, h: &Header) -> InMemDicomObject {
    let (date, time) = date_time(h.finished_ms);
    let mut obj = source.attributes.clone();
    for e in [
        el(tags::SPECIFIC_CHARACTER_SET, VR::CS, "ISO_IR 192"),
        el(tags::SOP_CLASS_UID, VR::UI, h.sop_class_uid),
        el(tags::SOP_INSTANCE_UID, VR::UI, h.instance_uid),
        el(tags::INSTANCE_CREATION_DATE, VR::DA, date.as_str()),
        el(tags::INSTANCE_CREATION_TIME, VR::TM, time.as_str()),
        el(tags::TIMEZONE_OFFSET_FROM_UTC, VR::SH, "+0000"),
        el(tags::MODALITY, VR::CS, h.modality),
        el(tags::SERIES_INSTANCE_UID, VR::UI, h.series_uid),
        el(tags::SERIES_NUMBER, VR::IS, h.series_number.to_string()),
        el(tags::SERIES_DATE, VR::DA, date.as_str()),
        el(tags::SERIES_TIME, VR::TM, time.as_str()),
        el(tags::SERIES_DESCRIPTION, VR::LO, h.series_description),
        el(tags::INSTANCE_NUMBER, VR::IS, "1"),
        el(tags::CONTENT_DATE, VR::DA, date.as_str()),
        el(tags::CONTENT_TIME, VR::TM, time.as_str()),
        el(tags::MANUFACTURER, VR::LO, MANUFACTURER),
        el(tags::MANUFACTURER_MODEL_NAME, VR::LO, "ctaflow"),
        el(tags::SOFTWARE_VERSIONS, VR::LO, env!("CARGO_PKG_VERSION")),
    ] {
        obj.put(e);
    }
    obj
}

/// The Hierarchical SOP Instance Reference of the source series.
pub fn evidence(source: &SourceStudy) -> InMemDicomObject {
    let series = source
        .series
        .iter()
        .map(|s| {
            let refs = s
                .instances
                .iter()
                .map(|(class, instance)| {
                    InMemDicomObject::from_element_iter([
                        el(tags::REFERENCED_SOP_CLASS_UID, VR::UI, class.as_str()),
                        el(tags::REFERENCED_SOP_INSTANCE_UID, VR::UI, instance.as_str()),
                    ])
                })
                .collect();
            InMemDicomObject::from_element_iter([
                el(tags::SERIES_INSTANCE_UID, VR::UI, s.series_uid.as_str()),
                seq(tags::REFERENCED_SOP_SEQUENCE, refs),
            ])
        })
        .collect();
    InMemDicomObject::from_element_iter([
        el(tags::STUDY_INSTANCE_UID, VR::UI, source.study_uid.as_str()),
        seq(tags::REFERENCED_SERIES_SEQUENCE, series),
    ])
}

/// Part 10 bytes (explicit VR little endian).
pub fn part10(obj: InMemDicomObject) -> Result<Vec<u8>, ReportDicomError> {
    let file = obj
        .with_meta(
            FileMetaTableBuilder::new()
                .transfer_syntax(uids::EXPLICIT_VR_LITTLE_ENDIAN)
                .implementation_class_uid(IMPLEMENTATION_CLASS_UID)
                .implementation_version_name(IMPLEMENTATION_VERSION),
        )
        .map_err(|e| ReportDicomError::Encode(e.to_string()))?;
    let mut out = Vec::new();
    file.write_all(&mut out)
        .map_err(|e| ReportDicomError::Encode(e.to_string()))?;
    Ok(out)
}

/// This implementation's class UID (stable, from its name).
pub const IMPLEMENTATION_CLASS_UID: &str = "2.25.216056333942831108890699216785592401404";
const IMPLEMENTATION_VERSION: &str = "CTAFLOW_01";

/// DS text of at most 16 characters, as many significant digits as fit.
pub fn ds(v: f64) -> String {
    for decimals in (0..=10).rev() {
        let s = format!("{v:.decimals$}");
        if s.len() <= 16 {
            return s;
        }
    }
    format!("{v:.6E}")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn stable_uids_are_valid_2_25_uids_and_differ_by_role() {
        let (s1, i1) = report_uids("0193-abc", ReportObject::Sr);
        let (s2, i2) = report_uids("0193-abc", ReportObject::Pdf);
        assert_eq!(
            report_uids("0193-abc", ReportObject::Sr),
            (s1.clone(), i1.clone())
        );
        let all = [&s1, &i1, &s2, &i2];
        for (k, u) in all.iter().enumerate() {
            assert!(u.starts_with("2.25.") && u.len() <= 64, "{u}");
            let n = &u[5..];
            assert!(n.bytes().all(|b| b.is_ascii_digit()) && !n.starts_with('0'));
            assert!(all[k + 1..].iter().all(|o| o != u));
        }
        // The implementation UID is itself a name-derived 2.25 UID.
        assert_eq!(
            stable_uid("ctaflow-implementation"),
            IMPLEMENTATION_CLASS_UID
        );
    }

    #[test]
    fn ds_fits_sixteen_characters() {
        for v in [0.0, 1.5, -123.456789012345, 98765432.123456, 1.0e20, 3.2e-9] {
            let s = ds(v);
            assert!(s.len() <= 16, "{s}");
            let back: f64 = s.parse().unwrap();
            assert!((back - v).abs() <= 1e-6 * v.abs().max(1e-3), "{v} -> {s}");
        }
    }
}
