//! The figures a clinician reads off the robust method's flow: peak and
//! minimum flow with their time and band, the share of backward flow, and
//! the Reynolds and Womersley numbers over the cycle at the inlet and the
//! reported positions. Derived from the robust curves after the fact, so
//! they say no more than the curves and their band do.

use super::options::AnalysisOptions;
#[cfg(test)]
use super::result::RobustCurves;
pub use super::result::{FlowExtreme, RobustFlow};
use super::result::{Reynolds, Robust, Womersley};
use super::table::AreaTable;

/// The figures of `robust`'s curves, when it has them and they rest on the data.
pub fn of(robust: &Robust, table: &AreaTable, options: &AnalysisOptions) -> Option<RobustFlow> {
    let c = robust.curves.as_ref()?;
    let n = c.t_s.len().checked_sub(1).filter(|&n| n > 0)?;
    let q = &c.inlet_flow_cm3_s;
    let band = c
        .inlet_flow_q05_cm3_s
        .as_ref()
        .zip(c.inlet_flow_q95_cm3_s.as_ref());
    let extreme = |pick: fn(f64, f64) -> bool| -> FlowExtreme {
        let k = arg(&q[..n], pick);
        FlowExtreme {
            flow_cm3_s: q[k],
            pulsatile_cm3_s: q[k] - robust.mean_flow,
            t_s: c.t_s[k],
            band_cm3_s: band.map(|(lo, hi)| [lo[arg(&lo[..n], pick)], hi[arg(&hi[..n], pick)]]),
        }
    };
    let x0 = table.positions_cm[0];
    let mut positions = vec![x0];
    positions.extend(c.local_flows.iter().map(|l| l.position_cm));
    let curves: Vec<&[f64]> = std::iter::once(q.as_slice())
        .chain(c.local_flows.iter().map(|l| l.flow_cm3_s.as_slice()))
        .collect();
    let re_of = reynolds_factor(options);
    let areas: Vec<f64> = positions.iter().map(|&x| mean_area_at(table, x)).collect();
    let re: Vec<Vec<f64>> = curves
        .iter()
        .zip(&areas)
        .map(|(q, &s)| q.iter().map(|v| re_of(*v, s)).collect())
        .collect();
    Some(RobustFlow {
        position_cm: x0,
        mean_flow_cm3_s: robust.mean_flow,
        peak: extreme(|a, b| a > b),
        minimum: extreme(|a, b| a < b),
        backward_flow_fraction: backward_fraction(&q[..n]),
        backward_flow_fraction_band: band
            .map(|(lo, hi)| [backward_fraction(&hi[..n]), backward_fraction(&lo[..n])]),
        inlet_reynolds: re[0].clone(),
        reynolds: Reynolds {
            position_cm: positions.clone(),
            mean: re
                .iter()
                .map(|r| r[..n].iter().sum::<f64>() / n as f64)
                .collect(),
            peak: re
                .iter()
                .map(|r| r.iter().fold(0.0f64, |a, v| a.max(v.abs())))
                .collect(),
        },
        womersley: womersley(table, options, &positions, &areas),
    })
}

/// The index of the first extreme of `v` by `better` (`v` not empty).
fn arg(v: &[f64], better: fn(f64, f64) -> bool) -> usize {
    (1..v.len()).fold(0, |k, i| if better(v[i], v[k]) { i } else { k })
}

/// Backward over forward volume of a cycle sampled evenly (the repeated
/// t = T left out), held at 1 (all backward) when nothing flows forward.
fn backward_fraction(q: &[f64]) -> f64 {
    let forward: f64 = q.iter().map(|v| v.max(0.0)).sum();
    let backward: f64 = q.iter().map(|v| (-v).max(0.0)).sum();
    if forward > 0.0 {
        (backward / forward).min(1.0)
    } else if backward > 0.0 {
        1.0
    } else {
        0.0
    }
}

/// Re from flow and area: 2 v r rho / eta with v = q / S, r = sqrt(S / pi).
fn reynolds_factor(options: &AnalysisOptions) -> impl Fn(f64, f64) -> f64 {
    let (rho, eta) = (options.blood_density_g_cm3, options.blood_viscosity_poise);
    move |q, s| 2.0 * rho * q / (eta * (std::f64::consts::PI * s).sqrt())
}

fn womersley(
    table: &AreaTable,
    options: &AnalysisOptions,
    positions: &[f64],
    areas: &[f64],
) -> Womersley {
    let omega = std::f64::consts::TAU / table.period_s();
    let k = (omega * options.blood_density_g_cm3 / options.blood_viscosity_poise).sqrt();
    Womersley {
        position_cm: positions.to_vec(),
        value: areas
            .iter()
            .map(|&s| 2.0 * (s.max(0.0) / std::f64::consts::PI).sqrt() * k)
            .collect(),
    }
}

/// The time-mean area at x, linear between the table's positions (held at the ends).
fn mean_area_at(table: &AreaTable, x: f64) -> f64 {
    let xs = &table.positions_cm;
    let phases = table.areas_cm2.len().max(1) as f64;
    let column = |j: usize| table.areas_cm2.iter().map(|row| row[j]).sum::<f64>() / phases;
    let j = xs.partition_point(|&p| p <= x);
    if j == 0 {
        return column(0);
    }
    if j >= xs.len() {
        return column(xs.len() - 1);
    }
    let w = (x - xs[j - 1]) / (xs[j] - xs[j - 1]);
    (1.0 - w) * column(j - 1) + w * column(j)
}

/// The curves a robust result has, for the tests below.
#[cfg(test)]
fn curves_of(q: Vec<f64>, band: Option<(Vec<f64>, Vec<f64>)>) -> RobustCurves {
    let n = q.len();
    RobustCurves {
        t_s: (0..n).map(|k| k as f64 / (n - 1) as f64).collect(),
        inlet_flow_cm3_s: q,
        inlet_flow_q05_cm3_s: band.as_ref().map(|b| b.0.clone()),
        inlet_flow_q95_cm3_s: band.map(|b| b.1),
        local_flows: Vec::new(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::engine::reconstruct;
    use crate::phantom::tube::PhantomSpec;

    /// A tube of constant area 4 cm² over 10 cm, 60 bpm.
    fn table() -> AreaTable {
        AreaTable {
            heart_rate_bpm: 60.0,
            phases: vec![0.0, 0.25, 0.5, 0.75],
            positions_cm: (0..=10).map(f64::from).collect(),
            areas_cm2: vec![vec![4.0; 11]; 4],
            temporal_window_s: None,
            error_correlation_mm: None,
            area_error_sd_cm2: None,
        }
    }

    fn with(curves: RobustCurves) -> Robust {
        let p = PhantomSpec::default().build().unwrap();
        let mut r = reconstruct(&p.table, &AnalysisOptions::default())
            .unwrap()
            .robust
            .unwrap();
        r.mean_flow = 80.0;
        r.curves = Some(curves);
        r
    }

    #[test]
    fn a_known_curve_gives_its_extremes_fraction_and_numbers() {
        // q = 80 + 200 sin(2 pi t): peak 280 at t = 1/4, minimum -120 at 3/4.
        let n = 400;
        let q: Vec<f64> = (0..=n)
            .map(|k| 80.0 + 200.0 * (std::f64::consts::TAU * k as f64 / n as f64).sin())
            .collect();
        let lo: Vec<f64> = q.iter().map(|v| v - 10.0).collect();
        let hi: Vec<f64> = q.iter().map(|v| v + 10.0).collect();
        let f = of(
            &with(curves_of(q, Some((lo, hi)))),
            &table(),
            &AnalysisOptions::default(),
        )
        .unwrap();
        assert!((f.peak.flow_cm3_s - 280.0).abs() < 1e-9, "{f:?}");
        assert!((f.peak.pulsatile_cm3_s - 200.0).abs() < 1e-9);
        assert!((f.peak.t_s - 0.25).abs() < 1e-9);
        assert_eq!(f.peak.band_cm3_s, Some([270.0, 290.0]));
        assert!((f.minimum.flow_cm3_s + 120.0).abs() < 1e-9);
        assert!((f.minimum.t_s - 0.75).abs() < 1e-9);
        assert_eq!(f.minimum.band_cm3_s, Some([-130.0, -110.0]));
        // Backward over forward volume of 80 + 200 sin: with s = asin(0.4),
        // forward 80 (pi + 2 s) + 400 cos s and backward 400 cos s - 80 (pi - 2 s)
        // (per 2 pi), by hand.
        let s = (0.4f64).asin();
        let fwd = 80.0 * (std::f64::consts::PI + 2.0 * s) + 400.0 * s.cos();
        let back = 400.0 * s.cos() - 80.0 * (std::f64::consts::PI - 2.0 * s);
        assert!(
            (f.backward_flow_fraction - back / fwd).abs() < 1e-3,
            "{f:?}"
        );
        let [b_lo, b_hi] = f.backward_flow_fraction_band.unwrap();
        assert!(b_lo < f.backward_flow_fraction && f.backward_flow_fraction < b_hi);
        // Re = 2 rho q / (eta sqrt(pi S)) at S = 4: the mean is that of 80.
        let re80 = 2.0 * 1.06 * 80.0 / (0.035 * (std::f64::consts::PI * 4.0).sqrt());
        assert!((f.reynolds.mean[0] / re80 - 1.0).abs() < 1e-9);
        assert!((f.reynolds.peak[0] / (re80 * 280.0 / 80.0) - 1.0).abs() < 1e-6);
        // Wo = 2 r sqrt(omega rho / eta), r = sqrt(4 / pi), omega = 2 pi.
        let wo = 2.0
            * (4.0 / std::f64::consts::PI).sqrt()
            * (std::f64::consts::TAU * 1.06 / 0.035).sqrt();
        assert!((f.womersley.value[0] - wo).abs() < 1e-9);
        assert_eq!(f.inlet_reynolds.len(), n + 1);
    }

    #[test]
    fn no_curves_no_figures_and_no_band_no_band() {
        let mut r = with(curves_of(vec![1.0, 2.0, 1.0], None));
        let f = of(&r, &table(), &AnalysisOptions::default()).unwrap();
        assert_eq!(f.peak.band_cm3_s, None);
        assert_eq!(f.backward_flow_fraction_band, None);
        assert_eq!(f.backward_flow_fraction, 0.0);
        r.curves = None;
        assert!(of(&r, &table(), &AnalysisOptions::default()).is_none());
    }

    #[test]
    fn the_area_between_positions_is_interpolated() {
        let mut t = table();
        for row in &mut t.areas_cm2 {
            for (j, s) in row.iter_mut().enumerate() {
                *s = 2.0 + j as f64;
            }
        }
        assert!((mean_area_at(&t, 2.5) - 4.5).abs() < 1e-12);
        assert_eq!(mean_area_at(&t, -1.0), 2.0);
        assert_eq!(mean_area_at(&t, 99.0), 12.0);
    }
}
