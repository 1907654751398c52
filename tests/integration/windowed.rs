//! Ground truth as a scanner sees it (design.md section 7): every phase
//! image is the tube averaged over the scanner's temporal window, a box or
//! a smooth (Hann) profile of the same width, computed here by quadrature
//! of the forward solution over the window (not from the estimators' own
//! transfer functions). On a 25 cm segment the robust estimator must
//! recover c and the pulsatile flow down to what the phases and the window
//! leave of it; on 10 cm it must say when it cannot; and an answer marked
//! identified must hold the truth in its interval.

use ctaflow::engine::options::WaveSpeedPrior;
use ctaflow::engine::verdict::{Basis, HeadlineMethod, VerdictKind};
use ctaflow::engine::window::WindowShape;
use ctaflow::engine::{AnalysisOptions, Method, reconstruct};

use crate::support::information::bound;
use crate::support::robust::{HARMONIC, PHYSIOLOGICAL};
use crate::support::robust::{Outcome, judge, median, noisy};
use crate::support::windowed::outcomes;
use crate::support::windowed::{
    Case, all_cases, correlated, identifiable, long_cases, long_phantom, short_cases,
    windowed_table,
};

/// Median |c error|, median flow error (NaN where curves are withheld count
/// as failures: +inf), share identified, share of identified draws whose
/// interval holds c and whose band holds the flow.
#[derive(Debug, Clone, Copy)]
pub struct Stats {
    pub c_error: f64,
    pub flow_error: f64,
    pub identified: f64,
    pub c_covered: f64,
    pub band_covered: f64,
    pub floor: f64,
}

pub fn stats(case: Case) -> Stats {
    let outs = outcomes(case);
    let n = outs.len() as f64;
    let ident: Vec<&Outcome> = outs.iter().filter(|o| o.identified).collect();
    let share = |v: &[&Outcome], f: &dyn Fn(&Outcome) -> bool| {
        if v.is_empty() {
            1.0
        } else {
            v.iter().filter(|o| f(o)).count() as f64 / v.len() as f64
        }
    };
    let s = Stats {
        c_error: median(outs.iter().map(|o| o.c_error).collect()),
        flow_error: median(
            outs.iter()
                .map(|o| {
                    if o.flow_error.is_nan() {
                        f64::INFINITY
                    } else {
                        o.flow_error
                    }
                })
                .collect(),
        ),
        identified: ident.len() as f64 / n,
        c_covered: share(&ident, &|o| o.c_covered),
        band_covered: share(&ident, &|o| o.band_covered),
        floor: case.floor(),
    };
    println!(
        "{}: |c error| {:.1} %, flow error {:.1} % (F {:.1} %), identified {:.0} %, of those c covered {:.0} %, band holds {:.0} %, Birge {:.1}",
        case.describe(),
        100.0 * s.c_error,
        100.0 * s.flow_error,
        100.0 * s.floor,
        100.0 * s.identified,
        100.0 * s.c_covered,
        100.0 * s.band_covered,
        median(outs.iter().map(|o| o.birge).collect())
    );
    s
}

/// What the data allow of the targets in one setting, by the
/// Cramér–Rao bound (`information::bound`): an efficient unbiased estimator
/// has a median |c error| of 0.674 of its standard deviation; identifying
/// c takes a 99 % interval (model error included) at most
/// `IDENTIFIED_MAX_RATIO` wide; its flow error is about √(F² + s²) for a
/// flow spread s over the resolved harmonics.
#[derive(Debug, Clone, Copy)]
struct Allowed {
    c: bool,
    flow: bool,
    identified: bool,
}

fn allowed(case: &Case, c_target: f64) -> Allowed {
    let b = bound(case);
    let floor = case.floor();
    Allowed {
        c: MEDIAN_OF_NORMAL * b.c_sd_folded <= c_target,
        flow: floor.hypot(b.flow_sd_folded) <= floor + FLOW_MARGIN,
        identified: identifiable(b.c_sd_folded, case.options().wave_speed_model_error),
    }
}

/// The median of |z| for a standard normal z.
const MEDIAN_OF_NORMAL: f64 = 0.674_489_750_196_081_7;
/// The flow target: F + 4 points.
const FLOW_MARGIN: f64 = 0.04;
/// The share of identified draws.
const IDENTIFIED_SHARE: f64 = 0.9;

/// Every draw is honest (identified only within 20 % of c), and every
/// target of the issue that the bound allows in a setting is reached there
/// (median |c error| <= `c_target`, median flow error <= F + 4 points,
/// identified in >= 90 % of draws), except the settings and targets
/// `short` lists; each of those must still fall short (the list is exact).
fn check_long(phases: usize, sigma: f64, c_target: f64, short: &[&str]) {
    let mut failures = Vec::new();
    let mut shortfalls = Vec::new();
    for case in long_cases(phases, sigma) {
        let s = stats(case);
        for o in outcomes(case).iter() {
            if o.identified && o.c_error > 0.2 {
                failures.push(format!(
                    "{case:?}: identified {:.0} % off",
                    100.0 * o.c_error
                ));
            }
        }
        let a = allowed(&case, c_target);
        let name = label(&case);
        println!("{name}: allowed {a:?}");
        if a.c && s.c_error > c_target {
            shortfalls.push(format!("{name} c"));
        }
        if a.flow && s.flow_error > s.floor + FLOW_MARGIN {
            shortfalls.push(format!("{name} flow"));
        }
        if a.identified && s.identified < IDENTIFIED_SHARE {
            shortfalls.push(format!("{name} identified"));
        }
    }
    let expected: Vec<String> = short.iter().map(|s| s.to_string()).collect();
    assert!(failures.is_empty(), "{}", failures.join("\n"));
    assert_eq!(
        shortfalls, expected,
        "shortfalls against the bound's allowance"
    );
}

/// "c inflow phases σ width shape", as the shortfall lists name a setting.
fn label(case: &Case) -> String {
    format!(
        "{} {:?} {} {} {} {:?}",
        case.c, case.inflow, case.phases, case.sigma, case.width_s, case.shape
    )
}

// The targets are c <= 5 % (10 phases) and 3 % (20 phases). What
// falls short where the bound allows it is listed.
#[test]
fn a_long_segment_at_ten_phases_is_measured() {
    check_long(
        10,
        0.003,
        0.05,
        &[
            "500 Physiological 10 0.003 0.1 Box c",
            "500 Physiological 10 0.003 0.1 Box flow",
            "500 Physiological 10 0.003 0.1 Box identified",
            "800 Physiological 10 0.003 0.1 Box c",
            "500 Physiological 10 0.003 0.1 Hann c",
            "500 Physiological 10 0.003 0.1 Hann flow",
            "800 Physiological 10 0.003 0.1 Hann c",
            "800 Physiological 10 0.003 0.1 Hann flow",
            "500 Physiological 10 0.003 0.15 Box flow",
            "500 Physiological 10 0.003 0.15 Box identified",
            "800 Physiological 10 0.003 0.15 Box c",
        ],
    );
}

#[test]
fn a_long_segment_at_twenty_phases_is_measured() {
    check_long(
        20,
        0.01,
        0.03,
        &[
            "500 Physiological 20 0.01 0.1 Box c",
            "800 Physiological 20 0.01 0.1 Box identified",
        ],
    );
    check_long(
        20,
        0.005,
        0.03,
        &[
            "500 Physiological 20 0.005 0.1 Box c",
            "800 Physiological 20 0.005 0.1 Box identified",
            "500 Harmonic 20 0.005 0.15 Hann identified",
        ],
    );
}

/// 10 cm is too short for adult wave speeds: every draw is within 20 % of c
/// or says it is not identified (and then gives no flow curve).
#[test]
fn a_short_segment_is_flagged_when_it_cannot_tell() {
    for case in short_cases() {
        stats(case);
        for o in outcomes(case).iter() {
            assert!(o.identified || o.flow_error.is_nan(), "{case:?}: {o:?}");
            assert!(o.c_error <= 0.2 || !o.identified, "{case:?}: {o:?}");
        }
    }
}

/// The verdict follows the draws: an identified one is `measured` by the
/// robust method, an unidentified one (no prior) `not_measurable`; at 10 cm
/// an adult's unidentified draw is told the segment is too short.
#[test]
fn the_verdict_says_what_each_draw_measured() {
    let mut cases = short_cases();
    cases.extend(long_cases(10, 0.003));
    let (mut measured, mut short) = (0, 0);
    for case in cases {
        for o in outcomes(case).iter() {
            let want = if o.identified {
                VerdictKind::Measured
            } else {
                VerdictKind::NotMeasurable
            };
            assert_eq!(o.verdict, Some(want), "{case:?}: {o:?}");
            if !o.identified && case.length_cm <= 10.0 {
                assert!(o.too_short, "{case:?}: 10 cm not called too short: {o:?}");
                short += 1;
            }
            measured += usize::from(o.identified);
        }
    }
    assert!(
        measured >= 100 && short >= 20,
        "{measured} measured, {short} too short"
    );

    // With a wave-speed prior the 10 cm case has curves, set by the prior.
    let case = short_cases()[0];
    let table = windowed_table(case.phantom(), case.phases, case.width_s, case.shape);
    let options = AnalysisOptions {
        wave_speed_prior: Some(WaveSpeedPrior {
            median_cm_s: 500.0,
            sigma_log: 0.2,
        }),
        ..case.options()
    };
    let r = reconstruct(&noisy(&table, case.sigma, 2000), &options).unwrap();
    let v = r.verdict.expect("a verdict");
    assert_eq!(v.verdict, VerdictKind::BoundedByPriors, "{v:?}");
    assert_eq!(v.headline_method, Some(HeadlineMethod::Robust));
    let pwv = v.figures.wave_speed_m_s.expect("the prior's wave speed");
    assert_eq!(pwv.basis, Basis::Prior);
    assert_eq!(
        v.figures.stroke_volume_ml.map(|f| f.basis),
        Some(Basis::Prior)
    );
    assert!(v.headline.contains("prior"), "{}", v.headline);
}

/// Identified means right: over every setting above, the interval of an
/// identified answer holds the true c in at least 90 % of draws, and its
/// band holds the true pulsatile curve (all but 10 % of its samples) in at
/// least 80 %.
#[test]
fn identified_answers_hold_the_truth() {
    let mut all = Vec::new();
    for case in all_cases() {
        all.extend(outcomes(case).iter().copied());
    }
    let ident: Vec<&Outcome> = all.iter().filter(|o| o.identified).collect();
    let n = ident.len() as f64;
    let c_cov = ident.iter().filter(|o| o.c_covered).count() as f64 / n;
    let band_cov = ident.iter().filter(|o| o.band_covered).count() as f64 / n;
    println!(
        "{} draws, {} identified: c interval holds the truth in {:.1} %, the band in {:.1} %",
        all.len(),
        ident.len(),
        100.0 * c_cov,
        100.0 * band_cov
    );
    assert!(ident.len() >= 500, "{} identified", ident.len());
    assert!(c_cov >= 0.9, "c coverage {c_cov}");
    assert!(band_cov >= 0.8, "band coverage {band_cov}");
}

/// The window's shape is not known from the images: a box and a Hann
/// profile of the same width give the same answer within the stated
/// interval and band.
#[test]
fn the_window_shape_does_not_change_the_answer() {
    for inflow in [HARMONIC, PHYSIOLOGICAL] {
        let p = long_phantom(500.0, inflow, 25.0);
        let case = Case {
            c: 500.0,
            inflow,
            phases: 20,
            sigma: 0.005,
            width_s: 0.15,
            shape: WindowShape::Box,
            length_cm: 25.0,
        };
        let answer = |shape| {
            let table = noisy(&windowed_table(p, 20, 0.15, shape), 0.005, 7);
            let r = reconstruct(&table, &case.options()).unwrap();
            r.robust.unwrap()
        };
        let (b, h) = (answer(WindowShape::Box), answer(WindowShape::Hann));
        for (x, y) in [(&b, &h), (&h, &b)] {
            let c = x.wave_speed_cm_s.unwrap();
            let [lo, hi] = y.wave_speed_ci90_cm_s;
            assert!(
                lo.unwrap() <= c && c <= hi.unwrap(),
                "{inflow:?}: {c} outside {lo:?}-{hi:?}"
            );
            let (xc, yc) = (x.curves.as_ref().unwrap(), y.curves.as_ref().unwrap());
            let (q05, q95) = (
                yc.inlet_flow_q05_cm3_s.as_ref().unwrap(),
                yc.inlet_flow_q95_cm3_s.as_ref().unwrap(),
            );
            let outside = xc
                .inlet_flow_cm3_s
                .iter()
                .zip(q05.iter().zip(q95))
                .filter(|(q, (a, b))| *q < *a || *q > *b)
                .count();
            assert!(
                outside as f64 <= 0.1 * q05.len() as f64,
                "{inflow:?}: {outside} samples outside the other shape's band"
            );
        }
    }
}

/// The paper's method gets the same correction of its harmonic fit, and
/// reports the window it used; the harmonics the window all but removes
/// are left out, said so.
#[test]
fn the_paper_method_takes_the_window() {
    let p = long_phantom(500.0, HARMONIC, 10.0);
    let table = windowed_table(p, 20, 0.15, WindowShape::Box);
    let r = reconstruct(
        &table,
        &AnalysisOptions {
            harmonics: Some(8),
            method: Method::Paper,
            temporal_window_s: Some(0.15),
            ..Default::default()
        },
    )
    .unwrap();
    assert_eq!(r.temporal_window_s, 0.15);
    assert_eq!(
        r.temporal_window_source,
        ctaflow::engine::window::WindowSource::Options
    );
    // A Hann of 0.15 s keeps 0.35 of harmonic 4 and 0.17 of harmonic 5.
    assert!(
        r.warnings
            .iter()
            .any(|w| w.contains("harmonics [5, 6, 7, 8]")),
        "{:?}",
        r.warnings
    );
    // Without an identified alpha there are no curves to plot: no answer,
    // or an answer whose curves are withheld, saying why.
    if !r.diagnostics.identified {
        assert!(r.curves.is_none());
        assert_eq!(
            r.curves_withheld.is_some(),
            r.status == ctaflow::engine::Status::Ok
        );
    }
}

/// Area errors shared by neighbouring positions, as a segmentation's wall
/// smoother and resampling make them: white noise averaged over 5 mm
/// (5 positions) and rescaled to σ, at 20 phases on 25 cm. The result must
/// see the correlation (5 positions), and identified answers must hold the
/// truth: c in its interval in >= 90 % of the identified draws of every
/// setting (with white-noise intervals the smooth pulse at σ 0.004 was
/// identified in 10 of 60 draws and held c in 6), the band the true curve
/// in >= 80 % of them all.
#[test]
fn correlated_area_errors_keep_intervals_and_bands_honest() {
    let mut all = Vec::new();
    let mut taus = Vec::new();
    let mut failures = Vec::new();
    for (inflow, sigma) in [(HARMONIC, 0.003), (HARMONIC, 0.004), (PHYSIOLOGICAL, 0.004)] {
        let case = Case {
            c: 500.0,
            inflow,
            phases: 20,
            sigma,
            width_s: 0.15,
            shape: WindowShape::Hann,
            length_cm: 25.0,
        };
        let p = case.phantom();
        let table = windowed_table(p, case.phases, case.width_s, case.shape);
        let mut outs = Vec::new();
        for s in 0..60 {
            let t = correlated(&table, case.sigma, 5, 3000 + s);
            let r = reconstruct(&t, &case.options()).unwrap();
            let rb = r.robust.as_ref().unwrap();
            taus.push(rb.diagnostics.noise_correlation_samples);
            outs.push(judge(rb, p));
        }
        let ident: Vec<&Outcome> = outs.iter().filter(|o| o.identified).collect();
        let held = ident.iter().filter(|o| o.c_covered).count();
        println!(
            "{inflow:?}, σ {sigma} over 5 positions: {} of 60 identified, c held by {held}, the flow by {}",
            ident.len(),
            ident.iter().filter(|o| o.band_covered).count()
        );
        if ident.len() >= 5 && (held as f64) < 0.9 * ident.len() as f64 {
            failures.push(format!(
                "{inflow:?} σ {sigma}: c held by {held} of {}",
                ident.len()
            ));
        }
        if let Some(o) = ident.iter().find(|o| o.c_error > 0.2) {
            failures.push(format!("{inflow:?} σ {sigma}: identified {o:?}"));
        }
        all.extend(outs);
    }
    let ident: Vec<&Outcome> = all.iter().filter(|o| o.identified).collect();
    let band_cov =
        ident.iter().filter(|o| o.band_covered).count() as f64 / ident.len().max(1) as f64;
    let tau = median(taus);
    println!(
        "{} of {} identified, the band holds the flow in {:.1} %, correlation seen {tau:.1}",
        ident.len(),
        all.len(),
        100.0 * band_cov
    );
    assert!(failures.is_empty(), "{}", failures.join("\n"));
    assert!((4.0..6.0).contains(&tau), "correlation time {tau}");
    assert!(ident.len() >= 40, "{} identified", ident.len());
    assert!(band_cov >= 0.8, "band coverage {band_cov}");
}
