//! Wave speed from the spatial shape of the area harmonics (docs/method.md
//! section 6, step 2). In linear theory every harmonic k of S along the
//! segment is a forward and a backward wave,
//! S_k(x) = a e^(-i κ₊ x) + b e^(i κ₋ x), κ± = kωp / (1 ± U p), p = 1/c.
//! Written as e^(iδx) (A cos σx + B sin(σx)/σ) with σ = (κ₊ + κ₋)/2 and
//! δ = (κ₋ - κ₊)/2 = kωUη / (1 - U²η), the basis depends on η = 1/c² only
//! through δ (real) and σ² = k²ω²η / (1 - U²η)² (real, negative for η < 0),
//! so negative η — "faster than infinitely fast", which noise can prefer —
//! is the same formula with cosh and sinh, and the basis tends to (1, x) as
//! η -> 0 without cancellation.

use nalgebra::Complex;

use super::alias::{self, Aliases};
use super::covariance::{self, AreaErrors};
use super::model::{Basis, Harmonics, WaveModel};

type C64 = Complex<f64>;

/// The two-wave coefficients (A, B) of bin k (0-based) on its own basis
/// alone, and its summed squared residual.
fn fit_own(basis: &Basis, k: usize, y: &[C64]) -> ([C64; 2], f64) {
    let (ph, c, s) = (&basis.phase[k], &basis.c[k], &basis.s[k]);
    let (mut g00, mut g01, mut g11) = (0.0, 0.0, 0.0);
    let (mut b0, mut b1) = (C64::new(0.0, 0.0), C64::new(0.0, 0.0));
    for j in 0..y.len() {
        let yj = y[j] * ph[j].conj();
        g00 += c[j] * c[j];
        g01 += c[j] * s[j];
        g11 += s[j] * s[j];
        b0 += yj * c[j];
        b1 += yj * s[j];
    }
    let det = g00 * g11 - g01 * g01;
    let (a, b) = if det > 1e-300 {
        ((b0 * g11 - b1 * g01) / det, (b1 * g00 - b0 * g01) / det)
    } else {
        (C64::new(0.0, 0.0), C64::new(0.0, 0.0))
    };
    // The residual directly, not |y|² - b^H G^-1 b: near-perfect fits
    // of clean data would lose it to cancellation.
    let r = (0..y.len())
        .map(|j| (y[j] - ph[j] * (a * c[j] + b * s[j])).norm_sqr())
        .sum();
    ([a, b], r)
}

/// Least-squares two-wave coefficients of every harmonic the model holds
/// (the bins' own, and the aliases of `aliases`; zero for the others),
/// written into `coefs` (indexed by k - 1), for a basis on the harmonics'
/// own positions; returns the summed squared residual.
pub fn fit(basis: &Basis, data: &[Vec<C64>], aliases: &Aliases, coefs: &mut Vec<[C64; 2]>) -> f64 {
    let zero = C64::new(0.0, 0.0);
    coefs.clear();
    coefs.resize(alias::highest(aliases, data.len()), [zero; 2]);
    let mut r = 0.0;
    for (k, y) in data.iter().enumerate() {
        let with = aliases.get(k).filter(|a| !a.is_empty()).and_then(|_| {
            let comps = alias::components(aliases, k + 1);
            alias::fit_into(basis, &comps, y, coefs)
        });
        match with {
            Some(rk) => r += rk,
            None => {
                let (ab, rk) = fit_own(basis, k, y);
                coefs[k] = ab;
                r += rk;
            }
        }
    }
    r
}

/// r(η) for the data (the measured harmonics, or them less a known part),
/// with reusable work space.
pub struct Residual<'a> {
    pub h: &'a Harmonics,
    pub model: WaveModel,
    data: Vec<Vec<C64>>,
    /// Harmonics above the bins modelled beside each bin's own (see [`alias`]).
    pub aliases: Aliases,
    basis: Basis,
    coefs: Vec<[C64; 2]>,
    pub evaluations: usize,
}

impl<'a> Residual<'a> {
    pub fn new(h: &'a Harmonics, model: WaveModel) -> Self {
        Self {
            h,
            model,
            data: h.sk.clone(),
            aliases: vec![Vec::new(); h.count()],
            basis: Basis::default(),
            coefs: Vec::new(),
            evaluations: 0,
        }
    }

    /// The data fitted.
    pub fn data(&self) -> &[Vec<C64>] {
        &self.data
    }

    pub fn set_data(&mut self, data: Vec<Vec<C64>>) {
        self.data = data;
    }

    /// The basis at η for harmonics 1..=k_max.
    pub fn basis_at(&self, eta: f64, k_max: usize) -> Basis {
        let mut b = Basis::default();
        self.model.basis(eta, &self.h.x, k_max, &mut b);
        b
    }

    /// The highest harmonic the model holds.
    pub fn harmonics(&self) -> usize {
        alias::highest(&self.aliases, self.h.count())
    }

    /// Complex degrees of freedom of the residual: per bin, the positions
    /// less two amplitudes per modelled harmonic.
    pub fn complex_dof(&self) -> f64 {
        let j = self.h.x.len() as f64;
        (0..self.h.count())
            .map(|k| j - 2.0 * (1 + self.aliases.get(k).map_or(0, Vec::len)) as f64)
            .sum()
    }

    pub fn eval(&mut self, eta: f64) -> f64 {
        crate::engine::stop::checkpoint();
        self.evaluations += 1;
        self.model
            .basis(eta, &self.h.x, self.harmonics(), &mut self.basis);
        fit(&self.basis, &self.data, &self.aliases, &mut self.coefs)
    }

    /// The two-wave coefficients at η (indexed by k - 1, up to
    /// [`Self::harmonics`]) for other data on the same positions.
    pub fn coefficients(&mut self, eta: f64, data: &[Vec<C64>]) -> Vec<[C64; 2]> {
        self.model
            .basis(eta, &self.h.x, self.harmonics(), &mut self.basis);
        let mut coefs = Vec::new();
        fit(&self.basis, data, &self.aliases, &mut coefs);
        coefs
    }

    /// The bins' own coefficients at η (K of them), the aliases fitted
    /// beside them as nuisance: what the flow is computed from.
    pub fn own_coefficients(&mut self, eta: f64, data: &[Vec<C64>]) -> Vec<[C64; 2]> {
        let mut coefs = self.coefficients(eta, data);
        coefs.truncate(data.len());
        coefs
    }

    /// What the model fitted at η to `data` predicts in every bin (aliases
    /// folded in as the sampling folds them).
    pub fn fitted_bins(&mut self, eta: f64, data: &[Vec<C64>]) -> Vec<Vec<C64>> {
        let coefs = self.coefficients(eta, data);
        (1..=data.len())
            .map(|m| {
                let comps = alias::components(&self.aliases, m);
                (0..self.h.x.len())
                    .map(|j| alias::predict(&self.basis, &comps, &coefs, j))
                    .collect()
            })
            .collect()
    }
}

/// 90 % point of χ² with one degree of freedom.
pub const CHI2_90: f64 = 2.705_543_454_095_404;

/// The likelihood of η: its maximum, the noise it implies, and the 90 %
/// profile-likelihood interval.
#[derive(Debug, Clone)]
pub struct Likelihood {
    pub eta_hat: f64,
    pub r_min: f64,
    /// Noise per area sample, cm².
    pub sigma: f64,
    /// Real degrees of freedom of the residual: 2 K (J - 2) without aliases.
    pub dof: f64,
    /// Profile interval in η; None where it runs off the grid.
    pub eta_lo: Option<f64>,
    pub eta_hi: Option<f64>,
    /// The grid searched, η (increasing), with its r values.
    pub grid: Vec<f64>,
    pub r_grid: Vec<f64>,
    /// Index of the grid minimum.
    pub i_min: usize,
    /// Divides χ²: the Birge ratio when the harmonics disagree (>= 1).
    pub scale: f64,
}

impl Likelihood {
    /// χ²(η) - χ²_min = 2N (r - r_min) / σ̂² = dof (r / r_min - 1), over `scale`.
    pub fn delta_chi2(&self, r: f64) -> f64 {
        self.dof * (r / self.r_min - 1.0) / self.scale
    }
}

/// Grid in η uniform in p = sign(η) √|η| over [-p_top, p_top]: fine near
/// η = 0 where fast waves live, coarser towards slow ones.
pub fn eta_grid(eta_top: f64, points_each_side: usize) -> Vec<f64> {
    let p_top = eta_top.sqrt();
    let n = points_each_side as i64;
    (-n..=n)
        .map(|i| {
            let p = p_top * i as f64 / n as f64;
            p * p.abs()
        })
        .collect()
}

/// `grid`: increasing, not empty (callers pass [`eta_grid`] or a piece of it).
pub fn likelihood(res: &mut Residual, grid: Vec<f64>) -> Likelihood {
    let grid = if grid.is_empty() { vec![0.0] } else { grid };
    let r_grid: Vec<f64> = grid.iter().map(|&e| res.eval(e)).collect();
    let i_min = r_grid
        .iter()
        .enumerate()
        .fold(
            (0, f64::INFINITY),
            |(bi, bv), (i, &v)| {
                if v < bv { (i, v) } else { (bi, bv) }
            },
        )
        .0;
    let (lo, hi) = (
        grid[i_min.saturating_sub(1)],
        grid[(i_min + 1).min(grid.len() - 1)],
    );
    let (mut eta_hat, mut r_min) = (grid[i_min], r_grid[i_min]);
    if hi > lo {
        let (e, r) = super::super::optimize::minimize(|e| res.eval(e), lo, hi, 1e-9 * (hi - lo));
        if r < r_min {
            (eta_hat, r_min) = (e, r);
        }
    }
    let h = res.h;
    let complex_dof = res.complex_dof();
    let dof = 2.0 * complex_dof;
    // A floor so that exact synthetic data still give a finite χ².
    let r_min = r_min.max(1e-28 * h.power().max(f64::MIN_POSITIVE));
    let sigma = (h.phases as f64 * r_min / complex_dof).sqrt();
    let mut lik = Likelihood {
        eta_hat,
        r_min,
        sigma,
        dof,
        eta_lo: None,
        eta_hi: None,
        grid,
        r_grid,
        i_min,
        scale: 1.0,
    };
    find_edges(res, &mut lik);
    lik
}

/// The 90 % profile-likelihood interval {Δχ² <= 2.706} of `lik`, written
/// into its `eta_lo` and `eta_hi`.
pub fn find_edges(res: &mut Residual, lik: &mut Likelihood) {
    let excess = |lik: &Likelihood, r: f64| lik.delta_chi2(r) - CHI2_90;
    // Walk out from the minimum to the first grid point above the level,
    // then find the crossing between it and its inner neighbour.
    let edge = |res: &mut Residual, lik: &Likelihood, step: isize| -> Option<f64> {
        let mut i = lik.i_min as isize;
        loop {
            let next = i + step;
            if next < 0 || next as usize >= lik.grid.len() {
                return None;
            }
            if excess(lik, lik.r_grid[next as usize]) > 0.0 {
                let inner = if i as usize == lik.i_min {
                    lik.eta_hat
                } else {
                    lik.grid[i as usize]
                };
                let outer = lik.grid[next as usize];
                let f = |e: f64| excess(lik, res.eval(e));
                let tol = 1e-9 * (outer - inner).abs();
                return Some(super::super::optimize::root_bracketed(f, inner, outer, tol));
            }
            i = next;
        }
    };
    lik.eta_lo = edge(res, lik, -1);
    lik.eta_hi = edge(res, lik, 1);
}

/// Whether the harmonics agree on η within their noise: the Birge ratio
/// Q / (K - 1) of the per-harmonic estimates about the joint one (the PDG
/// scale factor, squared). With D_k the part of ∂(fit_k)/∂η outside the
/// harmonic's own basis, every harmonic's χ² has slope -(2N/σ̂²) 2 Re<res_k, D_k>
/// and Gauss-Newton curvature (2N/σ̂²) 2 |D_k|², so
/// Q = (2N/σ̂²) Σ_k Re<res_k, D_k>² / |D_k|², each term χ²(1) under the
/// model (and Σ_k slope = 0 at η̂ takes one degree of freedom). Near 1 for a
/// true model and white noise; large when the model errs differently in
/// different harmonics (strong nonlinearity, aliased harmonics).
pub fn birge_ratio(res: &mut Residual, lik: &Likelihood) -> f64 {
    let sigma2 = lik.sigma * lik.sigma;
    if sigma2.is_nan() || sigma2 <= 0.0 {
        return 1.0;
    }
    let scores = bin_scores(res, lik, false);
    if scores.len() < 2 {
        return 1.0;
    }
    let q: f64 = scores.iter().map(|b| b.slope * b.slope / b.d2).sum();
    let phi = 2.0 * res.h.phases as f64 * q / sigma2 / (scores.len() - 1) as f64;
    if phi.is_finite() { phi.max(1.0) } else { 1.0 }
}

/// What one bin's fit at η̂ tells of the wave speed: Re<residual, D> and
/// |D|², D the change of the fitted curve with η at fixed amplitudes less
/// its part inside the bin's columns; with `full`, D itself, the residual
/// and an orthonormal basis of the columns.
struct BinScore {
    slope: f64,
    d2: f64,
    d: Vec<C64>,
    residual: Vec<C64>,
    columns: Vec<Vec<C64>>,
}

fn bin_scores(res: &mut Residual, lik: &Likelihood, full: bool) -> Vec<BinScore> {
    let top = lik.grid.last().copied().unwrap_or(1.0);
    bin_scores_at(res, lik.eta_hat, top, full)
}

/// The bins' scores at any η (`top`: the grid's slowest η, which sets the
/// difference step near η = 0).
fn bin_scores_at(res: &mut Residual, e: f64, top: f64, full: bool) -> Vec<BinScore> {
    let h = res.h;
    let k_max = res.harmonics();
    let d = 1e-4 * e.abs().max(1e-3 * top);
    let (b0, bp, bm) = (
        res.basis_at(e, k_max),
        res.basis_at(e + d, k_max),
        res.basis_at(e - d, k_max),
    );
    let mut out = Vec::new();
    for (m, y) in (1..=h.count()).zip(res.data()) {
        let comps = alias::components(&res.aliases, m);
        let Some(fit) = alias::fit_bin(&b0, &comps, y) else {
            continue;
        };
        let mut coefs = vec![[C64::new(0.0, 0.0); 2]; k_max];
        for (c, ab) in comps.iter().zip(&fit.coefs) {
            coefs[c.k - 1] = *ab;
        }
        // ∂(fit)/∂η at fixed amplitudes, less its part inside the bin's basis.
        let v: Vec<C64> = (0..h.x.len())
            .map(|j| {
                (alias::predict(&bp, &comps, &coefs, j) - alias::predict(&bm, &comps, &coefs, j))
                    / (2.0 * d)
            })
            .collect();
        let Some(dk) = alias::fit_bin(&b0, &comps, &v) else {
            continue;
        };
        if !(dk.r > 0.0 && dk.r.is_finite()) {
            continue;
        }
        let slope = fit
            .residual
            .iter()
            .zip(&dk.residual)
            .map(|(r, d)| (r.conj() * d).re)
            .sum();
        let (d, residual, columns) = if full {
            let cols = alias::orthonormal_columns(&b0, &comps, h.x.len());
            (dk.residual, fit.residual, cols)
        } else {
            (Vec::new(), Vec::new(), Vec::new())
        };
        out.push(BinScore {
            slope,
            d2: dk.r,
            d,
            residual,
            columns,
        });
    }
    out
}

/// The likelihood with the area errors' stated covariance Σ = s² Σ₀ along
/// the segment (independent between phases, so a harmonic's noise is
/// Σ/N, half of it in each of its real and imaginary parts). The estimate
/// stays least squares and its likelihood is the one of that estimator
/// under Σ. (Generalised least squares would have a fifth less variance
/// if Σ held exactly at every wavelength, but whitening by a smoother's
/// covariance amplifies what it does not hold at millimetre wavelengths,
/// the cut's own rounding among it, some 1600-fold: a noise-free
/// rendering's table, whitened, gave a Birge ratio of 64.)
/// - s² from the residual, E|r_k|² = (s²/N) tr((I − P_k) Σ₀), so what a
///   bin's columns take of the shared error is not counted as fit;
/// - Var(η̂) = Dᴴ Σ D / (2N |D|⁴) for the stacked direction D, so χ² is
///   the white one divided by `scale` = (s²/σ̂²) Dᴴ Σ₀ D / |D|²;
/// - the harmonics' agreement (Birge ratio) with each bin's score
///   Re<r_k, D_k> of variance (s²/2N) D_kᴴ Σ₀ D_k, over its expectation
///   under the model (the joint η̂ takes one degree of freedom).
#[derive(Debug, Clone, Copy)]
pub struct ErrorScale {
    /// s: the area error of one phase at a position of relative size 1, cm².
    pub sigma: f64,
    /// Divides the white χ² (before the Birge ratio's widening).
    pub scale: f64,
    /// The harmonics' disagreement over what the model expects (at least 1).
    pub birge: f64,
    /// What the interval is widened by on top: the Birge ratio where it
    /// is significant, else 1.
    pub widen: f64,
    /// Dᴴ Σ₀ D / |D|²: positions sharing an error, seen along the wave
    /// speed's direction.
    pub tau: f64,
}

/// The 90 % point of χ² with `dof` degrees of freedom over `dof`.
fn chi2_90_per_dof(dof: usize) -> f64 {
    const TABLE: [f64; 8] = [2.706, 2.303, 2.084, 1.945, 1.847, 1.774, 1.717, 1.670];
    match dof {
        0 => f64::INFINITY,
        d if d <= TABLE.len() => TABLE[d - 1],
        // Wilson-Hilferty.
        d => {
            let v = 2.0 / (9.0 * d as f64);
            (1.0 - v + 1.281_551_565_5 * v.sqrt()).powi(3)
        }
    }
}

pub fn error_scale(
    res: &mut Residual,
    lik: &Likelihood,
    errors: &AreaErrors,
    model_error: f64,
) -> Option<ErrorScale> {
    let n = res.h.phases as f64;
    let scores = bin_scores(res, lik, true);
    if scores.is_empty() || errors.len() != res.h.x.len() {
        return None;
    }
    let r2: f64 = scores
        .iter()
        .map(|b| b.residual.iter().map(|z| z.norm_sqr()).sum::<f64>())
        .sum();
    let traces: f64 = scores
        .iter()
        .map(|b| errors.residual_trace(&b.columns))
        .sum();
    let s2 = n * r2 / traces;
    let w: Vec<f64> = scores.iter().map(|b| errors.quadratic(&b.d)).collect();
    let (big_b, big_w) = (
        scores.iter().map(|b| b.d2).sum::<f64>(),
        w.iter().sum::<f64>(),
    );
    let sigma2_white = lik.sigma * lik.sigma;
    let tau = big_w / big_b;
    let scale = s2 / sigma2_white * tau;
    if !(s2.is_finite() && s2 > 0.0 && scale.is_finite() && scale > 0.0) {
        return None;
    }
    // Score variances, their sum, and the Birge ratio over its expectation.
    // Each harmonic may read η off by the model's own error (relative c
    // error m: 2 m in η, a slope of |D_k|² times that), which the interval
    // carries anyway: harmonics that disagree by no more than that are not
    // widened for it (unmodelled aliases of a steep pulse at 10 phases
    // take each harmonic's c a few per cent apart, noise-free).
    let eta_model = 2.0 * model_error * lik.eta_hat.abs();
    let v: Vec<f64> = w
        .iter()
        .zip(&scores)
        .map(|(wk, b)| s2 * wk / (2.0 * n) + (b.d2 * eta_model).powi(2))
        .collect();
    let big_v: f64 = v.iter().sum();
    let q: f64 = scores
        .iter()
        .zip(&v)
        .map(|(b, vk)| b.slope * b.slope / vk)
        .sum();
    let expected: f64 = scores
        .iter()
        .zip(&v)
        .map(|(b, vk)| 1.0 - 2.0 * b.d2 / big_b + b.d2 * b.d2 * big_v / (vk * big_b * big_b))
        .sum();
    let birge = if scores.len() >= 2 && expected > 0.0 && (q / expected).is_finite() {
        q / expected
    } else {
        1.0
    };
    // With a few harmonics the ratio scatters widely by chance (χ²₂/2 for
    // three); it widens the interval only where the disagreement is
    // significant (beyond its 90 % point), so that agreeing harmonics are
    // not widened on every second draw.
    let widen = if birge > chi2_90_per_dof(scores.len() - 1) {
        birge
    } else {
        1.0
    };
    Some(ErrorScale {
        sigma: s2.sqrt(),
        scale,
        birge: birge.max(1.0),
        widen,
        tau,
    })
}

/// The variance of the least-squares η̂ at `eta` when the areas err with
/// covariance s² Σ₀ per phase (`errors` the shape, `s2` the scale):
/// Var η̂ = (s²/2N) Σ_k D_kᴴ Σ₀ D_k / (Σ_k |D_k|²)², the sandwich the
/// interval is scaled by (see [`error_scale`]), evaluated on the data
/// the residual holds (noise-free data at the truth give the variance
/// the estimator will have). None without a direction in η.
pub fn eta_variance(
    res: &mut Residual,
    eta: f64,
    top: f64,
    errors: &AreaErrors,
    s2: f64,
) -> Option<f64> {
    let n = res.h.phases as f64;
    let scores = bin_scores_at(res, eta, top, true);
    let d2: f64 = scores.iter().map(|b| b.d2).sum();
    let w: f64 = scores.iter().map(|b| errors.quadratic(&b.d)).sum();
    let var = s2 * w / (2.0 * n * d2 * d2);
    (var > 0.0 && var.is_finite()).then_some(var)
}

/// The residual's integrated correlation time along the segment, in
/// samples (1 for white noise): how many neighbouring area samples carry
/// the same error. A segmentation smooths the wall along the slices, and
/// slices coarser than the table's 1 mm are interpolated, so its area
/// errors are correlated over a centimetre or more; χ² over positions then
/// counts each error that many times and an interval on white noise would
/// be that much too narrow. From the residuals at η̂, pooled over the bins,
/// with Sokal's window (the sum of the autocorrelation up to the first lag
/// W >= 5 τ), at most a quarter of the positions.
///
/// The fit takes out of the residual the part of the noise that looks like
/// its waves, which are smooth along the segment: just the slow part τ
/// measures, and on a 25 cm segment errors shared over 2 cm lose half of
/// their seen τ that way. So the seen value is matched to what the same
/// window would see, after the same fit, of white noise smoothed along the
/// segment (the noise a wall smoother leaves, from white to correlated
/// over the whole segment), and that noise's τ is returned.
pub fn correlation_time(res: &mut Residual, lik: &Likelihood) -> f64 {
    let h = res.h;
    let k_max = res.harmonics();
    let basis = res.basis_at(lik.eta_hat, k_max);
    let n = h.x.len();
    let (residuals, directions): (Vec<Vec<C64>>, Vec<Vec<Vec<C64>>>) = (1..=h.count())
        .zip(res.data())
        .filter_map(|(m, y)| {
            let comps = alias::components(&res.aliases, m);
            let fit = alias::fit_bin(&basis, &comps, y)?;
            Some((fit.residual, alias::orthonormal_columns(&basis, &comps, n)))
        })
        .unzip();
    let lagged = |a: &[C64], b: &[C64], lag: usize| -> f64 {
        (0..n - lag).map(|j| (a[j] * b[j + lag].conj()).re).sum()
    };
    let covariance = |lag: usize| -> f64 { residuals.iter().map(|r| lagged(r, r, lag)).sum() };
    let c0 = covariance(0);
    if c0.is_nan() || c0 <= 0.0 || n < 8 {
        return 1.0;
    }
    let (mut seen, mut window) = (1.0, 0);
    for lag in 1..n / 4 {
        seen += 2.0 * covariance(lag) / c0;
        window = lag;
        if lag as f64 >= 5.0 * seen {
            break;
        }
    }
    if !seen.is_finite() || window == 0 {
        return 1.0;
    }
    let tau = unfitted_correlation(seen, n, window, &directions);
    if tau.is_finite() { tau.max(1.0) } else { 1.0 }
}

/// Bisection steps on log10 λ: to 11 % in λ, under 3 % in τ.
const LAMBDA_STEPS: usize = 8;

/// The τ of the smoothed noise whose fitted residual the window would see
/// as `seen`.
fn unfitted_correlation(seen: f64, n: usize, window: usize, directions: &[Vec<Vec<C64>>]) -> f64 {
    let at = |log_lambda: f64| {
        let (rho, tau) = covariance::smoothed_noise(10f64.powf(log_lambda), n - 1);
        (expected_seen(&rho, n, window, directions), tau)
    };
    let (mut lo, mut hi) = (covariance::LOG_LAMBDA[0], covariance::LOG_LAMBDA[1]);
    let (seen_lo, tau_lo) = at(lo);
    if seen <= seen_lo {
        return tau_lo;
    }
    let (seen_hi, tau_hi) = at(hi);
    if seen >= seen_hi {
        return tau_hi;
    }
    let mut tau = tau_lo;
    for _ in 0..LAMBDA_STEPS {
        let mid = 0.5 * (lo + hi);
        let (s, t) = at(mid);
        tau = t;
        if s < seen {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    tau
}

/// What the window's sum (1 + 2 Σ_{l<=W} ρ̂(l)) sees, in expectation, of
/// unit-variance noise with autocorrelation `rho` once each bin's fit has
/// taken out its directions: E[rᴴBr] / E[rᴴr] for r = (I − P)e, with B
/// the band of ones |lag| <= W and P the bin's projection. With P = UUᴴ:
/// E[rᴴr] = n − Σ uᴴΣu and E[rᴴBr] = tr BΣ − 2 Re Σ (Σu)ᴴBu
/// + Σ_(u,v) (uᴴBv)(vᴴΣu).
fn expected_seen(rho: &[f64], n: usize, window: usize, directions: &[Vec<Vec<C64>>]) -> f64 {
    let support = rho
        .iter()
        .rposition(|r| r.abs() > 1e-6)
        .unwrap_or(0)
        .min(n - 1);
    let sigma = |u: &[C64]| -> Vec<C64> {
        (0..n)
            .map(|j| {
                let (a, b) = (j.saturating_sub(support), (j + support).min(n - 1));
                (a..=b).map(|k| u[k] * rho[j.abs_diff(k)]).sum()
            })
            .collect()
    };
    let band = |u: &[C64]| -> Vec<C64> {
        let mut prefix = vec![C64::new(0.0, 0.0); n + 1];
        for j in 0..n {
            prefix[j + 1] = prefix[j] + u[j];
        }
        (0..n)
            .map(|j| prefix[(j + window + 1).min(n)] - prefix[j.saturating_sub(window)])
            .collect()
    };
    let dot = |a: &[C64], b: &[C64]| -> C64 { a.iter().zip(b).map(|(x, y)| x.conj() * y).sum() };
    let tr_b_sigma = n as f64
        + 2.0
            * (1..=window.min(n - 1))
                .map(|l| (n - l) as f64 * rho[l])
                .sum::<f64>();
    let (mut num, mut den) = (0.0, 0.0);
    for bin in directions {
        num += tr_b_sigma;
        den += n as f64;
        let su: Vec<Vec<C64>> = bin.iter().map(|u| sigma(u)).collect();
        let bu: Vec<Vec<C64>> = bin.iter().map(|u| band(u)).collect();
        for (i, u) in bin.iter().enumerate() {
            den -= dot(u, &su[i]).re;
            num -= 2.0 * dot(&su[i], &bu[i]).re;
            for (j, v) in bin.iter().enumerate() {
                num += (dot(u, &bu[j]) * dot(v, &su[i])).re;
            }
        }
    }
    if den > 0.0 { num / den } else { f64::NAN }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The residual of `h` under the two-wave model at a mean velocity of 20 cm/s.
    fn reflecting(h: &Harmonics) -> Residual<'_> {
        Residual::new(
            h,
            WaveModel {
                omega: h.omega,
                u: 20.0,
            },
        )
    }
    use crate::engine::window::TemporalWindow;

    fn harmonics_of(c: f64, u: f64, reflection: f64, k_max: usize) -> Harmonics {
        // Exact two-wave data: forward plus a reflected wave.
        let omega = std::f64::consts::TAU;
        let x: Vec<f64> = (0..=50).map(|j| -5.0 + 0.2 * j as f64).collect();
        let sk = (1..=k_max)
            .map(|k| {
                let (kp, km) = (k as f64 * omega / (u + c), k as f64 * omega / (c - u));
                x.iter()
                    .map(|&xj| {
                        let f = C64::from_polar(0.1 / k as f64, -kp * xj);
                        let b = C64::from_polar(0.1 * reflection / k as f64, km * xj + 0.7);
                        f + b
                    })
                    .collect()
            })
            .collect();
        Harmonics {
            omega,
            phases: 20,
            x: x.clone(),
            center: 5.0,
            s0: vec![4.0; x.len()],
            sk,
            window: TemporalWindow::instant(1.0),
            phase_bins: k_max,
            errors: AreaErrors::white(x.len()),
        }
    }

    #[test]
    fn basis_spans_the_two_waves_at_any_eta() {
        for (c, u) in [(500.0, 20.0), (150.0, 0.0), (2000.0, 30.0)] {
            let h = harmonics_of(c, u, 0.5, 9);
            let mut res = Residual::new(&h, WaveModel { omega: h.omega, u });
            let at_truth = res.eval(1.0 / (c * c));
            assert!(at_truth < 1e-24 * h.power(), "c = {c}: r = {at_truth:e}");
            assert!(res.eval(1.2 / (c * c)) > 1e3 * at_truth.max(1e-30));
        }
    }

    #[test]
    fn negative_and_zero_eta_are_the_continuation() {
        let model = WaveModel {
            omega: 7.0,
            u: 25.0,
        };
        let x = [-4.0, -1.0, 0.5, 3.0];
        let (mut a, mut b, mut z) = (Basis::default(), Basis::default(), Basis::default());
        model.basis(1e-16, &x, 5, &mut a);
        model.basis(-1e-16, &x, 5, &mut b);
        model.basis(0.0, &x, 5, &mut z);
        for k in 0..5 {
            for (j, &xj) in x.iter().enumerate() {
                assert!((a.c[k][j] - 1.0).abs() < 1e-9 && (b.c[k][j] - 1.0).abs() < 1e-9);
                assert!((a.s[k][j] - xj).abs() < 1e-9 && (b.s[k][j] - xj).abs() < 1e-9);
                assert_eq!((z.c[k][j], z.s[k][j]), (1.0, xj));
            }
        }
        // η < 0: cosh and sinh, against the closed forms.
        let eta: f64 = -4e-5;
        model.basis(eta, &x, 5, &mut b);
        let den = 1.0 - 25.0f64.powi(2) * eta;
        for k in 1..=5 {
            let tau = k as f64 * 7.0 * (-eta).sqrt() / den;
            for (j, &xj) in x.iter().enumerate() {
                assert!((b.c[k - 1][j] - (tau * xj).cosh()).abs() < 1e-12);
                assert!((b.s[k - 1][j] - (tau * xj).sinh() / tau).abs() < 1e-12);
            }
        }
    }

    #[test]
    fn profile_interval_brackets_the_maximum() {
        let c = 500.0;
        let mut h = harmonics_of(c, 20.0, 0.5, 9);
        // Deterministic pseudo-noise.
        for (k, row) in h.sk.iter_mut().enumerate() {
            for (j, z) in row.iter_mut().enumerate() {
                let a = ((k * 31 + j * 17) as f64).sin() * 1e-3;
                let b = ((k * 13 + j * 29) as f64).cos() * 1e-3;
                *z += C64::new(a, b);
            }
        }
        let mut res = reflecting(&h);
        let lik = likelihood(&mut res, eta_grid(1e-4, 200));
        let (lo, hi) = (lik.eta_lo.unwrap(), lik.eta_hi.unwrap());
        assert!(lo < lik.eta_hat && lik.eta_hat < hi);
        assert!(lo < 1.0 / (c * c) && 1.0 / (c * c) < hi, "{lo} {hi}");
        for e in [lo, hi] {
            let d = lik.delta_chi2(res.eval(e));
            assert!((d - CHI2_90).abs() < 1e-6, "{d}");
        }
    }

    /// White area errors are independent (1 sample); errors averaged over
    /// 5 neighbouring positions are shared by 5 (the integrated
    /// correlation time of a w-point moving average is w), over 28 by 28,
    /// though on 40 cm the fit takes half of what a window sees of those.
    #[test]
    fn the_correlation_time_counts_the_positions_sharing_an_error() {
        use rand::SeedableRng;
        use rand_distr::{Distribution, StandardNormal};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        for (width, lo, hi) in [(1usize, 1.0, 1.3), (5, 4.0, 6.0), (28, 23.0, 33.0)] {
            let mut h = harmonics_of(500.0, 20.0, 0.5, 4);
            let n = 401;
            h.x = (0..n).map(|j| -20.0 + 0.1 * j as f64).collect();
            h.s0 = vec![4.0; n];
            let mut taus = Vec::new();
            for _ in 0..5 {
                h.sk = (1..=4)
                    .map(|k| {
                        let white: Vec<C64> = (0..n + width)
                            .map(|_| {
                                let (a, b): (f64, f64) = (
                                    StandardNormal.sample(&mut rng),
                                    StandardNormal.sample(&mut rng),
                                );
                                C64::new(a, b) * 1e-3
                            })
                            .collect();
                        h.x.iter()
                            .enumerate()
                            .map(|(j, &x)| {
                                C64::from_polar(0.1 / k as f64, -(k as f64) * h.omega * x / 520.0)
                                    + white[j..j + width].iter().sum::<C64>() / width as f64
                            })
                            .collect()
                    })
                    .collect();
                let mut res = reflecting(&h);
                let lik = likelihood(&mut res, eta_grid(1e-4, 200));
                taus.push(correlation_time(&mut res, &lik));
            }
            let mean = taus.iter().sum::<f64>() / taus.len() as f64;
            assert!((lo..=hi).contains(&mean), "width {width}: {taus:?}");
        }
    }
}
