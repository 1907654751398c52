//! The pulsatile flow at one η, for the estimate and every bootstrap draw
//! alike: the set-up built once per table, the momentum-balance fit at η
//! and the inlet and local curves it gives.

use nalgebra::{Complex, Matrix3, Vector3};

use super::super::options::{AnalysisOptions, MeanFlowSource};
use super::super::table::AreaTable;
use super::flow::{
    self, FieldScratch, FieldSpec, FlowFit, Geometry, SecondOrder, StationField, TimeTable,
};
use super::model::{Harmonics, WaveModel};
use super::wave::Residual;

type C64 = Complex<f64>;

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

/// The flow at one η: the fit, the smoothed field it was made on, and the
/// mean flow it holds.
pub(crate) struct FlowSolution {
    pub fit: FlowFit,
    pub field: StationField,
    pub mean: f64,
}

/// What one flow fit is made to: the area harmonics `sk` and mean areas
/// `s0` on the table's positions, at η, with the window's gains per bin.
pub(crate) struct FlowInput<'a> {
    pub eta: f64,
    /// The harmonics less the folded second-order part (if any), which the
    /// field then adds back unfolded.
    pub sk: &'a [Vec<C64>],
    pub s0: &'a [f64],
    pub second: Option<&'a SecondOrder>,
    pub mean: f64,
    /// A warm start (the bootstrap's: the estimate's θ).
    pub start: Option<&'a [f64]>,
    pub gains: &'a [f64],
}

/// Why a flow fit gave no flow.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub(crate) enum FlowError {
    #[error("the smoothed area is not positive at x = {x_cm:.2} cm, t = {t_s:.3} s")]
    AreaNotPositive { x_cm: f64, t_s: f64 },
    #[error("the momentum-balance fit diverged")]
    Diverged,
}

/// The flow at `input.eta`: the smoothed field, then Gauss-Newton.
pub(crate) fn flow_at(
    setup: &FlowSetup,
    res: &mut Residual,
    input: &FlowInput,
    scratch: &mut FieldScratch,
) -> Result<FlowSolution, FlowError> {
    let eta = input.eta;
    let mut coefs = res.own_coefficients(eta, input.sk);
    for (c, g) in coefs.iter_mut().zip(input.gains) {
        c[0] /= g;
        c[1] /= g;
    }
    let mut field = StationField::default();
    let spec = FieldSpec {
        eta,
        coefs: &coefs,
        second: input.second,
        quad_s0: quadratic(&res.h.x, input.s0),
    };
    flow::station_field(&setup.geo, &setup.model, spec, scratch, &mut field);
    let alpha = setup.sqrt_mean_area / eta;
    let mats =
        flow::balance_matrices(&setup.geo, &field, &setup.balance, alpha).map_err(|(x, t_s)| {
            FlowError::AreaNotPositive {
                x_cm: x + res.h.center,
                t_s,
            }
        })?;
    // A warm start is a few steps from its minimum.
    let max_iterations = if input.start.is_some() { 8 } else { 60 };
    let fit = flow::solve_flow(
        &mats,
        &setup.balance,
        input.mean,
        coefs.len(),
        input.start,
        max_iterations,
    );
    if fit.theta.iter().any(|v| !v.is_finite()) {
        return Err(FlowError::Diverged);
    }
    Ok(FlowSolution {
        fit,
        field,
        mean: input.mean,
    })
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

/// What the momentum balance is solved on: the model, the windows'
/// geometry (with the reported positions), the times of the balance and
/// of the curves, the mean flow and its draw; and the curves' times and
/// the reported positions (relative to the harmonics' centre).
pub(crate) fn flow_setup(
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
            MeanFlowSource::CardiacOutput | MeanFlowSource::StrokeVolume => {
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

/// The model's harmonics at the table's positions (two waves at η for
/// k >= 1, with the aliases fitted beside them folded in, a quadratic for
/// k = 0): what the bootstrap adds noise to.
pub(crate) struct Fitted {
    pub s0: Vec<f64>,
    pub sk: Vec<Vec<C64>>,
}

pub(crate) fn fitted_harmonics(
    h: &Harmonics,
    res: &mut Residual,
    eta: f64,
    data: &[Vec<C64>],
) -> Fitted {
    let sk = res.fitted_bins(eta, data);
    let q = quadratic(&h.x, &h.s0);
    Fitted {
        s0: h.x.iter().map(|&x| q[0] + x * (q[1] + x * q[2])).collect(),
        sk,
    }
}
