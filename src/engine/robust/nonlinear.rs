//! Second-order (weakly nonlinear) part of the area field implied by a
//! fitted two-wave field. Without it the linear model mistakes wave
//! steepening for a different wave speed: on a strong physiological pulse
//! (|u|/c up to 0.5) the linear fit's c is 15-25 % low.
//!
//! About the uniform state (S̄, U = q̄/S̄, c), with s, m the area and flow
//! perturbations, mass s_t + m_x = 0 is linear and momentum has the
//! quadratic part N = [(m - U s)²]_x / S̄ - c² (s²)_x / (4 S̄), so
//!
//!   L[s₂] = N_x,   L = ∂tt + 2U ∂tx - (c² - U²) ∂xx = D₊ D₋,  D± = ∂t + (U ± c) ∂x.
//!
//! At first order s = f(ξ) + b(τ), ξ = t - x/(U + c), τ = t + x/(c - U), and
//! m - U s = c (f - b), hence N_x = (c²/S̄) [¾ f² - 5/2 f b + ¾ b²]_xx.
//! f² and b² are resonant (L annihilates functions of ξ or τ alone): with
//! L[x h(ξ)] = 2c h'(ξ) and L[x h(τ)] = -2c h'(τ),
//!
//!   s₂ ⊃ x · 3c / (8 S̄ (U + c)²) · d(f²)/dξ  -  x · 3c / (8 S̄ (c - U)²) · d(b²)/dτ,
//!
//! the secular growth that is steepening. The cross term is not resonant:
//! F_k1 B_k2 e^(i(kωt - λx)), k = k1 + k2, λ = k1 κ₊ - k2 κ₋ (κ± per unit
//! harmonic), has the symbol D = -4 c² ω² k1 k2 / (c² - U²) and gives
//! -5 λ² (c² - U²) / (8 S̄ ω² k1 k2) · F_k1 B_k2 e^(-iλx). The free waves
//! that s₂ also contains are the fit's own, so x may be measured from any
//! origin.

use nalgebra::Complex;

use super::model::{WaveModel, bin_of};

type C64 = Complex<f64>;

/// Forward and backward amplitudes F_k, B_k (k = 1..K) of e^(-iκ₊x) and
/// e^(iκ₋x) from the coefficients of e^(iδx) cos σx and e^(iδx) sin(σx)/σ.
fn amplitudes(sigma1: f64, coefs: &[[C64; 2]]) -> (Vec<C64>, Vec<C64>) {
    coefs
        .iter()
        .enumerate()
        .map(|(k, [a, b])| {
            let half = C64::new(0.0, 0.5 / (sigma1 * (k + 1) as f64)) * b;
            (a * 0.5 + half, a * 0.5 - half)
        })
        .unzip()
}

/// The second-order field at harmonics 1..=m_max on positions `x`, for the
/// two-wave coefficients `coefs` at η > 0 (None otherwise: the waves are
/// evanescent and the expansion has no meaning there).
pub fn second_order(
    model: &WaveModel,
    eta: f64,
    mean_area: f64,
    x: &[f64],
    coefs: &[[C64; 2]],
    m_max: usize,
) -> Option<Vec<Vec<C64>>> {
    if eta.is_nan() || eta <= 0.0 || coefs.is_empty() {
        return None;
    }
    let (w, u) = (model.omega, model.u);
    let c = 1.0 / eta.sqrt();
    let (cp, cm) = (c + u, c - u);
    let sigma1 = w * eta.sqrt() / (1.0 - u * u * eta);
    let (kp1, km1) = (w / cp, w / cm);
    let k_max = coefs.len();
    let (f, b) = amplitudes(sigma1, coefs);
    // F_(-k) = conj F_k: amplitudes by signed harmonic.
    let amp = |v: &[C64], k: i64| -> C64 {
        match k {
            0 => C64::new(0.0, 0.0),
            k if k > 0 => v[k as usize - 1],
            k => v[(-k) as usize - 1].conj(),
        }
    };
    // e^(-iκ₊ k x) and e^(iκ₋ k x) for |k| up to max(K, m_max).
    let top = k_max.max(m_max);
    let table = |kappa: f64, sign: f64| -> Vec<Vec<C64>> {
        x.iter()
            .map(|&xj| {
                let e1 = C64::from_polar(1.0, sign * kappa * xj);
                let mut out = Vec::with_capacity(top + 1);
                let mut e = C64::new(1.0, 0.0);
                for _ in 0..=top {
                    out.push(e);
                    e *= e1;
                }
                out
            })
            .collect()
    };
    let (ep, em) = (table(kp1, -1.0), table(km1, 1.0));
    let pow = |t: &[C64], k: i64| {
        if k >= 0 {
            t[k as usize]
        } else {
            t[(-k) as usize].conj()
        }
    };
    let kk = k_max as i64;
    // Harmonics the fit leaves out (between the bins and their aliases).
    let zero = C64::new(0.0, 0.0);
    let silent = |k: i64| amp(&f, k) == zero && amp(&b, k) == zero;
    let mut out = Vec::with_capacity(m_max);
    for m in 1..=m_max as i64 {
        let (mut g, mut h) = (C64::new(0.0, 0.0), C64::new(0.0, 0.0));
        let mut cross: Vec<(i64, i64, C64)> = Vec::new();
        for k1 in (m - kk).max(-kk)..=kk.min(m + kk) {
            let k2 = m - k1;
            if k1 == 0 || k2 == 0 || k2.abs() > kk || silent(k1) || silent(k2) {
                continue;
            }
            g += amp(&f, k1) * amp(&f, k2);
            h += amp(&b, k1) * amp(&b, k2);
            let lambda = k1 as f64 * kp1 - k2 as f64 * km1;
            let coef = -5.0 * lambda * lambda * (c * c - u * u)
                / (8.0 * mean_area * w * w * (k1 * k2) as f64);
            cross.push((k1, k2, amp(&f, k1) * amp(&b, k2) * coef));
        }
        let iw = C64::new(0.0, m as f64 * w);
        let ff = iw * g * (3.0 * c / (8.0 * mean_area * cp * cp));
        let bb = iw * h * (-3.0 * c / (8.0 * mean_area * cm * cm));
        let row = x
            .iter()
            .enumerate()
            .map(|(j, &xj)| {
                let mut v = (ff * pow(&ep[j], m) + bb * pow(&em[j], m)) * xj;
                for &(k1, k2, a) in &cross {
                    v += a * pow(&ep[j], k1) * pow(&em[j], k2);
                }
                v
            })
            .collect();
        out.push(row);
    }
    Some(out)
}

/// What equally spaced sampling at N phases makes of harmonics 1..=m_max in
/// the bins 1..=k_bins (see [`bin_of`]).
pub fn fold(phases: usize, k_bins: usize, field: &[Vec<C64>]) -> Vec<Vec<C64>> {
    let mut bins: Vec<Vec<C64>> = field.iter().take(k_bins).cloned().collect();
    for (i, row) in field.iter().enumerate().skip(k_bins) {
        let Some((bin, conj)) = bin_of(i + 1, phases, k_bins) else {
            continue;
        };
        for (t, v) in bins[bin - 1].iter_mut().zip(row) {
            *t += if conj { v.conj() } else { *v };
        }
    }
    bins
}
