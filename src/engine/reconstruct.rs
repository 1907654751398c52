//! From an area table to the flow: fit, blocks, alpha search, and every
//! output at alpha_opt.

use super::error::{EngineError, InputError};
use super::field::{AreaField, Block, Sampled, TimeGrid, dot};
use super::flow_figures;
use super::options::{AnalysisOptions, Method, limits};
use super::periodic::{BlockSolve, Periodic, fundamental, solve_block};
use super::result::*;
use super::robust;
use super::search::{Pair, Piece, Scan, polish, search};
use super::stop::{self, Control};
use super::table::AreaTable;
use super::trig::{self, Harmonics, HarmonicsSource, TrigBasis, TrigFit};
use super::verdict;
use super::window::{self, TemporalWindow, WindowSource};

/// Wave speeds (cm/s) that bound the default alpha search range.
const SEARCH_WAVE_SPEED_CM_S: [f64; 2] = [10.0, 5000.0];
/// Relative accuracy asked of the monodromy matrix (docs/method.md section 1: alpha moves by
/// percents at ODE tolerances looser than ~1e-8).
const MONODROMY_RTOL: f64 = 1e-8;
/// Accuracy of the scan, which only has to classify alphas.
const SCAN_RTOL: f64 = 1e-5;
const MAX_STEPS: usize = 1 << 17;
/// The pulse-wave velocities of a human aorta, cm/s: an alpha_opt outside
/// them is warned about.
const PLAUSIBLE_WAVE_SPEED_CM_S: [f64; 2] = [200.0, 2000.0];

/// Every check of a table and options that can be made before the
/// reconstruction: what the API runs before it queues a job.
pub fn validate(table: &AreaTable, options: &AnalysisOptions) -> Result<(), InputError> {
    table.validate()?;
    options.validate()?;
    if let Some(w) = options.temporal_window_s {
        window::check_width("options.temporal_window_s", w, table.period_s())?;
    }
    if options.method.runs_paper() {
        validate_paper(table, options)?;
    }
    if options.method == Method::Robust {
        robust::validate(table)?;
    }
    Ok(())
}

fn validate_paper(table: &AreaTable, options: &AnalysisOptions) -> Result<(), InputError> {
    table.validate()?;
    options.validate_for(table.phases.len(), table.length_cm())?;
    search_range(table, options).map(|_| ())
}

/// The alpha search range: the options', or wave speeds of 0.1-50 m/s at the
/// table's mean area (alpha = c² sqrt(S)).
fn search_range(table: &AreaTable, options: &AnalysisOptions) -> Result<(f64, f64), InputError> {
    let n = table.areas_cm2.iter().map(Vec::len).sum::<usize>().max(1);
    let sqrt_s = (table.areas_cm2.iter().flatten().sum::<f64>() / n as f64).sqrt();
    let lo = options
        .alpha_search_min
        .unwrap_or(SEARCH_WAVE_SPEED_CM_S[0].powi(2) * sqrt_s);
    let hi = options
        .alpha_search_max
        .unwrap_or(SEARCH_WAVE_SPEED_CM_S[1].powi(2) * sqrt_s);
    if lo >= hi {
        return Err(InputError::new(
            "options.alpha_search_min",
            format!(
                "the alpha search range [{lo}, {hi}] is empty (the default bounds are wave speeds of 0.1-50 m/s)"
            ),
        ));
    }
    Ok((lo, hi))
}

/// The validated table, its trigonometric fit (the window's attenuation of
/// each harmonic undone, the harmonics it all but removes left out: those
/// are returned), the smooth field and the harmonics used.
fn prepare(
    table: &AreaTable,
    options: &AnalysisOptions,
    window: TemporalWindow,
) -> Result<(TrigFit, AreaField, Vec<usize>, Harmonics), EngineError> {
    validate_paper(table, options)?;
    let period = table.period_s();
    let times: Vec<f64> = table.phases.iter().map(|p| p * period).collect();
    let harmonics = paper_harmonics(table, options, &times)?;
    let basis = TrigBasis::new(harmonics.count, period);
    let mut fit = trig::fit(basis, &times, &table.areas_cm2)?;
    let dropped = undo_window(&mut fit, window);
    let field = AreaField::new(&fit, &table.positions_cm);
    Ok((fit, field, dropped, harmonics))
}

/// options.harmonics, or the data's choice when it is null (with 20
/// noise-free phases the former default of 3 gave a mean flow of 105.8
/// cm³/s against a truth of 80; every harmonic the data hold gives 80.0).
fn paper_harmonics(
    table: &AreaTable,
    options: &AnalysisOptions,
    times: &[f64],
) -> Result<Harmonics, EngineError> {
    Ok(match options.harmonics {
        Some(count) => Harmonics {
            count,
            source: HarmonicsSource::Options,
            snr: Vec::new(),
        },
        None => {
            trig::choose_harmonics(times, table.period_s(), &table.areas_cm2, limits::HARMONICS)?
        }
    })
}

/// Divides each fitted harmonic by the window's nominal gain, or zeroes it
/// where the window leaves too little of it; returns the zeroed ones.
fn undo_window(fit: &mut TrigFit, window: TemporalWindow) -> Vec<usize> {
    let mut dropped = Vec::new();
    for k in 1..=fit.basis.harmonics {
        let scale = if window.resolves(k) {
            1.0 / window.nominal_gain(k)
        } else {
            dropped.push(k);
            0.0
        };
        for m in [2 * k - 1, 2 * k] {
            fit.coeffs[m].iter_mut().for_each(|c| *c *= scale);
        }
    }
    dropped
}

/// The inlet flow Q(t) of the whole segment at a given alpha, on the output
/// times of `options` (t = 0 to T), integrated with `steps` RK4 steps (None:
/// chosen for 1e-8 accuracy). None when no admissible solution exists.
pub fn segment_flow(
    table: &AreaTable,
    options: &AnalysisOptions,
    alpha: f64,
    steps: Option<usize>,
) -> Result<Option<Vec<f64>>, EngineError> {
    let window = window::resolve(
        options.temporal_window_s,
        table.temporal_window_s,
        WindowSource::Table,
        table.period_s(),
    );
    let (_, field, _, _) = prepare(table, options, window)?;
    let seg_block = field.block(field.x_first, field.x_last);
    let intervals = options.curve_points - 1;
    let grid = match steps {
        Some(s) if s > 0 && s.is_multiple_of(intervals) => TimeGrid::new(table.period_s(), s),
        Some(s) => {
            return Err(EngineError::Numerical(format!(
                "{s} steps is not a multiple of the {intervals} output intervals"
            )));
        }
        None => choose_grid(
            table.period_s(),
            intervals,
            &[&seg_block],
            &[alpha],
            MONODROMY_RTOL,
        ),
    };
    let seg = seg_block.sample(&grid);
    let stride = grid.steps / intervals;
    let mut work = Vec::new();
    Ok(solve_block(&seg, alpha, &mut work)
        .solution
        .ok()
        .map(|p| (0..=intervals).map(|k| p.q[k * stride]).collect()))
}

/// Runs the estimators options.method asks for: the paper's block method
/// (the top-level fields) and the robust one (`robust`).
pub fn reconstruct(
    table: &AreaTable,
    options: &AnalysisOptions,
) -> Result<Reconstruction, EngineError> {
    reconstruct_in(table, options, WindowSource::Table)
}

/// [`reconstruct`] under `control`: stopped when it says so.
pub fn reconstruct_within(
    table: &AreaTable,
    options: &AnalysisOptions,
    control: &Control,
) -> Result<Reconstruction, EngineError> {
    stop::run(control, || reconstruct(table, options))?
}

/// [`reconstruct`], with `table_window` naming where the table's own
/// temporal_window_s came from (the table itself, or a study's DICOM).
pub fn reconstruct_in(
    table: &AreaTable,
    options: &AnalysisOptions,
    table_window: WindowSource,
) -> Result<Reconstruction, EngineError> {
    validate(table, options)?;
    // A stroke volume is run as the cardiac output it gives at this heart
    // rate; the result keeps the options as given and names the source.
    let given = options;
    let resolved = options.at_heart_rate(table.heart_rate_bpm);
    let options = &resolved;
    let window = window::resolve(
        options.temporal_window_s,
        table.temporal_window_s,
        table_window,
        table.period_s(),
    );
    let mut result = if options.method.runs_paper() {
        paper(table, options, window)?
    } else {
        paper_not_run(table, options)?
    };
    result.robust = match options.method {
        Method::Paper => None,
        Method::Robust => Some(robust::estimate(table, options, window)?),
        // The paper's answer stands when the robust method cannot run here.
        Method::Both => Some(match robust::validate(table) {
            Ok(()) => robust::estimate(table, options, window)?,
            Err(e) => robust::unavailable(table, options, &e.to_string()),
        }),
    };
    result.options = given.clone();
    // The estimators saw the stroke volume as a cardiac output; the result
    // names what the clinician gave.
    if given.stroke_volume_ml.is_some()
        && let Some(rb) = result.robust.as_mut()
        && rb.mean_flow_source == super::options::MeanFlowSource::CardiacOutput
    {
        rb.mean_flow_source = super::options::MeanFlowSource::StrokeVolume;
    }
    result.robust_flow = result
        .robust
        .as_ref()
        .and_then(|rb| flow_figures::of(rb, table, options));
    result.temporal_window_s = window.width_s;
    result.temporal_window_source = window.source;
    if let Some(w) = window.warning() {
        result.warnings.insert(0, w);
    }
    result.verdict = Some(verdict::judge(&result));
    Ok(result)
}

/// The result's frame when only the robust method runs: the paper's fields
/// are null or empty, status says why; the fit diagnostics and the
/// Womersley numbers come from the (N-1)/2-harmonic fit of the robust method.
fn paper_not_run(
    table: &AreaTable,
    options: &AnalysisOptions,
) -> Result<Reconstruction, EngineError> {
    let period = table.period_s();
    let harmonics = Harmonics {
        count: (table.phases.len() - 1) / 2,
        source: HarmonicsSource::Data,
        snr: Vec::new(),
    };
    let basis = TrigBasis::new(harmonics.count, period);
    let times: Vec<f64> = table.phases.iter().map(|p| p * period).collect();
    let fit = trig::fit(basis, &times, &table.areas_cm2)?;
    let field = AreaField::new(&fit, &table.positions_cm);
    let fit_rel = fit.residual_rms_cm2 / fit.pulsatile_rms_cm2.max(f64::MIN_POSITIVE);
    Ok(Reconstruction {
        status: Status::NotRun,
        reason: Some(
            "options.method is \"robust\": the paper's block method was not run (see `robust`)"
                .to_owned(),
        ),
        alpha_search_range: search_range(table, options).map_or([0.0, 0.0], |(a, b)| [a, b]),
        ..Reconstruction::unanswered(
            table,
            options,
            womersley(&field, &table.positions_cm, options),
            Diagnostics::before_search(fit.residual_rms_cm2, fit_rel, 0, &harmonics),
        )
    })
}

/// What the paper's harmonic fit tells the reader: how much of the signal
/// it leaves, and the harmonics the window left out of it.
fn fit_warnings(
    fit_rel: f64,
    count: usize,
    dropped: &[usize],
    window: TemporalWindow,
) -> Vec<String> {
    let mut warnings = Vec::new();
    if fit_rel > 0.05 {
        warnings.push(format!(
            "the {}-harmonic fit leaves {:.1} % of the pulsatile area signal unexplained (noise, or more harmonics in the data than fitted): the flow is not reliable",
            count,
            100.0 * fit_rel
        ));
    }
    if !dropped.is_empty() {
        warnings.push(format!(
            "the temporal window ({:.0} ms) leaves less than {:.0} % of harmonics {dropped:?} of the {} fitted: they are left out of the paper's fit",
            1e3 * window.width_s,
            100.0 * window::MIN_GAIN,
            count
        ));
    }
    warnings
}

/// Why the search found no optimum: no admissible alpha meets the
/// mean-flow bounds (what they give instead), or none is admissible (why).
fn no_optimum(scan: &Scan, [lo, hi]: [f64; 2], options: &AnalysisOptions) -> (Status, String) {
    if scan.inadmissible.iter().any(Option::is_none) {
        let (qlo, qhi) = scan
            .block_mean_flow_cm3_s
            .iter()
            .flatten()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &v| {
                (a.min(v), b.max(v))
            });
        (
            Status::NoFeasibleAlpha,
            format!(
                "no alpha in [{lo:.4e}, {hi:.4e}] gives a block mean flow within [{}, {}] cm³/s (admissible alphas give {qlo:.2} to {qhi:.2} cm³/s)",
                options.mean_flow_min_cm3_s, options.mean_flow_max_cm3_s
            ),
        )
    } else {
        let why = scan
            .inadmissible
            .iter()
            .flatten()
            .next()
            .map_or("", |w| w.describe());
        (
            Status::NoAdmissibleSolution,
            format!(
                "no alpha in [{lo:.4e}, {hi:.4e}] gives both blocks a physically admissible periodic solution ({why})"
            ),
        )
    }
}

/// The edge of the feasible piece alpha lies on (within 1e-4 in ln alpha),
/// and the warning that says alpha is then set by that bound.
fn on_edge(alpha: f64, piece: &Piece) -> Option<(Edge, String)> {
    let edge_tol = 1e-4;
    let (edge, side, bound) = if (alpha / piece.alpha_low).ln().abs() < edge_tol {
        (Edge::Low, "lower", piece.low_bound)
    } else if (piece.alpha_high / alpha).ln().abs() < edge_tol {
        (Edge::High, "upper", piece.high_bound)
    } else {
        return None;
    };
    Some((
        edge,
        format!(
            "alpha_opt lies on the {side} edge of the feasible set ({}): alpha is set by that bound, not measured from the data",
            serde_json::to_value(bound)
                .ok()
                .and_then(|v| v.as_str().map(str::to_owned))
                .unwrap_or_default()
        ),
    ))
}

/// The curvature of I in ln(alpha) at alpha (where I is `i_opt`), where
/// both blocks stay admissible a step either side.
fn consistency_curvature(pair: &mut Pair, alpha: f64, i_opt: f64) -> Option<f64> {
    let d: f64 = 1e-3;
    let (ip, im) = (
        pair.eval(alpha * d.exp()).consistency,
        pair.eval(alpha * (-d).exp()).consistency,
    );
    Some((ip? - 2.0 * i_opt + im?) / (d * d))
}

/// What the whole segment's solution at alpha_opt tells the reader.
fn solution_warnings(max_velocity_ratio: f64, unique: bool, kotin: bool) -> Vec<String> {
    let mut warnings = Vec::new();
    if max_velocity_ratio > 0.5 {
        warnings.push(format!(
            "the solution is near-sonic (max |u|/c = {max_velocity_ratio:.2}): a spurious branch of the Riccati equation, not a physiological flow"
        ));
    }
    if !unique {
        warnings.push(
            "the Floquet multiplier is 1: the sensitivity P is not unique and Q(t) is not determined (a travelling wave without reflections)"
                .to_owned(),
        );
    }
    if !kotin {
        warnings.push("Kotin's condition -A·C > 0 does not hold for all t at alpha_opt".to_owned());
    }
    warnings
}

/// The paper's block method on `table`.
/// A result being written: the reconstruction, and the diagnostics and
/// warnings that go into it when it is done.
struct Draft {
    result: Reconstruction,
    diagnostics: Diagnostics,
    warnings: Vec<String>,
}

impl Draft {
    /// The result stopped with `status` for `reason` (also a warning).
    fn stop(mut self, status: Status, reason: String, evaluations: usize) -> Reconstruction {
        self.result.status = status;
        self.result.reason = Some(reason);
        self.warnings
            .push(self.result.reason.clone().unwrap_or_default());
        self.finish(evaluations)
    }

    fn finish(mut self, evaluations: usize) -> Reconstruction {
        self.diagnostics.evaluations = evaluations;
        self.result.diagnostics = self.diagnostics;
        self.result.warnings = self.warnings;
        self.result
    }

    /// How well the data determine alpha at the optimum: on an edge of the
    /// feasible piece or not, and the consistency functional's curvature.
    fn how_determined(&mut self, pair: &mut Pair, alpha: f64, i_opt: f64, piece: &Piece) {
        let diagnostics = &mut self.diagnostics;
        let edge = on_edge(alpha, piece);
        diagnostics.optimum_on_edge = edge.as_ref().map(|(e, _)| *e);
        self.warnings.extend(edge.map(|(_, w)| w));
        if let Some(curv) = consistency_curvature(pair, alpha, i_opt) {
            diagnostics.consistency_curvature = Some(curv);
            diagnostics.alpha_relative_width =
                (curv > 0.0).then(|| (2.0 * i_opt.max(0.0) / curv).sqrt());
        }
        if diagnostics.alpha_relative_width.is_none_or(|w| w > 0.1) {
            self.warnings.push(
                "I(alpha) is nearly flat at alpha_opt (a 10 % change of alpha less than doubles it): alpha is poorly determined by the data"
                    .to_owned(),
            );
        }
    }
}

fn paper(
    table: &AreaTable,
    options: &AnalysisOptions,
    window: TemporalWindow,
) -> Result<Reconstruction, EngineError> {
    let (fit, field, dropped, harmonics) = prepare(table, options, window)?;
    let period = table.period_s();
    let (x0, x1) = (field.x_first, field.x_last);
    let l = options.block_length_cm;
    let up_block = field.block(x1 - 2.0 * l, x1 - l);
    let down_block = field.block(x1 - l, x1);
    let seg_block = field.block(x0, x1);

    let mean_area = fit.coeffs[0].iter().sum::<f64>() / fit.coeffs[0].len() as f64;
    let sqrt_s = mean_area.sqrt();
    let (lo, hi) = search_range(table, options)?;

    // Scan on a grid good enough to classify alphas, then polish the
    // optimum on one accurate where it matters (around the feasible piece).
    let intervals = options.curve_points - 1;
    let (qmin, qmax) = (options.mean_flow_min_cm3_s, options.mean_flow_max_cm3_s);
    let coarse = choose_grid(
        period,
        intervals,
        &[&up_block, &down_block],
        &[lo, (lo * hi).sqrt(), hi],
        SCAN_RTOL,
    );
    let (up_c, down_c) = (up_block.sample(&coarse), down_block.sample(&coarse));
    let mut coarse_pair = Pair::new(&up_c, &down_c);
    let found = search(
        &mut coarse_pair,
        lo,
        hi,
        options.scan_points_per_decade,
        qmin,
        qmax,
    );
    let probe: Vec<f64> = match &found.optimum {
        Some((i, e)) => vec![
            found.pieces[*i].alpha_low,
            e.alpha,
            found.pieces[*i].alpha_high,
        ],
        None => vec![(lo * hi).sqrt()],
    };
    let grid = choose_grid(
        period,
        intervals,
        &[&up_block, &down_block, &seg_block],
        &probe,
        MONODROMY_RTOL,
    );
    let up = up_block.sample(&grid);
    let down = down_block.sample(&grid);
    let seg = seg_block.sample(&grid);
    let mut pair = Pair::new(&up, &down);
    pair.evaluations = coarse_pair.evaluations;
    let polished = polish(&mut pair, &found, qmin, qmax);

    let fit_rel = fit.residual_rms_cm2 / fit.pulsatile_rms_cm2.max(f64::MIN_POSITIVE);
    let womersley = womersley(&field, &table.positions_cm, options);
    let warnings = fit_warnings(fit_rel, harmonics.count, &dropped, window);
    let diagnostics =
        Diagnostics::before_search(fit.residual_rms_cm2, fit_rel, grid.steps, &harmonics);
    let result = Reconstruction {
        period_s: period,
        segment_length_cm: x1 - x0,
        feasible_set: found.pieces.clone(),
        alpha_search_range: [lo, hi],
        scan: found.scan.clone(),
        ..Reconstruction::unanswered(table, options, womersley, diagnostics.clone())
    };
    let mut draft = Draft {
        result,
        diagnostics,
        warnings,
    };

    let Some((piece, opt)) = polished else {
        let (status, reason) = no_optimum(&found.scan, [lo, hi], options);
        return Ok(draft.stop(status, reason, pair.evaluations));
    };

    let alpha = opt.alpha;
    let result = &mut draft.result;
    if let Some((i, _)) = found.optimum {
        result.feasible_set[i] = piece.clone();
    }
    result.alpha_opt = Some(alpha);
    result.alpha_min = piece.low_bound.is_qbar_root().then_some(piece.alpha_low);
    result.alpha_max = piece.high_bound.is_qbar_root().then_some(piece.alpha_high);
    let i_opt = opt.consistency.unwrap_or(f64::NAN);
    result.mse = Some((i_opt / period).sqrt());
    result.wave_speed_cm_s = Some((alpha / sqrt_s).sqrt());

    draft.how_determined(&mut pair, alpha, i_opt, &piece);
    draft.result.consistency_profile = Some(profile(&mut pair, piece.alpha_low, piece.alpha_high));
    let diagnostics = &mut draft.diagnostics;
    diagnostics.upstream_block = Some(block_diagnostics(&up_block, &up, &opt.upstream, alpha));
    diagnostics.downstream_block = Some(block_diagnostics(
        &down_block,
        &down,
        &opt.downstream,
        alpha,
    ));
    if let Some(c) = draft.result.wave_speed_cm_s
        && !(PLAUSIBLE_WAVE_SPEED_CM_S[0]..=PLAUSIBLE_WAVE_SPEED_CM_S[1]).contains(&c)
    {
        draft.warnings.push(format!(
            "alpha_opt implies a pulse-wave velocity of {:.2} m/s, outside the 2-20 m/s of a human aorta",
            c / 100.0
        ));
    }

    draft.diagnostics.evaluations = pair.evaluations;
    Ok(whole_segment(draft, &seg, alpha, &field, table, options))
}

/// The whole segment at alpha_opt: its periodic solution (or why there is
/// none), the mean flow, the curves and whether alpha is identified.
fn whole_segment(
    mut draft: Draft,
    seg: &Sampled,
    alpha: f64,
    field: &AreaField,
    table: &AreaTable,
    options: &AnalysisOptions,
) -> Reconstruction {
    // The whole segment at alpha_opt.
    let mut work = Vec::new();
    let seg_solve = solve_block(seg, alpha, &mut work);
    let sol = match seg_solve.solution {
        Ok(p) => p,
        Err(why) => {
            let reason = format!(
                "at alpha_opt the whole segment has no admissible periodic solution: {}",
                why.describe()
            );
            let evaluations = draft.diagnostics.evaluations;
            return draft.stop(Status::SegmentInadmissible, reason, evaluations);
        }
    };
    let Draft {
        result,
        diagnostics,
        warnings,
    } = &mut draft;
    result.mean_flow = Some(sol.mean);
    // The feasible set holds the distal blocks' mean flow within the bounds;
    // the whole segment's may still fall outside when the areas are noisy.
    if !(options.mean_flow_min_cm3_s..=options.mean_flow_max_cm3_s).contains(&sol.mean) {
        warnings.push(format!(
            "the whole segment's mean flow at alpha_opt ({:.1} cm³/s) lies outside the bounds [{}, {}] cm³/s that the distal blocks meet: the segment and its blocks disagree (area noise); do not read it as a measured mean flow",
            sol.mean, options.mean_flow_min_cm3_s, options.mean_flow_max_cm3_s
        ));
    }
    result.kotin = Some(kotin(seg, alpha));
    let outputs = outputs(field, seg, &sol, alpha, table, options);
    diagnostics.max_velocity_ratio = Some(outputs.max_velocity_ratio);
    diagnostics.floquet_multiplier = Some(outputs.floquet);
    warnings.extend(solution_warnings(
        outputs.max_velocity_ratio,
        outputs.curves.sensitivity_s.is_some(),
        result.kotin != Some(false),
    ));
    // The same wave speeds the robust method searches.
    let plausible = result
        .wave_speed_cm_s
        .is_some_and(|c| (options.wave_speed_min_cm_s..=options.wave_speed_max_cm_s).contains(&c));
    diagnostics.identified = diagnostics.optimum_on_edge.is_none()
        && outputs.max_velocity_ratio <= 0.5
        && diagnostics.fit_residual_relative <= 0.05
        && plausible
        && diagnostics.alpha_relative_width.is_some_and(|w| w <= 0.1);
    if diagnostics.identified {
        result.curves = Some(outputs.curves);
        result.reynolds = Some(outputs.reynolds);
    } else {
        warnings.push(
            "alpha is not identified by the data (see diagnostics): treat alpha_opt and the mean flow as bounded by the priors, not measured"
                .to_owned(),
        );
        // A flow on a spurious branch or at a bound's alpha is a diagnosis
        // of failure, not a number to plot.
        result.curves_withheld = Some(
            "alpha is not identified by the data (an optimum on an edge of the feasible set, a near-sonic or implausible solution, a poor fit or a flat consistency functional): the flow curves of the paper's method are not measurements".to_owned(),
        );
    }
    let evaluations = diagnostics.evaluations;
    draft.finish(evaluations)
}

/// The coarsest grid (a multiple of the output intervals) on which the
/// monodromy of every block agrees with the one on twice as many steps.
fn choose_grid(
    period: f64,
    intervals: usize,
    blocks: &[&Block],
    alphas: &[f64],
    rtol: f64,
) -> TimeGrid {
    let mut per = 2usize;
    while intervals * per < 256 {
        per *= 2;
    }
    let mut work = Vec::new();
    let monodromies = |grid: &TimeGrid, work: &mut Vec<[f64; 4]>| {
        let mut out = Vec::new();
        for b in blocks {
            let s = b.sample(grid);
            for &a in alphas {
                if s.points.is_empty() {
                    out.push(None);
                    continue;
                }
                fundamental(&s, a, work);
                out.push(work.last().copied());
            }
        }
        out
    };
    let mut grid = TimeGrid::new(period, intervals * per);
    let mut current = monodromies(&grid, &mut work);
    while grid.steps * 2 <= MAX_STEPS {
        let finer = TimeGrid::new(period, grid.steps * 2);
        let next = monodromies(&finer, &mut work);
        let worst = current
            .iter()
            .zip(&next)
            .filter_map(|(a, b)| {
                let (a, b) = (a.as_ref()?, b.as_ref()?);
                let scale = b.iter().fold(0.0f64, |m, v| m.max(v.abs()));
                let diff = a
                    .iter()
                    .zip(b)
                    .fold(0.0f64, |m, (x, y)| m.max((x - y).abs()));
                (scale.is_finite() && diff.is_finite()).then(|| diff / scale.max(f64::MIN_POSITIVE))
            })
            .fold(0.0f64, f64::max);
        if worst < rtol {
            break;
        }
        grid = finer;
        current = next;
    }
    grid
}

fn kotin(s: &Sampled, alpha: f64) -> bool {
    s.points.iter().all(|p| -p.a * (p.c0 + alpha * p.c1) > 0.0)
}

fn block_diagnostics(
    block: &Block,
    s: &Sampled,
    solve: &BlockSolve,
    alpha: f64,
) -> BlockDiagnostics {
    let sol = solve.solution.as_ref().ok();
    BlockDiagnostics {
        x_start_cm: block.x0,
        x_end_cm: block.x1,
        discriminant: solve.discriminant.is_finite().then_some(solve.discriminant),
        continuous_solutions: solve.continuous_solutions,
        mean_flow_cm3_s: sol.map(|p| p.mean),
        max_velocity_ratio: sol.map(|p| p.max_velocity_ratio),
        floquet_multiplier: sol.map(|p| p.floquet_multiplier),
        kotin: Some(kotin(s, alpha)),
        inadmissible: solve.solution.as_ref().err().copied(),
    }
}

struct Outputs {
    curves: Curves,
    reynolds: Reynolds,
    max_velocity_ratio: f64,
    floquet: f64,
}

fn outputs(
    field: &AreaField,
    seg: &Sampled,
    sol: &Periodic,
    alpha: f64,
    table: &AreaTable,
    options: &AnalysisOptions,
) -> Outputs {
    let grid = seg.grid;
    let intervals = options.curve_points - 1;
    let stride = grid.steps / intervals;
    let idx: Vec<usize> = (0..=intervals).map(|k| k * stride).collect();
    let t_s: Vec<f64> = idx.iter().map(|&n| n as f64 * grid.h).collect();
    let inlet: Vec<f64> = idx.iter().map(|&n| sol.q[n]).collect();

    // Basis derivatives at the output times, for S and Phi anywhere in x.
    let m = field.basis.len();
    let mut scratch_v = vec![vec![0.0; m]; t_s.len()];
    let mut scratch_d1 = vec![vec![0.0; m]; t_s.len()];
    let mut d2 = vec![0.0; m];
    for (k, &t) in t_s.iter().enumerate() {
        field
            .basis
            .eval(t, &mut scratch_v[k], &mut scratch_d1[k], &mut d2);
    }
    let flow_at = |x: f64| -> Vec<f64> {
        let phi = field.phi_coeffs(x);
        inlet
            .iter()
            .zip(&scratch_d1)
            .map(|(q, d1)| q - dot(&phi, d1))
            .collect()
    };
    let area_at = |x: f64| -> Vec<f64> {
        let c = field.coeffs_at(x);
        scratch_v.iter().map(|v| dot(&c, v)).collect()
    };
    let length = field.x_last - field.x_first;
    let local_flows = options
        .report_fractions
        .iter()
        .map(|&f| {
            let x = field.x_first + f * length;
            LocalFlow {
                position_cm: x,
                fraction: f,
                flow_cm3_s: flow_at(x),
            }
        })
        .collect();

    let positions = table.positions_cm.clone();
    let columns_q: Vec<Vec<f64>> = positions.iter().map(|&x| flow_at(x)).collect();
    let columns_s: Vec<Vec<f64>> = positions.iter().map(|&x| area_at(x)).collect();
    let nt = t_s.len();
    let transpose = |cols: &[Vec<f64>]| -> Vec<Vec<f64>> {
        (0..nt)
            .map(|k| cols.iter().map(|c| c[k]).collect())
            .collect()
    };

    // Reynolds from v = q/S and r = sqrt(S/pi); averages skip the repeated t = T.
    let (rho, eta) = (options.blood_density_g_cm3, options.blood_viscosity_poise);
    let sqrt_alpha = alpha.sqrt();
    let mut re_mean = Vec::with_capacity(positions.len());
    let mut re_peak = Vec::with_capacity(positions.len());
    let mut max_ratio = 0.0f64;
    for (q, s) in columns_q.iter().zip(&columns_s) {
        let re: Vec<f64> = q
            .iter()
            .zip(s)
            .map(|(q, s)| 2.0 * rho * q / (eta * (std::f64::consts::PI * s).sqrt()))
            .collect();
        re_mean.push(re[..nt - 1].iter().sum::<f64>() / (nt - 1) as f64);
        re_peak.push(re.iter().fold(0.0f64, |a, v| a.max(v.abs())));
        for (q, s) in q.iter().zip(s) {
            max_ratio = max_ratio.max(q.abs() / (sqrt_alpha * s.sqrt() * s.sqrt().sqrt()));
        }
    }

    let (sensitivity, floquet) = sensitivity(seg, sol);
    let sensitivity_s = sensitivity.map(|p| idx.iter().map(|&n| p[n / 2]).collect());
    let at = |f: &dyn Fn(&super::field::Coeffs) -> f64| -> Vec<f64> {
        idx.iter().map(|&n| f(&seg.points[2 * n])).collect()
    };
    let curves = Curves {
        riccati_a: at(&|p| p.a),
        riccati_b: at(&|p| p.b),
        riccati_c: at(&|p| p.c0 + alpha * p.c1),
        t_s,
        inlet_flow_cm3_s: inlet,
        local_flows,
        sensitivity_s,
        flow_field_cm3_s: transpose(&columns_q),
        positions_cm: positions.clone(),
    };
    Outputs {
        curves,
        reynolds: Reynolds {
            position_cm: positions,
            mean: re_mean,
            peak: re_peak,
        },
        max_velocity_ratio: max_ratio,
        floquet,
    }
}

/// The periodic solution of P' = (2 A Q + B) P + C1 on every second node
/// (RK4 with step 2h over the nodes where Q is known), and the Floquet
/// multiplier exp(∫ (2AQ + B) dt). P is None when the multiplier is 1.
fn sensitivity(seg: &Sampled, sol: &Periodic) -> (Option<Vec<f64>>, f64) {
    let steps = seg.grid.steps;
    let h2 = 2.0 * seg.grid.h;
    let coef = |n: usize| {
        let p = &seg.points[2 * n];
        (2.0 * p.a * sol.q[n] + p.b, p.c1)
    };
    // Homogeneous (P(0) = 1) and particular (P(0) = 0) solutions together.
    let (mut ph, mut pr) = (1.0, 0.0);
    let mut hom = Vec::with_capacity(steps / 2 + 1);
    let mut par = Vec::with_capacity(steps / 2 + 1);
    hom.push(ph);
    par.push(pr);
    for j in 0..steps / 2 {
        let (a1, c1) = coef(2 * j);
        let (a2, c2) = coef(2 * j + 1);
        let (a3, c3) = coef(2 * j + 2);
        let rk = |p: f64, inh: f64| {
            let k1 = a1 * p + inh * c1;
            let k2 = a2 * (p + 0.5 * h2 * k1) + inh * c2;
            let k3 = a2 * (p + 0.5 * h2 * k2) + inh * c2;
            let k4 = a3 * (p + h2 * k3) + inh * c3;
            p + h2 / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
        };
        ph = rk(ph, 0.0);
        pr = rk(pr, 1.0);
        hom.push(ph);
        par.push(pr);
    }
    let floquet = ph;
    if (1.0 - floquet).abs() < 1e-6 || !floquet.is_finite() {
        return (None, floquet);
    }
    let p0 = pr / (1.0 - floquet);
    (
        Some(par.iter().zip(&hom).map(|(r, h)| r + p0 * h).collect()),
        floquet,
    )
}

fn womersley(field: &AreaField, positions: &[f64], options: &AnalysisOptions) -> Womersley {
    let omega = field.basis.omega;
    let k = (omega * options.blood_density_g_cm3 / options.blood_viscosity_poise).sqrt();
    Womersley {
        position_cm: positions.to_vec(),
        value: positions
            .iter()
            .map(|&x| {
                let mean_s = field.coeffs_at(x)[0];
                2.0 * (mean_s.max(0.0) / std::f64::consts::PI).sqrt() * k
            })
            .collect(),
    }
}

/// I and qbar on 41 log-spaced alphas across [lo, hi], for the I(alpha) plot.
fn profile(pair: &mut Pair, lo: f64, hi: f64) -> ConsistencyProfile {
    const N: usize = 41;
    let (llo, lhi) = (lo.ln(), hi.ln());
    let alpha: Vec<f64> = (0..N)
        .map(|k| (llo + (lhi - llo) * k as f64 / (N - 1) as f64).exp())
        .collect();
    let evals: Vec<_> = alpha.iter().map(|&a| pair.eval(a)).collect();
    ConsistencyProfile {
        consistency: evals.iter().map(|e| e.consistency).collect(),
        block_mean_flow_cm3_s: evals.iter().map(|e| e.block_mean_flow).collect(),
        alpha,
    }
}
