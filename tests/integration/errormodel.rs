//! The error model of areas read from images: probes.

use ctaflow::engine::window::WindowShape;
use ctaflow::imaging::measure::SegmentRequest;
use ctaflow::phantom::anatomy::{Anatomy, AnatomySpec, PixelModel};
use ctaflow::phantom::tube::InflowShape;

fn env(k: &str, d: f64) -> f64 {
    std::env::var(k)
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(d)
}

pub fn realistic_spec(noise_hu: f64, slice_mm: f64, seed: u64) -> AnatomySpec {
    AnatomySpec {
        rows: 160,
        columns: 160,
        pixel_spacing_mm: 0.7,
        slice_spacing_mm: slice_mm,
        tilt_deg: -10.0,
        curve_radius_mm: 600.0,
        plane_deg: 80.0,
        margin_below_mm: -15.0,
        sub_px: 3,
        noise_hu,
        noise_correlation_mm: 0.4,
        calcifications: 6,
        branches: 6,
        branch_radius_mm: 1.3,
        motion_mm: 1.0,
        seed,
        pixel_model: PixelModel::Point,
        ..AnatomySpec::default()
    }
}

/// One rendered scene (the noise-free images of every phase, kept as f32)
/// over which many noise draws are segmented.
pub struct Scene {
    pub anatomy: Anatomy,
    pub phantom: &'static ctaflow::phantom::tube::Phantom,
    clean: Vec<Vec<f32>>,
}

impl Scene {
    pub fn new(
        spec: &AnatomySpec,
        phantom: &'static ctaflow::phantom::tube::Phantom,
        phases: usize,
        window_s: f64,
    ) -> Self {
        let mut table =
            crate::windowed::windowed_table(phantom, phases, window_s, WindowShape::Box);
        table.temporal_window_s = Some(window_s);
        let anatomy = Anatomy::new(spec, &table).expect("anatomy");
        let slices = anatomy.slices();
        // Research runs may keep renderings between runs (SCENE_CACHE=dir).
        let cache = std::env::var("SCENE_CACHE").ok().map(|dir| {
            use std::hash::{Hash, Hasher};
            let mut hasher = std::collections::hash_map::DefaultHasher::new();
            serde_json::to_string(&(spec, &table))
                .unwrap()
                .hash(&mut hasher);
            std::path::PathBuf::from(dir).join(format!("{:016x}.f32", hasher.finish()))
        });
        if let Some(bytes) = cache.as_ref().and_then(|c| std::fs::read(c).ok()) {
            let all: Vec<f32> = bytes
                .chunks_exact(4)
                .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
                .collect();
            let per = all.len() / phases;
            let clean = all.chunks(per).map(<[f32]>::to_vec).collect();
            return Self {
                anatomy,
                phantom,
                clean,
            };
        }
        let clean: Vec<Vec<f32>> = std::thread::scope(|s| {
            let handles: Vec<_> = (0..2)
                .map(|t| {
                    let a = &anatomy;
                    s.spawn(move || {
                        (0..phases)
                            .filter(|p| p % 2 == t)
                            .map(|p| {
                                let v: Vec<f32> = (0..slices)
                                    .flat_map(|k| a.render_clean(p, k))
                                    .map(|v| v as f32)
                                    .collect();
                                (p, v)
                            })
                            .collect::<Vec<_>>()
                    })
                })
                .collect();
            let mut all: Vec<(usize, Vec<f32>)> = handles
                .into_iter()
                .flat_map(|h| h.join().unwrap())
                .collect();
            all.sort_by_key(|(p, _)| *p);
            all.into_iter().map(|(_, v)| v).collect()
        });
        if let Some(c) = &cache {
            let _ = std::fs::create_dir_all(c.parent().unwrap());
            let bytes: Vec<u8> = clean
                .iter()
                .flatten()
                .flat_map(|v| v.to_le_bytes())
                .collect();
            let _ = std::fs::write(c, bytes);
        }
        Self {
            anatomy,
            phantom,
            clean,
        }
    }

    /// The scene with the noise of `seed` (0: none), segmented with defaults.
    pub fn measure(
        &self,
        seed: u64,
    ) -> Result<ctaflow::imaging::measure::Measurement, ctaflow::imaging::measure::MeasureError>
    {
        let a = &self.anatomy;
        let spec = a.spec();
        let plane = (spec.rows * spec.columns) as usize;
        let mut load = |p: usize| {
            Ok((0..a.slices())
                .flat_map(|k| {
                    let clean: Vec<f64> = self.clean[p][k * plane..(k + 1) * plane]
                        .iter()
                        .map(|&v| f64::from(v))
                        .collect();
                    if seed == 0 {
                        clean.iter().map(|v| v.round() as i16).collect()
                    } else {
                        a.with_noise(clean, p, k, seed)
                    }
                })
                .collect())
        };
        crate::appearance::measure_anatomy_with(a, &SegmentRequest::default(), &mut load)
    }
}

/// The table's pulsatile error against the truth: per phase, RMS over the
/// positions of each temporal harmonic times √N (the size of one phase's
/// error that would give it), averaged over harmonics 1..=3.
pub fn pulsatile_error_sd(a: &Anatomy, m: &ctaflow::imaging::measure::Measurement) -> f64 {
    let np = m.areas.phases.len();
    let n = m.centerline_mm.len();
    let xs: Vec<f64> = m.centerline_mm.iter().map(|c| a.position_cm(*c)).collect();
    let mut total = 0.0;
    for h in 1..=3 {
        let mut acc = 0.0;
        for (j, &x) in xs.iter().enumerate() {
            let (mut re, mut im) = (0.0, 0.0);
            for k in 0..np {
                let e = m.areas.areas_cm2[k][j] - a.area_cm2(k, x);
                let th = std::f64::consts::TAU * (h * k) as f64 / np as f64;
                re += e * th.cos() / np as f64;
                im -= e * th.sin() / np as f64;
            }
            acc += re * re + im * im;
        }
        total += (acc / n as f64 * np as f64).sqrt() / 3.0;
    }
    total
}

#[test]
#[ignore]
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
    let p = crate::windowed::long_phantom(500.0, InflowShape::Harmonic, 27.0);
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

/// Small side branches (radius 1-3 mm, leaving in any direction, on 1 and
/// 2 mm slices) do not end the segment: the contour that leaves the lumen
/// into one is bridged, and the aorta is followed on to the stack's end,
/// its areas right; the coeliac trunk (radius 3.5 mm, anterior) still
/// ends it.
#[test]
fn small_branches_do_not_end_the_segment() {
    let table = crate::appearance::wave_table(3, 10.0, 4.5);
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
        let m = crate::appearance::measure_anatomy(&a, &SegmentRequest::default());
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
        let e = crate::appearance::errors(&a, &m);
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
    let m = crate::appearance::measure_anatomy(&a, &SegmentRequest::default());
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

/// What one draw of a setting gave.
#[derive(Debug, Clone)]
pub struct Draw {
    pub c_ratio: f64,
    pub ci: [Option<f64>; 2],
    pub identified: bool,
    pub birge: f64,
    pub length_cm: f64,
    pub stated_over_seen: f64,
}

impl Draw {
    pub fn covered(&self) -> bool {
        self.ci[0].is_none_or(|l| l <= 1.0) && self.ci[1].is_none_or(|h| h >= 1.0)
    }

    /// Half the interval's width over the true c (infinite when open).
    pub fn half_width(&self) -> f64 {
        match self.ci {
            [Some(l), Some(h)] => 0.5 * (h - l),
            _ => f64::INFINITY,
        }
    }
}

pub fn run_draw(scene: &Scene, seed: u64) -> Draw {
    let truth = scene.phantom.truth.wave_speed_cm_s;
    let m = scene.measure(seed).expect("measure");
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
        median_half_width: crate::robust::median(draws.iter().map(Draw::half_width).collect()),
        spread90: 0.5 * (q(0.95) - q(0.05)),
        median_error: crate::robust::median(
            draws.iter().map(|d| (d.c_ratio - 1.0).abs()).collect(),
        ),
        median_birge: crate::robust::median(draws.iter().map(|d| d.birge).collect()),
        shortest_cm: draws
            .iter()
            .map(|d| d.length_cm)
            .fold(f64::INFINITY, f64::min),
        median_stated_over_seen: crate::robust::median(
            draws.iter().map(|d| d.stated_over_seen).collect(),
        ),
    }
}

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
    let set = |name, spec, c, inflow, tube_cm, phases, window_s| Setting {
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
        set(
            "realistic 20 HU corr, 1 mm, 10 ph, 0.15 s",
            base(20.0, 1.0),
            500.0,
            Harmonic,
            27.0,
            10,
            0.15,
        ),
        set(
            "realistic 10 HU corr, 1 mm, 10 ph, 0.15 s",
            base(10.0, 1.0),
            500.0,
            Harmonic,
            27.0,
            10,
            0.15,
        ),
        set(
            "realistic 10 HU corr, 1 mm, 20 ph, 0.10 s, physiological",
            base(10.0, 1.0),
            500.0,
            Physiological,
            27.0,
            20,
            0.10,
        ),
        set(
            "plain tube 10 HU white, 2 mm, 10 ph, 0.125 s, 4 m/s",
            plain(base(10.0, 2.0)),
            400.0,
            Harmonic,
            27.0,
            10,
            0.125,
        ),
        set(
            "realistic 30 HU corr, 0.6 mm, 20 ph, 0.075 s, 8 m/s",
            base(30.0, 0.6),
            800.0,
            Physiological,
            32.0,
            20,
            0.075,
        ),
        set(
            "realistic 15 HU corr, 2 mm, 10 ph, 0.175 s, 10 m/s, 30 cm",
            base(15.0, 2.0),
            1000.0,
            Physiological,
            32.0,
            10,
            0.175,
        ),
        set(
            "realistic 20 HU corr, 1 mm, 10 ph, 0.15 s, physiological",
            base(20.0, 1.0),
            500.0,
            Physiological,
            27.0,
            10,
            0.15,
        ),
    ]
}

/// The calibration survey over renderings of this project's anatomical
/// phantom (DRAWS noise seeds per setting, default 30; SETTINGS=i,j picks
/// some): `SCENE_CACHE=/tmp/scenes cargo test --release --test integration
/// errormodel::calibration -- --ignored --nocapture`.
#[test]
#[ignore]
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
        let p = crate::windowed::long_phantom(s.wave_speed_cm_s, s.inflow, s.tube_cm);
        let t0 = std::time::Instant::now();
        let scene = Scene::new(&s.spec, p, s.phases, s.window_s);
        eprintln!("{}: rendered in {:?}", s.name, t0.elapsed());
        let d: Vec<Draw> = (1..=draws).map(|seed| run_draw(&scene, seed)).collect();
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

#[test]
#[ignore]
fn calcium_peaks() {
    let spec = realistic_spec(10.0, 1.0, 1);
    let p = crate::windowed::long_phantom(500.0, InflowShape::Harmonic, 27.0);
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
    let p = crate::windowed::long_phantom(500.0, InflowShape::Harmonic, 14.0);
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

/// The robust estimate of a table with default options.
fn robust(table: &ctaflow::engine::AreaTable) -> ctaflow::engine::result::Robust {
    let options = ctaflow::engine::AnalysisOptions {
        method: ctaflow::engine::Method::Robust,
        ..Default::default()
    };
    ctaflow::engine::reconstruct(table, &options)
        .expect("reconstruct")
        .robust
        .expect("robust")
}

/// The draw's figures from a robust result on the phantom `p`.
fn run_draw_from(
    rb: &ctaflow::engine::result::Robust,
    p: &ctaflow::phantom::tube::Phantom,
) -> Draw {
    let truth = p.truth.wave_speed_cm_s;
    Draw {
        c_ratio: rb.wave_speed_cm_s.unwrap_or(f64::NAN) / truth,
        ci: rb.wave_speed_ci90_cm_s.map(|c| c.map(|c| c / truth)),
        identified: rb.identified,
        birge: rb.diagnostics.birge_ratio,
        length_cm: f64::NAN,
        stated_over_seen: f64::NAN,
    }
}

/// The windowed truth table of a setting with errors drawn from the stated
/// covariance of a segmented table (no imaging): what the estimator does
/// when the error model holds exactly. SETTING=i, SD (cm²), DRAWS, and
/// PHASES, WINDOW_S, MEAN_FLOW (cm³/s) to vary the setting's.
#[test]
#[ignore]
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
        None => crate::windowed::long_phantom(s.wave_speed_cm_s, s.inflow, s.tube_cm),
    };
    let phases = env("PHASES", s.phases as f64) as usize;
    let window_s = env("WINDOW_S", s.window_s);
    let mut table = crate::windowed::windowed_table(p, phases, window_s, WindowShape::Box);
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

/// One draw of a survey setting with the robust estimate's diagnostics:
/// SETTING=i SEED=s.
#[test]
#[ignore]
fn one_draw() {
    let s = &survey_settings()[env("SETTING", 6.0) as usize];
    let p = crate::windowed::long_phantom(s.wave_speed_cm_s, s.inflow, s.tube_cm);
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
