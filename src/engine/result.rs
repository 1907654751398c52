//! The reconstruction result: the JSON contract of docs/method.md section 3 plus
//! what a researcher needs to judge it.

use serde::{Deserialize, Serialize};

use super::options::{AnalysisOptions, MeanFlowSource};
use super::periodic::Inadmissible;
use super::search::{Piece, Scan};
use super::trig::{Harmonics, HarmonicsSource};
use super::window::WindowSource;

/// Whether the mathematics gave an answer.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Status {
    /// alpha_opt and the flows are given.
    Ok,
    /// No alpha in the search range gives both blocks an admissible periodic solution.
    NoAdmissibleSolution,
    /// Admissible alphas exist, but none gives a mean flow within the bounds.
    NoFeasibleAlpha,
    /// alpha_opt was found, but the whole segment has no admissible solution at it.
    SegmentInadmissible,
    /// The paper's method was not run (options.method = "robust"): its fields
    /// are null or empty; the fit residual in `diagnostics` and `womersley`
    /// come from the robust method's (N-1)/2-harmonic fit.
    NotRun,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct LocalFlow {
    pub position_cm: f64,
    pub fraction: f64,
    pub flow_cm3_s: Vec<f64>,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Curves {
    /// One cardiac cycle, t = 0 and t = T both included.
    pub t_s: Vec<f64>,
    /// Q(t) at x = 0.
    pub inlet_flow_cm3_s: Vec<f64>,
    pub local_flows: Vec<LocalFlow>,
    /// P(t) = dQ/dalpha, s (flow per alpha: cm³/s per cm³/s²); null where the
    /// Floquet multiplier is 1 and P is not unique.
    pub sensitivity_s: Option<Vec<f64>>,
    /// q(t, x) at the table's positions: `flow_field_cm3_s[k][j]` at `t_s[k]`, `positions_cm[j]`.
    pub positions_cm: Vec<f64>,
    pub flow_field_cm3_s: Vec<Vec<f64>>,
    /// Riccati coefficients of the whole segment at alpha_opt, for the phase
    /// picture: Q' = A Q² + B Q + C.
    pub riccati_a: Vec<f64>,
    pub riccati_b: Vec<f64>,
    pub riccati_c: Vec<f64>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Reynolds {
    pub position_cm: Vec<f64>,
    pub mean: Vec<f64>,
    pub peak: Vec<f64>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Womersley {
    pub position_cm: Vec<f64>,
    pub value: Vec<f64>,
}

/// Which side of the feasible set alpha_opt sits on, if any.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Edge {
    Low,
    High,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct BlockDiagnostics {
    pub x_start_cm: f64,
    pub x_end_cm: f64,
    pub discriminant: Option<f64>,
    pub continuous_solutions: usize,
    pub mean_flow_cm3_s: Option<f64>,
    pub max_velocity_ratio: Option<f64>,
    pub floquet_multiplier: Option<f64>,
    pub kotin: Option<bool>,
    pub inadmissible: Option<Inadmissible>,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Diagnostics {
    /// True only when alpha_opt is an interior minimum of I, the solution is
    /// subsonic, the fit explains the data and I is curved at the optimum.
    pub identified: bool,
    /// alpha_opt on an edge of its piece of the feasible set: set by the
    /// bounds (the cardiac-output prior or admissibility), not by the data.
    pub optimum_on_edge: Option<Edge>,
    /// max over t and x of |u| / c along the segment at alpha_opt (near 1: spurious near-sonic branch).
    pub max_velocity_ratio: Option<f64>,
    /// d²I / d(ln alpha)² at alpha_opt, (cm³/s)² s.
    pub consistency_curvature: Option<f64>,
    /// Relative change of alpha that doubles I (sqrt(2 I / I'')), a width of the minimum.
    pub alpha_relative_width: Option<f64>,
    /// RMS of data - trigonometric fit, cm², and as a fraction of the pulsatile RMS.
    pub fit_residual_cm2: f64,
    pub fit_residual_relative: f64,
    /// exp(∫ (2AQ + B) dt) of the whole segment at alpha_opt.
    pub floquet_multiplier: Option<f64>,
    pub upstream_block: Option<BlockDiagnostics>,
    pub downstream_block: Option<BlockDiagnostics>,
    /// Fixed RK4 steps per cycle used for every ODE, and pair evaluations made.
    pub integration_steps: usize,
    pub evaluations: usize,
    /// Harmonics of the fit of S in time, and whether the options gave
    /// them or the data chose them.
    #[serde(default = "default_harmonics")]
    pub harmonics: usize,
    #[serde(default)]
    pub harmonics_source: HarmonicsSource,
    /// With harmonics chosen from the data: each resolved harmonic's
    /// signal-to-noise power ratio (1, 2, ...); the choice is the highest
    /// at or above 1. Empty when the options gave them, or when the table
    /// has too few positions to measure the noise (then every resolved one).
    #[serde(default)]
    pub harmonic_snr: Vec<f64>,
}

/// What results stored before the choice used: the former default.
fn default_harmonics() -> usize {
    3
}

#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Reconstruction {
    pub status: Status,
    /// Why there is no answer, when status is not ok.
    pub reason: Option<String>,
    pub alpha_min: Option<f64>,
    pub alpha_max: Option<f64>,
    pub alpha_opt: Option<f64>,
    pub mse: Option<f64>,
    pub mean_flow: Option<f64>,
    pub kotin: Option<bool>,
    /// Pulse-wave velocity implied by alpha_opt, c = sqrt(alpha / sqrt(mean S)), cm/s.
    pub wave_speed_cm_s: Option<f64>,
    pub heart_rate_bpm: f64,
    pub period_s: f64,
    pub segment_length_cm: f64,
    /// The paper's flow curves; null without an answer, and withheld
    /// (`curves_withheld` says why) when the data do not identify alpha.
    pub curves: Option<Curves>,
    pub curves_withheld: Option<String>,
    pub reynolds: Option<Reynolds>,
    pub womersley: Womersley,
    pub feasible_set: Vec<Piece>,
    pub alpha_search_range: [f64; 2],
    pub scan: Scan,
    /// I(alpha) and qbar(alpha) finely sampled over the feasible piece that
    /// holds alpha_opt (null when there is no optimum).
    pub consistency_profile: Option<ConsistencyProfile>,
    pub diagnostics: Diagnostics,
    pub warnings: Vec<String>,
    /// The robust estimator's answer (docs/method.md section 6); null when
    /// options.method is "paper".
    pub robust: Option<Robust>,
    /// What a clinician reads off the robust flow: peak and minimum with
    /// their time and band, the backward-flow fraction, Reynolds and
    /// Womersley numbers (null without robust curves).
    #[serde(default)]
    pub robust_flow: Option<RobustFlow>,
    /// The scanner's temporal window both methods corrected for, seconds
    /// (full width at half maximum; 0: instantaneous phases), and where it
    /// came from.
    pub temporal_window_s: f64,
    pub temporal_window_source: WindowSource,
    /// One answer over both methods: measured, bounded by priors or not
    /// measurable, with a headline and the reasons (null only in results
    /// stored before verdicts existed).
    #[serde(default)]
    pub verdict: Option<Verdict>,
    pub options: AnalysisOptions,
}

impl Reconstruction {
    /// A result before (or without) an answer: status ok, every number of
    /// the paper's method null, nothing searched yet. Callers set what they know.
    pub fn unanswered(
        table: &super::AreaTable,
        options: &AnalysisOptions,
        womersley: Womersley,
        diagnostics: Diagnostics,
    ) -> Self {
        Self {
            status: Status::Ok,
            reason: None,
            alpha_min: None,
            alpha_max: None,
            alpha_opt: None,
            mse: None,
            mean_flow: None,
            kotin: None,
            wave_speed_cm_s: None,
            heart_rate_bpm: table.heart_rate_bpm,
            period_s: table.period_s(),
            segment_length_cm: table.length_cm(),
            curves: None,
            curves_withheld: None,
            reynolds: None,
            womersley,
            feasible_set: Vec::new(),
            alpha_search_range: [0.0, 0.0],
            scan: Default::default(),
            consistency_profile: None,
            diagnostics,
            warnings: Vec::new(),
            robust: None,
            robust_flow: None,
            temporal_window_s: 0.0,
            temporal_window_source: WindowSource::Table,
            verdict: None,
            options: options.clone(),
        }
    }
}

/// What a method's flow curves rest on.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum CurvesBasis {
    /// The data identify the wave speed.
    Data,
    /// The wave speed comes from the prior (options.wave_speed_prior).
    Prior,
}

/// A local flow of the robust method with its 5-95 % band.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct RobustLocalFlow {
    pub position_cm: f64,
    pub fraction: f64,
    pub flow_cm3_s: Vec<f64>,
    pub flow_q05_cm3_s: Option<Vec<f64>>,
    pub flow_q95_cm3_s: Option<Vec<f64>>,
}

/// The robust method's flow curves on the same times as the paper's. The
/// bands (null without bootstrap draws) are for the pulsatile part: the mean
/// flow is a prior and has no band.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct RobustCurves {
    pub t_s: Vec<f64>,
    pub inlet_flow_cm3_s: Vec<f64>,
    pub inlet_flow_q05_cm3_s: Option<Vec<f64>>,
    pub inlet_flow_q95_cm3_s: Option<Vec<f64>>,
    pub local_flows: Vec<RobustLocalFlow>,
}

/// How the robust method reached its numbers.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct RobustDiagnostics {
    /// Harmonics of S used per slice: those of the floor((N - 1) / 2) the
    /// phases resolve that the temporal window leaves.
    pub harmonics: usize,
    /// The harmonics (1..=this) the wave speed is fitted on: those below the
    /// first whose aliases would carry a twentieth of its signal.
    pub wave_speed_harmonics: usize,
    /// The window's nominal gain at each used harmonic (1, 2, ...): what the
    /// flow's harmonics were divided by.
    pub window_gains: Vec<f64>,
    /// Harmonics the phases resolve but the window all but removes (gain
    /// below 0.3 for some window shape): left out of the fit and the
    /// curves, their flow is in the band.
    pub window_dropped_harmonics: Vec<usize>,
    /// The wave-speed grid actually searched, cm/s (the lower end is raised
    /// to twice the mean velocity when needed).
    pub wave_speed_grid_cm_s: [f64; 2],
    /// The maximum-likelihood wave speed (equal to wave_speed_cm_s without a
    /// prior), cm/s; null when the likelihood peaks beyond the grid's fast end.
    pub wave_speed_mle_cm_s: Option<f64>,
    /// The 90 % profile-likelihood interval before the model-error term, cm/s.
    pub wave_speed_profile_ci90_cm_s: [Option<f64>; 2],
    /// True when wave_speed_cm_s is the posterior median under options.wave_speed_prior.
    pub posterior: bool,
    /// How much more the harmonics disagree about the wave speed than their
    /// noise allows (Birge ratio; 1 = consistent), under the table's stated
    /// error covariance where it states one. The interval is widened by its
    /// square root (with a stated covariance, where it is significant).
    pub birge_ratio: f64,
    /// How many neighbouring positions share an area error: with a stated
    /// covariance, how many it shares along the wave speed's direction (and
    /// the likelihood is that covariance's); otherwise the residual's
    /// integrated correlation time along the segment, corrected for the
    /// fit (1 = independent errors), and the interval is widened by the
    /// square root of the larger of this and birge_ratio.
    pub noise_correlation_samples: f64,
    /// Harmonics above `harmonics` that the data showed folded into the
    /// bins and that the fit separates by their shape along the segment:
    /// fitted beside the bins' own waves, so they no longer read as flow
    /// (their own flow is not in the curves; it is in the band).
    pub aliased_harmonics: Vec<usize>,
    /// Estimated RMS of the flow harmonics the phases cannot resolve, cm³/s
    /// (extrapolated from the area spectrum; in the band, not in the curves).
    pub unresolved_flow_rms_cm3_s: f64,
    /// Momentum-balance windows and Gauss-Newton iterations of the flow fit.
    pub windows: usize,
    pub gauss_newton_iterations: usize,
    /// Bootstrap draws whose flow fit succeeded.
    pub bootstrap_draws: usize,
}

/// The robust estimator (docs/method.md section 6): wave speed from the spatial
/// shape of the area harmonics, pulsatile flow from the windowed momentum
/// balance, mean flow from the prior.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Robust {
    /// Pulse-wave velocity, cm/s: the maximum-likelihood value, or the
    /// posterior median with a prior; null when the areas carry no pulsatile signal.
    pub wave_speed_cm_s: Option<f64>,
    /// 90 % interval for the wave speed, model error included; an end is
    /// null when the interval is open on that side.
    pub wave_speed_ci90_cm_s: [Option<f64>; 2],
    /// alpha = c² sqrt(mean S), cm³/s², and its 90 % interval.
    pub alpha: Option<f64>,
    pub alpha_ci90: [Option<f64>; 2],
    /// Estimated standard deviation of the area noise per sample, cm², from
    /// the two-wave fit's residual (so a misfit of the model counts as noise).
    pub noise_cm2: f64,
    /// The assumed mean flow, cm³/s: a prior, not a measurement.
    pub mean_flow: f64,
    pub mean_flow_source: MeanFlowSource,
    /// mean_flow × R-R period, ml, and mean_flow in l/min: the same prior.
    pub stroke_volume_ml: f64,
    pub cardiac_output_l_min: f64,
    /// Whether the data (not the prior) determine the wave speed: the
    /// maximum likelihood inside the grid and its 90 % interval (model error
    /// included) closed and its 99 % interval at most a factor 1.45 wide.
    pub identified: bool,
    /// The flow curves with their band; null when they are withheld.
    pub curves: Option<RobustCurves>,
    /// What the curves rest on: `data` when the data identify the wave
    /// speed, `prior` when only options.wave_speed_prior does.
    pub curves_basis: Option<CurvesBasis>,
    /// Why there are no curves: a flow at a wave speed the data do not
    /// determine (and no prior) is not a measurement.
    pub curves_withheld: Option<String>,
    pub diagnostics: RobustDiagnostics,
    pub warnings: Vec<String>,
}

// The robust flow's figures, beside the result that carries them; they
// are computed in flow_figures.rs.

/// The flow at an extreme of the inlet curve.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FlowExtreme {
    /// The flow, cm³/s: the prior mean flow plus the measured pulsatile part.
    pub flow_cm3_s: f64,
    /// flow_cm3_s less the mean flow: the part the data measure.
    pub pulsatile_cm3_s: f64,
    /// When in the cycle, s after the R wave.
    pub t_s: f64,
    /// The extreme of the band's lower and of its upper edge (5-95 %, of
    /// the pulsatile part, on the prior mean): a curve inside the band has
    /// its extreme inside this.
    pub band_cm3_s: Option<[f64; 2]>,
}

/// Figures of the robust method's inlet flow (null without robust curves).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RobustFlow {
    /// Where they are read: the segment's start, cm.
    pub position_cm: f64,
    /// The mean flow they sit on, cm³/s: the prior (robust.mean_flow_source).
    pub mean_flow_cm3_s: f64,
    pub peak: FlowExtreme,
    pub minimum: FlowExtreme,
    /// Backward volume over forward volume in one cycle (0: no backward
    /// flow). It rests on the prior mean flow as well as on the data.
    pub backward_flow_fraction: f64,
    /// The fraction at the band's upper and lower edge: a curve inside the
    /// band has its fraction inside this.
    pub backward_flow_fraction_band: Option<[f64; 2]>,
    /// Re(t) = 2 rho q / (eta sqrt(pi S)) at the inlet on robust.curves.t_s,
    /// with S the time-mean area there.
    pub inlet_reynolds: Vec<f64>,
    /// Time-mean and peak |Re| at the inlet and the reported positions.
    pub reynolds: Reynolds,
    /// Womersley numbers at the same positions.
    pub womersley: Womersley,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct ConsistencyProfile {
    pub alpha: Vec<f64>,
    /// I(alpha), (cm³/s)² s; null where a block has no admissible solution.
    pub consistency: Vec<Option<f64>>,
    pub block_mean_flow_cm3_s: Vec<Option<f64>>,
}

impl Diagnostics {
    /// Nothing known yet but the fit's misfit and the grid.
    pub fn before_search(
        fit_residual_cm2: f64,
        fit_residual_relative: f64,
        integration_steps: usize,
        harmonics: &Harmonics,
    ) -> Self {
        Self {
            identified: false,
            optimum_on_edge: None,
            max_velocity_ratio: None,
            consistency_curvature: None,
            alpha_relative_width: None,
            fit_residual_cm2,
            fit_residual_relative,
            floquet_multiplier: None,
            upstream_block: None,
            downstream_block: None,
            integration_steps,
            evaluations: 0,
            harmonics: harmonics.count,
            harmonics_source: harmonics.source,
            harmonic_snr: harmonics.snr.clone(),
        }
    }
}

// The verdict's types, beside the result that carries them; the judging is
// in verdict.rs.

/// What [`super::verdict::judge`] found of a reconstruction.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum VerdictKind {
    /// The data identify the wave speed and the pulsatile flow, within the
    /// stated intervals.
    Measured,
    /// Numbers exist, but the priors or bounds set them, not the data.
    BoundedByPriors,
    /// Neither method measured anything.
    NotMeasurable,
}

/// Which method's numbers the headline quotes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum HeadlineMethod {
    Robust,
    Paper,
}

/// Where a headline figure comes from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Basis {
    Measured,
    Prior,
    /// The pulsatile part measured, on the mean flow of the prior (a peak
    /// or minimum flow, the backward-flow fraction).
    MeasuredOnPrior,
}

/// A headline figure in a clinician's units, marked measured or prior.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Figure {
    pub value: f64,
    /// The 90 % interval where the method gives one.
    pub ci90: Option<[Option<f64>; 2]>,
    pub basis: Basis,
}

/// The figures a list of analyses shows.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Figures {
    pub wave_speed_m_s: Option<Figure>,
    pub stroke_volume_ml: Option<Figure>,
    pub cardiac_output_l_min: Option<Figure>,
    /// The mean flow the flow figures sit on, ml/s (a prior).
    #[serde(default)]
    pub mean_flow_ml_s: Option<Figure>,
    /// Peak and minimum inlet flow, ml/s, and the backward-flow fraction,
    /// from the robust flow (`robust_flow`), with their bands.
    #[serde(default)]
    pub peak_flow_ml_s: Option<Figure>,
    #[serde(default)]
    pub minimum_flow_ml_s: Option<Figure>,
    #[serde(default)]
    pub backward_flow_fraction: Option<Figure>,
    /// Where the mean-flow prior comes from, in words.
    #[serde(default)]
    pub mean_flow_prior: Option<String>,
}

/// One reason behind a verdict.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Reason {
    pub code: ReasonCode,
    pub message: String,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ReasonCode {
    /// The robust method identifies the wave speed.
    WaveSpeedIdentified,
    /// The paper's method identifies alpha (an interior, curved minimum).
    PaperIdentified,
    /// Too short for the fundamental's phase to change measurably.
    SegmentTooShort,
    /// The robust method does not identify the wave speed.
    WaveSpeedNotIdentified,
    /// The robust curves rest on options.wave_speed_prior.
    WaveSpeedFromPrior,
    /// The paper's method gives no answer or an unidentified one.
    PaperNotIdentified,
    /// The mean flow (stroke volume, cardiac output) is a prior.
    MeanFlowIsPrior,
    /// The scanner's temporal window is assumed, not known.
    TemporalWindowAssumed,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Verdict {
    pub verdict: VerdictKind,
    /// One sentence for a clinician.
    pub headline: String,
    /// Whose numbers the headline and `figures` quote (null: nobody's).
    pub headline_method: Option<HeadlineMethod>,
    pub figures: Figures,
    pub reasons: Vec<Reason>,
}
