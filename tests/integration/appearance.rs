//! Segmentation across image appearance: the areas measured on anatomical
//! phantoms (wall, fat, lung, spine, plaques, branches, motion, curved
//! centerlines, correlated noise, wide point spread), rendered by point
//! sampling independently of the tube renderer, against their known S(t, x).

use crate::support::appearance::{
    errors, lumen_alone, matrix, measure_anatomy, try_measure_anatomy, wave_table, whole_aorta_as,
    whole_aorta_spec,
};
use crate::support::env;
use ctaflow::engine::window::WindowShape;
use ctaflow::imaging::measure::SegmentRequest;
use ctaflow::phantom::anatomy::{Anatomy, AnatomySpec};
use ctaflow::phantom::tube::{InflowShape, Phantom};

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
        "{name}: {e:?}, edge sigma {:.2} mm, noise bias {:+.2} %",
        m.quality.edge_sigma_mm,
        100.0 * m.quality.edge_noise_bias
    );
    assert_eq!(e.positions, 21, "{name}");
    let noisy = m.warnings.iter().any(|w| w.contains("edge is noisy"));
    if name.contains("(noisy)") {
        // Beyond the contrast to noise the edge can be read at: flagged,
        // and the areas are too large as the warning says.
        assert!(noisy, "{name}: {e:?} not flagged: {:?}", m.warnings);
        assert!(e.bias > 0.0, "{name}: {e:?}");
        return;
    }
    assert!(!noisy, "{name}: {:?}", m.warnings);
    let flagged = m.warnings.iter().any(|w| w.contains("blurred over"));
    if name.contains("out of range") {
        // The warning says the areas may be too large: they are.
        assert!(flagged, "{name}: {:?} not flagged: {:?}", e, m.warnings);
        assert!(e.bias > 0.0, "{name}: {e:?}");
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

/// The arch above the segment. Followed upwards on axial slices the lumen
/// stays round well into the bend, and below the arch the ascending aorta
/// is a round bright disc too: the automatic seed must take the descending
/// aorta, and the default segment must start 1 cm below where the bend
/// begins (arc length 0), with its areas right.
#[test]
fn the_default_segment_starts_below_the_arch() {
    let table = wave_table(3, 5.0, 4.5);
    for (radius, tilt, slice_mm) in [(35.0, 15.0, 2.0), (30.0, 0.0, 1.0)] {
        let spec = AnatomySpec {
            rows: 192,
            columns: 192,
            sub_px: 3,
            slice_spacing_mm: slice_mm,
            tilt_deg: tilt,
            arch_radius_mm: radius,
            spine_diameter_mm: 30.0,
            ..AnatomySpec::default()
        };
        let a = Anatomy::new(&spec, &table).expect("anatomy");
        let m = measure_anatomy(&a, &SegmentRequest::default());
        let x = &m.extent;
        let name = format!("arch radius {radius} mm, tilt {tilt} deg, {slice_mm} mm slices");
        eprintln!("{name}: seed {:?}, {x:?}", m.seed);
        // The ascending aorta lies 2 radii in front (-y) of the descending.
        let front = a.seed_mm()[1] - m.seed.position_mm[1];
        assert!(
            front < radius,
            "{name}: the seed is {front:.0} mm to the front"
        );
        assert_eq!(x.start_reason, "below_arch", "{name}: {x:?}");
        assert!(x.detail.contains("bends into the arch"), "{name}: {x:?}");
        let start = 10.0 * a.position_cm(x.start_mm);
        assert!(
            (8.0..=16.0).contains(&start),
            "{name}: the segment starts {start:.1} mm below the bend's beginning"
        );
        let e = errors(&a, &m);
        eprintln!("{name}: starts {start:.1} mm below the bend, {e:?}");
        assert!(e.bias.abs() <= 0.01 && e.max_abs <= 0.04, "{name}: {e:?}");
        assert_eq!(m.quality.leaks, 0, "{name}");
        if slice_mm < 2.0 {
            continue;
        }
        // A start asked for inside the arch (25 mm up the segment's axis
        // from its default start, some 12 mm past the bend) is refused by
        // name.
        let (s0, s1) = (x.start_mm, x.end_mm);
        let len = (0..3).map(|i| (s0[i] - s1[i]).powi(2)).sum::<f64>().sqrt();
        let up: [f64; 3] = std::array::from_fn(|i| s0[i] + 25.0 * (s0[i] - s1[i]) / len);
        let request = SegmentRequest {
            start_mm: Some(up),
            ..SegmentRequest::default()
        };
        let e = try_measure_anatomy(&a, &request).expect_err("a start inside the arch");
        let why = e.to_string();
        eprintln!("{name}: a start inside the arch: {why}");
        assert!(
            why.contains("above where the centerline bends into the arch")
                && why.contains("segment.start_mm"),
            "{name}: {why}"
        );
    }
}

/// The end-to-end aorta: a 27 cm tube (c = 5 m/s, reflecting outlet, the
/// forward solver's S(t, x)) seen through a 0.12 s box window at 10 phases
/// (the timing tag written), rendered curved and tilted with wall, fat and
/// lung; the stack shows its first 25.5 cm.
fn whole_aorta(noise_hu: f64, slice_mm: f64, seed: u64) -> (&'static Phantom, Anatomy) {
    whole_aorta_as(whole_aorta_spec(noise_hu, slice_mm, seed))
}

/// A straight aorta along the stack's axis stays put on the pixel grid, so
/// whatever the images or the segmentation get wrong as a function of the
/// lumen's radius is the same along the whole segment in every phase, and
/// the wave speed sees it whole. Noise-free, lumen alone, the end-to-end
/// study's waves (c = 5 m/s): each phase's area error averaged along the
/// segment, less their mean, is 0.00016 cm² RMS, asserted under 0.0003
/// (with the phantom's boundaries drawn as one-sample ramps 0.0008, and
/// with the wall's radius read between the contour points either side of
/// each ray 0.0008 again); c within 5 % (493 cm/s) and its interval
/// holding the truth.
#[test]
fn a_straight_aorta_on_the_grid_gives_its_wave_speed() {
    use ctaflow::engine::{AnalysisOptions, Method, reconstruct};
    let mut spec = whole_aorta_spec(0.0, 2.0, 1);
    lumen_alone(&mut spec);
    (spec.tilt_deg, spec.curve_radius_mm) = (0.0, 0.0);
    let (p, a) = whole_aorta_as(spec);
    let m = measure_anatomy(&a, &SegmentRequest::default());
    let xs: Vec<f64> = m.centerline_mm.iter().map(|c| a.position_cm(*c)).collect();
    let per_phase: Vec<f64> = m
        .areas
        .areas_cm2
        .iter()
        .enumerate()
        .map(|(k, row)| {
            let e: f64 = row
                .iter()
                .zip(&xs)
                .map(|(s, &x)| s - a.area_cm2(k, x))
                .sum();
            e / xs.len() as f64
        })
        .collect();
    let mean = per_phase.iter().sum::<f64>() / per_phase.len() as f64;
    let shared =
        (per_phase.iter().map(|e| (e - mean).powi(2)).sum::<f64>() / per_phase.len() as f64).sqrt();
    let options = AnalysisOptions {
        method: Method::Robust,
        temporal_window_s: Some(0.12),
        ..Default::default()
    };
    let r = reconstruct(&m.areas, &options).expect("reconstruct");
    let rb = r.robust.as_ref().expect("robust");
    let o = crate::support::robust::judge(rb, p);
    println!(
        "straight, noise-free: error shared along the segment {shared:.5} cm² RMS over the phases; c {:?} 90% {:?}, identified {}, Birge {:.1}",
        rb.wave_speed_cm_s, rb.wave_speed_ci90_cm_s, o.identified, o.birge
    );
    assert!(shared < 0.0003, "{per_phase:?}");
    assert!(o.c_covered, "{:?}", rb.wave_speed_ci90_cm_s);
    assert!(o.c_error < 0.05, "c off by {:.1} %", 100.0 * o.c_error);
}

/// End to end: a 25 cm curved descending aorta whose S(t, x) is the forward
/// solver's (c = 5 m/s, reflecting outlet) seen through a 0.12 s window at
/// 10 phases, rendered with wall, fat, lung and noise (pixels as point
/// samples of the blurred scene, the timing tag written), posted by STOW-RS
/// and analysed with defaults: automatic seed, the whole segment. Then the
/// same study with 10 cm asked for. Noise-free, c comes out 501 cm/s
/// (477-529, identified). At 15 HU noise on 2 mm slices the areas hold too
/// little of the wave speed to identify it (seeds 11-13: 474, 405, 479
/// cm/s, none identified): the answer must then be "not identified" with an
/// interval that holds the truth, and an identified one must be within 10 %.
#[tokio::test]
async fn a_whole_descending_aorta_posted_by_stow_rs_gives_its_wave_speed() {
    use ctaflow::engine::result::Robust;

    let (p, a) = whole_aorta(15.0, 2.0, 11);
    let files = crate::support::fixtures::read(
        &a.write_study(&crate::support::app::temp_dir("aorta-files"))
            .unwrap(),
    );
    let app = crate::support::app::App::start_in(
        &crate::support::app::temp_dir("aorta"),
        &["--workers", "1"],
    );
    for chunk in files.chunks(300) {
        let res = crate::support::studies::stow(&app, chunk).await;
        assert_eq!(res.status, 200, "{}", res.text);
    }
    let uid = a.study().study_uid();
    let analyse = |body: serde_json::Value| {
        let (app, uid) = (&app, &uid);
        async move {
            let bytes = serde_json::to_vec(&body).unwrap();
            let res = app
                .send(
                    reqwest::Method::POST,
                    "/v1/studies/{study_uid}/analyses",
                    &[uid],
                    "",
                    Some(("application/json", bytes)),
                    app.token.as_deref(),
                )
                .await;
            assert_eq!(res.status, 202, "{}", res.text);
            let id = res.json()["id"].as_str().unwrap().to_owned();
            app.wait_done(&id, std::time::Duration::from_secs(300))
                .await
        }
    };

    let whole = analyse(serde_json::json!({})).await;
    assert_eq!(whole["status"], "succeeded", "{}", whole["error"]);
    let res = &whole["result"];
    let extent = &res["segmentation"]["extent"];
    eprintln!("whole: {extent}");
    assert_eq!(res["segmentation"]["seed"]["source"], "automatic");
    assert_eq!(
        res["temporal_window_source"], "dicom",
        "{}",
        res["temporal_window_s"]
    );
    assert!(extent["length_cm"].as_f64().unwrap() >= 23.0, "{extent}");
    // The areas, against the tube's, at every position and phase.
    let measured: ctaflow::engine::AreaTable =
        serde_json::from_value(res["areas"].clone()).unwrap();
    let centerline: Vec<[f64; 3]> =
        serde_json::from_value(res["segmentation"]["centerline_mm"].clone()).unwrap();
    let errors: Vec<f64> = centerline
        .iter()
        .enumerate()
        .flat_map(|(j, c)| {
            let x = a.position_cm(*c);
            let row: Vec<f64> = (0..10)
                .map(|k| measured.areas_cm2[k][j] / a.area_cm2(k, x) - 1.0)
                .collect();
            row
        })
        .collect();
    let bias = errors.iter().sum::<f64>() / errors.len() as f64;
    let worst = errors.iter().fold(0.0f64, |m, e| m.max(e.abs()));
    eprintln!("whole: area bias {bias:+.4}, worst {worst:.4}");
    assert!(
        bias.abs() <= 0.01 && worst <= 0.04,
        "bias {bias}, worst {worst}"
    );
    // The wave speed: identified within 10 %, or not identified with its
    // 90 % interval holding the truth (an honest "not measured").
    let rb: Robust = serde_json::from_value(res["robust"].clone()).expect("robust");
    let o = crate::support::robust::judge(&rb, p);
    // The table states its smoother's shared error (11.875 slices of 2 mm
    // along a centerline tilted about 10°, 1 mm positions) and its size,
    // and the estimate fits with that covariance.
    let stated = measured
        .error_correlation_mm
        .expect("the table states its correlation");
    let tilt = res["segmentation"]["quality"]["tilt_deg"].as_f64().unwrap();
    assert!(
        (stated - 23.75 / tilt.to_radians().cos()).abs() < 0.01,
        "{stated} mm at {tilt}°"
    );
    let sd = measured
        .area_error_sd_cm2
        .as_ref()
        .expect("the table states its error");
    assert_eq!(sd.len(), measured.positions_cm.len());
    assert!(
        (15.0..40.0).contains(&rb.diagnostics.noise_correlation_samples),
        "{:?}",
        rb.diagnostics
    );
    eprintln!(
        "whole: c {:?} cm/s, 90 % {:?}, identified {}, flow error {:.3}, Birge {:.2}",
        rb.wave_speed_cm_s, rb.wave_speed_ci90_cm_s, o.identified, o.flow_error, o.birge
    );
    if o.identified {
        assert!(o.c_error <= 0.10 && o.flow_error <= 0.15, "{o:?}");
    } else {
        assert!(
            o.c_covered,
            "not identified, and the interval misses c: {o:?}"
        );
        assert_ne!(res["verdict"]["verdict"], "measured", "{}", res["verdict"]);
    }

    let short = analyse(serde_json::json!({"segment": {"length_cm": 10}})).await;
    assert_eq!(short["status"], "succeeded", "{}", short["error"]);
    let res = &short["result"];
    assert_eq!(res["segmentation"]["extent"]["end_reason"], "length");
    let rb: Robust = serde_json::from_value(res["robust"].clone()).expect("robust");
    let o = crate::support::robust::judge(&rb, p);
    eprintln!(
        "10 cm: c error {:.3}, identified {}",
        o.c_error, o.identified
    );
    assert!(!o.identified || o.c_error <= 0.20, "{o:?}");
}

/// What the images of the end-to-end study hold of the wave speed, by the
/// Cramér–Rao bound, for a method that knew every part of the scene but the
/// lumen's size: each slice of each phase tells the area to σ_A² = σ² / Σ
/// (∂I/∂A)² over its pixels (∂I/∂A from two noise-free renderings of areas
/// 1 % apart); slices are independent, so the table's bound at that noise
/// per slice (`information::bound`, as σ_A √(slice / 1 mm) on 1 mm
/// positions) is the images' own. Read from the lumen's edge alone (no wall
/// or fat), at 15 HU on 2 mm slices no method identifies c: the end-to-end
/// test asks for an honest answer there. The rendered wall's outer edge
/// moves with the lumen (its thickness is fixed) and tells more, but only
/// to a method that knows the thickness stays: one that must estimate it on
/// every slice (a real wall thins as the lumen widens) is back at the bare
/// lumen's bound, and with the levels unknown too (the bolus differs
/// between phases) well above it. The bound scales as the noise and as one
/// over the square root of the number of slices.
#[test]
fn the_images_bound_the_wave_speed() {
    let lumen_only = lumen_alone;
    let walled = |_: &mut AnatomySpec| {};
    let (area_15, c_15) = image_bound(15.0, 2.0, &lumen_only);
    let (area_6, c_6) = image_bound(6.0, 2.0, &lumen_only);
    let (area_1mm, c_1mm) = image_bound(15.0, 1.0, &lumen_only);
    let (area_wall, c_wall) = image_bound(15.0, 2.0, &walled);
    let (area_thick, c_thick) = image_bound_unknown(15.0, 2.0, &walled, &[WALL_THICKNESS]);
    let all = [WALL_THICKNESS, LEVELS[0], LEVELS[1], LEVELS[2]];
    let (area_all, c_all) = image_bound_unknown(15.0, 2.0, &walled, &all);
    println!(
        "σ_A per slice and c's bound, lumen's edge: 15 HU, 2 mm: {area_15:.4} cm², {:.1} %; 6 HU, 2 mm: {area_6:.4} cm², {:.1} %; 15 HU, 1 mm: {area_1mm:.4} cm², {:.1} %",
        100.0 * c_15,
        100.0 * c_6,
        100.0 * c_1mm,
    );
    println!(
        "with the wall, 15 HU, 2 mm: its thickness known {area_wall:.4} cm², {:.1} %; unknown {area_thick:.4} cm², {:.1} %; the levels unknown too {area_all:.4} cm², {:.1} %",
        100.0 * c_wall,
        100.0 * c_thick,
        100.0 * c_all
    );
    assert!((c_6 / c_15 - 0.4).abs() < 0.01, "{c_6} against {c_15}");
    assert!(
        (c_1mm / c_15 - 0.5f64.sqrt()).abs() < 0.03,
        "{c_1mm} against {c_15}"
    );
    assert!(c_wall < c_15, "the wall's edge tells nothing: {c_wall}");
    assert!(
        c_thick > c_wall && c_all > c_thick,
        "unknowns cost nothing: {c_wall} {c_thick} {c_all}"
    );
    let m = ctaflow::engine::AnalysisOptions::default().wave_speed_model_error;
    assert!(!crate::support::windowed::identifiable(c_15, m), "{c_15}");
    assert!(
        !crate::support::windowed::identifiable(c_thick, m),
        "{c_thick}"
    );
    assert!(crate::support::windowed::identifiable(c_6, m), "{c_6}");
}

/// σ_A (cm²) per slice and phase of the end-to-end rendering at `noise_hu`
/// and `slice_mm`, changed by `change`, and the bound on c it gives.
fn image_bound(noise_hu: f64, slice_mm: f64, change: &dyn Fn(&mut AnatomySpec)) -> (f64, f64) {
    image_bound_unknown(noise_hu, slice_mm, change, &[])
}

/// A part of the scene a method would have to estimate beside the area:
/// how it changes the spec, and the step its derivative image is taken
/// over (small enough that the rendering stays linear in it).
type Nuisance = (&'static dyn Fn(&mut AnatomySpec, f64), f64);

/// The wall's thickness, which a real wall does not keep as the lumen
/// pulsates (one value for the whole slice: the least a method must allow).
const WALL_THICKNESS: Nuisance = (&|s, h| s.wall_mm += h, 0.05);
/// The levels of lumen (the bolus differs between phases), wall and fat.
const LEVELS: [Nuisance; 3] = [
    (&|s, h| s.lumen_hu += h, 5.0),
    (&|s, h| s.wall_hu += h, 5.0),
    (&|s, h| s.fat_hu += h, 5.0),
];

/// As [`image_bound`], for a method that must also estimate `unknown` on
/// every slice: the area's variance is the (0, 0) element of the inverse
/// Fisher matrix of the derivative images (central differences; the area's
/// over ±0.5 %, beyond which the finely rendered window around the aorta
/// changes and the rendering stops being smooth in it).
fn image_bound_unknown(
    noise_hu: f64,
    slice_mm: f64,
    change: &dyn Fn(&mut AnatomySpec),
    unknown: &[Nuisance],
) -> (f64, f64) {
    let mut spec = whole_aorta_spec(0.0, slice_mm, 1);
    change(&mut spec);
    let p = crate::support::windowed::long_phantom(500.0, InflowShape::Harmonic, 27.0);
    let table = crate::support::windowed::windowed_table(p, 10, 0.12, WindowShape::Box);
    let render = |spec: &AnatomySpec, scale: f64| -> Vec<f64> {
        let mut t = table.clone();
        t.areas_cm2.iter_mut().flatten().for_each(|s| *s *= scale);
        let a = Anatomy::new(spec, &t).expect("anatomy");
        let k = a.slices() / 2;
        a.render_slice(0, k).into_iter().map(f64::from).collect()
    };
    let a0 = Anatomy::new(&spec, &table).expect("anatomy");
    let x = a0.position_cm(a0.slice_position_mm(a0.slices() / 2));
    let area = a0.area_cm2(0, x.clamp(0.0, 27.0));
    let diff = |lo: Vec<f64>, hi: Vec<f64>, step: f64| -> Vec<f64> {
        lo.iter().zip(&hi).map(|(a, b)| (b - a) / step).collect()
    };
    let eps = 0.005;
    let mut images = vec![diff(
        render(&spec, 1.0 - eps),
        render(&spec, 1.0 + eps),
        2.0 * eps * area,
    )];
    for (set, h) in unknown {
        let (mut lo, mut hi) = (spec.clone(), spec.clone());
        set(&mut lo, -h);
        set(&mut hi, *h);
        images.push(diff(render(&lo, 1.0), render(&hi, 1.0), 2.0 * h));
    }
    let k = images.len();
    let fisher = nalgebra::DMatrix::from_fn(k, k, |i, j| {
        let dot: f64 = images[i].iter().zip(&images[j]).map(|(a, b)| a * b).sum();
        dot / (noise_hu * noise_hu)
    });
    let sigma_area = fisher
        .try_inverse()
        .map_or(f64::INFINITY, |inv| inv[(0, 0)].sqrt());
    let case = crate::support::windowed::Case {
        c: 500.0,
        inflow: InflowShape::Harmonic,
        phases: 10,
        sigma: sigma_area * slice_mm.sqrt(),
        width_s: 0.12,
        shape: WindowShape::Box,
        length_cm: 27.0,
    };
    (sigma_area, crate::support::information::bound(&case).c_sd)
}

/// The snake's own precision on one slice against the images' bound: 60
/// noise draws at 15 HU of the end-to-end study's middle slice, each
/// segmented from a circle inside the lumen; the spread of the area over
/// the draws against the Cramér–Rao bound of that slice
/// ([`image_bound`]). On a bare lumen (no wall) the snake's edge read is
/// within 1.3 times the bound; with the 2 mm wall and the fat beside it,
/// whose outer edge's lobe widens the edge read and has to be separated
/// from it, within 2.4 times the bare lumen's bound and 1.5 times that of
/// a method that estimates the wall's thickness and the levels (the
/// figures in the README). NOISE and DRAWS vary it.
#[test]
fn the_snake_reads_a_slice_near_its_bound() {
    let bare = snake_spread(&lumen_alone);
    let walled = snake_spread(&|_: &mut AnatomySpec| {});
    let all = [WALL_THICKNESS, LEVELS[0], LEVELS[1], LEVELS[2]];
    let (unknown, _) = image_bound_unknown(env("NOISE", 15.0), 2.0, &|_| {}, &all);
    println!(
        "walled: spread {:.5} cm² against {unknown:.5} cm² for a method that estimates the wall's thickness and the levels",
        walled.0
    );
    assert!(bare.0 <= 1.3 * bare.1, "bare lumen: spread {bare:?}");
    assert!(
        walled.0 <= 2.4 * bare.1,
        "walled: spread {walled:?}, bare bound {}",
        bare.1
    );
    assert!(
        walled.0 <= 1.5 * unknown,
        "walled: spread {walled:?}, bound with the wall unknown {unknown}"
    );
}

/// The snake's spread of one slice's area (cm²) over noise draws of the
/// rendering `change` makes, and that slice's bound.
fn snake_spread(change: &dyn Fn(&mut AnatomySpec)) -> (f64, f64) {
    use ctaflow::imaging::filter::{Plane, gaussian};
    use ctaflow::imaging::snake::{EdgeMap, Snake, SnakeParams, polygon_area};
    let (noise, draws) = (env("NOISE", 15.0), env("DRAWS", 60.0) as u64);
    let (bound_area, _) = image_bound(noise, 2.0, change);
    let p = crate::support::windowed::long_phantom(500.0, InflowShape::Harmonic, 27.0);
    let table = crate::support::windowed::windowed_table(p, 10, 0.12, WindowShape::Box);
    let snake = Snake::new(SnakeParams::default());
    let mut areas = Vec::new();
    for seed in 1..=draws {
        let mut spec = whole_aorta_spec(noise, 2.0, seed);
        change(&mut spec);
        let a = Anatomy::new(&spec, &table).expect("anatomy");
        let (rows, cols) = (spec.rows as usize, spec.columns as usize);
        let img = a.render_slice(0, a.slices() / 2);
        // The lumen's centre and size from the pixels above its midpoint.
        let (mut n, mut sr, mut sc) = (0.0, 0.0, 0.0);
        for (i, &v) in img.iter().enumerate() {
            if v > 200 {
                n += 1.0;
                sr += (i / cols) as f64;
                sc += (i % cols) as f64;
            }
        }
        let radius = (n / std::f64::consts::PI).sqrt();
        let plane = Plane::crop(&img, cols, 0, 0, rows, cols);
        let smooth_px = snake.params().smooth_px;
        let smooth = gaussian(&plane, smooth_px);
        let levels = Some((spec.lumen_hu, spec.tissue_hu));
        let edges = EdgeMap::from_smoothed(plane, smooth, smooth_px, levels);
        let c = snake.run(&edges, &snake.circle([sr / n, sc / n], 0.7 * radius));
        let px = spec.pixel_spacing_mm;
        areas.push(polygon_area(&c.points).abs() * px * px / 100.0);
    }
    let mean = areas.iter().sum::<f64>() / areas.len() as f64;
    let var = areas.iter().map(|a| (a - mean).powi(2)).sum::<f64>() / (areas.len() - 1) as f64;
    println!(
        "{noise} HU, {draws} draws: area {mean:.4} cm², spread {:.5} cm², bound {bound_area:.5} cm²",
        var.sqrt()
    );
    (var.sqrt(), bound_area)
}
