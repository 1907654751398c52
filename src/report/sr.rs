//! The analysis as a DICOM Comprehensive SR (1.2.840.10008.5.1.4.1.1.88.33):
//! a measurement report in the spirit of TID 1500 (its structure and codes,
//! without claiming conformance to the template): the device observer, the
//! procedure, an image library of the source instances, then one
//! measurement group per method with its numbers as NUM items in UCUM
//! units, each qualified as measured, from a prior or not identified; and
//! the verdict with its headline.

use dicom_core::VR;
use dicom_dictionary_std::{tags, uids};
use dicom_object::InMemDicomObject;

use super::dicom::{
    self, Header, IMPLEMENTATION_CLASS_UID, ReportDicomError, ReportObject, SourceStudy, code, el,
    seq,
};
use super::findings::{Findings, Measurement, Method, Quantity, Source};

/// The private coding scheme of the concepts no standard names.
pub const SCHEME: &str = "99CTAFLOW";

pub const SERIES_NUMBER: i32 = 9901;

#[derive(Debug, Clone, Copy)]
enum Rel {
    Contains,
    HasConceptMod,
    HasObsContext,
}

impl Rel {
    fn as_str(self) -> &'static str {
        match self {
            Self::Contains => "CONTAINS",
            Self::HasConceptMod => "HAS CONCEPT MOD",
            Self::HasObsContext => "HAS OBS CONTEXT",
        }
    }
}

type Concept = (&'static str, &'static str, &'static str);

const REPORT: Concept = ("126000", "DCM", "Imaging Measurement Report");
const OBSERVER_TYPE: Concept = ("121005", "DCM", "Observer Type");
const DEVICE: Concept = ("121007", "DCM", "Device");
const DEVICE_UID: Concept = ("121012", "DCM", "Device Observer UID");
const DEVICE_NAME: Concept = ("121013", "DCM", "Device Observer Name");
const PROCEDURE_REPORTED: Concept = ("121058", "DCM", "Procedure reported");
const PROCEDURE: Concept = (
    "CTA-4D-FLOW",
    SCHEME,
    "ECG-gated 4D CT angiography aortic flow analysis",
);
const IMAGE_LIBRARY: Concept = ("111028", "DCM", "Image Library");
const IMAGE_LIBRARY_GROUP: Concept = ("126200", "DCM", "Image Library Group");
const IMAGING_MEASUREMENTS: Concept = ("126010", "DCM", "Imaging Measurements");
const MEASUREMENT_GROUP: Concept = ("125007", "DCM", "Measurement Group");
const TRACKING_ID: Concept = ("112039", "DCM", "Tracking Identifier");
const TRACKING_UID: Concept = ("112040", "DCM", "Tracking Unique Identifier");
const MEASUREMENT_METHOD: Concept = ("370129005", "SCT", "Measurement Method");
const FINDING_SITE: Concept = ("363698007", "SCT", "Finding Site");
const DESCENDING_AORTA: Concept = ("32672002", "SCT", "Descending thoracic aorta");
const IDENTIFIED: Concept = (
    "PWV-IDENTIFIED",
    SCHEME,
    "Wave speed identified by the data",
);
const YES: Concept = ("373066001", "SCT", "Yes");
const NO: Concept = ("373067005", "SCT", "No");
const VALUE_SOURCE: Concept = ("VALUE-SOURCE", SCHEME, "Value source");
const COMMENT: Concept = ("121106", "DCM", "Comment");
const VERDICT: Concept = ("VERDICT", SCHEME, "Verdict");
const HEADLINE: Concept = ("HEADLINE", SCHEME, "Headline");
const REASON: Concept = ("VERDICT-REASON", SCHEME, "Reason for the verdict");
const WARNING: Concept = ("WARNING", SCHEME, "Warning");
const HEART_RATE: Concept = ("8867-4", "LN", "Heart rate");
const SEGMENT_LENGTH: Concept = ("SEGMENT-LENGTH", SCHEME, "Analysed segment length");

fn concept(c: Concept) -> InMemDicomObject {
    code(c.0, c.1, c.2)
}

fn method_concept(m: Method) -> Concept {
    match m {
        Method::Paper => (
            "BLOCK-RICCATI",
            SCHEME,
            "Block method (Riccati consistency)",
        ),
        Method::Robust => (
            "ROBUST-WAVE-FIT",
            SCHEME,
            "Robust method (two-wave fit, momentum balance)",
        ),
    }
}

fn source_concept(s: Source) -> Concept {
    match s {
        Source::Measured => ("MEASURED", SCHEME, "Measured"),
        Source::Prior => ("PRIOR", SCHEME, "From prior"),
        Source::NotIdentified => ("NOT-IDENTIFIED", SCHEME, "Not identified by the data"),
        Source::PulsatileMeasured => (
            "PULSATILE-MEAS",
            SCHEME,
            "Pulsatile part measured, mean from prior",
        ),
    }
}

pub fn quantity_concept(q: Quantity) -> Concept {
    match q {
        Quantity::PulseWaveVelocity => ("PWV", SCHEME, "Pulse wave velocity"),
        Quantity::Alpha => ("ALPHA", SCHEME, "Wall stiffness alpha"),
        Quantity::StrokeVolume => ("STROKE-VOLUME", SCHEME, "Stroke volume"),
        Quantity::CardiacOutput => ("CARDIAC-OUTPUT", SCHEME, "Cardiac output"),
        Quantity::MeanFlow => ("MEAN-FLOW", SCHEME, "Mean flow"),
        Quantity::PeakFlow => ("PEAK-FLOW", SCHEME, "Peak flow"),
    }
}

/// Code values are SH (at most 16 characters).
fn verdict_concept(code: &str, label: &str) -> InMemDicomObject {
    let value = match code {
        "measured" => "MEASURED".to_owned(),
        "bounded_by_priors" => "PRIOR-BOUNDED".to_owned(),
        "not_measurable" => "NOT-MEASURABLE".to_owned(),
        other => other
            .to_ascii_uppercase()
            .replace('_', "-")
            .chars()
            .filter(|c| c.is_ascii_graphic())
            .take(16)
            .collect(),
    };
    dicom::code(&value, SCHEME, label)
}

/// A content item: relationship, value type, concept name, then its value.
fn item(rel: Rel, value_type: &str, name: Concept) -> InMemDicomObject {
    InMemDicomObject::from_element_iter([
        el(tags::RELATIONSHIP_TYPE, VR::CS, rel.as_str()),
        el(tags::VALUE_TYPE, VR::CS, value_type),
        seq(tags::CONCEPT_NAME_CODE_SEQUENCE, vec![concept(name)]),
    ])
}

fn container(rel: Rel, name: Concept, children: Vec<InMemDicomObject>) -> InMemDicomObject {
    let mut c = item(rel, "CONTAINER", name);
    c.put(el(tags::CONTINUITY_OF_CONTENT, VR::CS, "SEPARATE"));
    c.put(seq(tags::CONTENT_SEQUENCE, children));
    c
}

fn text(rel: Rel, name: Concept, value: &str) -> InMemDicomObject {
    let mut c = item(rel, "TEXT", name);
    c.put(el(tags::TEXT_VALUE, VR::UT, value));
    c
}

fn coded(rel: Rel, name: Concept, value: InMemDicomObject) -> InMemDicomObject {
    let mut c = item(rel, "CODE", name);
    c.put(seq(tags::CONCEPT_CODE_SEQUENCE, vec![value]));
    c
}

fn uidref(rel: Rel, name: Concept, uid: &str) -> InMemDicomObject {
    let mut c = item(rel, "UIDREF", name);
    c.put(el(tags::UID, VR::UI, uid));
    c
}

/// A NUM item: the value as DS (and exactly, as FD) with its UCUM unit.
fn num(name: Concept, value: f64, ucum: &str, meaning: &str) -> InMemDicomObject {
    let mut c = item(Rel::Contains, "NUM", name);
    let measured = InMemDicomObject::from_element_iter([
        seq(
            tags::MEASUREMENT_UNITS_CODE_SEQUENCE,
            vec![code(ucum, "UCUM", meaning)],
        ),
        el(tags::NUMERIC_VALUE, VR::DS, dicom::ds(value)),
        el(tags::FLOATING_POINT_VALUE, VR::FD, value),
    ]);
    c.put(seq(tags::MEASURED_VALUE_SEQUENCE, vec![measured]));
    c
}

fn measurement(m: &Measurement) -> InMemDicomObject {
    let unit = m.quantity.unit();
    let mut n = num(
        quantity_concept(m.quantity),
        m.value,
        unit.ucum,
        unit.meaning,
    );
    n.put(seq(
        tags::CONTENT_SEQUENCE,
        vec![coded(
            Rel::HasConceptMod,
            VALUE_SOURCE,
            concept(source_concept(m.source)),
        )],
    ));
    n
}

fn image_library(source: &SourceStudy) -> InMemDicomObject {
    let images = source
        .series
        .iter()
        .flat_map(|s| s.instances.iter())
        .map(|(class, instance)| {
            InMemDicomObject::from_element_iter([
                el(tags::RELATIONSHIP_TYPE, VR::CS, "CONTAINS"),
                el(tags::VALUE_TYPE, VR::CS, "IMAGE"),
                seq(
                    tags::REFERENCED_SOP_SEQUENCE,
                    vec![InMemDicomObject::from_element_iter([
                        el(tags::REFERENCED_SOP_CLASS_UID, VR::UI, class.as_str()),
                        el(tags::REFERENCED_SOP_INSTANCE_UID, VR::UI, instance.as_str()),
                    ])],
                ),
            ])
        })
        .collect();
    container(
        Rel::Contains,
        IMAGE_LIBRARY,
        vec![container(Rel::Contains, IMAGE_LIBRARY_GROUP, images)],
    )
}

fn group_head(tracking: &str, tracking_uid: &str) -> Vec<InMemDicomObject> {
    vec![
        text(Rel::HasObsContext, TRACKING_ID, tracking),
        uidref(Rel::HasObsContext, TRACKING_UID, tracking_uid),
        coded(Rel::HasConceptMod, FINDING_SITE, concept(DESCENDING_AORTA)),
    ]
}

fn method_group(analysis_id: &str, f: &super::findings::MethodFindings) -> InMemDicomObject {
    let role = match f.method {
        Method::Paper => "block",
        Method::Robust => "robust",
    };
    let mut children = group_head(
        f.method.label(),
        &dicom::stable_uid(&format!("ctaflow-report:{analysis_id}:group:{role}")),
    );
    children.push(coded(
        Rel::HasConceptMod,
        MEASUREMENT_METHOD,
        concept(method_concept(f.method)),
    ));
    children.push(coded(
        Rel::Contains,
        IDENTIFIED,
        concept(if f.identified { YES } else { NO }),
    ));
    children.extend(f.measurements.iter().map(measurement));
    if let Some(note) = &f.note {
        children.push(text(Rel::Contains, COMMENT, note));
    }
    container(Rel::Contains, MEASUREMENT_GROUP, children)
}

fn parameters_group(analysis_id: &str, f: &Findings) -> InMemDicomObject {
    let mut children = group_head(
        "Analysis parameters",
        &dicom::stable_uid(&format!("ctaflow-report:{analysis_id}:group:parameters")),
    );
    children.push(num(
        HEART_RATE,
        f.heart_rate_bpm,
        "{H.B.}/min",
        "heart beats per minute",
    ));
    children.push(num(SEGMENT_LENGTH, f.segment.length_cm, "cm", "centimeter"));
    container(Rel::Contains, MEASUREMENT_GROUP, children)
}

/// The coding schemes used beside DICOM's own.
fn coding_schemes() -> Vec<InMemDicomObject> {
    vec![InMemDicomObject::from_element_iter([
        el(tags::CODING_SCHEME_DESIGNATOR, VR::SH, SCHEME),
        el(tags::CODING_SCHEME_NAME, VR::ST, "ctaflow concepts"),
        el(
            tags::CODING_SCHEME_RESPONSIBLE_ORGANIZATION,
            VR::ST,
            "ctaflow",
        ),
    ])]
}

/// The SR dataset of an analysis that finished at `finished_ms`.
pub fn build(
    analysis_id: &str,
    finished_ms: i64,
    findings: &Findings,
    source: &SourceStudy,
) -> InMemDicomObject {
    let (series_uid, instance_uid) = dicom::report_uids(analysis_id, ReportObject::Sr);
    let mut obj = dicom::header(
        source,
        &Header {
            sop_class_uid: uids::COMPREHENSIVE_SR_STORAGE,
            series_uid: &series_uid,
            instance_uid: &instance_uid,
            modality: "SR",
            series_number: SERIES_NUMBER,
            series_description: "ctaflow aortic flow report",
            finished_ms,
        },
    );
    let mut content = vec![
        coded(Rel::HasObsContext, OBSERVER_TYPE, concept(DEVICE)),
        uidref(Rel::HasObsContext, DEVICE_UID, IMPLEMENTATION_CLASS_UID),
        text(Rel::HasObsContext, DEVICE_NAME, "ctaflow"),
        coded(Rel::HasConceptMod, PROCEDURE_REPORTED, concept(PROCEDURE)),
        coded(
            Rel::Contains,
            VERDICT,
            verdict_concept(&findings.verdict.code, findings.verdict.label()),
        ),
        text(Rel::Contains, HEADLINE, &findings.verdict.headline),
    ];
    content.extend(
        findings
            .verdict
            .reasons
            .iter()
            .map(|r| text(Rel::Contains, REASON, r)),
    );
    content.push(image_library(source));
    let mut groups: Vec<InMemDicomObject> = findings
        .methods
        .iter()
        .map(|m| method_group(analysis_id, m))
        .collect();
    groups.push(parameters_group(analysis_id, findings));
    content.push(container(Rel::Contains, IMAGING_MEASUREMENTS, groups));
    content.extend(
        findings
            .warnings
            .iter()
            .map(|w| text(Rel::Contains, WARNING, w)),
    );
    for e in [
        el(tags::VALUE_TYPE, VR::CS, "CONTAINER"),
        seq(tags::CONCEPT_NAME_CODE_SEQUENCE, vec![concept(REPORT)]),
        el(tags::CONTINUITY_OF_CONTENT, VR::CS, "SEPARATE"),
        el(tags::COMPLETION_FLAG, VR::CS, "COMPLETE"),
        el(tags::VERIFICATION_FLAG, VR::CS, "UNVERIFIED"),
        seq(tags::REFERENCED_PERFORMED_PROCEDURE_STEP_SEQUENCE, vec![]),
        seq(tags::PERFORMED_PROCEDURE_CODE_SEQUENCE, vec![]),
        seq(
            tags::CURRENT_REQUESTED_PROCEDURE_EVIDENCE_SEQUENCE,
            vec![dicom::evidence(source)],
        ),
        seq(
            tags::CODING_SCHEME_IDENTIFICATION_SEQUENCE,
            coding_schemes(),
        ),
        seq(tags::CONTENT_SEQUENCE, content),
    ] {
        obj.put(e);
    }
    obj
}

/// The SR as Part 10 bytes.
pub fn encode(
    analysis_id: &str,
    finished_ms: i64,
    findings: &Findings,
    source: &SourceStudy,
) -> Result<Vec<u8>, ReportDicomError> {
    dicom::part10(build(analysis_id, finished_ms, findings, source))
}
