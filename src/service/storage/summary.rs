//! What the archive holds of a study, as served and as checked before an
//! analysis: its record, phase x slice layout and completeness. No patient
//! data.

use serde::Serialize;

use crate::imaging::StudyLayout;
use crate::imaging::layout::{LayoutProblem, PhaseSource, UnusedInstance};
use crate::service::error::{ApiResult, Problem};
use crate::service::storage::archive::{Archive, DeclaredCounts, FileReport, FileStatus, StudyRow};
use crate::service::storage::store::rfc3339;

#[derive(Debug, Serialize)]
pub struct PhaseView {
    pub percent: f64,
    pub slices: usize,
}

/// A stored study as listed: counts, no patient data.
#[derive(Debug, Serialize)]
pub struct StudyRecord {
    pub study_uid: String,
    pub created_at: String,
    pub updated_at: String,
    pub instances: i64,
    pub series: i64,
    pub size_bytes: i64,
    pub modalities: Vec<String>,
    /// What a person recognises the study by: its Study Description and
    /// Study Date (YYYY-MM-DD), when the instances give them.
    pub description: Option<String>,
    pub study_date: Option<String>,
    /// Patient ID (0010,0020): the one patient attribute `/v1` serves, to
    /// group a patient's studies (`/v1/patients/{id}/analyses`).
    pub patient_id: Option<String>,
    pub links: StudyLinks,
}

impl StudyRecord {
    pub fn from_row(row: &StudyRow) -> Self {
        Self {
            study_uid: row.study_uid.clone(),
            created_at: rfc3339(row.created_ms),
            updated_at: rfc3339(row.updated_ms),
            instances: row.instances,
            series: row.series,
            size_bytes: row.size_bytes,
            modalities: row
                .modalities
                .as_deref()
                .map(|m| m.split(',').map(str::to_owned).collect())
                .unwrap_or_default(),
            description: row
                .description
                .as_deref()
                .map(str::trim)
                .filter(|d| !d.is_empty())
                .map(str::to_owned),
            study_date: row.study_date.as_deref().and_then(iso_date),
            patient_id: row
                .patient_id
                .as_deref()
                .map(str::trim)
                .filter(|p| !p.is_empty())
                .map(str::to_owned),
            links: StudyLinks {
                self_: format!("/v1/studies/{}", row.study_uid),
                patient: row
                    .patient_id
                    .as_deref()
                    .map(str::trim)
                    .filter(|p| !p.is_empty())
                    .map(patient_link),
            },
        }
    }
}

/// The patient view of a Patient ID, its path segment percent-encoded.
pub fn patient_link(patient_id: &str) -> String {
    let mut out = String::from("/v1/patients/");
    for b in patient_id.bytes() {
        if b.is_ascii_alphanumeric() || b"-._~".contains(&b) {
            out.push(char::from(b));
        } else {
            out.push_str(&format!("%{b:02X}"));
        }
    }
    out.push_str("/analyses");
    out
}

/// A DICOM date (YYYYMMDD) as YYYY-MM-DD; None unless it is one.
pub fn iso_date(da: &str) -> Option<String> {
    let d = da.trim();
    (d.len() == 8 && d.bytes().all(|b| b.is_ascii_digit()))
        .then(|| format!("{}-{}-{}", &d[..4], &d[4..6], &d[6..]))
}

/// What `GET /v1/studies/{study_uid}` serves: no patient data.
#[derive(Debug, Serialize)]
pub struct StudyView {
    #[serde(flatten)]
    pub record: StudyRecord,
    /// True when the study forms a regular phase x slice grid, the counts
    /// its files declare are met and no transfer is still bringing it.
    pub complete: bool,
    pub completeness: Completeness,
    /// An upload, STOW-RS request or DIMSE association under way on this
    /// server is still bringing instances of the study.
    pub arriving: bool,
    pub phase_source: Option<PhaseSource>,
    pub phases: Vec<PhaseView>,
    pub slices_per_phase: usize,
    pub rows: Option<u32>,
    pub columns: Option<u32>,
    pub pixel_spacing_mm: Option<[f64; 2]>,
    /// Image Orientation (Patient): a row's direction, then a column's.
    pub orientation: Option<[f64; 6]>,
    /// Image Position (Patient) of each slice of the first phase, mm, in
    /// the order `slice.png` numbers them: with the orientation and the
    /// spacing, a pixel's patient coordinates (to place a seed).
    pub slice_positions_mm: Vec<[f64; 3]>,
    pub slice_spacing_mm: Option<f64>,
    /// First and last slice position along the slice normal, mm.
    pub z_range_mm: Option<[f64; 2]>,
    pub heart_rate_bpm: Option<f64>,
    pub heart_rate_source: Option<&'static str>,
    pub problems: Vec<LayoutProblem>,
    /// Instances stored but not part of the volume (reports, scouts, colour images).
    pub unused_instances: Vec<UnusedInstance>,
}

/// Whether every instance the files announce has arrived.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct Completeness {
    /// `complete`: the declared counts are met; `incomplete`: not (yet);
    /// `undeclared`: the files declare no count, so only the phase x slice
    /// grid and the quiet period before an automatic analysis tell.
    pub state: CompletenessState,
    /// Declared phases x the most slices any phase has.
    pub expected_instances: Option<usize>,
    /// Instances of the volume (phases x slices) received.
    pub received: usize,
    /// The attribute that declared the number of phases.
    pub source: Option<CountSource>,
}

#[derive(Debug, Clone, Copy, Serialize, PartialEq, Eq)]
#[serde(rename_all = "snake_case")]
pub enum CompletenessState {
    Complete,
    Incomplete,
    Undeclared,
}

#[derive(Debug, Clone, Copy, Serialize, PartialEq, Eq)]
#[serde(rename_all = "snake_case")]
pub enum CountSource {
    /// Number of Temporal Positions (0020,0105).
    NumberOfTemporalPositions,
    /// Cardiac Number of Images (0018,1090).
    CardiacNumberOfImages,
}

impl Completeness {
    /// From the layout and the largest counts the study's files declare.
    pub fn judge(layout: &StudyLayout, declared: DeclaredCounts) -> Self {
        let received: usize = layout.phases.iter().map(|p| p.slices.len()).sum();
        let slices = layout
            .phases
            .iter()
            .map(|p| p.slices.len())
            .max()
            .unwrap_or(0);
        let (phases, source) = match declared {
            DeclaredCounts {
                temporal_positions: Some(n),
                ..
            } if n > 0 => (
                Some(n as usize),
                Some(CountSource::NumberOfTemporalPositions),
            ),
            DeclaredCounts {
                cardiac_images: Some(n),
                ..
            } if n > 0 => (Some(n as usize), Some(CountSource::CardiacNumberOfImages)),
            _ => (None, None),
        };
        let expected = phases.map(|p| p * slices);
        let state = match (phases, expected) {
            (Some(p), Some(e)) if layout.phases.len() >= p && received >= e => {
                CompletenessState::Complete
            }
            (Some(_), _) => CompletenessState::Incomplete,
            _ => CompletenessState::Undeclared,
        };
        Self {
            state,
            expected_instances: expected,
            received,
            source,
        }
    }

    /// Why a study is not complete by its declared counts, if it is not.
    pub fn shortfall(&self, phases: usize) -> Option<String> {
        if self.state != CompletenessState::Incomplete {
            return None;
        }
        let what = match self.source {
            Some(CountSource::CardiacNumberOfImages) => "Cardiac Number of Images (0018,1090)",
            _ => "Number of Temporal Positions (0020,0105)",
        };
        Some(format!(
            "{} of {} instances received ({phases} phases present; the files declare {what})",
            self.received,
            self.expected_instances.unwrap_or(0)
        ))
    }
}

#[derive(Debug, Serialize)]
pub struct StudyLinks {
    #[serde(rename = "self")]
    pub self_: String,
    /// The patient's studies and analyses, when the study has a Patient ID.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub patient: Option<String>,
}

pub fn study_view(
    row: &StudyRow,
    layout: &StudyLayout,
    declared: DeclaredCounts,
    arriving: bool,
) -> StudyView {
    let g = layout.geometry.as_ref();
    let completeness = Completeness::judge(layout, declared);
    StudyView {
        record: StudyRecord::from_row(row),
        complete: layout.is_complete()
            && completeness.state != CompletenessState::Incomplete
            && !arriving,
        completeness,
        arriving,
        phase_source: layout.phase_source,
        phases: layout
            .phases
            .iter()
            .map(|p| PhaseView {
                percent: p.percent,
                slices: p.slices.len(),
            })
            .collect(),
        slices_per_phase: layout.slices_per_phase(),
        rows: g.map(|g| g.rows),
        columns: g.map(|g| g.columns),
        pixel_spacing_mm: g.map(|g| g.pixel_spacing_mm),
        orientation: g.map(|g| g.orientation),
        slice_positions_mm: layout
            .phases
            .first()
            .map(|p| p.slices.iter().map(|s| s.position_mm).collect())
            .unwrap_or_default(),
        slice_spacing_mm: g.and_then(|g| g.slice_spacing_mm),
        z_range_mm: g
            .and_then(|g| Some([*g.slice_offsets_mm.first()?, *g.slice_offsets_mm.last()?])),
        heart_rate_bpm: layout.heart_rate_bpm,
        heart_rate_source: layout.heart_rate_source,
        problems: layout.problems.clone(),
        unused_instances: layout.unused.clone(),
    }
}

/// The summary of one stored study, or None when it has no instances.
pub async fn summarise(archive: &Archive, study_uid: &str) -> ApiResult<Option<StudyView>> {
    let Some(row) = archive.study(study_uid).await? else {
        return Ok(None);
    };
    let metas: Vec<_> = archive
        .study_instances(study_uid)
        .await?
        .into_iter()
        .map(|(m, _)| m)
        .collect();
    let declared = archive.declared_counts(study_uid).await?;
    let layout = tokio::task::spawn_blocking(move || StudyLayout::from_instances(&metas))
        .await
        .map_err(|_| Problem::internal())?;
    let arriving = archive.arriving_anywhere(study_uid).await?;
    Ok(Some(study_view(&row, &layout, declared, arriving)))
}

#[derive(Debug, Serialize)]
pub struct UploadView {
    pub stored: usize,
    pub duplicates: usize,
    pub conflicts: usize,
    pub refused: usize,
    pub skipped: usize,
    /// The studies the accepted instances belong to.
    pub studies: Vec<StudyView>,
    pub files: Vec<FileReport>,
}

pub async fn upload_view(archive: &Archive, files: Vec<FileReport>) -> ApiResult<UploadView> {
    let count = |s: FileStatus| files.iter().filter(|f| f.status == s).count();
    let mut uids: Vec<&str> = files
        .iter()
        .filter(|f| f.accepted())
        .filter_map(|f| f.study_uid.as_deref())
        .collect();
    uids.sort_unstable();
    uids.dedup();
    let mut studies = Vec::new();
    for uid in uids {
        if let Some(v) = summarise(archive, uid).await? {
            studies.push(v);
        }
    }
    Ok(UploadView {
        stored: count(FileStatus::Stored) + count(FileStatus::Replaced),
        duplicates: count(FileStatus::Duplicate),
        conflicts: count(FileStatus::Conflict),
        refused: count(FileStatus::Refused),
        skipped: count(FileStatus::Skipped),
        studies,
        files,
    })
}
