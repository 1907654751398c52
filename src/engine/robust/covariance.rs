//! The covariance of a table's area errors along the segment. A table read
//! from images is not white: its maker smoothed the wall along the slices,
//! so neighbouring positions share an error. The table may say how
//! (`error_correlation_mm`, the integrated correlation length of its
//! smoothing, and `area_error_sd_cm2`, the error of one phase's area per
//! position); the model is then per-position errors of that size, each
//! the same unit-variance white noise passed through a second-difference
//! Whittaker smoother of that correlation length, independent between
//! phases. Its precision matrix is banded, so applying it and drawing
//! from it cost a banded solve; the smoother runs over padding beyond the
//! segment's ends, as the maker's ran over slices beyond the table.
//! Without either field the errors are white.

use nalgebra::Complex;

use super::super::table::AreaTable;

type C64 = Complex<f64>;

/// Bounds of log10 λ of the smoother family (λ in samples⁴): white to
/// correlated over about 350 samples.
pub const LOG_LAMBDA: [f64; 2] = [-4.0, 8.0];

/// The shape of the area errors' covariance, relative to its scale.
#[derive(Debug, Clone)]
pub struct AreaErrors {
    /// Relative size per position (root mean square 1).
    sd: Vec<f64>,
    /// The stated size, cm² (root mean square over the positions), if any.
    stated_sd_cm2: Option<f64>,
    smoother: Option<Smoother>,
}

/// I + λ D'D on the positions with `pad` samples either side, by its
/// banded Cholesky factor; `tau` its integrated correlation time.
#[derive(Debug, Clone)]
struct Smoother {
    pad: usize,
    tau: f64,
    /// Rows of the lower factor: (diagonal, first and second subdiagonal).
    factor: Vec<[f64; 3]>,
    /// diag(H H') on the positions, times τ (near 1 away from the ends).
    diag: Vec<f64>,
}

impl Smoother {
    fn new(lambda: f64, tau: f64, positions: usize) -> Option<Self> {
        let pad = (4.0 * tau).ceil() as usize + 8;
        let n = positions + 2 * pad;
        // A = I + λ D'D, D the (n-2) x n second difference.
        let band = |i: usize, off: usize| -> f64 {
            let j = i - off;
            let mut v = if off == 0 { 1.0 } else { 0.0 };
            // Rows r of D touching both i and j: r in [i-2, j] ∩ [0, n-3].
            let coef = [1.0, -2.0, 1.0];
            for r in i.saturating_sub(2)..=j.min(n.saturating_sub(3)) {
                if i - r < 3 && j >= r {
                    v += lambda * coef[i - r] * coef[j - r];
                }
            }
            v
        };
        let mut factor = vec![[0.0; 3]; n];
        for i in 0..n {
            let l2 = if i >= 2 {
                band(i, 2) / factor[i - 2][0]
            } else {
                0.0
            };
            let l1 = if i >= 1 {
                let prev = factor[i - 1];
                (band(i, 1) - l2 * prev[1]) / prev[0]
            } else {
                0.0
            };
            let d = band(i, 0) - l1 * l1 - l2 * l2;
            if d.is_nan() || d <= 0.0 {
                return None;
            }
            factor[i] = [d.sqrt(), l1, l2];
        }
        let mut s = Self {
            pad,
            tau,
            factor,
            diag: Vec::new(),
        };
        s.diag = (0..positions)
            .map(|j| {
                let mut e = vec![0.0; n];
                e[pad + j] = 1.0;
                s.solve(&mut e);
                tau * e.iter().map(|v| v * v).sum::<f64>()
            })
            .collect();
        Some(s)
    }

    /// x <- A⁻¹ x, in place.
    fn solve(&self, x: &mut [f64]) {
        let f = &self.factor;
        let n = x.len();
        for i in 0..n {
            let mut v = x[i];
            if i >= 1 {
                v -= f[i][1] * x[i - 1];
            }
            if i >= 2 {
                v -= f[i][2] * x[i - 2];
            }
            x[i] = v / f[i][0];
        }
        for i in (0..n).rev() {
            let mut v = x[i];
            if i + 1 < n {
                v -= f[i + 1][1] * x[i + 1];
            }
            if i + 2 < n {
                v -= f[i + 2][2] * x[i + 2];
            }
            x[i] = v / f[i][0];
        }
    }

    fn len(&self) -> usize {
        self.factor.len()
    }
}

impl AreaErrors {
    /// Independent errors of one size at `positions` positions.
    pub fn white(positions: usize) -> Self {
        Self {
            sd: vec![1.0; positions],
            stated_sd_cm2: None,
            smoother: None,
        }
    }

    /// The model a table states (white when it states none).
    pub fn of_table(table: &AreaTable) -> Self {
        let j = table.positions_cm.len();
        let stated = table
            .area_error_sd_cm2
            .as_ref()
            .filter(|s| s.len() == j && s.iter().all(|v| v.is_finite() && *v > 0.0));
        let (sd, stated_sd_cm2) = match stated {
            Some(s) => {
                let rms = (s.iter().map(|v| v * v).sum::<f64>() / j as f64).sqrt();
                (s.iter().map(|v| v / rms).collect(), Some(rms))
            }
            None => (vec![1.0; j], None),
        };
        let tau = table.error_correlation_samples();
        let smoother = (tau > 1.0 + 1e-9)
            .then(|| Smoother::new(lambda_for(tau), tau, j))
            .flatten();
        Self {
            sd,
            stated_sd_cm2,
            smoother,
        }
    }

    /// True when the table states no model: the errors are taken as white
    /// (and their correlation then estimated from the residual).
    pub fn is_white(&self) -> bool {
        self.smoother.is_none() && self.stated_sd_cm2.is_none()
    }

    /// The size the table states (root mean square over the positions), cm².
    pub fn stated_sd_cm2(&self) -> Option<f64> {
        self.stated_sd_cm2
    }

    /// Integrated correlation time of the stated smoothing, samples.
    pub fn correlation_samples(&self) -> f64 {
        self.smoother.as_ref().map_or(1.0, |s| s.tau)
    }

    pub fn len(&self) -> usize {
        self.sd.len()
    }

    pub fn is_empty(&self) -> bool {
        self.sd.is_empty()
    }

    /// Σ v for the shape Σ (unit size at a position of relative size 1).
    pub fn apply(&self, v: &[C64]) -> Vec<C64> {
        let Some(s) = &self.smoother else {
            return v.iter().zip(&self.sd).map(|(z, d)| z * d * d).collect();
        };
        let n = s.len();
        let (mut re, mut im) = (vec![0.0; n], vec![0.0; n]);
        for (j, (z, d)) in v.iter().zip(&self.sd).enumerate() {
            re[s.pad + j] = z.re * d;
            im[s.pad + j] = z.im * d;
        }
        for x in [&mut re, &mut im] {
            s.solve(x);
            s.solve(x);
        }
        (0..v.len())
            .map(|j| C64::new(re[s.pad + j], im[s.pad + j]) * self.sd[j] * s.tau)
            .collect()
    }

    /// vᴴ Σ v.
    pub fn quadratic(&self, v: &[C64]) -> f64 {
        let sv = self.apply(v);
        v.iter().zip(&sv).map(|(a, b)| (a.conj() * b).re).sum()
    }

    /// tr Σ.
    pub fn trace(&self) -> f64 {
        match &self.smoother {
            Some(s) => self.sd.iter().zip(&s.diag).map(|(d, g)| d * d * g).sum(),
            None => self.sd.iter().map(|d| d * d).sum(),
        }
    }

    /// tr((I - P) Σ) for P the projection onto orthonormal `columns`: what
    /// of the errors' variance a least-squares fit on them leaves.
    pub fn residual_trace(&self, columns: &[Vec<C64>]) -> f64 {
        self.trace() - columns.iter().map(|u| self.quadratic(u)).sum::<f64>()
    }

    /// One real draw of the errors at unit size into `out`.
    pub fn draw(&self, out: &mut [f64], gauss: &mut impl FnMut() -> f64) {
        match &self.smoother {
            None => out
                .iter_mut()
                .zip(&self.sd)
                .for_each(|(v, d)| *v = d * gauss()),
            Some(s) => {
                let mut w: Vec<f64> = (0..s.len()).map(|_| gauss()).collect();
                s.solve(&mut w);
                let k = s.tau.sqrt();
                for (j, v) in out.iter_mut().enumerate() {
                    *v = k * self.sd[j] * w[s.pad + j];
                }
            }
        }
    }
}

/// The autocorrelation at lags 0..=len of white noise smoothed by a
/// Whittaker smoother of penalty λ (second differences), and its
/// integrated correlation time, from the smoother's transfer function
/// H(f) = 1 / (1 + λ (2 sin πf)⁴): ρ(l) ∝ ∫ H² cos 2πfl df and
/// τ = H(0)² / ∫ H² df over f in [-½, ½].
pub fn smoothed_noise(lambda: f64, len: usize) -> (Vec<f64>, f64) {
    const POINTS: usize = 512;
    // Above 12 times the half-power frequency H² is below 1e-8.
    let half_power = lambda.max(1e-12).powf(-0.25) / std::f64::consts::TAU;
    let df = (12.0 * half_power).min(0.5) / POINTS as f64;
    let mut rho = vec![0.0; len + 1];
    let mut total = 0.0;
    for i in 0..POINTS {
        let f = (i as f64 + 0.5) * df;
        let s = 2.0 * (std::f64::consts::PI * f).sin();
        let g = 1.0 / (1.0 + lambda * s.powi(4));
        let w = g * g * df;
        total += w;
        // cos(2πf l) by the Chebyshev recurrence.
        let c1 = (std::f64::consts::TAU * f).cos();
        let (mut prev, mut cur) = (c1, 1.0);
        for r in rho.iter_mut() {
            *r += w * cur;
            (prev, cur) = (cur, 2.0 * c1 * cur - prev);
        }
    }
    let r0 = rho[0];
    rho.iter_mut().for_each(|r| *r /= r0);
    (rho, 0.5 / total)
}

/// The smoother's penalty whose integrated correlation time is `tau`
/// samples (bisection on log λ; τ grows with λ).
pub fn lambda_for(tau: f64) -> f64 {
    let (mut lo, mut hi) = (LOG_LAMBDA[0], LOG_LAMBDA[1]);
    for _ in 0..60 {
        let mid = 0.5 * (lo + hi);
        if smoothed_noise(10f64.powf(mid), 0).1 < tau {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    10f64.powf(0.5 * (lo + hi))
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_distr::{Distribution, StandardNormal};

    fn model(tau_mm: f64, sd: Option<Vec<f64>>, n: usize) -> AreaErrors {
        let table = AreaTable {
            heart_rate_bpm: 60.0,
            phases: vec![0.0, 0.5],
            positions_cm: (0..n).map(|j| j as f64 / 10.0).collect(),
            areas_cm2: vec![vec![4.0; n]; 2],
            temporal_window_s: None,
            error_correlation_mm: Some(tau_mm),
            area_error_sd_cm2: sd,
        };
        AreaErrors::of_table(&table)
    }

    /// The smoothed-noise family against an independent quadrature of
    /// 1 / ∫ H² over [-½, ½] (4·10⁵ points): λ = 100 gives 11.875, 1600
    /// gives 23.826; λ → 0 is white.
    #[test]
    fn smoothed_noise_has_the_smoother_s_correlation_time() {
        for (lambda, tau) in [(100.0, 11.875), (1600.0, 23.826)] {
            let (rho, t) = smoothed_noise(lambda, 400);
            assert!((t / tau - 1.0).abs() < 2e-3, "λ {lambda}: τ {t}");
            let summed = 1.0 + 2.0 * rho[1..].iter().sum::<f64>();
            assert!((summed / tau - 1.0).abs() < 5e-3, "λ {lambda}: Σρ {summed}");
        }
        let (rho, t) = smoothed_noise(1e-6, 50);
        assert!(
            (t - 1.0).abs() < 1e-4 && rho[1..].iter().all(|r| r.abs() < 1e-4),
            "{rho:?}"
        );
    }

    /// λ = 100 is the imaging's wall smoother: 11.875 samples.
    #[test]
    fn the_penalty_gives_the_correlation_time_asked_for() {
        assert!((lambda_for(11.875) / 100.0 - 1.0).abs() < 2e-3);
        assert!((smoothed_noise(lambda_for(23.8), 0).1 - 23.8).abs() < 1e-6);
    }

    /// The draws have the covariance `apply` and `trace` compute: unit
    /// variance away from the ends, the smoother's autocorrelation at
    /// each lag, and the stated relative sizes.
    #[test]
    fn the_draws_have_the_covariance_applied() {
        let n = 200;
        let sd: Vec<f64> = (0..n).map(|j| 1.0 + j as f64 / n as f64).collect();
        let m = model(11.875, Some(sd.clone()), n);
        let rms = (sd.iter().map(|v| v * v).sum::<f64>() / n as f64).sqrt();
        assert!((m.stated_sd_cm2().unwrap() - rms).abs() < 1e-12);
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let mut gauss = || -> f64 { StandardNormal.sample(&mut rng) };
        let draws = 4000;
        let (a, b) = (100, 105);
        let (mut vaa, mut vab, mut total) = (0.0, 0.0, 0.0);
        let mut out = vec![0.0; n];
        for _ in 0..draws {
            m.draw(&mut out, &mut gauss);
            vaa += out[a] * out[a];
            vab += out[a] * out[b];
            total += out.iter().map(|v| v * v).sum::<f64>();
        }
        let (vaa, vab, total) = (vaa / draws as f64, vab / draws as f64, total / draws as f64);
        let mut e = vec![C64::new(0.0, 0.0); n];
        e[b] = C64::new(1.0, 0.0);
        let col_b = m.apply(&e);
        let rel = |j: usize| sd[j] / rms;
        assert!(
            (col_b[b].re / rel(b).powi(2) - 1.0).abs() < 0.02,
            "{}",
            col_b[b]
        );
        let (rho, _) = smoothed_noise(100.0, 10);
        assert!((col_b[a].re / (rel(a) * rel(b)) - rho[5]).abs() < 0.01);
        assert!((vaa / rel(a).powi(2) - 1.0).abs() < 0.07, "{vaa}");
        assert!(
            (vab / col_b[a].re - 1.0).abs() < 0.1,
            "{vab} vs {}",
            col_b[a].re
        );
        assert!(
            (total / m.trace() - 1.0).abs() < 0.03,
            "{total} vs {}",
            m.trace()
        );
    }

    /// Without a stated model the shape is the identity.
    #[test]
    fn no_statement_is_white() {
        let table = AreaTable {
            error_correlation_mm: None,
            area_error_sd_cm2: None,
            ..AreaTable {
                heart_rate_bpm: 60.0,
                phases: vec![0.0],
                positions_cm: vec![0.0, 0.1, 0.2],
                areas_cm2: vec![vec![1.0; 3]],
                temporal_window_s: None,
                error_correlation_mm: None,
                area_error_sd_cm2: None,
            }
        };
        let m = AreaErrors::of_table(&table);
        assert!(m.is_white());
        let v = vec![C64::new(1.0, 2.0); 3];
        assert_eq!(m.apply(&v), v);
        assert_eq!(m.trace(), 3.0);
    }
}
