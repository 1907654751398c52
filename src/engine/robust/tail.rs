//! The harmonics the phases cannot resolve. N equally spaced phases give
//! harmonics up to K = floor((N-1)/2); the rest of the area signal is folded
//! into those bins (harmonic m lands in bin m mod N, or conjugated in
//! N - m mod N), and the flow's own harmonics above K are simply missing.
//! A steep pulse makes both matter: its aliased harmonics carry large spatial
//! gradients that the momentum balance reads as flow at the wrong frequency.
//! The band accounts for them by extrapolating the measured area spectrum
//! (a power law through its upper, significant bins) and drawing random
//! waves of that size.

use super::wave::Harmonics;

/// Amplitude exponents p in |S_m| ~ m^-p allowed for the extrapolation:
/// no flatter than a pulse with a kink, no steeper than a smooth one.
const P_MIN: f64 = 1.5;
const P_MAX: f64 = 2.0;
/// Default exponent when too few upper bins rise above the noise.
const P_DEFAULT: f64 = 4.0;

/// Real amplitudes (of cos/sin) of the unresolved harmonics m = K+1..=m_max,
/// in the tube (before the temporal window).
#[derive(Debug, Clone)]
pub struct Tail {
    pub first: usize,
    /// Spatial mean amplitude of S_m, cm².
    pub area: Vec<f64>,
    /// Amplitude of the flow's harmonic m, cm³/s.
    pub flow: Vec<f64>,
}

impl Tail {
    pub fn harmonics(&self) -> impl Iterator<Item = (usize, f64, f64)> + '_ {
        (self.first..)
            .zip(self.area.iter().zip(&self.flow))
            .map(|(m, (&a, &q))| (m, a, q))
    }

    /// RMS over a cycle of the missing flow harmonics, cm³/s.
    pub fn flow_rms(&self) -> f64 {
        (self.flow.iter().map(|q| 0.5 * q * q).sum::<f64>()).sqrt()
    }
}

/// The tail from the measured harmonics, the noise per sample and the fitted
/// flow's Fourier coefficients θ = (β_1, γ_1, ...).
pub fn estimate(h: &Harmonics, sigma: f64, theta: &[f64], m_max: usize) -> Tail {
    let k_max = h.count();
    let noise = sigma * sigma / h.phases as f64;
    let j = h.x.len().max(1) as f64;
    // Debiased spatial mean power per bin, and which bins stand above the noise.
    let power: Vec<f64> =
        h.sk.iter()
            .map(|row| row.iter().map(|z| z.norm_sqr()).sum::<f64>() / j)
            .collect();
    let amp: Vec<f64> = power
        .iter()
        .map(|p| 2.0 * (p - noise).max(0.0).sqrt())
        .collect();
    let significant = |k: usize| power[k - 1] > 3.0 * noise && amp[k - 1] > 0.0;
    // The tube's own amplitudes: the window's gain undone (the spectrum is
    // extrapolated, and compared with the flow's, before the window).
    let amp: Vec<f64> = amp
        .iter()
        .enumerate()
        .map(|(i, a)| a / h.gain(i + 1))
        .collect();
    let upper: Vec<usize> = (k_max.div_ceil(2).max(2)..=k_max)
        .filter(|&k| significant(k))
        .collect();
    let flow_amp = |k: usize| {
        let i = 2 * (k - 1);
        theta
            .get(i..i + 2)
            .map_or(0.0, |p| (p[0] * p[0] + p[1] * p[1]).sqrt())
    };
    let all: Vec<usize> = (1..=k_max).filter(|&k| significant(k)).collect();
    let ratio_over = |ks: &[usize]| {
        let (q, s) = ks.iter().fold((0.0, 0.0), |(q, s), &k| {
            (q + flow_amp(k).powi(2), s + amp[k - 1].powi(2))
        });
        (s > 0.0).then(|| (q / s).sqrt())
    };
    let rho = ratio_over(&upper)
        .or_else(|| ratio_over(&all))
        .unwrap_or(0.0);
    let first = k_max + 1;
    let empty = Tail {
        first,
        area: Vec::new(),
        flow: Vec::new(),
    };
    let (log_a0, p) = if upper.len() >= 2 {
        let pts: Vec<(f64, f64)> = upper
            .iter()
            .map(|&k| ((k as f64).ln(), amp[k - 1].ln()))
            .collect();
        let n = pts.len() as f64;
        let (mx, my) = pts
            .iter()
            .fold((0.0, 0.0), |(a, b), (x, y)| (a + x / n, b + y / n));
        let (sxy, sxx) = pts.iter().fold((0.0, 0.0), |(a, b), (x, y)| {
            (a + (x - mx) * (y - my), b + (x - mx) * (x - mx))
        });
        let p = if sxx > 0.0 { -sxy / sxx } else { P_DEFAULT };
        let p = p.clamp(P_MIN, P_MAX);
        (my + p * mx, p)
    } else if let Some(&k) = all.last() {
        (amp[k - 1].ln() + P_DEFAULT * (k as f64).ln(), P_DEFAULT)
    } else {
        return empty;
    };
    let area: Vec<f64> = (first..=m_max.max(k_max))
        .map(|m| (log_a0 - p * (m as f64).ln()).exp())
        .collect();
    let flow = area.iter().map(|a| rho * a).collect();
    Tail { first, area, flow }
}

/// The bin (1..=k_bins) harmonic m falls into at N equally spaced phases,
/// and whether it arrives conjugated; None for the bins not kept.
pub fn bin_of(m: usize, phases: usize, k_bins: usize) -> Option<(usize, bool)> {
    let r = m % phases;
    if (1..=k_bins).contains(&r) {
        Some((r, false))
    } else if r != 0 && (1..=k_bins).contains(&(phases - r)) {
        Some((phases - r, true))
    } else {
        None
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn folding_follows_the_sampling() {
        // 10 phases keep bins 1-4: 6 -> conj 4, 9 -> conj 1, 11 -> 1, 5 and 10 are lost.
        assert_eq!(bin_of(6, 10, 4), Some((4, true)));
        assert_eq!(bin_of(9, 10, 4), Some((1, true)));
        assert_eq!(bin_of(11, 10, 4), Some((1, false)));
        assert_eq!(bin_of(5, 10, 4), None);
        assert_eq!(bin_of(10, 10, 4), None);
        // A sampled cosine at harmonic 7 of 10 phases equals one at harmonic 3.
        let n = 10;
        for i in 0..n {
            let t = i as f64 / n as f64 * std::f64::consts::TAU;
            assert!(((7.0 * t + 0.3).cos() - (3.0 * t - 0.3).cos()).abs() < 1e-12);
        }
    }
}
