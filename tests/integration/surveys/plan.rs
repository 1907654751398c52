//! The protocol planner against rendered studies: per protocol, the
//! planner's expected spread of the wave speed beside the spread of the
//! product's own estimates over noise draws of one rendering of the
//! anatomical phantom (realistic: curved, tilted, wall, fat, lung,
//! calcified plaques, small branches, motion), the physiological pulse.

use crate::support::env;
use crate::support::errormodel::{Scene, realistic_spec, robust};
use ctaflow::phantom::tube::InflowShape;
use ctaflow::plan::{self, Protocol, WaveSpeeds};

/// One protocol of the survey.
fn protocols() -> Vec<Protocol> {
    let p = |length_cm, phases, temporal_window_s, slice_mm, noise_hu, c| Protocol {
        length_cm,
        phases,
        temporal_window_s,
        slice_thickness_mm: slice_mm,
        slice_spacing_mm: slice_mm,
        pixel_mm: 0.7,
        noise_hu,
        heart_rate_bpm: 60.0,
        wave_speed_m_s: WaveSpeeds::One(c),
        lumen_hu: 350.0,
    };
    vec![
        p(25.0, 10, 0.15, 1.0, 20.0, 5.0),
        p(25.0, 20, 0.10, 1.0, 10.0, 5.0),
        p(20.0, 10, 0.15, 2.0, 15.0, 5.0),
        p(30.0, 20, 0.10, 1.0, 30.0, 5.0),
        p(25.0, 20, 0.10, 2.0, 20.0, 8.0),
        p(20.0, 20, 0.075, 0.6, 10.0, 5.0),
    ]
}

/// Per protocol: the planner's SD of c and P(measured) against the draws'
/// spread (half their 5-95 % range over 1.645, and 1.4826 MAD) and how
/// many were measured.
///
/// Run: `SCENE_CACHE=/tmp/scenes cargo test --release --test integration surveys::plan -- --ignored --nocapture`.
/// Knobs (environment): DRAWS (20), PROTOCOLS=i,j (some only).
#[test]
#[ignore = "survey: cargo test --release --test integration surveys::plan -- --ignored --nocapture"]
fn planner_against_rendered_draws() {
    let draws = env("DRAWS", 20.0) as u64;
    let pick: Option<Vec<usize>> = std::env::var("PROTOCOLS")
        .ok()
        .map(|s| s.split(',').filter_map(|v| v.parse().ok()).collect());
    for (i, p) in protocols().into_iter().enumerate() {
        if pick.as_ref().is_some_and(|k| !k.contains(&i)) {
            continue;
        }
        let planned = plan::plan(&p).expect("plan");
        let WaveSpeeds::One(c) = p.wave_speed_m_s else {
            unreachable!()
        };
        let spec = realistic_spec(p.noise_hu, p.slice_spacing_mm, 1);
        let phantom = crate::support::windowed::long_phantom(
            100.0 * c,
            InflowShape::Physiological,
            p.length_cm + 2.0,
        );
        let scene = Scene::new(&spec, phantom, p.phases, p.temporal_window_s);
        let mut ratios = Vec::new();
        let mut measured = 0;
        for seed in 1..=draws {
            let m = scene.measure(seed).expect("measure");
            let rb = robust(&m.areas);
            let r = rb.wave_speed_cm_s.unwrap_or(f64::NAN) / (100.0 * c);
            eprintln!(
                "  {i} seed {seed}: c/true {r:.4} identified {} {:.1} cm",
                rb.identified, m.extent.length_cm
            );
            measured += usize::from(rb.identified);
            ratios.push(r);
        }
        ratios.sort_by(f64::total_cmp);
        let q = |f: f64| {
            ratios[((f * (ratios.len() - 1) as f64).round() as usize).min(ratios.len() - 1)]
        };
        let spread_sd = 0.5 * (q(0.95) - q(0.05)) / 1.645;
        let median = q(0.5);
        let mut dev: Vec<f64> = ratios.iter().map(|r| (r - median).abs()).collect();
        dev.sort_by(f64::total_cmp);
        let mad_sd = 1.4826 * dev[dev.len() / 2];
        eprintln!(
            "| {:.0} cm, {} ph, {:.3} s, {} mm, {:.0} HU, {c} m/s | {draws} | {:.1} % | {:.1} % | {:.1} % | {:.2} | {:.2} | {:.0} % | {measured}/{draws} |",
            p.length_cm,
            p.phases,
            p.temporal_window_s,
            p.slice_spacing_mm,
            p.noise_hu,
            100.0 * planned.wave_speed_sd,
            100.0 * spread_sd,
            100.0 * mad_sd,
            spread_sd / planned.wave_speed_sd,
            mad_sd / planned.wave_speed_sd,
            100.0 * planned.probability_measured,
        );
    }
}
