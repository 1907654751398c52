//! The 5-95 % band of the robust flow: a parametric bootstrap. Every draw
//! takes the fitted model's area harmonics and adds
//! - noise of the estimated size, correlated along the segment as the
//!   table states (see [`super::covariance`]), or else over the residual's
//!   correlation time (errors neighbouring positions share, from the wall
//!   smoother and the resampling, move the flow fit more than white noise
//!   of the same size),
//! - random waves at the harmonics the phases cannot resolve, folded into
//!   the bins as the sampling folds them (sized by [`super::tail`]),
//!
//! and refits the flow at an η drawn from the wave speed's reported
//! (model-error-widened) interval, a mean flow drawn from its prior, and a
//! temporal window's shape drawn from box to Hann (and, for a default
//! window, its width from the range it stands for); the missing flow
//! harmonics are added to the curve. So the band carries the area noise,
//! the uncertainty of c (which dominates it when the data identify c), the
//! mean-flow prior's effect on the pulsatile shape, the window's unknown
//! shape, aliasing and truncation. The band is of the pulsatile part: every draw
//! is recentred on the reported mean flow.

use nalgebra::Complex;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal, StandardUniform};

use super::super::options::AnalysisOptions;
use super::covariance::AreaErrors;
use super::flow::{FieldScratch, SecondOrder};
use super::speed::SpeedEstimate;
use super::tail::{self, Tail};
use super::wave::Residual;
use super::{Fitted, FlowSetup, MeanFlowDraw, curves_of, flow_at};

type C64 = Complex<f64>;

pub(crate) struct Band {
    /// (5 %, 95 %) of the inlet flow and of every local flow, per output time.
    pub inlet: (Vec<f64>, Vec<f64>),
    pub local: Vec<(Vec<f64>, Vec<f64>)>,
    pub draws: usize,
    pub failed: usize,
}

/// The reported curves the band is built around.
pub(crate) struct Centers<'a> {
    pub inlet: &'a [f64],
    pub local: &'a [Vec<f64>],
}

/// Linear-interpolation quantile of sorted values.
fn quantile(sorted: &[f64], p: f64) -> f64 {
    let pos = p * (sorted.len() - 1) as f64;
    let i = (pos.floor() as usize).min(sorted.len() - 1);
    let j = (i + 1).min(sorted.len() - 1);
    sorted[i] + (pos - i as f64) * (sorted[j] - sorted[i])
}

/// Share of a curve's samples allowed outside the band.
const OUTSIDE_ALLOWED: f64 = 0.1;
/// Share of bootstrap curves the widened band must hold.
const CURVES_HELD: f64 = 0.9;

/// Pointwise 5 % and 95 % quantiles of `samples[t][draw]` about `center`,
/// widened by one factor λ >= 1 until 90 % of the bootstrap curves stay
/// inside at all but 10 % of their samples. The errors of a curve are
/// correlated in time, so a pointwise band alone holds whole curves less
/// often than its level suggests.
fn bands(samples: &[Vec<f64>], center: &[f64]) -> (Vec<f64>, Vec<f64>) {
    let (lo, hi): (Vec<f64>, Vec<f64>) = samples
        .iter()
        .zip(center)
        .map(|(v, &c)| {
            let mut v = v.clone();
            v.sort_by(f64::total_cmp);
            (
                (c - quantile(&v, 0.05)).max(0.0),
                (quantile(&v, 0.95) - c).max(0.0),
            )
        })
        .unzip();
    let draws = samples.first().map_or(0, Vec::len);
    let nt = samples.len().saturating_sub(1).max(1);
    // Per draw, the factor that brings all but 10 % of its samples inside.
    let mut need: Vec<f64> = (0..draws)
        .map(|b| {
            let mut r: Vec<f64> = (0..nt)
                .map(|t| {
                    let d = samples[t][b] - center[t];
                    let w = if d < 0.0 { lo[t] } else { hi[t] };
                    if d == 0.0 {
                        0.0
                    } else if w > 0.0 {
                        d.abs() / w
                    } else {
                        f64::INFINITY
                    }
                })
                .collect();
            r.sort_by(f64::total_cmp);
            let keep = ((1.0 - OUTSIDE_ALLOWED) * nt as f64).ceil() as usize;
            r[keep.clamp(1, nt) - 1]
        })
        .collect();
    need.sort_by(f64::total_cmp);
    let lambda = if need.is_empty() {
        1.0
    } else {
        let i = ((CURVES_HELD * need.len() as f64).ceil() as usize).clamp(1, need.len()) - 1;
        need[i].max(1.0)
    };
    let lambda = if lambda.is_finite() { lambda } else { 1.0 };
    (
        center
            .iter()
            .zip(&lo)
            .map(|(c, l)| c - lambda * l)
            .collect(),
        center
            .iter()
            .zip(&hi)
            .map(|(c, h)| c + lambda * h)
            .collect(),
    )
}

/// Unit-variance noise along the segment whose integrated correlation
/// time is `tau` samples: an AR(1) sequence, (1 + ρ)/(1 − ρ) = τ.
#[derive(Debug, Clone, Copy)]
struct AlongSegment {
    rho: f64,
    innovation: f64,
}

impl AlongSegment {
    fn new(tau: f64) -> Self {
        let tau = if tau.is_finite() { tau.max(1.0) } else { 1.0 };
        let rho = (tau - 1.0) / (tau + 1.0);
        Self {
            rho,
            innovation: (1.0 - rho * rho).sqrt(),
        }
    }

    /// Overwrites `out` with one draw, scaled by `sd`.
    fn draw(&self, sd: f64, out: &mut [f64], gauss: &mut impl FnMut() -> f64) {
        let mut e = gauss();
        for (i, v) in out.iter_mut().enumerate() {
            if i > 0 {
                e = self.rho * e + self.innovation * gauss();
            }
            *v = sd * e;
        }
    }
}

/// The noise a draw adds along the segment: the table's stated errors, or
/// (when it states none) the residual's correlation time.
enum Noise<'a> {
    Stated(&'a AreaErrors),
    Along(AlongSegment),
}

impl Noise<'_> {
    fn draw(&self, sd: f64, out: &mut [f64], gauss: &mut impl FnMut() -> f64) {
        match self {
            Noise::Along(a) => a.draw(sd, out, gauss),
            Noise::Stated(e) => {
                e.draw(out, gauss);
                out.iter_mut().for_each(|v| *v *= sd);
            }
        }
    }
}

/// An unresolved harmonic: its bin, whether it arrives conjugated, its
/// amplitude, and its forward and backward waves e^(-iκ₊ m x), e^(iκ₋ m x)
/// at the table's positions.
struct AliasWave {
    bin: usize,
    conj: bool,
    area: f64,
    forward: Vec<C64>,
    backward: Vec<C64>,
}

fn alias_waves(res: &Residual, eta: f64, tail: &Tail, inflate: f64) -> Vec<AliasWave> {
    let h = res.h;
    let c = 1.0 / eta.max(f64::MIN_POSITIVE).sqrt();
    let (u, w) = (res.model.u, res.model.omega);
    tail.harmonics()
        .filter_map(|(m, area, _)| {
            let (bin, conj) = tail::bin_of(m, h.phases, h.count())?;
            let (kp, km) = (m as f64 * w / (c + u), m as f64 * w / (c - u));
            Some(AliasWave {
                bin,
                conj,
                // As the bins see it: through the window.
                area: inflate * area * h.gain(m).abs(),
                forward: h.x.iter().map(|&x| C64::from_polar(1.0, -kp * x)).collect(),
                backward: h.x.iter().map(|&x| C64::from_polar(1.0, km * x)).collect(),
            })
        })
        .collect()
}

#[allow(clippy::too_many_arguments)]
pub(crate) fn bootstrap(
    setup: &FlowSetup,
    res: &mut Residual,
    speed: &SpeedEstimate,
    fitted: &Fitted,
    tail: &Tail,
    second: Option<&SecondOrder>,
    theta: &[f64],
    centers: Centers,
    options: &AnalysisOptions,
    scratch: &mut FieldScratch,
) -> Option<Band> {
    let draw = speed.draw.as_ref()?;
    if options.bootstrap_draws == 0 {
        return None;
    }
    let mut rng = ChaCha8Rng::seed_from_u64(options.bootstrap_seed);
    let h = res.h;
    let n = h.phases as f64;
    // A harmonic's real and imaginary parts each carry σ²/(2N); the mean σ²/N.
    let (sd_k, sd_0) = (
        speed.noise_cm2 / (2.0 * n).sqrt(),
        speed.noise_cm2 / n.sqrt(),
    );
    // Harmonics that disagree beyond their noise (Birge ratio φ) say the
    // model errs; the unresolved part, the model error of the flow, grows
    // with the same factor.
    let inflate = speed.birge_ratio.max(1.0).sqrt();
    let waves = alias_waves(res, draw.center, tail, inflate);
    let tt = &setup.output;
    let nt = tt.t.len();
    let nl = setup.geo.reports.len();
    let mut inlet: Vec<Vec<f64>> = vec![Vec::with_capacity(options.bootstrap_draws); nt];
    let mut local: Vec<Vec<Vec<f64>>> = vec![inlet.clone(); nl];
    let (mut sk, mut s0) = (fitted.sk.clone(), fitted.s0.clone());
    let mut missing = vec![0.0; nt];
    // cos and sin of the missing harmonics at the output times.
    let missing_basis: Vec<(f64, Vec<(f64, f64)>)> = tail
        .harmonics()
        .map(|(m, _, q)| {
            let w = m as f64 * tt.omega;
            (
                inflate * q / 2f64.sqrt(),
                tt.t.iter().map(|t| (w * t).sin_cos()).collect(),
            )
        })
        .collect();
    let mut failed = 0;
    let mut gauss = || -> f64 { StandardNormal.sample(&mut rng) };
    // Uniform draws for the mean flow, from their own stream.
    let mut uniform_rng = ChaCha8Rng::seed_from_u64(options.bootstrap_seed ^ 0x9e37_79b9_7f4a_7c15);
    // The window's shape (box to Hann) and, for a default, its width: drawn
    // from a stream of their own.
    let mut window_rng = ChaCha8Rng::seed_from_u64(options.bootstrap_seed ^ 0x5851_f42d_4c95_7f2d);
    let window = h.window;
    let [scale_lo, scale_hi] = window.width_scale_range();
    let mut gains = setup.gains.clone();
    let along = if h.errors.is_white() {
        Noise::Along(AlongSegment::new(speed.correlation_samples))
    } else {
        Noise::Stated(&h.errors)
    };
    let (mut re, mut im) = (vec![0.0; h.x.len()], vec![0.0; h.x.len()]);
    for _ in 0..options.bootstrap_draws {
        crate::engine::stop::checkpoint();
        if !window.is_instant() {
            let (u1, u2): (f64, f64) = (
                StandardUniform.sample(&mut window_rng),
                StandardUniform.sample(&mut window_rng),
            );
            let scale = scale_lo + (scale_hi - scale_lo) * u2;
            for (k, g) in gains.iter_mut().enumerate() {
                *g = window.gain_scaled(k + 1, scale, u1);
            }
        }
        let (z, z_model) = (gauss(), gauss());
        let u: f64 = StandardUniform.sample(&mut uniform_rng);
        let eta = draw.sample(z, z_model, u);
        let mean = match setup.mean_flow_draw {
            MeanFlowDraw::Uniform(lo, hi) => {
                let u: f64 = StandardUniform.sample(&mut uniform_rng);
                lo + (hi - lo) * u
            }
            MeanFlowDraw::Normal(m, sd) => m + sd * gauss(),
        };
        for (row, fit_row) in sk.iter_mut().zip(&fitted.sk) {
            along.draw(sd_k, &mut re, &mut gauss);
            along.draw(sd_k, &mut im, &mut gauss);
            for ((v, f), (a, b)) in row.iter_mut().zip(fit_row).zip(re.iter().zip(&im)) {
                *v = f + C64::new(*a, *b);
            }
        }
        along.draw(sd_0, &mut re, &mut gauss);
        for ((v, f), e) in s0.iter_mut().zip(&fitted.s0).zip(&re) {
            *v = f + e;
        }
        // Unresolved waves: each of the two carries half the harmonic's power.
        for w in &waves {
            let s = 0.25 * w.area;
            let a = C64::new(s * gauss(), s * gauss());
            let b = C64::new(s * gauss(), s * gauss());
            for (v, (f, bk)) in sk[w.bin - 1]
                .iter_mut()
                .zip(w.forward.iter().zip(&w.backward))
            {
                let wave = a * f + b * bk;
                *v += if w.conj { wave.conj() } else { wave };
            }
        }
        missing.iter_mut().for_each(|v| *v = 0.0);
        for (q, sc) in &missing_basis {
            let (a, b) = (q * gauss(), q * gauss());
            for (v, (sn, cs)) in missing.iter_mut().zip(sc) {
                *v += a * cs + b * sn;
            }
        }
        match flow_at(
            setup,
            res,
            eta,
            &sk,
            &s0,
            second,
            mean,
            Some(theta),
            &gains,
            scratch,
        ) {
            Ok(sol) => {
                let shift = setup.mean_flow - mean;
                let (q, lf) = curves_of(setup, &sol);
                for ((acc, v), extra) in inlet.iter_mut().zip(q).zip(&missing) {
                    acc.push(v + shift + extra);
                }
                for (acc_l, l) in local.iter_mut().zip(lf) {
                    for ((acc, v), extra) in acc_l.iter_mut().zip(l).zip(&missing) {
                        acc.push(v + shift + extra);
                    }
                }
            }
            Err(_) => failed += 1,
        }
    }
    let draws = options.bootstrap_draws - failed;
    if draws < 2 {
        return None;
    }
    Some(Band {
        inlet: bands(&inlet, centers.inlet),
        local: local
            .iter()
            .zip(centers.local)
            .map(|(l, c)| bands(l, c))
            .collect(),
        draws,
        failed,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The drawn noise has unit variance and the integrated correlation
    /// time asked for: the variance of a long block's mean is τ/n.
    #[test]
    fn noise_along_the_segment_has_the_correlation_time_asked_for() {
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let mut gauss = || -> f64 { StandardNormal.sample(&mut rng) };
        for tau in [1.0, 4.0, 9.0] {
            let along = AlongSegment::new(tau);
            let (n, draws) = (400, 2000);
            let mut out = vec![0.0; n];
            let (mut var, mut var_mean) = (0.0, 0.0);
            for _ in 0..draws {
                along.draw(2.0, &mut out, &mut gauss);
                var += out.iter().map(|v| v * v / 4.0).sum::<f64>() / n as f64;
                let m = out.iter().sum::<f64>() / (2.0 * n as f64);
                var_mean += m * m;
            }
            let (var, tau_seen) = (var / draws as f64, var_mean / draws as f64 * n as f64);
            assert!((var - 1.0).abs() < 0.03, "τ {tau}: variance {var}");
            // Block of 400 at τ 9: the edge shortens the sum by about 2τ/n.
            assert!(
                (tau_seen / tau - 1.0).abs() < 0.1,
                "τ {tau}: seen {tau_seen}"
            );
        }
    }
}
