//! The robust method end to end: the table checked, its harmonics, the
//! wave speed, the flow at it and its band, with the warnings a reader needs.

use nalgebra::Complex;

use super::super::error::{EngineError, InputError};
use super::super::options::{AnalysisOptions, MeanFlowSource};
use super::super::result::{CurvesBasis, Robust, RobustCurves, RobustDiagnostics, RobustLocalFlow};
use super::super::table::AreaTable;
use super::super::trig::{self, TrigBasis};
use super::super::window::{self, TemporalWindow};
use super::flow::{self, FieldScratch, SecondOrder};
use super::model::{Harmonics, WaveModel};
use super::pulsatile::{FlowInput, FlowSetup, curves_of, fitted_harmonics, flow_at, flow_setup};
use super::speed::SpeedEstimate;
use super::wave::Residual;
use super::{alias, band, contamination, covariance, speed, tail};

type C64 = Complex<f64>;

/// Checks a table against what the robust method needs (the mean flow it
/// assumes may still leave no wave speed to search; the result says so).
pub fn validate(table: &AreaTable) -> Result<(), InputError> {
    let n = table.phases.len();
    if n < 3 {
        return Err(InputError::new(
            "phases",
            format!("the robust method needs at least 3 phases (one harmonic), the table has {n}"),
        ));
    }
    let j = table.positions_cm.len();
    if j < 5 {
        return Err(InputError::new(
            "positions_cm",
            format!("the robust method needs at least 5 positions, the table has {j}"),
        ));
    }
    let length = table.length_cm();
    if length < flow::MIN_WINDOW_CM {
        return Err(InputError::new(
            "positions_cm",
            format!(
                "the segment ({length} cm) is shorter than the robust method's {} cm window",
                flow::MIN_WINDOW_CM
            ),
        ));
    }
    Ok(())
}

/// Harmonics 1..=floor((N-1)/2) of S per slice by least squares (the DFT
/// when the phases are equally spaced), less those the window all but
/// removes: as measured, each still scaled by the window's gain.
pub fn harmonics(table: &AreaTable, window: TemporalWindow) -> Result<Harmonics, InputError> {
    let n = table.phases.len();
    let phase_bins = (n - 1) / 2;
    let k_max = window.highest_resolved(phase_bins);
    if k_max == 0 {
        return Err(InputError::new(
            "temporal_window_s",
            format!(
                "a temporal window of {} s leaves less than {:.0} % of the first harmonic: the phases show no pulsation to measure",
                window.width_s,
                100.0 * window::MIN_GAIN
            ),
        ));
    }
    let period = table.period_s();
    let basis = TrigBasis::new(phase_bins, period);
    let times: Vec<f64> = table.phases.iter().map(|p| p * period).collect();
    let fit = trig::fit(basis, &times, &table.areas_cm2)?;
    let x = &table.positions_cm;
    let center = 0.5 * (x[0] + x[x.len() - 1]);
    // a cos + b sin = 2 Re((a - ib)/2 e^(ikωt)).
    let sk = (1..=k_max)
        .map(|k| {
            fit.coeffs[2 * k - 1]
                .iter()
                .zip(&fit.coeffs[2 * k])
                .map(|(&a, &b)| C64::new(0.5 * a, -0.5 * b))
                .collect()
        })
        .collect();
    Ok(Harmonics {
        omega: basis.omega,
        phases: n,
        x: x.iter().map(|v| v - center).collect(),
        center,
        s0: fit.coeffs[0].clone(),
        sk,
        window,
        phase_bins,
        errors: covariance::AreaErrors::of_table(table),
    })
}

/// The robust method's result when it cannot run on this table (said in
/// its warnings), for method = "both", where the paper's answer stands.
pub fn unavailable(table: &AreaTable, options: &AnalysisOptions, why: &str) -> Robust {
    let (mean_flow, mean_flow_source) = options.prior_mean_flow();
    let period = table.period_s();
    Robust {
        wave_speed_cm_s: None,
        wave_speed_ci90_cm_s: [None, None],
        alpha: None,
        alpha_ci90: [None, None],
        noise_cm2: 0.0,
        mean_flow,
        mean_flow_source,
        stroke_volume_ml: mean_flow * period,
        cardiac_output_l_min: mean_flow * 60.0 / 1000.0,
        identified: false,
        curves: None,
        curves_basis: None,
        curves_withheld: Some(format!("the robust method cannot run on this table: {why}")),
        diagnostics: RobustDiagnostics {
            harmonics: 0,
            wave_speed_harmonics: 0,
            window_gains: Vec::new(),
            window_dropped_harmonics: Vec::new(),
            wave_speed_grid_cm_s: [options.wave_speed_min_cm_s, options.wave_speed_max_cm_s],
            wave_speed_mle_cm_s: None,
            wave_speed_profile_ci90_cm_s: [None, None],
            posterior: false,
            birge_ratio: 1.0,
            noise_correlation_samples: 1.0,
            aliased_harmonics: Vec::new(),
            unresolved_flow_rms_cm3_s: 0.0,
            windows: 0,
            gauss_newton_iterations: 0,
            bootstrap_draws: 0,
        },
        warnings: vec![format!("the robust method cannot run on this table: {why}")],
    }
}

/// What the reader must know about the input before any estimate: the
/// mean flow assumed, harmonics the window leaves out, uneven phases.
fn input_warnings(
    table: &AreaTable,
    h: &Harmonics,
    window: TemporalWindow,
    mean_flow: f64,
    mean_flow_source: MeanFlowSource,
) -> Vec<String> {
    let mut warnings = vec![format!(
        "the mean flow ({mean_flow:.1} cm³/s) is not measured: the areas cannot determine it at realistic noise; it is {}, and so are the stroke volume and the cardiac output",
        match mean_flow_source {
            MeanFlowSource::CardiacOutput => "the cardiac output given in the options",
            MeanFlowSource::StrokeVolume => "the stroke volume given in the options",
            MeanFlowSource::PriorBoundsMidpoint => "the middle of the mean-flow bounds",
        }
    )];
    if h.count() < h.phase_bins {
        warnings.push(format!(
            "the temporal window ({:.0} ms) leaves less than {:.0} % of harmonics {}-{} for some window shape: they are left out of the fit and the curves, and their flow is in the band",
            1e3 * window.width_s,
            100.0 * window::MIN_GAIN,
            h.count() + 1,
            h.phase_bins
        ));
    }
    let spacing = 1.0 / h.phases as f64;
    if table
        .phases
        .iter()
        .enumerate()
        .any(|(i, p)| (p - table.phases[0] - i as f64 * spacing).abs() > 0.05 * spacing)
    {
        warnings.push(
            "the phases are not equally spaced over the cycle: the noise model (and so the intervals) assumes they are"
                .to_owned(),
        );
    }
    warnings
}

/// The wave speed, from the harmonics the sampling does not fold an
/// alias's worth into (said in `warnings`), and how many it used.
fn wave_speed(
    h: &Harmonics,
    model: WaveModel,
    mean_area: f64,
    options: &AnalysisOptions,
    window: TemporalWindow,
    warnings: &mut Vec<String>,
) -> (speed::SpeedEstimate, usize) {
    let mut speed = speed::estimate(h, model, mean_area, options);
    // Instantaneous samples keep every alias at full strength: there the
    // alias fit (see `alias`) is what separates them, and leaving bins out
    // was measured to lose more than it gains.
    let k_speed = if window.is_instant() {
        h.count()
    } else {
        contamination::clean_bins(h, &tail::estimate(h, speed.noise_cm2, &[], 2 * h.phases))
    };
    if k_speed < h.count() {
        let mut s = speed::estimate(&h.truncated(k_speed), model, mean_area, options);
        s.extend_to(h, model, mean_area);
        warnings.push(format!(
            "harmonics {}-{} are left out of the wave-speed fit: the harmonics the {} phases fold into them carry an estimated {:.0} % or more of their signal (aliasing), which would bias c; the flow still uses them",
            k_speed + 1,
            h.count(),
            h.phases,
            100.0 * contamination::MAX_ALIAS_SHARE
        ));
        speed = s;
    }
    (speed, k_speed)
}

/// Runs the robust estimator on a validated table.
pub fn estimate(
    table: &AreaTable,
    options: &AnalysisOptions,
    window: TemporalWindow,
) -> Result<Robust, EngineError> {
    validate(table)?;
    let h = harmonics(table, window)?;
    let prior = options.prior_mean_flow();
    let mean_area = h.s0.iter().sum::<f64>() / h.s0.len() as f64;
    if mean_area.is_nan() || mean_area <= 0.0 {
        return Err(EngineError::Numerical(
            "the mean area of the harmonic fit is not positive".to_owned(),
        ));
    }
    let model = WaveModel {
        omega: h.omega,
        u: prior.0 / mean_area,
    };
    let mut warnings = input_warnings(table, &h, window, prior.0, prior.1);
    let (speed, k_speed) = wave_speed(&h, model, mean_area, options, window, &mut warnings);
    warnings.extend(speed.warnings.iter().cloned());

    let (setup, t_s, reports) = flow_setup(table, options, &h, model, mean_area, prior);
    let mut diagnostics = diagnostics_of(&h, &speed, k_speed, &setup);
    let mut result = speed_result(table.period_s(), &speed, prior, mean_area, &diagnostics);
    let Some(eta) = speed.eta else {
        result.curves_withheld = Some("the areas carry no pulsatile signal".to_owned());
        result.warnings = warnings;
        return Ok(result);
    };
    // A flow at a wave speed the data do not determine is the grid's or the
    // prior's, not a measurement: without a prior it is not computed.
    if !speed.identified && !speed.posterior {
        result.curves_withheld = Some(format!(
            "the data do not identify the wave speed (90 % interval {}), so the pulsatile flow, which scales with it, is not measured",
            speed::fmt_interval(speed.ci90_cm_s)
        ));
        result.warnings = warnings;
        return Ok(result);
    }
    result.curves_basis = Some(if speed.identified {
        CurvesBasis::Data
    } else {
        CurvesBasis::Prior
    });
    let stage = FlowStage {
        h: &h,
        model,
        speed: &speed,
        setup: &setup,
        options,
        t_s,
        reports,
    };
    result.curves = stage.curves(eta, &mut diagnostics, &mut warnings);
    result.diagnostics = diagnostics;
    result.warnings = warnings;
    Ok(result)
}

/// The diagnostics known once the wave speed is: the flow's fill the rest.
fn diagnostics_of(
    h: &Harmonics,
    speed: &SpeedEstimate,
    k_speed: usize,
    setup: &FlowSetup,
) -> RobustDiagnostics {
    let k_max = h.count();
    RobustDiagnostics {
        harmonics: k_max,
        wave_speed_harmonics: k_speed,
        window_gains: setup.gains.clone(),
        window_dropped_harmonics: (k_max + 1..=h.phase_bins).collect(),
        wave_speed_grid_cm_s: speed.grid_cm_s,
        wave_speed_mle_cm_s: speed.mle_cm_s,
        wave_speed_profile_ci90_cm_s: speed.profile_ci90_cm_s,
        posterior: speed.posterior,
        birge_ratio: speed.birge_ratio,
        noise_correlation_samples: speed.correlation_samples,
        aliased_harmonics: alias::modelled(&speed.aliases),
        unresolved_flow_rms_cm3_s: 0.0,
        windows: setup.geo.windows(),
        gauss_newton_iterations: 0,
        bootstrap_draws: 0,
    }
}

/// The result as the wave speed and the mean-flow prior give it, before any curves.
fn speed_result(
    period_s: f64,
    speed: &SpeedEstimate,
    (mean_flow, mean_flow_source): (f64, MeanFlowSource),
    mean_area: f64,
    diagnostics: &RobustDiagnostics,
) -> Robust {
    let alpha_of = |c: Option<f64>| c.map(|c| c * c * mean_area.sqrt());
    Robust {
        wave_speed_cm_s: speed.c_cm_s,
        wave_speed_ci90_cm_s: speed.ci90_cm_s,
        alpha: alpha_of(speed.c_cm_s),
        alpha_ci90: speed.ci90_cm_s.map(alpha_of),
        noise_cm2: speed.noise_cm2,
        mean_flow,
        mean_flow_source,
        stroke_volume_ml: mean_flow * period_s,
        cardiac_output_l_min: mean_flow * 60.0 / 1000.0,
        identified: speed.identified,
        curves: None,
        curves_basis: None,
        curves_withheld: None,
        diagnostics: diagnostics.clone(),
        warnings: Vec::new(),
    }
}

/// What the flow curves at the estimated wave speed are computed from.
struct FlowStage<'a> {
    h: &'a Harmonics,
    model: WaveModel,
    speed: &'a SpeedEstimate,
    setup: &'a FlowSetup,
    options: &'a AnalysisOptions,
    /// The curves' times, and the reported positions (relative to the
    /// harmonics' centre).
    t_s: Vec<f64>,
    reports: Vec<f64>,
}

impl FlowStage<'_> {
    /// The flow curves at η with their band (None: no flow, said in
    /// `warnings`), filling in the flow's diagnostics.
    fn curves(
        &self,
        eta: f64,
        diagnostics: &mut RobustDiagnostics,
        warnings: &mut Vec<String>,
    ) -> Option<RobustCurves> {
        let (h, speed, setup) = (self.h, self.speed, self.setup);
        let mut res = Residual::new(h, self.model);
        res.aliases = speed.aliases.clone();
        let mut scratch = FieldScratch::default();
        let (second, data) = self.second_order();
        let second = second.as_ref();
        let input = FlowInput {
            eta,
            sk: &data,
            s0: &h.s0,
            second,
            mean: setup.mean_flow,
            start: None,
            gains: &setup.gains,
        };
        let sol = match flow_at(setup, &mut res, &input, &mut scratch) {
            Err(why) => {
                warnings.push(format!("no robust flow: {why}"));
                return None;
            }
            Ok(sol) => sol,
        };
        diagnostics.gauss_newton_iterations = sol.fit.iterations;
        if !sol.fit.converged {
            warnings.push(
                "the momentum-balance fit did not converge: the robust flow is approximate"
                    .to_owned(),
            );
        }
        let (inlet, local) = curves_of(setup, &sol);
        let fitted = fitted_harmonics(h, &mut res, eta, &data);
        let tail = tail::estimate(h, speed.noise_cm2, &sol.fit.theta, 2 * h.phases);
        diagnostics.unresolved_flow_rms_cm3_s = tail.flow_rms();
        self.tail_warning(&tail, &inlet, warnings);
        let reported = band::Reported {
            speed,
            fitted: &fitted,
            tail: &tail,
            second,
            theta: &sol.fit.theta,
            centers: band::Centers {
                inlet: &inlet,
                local: &local,
            },
        };
        let band = band::bootstrap(setup, &mut res, &reported, self.options, &mut scratch);
        diagnostics.bootstrap_draws = band.as_ref().map_or(0, |b| b.draws);
        self.band_warnings(band.as_ref(), warnings);
        Some(self.robust_curves(inlet, &local, band))
    }

    /// The second-order field of the speed's correction (if any), and the
    /// harmonics less its folded part, which the field adds back unfolded.
    fn second_order(&self) -> (Option<SecondOrder>, Vec<Vec<C64>>) {
        let h = self.h;
        let k_max = h.count();
        let geo = &self.setup.geo;
        let correction = self.speed.correction.as_ref();
        let second = correction
            .and_then(|c| SecondOrder::new(geo, &self.model, c.eta, c.mean_area, &c.coefs, k_max));
        let data: Vec<Vec<C64>> = match correction {
            Some(c) => {
                h.sk.iter()
                    .zip(&c.folded)
                    .map(|(d, n)| d.iter().zip(n).map(|(a, b)| a - b).collect())
                    .collect()
            }
            None => h.sk.clone(),
        };
        (second, data)
    }

    fn tail_warning(&self, tail: &tail::Tail, inlet: &[f64], warnings: &mut Vec<String>) {
        let pulsatile_rms = rms_about_mean(inlet);
        if tail.flow_rms() > 0.1 * pulsatile_rms {
            warnings.push(format!(
                "harmonics above the {} that {} phases resolve carry an estimated {:.0} % of the pulsatile flow (missing from the curves, and aliased into the data): the band includes them",
                self.h.count(),
                self.h.phases,
                100.0 * tail.flow_rms() / pulsatile_rms.max(f64::MIN_POSITIVE)
            ));
        }
    }

    fn band_warnings(&self, band: Option<&band::Band>, warnings: &mut Vec<String>) {
        if let Some(b) = band
            && b.failed > 0
        {
            warnings.push(format!(
                "{} of {} bootstrap draws gave no flow and are left out of the band",
                b.failed,
                b.failed + b.draws
            ));
        }
        if self.speed.ci90_cm_s[1].is_none() && band.is_some() {
            warnings.push(format!(
                "the wave-speed interval is open above: the flow band assumes c <= {:.0} cm/s (the grid's end)",
                self.speed.grid_cm_s[1]
            ));
        }
    }

    fn robust_curves(
        &self,
        inlet: Vec<f64>,
        local: &[Vec<f64>],
        band: Option<band::Band>,
    ) -> RobustCurves {
        let (q05, q95) = match &band {
            Some(b) => (Some(b.inlet.0.clone()), Some(b.inlet.1.clone())),
            None => (None, None),
        };
        let local_flows = self
            .options
            .report_fractions
            .iter()
            .zip(&self.reports)
            .enumerate()
            .map(|(i, (&fraction, &x))| RobustLocalFlow {
                position_cm: x + self.h.center,
                fraction,
                flow_cm3_s: local[i].clone(),
                flow_q05_cm3_s: band.as_ref().map(|b| b.local[i].0.clone()),
                flow_q95_cm3_s: band.as_ref().map(|b| b.local[i].1.clone()),
            })
            .collect();
        RobustCurves {
            t_s: self.t_s.clone(),
            inlet_flow_cm3_s: inlet,
            inlet_flow_q05_cm3_s: q05,
            inlet_flow_q95_cm3_s: q95,
            local_flows,
        }
    }
}

/// RMS of a curve about its mean over one cycle (the last sample repeats t = 0).
fn rms_about_mean(q: &[f64]) -> f64 {
    let n = q.len().saturating_sub(1).max(1);
    let mean = q[..n].iter().sum::<f64>() / n as f64;
    (q[..n].iter().map(|v| (v - mean).powi(2)).sum::<f64>() / n as f64).sqrt()
}
