//! A synthetic multiphase CT study written as DICOM: one series per cardiac
//! phase, classic single-frame CT Image Storage objects, with known geometry
//! and known voxels. Tests read it back through the whole ingestion path,
//! and `ctaflow phantom` writes it for people who want to try the service.

use std::path::{Path, PathBuf};

use dicom_core::{DataElement, PrimitiveValue, VR};
use dicom_dictionary_std::{tags, uids};
use dicom_object::{FileMetaTableBuilder, InMemDicomObject};
use sha2::{Digest, Sha256};

use crate::imaging::layout::cross;

/// How the writer records each series' cardiac phase.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PhaseTagging {
    /// Nominal Percentage of Cardiac Phase (0020,9241).
    NominalPercentage,
    /// Trigger Time (0018,1060), with Heart Rate.
    TriggerTime,
    /// "... NN% ..." in the Series Description only.
    SeriesDescription,
}

#[derive(Debug, Clone)]
pub struct StudySpec {
    /// Seeds every UID, so one spec always writes the same study.
    pub seed: String,
    pub rows: u32,
    pub columns: u32,
    /// Between rows, between columns, mm.
    pub pixel_spacing_mm: [f64; 2],
    /// Row direction then column direction.
    pub orientation: [f64; 6],
    /// Position of the first pixel of the first slice, mm.
    pub origin_mm: [f64; 3],
    pub slice_spacing_mm: f64,
    pub slices: usize,
    pub phases_percent: Vec<f64>,
    pub heart_rate_bpm: f64,
    pub tagging: PhaseTagging,
    /// Two's-complement pixels with intercept 0, or unsigned with -1024.
    pub signed: bool,
    pub implicit_vr: bool,
    /// The scanner's temporal window, ms: written as a rotation of
    /// [`REVOLUTION_TIME_S`] and the Reconstruction Angle that spans it.
    pub temporal_window_ms: Option<f64>,
}

/// The gantry rotation time the writer records, seconds.
pub const REVOLUTION_TIME_S: f64 = 0.28;

impl StudySpec {
    /// An axial stack at the given size, 10 phases 0, 10, ..., 90 %.
    pub fn axial(seed: &str, rows: u32, columns: u32, slices: usize) -> Self {
        Self {
            seed: seed.to_owned(),
            rows,
            columns,
            pixel_spacing_mm: [0.7, 0.7],
            orientation: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0],
            origin_mm: [-0.35 * f64::from(columns), -0.35 * f64::from(rows), -120.0],
            slice_spacing_mm: 1.0,
            slices,
            phases_percent: (0..10).map(|k| 10.0 * f64::from(k)).collect(),
            heart_rate_bpm: 60.0,
            tagging: PhaseTagging::NominalPercentage,
            signed: false,
            implicit_vr: false,
            temporal_window_ms: None,
        }
    }

    pub fn study_uid(&self) -> String {
        uid(&self.seed, "study")
    }

    pub fn series_uid(&self, phase: usize) -> String {
        uid(&self.seed, &format!("series/{phase}"))
    }

    pub fn instance_uid(&self, phase: usize, slice: usize) -> String {
        uid(&self.seed, &format!("instance/{phase}/{slice}"))
    }

    /// Position of the first pixel of a slice, mm.
    pub fn slice_position_mm(&self, slice: usize) -> [f64; 3] {
        let o = self.orientation;
        let n = cross([o[0], o[1], o[2]], [o[3], o[4], o[5]]);
        let d = slice as f64 * self.slice_spacing_mm;
        [
            self.origin_mm[0] + n[0] * d,
            self.origin_mm[1] + n[1] * d,
            self.origin_mm[2] + n[2] * d,
        ]
    }

    fn intercept(&self) -> f64 {
        if self.signed { 0.0 } else { -1024.0 }
    }
}

/// A UID under the 2.25 root (PS3.5 B.2) derived from a seed.
pub fn uid(seed: &str, what: &str) -> String {
    let digest = Sha256::digest(format!("{seed}/{what}").as_bytes());
    let mut b = [0u8; 16];
    b.copy_from_slice(&digest[..16]);
    format!("2.25.{}", u128::from_be_bytes(b))
}

#[derive(Debug, thiserror::Error)]
pub enum WriteError {
    #[error("slice {slice} of phase {phase} has {found} voxels, {expected} expected")]
    Size {
        phase: usize,
        slice: usize,
        found: usize,
        expected: usize,
    },
    #[error("cannot write {path}: {message}")]
    Write { path: String, message: String },
    #[error("invalid study: {0}")]
    Invalid(String),
}

fn ds(v: &[f64]) -> PrimitiveValue {
    let s: Vec<String> = v.iter().map(|x| format!("{x:.6}")).collect();
    PrimitiveValue::from(s.join("\\"))
}

fn el(tag: dicom_core::Tag, vr: VR, v: impl Into<PrimitiveValue>) -> DataElement<InMemDicomObject> {
    DataElement::new(tag, vr, v.into())
}

/// Writes slice `slice` of phase `phase`; `hu` is rows x columns, row-major.
pub fn write_slice(
    spec: &StudySpec,
    phase: usize,
    slice: usize,
    hu: &[i16],
    path: &Path,
) -> Result<(), WriteError> {
    let expected = spec.rows as usize * spec.columns as usize;
    if hu.len() != expected {
        return Err(WriteError::Size {
            phase,
            slice,
            found: hu.len(),
            expected,
        });
    }
    let percent = spec.phases_percent[phase];
    let intercept = spec.intercept();
    let pixels = stored_values(spec, hu);
    let description = match spec.tagging {
        PhaseTagging::SeriesDescription => format!("Cardiac {percent:.0}% 0.7 mm phantom"),
        _ => "Cardiac phantom".to_owned(),
    };
    let mut obj = InMemDicomObject::from_element_iter([
        el(tags::SOP_CLASS_UID, VR::UI, uids::CT_IMAGE_STORAGE),
        el(
            tags::SOP_INSTANCE_UID,
            VR::UI,
            spec.instance_uid(phase, slice),
        ),
        el(tags::STUDY_INSTANCE_UID, VR::UI, spec.study_uid()),
        el(tags::SERIES_INSTANCE_UID, VR::UI, spec.series_uid(phase)),
        el(
            tags::FRAME_OF_REFERENCE_UID,
            VR::UI,
            uid(&spec.seed, "frame"),
        ),
        el(tags::IMAGE_TYPE, VR::CS, "ORIGINAL\\PRIMARY\\AXIAL"),
        el(tags::MODALITY, VR::CS, "CT"),
        el(tags::PATIENT_NAME, VR::PN, "Phantom^Ctaflow"),
        el(tags::PATIENT_ID, VR::LO, "CTAFLOW-PHANTOM"),
        // A fixed date and time keep the written files reproducible.
        el(tags::STUDY_DATE, VR::DA, "20260101"),
        el(tags::STUDY_TIME, VR::TM, "120000"),
        el(
            tags::STUDY_DESCRIPTION,
            VR::LO,
            "4D CTA aorta, synthetic tube",
        ),
        el(tags::SERIES_DESCRIPTION, VR::LO, description),
        el(tags::SERIES_NUMBER, VR::IS, format!("{}", phase + 1)),
        el(tags::INSTANCE_NUMBER, VR::IS, format!("{}", slice + 1)),
        el(
            tags::HEART_RATE,
            VR::IS,
            format!("{:.0}", spec.heart_rate_bpm),
        ),
        el(tags::SLICE_THICKNESS, VR::DS, ds(&[spec.slice_spacing_mm])),
        el(
            tags::IMAGE_POSITION_PATIENT,
            VR::DS,
            ds(&spec.slice_position_mm(slice)),
        ),
        el(
            tags::IMAGE_ORIENTATION_PATIENT,
            VR::DS,
            ds(&spec.orientation),
        ),
        el(tags::SAMPLES_PER_PIXEL, VR::US, 1u16),
        el(tags::PHOTOMETRIC_INTERPRETATION, VR::CS, "MONOCHROME2"),
        el(tags::ROWS, VR::US, spec.rows as u16),
        el(tags::COLUMNS, VR::US, spec.columns as u16),
        el(tags::PIXEL_SPACING, VR::DS, ds(&spec.pixel_spacing_mm)),
        el(tags::BITS_ALLOCATED, VR::US, 16u16),
        el(tags::BITS_STORED, VR::US, 16u16),
        el(tags::HIGH_BIT, VR::US, 15u16),
        el(tags::PIXEL_REPRESENTATION, VR::US, u16::from(spec.signed)),
        el(tags::RESCALE_INTERCEPT, VR::DS, ds(&[intercept])),
        el(tags::RESCALE_SLOPE, VR::DS, ds(&[1.0])),
        el(tags::RESCALE_TYPE, VR::LO, "HU"),
        DataElement::new(tags::PIXEL_DATA, VR::OW, PrimitiveValue::U16(pixels.into())),
    ]);
    tag_phase(&mut obj, spec, percent);
    save(obj, spec.implicit_vr, path)
}

/// The stored pixel values of `hu`: as they are (signed), or shifted by the
/// intercept and clamped (unsigned).
fn stored_values(spec: &StudySpec, hu: &[i16]) -> Vec<u16> {
    let intercept = spec.intercept();
    hu.iter()
        .map(|&v| {
            if spec.signed {
                v as u16
            } else {
                (f64::from(v) - intercept).clamp(0.0, 65535.0) as u16
            }
        })
        .collect()
}

/// The phase as the study's tagging states it, and the temporal window as
/// a reconstruction angle.
fn tag_phase(obj: &mut InMemDicomObject, spec: &StudySpec, percent: f64) {
    match spec.tagging {
        PhaseTagging::NominalPercentage => {
            obj.put(el(
                tags::NOMINAL_PERCENTAGE_OF_CARDIAC_PHASE,
                VR::FL,
                percent as f32,
            ));
        }
        PhaseTagging::TriggerTime => {
            obj.put(el(
                tags::TRIGGER_TIME,
                VR::DS,
                ds(&[percent / 100.0 * (60_000.0 / spec.heart_rate_bpm)]),
            ));
        }
        PhaseTagging::SeriesDescription => {}
    }
    if let Some(ms) = spec.temporal_window_ms {
        obj.put(el(tags::REVOLUTION_TIME, VR::FD, REVOLUTION_TIME_S));
        obj.put(el(
            tags::RECONSTRUCTION_ANGLE,
            VR::FD,
            360.0 * ms / 1e3 / REVOLUTION_TIME_S,
        ));
    }
}

fn save(obj: InMemDicomObject, implicit_vr: bool, path: &Path) -> Result<(), WriteError> {
    let ts = if implicit_vr {
        uids::IMPLICIT_VR_LITTLE_ENDIAN
    } else {
        uids::EXPLICIT_VR_LITTLE_ENDIAN
    };
    let write_err = |message: String| WriteError::Write {
        path: path.display().to_string(),
        message,
    };
    let file = obj
        .with_meta(FileMetaTableBuilder::new().transfer_syntax(ts))
        .map_err(|e| write_err(e.to_string()))?;
    file.write_to_file(path)
        .map_err(|e| write_err(e.to_string()))
}

/// Writes the whole study into `dir` (one file per slice, `p{phase}_s{slice}.dcm`);
/// `hu(phase, slice)` gives each slice's voxels.
pub fn write_study(
    spec: &StudySpec,
    dir: &Path,
    hu: impl Fn(usize, usize) -> Vec<i16>,
) -> Result<Vec<PathBuf>, WriteError> {
    std::fs::create_dir_all(dir).map_err(|e| WriteError::Write {
        path: dir.display().to_string(),
        message: e.to_string(),
    })?;
    let mut paths = Vec::new();
    for phase in 0..spec.phases_percent.len() {
        for slice in 0..spec.slices {
            let path = dir.join(format!("p{phase:02}_s{slice:04}.dcm"));
            write_slice(spec, phase, slice, &hu(phase, slice), &path)?;
            paths.push(path);
        }
    }
    Ok(paths)
}
