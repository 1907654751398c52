//! Segmentation across image appearance: the areas measured on anatomical
//! phantoms (wall, fat, lung, spine, plaques, branches, motion, curved
//! centerlines, correlated noise, wide point spread), rendered by point
//! sampling independently of the tube renderer, against their known S(t, x).

use ctaflow::engine::AreaTable;
use ctaflow::imaging::layout::Geometry;
use ctaflow::imaging::measure::{Measurement, SegmentRequest, StudyGrid, measure};
use ctaflow::phantom::anatomy::{Anatomy, AnatomySpec};

/// A travelling wave: S = S0 (1 + 0.08 cos 2 pi (t - x / c)), c = 5 m/s,
/// over `length_cm` every mm, at `phases` phases.
pub fn wave_table(phases: usize, length_cm: f64, s0: f64) -> AreaTable {
    let n = (length_cm * 10.0).round() as usize + 1;
    let positions_cm: Vec<f64> = (0..n).map(|j| j as f64 / 10.0).collect();
    let ph: Vec<f64> = (0..phases).map(|p| p as f64 / phases as f64).collect();
    let areas_cm2 = ph
        .iter()
        .map(|t| {
            positions_cm
                .iter()
                .map(|x| s0 * (1.0 + 0.08 * (std::f64::consts::TAU * (t - x / 500.0)).cos()))
                .collect()
        })
        .collect();
    AreaTable {
        heart_rate_bpm: 60.0,
        phases: ph,
        positions_cm,
        areas_cm2,
        temporal_window_s: None,
    }
}

pub fn measure_anatomy(a: &Anatomy, request: &SegmentRequest) -> Measurement {
    let spec = a.spec();
    let positions: Vec<[f64; 3]> = (0..a.slices()).map(|k| a.slice_position_mm(k)).collect();
    let g = Geometry {
        rows: spec.rows,
        columns: spec.columns,
        pixel_spacing_mm: [spec.pixel_spacing_mm; 2],
        orientation: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0],
        normal: [0.0, 0.0, 1.0],
        slice_spacing_mm: Some(spec.slice_spacing_mm),
        slice_offsets_mm: positions.iter().map(|p| p[2]).collect(),
        frame_of_reference_uid: None,
    };
    let phases: Vec<f64> = a.table().phases.iter().map(|p| p * 100.0).collect();
    let grid = StudyGrid {
        geometry: &g,
        slice_positions_mm: &positions,
        phases_percent: &phases,
        heart_rate_bpm: Some(a.table().heart_rate_bpm),
    };
    let mut load = |p: usize| Ok(a.render_phase(p));
    measure(&grid, request, &mut load, &|_, _| true).expect("measure")
}

#[derive(Debug)]
pub struct Errors {
    pub bias: f64,
    pub mean_abs: f64,
    pub max_abs: f64,
    pub positions: usize,
}

/// Relative area errors position by position; the measured centerline
/// point is mapped to the phantom's arc length.
pub fn errors(a: &Anatomy, m: &Measurement) -> Errors {
    let mut e = Vec::new();
    for (j, c) in m.centerline_mm.iter().enumerate() {
        let x = a.position_cm(*c);
        for p in 0..m.areas.phases.len() {
            e.push(m.areas.areas_cm2[p][j] / a.area_cm2(p, x) - 1.0);
        }
    }
    let n = e.len() as f64;
    Errors {
        bias: e.iter().sum::<f64>() / n,
        mean_abs: e.iter().map(|v| v.abs()).sum::<f64>() / n,
        max_abs: e.iter().fold(0.0, |a, v| a.max(v.abs())),
        positions: m.centerline_mm.len(),
    }
}

fn matrix() -> Vec<(&'static str, AnatomySpec)> {
    let d = || AnatomySpec {
        sub_px: 3,
        ..AnatomySpec::default()
    };
    vec![
        (
            "plain tube (no wall, fat or lung)",
            AnatomySpec {
                wall_mm: 0.0,
                fat_mm: 0.0,
                lung_gap_mm: -1.0,
                ..d()
            },
        ),
        ("wall, fat, lung (default)", d()),
        (
            "correlated noise 0.5 mm, 25 HU",
            AnatomySpec {
                noise_hu: 25.0,
                noise_correlation_mm: 0.5,
                ..d()
            },
        ),
        (
            "point spread sigma 0.25 mm, lumen 500 HU",
            AnatomySpec {
                psf_sigma_mm: 0.25,
                lumen_hu: 500.0,
                ..d()
            },
        ),
        (
            "point spread sigma 0.5 mm (FWHM 1.2 mm)",
            AnatomySpec {
                psf_sigma_mm: 0.5,
                ..d()
            },
        ),
        (
            "point spread sigma 0.8 mm (out of range)",
            AnatomySpec {
                psf_sigma_mm: 0.8,
                ..d()
            },
        ),
        (
            "point spread sigma 1.2 mm (out of range)",
            AnatomySpec {
                psf_sigma_mm: 1.2,
                ..d()
            },
        ),
        (
            "lumen 250 HU, noise 12",
            AnatomySpec {
                lumen_hu: 250.0,
                noise_hu: 12.0,
                ..d()
            },
        ),
        (
            "elliptical 1.15 at 30 degrees",
            AnatomySpec {
                axis_ratio: 1.15,
                axis_deg: 30.0,
                ..d()
            },
        ),
        (
            "calcified plaques",
            AnatomySpec {
                calcifications: 4,
                ..d()
            },
        ),
        ("small branches", AnatomySpec { branches: 3, ..d() }),
        (
            "motion 3 mm",
            AnatomySpec {
                motion_mm: 3.0,
                ..d()
            },
        ),
        (
            "curved R 300 mm, tilt 30",
            AnatomySpec {
                curve_radius_mm: 300.0,
                tilt_deg: 30.0,
                plane_deg: 60.0,
                rows: 160,
                columns: 160,
                ..d()
            },
        ),
        (
            "tilt 40",
            AnatomySpec {
                tilt_deg: -40.0,
                rows: 160,
                columns: 160,
                ..d()
            },
        ),
        (
            "spine, 512 x 512",
            AnatomySpec {
                rows: 512,
                columns: 512,
                spine_diameter_mm: 30.0,
                ..d()
            },
        ),
        (
            "everything",
            AnatomySpec {
                psf_sigma_mm: 0.5,
                noise_correlation_mm: 0.4,
                noise_hu: 15.0,
                axis_ratio: 1.1,
                axis_deg: 70.0,
                calcifications: 3,
                branches: 2,
                motion_mm: 2.0,
                curve_radius_mm: -400.0,
                tilt_deg: 15.0,
                spine_diameter_mm: 30.0,
                rows: 160,
                columns: 160,
                seed: 7,
                ..d()
            },
        ),
    ]
}

/// Measures one rendering and checks it against the targets (bias
/// and mean |error| <= 1 %, worst position <= 4 %), or, for a rendering
/// outside what the method can measure, that the result says so.
fn check(name: &str, spec: &AnatomySpec) {
    let table = wave_table(3, 2.0, 4.5);
    let a = Anatomy::new(spec, &table).expect("anatomy");
    let request = SegmentRequest {
        seed_mm: Some(a.seed_mm()),
        length_cm: Some(2.0),
        ..SegmentRequest::default()
    };
    let m = measure_anatomy(&a, &request);
    let e = errors(&a, &m);
    eprintln!(
        "{name}: {e:?}, edge sigma {:.2} mm",
        m.quality.edge_sigma_mm
    );
    assert_eq!(e.positions, 21, "{name}");
    let flagged = m.warnings.iter().any(|w| w.contains("blurred over"));
    if name.contains("out of range") {
        assert!(flagged, "{name}: {:?} not flagged: {:?}", e, m.warnings);
        assert!(e.bias > 0.005, "{name}: {e:?}");
        return;
    }
    assert!(!flagged, "{name}: {:?}", m.warnings);
    assert!(e.bias.abs() <= 0.01, "{name}: {e:?}");
    assert!(e.mean_abs <= 0.01, "{name}: {e:?}");
    assert!(e.max_abs <= 0.04, "{name}: {e:?}");
    assert_eq!(m.quality.leaks, 0, "{name}");
}

/// The matrix in two halves, so the two run side by side.
#[test]
fn areas_are_right_across_image_appearance_first_half() {
    for (name, spec) in matrix().iter().step_by(2) {
        check(name, spec);
    }
}

#[test]
fn areas_are_right_across_image_appearance_second_half() {
    for (name, spec) in matrix().iter().skip(1).step_by(2) {
        check(name, spec);
    }
}

#[test]
#[ignore = "survey: cargo test --release --test integration appearance::survey -- --ignored --nocapture"]
fn survey() {
    let table = wave_table(4, 2.0, 4.5);
    let only = std::env::var("SURVEY").unwrap_or_default();
    for (name, spec) in matrix().into_iter().filter(|(n, _)| n.contains(&only)) {
        let a = Anatomy::new(&spec, &table).expect("anatomy");
        let request = SegmentRequest {
            seed_mm: Some(a.seed_mm()),
            length_cm: Some(2.0),
            ..SegmentRequest::default()
        };
        let m = measure_anatomy(&a, &request);
        let e = errors(&a, &m);
        eprintln!(
            "{name:40} bias {:+.2} % mean |e| {:.2} % max {:.2} % ({} positions) edge sigma {:.2} mm warnings {:?}",
            100.0 * e.bias,
            100.0 * e.mean_abs,
            100.0 * e.max_abs,
            e.positions,
            m.quality.edge_sigma_mm,
            m.warnings
        );
    }
}

/// With the default segment the aorta is followed down to the first large
/// branch (the model assumes none): the segment ends before the coeliac
/// trunk, says so, and its areas are right up to there.
#[test]
fn the_default_segment_ends_before_the_coeliac_trunk() {
    let table = wave_table(3, 6.0, 4.5);
    let spec = AnatomySpec {
        sub_px: 3,
        coeliac_mm: 45.0,
        ..AnatomySpec::default()
    };
    let a = Anatomy::new(&spec, &table).expect("anatomy");
    let request = SegmentRequest {
        seed_mm: Some(a.seed_mm()),
        ..SegmentRequest::default()
    };
    let m = measure_anatomy(&a, &request);
    let x = &m.extent;
    eprintln!("{x:?}");
    assert_eq!(
        (x.start_reason, x.end_reason),
        ("stack_top", "branch"),
        "{x:?}"
    );
    // The trunk (radius 3.5 mm) joins the lumen 3.5 mm above its axis.
    let end = a.position_cm(x.end_mm) * 10.0;
    assert!(
        (36.0..=41.5).contains(&end),
        "the segment ends {end:.1} mm along, the trunk leaves at 45 mm"
    );
    let e = errors(&a, &m);
    assert!(e.bias.abs() <= 0.01 && e.max_abs <= 0.04, "{e:?}");
    assert!(
        m.warnings.iter().all(|w| !w.contains("shorter")),
        "{:?}",
        m.warnings
    );
}
