//! The harmonics the phases cannot resolve. N equally spaced phases give
//! harmonics up to K = floor((N-1)/2); the rest of the area signal is folded
//! into those bins (harmonic m lands in bin m mod N, or conjugated in
//! N - m mod N), and the flow's own harmonics above K are simply missing.
//! A steep pulse makes both matter: its aliased harmonics carry large spatial
//! gradients that the momentum balance reads as flow at the wrong frequency.
//! The band accounts for them by extrapolating the measured area spectrum
//! and the fitted flow's (a power law through the upper, significant bins)
//! and drawing random waves of that size.

use super::model::Harmonics;

/// Amplitude exponents p in |S_m| ~ m^-p allowed for the extrapolation:
/// no flatter than a pulse with a kink, no steeper than a smooth one.
const P_MIN: f64 = 1.5;
const P_MAX: f64 = 2.0;
/// Default exponent when too few upper bins rise above the noise.
const P_DEFAULT: f64 = 4.0;
/// The window's least gain at the last bin for its being in the noise to
/// bound the spectrum beyond it.
const SEEN_GAIN: f64 = 0.3;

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
    let Some(mut area_law) = PowerLaw::through(&upper, &all, |k| amp[k - 1]) else {
        return empty;
    };
    // A spectrum that has fallen into the noise by the last bin is steeper
    // there than the law's clamp allows (a smooth pulse of three harmonics
    // at 10 phases): the law is steepened from the last significant bin to
    // pass below the noise at the last bin, where the window leaves enough
    // of it to tell.
    let top_gain = h.gain(k_max).abs();
    if let Some(&last) = all.last()
        && last < k_max
        && !significant(k_max)
        && top_gain >= SEEN_GAIN
    {
        let ceiling = 2.0 * (2.0 * noise).sqrt() / top_gain;
        area_law = area_law.below(last, amp[last - 1], k_max, ceiling);
    }
    // The flow's own spectrum, extrapolated alike. A reflected wave makes
    // the flow per area differ from harmonic to harmonic (a standing wave:
    // at 8 m/s over 25 cm the physiological pulse's ratio is 560 cm/s at
    // harmonic 2 and 1,430 at 6), so one ratio times the area's tail can
    // miss half the flow's; the larger of the two is kept. The flow's
    // envelope is fitted through every significant bin: two or three upper
    // bins alone follow the pulse's dips (its harmonic 4 lies at half the
    // envelope).
    let flow_law = PowerLaw::through(&all, &all, flow_amp);
    let ms = first..=m_max.max(k_max);
    let area: Vec<f64> = ms.clone().map(|m| area_law.at(m)).collect();
    let flow = ms
        .zip(&area)
        .map(|(m, a)| (rho * a).max(flow_law.as_ref().map_or(0.0, |l| l.at(m))))
        .collect();
    Tail { first, area, flow }
}

/// |a_m| = exp(log_a0) m^-p.
struct PowerLaw {
    log_a0: f64,
    p: f64,
}

impl PowerLaw {
    /// Least squares in log-log through the upper bins (p clamped to
    /// [P_MIN, P_MAX]); with fewer than two of them, P_DEFAULT from the
    /// last significant bin.
    fn through(upper: &[usize], all: &[usize], amp: impl Fn(usize) -> f64) -> Option<Self> {
        let upper: Vec<usize> = upper.iter().copied().filter(|&k| amp(k) > 0.0).collect();
        if upper.len() >= 2 {
            let pts: Vec<(f64, f64)> = upper
                .iter()
                .map(|&k| ((k as f64).ln(), amp(k).ln()))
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
            Some(Self {
                log_a0: my + p * mx,
                p,
            })
        } else {
            let k = *all.iter().rev().find(|&&k| amp(k) > 0.0)?;
            Some(Self {
                log_a0: amp(k).ln() + P_DEFAULT * (k as f64).ln(),
                p: P_DEFAULT,
            })
        }
    }

    fn at(&self, m: usize) -> f64 {
        (self.log_a0 - self.p * (m as f64).ln()).exp()
    }

    /// This law, or one through `amp` at bin `from` steep enough to be at
    /// most `ceiling` at bin `to` (> from), whichever is lower there.
    fn below(self, from: usize, amp: f64, to: usize, ceiling: f64) -> Self {
        if self.at(to) <= ceiling || amp <= ceiling || ceiling <= 0.0 {
            return self;
        }
        let p = (amp / ceiling).ln() / (to as f64 / from as f64).ln();
        Self {
            log_a0: amp.ln() + p * (from as f64).ln(),
            p,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::engine::window::TemporalWindow;
    use nalgebra::Complex;

    /// Bins 1..=bins of `phases` instantaneous phases, each of amplitude
    /// `area(k)` at every one of 11 positions.
    fn flat_bins(phases: usize, bins: usize, area: impl Fn(usize) -> f64) -> Harmonics {
        let x: Vec<f64> = (0..11).map(|j| j as f64 - 5.0).collect();
        Harmonics {
            omega: std::f64::consts::TAU,
            phases,
            s0: vec![4.0; x.len()],
            sk: (1..=bins)
                .map(|k| vec![Complex::new(area(k), 0.0); x.len()])
                .collect(),
            errors: super::super::covariance::AreaErrors::white(x.len()),
            x,
            center: 12.5,
            window: TemporalWindow::instant(1.0),
            phase_bins: bins,
        }
    }

    /// A standing wave makes the flow per area grow with the harmonic: an
    /// area spectrum falling as m^-2.5 beside a flow falling as m^-1.5
    /// (ratio 1000 m cm/s). The missing flow is the flow's own power law,
    /// not the area's tail times the ratio of the resolved bins (which
    /// gives 58 % of it at harmonic 5 and less beyond).
    #[test]
    fn the_missing_flow_follows_the_flow_spectrum_when_the_ratio_drifts() {
        let (phases, bins) = (10, 4);
        let area = |k: usize| 0.05 * (k as f64).powf(-2.5);
        let flow = |k: usize| 100.0 * (k as f64).powf(-1.5);
        let h = flat_bins(phases, bins, area);
        let theta: Vec<f64> = (1..=bins).flat_map(|k| [flow(k), 0.0]).collect();
        let tail = estimate(&h, 1e-6, &theta, 2 * phases);
        assert_eq!(tail.first, 5);
        for (m, _, q) in tail.harmonics() {
            assert!(
                (q / flow(m) - 1.0).abs() < 1e-6,
                "harmonic {m}: {q} against {}",
                flow(m)
            );
        }
        // The area's tail is the area's: no flatter than m^-2 from the
        // upper bins' line.
        let (m, a, _) = tail.harmonics().next().unwrap();
        assert!(a < 2.0 * area(4) && a > 2.0 * area(m), "{a}");
    }

    /// A smooth pulse of three harmonics at 10 phases: bin 4 is in the
    /// noise, so the tail beyond it must be too (the clamped law alone,
    /// m^-2 from bins 2 and 3, would put harmonic 5 at 36 % of harmonic 3
    /// and drop bins from the wave-speed fit for aliases that are not
    /// there).
    #[test]
    fn a_spectrum_that_ends_in_the_noise_keeps_its_tail_there() {
        let (phases, bins, sigma) = (10, 4, 1e-3);
        let area = |k: usize| {
            if k < 4 {
                0.05 * (k as f64).powi(-2)
            } else {
                0.0
            }
        };
        let h = flat_bins(phases, bins, area);
        let tail = estimate(&h, sigma, &[], 2 * phases);
        // Bin 4's amplitude at the significance threshold (3 noise powers).
        let ceiling = 2.0 * (2.0 * sigma * sigma / phases as f64).sqrt();
        let clamped = |m: usize| 2.0 * area(3) * (3.0 / m as f64).powi(2);
        for (m, a, _) in tail.harmonics() {
            assert!(a < ceiling, "harmonic {m}: {a} above the noise {ceiling}");
            assert!(
                a < 0.05 * clamped(m),
                "harmonic {m}: {a} against {}",
                clamped(m)
            );
        }
    }
}
