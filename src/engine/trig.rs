//! Least-squares trigonometric fit of S in time with H harmonics of the
//! heart rate: S, S_t and S_tt become analytic and periodic.

use nalgebra::DMatrix;
use serde::{Deserialize, Serialize};

use super::error::InputError;

/// Basis of the fit: index 0 is the constant, 2k-1 is cos(k w t), 2k is sin(k w t).
#[derive(Debug, Clone, Copy)]
pub struct TrigBasis {
    pub harmonics: usize,
    pub omega: f64,
}

impl TrigBasis {
    pub fn new(harmonics: usize, period_s: f64) -> Self {
        Self {
            harmonics,
            omega: 2.0 * std::f64::consts::PI / period_s,
        }
    }

    pub fn len(&self) -> usize {
        2 * self.harmonics + 1
    }

    pub fn is_empty(&self) -> bool {
        false
    }

    /// Values of the basis functions and of their first and second time
    /// derivatives at time `t` (seconds), written into the three slices.
    pub fn eval(&self, t: f64, v: &mut [f64], d1: &mut [f64], d2: &mut [f64]) {
        v[0] = 1.0;
        d1[0] = 0.0;
        d2[0] = 0.0;
        let (s1, c1) = (self.omega * t).sin_cos();
        // cos/sin of k w t by the angle-addition recurrence: one sin_cos per time.
        let (mut ck, mut sk) = (1.0, 0.0);
        for k in 1..=self.harmonics {
            (ck, sk) = (ck * c1 - sk * s1, sk * c1 + ck * s1);
            let w = k as f64 * self.omega;
            v[2 * k - 1] = ck;
            v[2 * k] = sk;
            d1[2 * k - 1] = -w * sk;
            d1[2 * k] = w * ck;
            d2[2 * k - 1] = -w * w * ck;
            d2[2 * k] = -w * w * sk;
        }
    }
}

/// The fitted coefficients at every table position, and the fit's misfit.
#[derive(Debug, Clone)]
pub struct TrigFit {
    pub basis: TrigBasis,
    /// `coeffs[m][j]`: coefficient of basis function m at position j.
    pub coeffs: Vec<Vec<f64>>,
    /// RMS of (data - fit) over all samples, cm².
    pub residual_rms_cm2: f64,
    /// RMS of the pulsatile part of the fit (all harmonics k >= 1), cm².
    pub pulsatile_rms_cm2: f64,
}

/// Fits every column (position) of `areas[i][j]` sampled at `times_s[i]`.
pub fn fit(basis: TrigBasis, times_s: &[f64], areas: &[Vec<f64>]) -> Result<TrigFit, InputError> {
    let n = times_s.len();
    let m = basis.len();
    let nx = areas.first().map_or(0, Vec::len);
    let mut design = DMatrix::<f64>::zeros(n, m);
    let (mut v, mut d1, mut d2) = (vec![0.0; m], vec![0.0; m], vec![0.0; m]);
    for (i, &t) in times_s.iter().enumerate() {
        basis.eval(t, &mut v, &mut d1, &mut d2);
        for (k, &b) in v.iter().enumerate() {
            design[(i, k)] = b;
        }
    }
    let svd = design.clone().svd(true, true);
    let smax = svd.singular_values.max();
    let smin = svd.singular_values.min();
    if smin.is_nan() || smin <= 1e-8 * smax {
        return Err(InputError::new(
            "phases",
            format!(
                "the phases cannot determine {} harmonics (they are too unevenly spread over the cycle)",
                basis.harmonics
            ),
        ));
    }
    let pinv = svd
        .pseudo_inverse(1e-12 * smax)
        .map_err(|e| InputError::new("phases", format!("trigonometric fit failed: {e}")))?;
    let data = DMatrix::from_fn(n, nx, |i, j| areas[i][j]);
    let c = &pinv * &data;
    let resid = &data - &design * &c;
    let residual_rms_cm2 = (resid.norm_squared() / (n * nx).max(1) as f64).sqrt();
    let mut pulsatile = c.clone();
    pulsatile.row_mut(0).fill(0.0);
    let pulsatile_rms_cm2 = ((&design * &pulsatile).norm_squared() / (n * nx).max(1) as f64).sqrt();
    let coeffs = (0..m).map(|k| c.row(k).iter().copied().collect()).collect();
    Ok(TrigFit {
        basis,
        coeffs,
        residual_rms_cm2,
        pulsatile_rms_cm2,
    })
}

/// Where the paper method's number of harmonics came from.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum HarmonicsSource {
    /// options.harmonics.
    #[default]
    Options,
    /// [`choose_harmonics`], options.harmonics being null.
    Data,
}

/// The harmonics a fit uses and where their number came from. Chosen from
/// the data ([`choose_harmonics`]): the highest harmonic whose signal,
/// averaged over the positions, carries at least the noise of its own
/// estimate (including it then lowers the error more than its noise adds),
/// up to the most the phases resolve.
#[derive(Debug, Clone, PartialEq)]
pub struct Harmonics {
    pub count: usize,
    pub source: HarmonicsSource,
    /// Signal-to-noise power ratio of each resolved harmonic (1, 2, ...);
    /// empty when the options gave them or the positions are too few to
    /// measure the noise.
    pub snr: Vec<f64>,
}

/// Below this signal-to-noise power ratio a harmonic is left out.
pub const MIN_HARMONIC_SNR: f64 = 1.0;
/// Power, relative to the strongest harmonic's, below which a harmonic is nil.
const MIN_RELATIVE_POWER: f64 = 1e-12;
/// Positions needed to measure the noise from second differences.
const MIN_NOISE_POSITIONS: usize = 5;

/// The most harmonics `phases` phases resolve (the Nyquist term left out).
pub fn max_harmonics(phases: usize, cap: usize) -> usize {
    (phases.saturating_sub(1) / 2).min(cap)
}

/// Chooses the harmonics of the fit from the data. Each harmonic's
/// coefficients are fitted at every position; their second differences
/// along the segment remove the signal (a wave changes little over a few
/// millimetres) and leave the noise, 6 times its variance per component for
/// noise independent between positions. A harmonic's signal power is its
/// mean squared coefficient less that noise; the highest harmonic with
/// signal at least `MIN_HARMONIC_SNR` times its estimate's noise is the
/// choice (the ones below it are kept even if weak: their estimates are
/// unbiased). Too few positions to measure the noise: every resolved one.
pub fn choose_harmonics(
    times_s: &[f64],
    period_s: f64,
    areas: &[Vec<f64>],
    cap: usize,
) -> Result<Harmonics, InputError> {
    let top = max_harmonics(times_s.len(), cap);
    let positions = areas.first().map_or(0, Vec::len);
    if top == 0 || positions < MIN_NOISE_POSITIONS {
        return Ok(Harmonics {
            count: top.max(1),
            source: HarmonicsSource::Data,
            snr: Vec::new(),
        });
    }
    let f = fit(TrigBasis::new(top, period_s), times_s, areas)?;
    let parts: Vec<(f64, f64)> = (1..=top)
        .map(|k| harmonic_snr(&f.coeffs[2 * k - 1], &f.coeffs[2 * k]))
        .collect();
    // Below a millionth of the strongest harmonic's amplitude is round-off,
    // not signal, whatever its ratio to a round-off noise.
    let floor = MIN_RELATIVE_POWER * parts.iter().map(|p| p.0).fold(0.0, f64::max);
    let snr: Vec<f64> = parts
        .iter()
        .map(|&(signal, r)| if signal > floor { r } else { 0.0 })
        .collect();
    let count = snr
        .iter()
        .rposition(|&r| r >= MIN_HARMONIC_SNR)
        .map_or(1, |i| i + 1);
    Ok(Harmonics {
        count,
        source: HarmonicsSource::Data,
        snr,
    })
}

/// Signal power and signal-to-noise power ratio of one harmonic from its
/// cosine and sine coefficients along the segment.
fn harmonic_snr(a: &[f64], b: &[f64]) -> (f64, f64) {
    let n = a.len();
    let power = (0..n).map(|i| a[i] * a[i] + b[i] * b[i]).sum::<f64>() / n as f64;
    let second = |c: &[f64], i: usize| c[i + 2] - 2.0 * c[i + 1] + c[i];
    let rough = (0..n - 2)
        .map(|i| second(a, i).powi(2) + second(b, i).powi(2))
        .sum::<f64>()
        / (n - 2) as f64;
    // Per component: E[d^2] = 6 v; the power holds 2 v of noise.
    let noise = 2.0 * rough / 12.0;
    let signal = (power - noise).max(0.0);
    let ratio = if noise > 0.0 {
        signal / noise
    } else if signal > 0.0 {
        f64::INFINITY
    } else {
        0.0
    };
    (signal, ratio)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn recovers_a_trigonometric_polynomial_and_its_derivatives() {
        let period = 0.8;
        let basis = TrigBasis::new(3, period);
        let w = basis.omega;
        let f = |t: f64| {
            5.0 + 0.3 * (w * t).cos() - 0.2 * (2.0 * w * t).sin() + 0.05 * (3.0 * w * t).cos()
        };
        let ft = |t: f64| {
            -0.3 * w * (w * t).sin()
                - 0.4 * w * (2.0 * w * t).cos()
                - 0.15 * w * (3.0 * w * t).sin()
        };
        let times: Vec<f64> = (0..10).map(|i| i as f64 * period / 10.0).collect();
        let areas: Vec<Vec<f64>> = times.iter().map(|&t| vec![f(t), 2.0 * f(t)]).collect();
        let fit = fit(basis, &times, &areas).unwrap();
        assert!(fit.residual_rms_cm2 < 1e-12);
        let m = basis.len();
        let (mut v, mut d1, mut d2) = (vec![0.0; m], vec![0.0; m], vec![0.0; m]);
        for t in [0.013, 0.31, 0.77] {
            basis.eval(t, &mut v, &mut d1, &mut d2);
            let s: f64 = (0..m).map(|k| fit.coeffs[k][1] * v[k]).sum();
            let st: f64 = (0..m).map(|k| fit.coeffs[k][0] * d1[k]).sum();
            assert!((s - 2.0 * f(t)).abs() < 1e-12);
            assert!((st - ft(t)).abs() < 1e-10);
        }
    }

    #[test]
    fn clustered_phases_are_refused() {
        let basis = TrigBasis::new(3, 1.0);
        let times: Vec<f64> = (0..7).map(|i| i as f64 * 1e-9).collect();
        let areas = vec![vec![1.0]; 7];
        let err = fit(basis, &times, &areas).unwrap_err();
        assert_eq!(err.field, "phases");
    }

    /// A travelling wave of harmonics 1-5 (amplitudes 0.3 down to 0.05 cm²)
    /// and a weak sixth (0.002 cm²), with white noise of 0.01 cm² on 20
    /// phases: an estimate's noise power is 4 sigma^2 / N = 2e-5 cm^4, so
    /// harmonic 5 stands 125 times above it and 6 at a fifth of it.
    fn wave_table(sigma: f64, positions: usize) -> (Vec<f64>, Vec<Vec<f64>>) {
        use rand::SeedableRng;
        use rand_distr::{Distribution, Normal};
        let (n, period, c) = (20, 1.0, 500.0);
        let w = 2.0 * std::f64::consts::PI / period;
        let amp = [0.3, 0.2, 0.12, 0.08, 0.05, 0.002];
        let times: Vec<f64> = (0..n).map(|i| i as f64 * period / n as f64).collect();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        let noise = Normal::new(0.0, sigma.max(1e-300)).unwrap();
        let areas = times
            .iter()
            .map(|&t| {
                (0..positions)
                    .map(|j| {
                        let x = j as f64 * 0.1;
                        let s: f64 = amp
                            .iter()
                            .enumerate()
                            .map(|(k, a)| {
                                let kw = (k + 1) as f64 * w;
                                a * (kw * (t - x / c)).cos()
                            })
                            .sum();
                        4.0 + s
                            + if sigma > 0.0 {
                                noise.sample(&mut rng)
                            } else {
                                0.0
                            }
                    })
                    .collect()
            })
            .collect();
        (times, areas)
    }

    #[test]
    fn the_harmonics_chosen_are_those_above_the_noise() {
        let (times, areas) = wave_table(0.01, 101);
        let c = choose_harmonics(&times, 1.0, &areas, 32).unwrap();
        assert_eq!(c.count, 5, "{:?}", c.snr);
        assert_eq!(c.snr.len(), 9);
        // The strong harmonics' ratios are near their true values
        // (A^2 / 2e-5: 4500, 2000, 720, 320, 125), the rest near zero.
        for (k, truth) in [4500.0, 2000.0, 720.0, 320.0, 125.0].iter().enumerate() {
            let r = c.snr[k] / truth;
            assert!((0.7..1.4).contains(&r), "harmonic {}: {:?}", k + 1, c.snr);
        }
        assert!(
            c.snr[6..].iter().all(|&r| r < MIN_HARMONIC_SNR),
            "{:?}",
            c.snr
        );
    }

    #[test]
    fn noise_free_tables_keep_every_resolved_harmonic_and_few_positions_too() {
        let (times, areas) = wave_table(0.0, 101);
        let c = choose_harmonics(&times, 1.0, &areas, 32).unwrap();
        // Harmonics 7-9 are absent, but so is the noise: 6 (0.002 cm²) is
        // the last one with signal.
        assert_eq!(c.count, 6, "{:?}", c.snr);
        let (times, areas) = wave_table(0.01, 4);
        let c = choose_harmonics(&times, 1.0, &areas, 32).unwrap();
        assert_eq!((c.count, c.snr.len()), (9, 0));
        assert_eq!(max_harmonics(20, 32), 9);
        assert_eq!(max_harmonics(21, 32), 10);
        assert_eq!(max_harmonics(100, 32), 32);
    }
}
