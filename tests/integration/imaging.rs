//! DICOM reading, phase ordering and 4D assembly against a study whose every
//! voxel and position is known (our writer), and against files written by
//! other software (tests/data/dicom, from the pydicom package).

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use crate::support::fixtures::{pattern, small_spec, write_pattern};
use ctaflow::imaging::layout::{PhaseSource, StudyLayout};
use ctaflow::imaging::{InstanceError, InstanceMeta, Volume4D, read_instance, read_instance_bytes};
use ctaflow::phantom::writer::{PhaseTagging, StudySpec};

fn read_all(paths: &[PathBuf]) -> (Vec<InstanceMeta>, HashMap<String, PathBuf>) {
    let mut metas = Vec::new();
    let mut files = HashMap::new();
    for p in paths {
        let m = read_instance(p).unwrap_or_else(|e| panic!("{}: {e}", p.display()));
        files.insert(m.sop_instance_uid.clone(), p.clone());
        metas.push(m);
    }
    (metas, files)
}

fn assert_volume_matches(spec: &StudySpec, vol: &Volume4D) {
    assert_eq!(vol.phases_percent, spec.phases_percent);
    assert_eq!(
        (vol.slices, vol.rows, vol.columns),
        (spec.slices, spec.rows as usize, spec.columns as usize)
    );
    for s in 0..spec.slices {
        let want = spec.slice_position_mm(s);
        for (a, b) in vol.slice_positions_mm[s].iter().zip(want) {
            assert!((a - b).abs() < 1e-5, "slice {s} position {a} vs {b}");
        }
        // Voxel centres follow the orientation and spacing.
        let p = vol.position_mm(s, 3, 2);
        let o = spec.orientation;
        let [dr, dc] = spec.pixel_spacing_mm;
        for k in 0..3 {
            let expect = want[k] + o[k] * 2.0 * dc + o[k + 3] * 3.0 * dr;
            assert!((p[k] - expect).abs() < 1e-5);
        }
    }
    let mut checked = 0;
    for p in 0..spec.phases_percent.len() {
        for s in 0..spec.slices {
            for r in 0..vol.rows {
                for c in 0..vol.columns {
                    assert_eq!(
                        vol.voxel(p, s, r, c),
                        pattern(p, s, r, c),
                        "voxel {p} {s} {r} {c}"
                    );
                    checked += 1;
                }
            }
        }
    }
    assert_eq!(checked, vol.hu.len());
}

#[test]
fn a_written_study_assembles_voxel_for_voxel_under_every_phase_tagging() {
    for (tagging, source, signed, implicit) in [
        (
            PhaseTagging::NominalPercentage,
            PhaseSource::NominalPercentage,
            false,
            false,
        ),
        (
            PhaseTagging::TriggerTime,
            PhaseSource::TriggerTime,
            true,
            false,
        ),
        (
            PhaseTagging::SeriesDescription,
            PhaseSource::SeriesDescription,
            false,
            true,
        ),
    ] {
        let dir = tempfile::tempdir().expect("tempdir");
        let mut spec = small_spec(&format!("{tagging:?}"));
        spec.tagging = tagging;
        spec.signed = signed;
        spec.implicit_vr = implicit;
        let mut paths = write_pattern(&spec, dir.path());
        paths.reverse(); // arrival order must not matter
        let (metas, files) = read_all(&paths);
        let layout = StudyLayout::from_instances(&metas);
        assert_eq!(layout.phase_source, Some(source), "{tagging:?}");
        assert!(layout.is_complete(), "{:?}", layout.problems);
        assert!(layout.problems.is_empty(), "{:?}", layout.problems);
        assert_eq!(layout.heart_rate_bpm, Some(60.0));
        let g = layout.geometry.as_ref().expect("geometry");
        assert!((g.slice_spacing_mm.expect("spacing") - 1.25).abs() < 1e-6);
        assert_eq!(g.pixel_spacing_mm, [0.8, 0.6]);
        let vol = Volume4D::load(&layout, &|uid| files.get(uid).cloned()).expect("volume");
        assert_volume_matches(&spec, &vol);
    }
}

#[test]
fn gaps_duplicates_and_mismatched_phases_are_reported() {
    let dir = tempfile::tempdir().expect("tempdir");
    let spec = small_spec("problems");
    let paths = write_pattern(&spec, dir.path());
    let (metas, _) = read_all(&paths);

    // A missing slice in phase 30 %: positions differ from the other phases.
    let mut m = metas.clone();
    m.retain(|i| i.sop_instance_uid != spec.instance_uid(3, 2));
    let layout = StudyLayout::from_instances(&m);
    assert!(!layout.is_complete());
    assert!(
        layout
            .problems
            .iter()
            .any(|p| p.code == "slice_positions" && p.detail.contains("30%")),
        "{:?}",
        layout.problems
    );

    // The same slice missing in every phase: a gap.
    let mut m = metas.clone();
    m.retain(|i| !(0..10).any(|p| i.sop_instance_uid == spec.instance_uid(p, 2)));
    let layout = StudyLayout::from_instances(&m);
    assert!(
        layout
            .problems
            .iter()
            .any(|p| p.code == "gap" && p.blocking),
        "{:?}",
        layout.problems
    );

    // A second copy of one slice under another UID: reported, not blocking.
    let mut m = metas.clone();
    let mut dup = m[0].clone();
    dup.sop_instance_uid.push_str(".9");
    m.push(dup);
    let layout = StudyLayout::from_instances(&m);
    assert!(
        layout
            .problems
            .iter()
            .any(|p| p.code == "duplicate_slice" && !p.blocking)
    );
    assert!(layout.is_complete());

    // One phase in another orientation.
    let mut m = metas.clone();
    for i in m.iter_mut().filter(|i| i.series_uid == spec.series_uid(5)) {
        if let Some(img) = i.image.as_mut() {
            img.frames[0].orientation = Some([1.0, 0.0, 0.0, 0.0, 1.0, 0.0]);
        }
    }
    let layout = StudyLayout::from_instances(&m);
    assert!(
        layout
            .problems
            .iter()
            .any(|p| p.code == "orientation" && p.blocking)
    );

    // One phase with another pixel spacing, one in another frame of reference.
    let mut m = metas.clone();
    for i in m.iter_mut().filter(|i| i.series_uid == spec.series_uid(2)) {
        if let Some(img) = i.image.as_mut() {
            img.frames[0].pixel_spacing_mm = Some([0.9, 0.9]);
        }
    }
    for i in m.iter_mut().filter(|i| i.series_uid == spec.series_uid(7)) {
        i.frame_of_reference_uid = Some("1.2.3".into());
    }
    let layout = StudyLayout::from_instances(&m);
    assert!(
        layout
            .problems
            .iter()
            .any(|p| p.code == "grid" && p.blocking)
    );
    assert!(
        layout
            .problems
            .iter()
            .any(|p| p.code == "frame_of_reference" && p.blocking)
    );
    assert!(!layout.is_complete());

    // Uneven spacing: one slice moved by a third of a step in every phase.
    let mut m = metas.clone();
    for i in m.iter_mut() {
        if (0..10).any(|p| i.sop_instance_uid == spec.instance_uid(p, 2))
            && let Some(img) = i.image.as_mut()
            && let Some(pos) = img.frames[0].position_mm.as_mut()
        {
            for (k, v) in pos.iter_mut().enumerate() {
                *v += 0.4 * [0.0, -0.3f64.sin(), 0.3f64.cos()][k];
            }
        }
    }
    let layout = StudyLayout::from_instances(&m);
    assert!(
        layout
            .problems
            .iter()
            .any(|p| p.code == "uneven_spacing" && !p.blocking),
        "{:?}",
        layout.problems
    );

    // No phase information at all: overlapping series cannot be ordered.
    let mut m = metas.clone();
    for i in m.iter_mut() {
        i.series_description = None;
        if let Some(img) = i.image.as_mut() {
            img.frames[0].cardiac_phase_percent = None;
        }
    }
    let layout = StudyLayout::from_instances(&m);
    assert!(layout.problems.iter().any(|p| p.code == "no_phase_order"));
    assert!(Volume4D::load(&layout, &|_| None).is_err());

    // ...but one stack alone is a single-phase study.
    m.retain(|i| i.series_uid == spec.series_uid(0));
    let layout = StudyLayout::from_instances(&m);
    assert_eq!(layout.phase_source, Some(PhaseSource::SinglePhase));
    assert_eq!(layout.phases.len(), 1);
}

#[test]
fn broken_files_are_refused_with_the_reason() {
    let dir = tempfile::tempdir().expect("tempdir");
    let spec = small_spec("broken");
    let paths = write_pattern(&spec, dir.path());
    let good = std::fs::read(&paths[0]).expect("read");

    let not_dicom = dir.path().join("not.dcm");
    std::fs::write(&not_dicom, b"hello, this is not DICOM at all").expect("write");
    assert!(matches!(
        read_instance(&not_dicom),
        Err(InstanceError::NotDicom(_))
    ));

    let truncated = dir.path().join("truncated.dcm");
    std::fs::write(&truncated, &good[..good.len() - 100]).expect("write");
    let e = read_instance(&truncated).expect_err("truncated");
    assert!(
        matches!(
            e,
            InstanceError::Truncated { .. } | InstanceError::Malformed(_)
        ),
        "{e}"
    );

    let header_only = dir.path().join("header.dcm");
    std::fs::write(&header_only, &good[..300]).expect("write");
    assert!(read_instance(&header_only).is_err());

    // Drop the Study Instance UID by rewriting the object.
    let mut obj = dicom_object::open_file(&paths[0]).expect("open");
    obj.remove_element(dicom_dictionary_std::tags::STUDY_INSTANCE_UID);
    let missing = dir.path().join("missing.dcm");
    obj.write_to_file(&missing).expect("write");
    let e = read_instance(&missing).expect_err("missing tag");
    assert_eq!(
        e,
        InstanceError::MissingTag("(0020,000D) Study Instance UID")
    );
    assert!(e.to_string().contains("Study Instance UID"));

    // Pixel Data shorter than the image it declares (the file padded after
    // it, so that its size alone does not tell), and none at all: the same
    // refusal from a file and from memory.
    use dicom_core::{DataElement, PrimitiveValue, Tag, VR};
    use dicom_dictionary_std::tags::PIXEL_DATA;
    let mut obj = dicom_object::open_file(&paths[0]).expect("open");
    let expected = obj
        .element(PIXEL_DATA)
        .expect("pixels")
        .to_bytes()
        .expect("bytes")
        .len();
    let half = vec![0u8; expected / 2];
    obj.put(DataElement::new(
        PIXEL_DATA,
        VR::OW,
        PrimitiveValue::from(half),
    ));
    let padding = vec![0u8; expected];
    obj.put(DataElement::new(
        Tag(0xFFFC, 0xFFFC),
        VR::OB,
        PrimitiveValue::from(padding),
    ));
    let short = dir.path().join("short.dcm");
    obj.write_to_file(&short).expect("write");
    let truncated = InstanceError::Truncated {
        expected: expected as u64,
        found: (expected / 2) as u64,
    };
    assert_eq!(read_instance(&short).expect_err("short"), truncated);
    let bytes = std::fs::read(&short).expect("read");
    assert_eq!(read_instance_bytes(&bytes).expect_err("short"), truncated);
    obj.remove_element(PIXEL_DATA);
    let none = dir.path().join("no-pixels.dcm");
    obj.write_to_file(&none).expect("write");
    let missing = InstanceError::MissingTag("(7FE0,0010) Pixel Data");
    assert_eq!(read_instance(&none).expect_err("no pixels"), missing);
    let bytes = std::fs::read(&none).expect("read");
    assert_eq!(read_instance_bytes(&bytes).expect_err("no pixels"), missing);
    // A good file reads the same from memory as from disk.
    let (meta, _) = read_instance_bytes(&good).expect("good");
    assert_eq!(meta, read_instance(&paths[0]).expect("good"));

    let mut obj = dicom_object::open_file(&paths[0]).expect("open");
    obj.remove_element(dicom_dictionary_std::tags::IMAGE_POSITION_PATIENT);
    let missing = dir.path().join("nopos.dcm");
    obj.write_to_file(&missing).expect("write");
    let e = read_instance(&missing).expect_err("missing position");
    assert!(e.to_string().contains("Image Position"), "{e}");
}

#[test]
fn percentages_in_series_descriptions() {
    use ctaflow::imaging::layout::percent_in;
    assert_eq!(percent_in("Cardiac 40% 0.75 B26f"), Some(40.0));
    assert_eq!(percent_in("CorCTA 72.5 % BestDiast"), Some(72.5));
    assert_eq!(percent_in("Calcium score"), None);
    assert_eq!(percent_in("150%"), None);
}

fn real(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/data/dicom")
        .join(name)
}

/// Decodes a single-image file through the layout and volume path.
fn hu_of(name: &str) -> Vec<i16> {
    let path = real(name);
    let meta = read_instance(&path).unwrap_or_else(|e| panic!("{name}: {e}"));
    let layout = StudyLayout::from_instances(std::slice::from_ref(&meta));
    assert_eq!(
        layout.phase_source,
        Some(PhaseSource::SinglePhase),
        "{name}"
    );
    let vol =
        Volume4D::load(&layout, &|_| Some(path.clone())).unwrap_or_else(|e| panic!("{name}: {e}"));
    vol.hu
}

#[test]
fn files_written_by_other_software_decode_as_pydicom_decodes_them() {
    // CT_small: signed 16-bit, intercept -1024; pydicom: stored 175, 180,
    // 166, 143, 139, range [128, 2191].
    let ct = hu_of("CT_small.dcm");
    assert_eq!(&ct[..5], &[-849, -844, -858, -881, -885]);
    assert_eq!(ct.iter().min(), Some(&-896));
    assert_eq!(ct.iter().max(), Some(&1167));
    // One MR image in five encodings decodes to the same pixels.
    let mr = hu_of("MR_small.dcm");
    assert_eq!(&mr[..5], &[905, 1019, 1227, 1259, 761]);
    assert_eq!(
        (mr.iter().min(), mr.iter().max()),
        (Some(&127), Some(&2145))
    );
    for other in [
        "MR_small_implicit.dcm",
        "MR_small_bigendian.dcm",
        "MR_small_RLE.dcm",
        "MR_small_jp2klossless.dcm",
    ] {
        assert_eq!(hu_of(other), mr, "{other}");
    }
    // Colour, multi-frame, deflated and 32-bit objects are stored (not used
    // for a volume).
    for ok in [
        "SC_rgb_jpeg_dcmtk.dcm",
        "SC_rgb_jpeg_gdcm.dcm",
        "SC_rgb_rle_2frame.dcm",
        "image_dfl.dcm",
        "rtdose.dcm",
    ] {
        let m = read_instance(&real(ok)).unwrap_or_else(|e| panic!("{ok}: {e}"));
        let layout = StudyLayout::from_instances(&[m]);
        assert!(!layout.is_complete(), "{ok} makes no CT volume");
    }
}

#[test]
fn broken_or_undecodable_files_from_other_software_are_refused_with_the_reason() {
    let refused = |name: &str| read_instance(&real(name)).expect_err(name);
    assert!(
        matches!(refused("MR_small_jpeg_ls_lossless.dcm"), InstanceError::UnsupportedTransferSyntax(ts) if ts.contains("1.2.840.10008.1.2.4.80"))
    );
    assert!(
        matches!(refused("JPGExtended.dcm"), InstanceError::Undecodable(m) if m.contains("12"))
    );
    let e = refused("MR_truncated.dcm");
    assert!(
        matches!(e, InstanceError::Malformed(ref m) if m.contains("(7FE0,0010)")),
        "{e}"
    );
    assert!(matches!(
        refused("rtplan_truncated.dcm"),
        InstanceError::Malformed(_)
    ));
    assert!(
        matches!(refused("no_meta_group_length.dcm"), InstanceError::Malformed(m) if m.contains("meta"))
    );
    assert!(matches!(
        refused("ExplVR_LitEndNoMeta.dcm"),
        InstanceError::NotDicom(_)
    ));
    // Three per-frame items but no Number of Frames (a multi-frame object
    // must say how many frames it has).
    assert!(
        matches!(refused("liver_1frame.dcm"), InstanceError::InvalidTag { tag, .. } if tag.contains("5200,9230"))
    );
    for e in [refused("MR_truncated.dcm"), refused("JPGExtended.dcm")] {
        assert_eq!(e.failure_reason(), 0xC000);
    }
    assert_eq!(
        refused("MR_small_jpeg_ls_lossless.dcm").failure_reason(),
        0xC122
    );
}

/// An enhanced (multi-frame) CT object written here with the functional
/// groups a scanner writes: every frame's position and cardiac phase in the
/// per-frame items, spacing and orientation shared.
#[test]
fn an_enhanced_multi_frame_ct_object_is_read_frame_by_frame() {
    use dicom_dictionary_std::uids;
    use dicom_object::FileMetaTableBuilder;
    let (rows, cols, slices, phases) = (6usize, 8usize, 3usize, 4usize);
    let obj = enhanced_ct(rows, cols, slices, phases);
    let dir = tempfile::tempdir().expect("tempdir");
    let path = dir.path().join("enhanced.dcm");
    obj.with_meta(FileMetaTableBuilder::new().transfer_syntax(uids::EXPLICIT_VR_LITTLE_ENDIAN))
        .expect("meta")
        .write_to_file(&path)
        .expect("write");

    let meta = read_instance(&path).expect("read");
    assert_eq!(
        meta.image.as_ref().map(|i| i.frames.len()),
        Some(phases * slices)
    );
    let layout = StudyLayout::from_instances(std::slice::from_ref(&meta));
    assert_eq!(layout.phase_source, Some(PhaseSource::NominalPercentage));
    assert!(layout.is_complete(), "{:?}", layout.problems);
    assert_eq!(layout.heart_rate_bpm, Some(75.0));
    let vol = Volume4D::load(&layout, &|_| Some(path.clone())).expect("volume");
    assert_eq!(vol.phases_percent, vec![0.0, 25.0, 50.0, 75.0]);
    assert_eq!(vol.geometry.pixel_spacing_mm, [0.5, 0.75]);
    for p in 0..phases {
        for s in 0..slices {
            assert!((vol.slice_positions_mm[s][2] - 2.0 * s as f64).abs() < 1e-9);
            for r in 0..rows {
                for c in 0..cols {
                    assert_eq!(vol.voxel(p, s, r, c), pattern(p, s, r, c));
                }
            }
        }
    }
}

/// An Enhanced CT object of `phases` × `slices` frames of `rows` × `cols`
/// pixels of the [`pattern`], spacing and orientation in the shared
/// functional groups, position and cardiac phase in the per-frame ones, the
/// frames in an order that is neither by phase nor by position.
fn enhanced_ct(
    rows: usize,
    cols: usize,
    slices: usize,
    phases: usize,
) -> dicom_object::InMemDicomObject {
    use dicom_core::{DataElement, PrimitiveValue, VR};
    use dicom_dictionary_std::{tags, uids};
    use dicom_object::InMemDicomObject;
    let el = |t, vr, v: PrimitiveValue| DataElement::new(t, vr, v);
    let item =
        |elems: Vec<DataElement<InMemDicomObject>>| InMemDicomObject::from_element_iter(elems);
    let seq = |t, items: Vec<InMemDicomObject>| {
        DataElement::new(t, VR::SQ, dicom_core::value::DataSetSequence::from(items))
    };
    let shared = item(vec![
        seq(
            tags::PIXEL_MEASURES_SEQUENCE,
            vec![item(vec![
                el(tags::PIXEL_SPACING, VR::DS, "0.5\\0.75".into()),
                el(tags::SLICE_THICKNESS, VR::DS, "2".into()),
            ])],
        ),
        seq(
            tags::PLANE_ORIENTATION_SEQUENCE,
            vec![item(vec![el(
                tags::IMAGE_ORIENTATION_PATIENT,
                VR::DS,
                "1\\0\\0\\0\\1\\0".into(),
            )])],
        ),
        seq(
            tags::PIXEL_VALUE_TRANSFORMATION_SEQUENCE,
            vec![item(vec![
                el(tags::RESCALE_INTERCEPT, VR::DS, "-1024".into()),
                el(tags::RESCALE_SLOPE, VR::DS, "1".into()),
            ])],
        ),
    ]);
    // Frames in an order that is neither by phase nor by position.
    let mut order: Vec<(usize, usize)> = (0..phases)
        .flat_map(|p| (0..slices).map(move |s| (p, s)))
        .collect();
    order.reverse();
    order.rotate_left(5);
    let per_frame: Vec<InMemDicomObject> = order
        .iter()
        .map(|&(p, s)| {
            item(vec![
                seq(
                    tags::PLANE_POSITION_SEQUENCE,
                    vec![item(vec![el(
                        tags::IMAGE_POSITION_PATIENT,
                        VR::DS,
                        format!("-10\\-20\\{}", 2.0 * s as f64).into(),
                    )])],
                ),
                seq(
                    tags::CARDIAC_SYNCHRONIZATION_SEQUENCE,
                    vec![item(vec![el(
                        tags::NOMINAL_PERCENTAGE_OF_CARDIAC_PHASE,
                        VR::FL,
                        PrimitiveValue::from(25.0f32 * p as f32),
                    )])],
                ),
            ])
        })
        .collect();
    let mut pixels: Vec<u16> = Vec::new();
    for &(p, s) in &order {
        for r in 0..rows {
            for c in 0..cols {
                pixels.push((i32::from(pattern(p, s, r, c)) + 1024) as u16);
            }
        }
    }
    InMemDicomObject::from_element_iter([
        el(
            tags::SOP_CLASS_UID,
            VR::UI,
            uids::ENHANCED_CT_IMAGE_STORAGE.into(),
        ),
        el(
            tags::SOP_INSTANCE_UID,
            VR::UI,
            "1.2.826.0.1.3680043.10.1.1".into(),
        ),
        el(
            tags::STUDY_INSTANCE_UID,
            VR::UI,
            "1.2.826.0.1.3680043.10.1".into(),
        ),
        el(
            tags::SERIES_INSTANCE_UID,
            VR::UI,
            "1.2.826.0.1.3680043.10.1.2".into(),
        ),
        el(tags::MODALITY, VR::CS, "CT".into()),
        el(tags::HEART_RATE, VR::IS, "75".into()),
        el(
            tags::NUMBER_OF_FRAMES,
            VR::IS,
            format!("{}", order.len()).into(),
        ),
        el(tags::ROWS, VR::US, PrimitiveValue::from(rows as u16)),
        el(tags::COLUMNS, VR::US, PrimitiveValue::from(cols as u16)),
        el(tags::SAMPLES_PER_PIXEL, VR::US, PrimitiveValue::from(1u16)),
        el(
            tags::PHOTOMETRIC_INTERPRETATION,
            VR::CS,
            "MONOCHROME2".into(),
        ),
        el(tags::BITS_ALLOCATED, VR::US, PrimitiveValue::from(16u16)),
        el(tags::BITS_STORED, VR::US, PrimitiveValue::from(16u16)),
        el(tags::HIGH_BIT, VR::US, PrimitiveValue::from(15u16)),
        el(
            tags::PIXEL_REPRESENTATION,
            VR::US,
            PrimitiveValue::from(0u16),
        ),
        seq(tags::SHARED_FUNCTIONAL_GROUPS_SEQUENCE, vec![shared]),
        seq(tags::PER_FRAME_FUNCTIONAL_GROUPS_SEQUENCE, per_frame),
        DataElement::new(tags::PIXEL_DATA, VR::OW, PrimitiveValue::U16(pixels.into())),
    ])
}
