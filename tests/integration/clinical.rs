//! What a clinician reads, against the forward solver's truth: on the
//! 25 cm windowed tube that the robust method measures, its local flows at
//! 10, 50 and 90 % of the segment follow the true q(t, x) there, and the
//! peak, minimum and backward-flow fraction (`robust_flow`) hold the true
//! values in their bands over noise draws.

use ctaflow::engine::verdict::VerdictKind;
use ctaflow::engine::window::WindowShape;
use ctaflow::engine::{AnalysisOptions, Method, reconstruct};
use ctaflow::phantom::tube::{InflowShape, Phantom};

use crate::support::robust::{HARMONIC, PHYSIOLOGICAL, noisy, pulsatile, rel_l2};
use crate::support::windowed::{long_phantom, resolved, windowed_table};
use std::f64::consts::TAU;

const DRAWS: u64 = 12;
const LENGTH_CM: f64 = 25.0;
const WINDOW_S: f64 = 0.1;
const SIGMA: f64 = 0.003;

/// One draw against the truth.
#[derive(Debug)]
struct Draw {
    /// Relative L2 error of the pulsatile inlet flow.
    inlet_error: f64,
    /// Worst relative L2 error of the pulsatile local flows at the report
    /// fractions above what the resolved harmonics can hold there (F(x)).
    local_error: f64,
    peak_error: f64,
    min_error: f64,
    backward_error: f64,
    peak_held: bool,
    min_held: bool,
    backward_held: bool,
    /// Half-width of the peak's band over the true swing (peak - minimum).
    peak_band_width: f64,
}

/// F(x): the relative L2 of the true pulsatile q(t, x) above the
/// harmonics 20 phases through the window resolve (a 256-sample DFT of the
/// forward solution there): what no estimator of those harmonics recovers.
fn floor_at(p: &Phantom, x: f64) -> f64 {
    let h = resolved(20, WINDOW_S, p.solution.period_s(), WindowShape::Box);
    let n = 256;
    let period = p.solution.period_s();
    let q: Vec<f64> = (0..n)
        .map(|i| p.solution.flow(period * i as f64 / n as f64, x))
        .collect();
    let power = |m: usize| {
        let (mut a, mut b) = (0.0, 0.0);
        for (i, v) in q.iter().enumerate() {
            let th = TAU * (m * i) as f64 / n as f64;
            a += v * th.cos();
            b += v * th.sin();
        }
        a * a + b * b
    };
    let all: f64 = (1..n / 2).map(power).sum();
    let above: f64 = (h + 1..n / 2).map(power).sum();
    (above / all).sqrt()
}

fn backward_fraction(q: &[f64]) -> f64 {
    let f: f64 = q.iter().map(|v| v.max(0.0)).sum();
    let b: f64 = q.iter().map(|v| (-v).max(0.0)).sum();
    b / f
}

fn within(v: f64, band: Option<[f64; 2]>) -> bool {
    band.is_some_and(|[lo, hi]| lo <= v && v <= hi)
}

/// None when the draw does not identify the wave speed (then there is no
/// measured flow to judge: the verdict says so).
fn draw(p: &Phantom, seed: u64) -> Option<Draw> {
    let table = noisy(
        &windowed_table(p, 20, WINDOW_S, WindowShape::Box),
        SIGMA,
        seed,
    );
    // The true mean flow as the clinician's prior: what is left to judge is
    // what the data measure.
    let options = AnalysisOptions {
        method: Method::Robust,
        temporal_window_s: Some(WINDOW_S),
        cardiac_output_l_min: Some(p.truth.mean_flow_cm3_s * 0.06),
        ..Default::default()
    };
    let r = reconstruct(&table, &options).expect("analysis");
    let rb = r.robust.as_ref().expect("robust");
    if !rb.identified {
        assert!(
            r.verdict
                .as_ref()
                .is_some_and(|v| v.verdict != VerdictKind::Measured)
        );
        return None;
    }
    let c = rb.curves.as_ref().expect("curves");
    let f = r.robust_flow.as_ref().expect("robust_flow");
    let n = c.t_s.len() - 1;
    let local_error = c
        .local_flows
        .iter()
        .map(|lf| {
            let truth: Vec<f64> = c
                .t_s
                .iter()
                .map(|&t| p.solution.flow(t, lf.position_cm))
                .collect();
            let e = rel_l2(&pulsatile(&lf.flow_cm3_s), &pulsatile(&truth));
            e - floor_at(p, lf.position_cm)
        })
        .fold(0.0, f64::max);
    let truth: Vec<f64> = c.t_s[..n]
        .iter()
        .map(|&t| p.solution.inlet_flow(t))
        .collect();
    let peak = truth.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    let min = truth.iter().copied().fold(f64::INFINITY, f64::min);
    let bf = backward_fraction(&truth);
    let swing = peak - min;
    let inlet_error = rel_l2(
        &pulsatile(&c.inlet_flow_cm3_s),
        &pulsatile(&{
            let mut t = truth.clone();
            t.push(truth[0]);
            t
        }),
    );
    Some(Draw {
        inlet_error,
        local_error,
        peak_error: (f.peak.flow_cm3_s - peak) / swing,
        min_error: (f.minimum.flow_cm3_s - min) / swing,
        backward_error: f.backward_flow_fraction - bf,
        peak_held: within(peak, f.peak.band_cm3_s),
        min_held: within(min, f.minimum.band_cm3_s),
        backward_held: within(bf, f.backward_flow_fraction_band),
        peak_band_width: f
            .peak
            .band_cm3_s
            .map_or(f64::NAN, |[lo, hi]| 0.5 * (hi - lo) / swing),
    })
}

fn survey(inflow: InflowShape) -> Vec<Draw> {
    let p = long_phantom(500.0, inflow, LENGTH_CM);
    let draws: Vec<Draw> = (0..DRAWS).filter_map(|s| draw(p, 3000 + s)).collect();
    let n = draws.len() as f64;
    let share = |f: &dyn Fn(&Draw) -> bool| draws.iter().filter(|d| f(d)).count() as f64 / n;
    let worst =
        |f: &dyn Fn(&Draw) -> f64| draws.iter().map(f).fold(0.0, |a: f64, v| a.max(v.abs()));
    println!(
        "{inflow:?}, {LENGTH_CM} cm, 20 phases, window {WINDOW_S} s, σ {SIGMA} cm², {DRAWS} draws, {} identified: \
         worst inlet-flow error {:.1} %, worst local-flow error {:.1} points above F(x), worst peak / minimum error {:.1} / {:.1} % of the swing, \
         worst backward-fraction error {:.3}; peak band half-width {:.1} % of the swing; held: peak {:.0} %, minimum {:.0} %, backward fraction {:.0} %",
        draws.len(),
        100.0 * worst(&|d| d.inlet_error),
        100.0 * worst(&|d| d.local_error),
        100.0 * worst(&|d| d.peak_error),
        100.0 * worst(&|d| d.min_error),
        worst(&|d| d.backward_error),
        100.0 * worst(&|d| d.peak_band_width),
        100.0 * share(&|d| d.peak_held),
        100.0 * share(&|d| d.min_held),
        100.0 * share(&|d| d.backward_held),
    );
    draws
}

/// The harmonic inflow is identified in every draw, the physiological one
/// (a steep systole) in at least half; every identified draw's local flows
/// are within 10 points of what the resolved harmonics hold at their
/// position (F(x)), its peak and minimum within 5 % of the swing and its
/// backward-flow fraction within 0.02; each figure's band holds the truth
/// in at least 85 % of the identified draws.
#[test]
fn local_flows_and_flow_figures_hold_the_truth_on_a_long_segment() {
    for (inflow, identified) in [(HARMONIC, DRAWS), (PHYSIOLOGICAL, DRAWS / 2)] {
        let draws = survey(inflow);
        assert!(
            draws.len() as u64 >= identified,
            "{inflow:?}: {} identified",
            draws.len()
        );
        for d in &draws {
            assert!(d.local_error <= 0.1, "{inflow:?}: {d:?}");
            assert!(
                d.peak_error.abs() < 0.05 && d.min_error.abs() < 0.05,
                "{inflow:?}: {d:?}"
            );
            assert!(d.backward_error.abs() < 0.02, "{inflow:?}: {d:?}");
        }
        let n = draws.len() as f64;
        for (what, held) in [
            ("peak", draws.iter().filter(|d| d.peak_held).count()),
            ("minimum", draws.iter().filter(|d| d.min_held).count()),
            (
                "backward fraction",
                draws.iter().filter(|d| d.backward_held).count(),
            ),
        ] {
            assert!(
                held as f64 >= 0.85 * n,
                "{inflow:?}: {what} held in {held} of {n}"
            );
        }
    }
}
