//! The Cramér–Rao bound on the wave speed and on the pulsatile inlet flow
//! from a windowed area table with white area noise (the model is set out
//! in information.rs), shared by information.rs, windowed.rs, appearance.rs
//! and the surveys.

use crate::support::windowed::{Case, resolved, windowed_table};
use ctaflow::engine::AreaTable;
use ctaflow::engine::window;
use nalgebra::{Complex, DMatrix};
use std::f64::consts::TAU;

/// The setting's bound (σ of its white area noise, the window told).
pub fn bound(case: &Case) -> Bound {
    let s = Setting::new(case);
    let rms = pulsatile_rms(case);
    let (c_sd, flow_sd) = s.bound(rms);
    let (c_sd_folded, flow_sd_folded) = Setting::with_folding(case, FOLDING_GAIN).bound(rms);
    Bound {
        c_sd,
        flow_sd,
        c_sd_folded,
        flow_sd_folded,
        c_noise_free: 1.0 / s.best_eta(&s.data).sqrt(),
        harmonics: s.flow_bins,
    }
}

/// The bound of one setting, and what the noise-free table alone gives.
#[derive(Debug, Clone, Copy)]
pub struct Bound {
    /// Standard deviation of c over c.
    pub c_sd: f64,
    /// RMS of the flow error over the resolved harmonics, over the RMS of
    /// the true pulsatile inlet flow.
    pub flow_sd: f64,
    /// The same with the harmonics that fold into the bins as unknowns,
    /// each with a prior of its true size (see `Setting::with_folding`).
    pub c_sd_folded: f64,
    pub flow_sd_folded: f64,
    /// c from the noise-free windowed table (the two-wave fit's minimum):
    /// its distance from the truth is the model's own bias there.
    pub c_noise_free: f64,
    /// Resolved harmonics.
    pub harmonics: usize,
}

/// One setting's two-wave model at the truth.
pub struct Setting {
    pub x: Vec<f64>,
    /// Bins 1..=bins inform c; the flow is judged over 1..=flow_bins.
    pub bins: usize,
    pub flow_bins: usize,
    /// Mean velocity (cm/s), angular frequency (rad/s), true η = 1/c².
    pub u: f64,
    pub w: f64,
    pub eta0: f64,
    /// The window's gain at each harmonic (index k - 1) up to the phases.
    pub gains: Vec<f64>,
    /// The bins' own pairs (pair k - 1 is bin k's), then any folded ones.
    pub pairs: Vec<Pair>,
    /// Per pair, P and Q at η0: the bins' own fitted to the noise-free
    /// windowed table, a folded pair's to its own harmonic of the tube.
    pub coefs: Vec<[C64; 2]>,
    /// Per pair, a prior variance of each real part of P and of Q (a
    /// folded pair's size is known from the spectrum, not its phase).
    pub prior: Vec<Option<[f64; 2]>>,
    /// Variance of the real and the imaginary part of a bin's noise.
    pub variance: f64,
    /// The noise-free windowed table's harmonics.
    pub data: Vec<Vec<C64>>,
}

impl Setting {
    /// The bins' own waves only.
    pub fn new(case: &Case) -> Self {
        let p = case.phantom();
        let period = p.solution.period_s();
        let table = windowed_table(p, case.phases, case.width_s, case.shape);
        let x = table.positions_cm.clone();
        let bins = (case.phases - 1) / 2;
        let count = (table.phases.len() * x.len()) as f64;
        let mean_area = table.areas_cm2.iter().flatten().sum::<f64>() / count;
        let mut s = Setting {
            bins,
            flow_bins: resolved(case.phases, case.width_s, period, case.shape).max(1),
            u: p.truth.mean_flow_cm3_s / mean_area,
            w: TAU / period,
            eta0: 1.0 / (case.c * case.c),
            gains: (1..case.phases)
                .map(|k| window::transfer(k as f64 * case.width_s / period, case.shape.taper()))
                .collect(),
            pairs: (1..=bins)
                .map(|k| Pair {
                    bin: k,
                    harmonic: k,
                    conj: false,
                })
                .collect(),
            coefs: Vec::new(),
            prior: vec![None; bins],
            variance: case.sigma * case.sigma / (2.0 * case.phases as f64),
            data: harmonics(&table, bins),
            x,
        };
        s.coefs = (1..=bins)
            .map(|k| fit(&s.data[k - 1], &s.x, &s.basis(k, s.eta0)).0)
            .collect();
        s
    }

    /// Also the harmonic N - k folding into each bin k, where the window
    /// passes at least `min_gain` of it, with a prior the size of its true
    /// coefficients (read off 64 windowed phases of the tube, where nothing
    /// folds).
    pub fn with_folding(case: &Case, min_gain: f64) -> Self {
        let mut s = Setting::new(case);
        let p = case.phantom();
        let dense = windowed_table(p, 64, case.width_s, case.shape);
        let top = ALIASES_UP_TO;
        let tube = harmonics(&dense, top);
        let period = p.solution.period_s();
        let n = case.phases;
        for k in 1..=s.bins {
            for m in s.bins + 1..=top {
                let conj = m % n == n - k;
                let gain = window::transfer(m as f64 * case.width_s / period, case.shape.taper());
                if !(conj || m % n == k) || gain.abs() < min_gain {
                    continue;
                }
                let ([pm, qm], _) = fit(&tube[m - 1], &s.x, &s.basis(m, s.eta0));
                s.pairs.push(Pair {
                    bin: k,
                    harmonic: m,
                    conj,
                });
                s.coefs.push([pm, qm]);
                s.prior
                    .push(Some([pm.norm_sqr() / 2.0, qm.norm_sqr() / 2.0]));
            }
        }
        s
    }

    pub fn basis(&self, k: usize, eta: f64) -> TwoWave {
        TwoWave::new(k as f64 * self.w, eta, self.u)
    }

    /// The two-wave residual of `data` at η, P and Q fitted per bin.
    pub fn residual(&self, data: &[Vec<C64>], eta: f64) -> f64 {
        (1..=self.bins)
            .map(|k| fit(&data[k - 1], &self.x, &self.basis(k, eta)).1)
            .sum()
    }

    /// The least-squares η of `data`.
    pub fn best_eta(&self, data: &[Vec<C64>]) -> f64 {
        least_eta(self.eta0, |e| self.residual(data, e))
    }

    /// The model's bins at η with these coefficients (one per pair).
    pub fn profiles(&self, eta: f64, coefs: &[[C64; 2]]) -> Vec<Vec<C64>> {
        let mut out = vec![vec![C64::new(0.0, 0.0); self.x.len()]; self.bins];
        for (pair, &[pk, qk]) in self.pairs.iter().zip(coefs) {
            let b = self.basis(pair.harmonic, eta);
            for (o, &xj) in out[pair.bin - 1].iter_mut().zip(&self.x) {
                let [f1, f2] = b.at(xj);
                let s = pk * f1 + qk * f2;
                *o += if pair.conj { s.conj() } else { s };
            }
        }
        out
    }

    /// The profiles' real and imaginary parts, stacked.
    pub fn stacked(&self, eta: f64, coefs: &[[C64; 2]]) -> Vec<f64> {
        self.profiles(eta, coefs)
            .iter()
            .flatten()
            .flat_map(|s| [s.re, s.im])
            .collect()
    }

    /// The instantaneous inlet flow's harmonics 1..=flow_bins: the linear
    /// momentum balance at x = 0 on the bins' own waves, undone of the
    /// window's gain.
    pub fn inlet_flow(&self, eta: f64, coefs: &[[C64; 2]]) -> Vec<C64> {
        let c2 = 1.0 / eta;
        (1..=self.flow_bins)
            .map(|k| {
                let b = self.basis(k, eta);
                let [s1, s2] = b.at(0.0);
                let [d1, d2] = b.slope_at_inlet();
                let [pk, qk] = coefs[k - 1];
                let (s, ds) = (pk * s1 + qk * s2, pk * d1 + qk * d2);
                let kw = k as f64 * self.w;
                (s * (2.0 * self.u) + C64::i() * ds * ((c2 - self.u * self.u) / kw))
                    / self.gains[k - 1]
            })
            .collect()
    }

    pub fn parameters(&self) -> usize {
        1 + 4 * self.pairs.len()
    }

    /// ∂g/∂θ at the truth for a function g of (η, coefficients) linear in
    /// the coefficients, as rows of real numbers.
    pub fn jacobian<G: Fn(f64, &[[C64; 2]]) -> Vec<f64>>(&self, g: G) -> DMatrix<f64> {
        let d = 1e-4 * self.eta0;
        let up = g(self.eta0 + d, &self.coefs);
        let down = g(self.eta0 - d, &self.coefs);
        let mut out = DMatrix::zeros(up.len(), self.parameters());
        for (row, (a, b)) in up.iter().zip(&down).enumerate() {
            out[(row, 0)] = (a - b) / (2.0 * d);
        }
        for a in 1..self.parameters() {
            for (row, v) in g(self.eta0, &unit(self.pairs.len(), a))
                .into_iter()
                .enumerate()
            {
                out[(row, a)] = v;
            }
        }
        out
    }

    /// (J + priors)⁻¹: the parameters' covariance at the bound.
    pub fn covariance(&self) -> DMatrix<f64> {
        let jac = self.jacobian(|e, c| self.stacked(e, c));
        let mut fisher = jac.transpose() * &jac / self.variance;
        for (i, prior) in self.prior.iter().enumerate() {
            if let Some([vp, vq]) = prior {
                for (part, v) in [vp, vp, vq, vq].into_iter().enumerate() {
                    let a = 1 + 4 * i + part;
                    fisher[(a, a)] += 1.0 / v.max(f64::MIN_POSITIVE);
                }
            }
        }
        fisher.try_inverse().expect("an invertible information")
    }

    /// The bound on c (relative) and on the inlet flow (relative to the
    /// true pulsatile RMS `rms`).
    pub fn bound(&self, rms: f64) -> (f64, f64) {
        let cov = self.covariance();
        let flow = self.jacobian(|e, c| {
            self.inlet_flow(e, c)
                .into_iter()
                .flat_map(|q| [q.re, q.im])
                .collect()
        });
        // Σ_k 2|δq_k|² is the mean square of a real curve's harmonics.
        let flow_var = 2.0 * (&flow * cov.clone() * flow.transpose()).trace();
        (
            cov[(0, 0)].sqrt() / (2.0 * self.eta0),
            flow_var.sqrt() / rms,
        )
    }
}

/// RMS of the true inlet flow less its mean over the cycle.
pub fn pulsatile_rms(case: &Case) -> f64 {
    let q = crate::support::windowed::inlet_flow_samples(case.phantom());
    let n = q.len() as f64;
    let mean = q.iter().sum::<f64>() / n;
    (q.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / n).sqrt()
}

/// A harmonic the window passes at less than this folds in too little to
/// model (0.05: harmonic 6 through a 0.15 s Hann window is 0.04).
pub const FOLDING_GAIN: f64 = 0.05;

/// Harmonic k = 1..=h of every position: (1/N) Σ_i S_ij e^(−ikωt_i).
pub fn harmonics(table: &AreaTable, h: usize) -> Vec<Vec<C64>> {
    let n = table.phases.len();
    (1..=h)
        .map(|k| {
            (0..table.positions_cm.len())
                .map(|j| {
                    (0..n)
                        .map(|i| {
                            let th = -TAU * k as f64 * table.phases[i];
                            C64::from_polar(table.areas_cm2[i][j], th) / n as f64
                        })
                        .sum()
                })
                .collect()
        })
        .collect()
}

/// One pair of waves in a bin's model: the two waves of `harmonic`,
/// arriving conjugated when folded from above the bins.
#[derive(Debug, Clone, Copy)]
pub struct Pair {
    pub bin: usize,
    pub harmonic: usize,
    pub conj: bool,
}

pub type C64 = Complex<f64>;

/// Least-squares P, Q of one harmonic's profile at η, and the residual.
pub fn fit(profile: &[C64], x: &[f64], basis: &TwoWave) -> ([C64; 2], f64) {
    let (mut a11, mut a12, mut a22) = (0.0, C64::new(0.0, 0.0), 0.0);
    let (mut b1, mut b2) = (C64::new(0.0, 0.0), C64::new(0.0, 0.0));
    for (d, &xj) in profile.iter().zip(x) {
        let [f1, f2] = basis.at(xj);
        a11 += f1.norm_sqr();
        a22 += f2.norm_sqr();
        a12 += f1.conj() * f2;
        b1 += f1.conj() * d;
        b2 += f2.conj() * d;
    }
    let det = a11 * a22 - a12.norm_sqr();
    let p = (b1 * a22 - a12 * b2) / det;
    let q = (b2 * a11 - a12.conj() * b1) / det;
    let r = profile
        .iter()
        .zip(x)
        .map(|(d, &xj)| {
            let [f1, f2] = basis.at(xj);
            (d - p * f1 - q * f2).norm_sqr()
        })
        .sum();
    ([p, q], r)
}

/// The highest harmonic whose folding is modelled (64 phases resolve it).
pub const ALIASES_UP_TO: usize = 31;

/// The two-wave basis at harmonic k (angular frequency `w`), η and mean
/// velocity `u`: f1, f2 at `x` and their derivatives at x = 0.
pub struct TwoWave {
    pub kp: f64,
    pub km: f64,
}

impl TwoWave {
    pub fn new(w: f64, eta: f64, u: f64) -> Self {
        let p = eta.sqrt();
        TwoWave {
            kp: w * p / (1.0 + u * p),
            km: w * p / (1.0 - u * p),
        }
    }

    pub fn at(&self, x: f64) -> [C64; 2] {
        let i = C64::i();
        let fwd = (-i * self.kp * x).exp();
        let bwd = (i * self.km * x).exp();
        let f2 = if self.kp + self.km > 1e-12 {
            (bwd - fwd) / (i * (self.kp + self.km))
        } else {
            C64::new(x, 0.0)
        };
        [(fwd + bwd) * 0.5, f2]
    }

    pub fn slope_at_inlet(&self) -> [C64; 2] {
        [C64::new(0.0, 0.5 * (self.km - self.kp)), C64::new(1.0, 0.0)]
    }
}

/// The η in 0.25-4 `eta0` where `objective` is least: the best of a coarse
/// grid, then of a fine one between its neighbours, refined by a parabola.
pub fn least_eta(eta0: f64, objective: impl Fn(f64) -> f64) -> f64 {
    let lowest = |grid: &[f64]| {
        let r: Vec<f64> = grid.iter().map(|&e| objective(e)).collect();
        (1..grid.len() - 1)
            .min_by(|&a, &b| r[a].total_cmp(&r[b]))
            .unwrap_or(1)
    };
    let coarse: Vec<f64> = (0..=60)
        .map(|i| eta0 * 0.25 * 16f64.powf(i as f64 / 60.0))
        .collect();
    let i = lowest(&coarse);
    let (lo, hi) = (coarse[i - 1], coarse[i + 1]);
    let fine: Vec<f64> = (0..=40).map(|j| lo + (hi - lo) * j as f64 / 40.0).collect();
    let j = lowest(&fine);
    let (x0, x1, x2) = (fine[j - 1], fine[j], fine[j + 1]);
    let [y0, y1, y2] = [x0, x1, x2].map(&objective);
    let num = (x1 - x0).powi(2) * (y1 - y2) - (x1 - x2).powi(2) * (y1 - y0);
    let den = (x1 - x0) * (y1 - y2) - (x1 - x2) * (y1 - y0);
    if den.abs() > 0.0 {
        x1 - 0.5 * num / den
    } else {
        x1
    }
}

/// θ = (η, Re P, Im P, Re Q, Im Q of pair 0, of pair 1, ...): the
/// coefficients with a one in parameter `a` >= 1 and zeros elsewhere.
pub fn unit(pairs: usize, a: usize) -> Vec<[C64; 2]> {
    let mut out = vec![[C64::new(0.0, 0.0); 2]; pairs];
    let (k, rest) = ((a - 1) / 4, (a - 1) % 4);
    out[k][rest / 2] = if rest % 2 == 0 {
        C64::new(1.0, 0.0)
    } else {
        C64::i()
    };
    out
}
