//! The wave speed and its interval from the likelihood of η = 1/c², with
//! the optional log-normal prior and the model-error term.

use nalgebra::Complex;

use super::super::options::{AnalysisOptions, WaveSpeedPrior};
use super::alias::{self, Aliases};
use super::model::{Harmonics, WaveModel};
use super::nonlinear;
use super::wave::{self, Likelihood, Residual};

type C64 = Complex<f64>;

/// A Birge ratio above which the disagreement between harmonics is reported.
const BIRGE_WARNING: f64 = 3.0;
/// Passes of "fit, remove the implied second-order field, refit".
const NONLINEAR_PASSES: usize = 4;
/// Passes of "fit, select the aliases the data demand, refit".
const ALIAS_PASSES: usize = 3;
/// Fixed-point iterations for the two-wave amplitudes at one η.
const NONLINEAR_INNER: usize = 3;
/// A second-order part above this fraction of the signal means the
/// expansion does not hold; it is then not used.
const NONLINEAR_MAX_FRACTION: f64 = 0.5;

/// The second-order field of the fitted waves: `folded` is what it adds to
/// the measured harmonics (aliases included, seen through the window);
/// `coefs` at `eta`, the tube's own waves (the window undone), generate it.
#[derive(Debug, Clone)]
pub struct Correction {
    pub eta: f64,
    pub coefs: Vec<[C64; 2]>,
    pub folded: Vec<Vec<C64>>,
    pub mean_area: f64,
}

fn subtract(a: &[Vec<C64>], b: &[Vec<C64>]) -> Vec<Vec<C64>> {
    a.iter()
        .zip(b)
        .map(|(x, y)| x.iter().zip(y).map(|(p, q)| p - q).collect())
        .collect()
}

/// The two-wave amplitudes at η that, with their own second-order field,
/// explain the data, by fixed-point iteration.
pub(crate) fn correction_at(res: &mut Residual, eta: f64, mean_area: f64) -> Option<Correction> {
    let h = res.h;
    let k = h.count();
    // Products reach twice the highest harmonic modelled; sampling folds
    // those above K into the bins.
    let m_max = 2 * res.harmonics();
    let mut folded: Vec<Vec<C64>> = vec![vec![C64::new(0.0, 0.0); h.x.len()]; k];
    let mut coefs = Vec::new();
    for _ in 0..NONLINEAR_INNER {
        // The tube's own waves are the measured ones over the window's gain;
        // their products are seen through the window in turn.
        coefs = res.coefficients(eta, &subtract(&h.sk, &folded));
        for (i, c) in coefs.iter_mut().enumerate() {
            let g = h.gain(i + 1);
            c[0] /= g;
            c[1] /= g;
        }
        let mut nl = nonlinear::second_order(&res.model, eta, mean_area, &h.x, &coefs, m_max)?;
        for (i, row) in nl.iter_mut().enumerate() {
            let g = h.gain(i + 1);
            row.iter_mut().for_each(|z| *z *= g);
        }
        folded = nonlinear::fold(h.phases, k, &nl);
    }
    let size: f64 = folded.iter().flatten().map(|z| z.norm_sqr()).sum();
    (size.is_finite() && size <= NONLINEAR_MAX_FRACTION.powi(2) * h.power()).then_some(Correction {
        eta,
        coefs,
        folded,
        mean_area,
    })
}

/// Grid points on each side of η = 0.
const GRID_HALF_POINTS: usize = 120;
/// z of the 95th percentile: a 90 % interval is ±Z90 standard deviations.
pub const Z90: f64 = 1.644_853_626_951_472_2;
/// z of the 99.5th percentile (a 99 % interval).
pub const Z99: f64 = 2.575_829_303_548_900_4;
/// The widest 99 % interval (c_high / c_low, model error included) that
/// still counts as identifying c: an estimate inside an interval this wide
/// that holds the truth is within about 20 % of it (with the 90 % interval
/// at 1.6, 10 cm tubes gave identified answers 23-31 % off).
pub const IDENTIFIED_MAX_RATIO: f64 = 1.45;

/// Where the band's draws of η come from: a split normal matching the
/// reported 90 % interval, held inside the grid; when the interval is open,
/// the likelihood itself on the grid (as a posterior with a flat prior in
/// η, the model error applied on top), since a normal would invent a shape.
#[derive(Debug, Clone)]
pub struct EtaDraw {
    pub center: f64,
    pub sd_low: f64,
    pub sd_high: f64,
    pub floor: f64,
    pub top: f64,
    /// (η, cumulative probability) for the open case.
    pub tabulated: Option<Vec<(f64, f64)>>,
    pub model_error: f64,
}

impl EtaDraw {
    /// η from two independent standard normal numbers and a uniform one.
    pub fn sample(&self, z: f64, z_model: f64, u: f64) -> f64 {
        let eta = match &self.tabulated {
            Some(cdf) => {
                let i = cdf.partition_point(|&(_, p)| p < u).clamp(1, cdf.len() - 1);
                let ((e0, p0), (e1, p1)) = (cdf[i - 1], cdf[i]);
                let f = if p1 > p0 { (u - p0) / (p1 - p0) } else { 0.5 };
                (e0 + f * (e1 - e0)) * (1.0 + 2.0 * self.model_error * z_model)
            }
            None if z < 0.0 => self.center + z * self.sd_low,
            None => self.center + z * self.sd_high,
        };
        eta.clamp(self.floor, self.top)
    }
}

/// The likelihood on its grid within [floor, top] as a cumulative
/// distribution (trapezoids); None when it has no mass there.
fn tabulate(lik: &Likelihood, floor: f64, top: f64) -> Option<Vec<(f64, f64)>> {
    let pts: Vec<(f64, f64)> = lik
        .grid
        .iter()
        .zip(&lik.r_grid)
        .filter(|(e, _)| **e >= floor && **e <= top)
        .map(|(&e, &r)| (e, (-0.5 * lik.delta_chi2(r)).exp()))
        .collect();
    if pts.len() < 2 {
        return None;
    }
    let mut cdf = vec![(pts[0].0, 0.0)];
    for w in pts.windows(2) {
        let last = cdf.last().map_or(0.0, |c| c.1);
        cdf.push((w[1].0, last + 0.5 * (w[0].1 + w[1].1) * (w[1].0 - w[0].0)));
    }
    let total = cdf.last()?.1;
    (total > 0.0 && total.is_finite())
        .then(|| cdf.into_iter().map(|(e, c)| (e, c / total)).collect())
}

#[derive(Debug, Clone)]
pub struct SpeedEstimate {
    /// The η the flow is computed at (None: no pulsatile signal).
    pub eta: Option<f64>,
    pub draw: Option<EtaDraw>,
    pub c_cm_s: Option<f64>,
    pub ci90_cm_s: [Option<f64>; 2],
    pub profile_ci90_cm_s: [Option<f64>; 2],
    pub mle_cm_s: Option<f64>,
    pub posterior: bool,
    pub grid_cm_s: [f64; 2],
    pub noise_cm2: f64,
    pub identified: bool,
    pub warnings: Vec<String>,
    /// The second-order field removed from the data before the final fit.
    pub correction: Option<Correction>,
    /// Birge ratio of the harmonics' estimates of η (1: consistent).
    pub birge_ratio: f64,
    /// Integrated correlation time of the residual along the segment,
    /// samples (1: white).
    pub correlation_samples: f64,
    /// The aliased harmonics the data demanded, per bin.
    pub aliases: Aliases,
}

impl SpeedEstimate {
    /// Nothing estimated yet over the grid [c_min, c_max] of `bins` bins.
    fn unsearched(grid_cm_s: [f64; 2], bins: usize) -> Self {
        Self {
            eta: None,
            draw: None,
            c_cm_s: None,
            ci90_cm_s: [None, None],
            profile_ci90_cm_s: [None, None],
            mle_cm_s: None,
            posterior: false,
            grid_cm_s,
            noise_cm2: 0.0,
            identified: false,
            warnings: Vec::new(),
            correction: None,
            birge_ratio: 1.0,
            correlation_samples: 1.0,
            aliases: vec![Vec::new(); bins],
        }
    }

    /// An estimate made on the lower bins of `h`, extended to all of them for
    /// the flow: no aliases in the others, and the second-order field of
    /// every bin's waves at the estimate's η.
    pub(crate) fn extend_to(&mut self, h: &Harmonics, model: WaveModel, mean_area: f64) {
        self.aliases.resize(h.count(), Vec::new());
        self.correction = match (&self.correction, self.eta) {
            (Some(_), Some(eta)) => {
                let mut res = Residual::new(h, model);
                res.aliases = self.aliases.clone();
                correction_at(&mut res, eta, mean_area)
            }
            _ => None,
        };
    }
}

/// Half-widths below and above `center` of a 90 % interval, widened in
/// quadrature by a relative model error on c (2 m on η = 1/c²).
fn widen(center: f64, half: Option<f64>, model_error: f64) -> Option<f64> {
    half.map(|h| h.hypot(Z90 * 2.0 * model_error * center.abs()))
}

/// [c_low, c_high] from an η interval; an end is None when open.
fn c_interval(center: f64, low: Option<f64>, high: Option<f64>) -> [Option<f64>; 2] {
    let c = |e: f64| (e > 0.0).then(|| 1.0 / e.sqrt());
    [
        high.and_then(|h| c(center + h)),
        low.and_then(|l| c(center - l)),
    ]
}

/// The posterior of η under a log-normal prior on c (log-normal in η too:
/// ln η = -2 ln c), on nodes that resolve both the prior and the
/// likelihood; returns its 5 %, 50 % and 95 % quantiles in η.
fn posterior(
    res: &mut Residual,
    lik: &Likelihood,
    prior: &WaveSpeedPrior,
    floor: f64,
    top: f64,
) -> Option<[f64; 3]> {
    let (u0, su) = (-2.0 * prior.median_cm_s.ln(), 2.0 * prior.sigma_log);
    let n = 240;
    let mut nodes: Vec<f64> = (0..=n)
        .map(|i| (u0 + su * (12.0 * i as f64 / n as f64 - 6.0)).exp())
        .collect();
    let (lo, hi) = (
        lik.eta_lo
            .map_or(floor, |l| lik.eta_hat - 6.0 * (lik.eta_hat - l)),
        lik.eta_hi
            .map_or(top, |h| lik.eta_hat + 6.0 * (h - lik.eta_hat)),
    );
    nodes.extend((0..=n).map(|i| lo + (hi - lo) * i as f64 / n as f64));
    nodes.extend(lik.grid.iter().copied());
    nodes.extend([floor, top]);
    nodes.retain(|&e| e >= floor && e <= top);
    nodes.sort_by(f64::total_cmp);
    nodes.dedup_by(|a, b| (*a - *b).abs() <= 1e-14 * b.abs());
    if nodes.len() < 2 {
        return None;
    }
    let log_w: Vec<f64> = nodes
        .iter()
        .map(|&e| {
            let z = (e.ln() - u0) / su;
            -0.5 * lik.delta_chi2(res.eval(e)) - e.ln() - 0.5 * z * z
        })
        .collect();
    let top_w = log_w.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    if !top_w.is_finite() {
        return None;
    }
    let w: Vec<f64> = log_w.iter().map(|v| (v - top_w).exp()).collect();
    let mut cdf = vec![0.0; nodes.len()];
    for i in 1..nodes.len() {
        cdf[i] = cdf[i - 1] + 0.5 * (w[i] + w[i - 1]) * (nodes[i] - nodes[i - 1]);
    }
    let total = *cdf.last()?;
    if total.is_nan() || total <= 0.0 {
        return None;
    }
    let quantile = |p: f64| {
        let target = p * total;
        let i = cdf
            .partition_point(|&v| v < target)
            .clamp(1, nodes.len() - 1);
        let (c0, c1) = (cdf[i - 1], cdf[i]);
        let f = if c1 > c0 {
            (target - c0) / (c1 - c0)
        } else {
            0.5
        };
        nodes[i - 1] + f * (nodes[i] - nodes[i - 1])
    };
    Some([quantile(0.05), quantile(0.5), quantile(0.95)])
}

pub(crate) fn fmt_interval(ci: [Option<f64>; 2]) -> String {
    let end =
        |v: Option<f64>, open: &str| v.map_or(open.to_owned(), |c| format!("{:.2}", c / 100.0));
    format!("[{}, {}] m/s", end(ci[0], "?"), end(ci[1], "∞"))
}

/// The likelihood of refitted data whose minimum moved to about `eta`:
/// its interval lies near the previous one, so the grid points around it
/// are searched, the whole grid if the interval runs out of them.
fn near(
    res: &mut Residual,
    previous: &Likelihood,
    grid: &[f64],
    eta: f64,
    floor: f64,
    top: f64,
) -> Likelihood {
    let (w_lo, w_hi) = (
        previous.eta_hat - previous.eta_lo.unwrap_or(floor),
        previous.eta_hi.unwrap_or(top) - previous.eta_hat,
    );
    let shift = (eta - previous.eta_hat).abs();
    let (lo, hi) = (eta - 4.0 * w_lo - shift, eta + 4.0 * w_hi + shift);
    let first = grid.partition_point(|&g| g < lo).saturating_sub(1);
    let last = (grid.partition_point(|&g| g <= hi) + 1).min(grid.len());
    match grid.get(first..last).filter(|l| l.len() >= 3) {
        Some(local) => {
            let local_lik = wave::likelihood(res, local.to_vec());
            let runs_out = (local_lik.eta_lo.is_none() && first > 0)
                || (local_lik.eta_hi.is_none() && last < grid.len());
            if runs_out {
                wave::likelihood(res, grid.to_vec())
            } else {
                local_lik
            }
        }
        None => wave::likelihood(res, grid.to_vec()),
    }
}

/// Other minima of the linear likelihood tried beside the deepest.
const MORE_STARTS: usize = 2;

/// Where the steepening is removed from: the linear likelihood's minimum
/// while the data bound c from above (fast waves are nearly linear, and
/// η <= 0 has no waves to expand about), and its next deepest local minima
/// inside the grid.
fn corrected_starts(lik: &Likelihood, floor: f64) -> Vec<f64> {
    let mut starts = Vec::new();
    if lik.eta_lo.is_some_and(|l| l > 0.0) && lik.eta_hat > floor {
        starts.push(lik.eta_hat);
    }
    let (g, r) = (&lik.grid, &lik.r_grid);
    let mut others: Vec<(f64, f64)> = (1..g.len().saturating_sub(1))
        .filter(|&i| i != lik.i_min && g[i] > floor.max(0.0) && r[i] < r[i - 1] && r[i] <= r[i + 1])
        .map(|i| (r[i], g[i]))
        .collect();
    others.sort_by(|a, b| a.0.total_cmp(&b.0));
    starts.extend(others.into_iter().take(MORE_STARTS).map(|(_, eta)| eta));
    starts
}

/// Fits, removes the second-order field the fitted waves imply, refits,
/// from `start`; the η reached and the last correction (None when the
/// expansion does not hold there). Leaves the corrected data in `res`.
fn remove_steepening(
    res: &mut Residual,
    start: f64,
    mean_area: f64,
    floor: f64,
    top: f64,
) -> Option<(f64, Correction)> {
    let mut eta = start;
    let mut kept = None;
    for _ in 0..NONLINEAR_PASSES {
        let Some(corr) = correction_at(res, eta, mean_area) else {
            break;
        };
        res.set_data(subtract(&res.h.sk, &corr.folded));
        kept = Some(corr);
        let (lo, hi) = ((0.6 * eta).max(floor), (1.6 * eta).min(top));
        let previous = eta;
        eta = super::super::optimize::minimize(|e| res.eval(e), lo, hi, 1e-6 * eta).0;
        if (eta / previous - 1.0).abs() < 1e-3 {
            break;
        }
    }
    kept.map(|c| (eta, c))
}

/// Aliased harmonics where the data show them and their shape tells them
/// apart, at the wave speed the data give with them (an alias's shape
/// depends on it), set in `res` to be fitted beside the bins' own waves
/// from here on; the likelihood with them. Intermediate passes only move
/// η̂; the grid is redone once.
fn with_aliases(
    res: &mut Residual,
    lik: Likelihood,
    grid: &[f64],
    floor: f64,
    top: f64,
) -> Likelihood {
    let h = res.h;
    let mut eta = lik.eta_hat;
    for _ in 0..ALIAS_PASSES {
        if eta <= floor.max(0.0) {
            break;
        }
        // Told apart even at the fast end of the interval: a slower c makes
        // the shapes differ more, and must not admit the aliases that would
        // pull it slower still.
        let widen = wave::birge_ratio(res, &lik).sqrt();
        let fast = lik.eta_lo.map_or(floor, |l| {
            (lik.eta_hat - widen * (lik.eta_hat - l)).max(floor)
        });
        let aliases = alias::select(h, &res.model, eta, fast, res.data());
        if aliases == res.aliases {
            break;
        }
        res.aliases = aliases;
        let (lo, hi) = ((0.6 * eta).max(floor), (1.6 * eta).min(top));
        eta = super::super::optimize::minimize(|e| res.eval(e), lo, hi, 1e-6 * eta).0;
    }
    if res.aliases.iter().any(|a| !a.is_empty()) {
        near(res, &lik, grid, eta, floor, top)
    } else {
        lik
    }
}

/// How the likelihood was widened for the area errors: the Birge ratio,
/// the positions sharing an error, and the noise per position.
struct Widening {
    birge: f64,
    tau: f64,
    sigma: f64,
}

/// Widens `lik` for what white noise does not explain. A table that
/// states its errors' covariance has it carried into the likelihood (see
/// [`wave::error_scale`]), the harmonics' remaining disagreement on top.
/// Otherwise the Birge ratio and the residual's own correlation time
/// both measure how far the white χ² overcounts (harmonics whose errors
/// are correlated also disagree by that much), and the larger is taken.
fn widen_for_errors(res: &mut Residual, lik: &mut Likelihood, model_error: f64) -> Widening {
    let errors = &res.h.errors;
    if !errors.is_white()
        && let Some(e) = wave::error_scale(res, lik, errors, model_error)
    {
        lik.scale = e.scale * e.widen;
        wave::find_edges(res, lik);
        return Widening {
            birge: e.birge,
            tau: e.tau,
            sigma: e.sigma,
        };
    }
    let phi = wave::birge_ratio(res, lik);
    let tau = wave::correlation_time(res, lik);
    if phi.max(tau) > 1.0 {
        lik.scale = phi.max(tau);
        wave::find_edges(res, lik);
    }
    Widening {
        birge: phi,
        tau,
        sigma: lik.sigma,
    }
}

/// The widened likelihood over the whole grid where its interval runs
/// off the piece of it searched so far: a refit searches only around the
/// white interval (see [`near`]), which the errors' widening can leave.
fn whole_grid_if_open(res: &mut Residual, lik: &mut Likelihood, grid: &[f64]) {
    let open = lik.eta_lo.is_none() || lik.eta_hi.is_none();
    if !open || lik.grid.len() >= grid.len() {
        return;
    }
    lik.r_grid = grid.iter().map(|&e| res.eval(e)).collect();
    lik.grid = grid.to_vec();
    // Walk out from the grid point nearest the estimate, not from another basin.
    lik.i_min = lik
        .grid
        .iter()
        .enumerate()
        .min_by(|a, b| {
            (a.1 - lik.eta_hat)
                .abs()
                .total_cmp(&(b.1 - lik.eta_hat).abs())
        })
        .map_or(0, |(i, _)| i);
    wave::find_edges(res, lik);
}

/// What the reader must be told about the wave speed's estimate.
fn warnings(
    phi: f64,
    fast_edge: bool,
    slow_edge: bool,
    identified: bool,
    data_ci: [Option<f64>; 2],
    [c_min, c_max]: [f64; 2],
) -> Vec<String> {
    let mut out = Vec::new();
    if phi > BIRGE_WARNING {
        out.push(format!(
            "the harmonics disagree about the wave speed {:.1} times more than the noise allows (strong nonlinearity, or harmonics above N/2 aliased into the data): the interval is widened by that factor's square root",
            phi
        ));
    }
    if fast_edge {
        out.push(format!(
            "the likelihood of the wave speed peaks at or beyond the fast end of its grid ({:.0} m/s): the areas show no wave curvature along the segment",
            c_max / 100.0
        ));
    }
    if slow_edge {
        out.push(format!(
            "the wave speed sits at the slow end of its grid ({:.2} m/s)",
            c_min / 100.0
        ));
    }
    if data_ci[1].is_none() {
        out.push(
            "the data's 90 % interval for the wave speed is open above: they do not exclude arbitrarily fast waves"
                .to_owned(),
        );
    }
    if data_ci[0].is_none() {
        out.push(format!(
            "the data's 90 % interval for the wave speed is open below (it reaches the grid's slow end, {:.2} m/s)",
            c_min / 100.0
        ));
    }
    if !identified {
        out.push(format!(
            "the data do not identify the wave speed (90 % interval {}): treat c, alpha and the flow as set by the priors and the grid, not measured",
            fmt_interval(data_ci)
        ));
    }
    out
}

/// Whether a closed interval is at most [`IDENTIFIED_MAX_RATIO`] wide.
fn narrow(ci: [Option<f64>; 2]) -> bool {
    match ci {
        [Some(lo), Some(hi)] => hi / lo <= IDENTIFIED_MAX_RATIO,
        _ => false,
    }
}

/// Removes the steepening the fitted waves imply and refits. Intermediate
/// passes only move η̂ (a local minimisation); the grid and the interval
/// are redone once, on the finally corrected data.
/// The linear model's misfit can make a wrong minimum its deepest (a
/// 40 cm tube at low noise: c 43 m/s against 5), so the steepening is
/// removed from its deepest few, and the one the corrected model fits
/// best is kept: `res` is left on its corrected data.
fn best_correction(
    res: &mut Residual,
    lik: Likelihood,
    grid: &[f64],
    mean_area: f64,
    [floor, top]: [f64; 2],
) -> (Likelihood, Option<Correction>) {
    let linear = res.data().to_vec();
    let mut best: Option<(f64, f64, Correction)> = None;
    for start in corrected_starts(&lik, floor) {
        res.set_data(linear.clone());
        let Some((eta, corr)) = remove_steepening(res, start, mean_area, floor, top) else {
            continue;
        };
        let r = res.eval(eta);
        if best.as_ref().is_none_or(|b| r < b.0) {
            best = Some((r, eta, corr));
        }
    }
    res.set_data(linear);
    match best {
        Some((_, eta, corr)) => {
            res.set_data(subtract(&res.h.sk, &corr.folded));
            let lik = near(res, &lik, grid, eta, floor, top);
            (lik, Some(corr))
        }
        None => (lik, None),
    }
}

pub fn estimate(
    h: &Harmonics,
    model: WaveModel,
    mean_area: f64,
    options: &AnalysisOptions,
) -> SpeedEstimate {
    let c_min = options.wave_speed_min_cm_s.max(2.0 * model.u.abs());
    let c_max = options.wave_speed_max_cm_s;
    let (top, floor) = (1.0 / (c_min * c_min), 1.0 / (c_max * c_max));
    let mut out = SpeedEstimate::unsearched([c_min, c_max], h.count());
    if c_min >= c_max {
        out.warnings.push(format!(
            "the assumed mean flow implies a mean velocity of {:.0} cm/s: no wave speed up to options.wave_speed_max_cm_s ({c_max:.0} cm/s) is more than twice as fast, so none is searched",
            model.u.abs()
        ));
        return out;
    }
    let power = h.power();
    if !power.is_finite() || power <= 0.0 {
        out.warnings.push(
            "the areas carry no pulsatile signal: neither the wave speed nor the flow can be estimated"
                .to_owned(),
        );
        return out;
    }
    let mut res = Residual::new(h, model);
    let grid = wave::eta_grid(top, GRID_HALF_POINTS);
    let lik = wave::likelihood(&mut res, grid.clone());
    let lik = with_aliases(&mut res, lik, &grid, floor, top);
    let (lik, correction) = best_correction(&mut res, lik, &grid, mean_area, [floor, top]);
    let mut lik = lik;
    out.correction = correction;
    let widening = widen_for_errors(&mut res, &mut lik, options.wave_speed_model_error);
    whole_grid_if_open(&mut res, &mut lik, &grid);
    out.birge_ratio = widening.birge;
    out.correlation_samples = widening.tau;
    out.noise_cm2 = widening.sigma;
    let fast_edge = lik.eta_hat <= floor;
    let slow_edge = lik.grid[lik.i_min] >= top * (1.0 - 1e-12);
    out.mle_cm_s = (!fast_edge).then(|| 1.0 / lik.eta_hat.sqrt());
    let half_lo = lik.eta_lo.map(|l| lik.eta_hat - l);
    let half_hi = lik.eta_hi.map(|u| u - lik.eta_hat);
    out.profile_ci90_cm_s = c_interval(lik.eta_hat, half_lo, half_hi);

    // The data's own interval with the model error: what identification means.
    let m = options.wave_speed_model_error;
    let data_center = lik.eta_hat.clamp(floor, top);
    let data_ci = c_interval(
        lik.eta_hat,
        widen(data_center, half_lo, m),
        widen(data_center, half_hi, m),
    );
    // Identified: even the 99 % interval (the 90 % one scaled as a
    // parabolic likelihood's) is closed and at most IDENTIFIED_MAX_RATIO
    // wide, so an identified answer is rarely more than 20 % off.
    let wide = |h: Option<f64>| widen(data_center, h.map(|h| h * Z99 / Z90), m);
    let ci99 = c_interval(lik.eta_hat, wide(half_lo), wide(half_hi));
    out.identified =
        !fast_edge && !slow_edge && data_ci.iter().all(Option::is_some) && narrow(ci99);

    let (center, lo, hi) = match options
        .wave_speed_prior
        .as_ref()
        .and_then(|p| posterior(&mut res, &lik, p, floor, top))
    {
        Some([q05, q50, q95]) => {
            out.posterior = true;
            (q50, Some(q50 - q05), Some(q95 - q50))
        }
        None => (data_center, half_lo, half_hi),
    };
    let (lo, hi) = (widen(center, lo, m), widen(center, hi, m));
    out.eta = Some(center);
    out.aliases = res.aliases.clone();
    out.c_cm_s = Some(1.0 / center.sqrt());
    out.ci90_cm_s = if out.posterior {
        c_interval(center, lo, hi)
    } else {
        data_ci
    };
    let open = out.ci90_cm_s.iter().any(Option::is_none);
    out.draw = Some(EtaDraw {
        center,
        sd_low: lo.unwrap_or(center - floor) / Z90,
        sd_high: hi.unwrap_or(top - center) / Z90,
        floor,
        top,
        tabulated: if open {
            tabulate(&lik, floor, top)
        } else {
            None
        },
        model_error: m,
    });

    let identified = out.identified;
    out.warnings.extend(warnings(
        out.birge_ratio,
        fast_edge,
        slow_edge,
        identified,
        data_ci,
        [c_min, c_max],
    ));
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::phantom::tube::PhantomSpec;

    /// The forward solver's 25 cm tube (c = 5 m/s, reflecting outlet, 10
    /// instantaneous phases, 1 mm positions) with area errors drawn from
    /// the covariance its table states (white errors through a wall
    /// smoother shared over 11.9 positions, growing along the segment):
    /// over 300 draws the 90 % interval holds c in 85-95 % of them and its
    /// half-width is near the draws' own spread, and the harmonics agree
    /// (the Birge ratio's mean near what max(1, χ²₂/2) gives, 1.37; read as
    /// white noise, the same draws disagree ten times over).
    #[test]
    fn the_stated_covariance_gives_intervals_that_hold() {
        use super::super::covariance::AreaErrors;
        use rand::SeedableRng;
        use rand_distr::{Distribution, StandardNormal};
        let p = PhantomSpec {
            segment_length_cm: 25.0,
            phases: 10,
            ..Default::default()
        }
        .build()
        .unwrap();
        let c = p.truth.wave_speed_cm_s;
        let mut table = p.table.clone();
        let n = table.positions_cm.len();
        table.error_correlation_mm = Some(11.875);
        table.area_error_sd_cm2 = Some(
            (0..n)
                .map(|j| 0.0008 * (1.0 + j as f64 / n as f64))
                .collect(),
        );
        let errors = AreaErrors::of_table(&table);
        let window = crate::engine::window::TemporalWindow::instant(table.period_s());
        let options = AnalysisOptions {
            wave_speed_model_error: 0.0,
            ..Default::default()
        };
        let sd = errors.stated_sd_cm2().unwrap();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
        let mut gauss = || -> f64 { StandardNormal.sample(&mut rng) };
        let draws = 300;
        let (mut held, mut widths, mut ratios) = (0, Vec::new(), Vec::new());
        let (mut birge, mut white_birge) = (0.0, 0.0);
        let mut e = vec![0.0; n];
        for _ in 0..draws {
            let mut t = table.clone();
            for row in t.areas_cm2.iter_mut() {
                errors.draw(&mut e, &mut gauss);
                row.iter_mut().zip(&e).for_each(|(a, v)| *a += sd * v);
            }
            let h = super::super::harmonics(&t, window).unwrap();
            let mean_area = h.s0.iter().sum::<f64>() / n as f64;
            let model = WaveModel {
                omega: h.omega,
                u: 80.0 / mean_area,
            };
            let est = estimate(&h, model, mean_area, &options);
            let ci = est.ci90_cm_s;
            held += usize::from(ci[0].is_none_or(|l| l <= c) && ci[1].is_none_or(|h| h >= c));
            if let [Some(l), Some(h)] = ci {
                widths.push(0.5 * (h - l) / c);
            }
            ratios.push(est.c_cm_s.unwrap() / c);
            birge += est.birge_ratio / draws as f64;
            let mut white = h.clone();
            white.errors = AreaErrors::white(n);
            white_birge += estimate(&white, model, mean_area, &options).birge_ratio / draws as f64;
        }
        ratios.sort_by(f64::total_cmp);
        widths.sort_by(f64::total_cmp);
        let q = |p: f64| ratios[(p * (draws - 1) as f64).round() as usize];
        let spread = 0.5 * (q(0.95) - q(0.05));
        let width = widths[widths.len() / 2];
        println!(
            "held {held} of {draws}; median half-width {width:.4} ({} closed), spread {spread:.4}; mean Birge {birge:.2}, as white {white_birge:.1}",
            widths.len()
        );
        assert!((255..=285).contains(&held), "{held} of {draws}");
        assert!(widths.len() > 250, "{} closed", widths.len());
        assert!(
            width < 1.5 * spread && width > 0.7 * spread,
            "{width} vs {spread}"
        );
        assert!(birge < 1.6 && white_birge > 4.0, "{birge} {white_birge}");
    }

    /// The second-order field, checked against the exact forward solution:
    /// at the true η it explains most of what the linear two-wave fit
    /// leaves, and it moves the minimum onto the true wave speed.
    #[test]
    fn the_second_order_field_explains_the_linear_misfit() {
        let c = 500.0;
        let p = PhantomSpec {
            wave_speed_cm_s: c,
            mean_flow_cm3_s: 80.0,
            ..Default::default()
        }
        .build()
        .unwrap();
        let h = super::super::harmonics(
            &p.table,
            crate::engine::window::TemporalWindow::instant(p.table.period_s()),
        )
        .unwrap();
        let mean_area = h.s0.iter().sum::<f64>() / h.s0.len() as f64;
        let model = WaveModel {
            omega: h.omega,
            u: 80.0 / mean_area,
        };
        let mut res = Residual::new(&h, model);
        let eta = 1.0 / (c * c);
        let linear = res.eval(eta);
        let corr = correction_at(&mut res, eta, mean_area).unwrap();
        res.set_data(subtract(&h.sk, &corr.folded));
        let corrected = res.eval(eta);
        assert!(corrected < linear / 20.0, "{corrected:e} vs {linear:e}");
        let argmin = |res: &mut Residual| {
            let e = crate::engine::optimize::minimize(
                |e| res.eval(e),
                0.5 * eta,
                2.0 * eta,
                1e-9 * eta,
            )
            .0;
            1.0 / e.sqrt() / c - 1.0
        };
        let with = argmin(&mut res);
        res.set_data(h.sk.clone());
        let without = argmin(&mut res);
        println!("c error: linear {without:e}, corrected {with:e}");
        assert!(with.abs() < 2e-3 && with.abs() < 0.5 * without.abs());
    }
}
