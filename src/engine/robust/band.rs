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
use super::super::window::TemporalWindow;
use super::covariance::AreaErrors;
use super::flow::{FieldScratch, SecondOrder};
use super::model::bin_of;
use super::pulsatile::{Fitted, FlowInput, FlowSetup, MeanFlowDraw, curves_of, flow_at};
use super::speed::{EtaDraw, SpeedEstimate};
use super::tail::Tail;
use super::wave::Residual;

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
            let (bin, conj) = bin_of(m, h.phases, h.count())?;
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

/// The reported estimate the band is drawn around.
pub(crate) struct Reported<'a> {
    pub speed: &'a SpeedEstimate,
    pub fitted: &'a Fitted,
    pub tail: &'a Tail,
    pub second: Option<&'a SecondOrder>,
    /// The reported flow's θ: every draw's warm start.
    pub theta: &'a [f64],
    pub centers: Centers<'a>,
}

/// The bootstrap's random streams, each of its own so that one kind of draw
/// does not shift another: normal numbers; the uniform ones of η and the
/// mean flow; the window's shape and width.
struct Streams {
    normal: ChaCha8Rng,
    uniform: ChaCha8Rng,
    window: ChaCha8Rng,
}

impl Streams {
    fn new(seed: u64) -> Self {
        Self {
            normal: ChaCha8Rng::seed_from_u64(seed),
            uniform: ChaCha8Rng::seed_from_u64(seed ^ 0x9e37_79b9_7f4a_7c15),
            window: ChaCha8Rng::seed_from_u64(seed ^ 0x5851_f42d_4c95_7f2d),
        }
    }

    fn gauss(&mut self) -> f64 {
        StandardNormal.sample(&mut self.normal)
    }

    fn uniform(&mut self) -> f64 {
        StandardUniform.sample(&mut self.uniform)
    }
}

/// One draw's inputs to the flow fit, overwritten every draw.
struct Draw {
    eta: f64,
    mean: f64,
    gains: Vec<f64>,
    sk: Vec<Vec<C64>>,
    s0: Vec<f64>,
    /// The missing flow harmonics at the output times.
    missing: Vec<f64>,
    /// Scratch for the noise along the segment.
    re: Vec<f64>,
    im: Vec<f64>,
}

impl Draw {
    fn new(setup: &FlowSetup, fitted: &Fitted, positions: usize) -> Self {
        Self {
            eta: 0.0,
            mean: 0.0,
            gains: setup.gains.clone(),
            sk: fitted.sk.clone(),
            s0: fitted.s0.clone(),
            missing: vec![0.0; setup.output.t.len()],
            re: vec![0.0; positions],
            im: vec![0.0; positions],
        }
    }
}

/// How every draw departs from the reported fit: η, the mean flow and the
/// window drawn from their priors, the area noise, the unresolved waves and
/// the missing flow harmonics.
struct Perturbation<'a> {
    eta: &'a EtaDraw,
    mean_flow: MeanFlowDraw,
    window: TemporalWindow,
    width_scale: [f64; 2],
    /// The noise sd of a harmonic's real and imaginary parts, and of the mean.
    sd_k: f64,
    sd_0: f64,
    noise: Noise<'a>,
    waves: Vec<AliasWave>,
    /// Per missing harmonic: its flow sd, and sin and cos at the output times.
    missing_basis: Vec<(f64, Vec<(f64, f64)>)>,
    fitted: &'a Fitted,
}

impl<'a> Perturbation<'a> {
    fn new(setup: &FlowSetup, res: &Residual<'a>, reported: &Reported<'a>) -> Option<Self> {
        let speed = reported.speed;
        let eta = speed.draw.as_ref()?;
        let h = res.h;
        let n = h.phases as f64;
        // Harmonics that disagree beyond their noise (Birge ratio φ) say the
        // model errs; the unresolved part, the model error of the flow, grows
        // with the same factor.
        let inflate = speed.birge_ratio.max(1.0).sqrt();
        let tt = &setup.output;
        let missing_basis = reported
            .tail
            .harmonics()
            .map(|(m, _, q)| {
                let w = m as f64 * tt.omega;
                (
                    inflate * q / 2f64.sqrt(),
                    tt.t.iter().map(|t| (w * t).sin_cos()).collect(),
                )
            })
            .collect();
        Some(Self {
            eta,
            mean_flow: setup.mean_flow_draw,
            window: h.window,
            width_scale: h.window.width_scale_range(),
            // A harmonic's real and imaginary parts each carry σ²/(2N); the mean σ²/N.
            sd_k: speed.noise_cm2 / (2.0 * n).sqrt(),
            sd_0: speed.noise_cm2 / n.sqrt(),
            noise: if h.errors.is_white() {
                Noise::Along(AlongSegment::new(speed.correlation_samples))
            } else {
                Noise::Stated(&h.errors)
            },
            waves: alias_waves(res, eta.center, reported.tail, inflate),
            missing_basis,
            fitted: reported.fitted,
        })
    }

    /// Overwrites `d` with the next draw (the streams' order is part of
    /// the seed's meaning: a band is reproducible from it).
    fn next(&self, streams: &mut Streams, d: &mut Draw) {
        self.window_gains(streams, &mut d.gains);
        let (z, z_model) = (streams.gauss(), streams.gauss());
        let u = streams.uniform();
        d.eta = self.eta.sample(z, z_model, u);
        d.mean = match self.mean_flow {
            MeanFlowDraw::Uniform(lo, hi) => lo + (hi - lo) * streams.uniform(),
            MeanFlowDraw::Normal(m, sd) => m + sd * streams.gauss(),
        };
        self.area_noise(streams, d);
        self.unresolved_waves(streams, d);
        self.missing_harmonics(streams, d);
    }

    /// The window's shape (box to Hann) and, for a default, its width.
    fn window_gains(&self, streams: &mut Streams, gains: &mut [f64]) {
        if self.window.is_instant() {
            return;
        }
        let (u1, u2): (f64, f64) = (
            StandardUniform.sample(&mut streams.window),
            StandardUniform.sample(&mut streams.window),
        );
        let [scale_lo, scale_hi] = self.width_scale;
        let scale = scale_lo + (scale_hi - scale_lo) * u2;
        for (k, g) in gains.iter_mut().enumerate() {
            *g = self.window.gain_scaled(k + 1, scale, u1);
        }
    }

    fn area_noise(&self, streams: &mut Streams, d: &mut Draw) {
        let mut gauss = || streams.gauss();
        for (row, fit_row) in d.sk.iter_mut().zip(&self.fitted.sk) {
            self.noise.draw(self.sd_k, &mut d.re, &mut gauss);
            self.noise.draw(self.sd_k, &mut d.im, &mut gauss);
            for ((v, f), (a, b)) in row.iter_mut().zip(fit_row).zip(d.re.iter().zip(&d.im)) {
                *v = f + C64::new(*a, *b);
            }
        }
        self.noise.draw(self.sd_0, &mut d.re, &mut gauss);
        for ((v, f), e) in d.s0.iter_mut().zip(&self.fitted.s0).zip(&d.re) {
            *v = f + e;
        }
    }

    /// Unresolved waves: each of the two carries half the harmonic's power.
    fn unresolved_waves(&self, streams: &mut Streams, d: &mut Draw) {
        for w in &self.waves {
            let s = 0.25 * w.area;
            let a = C64::new(s * streams.gauss(), s * streams.gauss());
            let b = C64::new(s * streams.gauss(), s * streams.gauss());
            for (v, (f, bk)) in d.sk[w.bin - 1]
                .iter_mut()
                .zip(w.forward.iter().zip(&w.backward))
            {
                let wave = a * f + b * bk;
                *v += if w.conj { wave.conj() } else { wave };
            }
        }
    }

    fn missing_harmonics(&self, streams: &mut Streams, d: &mut Draw) {
        d.missing.iter_mut().for_each(|v| *v = 0.0);
        for (q, sc) in &self.missing_basis {
            let (a, b) = (q * streams.gauss(), q * streams.gauss());
            for (v, (sn, cs)) in d.missing.iter_mut().zip(sc) {
                *v += a * cs + b * sn;
            }
        }
    }
}

/// The draws' curves per output time (inlet, then per reported position),
/// and how many draws gave no flow.
struct Samples {
    inlet: Vec<Vec<f64>>,
    local: Vec<Vec<Vec<f64>>>,
    failed: usize,
}

impl Samples {
    fn new(times: usize, positions: usize, draws: usize) -> Self {
        let inlet: Vec<Vec<f64>> = vec![Vec::with_capacity(draws); times];
        Self {
            local: vec![inlet.clone(); positions],
            inlet,
            failed: 0,
        }
    }

    /// One draw's curves, shifted by `shift` and with the missing harmonics added.
    fn push(&mut self, (q, lf): (Vec<f64>, Vec<Vec<f64>>), shift: f64, missing: &[f64]) {
        for ((acc, v), extra) in self.inlet.iter_mut().zip(q).zip(missing) {
            acc.push(v + shift + extra);
        }
        for (acc_l, l) in self.local.iter_mut().zip(lf) {
            for ((acc, v), extra) in acc_l.iter_mut().zip(l).zip(missing) {
                acc.push(v + shift + extra);
            }
        }
    }

    /// The band about `centers` of `total` draws (None: fewer than 2 gave a flow).
    fn band(&self, centers: &Centers, total: usize) -> Option<Band> {
        let draws = total - self.failed;
        if draws < 2 {
            return None;
        }
        Some(Band {
            inlet: bands(&self.inlet, centers.inlet),
            local: self
                .local
                .iter()
                .zip(centers.local)
                .map(|(l, c)| bands(l, c))
                .collect(),
            draws,
            failed: self.failed,
        })
    }
}

/// The band of `options.bootstrap_draws` draws about the reported fit; None
/// when none are asked for, η has no draw, or fewer than 2 gave a flow.
pub(crate) fn bootstrap(
    setup: &FlowSetup,
    res: &mut Residual,
    reported: &Reported,
    options: &AnalysisOptions,
    scratch: &mut FieldScratch,
) -> Option<Band> {
    if options.bootstrap_draws == 0 {
        return None;
    }
    let perturbation = Perturbation::new(setup, res, reported)?;
    let mut streams = Streams::new(options.bootstrap_seed);
    let mut d = Draw::new(setup, reported.fitted, res.h.x.len());
    let mut samples = Samples::new(
        setup.output.t.len(),
        setup.geo.reports.len(),
        options.bootstrap_draws,
    );
    for _ in 0..options.bootstrap_draws {
        crate::engine::stop::checkpoint();
        perturbation.next(&mut streams, &mut d);
        let input = FlowInput {
            eta: d.eta,
            sk: &d.sk,
            s0: &d.s0,
            second: reported.second,
            mean: d.mean,
            start: Some(reported.theta),
            gains: &d.gains,
        };
        match flow_at(setup, res, &input, scratch) {
            Ok(sol) => samples.push(curves_of(setup, &sol), setup.mean_flow - d.mean, &d.missing),
            Err(_) => samples.failed += 1,
        }
    }
    samples.band(&reported.centers, options.bootstrap_draws)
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
