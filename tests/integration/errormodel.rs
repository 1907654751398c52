//! The error model of areas read from images: probes.

use crate::support::errormodel::{
    Scene, pulsatile_error_sd, realistic_spec, robust, run_draw_from,
};
use ctaflow::imaging::measure::SegmentRequest;
use ctaflow::phantom::anatomy::{Anatomy, AnatomySpec};
use ctaflow::phantom::tube::InflowShape;

/// Small side branches (radius 1-3 mm, leaving in any direction, on 1 and
/// 2 mm slices) do not end the segment: the contour that leaves the lumen
/// into one is bridged, and the aorta is followed on to the stack's end,
/// its areas right; the coeliac trunk (radius 3.5 mm, anterior) still
/// ends it.
#[test]
fn small_branches_do_not_end_the_segment() {
    let table = crate::support::appearance::wave_table(3, 10.0, 4.5);
    for (radius, seed, slice_mm) in [(1.0, 1, 1.0), (2.0, 3, 2.0), (3.0, 5, 1.0)] {
        let spec = AnatomySpec {
            sub_px: 3,
            slice_spacing_mm: slice_mm,
            branches: 5,
            branch_radius_mm: radius,
            noise_hu: 20.0,
            seed,
            ..AnatomySpec::default()
        };
        let a = Anatomy::new(&spec, &table).expect("anatomy");
        let m = crate::support::appearance::measure_anatomy(&a, &SegmentRequest::default());
        let x = &m.extent;
        eprintln!(
            "branches of {radius} mm (seed {seed}): {:.1} cm, {} ({} bridged) at {:?}; runs {:?}",
            x.length_cm,
            x.end_reason,
            m.quality.bridged,
            a.branch_positions_mm(),
            bridged_runs(&m)
        );
        assert_eq!(
            x.end_reason, "stack_end",
            "radius {radius}, seed {seed}: {x:?}"
        );
        let e = crate::support::appearance::errors(&a, &m);
        assert!(
            e.bias.abs() <= 0.01 && e.max_abs <= 0.04,
            "radius {radius}: {e:?}"
        );
    }
    let spec = AnatomySpec {
        sub_px: 3,
        branches: 3,
        branch_radius_mm: 2.0,
        coeliac_mm: 80.0,
        noise_hu: 20.0,
        ..AnatomySpec::default()
    };
    let a = Anatomy::new(&spec, &table).expect("anatomy");
    let m = crate::support::appearance::measure_anatomy(&a, &SegmentRequest::default());
    let end = 10.0 * a.position_cm(m.extent.end_mm);
    eprintln!(
        "coeliac at 80 mm: ends {end:.1} mm along, {:?}; runs {:?}",
        m.extent,
        bridged_runs(&m)
    );
    assert_eq!(m.extent.end_reason, "branch", "{:?}", m.extent);
    assert!((70.0..=80.0).contains(&end), "ends {end:.1} mm along");
}

/// One bridged stretch: first slice, slices, largest area over the last
/// good one's, centroid shift of the first from the last good (px).
type Run = (usize, usize, f64, [f64; 2]);

/// Per phase, the bridged stretches.
fn bridged_runs(m: &ctaflow::imaging::measure::Measurement) -> Vec<Vec<Run>> {
    let centroid = |c: &ctaflow::imaging::measure::SliceContour| {
        let n = c.points_px.len() as f64;
        let s = c
            .points_px
            .iter()
            .fold([0.0, 0.0], |a, p| [a[0] + p[0], a[1] + p[1]]);
        [s[0] / n, s[1] / n]
    };
    m.contours
        .iter()
        .map(|pc| {
            let mut runs = Vec::new();
            let mut i = 0;
            while i < pc.slices.len() {
                if pc.slices[i].bridged {
                    let start = i;
                    while i < pc.slices.len() && pc.slices[i].bridged {
                        i += 1;
                    }
                    let good = &pc.slices[start.saturating_sub(1)];
                    let worst = pc.slices[start..i]
                        .iter()
                        .map(|c| c.area_mm2 / good.area_mm2)
                        .fold(0.0, f64::max);
                    let (a, b) = (centroid(good), centroid(&pc.slices[start]));
                    runs.push((
                        pc.slices[start].slice,
                        i - start,
                        (worst * 100.0).round() / 100.0,
                        [
                            ((b[0] - a[0]) * 10.0).round() / 10.0,
                            ((b[1] - a[1]) * 10.0).round() / 10.0,
                        ],
                    ));
                } else {
                    i += 1;
                }
            }
            runs
        })
        .collect()
}

/// The error a segmented table states is the error it has: on a 12 cm
/// curved, tilted aorta with wall, fat, lung, calcified plaques, small
/// branches, 1 mm of motion and 20 HU noise correlated over 0.4 mm (10
/// phases through 0.15 s), the stated size of one phase's area error
/// (area_error_sd_cm2, from the contours' scatter through the wall
/// smoother) is within 0.7-1.4 of the table's real pulsatile error against
/// the rendering's truth, in each of four noise draws; the harmonics then
/// agree under the stated covariance (Birge ratio below 3) where read as
/// white noise they disagree; and the 90 % interval holds c in at least
/// three of the four.
#[test]
fn a_segmented_table_states_the_error_it_has() {
    let mut spec = realistic_spec(20.0, 1.0, 1);
    (spec.rows, spec.columns, spec.sub_px) = (128, 128, 2);
    let p = crate::support::windowed::long_phantom(500.0, InflowShape::Harmonic, 14.0);
    let scene = Scene::new(&spec, p, 10, 0.15);
    let mut held = 0;
    for seed in 1..=4 {
        let m = scene.measure(seed).expect("measure");
        let stated = m.areas.area_error_sd_cm2.as_ref().expect("stated");
        let stated = (stated.iter().map(|v| v * v).sum::<f64>() / stated.len() as f64).sqrt();
        let seen = pulsatile_error_sd(&scene.anatomy, &m);
        let rb = robust(&m.areas);
        let mut white = m.areas.clone();
        (white.error_correlation_mm, white.area_error_sd_cm2) = (None, None);
        let rw = robust(&white);
        let d = run_draw_from(&rb, p);
        held += usize::from(d.covered());
        eprintln!(
            "seed {seed}: {:.1} cm; error stated {stated:.5}, seen {seen:.5} ({:.2}); Birge {:.2} (as white {:.1}); c {:.3} {:?}",
            m.extent.length_cm,
            stated / seen,
            rb.diagnostics.birge_ratio,
            rw.diagnostics.birge_ratio,
            d.c_ratio,
            d.ci
        );
        assert!(
            (0.7..=1.4).contains(&(stated / seen)),
            "seed {seed}: {stated} vs {seen}"
        );
        assert!(rb.diagnostics.birge_ratio < 3.0, "seed {seed}");
    }
    assert!(held >= 3, "{held} of 4 intervals hold c");
}
