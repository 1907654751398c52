//! Surveys and probes of the segmentation across image appearance
//! (appearance.rs): the settings matrix, the end-to-end aorta's calibration
//! and the sources of its wave speed error. Each prints what it finds; run
//! one with the command in its doc comment.

use crate::support::appearance::{
    errors, lumen_alone, matrix, measure_anatomy, wave_table, whole_aorta_as, whole_aorta_spec,
};
use crate::support::env;
use ctaflow::engine::AreaTable;
use ctaflow::imaging::measure::SegmentRequest;
use ctaflow::phantom::anatomy::{Anatomy, AnatomySpec};
use ctaflow::phantom::tube::Phantom;

/// The areas measured across image appearance, setting by setting of the
/// matrix `areas_are_right_across_image_appearance_*` checks, printed rather
/// than judged.
///
/// Run: `cargo test --release --test integration surveys::appearance::survey -- --ignored --nocapture`.
/// Knobs (environment): SURVEY=name (the settings whose name contains it),
/// SURVEY_SET=json (fields laid over each rendering, e.g.
/// '{"pixel_model":"box"}'), SURVEY_LENGTH_CM (segment length, 2).
#[test]
#[ignore = "survey: cargo test --release --test integration surveys::appearance::survey -- --ignored --nocapture"]
fn survey() {
    // SURVEY_LENGTH_CM: a longer segment than the matrix's 2 cm, so the
    // later phases are tracked in several runs.
    let length = env("SURVEY_LENGTH_CM", 2.0);
    let table = wave_table(4, length, 4.5);
    let only = std::env::var("SURVEY").unwrap_or_default();
    for (name, mut spec) in matrix().into_iter().filter(|(n, _)| n.contains(&only)) {
        if let Ok(v) = std::env::var("SURVEY_SET") {
            // SURVEY_SET='{"pixel_model":"box"}': fields over the rendering's.
            let mut j = serde_json::to_value(&spec).unwrap();
            for (k, x) in
                serde_json::from_str::<serde_json::Map<String, serde_json::Value>>(&v).unwrap()
            {
                j[k] = x;
            }
            spec = serde_json::from_value(j).unwrap();
        }
        let a = Anatomy::new(&spec, &table).expect("anatomy");
        let request = SegmentRequest {
            seed_mm: Some(a.seed_mm()),
            length_cm: Some(length),
            ..SegmentRequest::default()
        };
        let m = measure_anatomy(&a, &request);
        let e = errors(&a, &m);
        eprintln!(
            "{name:40} bias {:+.2} % mean |e| {:.2} % max {:.2} % ({} positions) edge sigma {:.2} mm noise bias {:+.2} % warnings {:?}",
            100.0 * e.bias,
            100.0 * e.mean_abs,
            100.0 * e.max_abs,
            e.positions,
            m.quality.edge_sigma_mm,
            100.0 * m.quality.edge_noise_bias,
            m.warnings
        );
    }
}

/// Whether "identified" holds the truth on segmented areas, over many
/// noise draws of the end-to-end rendering (seeds 1..=DRAWS): how many draws
/// are identified and how many of those hold c = 5 m/s in their interval
/// (about 35 s a draw).
///
/// Run: `cargo test --release --test integration surveys::appearance::segmented_calibration -- --ignored --nocapture`.
/// Knobs (environment): NOISE (HU, 9), SLICE (mm, 2), DRAWS (20).
#[test]
#[ignore = "survey: cargo test --release --test integration surveys::appearance::segmented_calibration -- --ignored --nocapture"]
fn segmented_calibration() {
    use ctaflow::engine::{AnalysisOptions, Method, reconstruct};
    let (noise, slice, draws) = (env("NOISE", 9.0), env("SLICE", 2.0), env("DRAWS", 20.0));
    let options = AnalysisOptions {
        method: Method::Robust,
        temporal_window_s: Some(0.12),
        ..Default::default()
    };
    let (mut identified, mut held, mut held_all, mut errors) = (0, 0, 0, Vec::new());
    for seed in 1..=draws as u64 {
        let (p, a) = whole_aorta_as(whole_aorta_spec(noise, slice, seed));
        let m = measure_anatomy(&a, &SegmentRequest::default());
        let r = reconstruct(&m.areas, &options).expect("reconstruct");
        let rb = r.robust.as_ref().expect("robust");
        let o = crate::support::robust::judge(rb, p);
        identified += o.identified as usize;
        held += (o.identified && o.c_covered) as usize;
        held_all += o.c_covered as usize;
        errors.push(o.c_error);
        eprintln!(
            "seed {seed}: c {:?} 90% {:?} identified {} held {} correlated over {:.1}, Birge {:.2}",
            rb.wave_speed_cm_s.map(|c| c.round()),
            rb.wave_speed_ci90_cm_s.map(|c| c.map(|c| c.round())),
            o.identified,
            o.c_covered,
            rb.diagnostics.noise_correlation_samples,
            o.birge
        );
    }
    eprintln!(
        "{noise} HU, {slice} mm slices, {draws} draws: {identified} identified, {held} of them hold c; all draws: {held_all} hold c, median |c error| {:.1} %",
        100.0 * crate::support::robust::median(errors)
    );
}

/// Where the end-to-end wave speed error comes from: the rendered 25 cm
/// aorta segmented directly (no server), its area error split into the
/// part constant over the cycle and the pulsatile part, and the robust
/// estimate on the truth with each part added.
///
/// Run: `cargo test --release --test integration surveys::appearance::sources_of_the_wave_speed_error -- --ignored --nocapture`.
/// Knobs (environment): NOISE (HU, 15), SLICE (mm, 2), SEED (11), PLAIN=1 (no
/// wall, fat or lung), STRAIGHT=1 (no curve or tilt), SUB (samples per pixel
/// side), W (the pulsatile errors smoothed over ±W samples, 5).
#[test]
#[ignore = "survey: cargo test --release --test integration surveys::appearance::sources_of_the_wave_speed_error -- --ignored --nocapture"]
fn sources_of_the_wave_speed_error() {
    let (p, a) = whole_aorta_as(survey_spec());
    let (measured, xs) = measure_timed(&a);
    let e = Errors::against_truth(&a, measured, &xs);
    print_error_structure(&e);
    reconstruct_with_each_part(&e, p, &xs);
}

/// The whole aorta at the knobs NOISE, SLICE, SEED, PLAIN, STRAIGHT, SUB.
fn survey_spec() -> AnatomySpec {
    let mut spec = whole_aorta_spec(
        env("NOISE", 15.0),
        env("SLICE", 2.0),
        env("SEED", 11.0) as u64,
    );
    // PLAIN=1: no wall, fat or lung; STRAIGHT=1: no curve or tilt; SUB=n
    // samples per pixel side.
    if env("PLAIN", 0.0) > 0.0 {
        lumen_alone(&mut spec);
    }
    if env("STRAIGHT", 0.0) > 0.0 {
        (spec.tilt_deg, spec.curve_radius_mm) = (0.0, 0.0);
    }
    spec.sub_px = env("SUB", spec.sub_px as f64) as usize;
    spec
}

/// Measures the anatomy, saying how long it took, and returns the areas
/// measured and the true positions (cm) of the measured centerline.
fn measure_timed(a: &Anatomy) -> (AreaTable, Vec<f64>) {
    let t0 = std::time::Instant::now();
    let m = measure_anatomy(a, &SegmentRequest::default());
    eprintln!(
        "rendered and measured in {:?}: {:?}",
        t0.elapsed(),
        m.extent
    );
    let measured = m.areas.clone();
    let xs: Vec<f64> = m.centerline_mm.iter().map(|c| a.position_cm(*c)).collect();
    eprintln!(
        "positions: measured {:.3}..{:.3}, true {:.3}..{:.3}",
        measured.positions_cm[0],
        measured.positions_cm.last().unwrap(),
        xs[0],
        xs.last().unwrap()
    );
    (measured, xs)
}

/// The measured areas' errors against the truth, 10 phases by `n`
/// positions: `resid`, and its static part (the mean over the phases)
/// `static_r`.
struct Errors {
    measured: AreaTable,
    truth: Vec<Vec<f64>>,
    resid: Vec<Vec<f64>>,
    static_r: Vec<f64>,
    n: usize,
}

impl Errors {
    fn against_truth(a: &Anatomy, measured: AreaTable, xs: &[f64]) -> Errors {
        let n = xs.len();
        let truth: Vec<Vec<f64>> = (0..10)
            .map(|k| xs.iter().map(|&x| a.area_cm2(k, x)).collect())
            .collect();
        let resid: Vec<Vec<f64>> = (0..10)
            .map(|k| {
                (0..n)
                    .map(|j| measured.areas_cm2[k][j] - truth[k][j])
                    .collect()
            })
            .collect();
        let static_r: Vec<f64> = (0..n)
            .map(|j| (0..10).map(|k| resid[k][j]).sum::<f64>() / 10.0)
            .collect();
        Errors {
            measured,
            truth,
            resid,
            static_r,
            n,
        }
    }

    /// The RMS of `v` over the phases and positions.
    fn sd(&self, v: &dyn Fn(usize, usize) -> f64) -> f64 {
        let mut s = 0.0;
        for k in 0..10 {
            for j in 0..self.n {
                s += v(k, j).powi(2);
            }
        }
        (s / (10 * self.n) as f64).sqrt()
    }
}

/// The errors' parts, their correlation along the segment, the worst, and
/// their relation to the pulsation phase by phase and harmonic by harmonic.
fn print_error_structure(e: &Errors) {
    let (measured, truth, resid, static_r) = (&e.measured, &e.truth, &e.resid, &e.static_r);
    let n = e.n;
    let sd = |v: &dyn Fn(usize, usize) -> f64| e.sd(v);
    eprintln!(
        "residual RMS {:.5}, static part RMS {:.5}, pulsatile part RMS {:.5}",
        sd(&|k, j| resid[k][j]),
        sd(&|_, j| static_r[j]),
        sd(&|k, j| resid[k][j] - static_r[j])
    );
    // The pulsatile errors' own integrated correlation time along the
    // segment (against the truth, nothing fitted): the sum of their
    // autocorrelation over lags up to a quarter of the positions.
    let autocov = |lag: usize| -> f64 {
        (0..10)
            .map(|k| {
                (0..n - lag)
                    .map(|j| (resid[k][j] - static_r[j]) * (resid[k][j + lag] - static_r[j + lag]))
                    .sum::<f64>()
            })
            .sum()
    };
    let c0 = autocov(0);
    let mut tau = 1.0;
    let mut line = Vec::new();
    for lag in 1..n / 4 {
        tau += 2.0 * autocov(lag) / c0;
        if lag % 10 == 0 {
            line.push(format!("{lag}: {tau:.1}"));
        }
    }
    eprintln!(
        "pulsatile errors' correlation time summed to lag {}",
        line.join(", ")
    );
    let worst = (0..n)
        .flat_map(|j| (0..10).map(move |k| (k, j)))
        .max_by(|a, b| {
            let e = |(k, j): (usize, usize)| (resid[k][j] - static_r[j]).abs();
            e(*a).total_cmp(&e(*b))
        });
    if let Some((k, j)) = worst {
        eprintln!(
            "worst pulsatile error {:+.4} cm² at phase {k}, {:.1} cm (static there {:+.4})",
            resid[k][j] - static_r[j],
            measured.positions_cm[j],
            static_r[j]
        );
    }
    // Per phase: the pulsatile error's mean along the segment against the
    // true pulsation's there.
    let line: Vec<String> = (0..10)
        .map(|k| {
            let e = (0..n).map(|j| resid[k][j] - static_r[j]).sum::<f64>() / n as f64;
            let t = (0..n)
                .map(|j| truth[k][j] - (0..10).map(|i| truth[i][j]).sum::<f64>() / 10.0)
                .sum::<f64>()
                / n as f64;
            format!("{e:+.5}/{t:+.3}")
        })
        .collect();
    eprintln!("per phase, mean error/pulsation: {}", line.join(" "));
    // Per harmonic along the segment: the measured harmonic against the
    // true one (gain − 1 and phase), which tells a gain error from a shift.
    let harmonic = |v: &dyn Fn(usize) -> f64, m: usize| {
        let (mut re, mut im) = (0.0, 0.0);
        for k in 0..10 {
            let th = std::f64::consts::TAU * (m * k) as f64 / 10.0;
            re += v(k) * th.cos();
            im -= v(k) * th.sin();
        }
        (re, im)
    };
    for m in 1..=3 {
        let line: Vec<String> = (0..n)
            .step_by(25)
            .map(|j| {
                let (mr, mi) = harmonic(&|k| measured.areas_cm2[k][j], m);
                let (tr, ti) = harmonic(&|k| truth[k][j], m);
                let t2 = tr * tr + ti * ti;
                let (gr, gi) = ((mr * tr + mi * ti) / t2, (mi * tr - mr * ti) / t2);
                format!(
                    "{:+.2}%/{:+.1}mrad",
                    100.0 * ((gr * gr + gi * gi).sqrt() - 1.0),
                    1000.0 * gi.atan2(gr)
                )
            })
            .collect();
        eprintln!("harmonic {m} every 2.5 cm: {}", line.join(" "));
    }
}

/// The robust estimate on the measured areas, on the truth, and on the
/// truth with each part of the error added.
fn reconstruct_with_each_part(e: &Errors, p: &Phantom, xs: &[f64]) {
    use ctaflow::engine::{AnalysisOptions, Method, reconstruct};
    let (measured, truth, resid, static_r) = (&e.measured, &e.truth, &e.resid, &e.static_r);
    let n = e.n;
    let sd = |v: &dyn Fn(usize, usize) -> f64| e.sd(v);
    let options = AnalysisOptions {
        method: Method::Robust,
        temporal_window_s: Some(0.12),
        ..Default::default()
    };
    let run = |name: &str, areas: Vec<Vec<f64>>, positions: Vec<f64>| {
        let mut t = measured.clone();
        t.areas_cm2 = areas;
        t.positions_cm = positions;
        let r = reconstruct(&t, &options).unwrap();
        let rb = r.robust.as_ref().unwrap();
        let o = crate::support::robust::judge(rb, p);
        eprintln!(
            "{name:>28}: c {:?} 90% {:?} identified {} flow {:.3} Birge {:.2}, correlated over {:.1}",
            rb.wave_speed_cm_s.map(|c| c.round()),
            rb.wave_speed_ci90_cm_s.map(|c| c.map(|c| c.round())),
            o.identified,
            o.flow_error,
            o.birge,
            rb.diagnostics.noise_correlation_samples
        );
    };
    let x0 = xs[0];
    let true_pos: Vec<f64> = xs.iter().map(|x| x - x0).collect();
    run(
        "measured",
        measured.areas_cm2.clone(),
        measured.positions_cm.clone(),
    );
    run(
        "measured, true x",
        measured.areas_cm2.clone(),
        true_pos.clone(),
    );
    run("truth", truth.clone(), true_pos.clone());
    let add = |f: &dyn Fn(usize, usize) -> f64| -> Vec<Vec<f64>> {
        (0..10)
            .map(|k| (0..n).map(|j| truth[k][j] + f(k, j)).collect())
            .collect()
    };
    run("truth + static", add(&|_, j| static_r[j]), true_pos.clone());
    run(
        "truth + pulsatile",
        add(&|k, j| resid[k][j] - static_r[j]),
        true_pos.clone(),
    );
    run(
        "truth x measured",
        truth.clone(),
        measured.positions_cm.clone(),
    );
    // The same errors given to other phases (a cyclic shift of 3): what
    // stays is their structure along the segment, not their relation to
    // the signal.
    run(
        "truth + pulsatile, shifted",
        add(&|k, j| resid[(k + 3) % 10][j] - static_r[j]),
        true_pos.clone(),
    );
    // The part of the pulsatile error that follows the signal: a gain g(x)
    // on the true pulsation at each position (least squares over the
    // phases), and what is left without it.
    let pulse = |k: usize, j: usize| truth[k][j] - (0..10).map(|i| truth[i][j]).sum::<f64>() / 10.0;
    let gain: Vec<f64> = (0..n)
        .map(|j| {
            let (num, den) = (0..10).fold((0.0, 0.0), |(a, b), k| {
                let d = pulse(k, j);
                (a + (resid[k][j] - static_r[j]) * d, b + d * d)
            });
            num / den.max(f64::MIN_POSITIVE)
        })
        .collect();
    let g_mean = gain.iter().sum::<f64>() / n as f64;
    let g_sd = (gain.iter().map(|g| (g - g_mean).powi(2)).sum::<f64>() / n as f64).sqrt();
    eprintln!(
        "gain on the pulsation: mean {:+.2} %, sd along x {:.2} %; error RMS in it {:.5} of {:.5}",
        100.0 * g_mean,
        100.0 * g_sd,
        sd(&|k, j| gain[j] * pulse(k, j)),
        sd(&|k, j| resid[k][j] - static_r[j])
    );
    run(
        "truth + gain part",
        add(&|k, j| gain[j] * pulse(k, j)),
        true_pos.clone(),
    );
    run(
        "truth + pulsatile - gain part",
        add(&|k, j| resid[k][j] - static_r[j] - gain[j] * pulse(k, j)),
        true_pos.clone(),
    );
    // White noise of the same RMS, independent between positions.
    let rms = sd(&|k, j| resid[k][j] - static_r[j]);
    let mut zero = measured.clone();
    zero.areas_cm2 = vec![vec![0.0; n]; 10];
    let white = crate::support::robust::noisy(&zero, rms, 7).areas_cm2;
    run("truth + white", add(&|k, j| white[k][j]), true_pos.clone());
    // The pulsatile errors smoothed over ±W samples (W env, default 5)
    // along the segment: how their correlation matters.
    let w = env("W", 5.0) as usize;
    run(
        "truth + pulsatile, smoothed",
        add(&|k, j| {
            let (a, b) = (j.saturating_sub(w), (j + w).min(n - 1));
            (a..=b).map(|i| resid[k][i] - static_r[i]).sum::<f64>() / (b - a + 1) as f64
        }),
        true_pos.clone(),
    );
}
