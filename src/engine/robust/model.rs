//! The model the robust method's modules share: the area harmonics per
//! slice, the two-wave basis of docs/method.md section 6 and where a
//! harmonic above the phases' Nyquist bin folds to. A leaf: it uses no
//! other module of the robust method but the covariance of the errors.

use nalgebra::Complex;

use super::super::window::TemporalWindow;
use super::covariance::AreaErrors;

type C64 = Complex<f64>;

/// Area harmonics per slice: S(t, x_j) ≈ s0[j] + Σ_k 2 Re(sk[k-1][j] e^(ikωt)).
#[derive(Debug, Clone)]
pub struct Harmonics {
    pub omega: f64,
    /// Phases per slice (N), which sets the noise of a coefficient: σ²/N.
    pub phases: usize,
    /// Positions relative to `center`, cm.
    pub x: Vec<f64>,
    pub center: f64,
    pub s0: Vec<f64>,
    pub sk: Vec<Vec<C64>>,
    /// The temporal window each phase was seen through: it scales harmonic
    /// m of the tube by its gain before the phases sample it.
    pub window: TemporalWindow,
    /// The bins the phases resolve, ⌊(N-1)/2⌋; `sk` keeps those the window
    /// leaves (see [`TemporalWindow::resolves`]).
    pub phase_bins: usize,
    /// The shape of the area errors' covariance along the segment, as the
    /// table states it (white when it states none).
    pub errors: AreaErrors,
}

impl Harmonics {
    pub fn count(&self) -> usize {
        self.sk.len()
    }

    /// The same harmonics with only the lowest `bins` bins.
    pub fn truncated(&self, bins: usize) -> Self {
        let mut h = self.clone();
        h.sk.truncate(bins.max(1));
        h
    }

    /// The window's nominal gain at harmonic m (any m, aliases included).
    pub fn gain(&self, m: usize) -> f64 {
        self.window.nominal_gain(m)
    }

    /// Σ |S_k(x_j)|² over k >= 1: the pulsatile signal, cm⁴.
    pub fn power(&self) -> f64 {
        self.sk.iter().flatten().map(|z| z.norm_sqr()).sum()
    }
}

/// cos(√w) and sin(√w)/√w for real w of either sign (cosh and sinh/√-w for
/// w < 0), by their series near 0 where the closed forms lose digits.
fn cos_sinc(w: f64) -> (f64, f64) {
    if w.abs() < 1e-3 {
        (
            1.0 - w / 2.0 + w * w / 24.0 - w * w * w / 720.0,
            1.0 - w / 6.0 + w * w / 120.0 - w * w * w / 5040.0,
        )
    } else if w > 0.0 {
        let r = w.sqrt();
        (r.cos(), r.sin() / r)
    } else {
        let r = (-w).sqrt();
        (r.cosh(), r.sinh() / r)
    }
}

/// The two-wave basis of every harmonic at given positions for one η:
/// `phase[k-1][j]` = e^(iδ_k x_j), `c[k-1][j]`, `s[k-1][j]` the real factors.
#[derive(Debug, Clone, Default)]
pub struct Basis {
    pub phase: Vec<Vec<C64>>,
    pub c: Vec<Vec<f64>>,
    pub s: Vec<Vec<f64>>,
}

/// Parameters of the two-wave model shared by every η.
#[derive(Debug, Clone, Copy)]
pub struct WaveModel {
    pub omega: f64,
    /// Mean velocity Q_prior / mean S, cm/s.
    pub u: f64,
}

impl WaveModel {
    /// The basis at positions `x` (relative to the harmonics' center) for
    /// harmonics 1..=k_max. cos(kθ) and sin(kθ)/sin θ follow from k - 1 and
    /// k - 2 by the Chebyshev recurrences (also for cosh and sinh).
    pub fn basis(&self, eta: f64, x: &[f64], k_max: usize, out: &mut Basis) {
        let den = 1.0 - self.u * self.u * eta;
        let delta1 = self.omega * self.u * eta / den;
        let sigma2 = self.omega * self.omega * eta / (den * den);
        let resize = |v: &mut Vec<Vec<f64>>| {
            v.resize(k_max, Vec::new());
            v.iter_mut().for_each(|r| r.resize(x.len(), 0.0));
        };
        out.phase.resize(k_max, Vec::new());
        out.phase
            .iter_mut()
            .for_each(|r| r.resize(x.len(), C64::new(1.0, 0.0)));
        resize(&mut out.c);
        resize(&mut out.s);
        for (j, &xj) in x.iter().enumerate() {
            let (c1, sinc1) = cos_sinc(sigma2 * xj * xj);
            let s1 = sinc1 * xj;
            let p1 = C64::from_polar(1.0, delta1 * xj);
            // T_k(c1) and U_(k-1)(c1) with T_0 = 1, U_(-1) = 0, U_0 = 1.
            let (mut t_prev, mut t_cur) = (1.0, c1);
            let (mut u_prev, mut u_cur) = (0.0, 1.0);
            let mut p = p1;
            for k in 1..=k_max {
                out.phase[k - 1][j] = p;
                out.c[k - 1][j] = t_cur;
                out.s[k - 1][j] = u_cur * s1 / k as f64;
                p *= p1;
                (t_prev, t_cur) = (t_cur, 2.0 * c1 * t_cur - t_prev);
                (u_prev, u_cur) = (u_cur, 2.0 * c1 * u_cur - u_prev);
            }
        }
    }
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
