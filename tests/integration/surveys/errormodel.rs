//! Surveys and probes of the error model of areas read from images
//! (errormodel.rs): the error's structure, the calibration over survey
//! settings, single draws. Each prints what it finds; run one with the
//! command in its doc comment.

use crate::support::env;
use crate::support::errormodel::{
    Draw, Scene, pulsatile_error_sd, realistic_spec, robust, run_draw_from,
};
use ctaflow::engine::window::WindowShape;
use ctaflow::phantom::anatomy::{Anatomy, AnatomySpec};
use ctaflow::phantom::tube::InflowShape;

/// The structure of the segmented areas' error on the realistic scene:
/// per noise seed, the error's spread, its low-frequency power and the
/// warnings; the research switches leave out one feature of the scene.
///
/// Run: `cargo test --release --test integration surveys::errormodel::error_structure -- --ignored --nocapture`.
/// Knobs (environment): NOISE (HU, 20), SLICE (mm, 1), SEEDS (last seed, 3),
/// FIRST (first seed, 1), PHASES (10), NO_BRANCH=1, NO_CALC=1, NO_MOTION=1,
/// DUMP=1 (every error), SCENE_CACHE=dir (keeps renderings).
#[test]
#[ignore = "survey: cargo test --release --test integration surveys::errormodel::error_structure -- --ignored --nocapture"]
fn error_structure() {
    let (noise, slice, seeds) = (env("NOISE", 20.0), env("SLICE", 1.0), env("SEEDS", 3.0));
    let mut spec = realistic_spec(noise, slice, 1);
    // Research switches: leave out a feature of the scene.
    if env("NO_BRANCH", 0.0) > 0.0 {
        spec.branches = 0;
    }
    if env("NO_CALC", 0.0) > 0.0 {
        spec.calcifications = 0;
    }
    if env("NO_MOTION", 0.0) > 0.0 {
        spec.motion_mm = 0.0;
    }
    let p = crate::support::windowed::long_phantom(500.0, InflowShape::Harmonic, 27.0);
    let t0 = std::time::Instant::now();
    let scene = Scene::new(&spec, p, env("PHASES", 10.0) as usize, 0.15);
    eprintln!("rendered in {:?}", t0.elapsed());
    for seed in env("FIRST", 1.0) as u64..=seeds as u64 {
        let t0 = std::time::Instant::now();
        let m = scene.measure(seed).expect("measure");
        let t_measure = t0.elapsed();
        let stated = m
            .areas
            .area_error_sd_cm2
            .as_ref()
            .map(|s| (s.iter().map(|v| v * v).sum::<f64>() / s.len() as f64).sqrt());
        let seen = pulsatile_error_sd(&scene.anatomy, &m);
        low_frequency_power(&scene.anatomy, &m);
        if env("DUMP", 0.0) > 0.0 {
            dump_errors(&scene.anatomy, &m);
        }
        eprintln!("warnings: {:?}", m.warnings);
        let rb = robust(&m.areas);
        eprintln!(
            "seed {seed} ({t_measure:?}, {:.1} cm, {}): error stated {stated:.5?} seen {seen:.5}; c {:?} 90% {:?} identified {} Birge {:.2} tau {:.1} noise {:.5}",
            m.extent.length_cm,
            m.extent.end_reason,
            rb.wave_speed_cm_s.map(|c| c.round()),
            rb.wave_speed_ci90_cm_s.map(|c| c.map(|c| c.round())),
            rb.identified,
            rb.diagnostics.birge_ratio,
            rb.diagnostics.noise_correlation_samples,
            rb.noise_cm2
        );
    }
}

/// The calibration survey over renderings of this project's anatomical
/// phantom: per setting, the stated intervals against the errors seen.
///
/// Run: `cargo test --release --test integration surveys::errormodel::calibration -- --ignored --nocapture`.
/// Knobs (environment): DRAWS (noise seeds per setting, 30), SETTINGS=i,j (some
/// settings only), SCENE_CACHE=dir (keeps renderings between runs),
/// TABLE_DIR=dir (keeps each draw's area table as `{setting}-{seed}.json`).
#[test]
#[ignore = "survey: cargo test --release --test integration surveys::errormodel::calibration -- --ignored --nocapture"]
fn calibration() {
    let draws = env("DRAWS", 30.0) as u64;
    let pick: Option<Vec<usize>> = std::env::var("SETTINGS")
        .ok()
        .map(|s| s.split(',').filter_map(|v| v.parse().ok()).collect());
    let mut all = Vec::new();
    for (i, s) in survey_settings().into_iter().enumerate() {
        if pick.as_ref().is_some_and(|p| !p.contains(&i)) {
            continue;
        }
        let p = crate::support::windowed::long_phantom(s.wave_speed_cm_s, s.inflow, s.tube_cm);
        let t0 = std::time::Instant::now();
        let scene = Scene::new(&s.spec, p, s.phases, s.window_s);
        eprintln!("{}: rendered in {:?}", s.name, t0.elapsed());
        let d: Vec<Draw> = (1..=draws)
            .map(|seed| run_draw(&scene, seed, &format!("{i}-{seed}")))
            .collect();
        for (seed, x) in d.iter().enumerate() {
            eprintln!("  seed {}: {x:?}", seed + 1);
        }
        let m = summarise(&d);
        eprintln!(
            "| {} | {} | {:.0} % | {:.1} % | {:.1} % | {:.1} % | {}/{} | {:.2} | {:.1} | {:.2} |",
            s.name,
            m.draws,
            100.0 * m.covered as f64 / m.draws as f64,
            100.0 * m.median_half_width,
            100.0 * m.spread90,
            100.0 * m.median_error,
            m.identified,
            m.identified_wrong,
            m.median_birge,
            m.shortest_cm,
            m.median_stated_over_seen
        );
        all.extend(d);
    }
    let m = summarise(&all);
    eprintln!(
        "all {} draws: interval holds c in {:.1} %, {} identified ({} of them missing c)",
        m.draws,
        100.0 * m.covered as f64 / m.draws as f64,
        m.identified,
        m.identified_wrong
    );
}

/// The brightest voxel of every slice of the realistic scene's clean
/// rendering: where its calcifications are and how bright.
///
/// Run: `cargo test --release --test integration surveys::errormodel::calcium_peaks -- --ignored --nocapture`.
/// Knobs (environment): SCENE_CACHE=dir (keeps renderings).
#[test]
#[ignore = "survey: cargo test --release --test integration surveys::errormodel::calcium_peaks -- --ignored --nocapture"]
fn calcium_peaks() {
    let spec = realistic_spec(10.0, 1.0, 1);
    let p = crate::support::windowed::long_phantom(500.0, InflowShape::Harmonic, 27.0);
    let scene = Scene::new(&spec, p, 10, 0.15);
    let plane = (spec.rows * spec.columns) as usize;
    let peaks: Vec<String> = (0..scene.anatomy.slices())
        .map(|k| {
            let m = scene.clean[0][k * plane..(k + 1) * plane]
                .iter()
                .fold(f32::MIN, |a, &b| a.max(b));
            format!("{k}:{m:.0}")
        })
        .filter(|s| {
            s.split(':')
                .nth(1)
                .is_some_and(|v| v.parse::<f64>().unwrap() > 420.0)
        })
        .collect();
    eprintln!("slices brighter than 420 HU: {}", peaks.join(" "));
}

/// The windowed truth table of a setting with errors drawn from the stated
/// covariance of a segmented table (no imaging): what the estimator does
/// when the error model holds exactly.
///
/// Run: `cargo test --release --test integration surveys::errormodel::truth_with_model_errors -- --ignored --nocapture`.
/// Knobs (environment): SETTING=i (2), SD (cm²), DRAWS, PHASES, WINDOW_S,
/// MEAN_FLOW (cm³/s) to vary the setting's, SCENE_CACHE=dir.
#[test]
#[ignore = "survey: cargo test --release --test integration surveys::errormodel::truth_with_model_errors -- --ignored --nocapture"]
fn truth_with_model_errors() {
    use ctaflow::engine::robust::covariance::AreaErrors;
    use rand::SeedableRng;
    use rand_distr::{Distribution, StandardNormal};
    let s = &survey_settings()[env("SETTING", 2.0) as usize];
    let p = match std::env::var("MEAN_FLOW").ok().and_then(|v| v.parse().ok()) {
        // The pulse scales with the mean flow: a weaker one is more linear.
        Some(q) => Box::leak(Box::new(
            ctaflow::phantom::tube::PhantomSpec {
                wave_speed_cm_s: s.wave_speed_cm_s,
                inflow: s.inflow,
                segment_length_cm: s.tube_cm,
                mean_flow_cm3_s: q,
                ..Default::default()
            }
            .build()
            .expect("phantom"),
        )),
        None => crate::support::windowed::long_phantom(s.wave_speed_cm_s, s.inflow, s.tube_cm),
    };
    let phases = env("PHASES", s.phases as f64) as usize;
    let window_s = env("WINDOW_S", s.window_s);
    let mut table = crate::support::windowed::windowed_table(p, phases, window_s, WindowShape::Box);
    table.temporal_window_s = Some(window_s);
    let n = table.positions_cm.len();
    table.error_correlation_mm = Some(11.875 * s.spec.slice_spacing_mm);
    table.area_error_sd_cm2 = Some(vec![env("SD", 0.0023); n]);
    let errors = AreaErrors::of_table(&table);
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
    let mut gauss = || -> f64 { StandardNormal.sample(&mut rng) };
    let mut e = vec![0.0; n];
    let sd = env("SD", 0.0023);
    for draw in 0..env("DRAWS", 10.0) as usize {
        let mut t = table.clone();
        for row in t.areas_cm2.iter_mut() {
            errors.draw(&mut e, &mut gauss);
            row.iter_mut().zip(&e).for_each(|(a, v)| *a += sd * v);
        }
        let rb = robust(&t);
        let d = run_draw_from(&rb, p);
        eprintln!(
            "draw {draw}: c {:.3} {:?} identified {} Birge {:.2} harmonics {}/{} aliases {:?}",
            d.c_ratio,
            d.ci.map(|c| c.map(|c| (c * 1000.0).round() / 1000.0)),
            d.identified,
            d.birge,
            rb.diagnostics.wave_speed_harmonics,
            rb.diagnostics.harmonics,
            rb.diagnostics.aliased_harmonics
        );
    }
}

/// One draw of a survey setting with the robust estimate's diagnostics
/// (the segment's extent, quality and warnings too).
///
/// Run: `cargo test --release --test integration surveys::errormodel::one_draw -- --ignored --nocapture`.
/// Knobs (environment): SETTING=i (6), SEED (1), SCENE_CACHE=dir.
#[test]
#[ignore = "survey: cargo test --release --test integration surveys::errormodel::one_draw -- --ignored --nocapture"]
fn one_draw() {
    let s = &survey_settings()[env("SETTING", 6.0) as usize];
    let p = crate::support::windowed::long_phantom(s.wave_speed_cm_s, s.inflow, s.tube_cm);
    let scene = Scene::new(&s.spec, p, s.phases, s.window_s);
    let m = scene.measure(env("SEED", 1.0) as u64).expect("measure");
    eprintln!(
        "extent {:?}\nquality {:?}\nwarnings {:?}\nseed {:?}",
        m.extent, m.quality, m.warnings, m.seed
    );
    let rb = robust(&m.areas);
    eprintln!(
        "c {:?} ci {:?}\n{}",
        rb.wave_speed_cm_s,
        rb.wave_speed_ci90_cm_s,
        serde_json::to_string_pretty(&rb.diagnostics).unwrap_or_default()
    );
}

/// The table's error against the truth projected on the first Legendre
/// polynomials along the segment (orthonormal on the positions), per
/// temporal harmonic 1..=3, against what the stated covariance predicts.
fn low_frequency_power(a: &Anatomy, m: &ctaflow::imaging::measure::Measurement) {
    use ctaflow::engine::robust::covariance::AreaErrors;
    use nalgebra::Complex;
    let np = m.areas.phases.len();
    let n = m.centerline_mm.len();
    let xs: Vec<f64> = m.centerline_mm.iter().map(|c| a.position_cm(*c)).collect();
    let model = AreaErrors::of_table(&m.areas);
    let s2 = model.stated_sd_cm2().unwrap_or(1.0).powi(2);
    // Orthonormal polynomials by Gram-Schmidt on the positions.
    let t: Vec<f64> = (0..n)
        .map(|j| 2.0 * j as f64 / (n - 1) as f64 - 1.0)
        .collect();
    let mut basis: Vec<Vec<f64>> = Vec::new();
    for order in 0..12 {
        let mut v: Vec<f64> = t.iter().map(|x| x.powi(order)).collect();
        for u in &basis {
            let d: f64 = u.iter().zip(&v).map(|(a, b)| a * b).sum();
            v.iter_mut().zip(u).for_each(|(b, a)| *b -= d * a);
        }
        let norm = v.iter().map(|x| x * x).sum::<f64>().sqrt();
        v.iter_mut().for_each(|x| *x /= norm);
        basis.push(v);
    }
    let mut line = Vec::new();
    for (order, u) in basis.iter().enumerate() {
        let uc: Vec<Complex<f64>> = u.iter().map(|&v| Complex::new(v, 0.0)).collect();
        let predicted = s2 * model.quadratic(&uc) / np as f64;
        let mut seen = 0.0;
        for h in 1..=3 {
            let (mut re, mut im) = (0.0, 0.0);
            for j in 0..n {
                let (mut er, mut ei) = (0.0, 0.0);
                for k in 0..np {
                    let e = m.areas.areas_cm2[k][j] - a.area_cm2(k, xs[j]);
                    let th = std::f64::consts::TAU * (h * k) as f64 / np as f64;
                    er += e * th.cos() / np as f64;
                    ei -= e * th.sin() / np as f64;
                }
                re += u[j] * er;
                im += u[j] * ei;
            }
            seen += (re * re + im * im) / 3.0;
        }
        line.push(format!("{order}:{:.2}", seen / predicted));
    }
    eprintln!(
        "low-frequency power seen / stated, by polynomial order: {}",
        line.join(" ")
    );
}

/// The first harmonic of the table's error along the segment (every 2 mm)
/// and the contours' raw pulsatile scatter per slice (every 2 slices).
fn dump_errors(a: &Anatomy, m: &ctaflow::imaging::measure::Measurement) {
    let np = m.areas.phases.len();
    let xs: Vec<f64> = m.centerline_mm.iter().map(|c| a.position_cm(*c)).collect();
    let line: Vec<String> = (0..xs.len())
        .step_by(2)
        .map(|j| {
            let (mut re, mut im) = (0.0, 0.0);
            for k in 0..np {
                let e = m.areas.areas_cm2[k][j] - a.area_cm2(k, xs[j]);
                let th = std::f64::consts::TAU * k as f64 / np as f64;
                re += e * th.cos() / np as f64;
                im -= e * th.sin() / np as f64;
            }
            format!("{}:{:.1}", j, 1e4 * (re * re + im * im).sqrt())
        })
        .collect();
    eprintln!(
        "harmonic-1 error, 1e-4 cm², by position: {}",
        line.join(" ")
    );
    let pc = &m.contours;
    let slices: Vec<usize> = pc[0].slices.iter().map(|c| c.slice).collect();
    let line: Vec<String> = slices
        .iter()
        .step_by(2)
        .map(|&k| {
            let areas: Vec<f64> = pc
                .iter()
                .filter_map(|p| p.slices.iter().find(|c| c.slice == k).map(|c| c.area_mm2))
                .collect();
            let mean = areas.iter().sum::<f64>() / areas.len() as f64;
            let flags: String = pc[0]
                .slices
                .iter()
                .find(|c| c.slice == k)
                .map(|c| {
                    format!(
                        "{}{}",
                        if c.bridged { "b" } else { "" },
                        if c.calcium { "c" } else { "" }
                    )
                })
                .unwrap_or_default();
            format!("{k}:{:.1}{flags}", mean)
        })
        .collect();
    eprintln!("contour mean areas, mm², by slice: {}", line.join(" "));
    let h1: Vec<String> = slices
        .iter()
        .map(|&k| {
            let (mut re, mut im) = (0.0, 0.0);
            for (i, p) in pc.iter().enumerate() {
                let a = p
                    .slices
                    .iter()
                    .find(|c| c.slice == k)
                    .map_or(0.0, |c| c.area_mm2);
                let th = std::f64::consts::TAU * i as f64 / np as f64;
                re += a * th.cos() / np as f64;
                im -= a * th.sin() / np as f64;
            }
            let flags: String = pc
                .iter()
                .map(|p| match p.slices.iter().find(|c| c.slice == k) {
                    Some(c) if c.bridged => 'b',
                    Some(c) if c.calcium => 'c',
                    _ => '.',
                })
                .collect();
            format!(
                "{k}:{:.2}{}",
                (re * re + im * im).sqrt(),
                if flags.contains(['b', 'c']) {
                    flags
                } else {
                    String::new()
                }
            )
        })
        .collect();
    eprintln!(
        "contour harmonic-1 amplitude, mm², by slice: {}",
        h1.join(" ")
    );
    let zs: Vec<String> = (0..xs.len())
        .step_by(10)
        .map(|j| format!("{j}:{:.1}", m.centerline_mm[j][2]))
        .collect();
    eprintln!(
        "position: centerline z: {}; slice 0 z {:.1}, 1 z {:.1}",
        zs.join(" "),
        a.slice_position_mm(0)[2],
        a.slice_position_mm(1)[2]
    );
}

#[rustfmt::skip]
fn survey_settings() -> Vec<Setting> {
    let base = |noise: f64, slice: f64| realistic_spec(noise, slice, 1);
    let plain = |mut s: AnatomySpec| {
        (
            s.calcifications,
            s.branches,
            s.motion_mm,
            s.noise_correlation_mm,
        ) = (0, 0, 0.0, 0.0);
        s
    };
    // The study of a setting: (wave speed cm/s, inflow, tube cm, phases, window s).
    let set = |name, spec, (c, inflow, tube_cm, phases, window_s)| Setting {
        name,
        spec,
        wave_speed_cm_s: c,
        inflow,
        tube_cm,
        phases,
        window_s,
    };
    use InflowShape::{Harmonic, Physiological};
    vec![
        set("realistic 20 HU corr, 1 mm, 10 ph, 0.15 s", base(20.0, 1.0), (500.0, Harmonic, 27.0, 10, 0.15)),
        set("realistic 10 HU corr, 1 mm, 10 ph, 0.15 s", base(10.0, 1.0), (500.0, Harmonic, 27.0, 10, 0.15)),
        set("realistic 10 HU corr, 1 mm, 20 ph, 0.10 s, physiological", base(10.0, 1.0), (500.0, Physiological, 27.0, 20, 0.10)),
        set("plain tube 10 HU white, 2 mm, 10 ph, 0.125 s, 4 m/s", plain(base(10.0, 2.0)), (400.0, Harmonic, 27.0, 10, 0.125)),
        set("realistic 30 HU corr, 0.6 mm, 20 ph, 0.075 s, 8 m/s", base(30.0, 0.6), (800.0, Physiological, 32.0, 20, 0.075)),
        set("realistic 15 HU corr, 2 mm, 10 ph, 0.175 s, 10 m/s, 30 cm", base(15.0, 2.0), (1000.0, Physiological, 32.0, 10, 0.175)),
        set("realistic 20 HU corr, 1 mm, 10 ph, 0.15 s, physiological", base(20.0, 1.0), (500.0, Physiological, 27.0, 10, 0.15)),
    ]
}

/// One noise draw of `scene`, segmented and analysed; with TABLE_DIR set,
/// its area table is kept there as `{tag}.json` (for `ctaflow analyze --areas`).
pub fn run_draw(scene: &Scene, seed: u64, tag: &str) -> Draw {
    let truth = scene.phantom.truth.wave_speed_cm_s;
    let m = scene.measure(seed).expect("measure");
    if let Ok(dir) = std::env::var("TABLE_DIR") {
        let path = std::path::Path::new(&dir).join(format!("{tag}.json"));
        let json = serde_json::to_vec(&m.areas).expect("table as JSON");
        std::fs::write(&path, json).expect("write the table");
    }
    let stated = m.areas.area_error_sd_cm2.as_ref().map_or(f64::NAN, |s| {
        (s.iter().map(|v| v * v).sum::<f64>() / s.len() as f64).sqrt()
    });
    let seen = pulsatile_error_sd(&scene.anatomy, &m);
    let rb = robust(&m.areas);
    Draw {
        c_ratio: rb.wave_speed_cm_s.unwrap_or(f64::NAN) / truth,
        ci: rb.wave_speed_ci90_cm_s.map(|c| c.map(|c| c / truth)),
        identified: rb.identified,
        birge: rb.diagnostics.birge_ratio,
        length_cm: m.extent.length_cm,
        stated_over_seen: stated / seen,
    }
}

pub fn summarise(draws: &[Draw]) -> Summary {
    let mut ratios: Vec<f64> = draws.iter().map(|d| d.c_ratio).collect();
    ratios.sort_by(f64::total_cmp);
    let q =
        |p: f64| ratios[((p * (ratios.len() - 1) as f64).round() as usize).min(ratios.len() - 1)];
    Summary {
        draws: draws.len(),
        covered: draws.iter().filter(|d| d.covered()).count(),
        identified: draws.iter().filter(|d| d.identified).count(),
        identified_wrong: draws
            .iter()
            .filter(|d| d.identified && !d.covered())
            .count(),
        median_half_width: crate::support::robust::median(
            draws.iter().map(Draw::half_width).collect(),
        ),
        spread90: 0.5 * (q(0.95) - q(0.05)),
        median_error: crate::support::robust::median(
            draws.iter().map(|d| (d.c_ratio - 1.0).abs()).collect(),
        ),
        median_birge: crate::support::robust::median(draws.iter().map(|d| d.birge).collect()),
        shortest_cm: draws
            .iter()
            .map(|d| d.length_cm)
            .fold(f64::INFINITY, f64::min),
        median_stated_over_seen: crate::support::robust::median(
            draws.iter().map(|d| d.stated_over_seen).collect(),
        ),
    }
}

/// The per-setting figures of the survey: coverage of the 90 % interval,
/// its median half-width against the draws' own 90 % spread, identified.
pub struct Summary {
    pub draws: usize,
    pub covered: usize,
    pub identified: usize,
    pub identified_wrong: usize,
    pub median_half_width: f64,
    pub spread90: f64,
    pub median_error: f64,
    pub median_birge: f64,
    pub shortest_cm: f64,
    pub median_stated_over_seen: f64,
}

/// One setting of the calibration survey: a rendering and its study.
pub struct Setting {
    pub name: &'static str,
    pub spec: AnatomySpec,
    pub wave_speed_cm_s: f64,
    pub inflow: InflowShape,
    pub tube_cm: f64,
    pub phases: usize,
    pub window_s: f64,
}
