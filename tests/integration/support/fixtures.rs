//! Studies and tables the tests share: DICOM studies written with a known
//! voxel pattern (`write_pattern`), two patients' studies with the
//! attributes QIDO-RS matches on (`two_studies`), the tube phantom's area
//! table (`phantom_table`), files read back as bytes.

use std::path::{Path, PathBuf};

use dicom_core::{DataElement, PrimitiveValue, VR};
use dicom_dictionary_std::tags;
use serde_json::{Value, json};

use ctaflow::engine::{AnalysisOptions, AreaTable, Reconstruction, reconstruct};
use ctaflow::phantom::tube::PhantomSpec;
use ctaflow::phantom::writer::{StudySpec, write_study};

use crate::support::app::temp_dir;
use crate::support::phantom;

/// A voxel value that differs with every index, negative values included.
pub fn pattern(phase: usize, slice: usize, row: usize, column: usize) -> i16 {
    (((phase * 7919 + slice * 104_729 + row * 31 + column * 17) % 3000) as i16) - 1000
}

pub fn small_spec(seed: &str) -> StudySpec {
    let mut spec = StudySpec::axial(seed, 12, 16, 5);
    // A tilted, off-axis stack: sorting must follow the normal, not z.
    let a = 0.3f64;
    spec.orientation = [1.0, 0.0, 0.0, 0.0, a.cos(), a.sin()];
    spec.pixel_spacing_mm = [0.8, 0.6];
    spec.slice_spacing_mm = 1.25;
    spec
}

pub fn write_pattern(spec: &StudySpec, dir: &Path) -> Vec<PathBuf> {
    let (rows, columns) = (spec.rows as usize, spec.columns as usize);
    write_study(spec, dir, |p, s| {
        (0..rows * columns)
            .map(|i| pattern(p, s, i / columns, i % columns))
            .collect()
    })
    .expect("write the study")
}

/// Rewrites attributes of a written file (what a real scanner would set).
/// [`small_spec`] written by [`write_pattern`] under a fresh `SEED-files`.
pub fn pattern_study(seed: &str) -> (StudySpec, Vec<PathBuf>) {
    let spec = small_spec(seed);
    let files = write_pattern(&spec, &temp_dir(&format!("{seed}-files")));
    (spec, files)
}

pub fn retag(path: &Path, values: &[(dicom_core::Tag, VR, &str)]) {
    let mut obj = dicom_object::open_file(path).unwrap();
    for (tag, vr, v) in values {
        obj.put(DataElement::new(*tag, *vr, PrimitiveValue::from(*v)));
    }
    obj.write_to_file(path).unwrap();
}

/// Two small studies of two patients, with the attributes QIDO-RS matches on.
pub fn two_studies(seed: &str) -> (StudySpec, Vec<PathBuf>, StudySpec, Vec<PathBuf>) {
    let mut a = StudySpec::axial(&format!("{seed}-a"), 8, 8, 2);
    a.phases_percent = vec![0.0, 40.0, 80.0];
    let pa = write_pattern(&a, &temp_dir(&format!("{seed}-a")));
    for p in &pa {
        retag(
            p,
            &[
                (tags::PATIENT_NAME, VR::PN, "Doe^Jane"),
                (tags::PATIENT_ID, VR::LO, "PID-A"),
                (tags::STUDY_DATE, VR::DA, "20240115"),
                (tags::STUDY_TIME, VR::TM, "101500"),
                (tags::ACCESSION_NUMBER, VR::SH, "ACC-1"),
                (tags::STUDY_ID, VR::SH, "S1"),
                (tags::REFERRING_PHYSICIAN_NAME, VR::PN, "House^Gregory"),
                (tags::STUDY_DESCRIPTION, VR::LO, "CTA 4D"),
            ],
        );
    }
    let mut b = StudySpec::axial(&format!("{seed}-b"), 8, 8, 2);
    b.phases_percent = vec![0.0];
    let pb = write_pattern(&b, &temp_dir(&format!("{seed}-b")));
    for p in &pb {
        retag(
            p,
            &[
                (tags::PATIENT_NAME, VR::PN, "Roe^Richard"),
                (tags::PATIENT_ID, VR::LO, "PID-B"),
                (tags::STUDY_DATE, VR::DA, "20250301"),
                (tags::STUDY_TIME, VR::TM, "0800"),
                (tags::ACCESSION_NUMBER, VR::SH, "ACC-2"),
                (tags::MODALITY, VR::CS, "MR"),
            ],
        );
    }
    (a, pa, b, pb)
}

pub fn phantom_table(phases: usize) -> AreaTable {
    PhantomSpec {
        phases,
        ..PhantomSpec::default()
    }
    .build()
    .expect("phantom")
    .table
}

pub fn read(paths: &[PathBuf]) -> Vec<Vec<u8>> {
    paths.iter().map(|p| std::fs::read(p).unwrap()).collect()
}

/// What the CLI's engine gives for `table` with `harmonics` and every
/// other option at its default: what a served analysis must equal.
pub fn engine_answer(table: &AreaTable, harmonics: usize) -> Reconstruction {
    reconstruct(
        table,
        &AnalysisOptions {
            harmonics: Some(harmonics),
            ..Default::default()
        },
    )
    .unwrap()
}

pub fn request_body(table: &ctaflow::engine::AreaTable, options: Value) -> Value {
    json!({"areas": table, "options": options})
}

/// A small table (3 cm) so that many jobs are cheap.
pub fn small_table() -> ctaflow::engine::AreaTable {
    let mut t = phantom::table(500.0, 20);
    t.positions_cm.truncate(31);
    for row in &mut t.areas_cm2 {
        row.truncate(31);
    }
    t
}
