//! The anatomical phantoms' ground truth, shared by appearance.rs,
//! errormodel.rs and the surveys: a travelling-wave area table, the
//! rendered anatomy measured on its study grid, its area errors against the
//! known S(t, x), the whole descending aorta as rendered end to end.

use ctaflow::engine::AreaTable;
use ctaflow::engine::window::WindowShape;
use ctaflow::imaging::layout::Geometry;
use ctaflow::imaging::measure::{Measurement, SegmentRequest, StudyGrid, measure};
use ctaflow::phantom::anatomy::{Anatomy, AnatomySpec, PixelModel};
use ctaflow::phantom::tube::{InflowShape, Phantom};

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

pub fn measure_anatomy(a: &Anatomy, request: &SegmentRequest) -> Measurement {
    try_measure_anatomy(a, request).expect("measure")
}

/// Measures the anatomy's study grid from the phases `load` gives (the
/// renderer's own, or noise draws over a kept rendering).
pub fn measure_anatomy_with(
    a: &Anatomy,
    request: &SegmentRequest,
    load: &mut dyn FnMut(usize) -> Result<Vec<i16>, ctaflow::imaging::volume::VolumeError>,
) -> Result<Measurement, ctaflow::imaging::measure::MeasureError> {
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
    measure(&grid, request, load, &|_, _| true)
}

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
        error_correlation_mm: None,
        area_error_sd_cm2: None,
    }
}

#[derive(Debug)]
pub struct Errors {
    pub bias: f64,
    pub mean_abs: f64,
    pub max_abs: f64,
    pub positions: usize,
}

pub fn try_measure_anatomy(
    a: &Anatomy,
    request: &SegmentRequest,
) -> Result<Measurement, ctaflow::imaging::measure::MeasureError> {
    measure_anatomy_with(a, request, &mut |p| Ok(a.render_phase(p)))
}

pub fn matrix() -> Vec<(&'static str, AnatomySpec)> {
    let d = || AnatomySpec {
        sub_px: 3,
        ..AnatomySpec::default()
    };
    let everything = || AnatomySpec {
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
            "pixels as point samples of the blurred scene",
            AnatomySpec {
                pixel_model: PixelModel::Point,
                ..d()
            },
        ),
        (
            "point samples, small branches",
            AnatomySpec {
                pixel_model: PixelModel::Point,
                branches: 3,
                ..d()
            },
        ),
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
            "lumen 250 HU, noise 20",
            AnatomySpec {
                lumen_hu: 250.0,
                noise_hu: 20.0,
                seed: 3,
                ..d()
            },
        ),
        (
            "lumen 250 HU, noise 30 correlated over 0.4 mm (noisy)",
            AnatomySpec {
                lumen_hu: 250.0,
                noise_hu: 30.0,
                noise_correlation_mm: 0.4,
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
        ("everything", everything()),
        (
            "everything, pixels as point samples",
            AnatomySpec {
                pixel_model: PixelModel::Point,
                ..everything()
            },
        ),
    ]
}

pub fn whole_aorta_as(spec: AnatomySpec) -> (&'static Phantom, Anatomy) {
    let p = crate::support::windowed::long_phantom(500.0, InflowShape::Harmonic, 27.0);
    let mut table = crate::support::windowed::windowed_table(p, 10, 0.12, WindowShape::Box);
    table.temporal_window_s = Some(0.12);
    (p, Anatomy::new(&spec, &table).expect("anatomy"))
}

pub fn whole_aorta_spec(noise_hu: f64, slice_mm: f64, seed: u64) -> AnatomySpec {
    AnatomySpec {
        rows: 128,
        columns: 128,
        pixel_spacing_mm: 0.8,
        slice_spacing_mm: slice_mm,
        tilt_deg: -10.0,
        curve_radius_mm: 600.0,
        plane_deg: 80.0,
        margin_below_mm: -15.0,
        sub_px: 3,
        noise_hu,
        seed,
        pixel_model: PixelModel::Point,
        ..AnatomySpec::default()
    }
}

/// No wall, fat or lung: the lumen's edge alone.
pub fn lumen_alone(spec: &mut AnatomySpec) {
    (spec.wall_mm, spec.fat_mm, spec.lung_gap_mm) = (0.0, 0.0, -1.0);
}
