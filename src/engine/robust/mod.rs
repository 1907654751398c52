//! The robust estimator of docs/method.md section 6, beside the paper's block
//! method: the wave speed from the spatial shape of the area harmonics (with
//! a profile-likelihood interval and, optionally, a log-normal prior), the
//! pulsatile flow from the windowed nonlinear momentum balance at that
//! alpha (with a bootstrap band), and the mean flow from the prior, said so.

pub mod alias;
pub mod band;
pub mod contamination;
pub mod covariance;
pub mod flow;
pub mod nonlinear;
pub mod speed;
pub mod tail;
pub mod wave;

use nalgebra::{Complex, Matrix3, Vector3};

use super::error::{EngineError, InputError};
use super::options::{AnalysisOptions, MeanFlowSource};
use super::result::{CurvesBasis, Robust, RobustCurves, RobustDiagnostics, RobustLocalFlow};
use super::table::AreaTable;
use super::trig::{self, TrigBasis};
use super::window::TemporalWindow;
use flow::{FieldScratch, FlowFit, Geometry, SecondOrder, StationField, TimeTable};
use wave::{Harmonics, Residual, WaveModel};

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
                100.0 * super::window::MIN_GAIN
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

/// Least-squares quadratic in x (centered, so well conditioned).
fn quadratic(x: &[f64], y: &[f64]) -> [f64; 3] {
    let mut a = Matrix3::zeros();
    let mut b = Vector3::zeros();
    for (&xi, &yi) in x.iter().zip(y) {
        let v = Vector3::new(1.0, xi, xi * xi);
        a += v * v.transpose();
        b += v * yi;
    }
    match a.cholesky() {
        Some(ch) => {
            let c = ch.solve(&b);
            [c[0], c[1], c[2]]
        }
        None => [y.iter().sum::<f64>() / y.len().max(1) as f64, 0.0, 0.0],
    }
}

/// Everything the flow fit needs, built once per table.
pub(crate) struct FlowSetup {
    pub model: WaveModel,
    pub geo: Geometry,
    pub balance: TimeTable,
    pub output: TimeTable,
    pub mean_flow: f64,
    /// How the bootstrap draws the mean flow: uniform on the bounds, or
    /// normal about a given cardiac output.
    pub mean_flow_draw: MeanFlowDraw,
    pub sqrt_mean_area: f64,
    /// The window's nominal gain per bin: the flow's harmonics are the
    /// fitted waves over it.
    pub gains: Vec<f64>,
}

#[derive(Debug, Clone, Copy)]
pub(crate) enum MeanFlowDraw {
    Uniform(f64, f64),
    Normal(f64, f64),
}

/// Relative standard deviation assumed for a cardiac output given by the caller.
const CARDIAC_OUTPUT_RELATIVE_SD: f64 = 0.1;

/// The flow at η for area harmonics `sk` and mean areas `s0` on the table's
/// positions: the smoothed field, then Gauss-Newton. Err with a reason.
pub(crate) struct FlowSolution {
    pub fit: FlowFit,
    pub field: StationField,
    pub mean: f64,
}

/// `sk`: the harmonics less the folded second-order part (if any), which
/// the field then adds back unfolded.
#[allow(clippy::too_many_arguments)]
pub(crate) fn flow_at(
    setup: &FlowSetup,
    res: &mut Residual,
    eta: f64,
    sk: &[Vec<C64>],
    s0: &[f64],
    second: Option<&SecondOrder>,
    mean: f64,
    start: Option<&[f64]>,
    gains: &[f64],
    scratch: &mut FieldScratch,
) -> Result<FlowSolution, String> {
    let mut coefs = res.own_coefficients(eta, sk);
    for (c, g) in coefs.iter_mut().zip(gains) {
        c[0] /= g;
        c[1] /= g;
    }
    let quad = quadratic(&res.h.x, s0);
    let mut field = StationField::default();
    flow::station_field(
        &setup.geo,
        &setup.model,
        eta,
        &coefs,
        second,
        quad,
        scratch,
        &mut field,
    );
    let alpha = setup.sqrt_mean_area / eta;
    let mats =
        flow::balance_matrices(&setup.geo, &field, &setup.balance, alpha).map_err(|(x, t)| {
            format!(
                "the smoothed area is not positive at x = {:.2} cm, t = {t:.3} s",
                x + res.h.center
            )
        })?;
    // A warm start (the bootstrap's) is a few steps from its minimum.
    let max_iterations = if start.is_some() { 8 } else { 60 };
    let fit = flow::solve_flow(
        &mats,
        &setup.balance,
        mean,
        coefs.len(),
        start,
        max_iterations,
    );
    if fit.theta.iter().any(|v| !v.is_finite()) {
        return Err("the momentum-balance fit diverged".to_owned());
    }
    Ok(FlowSolution { fit, field, mean })
}

/// The inlet flow on the output times.
fn inlet_of(setup: &FlowSetup, sol: &FlowSolution) -> Vec<f64> {
    let tt = &setup.output;
    (0..tt.t.len())
        .map(|m| {
            let mut q = sol.mean;
            for (k, pair) in sol.fit.theta.chunks_exact(2).enumerate() {
                q += pair[0] * tt.e[m][k].re + pair[1] * tt.e[m][k].im;
            }
            q
        })
        .collect()
}

/// Inlet flow and the local flows on the output times.
pub(crate) fn curves_of(setup: &FlowSetup, sol: &FlowSolution) -> (Vec<f64>, Vec<Vec<f64>>) {
    let tt = &setup.output;
    let inlet = inlet_of(setup, sol);
    let local = setup
        .geo
        .reports
        .iter()
        .map(|&j| {
            inlet
                .iter()
                .enumerate()
                .map(|(m, q)| q + flow::area_and_phi(&sol.field, tt, m, j).1)
                .collect()
        })
        .collect();
    (inlet, local)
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
            MeanFlowSource::PriorBoundsMidpoint => "the middle of the mean-flow bounds",
        }
    )];
    if h.count() < h.phase_bins {
        warnings.push(format!(
            "the temporal window ({:.0} ms) leaves less than {:.0} % of harmonics {}-{} for some window shape: they are left out of the fit and the curves, and their flow is in the band",
            1e3 * window.width_s,
            100.0 * super::window::MIN_GAIN,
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

/// What the momentum balance is solved on: the model, the windows'
/// geometry (with the reported positions), the times of the balance and
/// of the curves, the mean flow and its draw; and the curves' times and
/// the reported positions (relative to the harmonics' centre).
fn flow_setup(
    table: &AreaTable,
    options: &AnalysisOptions,
    h: &Harmonics,
    model: WaveModel,
    mean_area: f64,
    (mean_flow, mean_flow_source): (f64, MeanFlowSource),
) -> (FlowSetup, Vec<f64>, Vec<f64>) {
    let period = table.period_s();
    let intervals = options.curve_points - 1;
    let t_s: Vec<f64> = (0..=intervals)
        .map(|k| k as f64 * period / intervals as f64)
        .collect();
    let length = table.length_cm();
    let x_first = table.positions_cm[0];
    let reports: Vec<f64> = options
        .report_fractions
        .iter()
        .map(|f| x_first + f * length - h.center)
        .collect();
    let k_max = h.count();
    let setup = FlowSetup {
        model,
        geo: Geometry::new(h.x[0], h.x[h.x.len() - 1], &reports),
        balance: TimeTable::new(
            h.omega,
            (0..flow::BALANCE_TIMES)
                .map(|m| m as f64 * period / flow::BALANCE_TIMES as f64)
                .collect(),
            k_max,
        ),
        output: TimeTable::new(h.omega, t_s.clone(), k_max),
        mean_flow,
        mean_flow_draw: match mean_flow_source {
            MeanFlowSource::CardiacOutput => {
                MeanFlowDraw::Normal(mean_flow, CARDIAC_OUTPUT_RELATIVE_SD * mean_flow)
            }
            MeanFlowSource::PriorBoundsMidpoint => {
                MeanFlowDraw::Uniform(options.mean_flow_min_cm3_s, options.mean_flow_max_cm3_s)
            }
        },
        sqrt_mean_area: mean_area.sqrt(),
        gains: (1..=k_max).map(|k| h.gain(k)).collect(),
    };
    (setup, t_s, reports)
}

/// Runs the robust estimator on a validated table.
pub fn estimate(
    table: &AreaTable,
    options: &AnalysisOptions,
    window: TemporalWindow,
) -> Result<Robust, EngineError> {
    validate(table)?;
    let h = harmonics(table, window)?;
    let period = table.period_s();
    let (mean_flow, mean_flow_source) = options.prior_mean_flow();
    let mean_area = h.s0.iter().sum::<f64>() / h.s0.len() as f64;
    if mean_area.is_nan() || mean_area <= 0.0 {
        return Err(EngineError::Numerical(
            "the mean area of the harmonic fit is not positive".to_owned(),
        ));
    }
    let model = WaveModel {
        omega: h.omega,
        u: mean_flow / mean_area,
    };
    let mut warnings = input_warnings(table, &h, window, mean_flow, mean_flow_source);
    let (speed, k_speed) = wave_speed(&h, model, mean_area, options, window, &mut warnings);
    warnings.extend(speed.warnings.iter().cloned());

    let (setup, t_s, reports) = flow_setup(
        table,
        options,
        &h,
        model,
        mean_area,
        (mean_flow, mean_flow_source),
    );
    let k_max = h.count();
    let mut diagnostics = RobustDiagnostics {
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
    };
    let alpha_of = |c: Option<f64>| c.map(|c| c * c * mean_area.sqrt());
    let mut result = Robust {
        wave_speed_cm_s: speed.c_cm_s,
        wave_speed_ci90_cm_s: speed.ci90_cm_s,
        alpha: alpha_of(speed.c_cm_s),
        alpha_ci90: speed.ci90_cm_s.map(alpha_of),
        noise_cm2: speed.noise_cm2,
        mean_flow,
        mean_flow_source,
        stroke_volume_ml: mean_flow * period,
        cardiac_output_l_min: mean_flow * 60.0 / 1000.0,
        identified: speed.identified,
        curves: None,
        curves_basis: None,
        curves_withheld: None,
        diagnostics: diagnostics.clone(),
        warnings: Vec::new(),
    };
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

    let mut res = Residual::new(&h, model);
    res.aliases = speed.aliases.clone();
    let mut scratch = FieldScratch::default();
    let second = speed
        .correction
        .as_ref()
        .and_then(|c| SecondOrder::new(&setup.geo, &model, c.eta, c.mean_area, &c.coefs, k_max));
    let second = second.as_ref();
    let data: Vec<Vec<C64>> = match &speed.correction {
        Some(c) => {
            h.sk.iter()
                .zip(&c.folded)
                .map(|(d, n)| d.iter().zip(n).map(|(a, b)| a - b).collect())
                .collect()
        }
        None => h.sk.clone(),
    };
    match flow_at(
        &setup,
        &mut res,
        eta,
        &data,
        &h.s0,
        second,
        mean_flow,
        None,
        &setup.gains,
        &mut scratch,
    ) {
        Err(why) => warnings.push(format!("no robust flow: {why}")),
        Ok(sol) => {
            diagnostics.gauss_newton_iterations = sol.fit.iterations;
            if !sol.fit.converged {
                warnings.push(
                    "the momentum-balance fit did not converge: the robust flow is approximate"
                        .to_owned(),
                );
            }
            let (inlet, local) = curves_of(&setup, &sol);
            let fitted = fitted_harmonics(&h, &mut res, eta, &data);
            let tail = tail::estimate(&h, speed.noise_cm2, &sol.fit.theta, 2 * h.phases);
            diagnostics.unresolved_flow_rms_cm3_s = tail.flow_rms();
            let pulsatile_rms = rms_about_mean(&inlet);
            if tail.flow_rms() > 0.1 * pulsatile_rms {
                warnings.push(format!(
                    "harmonics above the {k_max} that {} phases resolve carry an estimated {:.0} % of the pulsatile flow (missing from the curves, and aliased into the data): the band includes them",
                    h.phases,
                    100.0 * tail.flow_rms() / pulsatile_rms.max(f64::MIN_POSITIVE)
                ));
            }
            let band = band::bootstrap(
                &setup,
                &mut res,
                &speed,
                &fitted,
                &tail,
                second,
                &sol.fit.theta,
                band::Centers {
                    inlet: &inlet,
                    local: &local,
                },
                options,
                &mut scratch,
            );
            diagnostics.bootstrap_draws = band.as_ref().map_or(0, |b| b.draws);
            if let Some(b) = &band
                && b.failed > 0
            {
                warnings.push(format!(
                    "{} of {} bootstrap draws gave no flow and are left out of the band",
                    b.failed,
                    b.failed + b.draws
                ));
            }
            if speed.ci90_cm_s[1].is_none() && band.is_some() {
                warnings.push(format!(
                    "the wave-speed interval is open above: the flow band assumes c <= {:.0} cm/s (the grid's end)",
                    speed.grid_cm_s[1]
                ));
            }
            let (q05, q95) = match &band {
                Some(b) => (Some(b.inlet.0.clone()), Some(b.inlet.1.clone())),
                None => (None, None),
            };
            let local_flows = options
                .report_fractions
                .iter()
                .zip(&reports)
                .enumerate()
                .map(|(i, (&fraction, &x))| RobustLocalFlow {
                    position_cm: x + h.center,
                    fraction,
                    flow_cm3_s: local[i].clone(),
                    flow_q05_cm3_s: band.as_ref().map(|b| b.local[i].0.clone()),
                    flow_q95_cm3_s: band.as_ref().map(|b| b.local[i].1.clone()),
                })
                .collect();
            result.curves = Some(RobustCurves {
                t_s,
                inlet_flow_cm3_s: inlet,
                inlet_flow_q05_cm3_s: q05,
                inlet_flow_q95_cm3_s: q95,
                local_flows,
            });
        }
    }
    result.diagnostics = diagnostics;
    result.warnings = warnings;
    Ok(result)
}

/// RMS of a curve about its mean over one cycle (the last sample repeats t = 0).
fn rms_about_mean(q: &[f64]) -> f64 {
    let n = q.len().saturating_sub(1).max(1);
    let mean = q[..n].iter().sum::<f64>() / n as f64;
    (q[..n].iter().map(|v| (v - mean).powi(2)).sum::<f64>() / n as f64).sqrt()
}

/// The model's harmonics at the table's positions (two waves at η for
/// k >= 1, with the aliases fitted beside them folded in, a quadratic for
/// k = 0): what the bootstrap adds noise to.
pub(crate) struct Fitted {
    pub s0: Vec<f64>,
    pub sk: Vec<Vec<C64>>,
}

fn fitted_harmonics(h: &Harmonics, res: &mut Residual, eta: f64, data: &[Vec<C64>]) -> Fitted {
    let sk = res.fitted_bins(eta, data);
    let q = quadratic(&h.x, &h.s0);
    Fitted {
        s0: h.x.iter().map(|&x| q[0] + x * (q[1] + x * q[2])).collect(),
        sk,
    }
}
