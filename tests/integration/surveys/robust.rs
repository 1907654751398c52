//! Surveys and probes of the robust estimator on the tube phantom
//! (robust.rs): the old instantaneous-phase calibration and the survey
//! tables. Each prints what it finds; run one with the command in its doc
//! comment.

use ctaflow::engine::{AreaTable, reconstruct};
use ctaflow::phantom::tube::{InflowShape, Phantom};

use crate::support::robust::{
    DRAWS, HARMONIC, Outcome, PHYSIOLOGICAL, filtered, judge, noisy, outcomes, robust_only,
    spectrum, summarize, synthesize,
};

/// Instantaneous phases on 10 cm, the old ground truth: the coverage of
/// the intervals and bands. Superseded by the windowed settings of
/// `windowed.rs` (a CT phase is a temporal window); kept for researchers.
/// It asserts, but it is a calibration, not a regression.
///
/// Run: `cargo test --release --test integration surveys::robust::intervals_and_bands_are_calibrated -- --ignored --nocapture`.
#[test]
#[ignore = "survey: cargo test --release --test integration surveys::robust::intervals_and_bands_are_calibrated -- --ignored --nocapture"]
fn intervals_and_bands_are_calibrated() {
    let mut all = Vec::new();
    for (phases, sigma) in [(20, 0.01), (10, 0.005)] {
        for (c, inflow) in phantoms() {
            all.extend(outcomes(c, inflow, phases, sigma).iter().copied());
        }
    }
    assert!(all.len() >= 100);
    let n = all.len() as f64;
    let c_cov = all.iter().filter(|o| o.c_covered).count() as f64 / n;
    // Only an identified draw has curves (and a band) to hold.
    let ident: Vec<&Outcome> = all.iter().filter(|o| o.identified).collect();
    let band_cov =
        ident.iter().filter(|o| o.band_covered).count() as f64 / ident.len().max(1) as f64;
    println!(
        "{} draws: c interval holds the truth in {:.1} %; {} identified, their flow band holds it in {:.1} %",
        all.len(),
        100.0 * c_cov,
        ident.len(),
        100.0 * band_cov
    );
    assert!(!ident.is_empty());
    assert!(c_cov >= 0.85, "c coverage {c_cov}");
    assert!(band_cov >= 0.80, "band coverage {band_cov}");
    // An identified c is not a wrong one.
    assert!(
        all.iter().all(|o| !o.identified || o.c_error <= 0.2),
        "an identified wave speed more than 20 % off"
    );
}

/// The whole table of settings of the robust estimator on the tube
/// phantom (phases, noise, inflow, wave speed).
///
/// Run: `cargo test --release --test integration surveys::robust::robust_survey -- --ignored --nocapture`.
#[test]
#[ignore = "survey: cargo test --release --test integration surveys::robust::robust_survey -- --ignored --nocapture"]
fn robust_survey() {
    for (phases, sigma) in [
        (20, 0.0),
        (10, 0.0),
        (20, 0.005),
        (20, 0.01),
        (10, 0.005),
        (10, 0.01),
    ] {
        for inflow in [HARMONIC, PHYSIOLOGICAL] {
            for c in [200.0, 500.0, 800.0] {
                let outs = outcomes(c, inflow, phases, sigma);
                summarize(
                    &format!("{phases} phases, σ {sigma} cm², c {c} cm/s, {inflow:?}"),
                    &outs,
                );
            }
        }
    }
}

/// The accuracy settings with each phase image averaged over the
/// scanner's temporal window (a box of 0.075-0.15 of the cycle, 75-150 ms
/// at 60 bpm), as the estimator reads it now and with the window's
/// attenuation undone first.
///
/// Run: `cargo test --release --test integration surveys::robust::windowed_survey -- --ignored --nocapture`.
#[test]
#[ignore = "survey: cargo test --release --test integration surveys::robust::windowed_survey -- --ignored --nocapture"]
fn windowed_survey() {
    for (phases, sigma) in [(20, 0.01), (10, 0.005)] {
        for window in [0.0, 0.075, 0.1, 0.15] {
            for deconvolve in [false, true] {
                if window == 0.0 && deconvolve {
                    continue;
                }
                let label = format!(
                    "{phases} phases, σ {sigma} cm², window {window}, deconvolved {deconvolve}"
                );
                let mut all = Vec::new();
                for (c, inflow) in phantoms() {
                    let (table, p) = windowed(c, inflow, phases, window);
                    let table = if deconvolve {
                        deconvolved(&table, window)
                    } else {
                        table
                    };
                    let outs: Vec<Outcome> = (0..DRAWS)
                        .map(|s| {
                            let r = reconstruct(&noisy(&table, sigma, 1000 + s), &robust_only())
                                .unwrap();
                            judge(r.robust.as_ref().unwrap(), p)
                        })
                        .collect();
                    summarize(&format!("{label}, c {c} cm/s, {inflow:?}"), &outs);
                    all.extend(outs);
                }
                summarize(&format!("{label}, pooled"), &all);
            }
        }
    }
}

/// The four phantoms of a noise setting: c = 2 and 5 m/s, both inflows.
fn phantoms() -> [(f64, InflowShape); 4] {
    [
        (200.0, HARMONIC),
        (500.0, HARMONIC),
        (200.0, PHYSIOLOGICAL),
        (500.0, PHYSIOLOGICAL),
    ]
}

/// The table a scanner reconstructs: each phase image averages the tube
/// over a temporal window of `window` (fraction of the cycle), which
/// scales harmonic k by sinc(π k window) before the phases sample it.
fn windowed(
    c: f64,
    inflow: InflowShape,
    phases: usize,
    window: f64,
) -> (AreaTable, &'static Phantom) {
    filtered(c, inflow, phases, |k| {
        sinc(std::f64::consts::PI * k as f64 * window)
    })
}

/// Undo a known window's attenuation of the bins a table resolves, where
/// the window leaves at least half of the bin (below that the division
/// would mostly amplify noise).
fn deconvolved(table: &AreaTable, window: f64) -> AreaTable {
    let mut out = table.clone();
    out.areas_cm2 = synthesize(&spectrum(table), &table.phases, |k| {
        let g = sinc(std::f64::consts::PI * k as f64 * window);
        if g >= 0.5 { 1.0 / g } else { 1.0 }
    });
    out
}

fn sinc(x: f64) -> f64 {
    if x.abs() < 1e-12 { 1.0 } else { x.sin() / x }
}
