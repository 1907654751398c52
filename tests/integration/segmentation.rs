//! Segmentation and area measurement against a rendered phantom whose
//! S(t, x) comes from the engine's forward solver: the areas the snake and
//! the perpendicular cut measure are compared with the truth.

use crate::support::fixtures::phantom_table;
use ctaflow::imaging::layout::Geometry;
use ctaflow::imaging::measure::{Measurement, SegmentRequest, StudyGrid, measure};
use ctaflow::phantom::render::{RenderSpec, Renderer};

fn geometry(r: &Renderer) -> Geometry {
    let spec = r.spec();
    let offsets: Vec<f64> = (0..r.slices()).map(|s| r.slice_position_mm(s)[2]).collect();
    Geometry {
        rows: spec.rows,
        columns: spec.columns,
        pixel_spacing_mm: [spec.pixel_spacing_mm, spec.pixel_spacing_mm],
        orientation: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0],
        normal: [0.0, 0.0, 1.0],
        slice_spacing_mm: Some(spec.slice_spacing_mm),
        slice_offsets_mm: offsets,
        frame_of_reference_uid: None,
    }
}

pub fn measure_rendered(r: &Renderer, request: &SegmentRequest) -> Measurement {
    let g = geometry(r);
    let positions: Vec<[f64; 3]> = (0..r.slices()).map(|s| r.slice_position_mm(s)).collect();
    let phases: Vec<f64> = r.table().phases.iter().map(|p| p * 100.0).collect();
    let grid = StudyGrid {
        geometry: &g,
        slice_positions_mm: &positions,
        phases_percent: &phases,
        heart_rate_bpm: Some(r.table().heart_rate_bpm),
    };
    let mut load = |k: usize| Ok(r.render_phase(k));
    measure(&grid, request, &mut load, &|_, _| true).expect("measure")
}

pub struct AreaErrors {
    pub bias: f64,
    pub mean_abs: f64,
    pub max_abs: f64,
}

/// Relative errors of the measured areas against the phantom's, position by
/// position (the measured centerline is mapped to the phantom's x).
pub fn area_errors(r: &Renderer, m: &Measurement) -> AreaErrors {
    let mut errs = Vec::new();
    for (j, c) in m.centerline_mm.iter().enumerate() {
        let x_true = r.centerline_x_cm(c[2]);
        for p in 0..m.areas.phases.len() {
            let truth = r.area_cm2(p, x_true);
            errs.push(m.areas.areas_cm2[p][j] / truth - 1.0);
        }
    }
    let n = errs.len() as f64;
    AreaErrors {
        bias: errs.iter().sum::<f64>() / n,
        mean_abs: errs.iter().map(|e| e.abs()).sum::<f64>() / n,
        max_abs: errs.iter().fold(0.0, |a, e| a.max(e.abs())),
    }
}

#[test]
fn areas_measured_on_the_phantom_match_the_truth_at_0_and_20_degrees_tilt() {
    let table = phantom_table(10);
    for tilt in [0.0, 20.0] {
        let spec = RenderSpec {
            tilt_deg: tilt,
            ..RenderSpec::default()
        };
        let r = Renderer::new(&spec, &table).expect("renderer");
        let request = SegmentRequest {
            seed_mm: Some(r.seed_mm()),
            ..SegmentRequest::default()
        };
        let m = measure_rendered(&r, &request);
        let e = area_errors(&r, &m);
        eprintln!(
            "tilt {tilt}: bias {:.4} mean |err| {:.4} max {:.4}; tilt measured {:.2} deg; {} positions; warnings {:?}",
            e.bias,
            e.mean_abs,
            e.max_abs,
            m.quality.tilt_deg,
            m.areas.positions_cm.len(),
            m.warnings
        );
        assert!(e.bias.abs() < 0.01, "tilt {tilt}: bias {}", e.bias);
        assert!(e.mean_abs < 0.01, "tilt {tilt}: mean abs {}", e.mean_abs);
        assert!(e.max_abs < 0.04, "tilt {tilt}: max {}", e.max_abs);
        assert!(
            (m.quality.tilt_deg - tilt).abs() < 1.0,
            "tilt {}",
            m.quality.tilt_deg
        );
        // By default the whole tube: from 1 cm below the stack's top (P0,
        // the table's start, with the renderer's 1 cm margin) to 2 mm short
        // of the stack's end (where the wall smoother has one side only).
        let x = &m.extent;
        assert_eq!((x.start_reason, x.end_reason), ("stack_top", "stack_end"));
        let d0 = (0..3)
            .map(|k| (x.start_mm[k] - r.seed_mm()[k]).powi(2))
            .sum::<f64>()
            .sqrt();
        assert!(d0 < 1.0, "the segment starts {d0} mm from P0");
        assert!((10.7..=10.9).contains(&x.length_cm), "{x:?}");
        assert_eq!(
            m.areas.positions_cm.len(),
            (x.length_cm * 10.0).round() as usize + 1
        );
        assert_eq!(m.quality.leaks, 0);
        // The centerline follows the phantom's.
        for (j, c) in m.centerline_mm.iter().enumerate().step_by(10) {
            let t = r.centerline_mm(r.centerline_x_cm(c[2]));
            let d = ((c[0] - t[0]).powi(2) + (c[1] - t[1]).powi(2)).sqrt();
            assert!(d < 0.2, "position {j}: centerline off by {d} mm");
        }
    }
}

#[test]
fn the_seed_is_found_automatically_in_the_descending_aorta() {
    let table = phantom_table(10);
    let r = Renderer::new(&RenderSpec::default(), &table).expect("renderer");
    let m = measure_rendered(&r, &SegmentRequest::default());
    assert_eq!(m.seed.source, "automatic");
    let s = m.seed.position_mm;
    let t = r.centerline_mm(r.centerline_x_cm(s[2]));
    let d = ((s[0] - t[0]).powi(2) + (s[1] - t[1]).powi(2)).sqrt();
    assert!(d < 2.0, "seed {s:?} is {d} mm from the centerline");
    let e = area_errors(&r, &m);
    assert!(e.mean_abs < 0.01, "{}", e.mean_abs);
}

#[test]
fn a_seed_outside_the_contrast_is_reported() {
    let table = phantom_table(10);
    let r = Renderer::new(&RenderSpec::default(), &table).expect("renderer");
    let s = r.seed_mm();
    let g = geometry(&r);
    let positions: Vec<[f64; 3]> = (0..r.slices()).map(|k| r.slice_position_mm(k)).collect();
    let phases: Vec<f64> = r.table().phases.iter().map(|p| p * 100.0).collect();
    let grid = StudyGrid {
        geometry: &g,
        slice_positions_mm: &positions,
        phases_percent: &phases,
        heart_rate_bpm: Some(60.0),
    };
    let request = SegmentRequest {
        seed_mm: Some([s[0] - 20.0, s[1] - 20.0, s[2]]),
        ..SegmentRequest::default()
    };
    let mut load = |k: usize| Ok(r.render_phase(k));
    match measure(&grid, &request, &mut load, &|_, _| true) {
        Ok(m) => assert!(
            m.warnings.iter().any(|w| w.contains("outside contrast")),
            "{:?}",
            m.warnings
        ),
        Err(e) => assert!(e.to_string().contains("segment"), "{e}"),
    }
    // A seed beyond the images is refused by name.
    let request = SegmentRequest {
        seed_mm: Some([s[0] + 500.0, s[1], s[2]]),
        ..SegmentRequest::default()
    };
    let e = measure(&grid, &request, &mut load, &|_, _| true).expect_err("outside");
    assert!(e.to_string().contains("outside the imaged volume"), "{e}");
}
