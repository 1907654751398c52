//! The realistic scene of the error-model tests and surveys: a rendered
//! anatomy with branches, calcifications and motion over a windowed tube
//! (`Scene`, its renderings optionally kept in SCENE_CACHE), measured and
//! judged draw by draw.

use ctaflow::engine::window::WindowShape;
use ctaflow::imaging::measure::SegmentRequest;
use ctaflow::phantom::anatomy::{Anatomy, AnatomySpec};

/// The whole aorta of the appearance tests on a finer grid, with the
/// clutter of a real scan: correlated noise, calcifications, branches and
/// motion.
pub fn realistic_spec(noise_hu: f64, slice_mm: f64, seed: u64) -> AnatomySpec {
    AnatomySpec {
        rows: 160,
        columns: 160,
        pixel_spacing_mm: 0.7,
        noise_correlation_mm: 0.4,
        calcifications: 6,
        branches: 6,
        branch_radius_mm: 1.3,
        motion_mm: 1.0,
        ..crate::support::appearance::whole_aorta_spec(noise_hu, slice_mm, seed)
    }
}

/// One rendered scene (the noise-free images of every phase, kept as f32)
/// over which many noise draws are segmented.
pub struct Scene {
    pub anatomy: Anatomy,
    pub phantom: &'static ctaflow::phantom::tube::Phantom,
    pub clean: Vec<Vec<f32>>,
    /// The temporal window the phases were rendered through, s: what a
    /// study's timing tags would tell the analysis.
    pub window_s: f64,
}

impl Scene {
    pub fn new(
        spec: &AnatomySpec,
        phantom: &'static ctaflow::phantom::tube::Phantom,
        phases: usize,
        window_s: f64,
    ) -> Self {
        let mut table =
            crate::support::windowed::windowed_table(phantom, phases, window_s, WindowShape::Box);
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
                window_s,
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
            window_s,
        }
    }

    /// The scene with the noise of `seed` (0: none), segmented with defaults;
    /// its table states the window (as a study's timing tags would).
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
        let mut m = crate::support::appearance::measure_anatomy_with(
            a,
            &SegmentRequest::default(),
            &mut load,
        )?;
        m.areas.temporal_window_s = Some(self.window_s);
        Ok(m)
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

/// The robust estimate of a table with default options.
pub fn robust(table: &ctaflow::engine::AreaTable) -> ctaflow::engine::result::Robust {
    let options = ctaflow::engine::AnalysisOptions {
        method: ctaflow::engine::Method::Robust,
        ..Default::default()
    };
    ctaflow::engine::reconstruct(table, &options)
        .expect("reconstruct")
        .robust
        .expect("robust")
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

/// The draw's figures from a robust result on the phantom `p`.
pub fn run_draw_from(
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
