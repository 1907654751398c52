//! The PDF report as a DICOM Encapsulated PDF (1.2.840.10008.5.1.4.1.1.104.1)
//! in the source study: Encapsulated Document Series (modality DOC), SC
//! Equipment, Encapsulated Document.

use dicom_core::{DataElement, PrimitiveValue, VR};
use dicom_dictionary_std::{tags, uids};
use dicom_object::InMemDicomObject;

use super::dicom::{self, Header, ReportDicomError, ReportObject, SourceStudy, el, seq};

pub const SERIES_NUMBER: i32 = 9902;
pub const TITLE: &str = "ctaflow aortic flow report";

pub fn build(
    analysis_id: &str,
    finished_ms: i64,
    pdf: &[u8],
    source: &SourceStudy,
) -> InMemDicomObject {
    let (series_uid, instance_uid) = dicom::report_uids(analysis_id, ReportObject::Pdf);
    let mut obj = dicom::header(
        source,
        &Header {
            sop_class_uid: uids::ENCAPSULATED_PDF_STORAGE,
            series_uid: &series_uid,
            instance_uid: &instance_uid,
            modality: "DOC",
            series_number: SERIES_NUMBER,
            series_description: "ctaflow aortic flow report (PDF)",
            finished_ms,
        },
    );
    // OB values have even length: pad with one NUL, and say how long the
    // document really is.
    let mut bytes = pdf.to_vec();
    if bytes.len() % 2 == 1 {
        bytes.push(0);
    }
    for e in [
        // Workstation: the document was made here, not scanned.
        el(tags::CONVERSION_TYPE, VR::CS, "WSD"),
        // The PDF names no patient (the DICOM header does).
        el(tags::BURNED_IN_ANNOTATION, VR::CS, "NO"),
        el(tags::DOCUMENT_TITLE, VR::ST, TITLE),
        seq(tags::CONCEPT_NAME_CODE_SEQUENCE, vec![]),
        el(tags::ACQUISITION_DATE_TIME, VR::DT, PrimitiveValue::Empty),
        el(
            tags::MIME_TYPE_OF_ENCAPSULATED_DOCUMENT,
            VR::LO,
            "application/pdf",
        ),
        el(
            tags::ENCAPSULATED_DOCUMENT_LENGTH,
            VR::UL,
            PrimitiveValue::from(pdf.len() as u32),
        ),
        DataElement::new(
            tags::ENCAPSULATED_DOCUMENT,
            VR::OB,
            PrimitiveValue::from(bytes),
        ),
    ] {
        obj.put(e);
    }
    obj
}

pub fn encode(
    analysis_id: &str,
    finished_ms: i64,
    pdf: &[u8],
    source: &SourceStudy,
) -> Result<Vec<u8>, ReportDicomError> {
    dicom::part10(build(analysis_id, finished_ms, pdf, source))
}
