//! The smooth area field S(t, x): the trigonometric fit in time at every
//! table position, interpolated in x by splines of its coefficients. From it
//! come the Riccati coefficients of any block [x0, x1] of the segment, and
//! the RK4 step polynomials in alpha that periodic.rs integrates with.

use super::spline::Spline;
use super::trig::{TrigBasis, TrigFit};

#[derive(Debug, Clone)]
pub struct AreaField {
    pub basis: TrigBasis,
    splines: Vec<Spline>,
    pub x_first: f64,
    pub x_last: f64,
}

impl AreaField {
    pub fn new(fit: &TrigFit, positions_cm: &[f64]) -> Self {
        let splines = fit
            .coeffs
            .iter()
            .map(|c| Spline::new(positions_cm, c))
            .collect();
        Self {
            basis: fit.basis,
            splines,
            x_first: positions_cm.first().copied().unwrap_or(0.0),
            x_last: positions_cm.last().copied().unwrap_or(0.0),
        }
    }

    /// Trigonometric coefficients of S(·, x).
    pub fn coeffs_at(&self, x: f64) -> Vec<f64> {
        self.splines.iter().map(|s| s.eval(x)).collect()
    }

    /// ∫_{a}^{b} (coefficients of S) dy.
    pub fn integral(&self, a: f64, b: f64) -> Vec<f64> {
        self.splines.iter().map(|s| s.integral(a, b)).collect()
    }

    /// ∫_{a}^{b} (b - y) (coefficients of S) dy.
    pub fn tail_moment(&self, a: f64, b: f64) -> Vec<f64> {
        self.splines
            .iter()
            .map(|s| s.integral_weighted(a, b, b, -1.0))
            .collect()
    }

    /// The Riccati coefficients of the block [x0, x1].
    pub fn block(&self, x0: f64, x1: f64) -> Block {
        Block {
            basis: self.basis,
            x0,
            x1,
            s_in: self.coeffs_at(x0),
            s_out: self.coeffs_at(x1),
            int_s: self.integral(x0, x1),
            tail_s: self.tail_moment(x0, x1),
        }
    }

    /// Flux correction Phi(t, x) = -∫_{x_first}^{x} S_t dy, as coefficients
    /// of the time derivatives of the basis (contract with [`dot`] and `d1`).
    pub fn phi_coeffs(&self, x: f64) -> Vec<f64> {
        self.integral(self.x_first, x)
    }
}

pub fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

/// Values of the Riccati coefficients Q' = A Q² + B Q + C0 + alpha C1 at one time.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Coeffs {
    pub a: f64,
    pub b: f64,
    pub c0: f64,
    pub c1: f64,
    /// Phi(t, x1): flow added along the block, q(t, x1) = Q(t) + phi_out.
    pub phi_out: f64,
    pub s_in: f64,
    pub s_out: f64,
}

/// A block [x0, x1] of the segment with its area data.
#[derive(Debug, Clone)]
pub struct Block {
    basis: TrigBasis,
    pub x0: f64,
    pub x1: f64,
    s_in: Vec<f64>,
    s_out: Vec<f64>,
    int_s: Vec<f64>,
    tail_s: Vec<f64>,
}

impl Block {
    pub fn length(&self) -> f64 {
        self.x1 - self.x0
    }

    /// The coefficients at time t (docs/method.md section 1, with the corrected sign
    /// of the alpha term).
    pub fn at(&self, t: f64, scratch: &mut Scratch) -> Coeffs {
        let Scratch { v, d1, d2 } = scratch;
        self.basis.eval(t, v, d1, d2);
        let l = self.length();
        let s_in = dot(&self.s_in, v);
        let s_out = dot(&self.s_out, v);
        let phi = -dot(&self.int_s, d1);
        let int_phi_t = -dot(&self.tail_s, d2);
        Coeffs {
            a: -(1.0 / s_out - 1.0 / s_in) / l,
            b: -2.0 * phi / (l * s_out),
            c0: -(phi * phi / s_out + int_phi_t) / l,
            c1: -2.0 * (s_out.sqrt() - s_in.sqrt()) / l,
            phi_out: phi,
            s_in,
            s_out,
        }
    }

    /// The coefficients on every half step of `grid`.
    pub fn sample(&self, grid: &TimeGrid) -> Sampled {
        let mut scratch = Scratch::new(self.basis);
        let points = (0..=2 * grid.steps)
            .map(|j| {
                let c = self.at(j as f64 * 0.5 * grid.h, &mut scratch);
                if c.s_in > 0.0 && c.s_out > 0.0 {
                    Ok(c)
                } else {
                    Err(j as f64 * 0.5 * grid.h)
                }
            })
            .collect::<Result<Vec<_>, _>>();
        let points = points.unwrap_or_default();
        let steps = if points.is_empty() {
            Vec::new()
        } else {
            step_polynomials(&points, grid)
        };
        Sampled {
            grid: *grid,
            points,
            steps,
        }
    }
}

/// Work space for basis evaluation.
#[derive(Debug, Clone)]
pub struct Scratch {
    v: Vec<f64>,
    d1: Vec<f64>,
    d2: Vec<f64>,
}

impl Scratch {
    pub fn new(basis: TrigBasis) -> Self {
        let m = basis.len();
        Self {
            v: vec![0.0; m],
            d1: vec![0.0; m],
            d2: vec![0.0; m],
        }
    }
}

/// The fixed-step grid of one period: `steps` steps of `h`, coefficients on
/// every half step (RK4 stages).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TimeGrid {
    pub period: f64,
    pub steps: usize,
    pub h: f64,
}

impl TimeGrid {
    pub fn new(period: f64, steps: usize) -> Self {
        Self {
            period,
            steps,
            h: period / steps as f64,
        }
    }
}

/// Block coefficients on a time grid: `points[j]` at t = j h / 2. Empty when
/// the fitted area turned non-positive somewhere (no solution is defined).
#[derive(Debug, Clone)]
pub struct Sampled {
    pub grid: TimeGrid,
    pub points: Vec<Coeffs>,
    /// The RK4 step matrix of every step as a polynomial in alpha
    /// (see [`step_polynomials`]).
    pub steps: Vec<StepPoly>,
}

/// One classical RK4 step of Y' = F Y, F = [[B, C0 + alpha C1], [-A, 0]],
/// is Y <- P Y with P a polynomial of degree 4 in alpha. Its coefficients
/// are computed once per block, so each alpha costs one 2x2 product a step:
/// `StepPoly[5 * e + k]` is the alpha^k coefficient of entry e of P (row-major).
pub type StepPoly = [f64; 20];

/// 2x2 matrices with entries polynomial (degree <= 4) in alpha: [entry][power].
type PolyMat = [[f64; 5]; 4];

fn poly_mul(x: &PolyMat, y: &PolyMat) -> PolyMat {
    let mut out = [[0.0; 5]; 4];
    for r in 0..2 {
        for c in 0..2 {
            for k in 0..2 {
                let (a, b) = (&x[2 * r + k], &y[2 * k + c]);
                for i in 0..5 {
                    for j in 0..5 - i {
                        out[2 * r + c][i + j] += a[i] * b[j];
                    }
                }
            }
        }
    }
    out
}

fn poly_f(p: &Coeffs) -> PolyMat {
    let mut f = [[0.0; 5]; 4];
    f[0][0] = p.b;
    f[1][0] = p.c0;
    f[1][1] = p.c1;
    f[2][0] = -p.a;
    f
}

/// I + s K
fn poly_shift(k: &PolyMat, s: f64) -> PolyMat {
    let mut out = *k;
    for entry in out.iter_mut() {
        for v in entry.iter_mut() {
            *v *= s;
        }
    }
    out[0][0] += 1.0;
    out[3][0] += 1.0;
    out
}

/// The step polynomials of every step of `grid` from the coefficients on its half steps.
pub fn step_polynomials(points: &[Coeffs], grid: &TimeGrid) -> Vec<StepPoly> {
    let h = grid.h;
    (0..grid.steps)
        .map(|n| {
            let f1 = poly_f(&points[2 * n]);
            let f2 = poly_f(&points[2 * n + 1]);
            let f3 = poly_f(&points[2 * n + 2]);
            let k2 = poly_mul(&f2, &poly_shift(&f1, 0.5 * h));
            let k3 = poly_mul(&f2, &poly_shift(&k2, 0.5 * h));
            let k4 = poly_mul(&f3, &poly_shift(&k3, h));
            let mut p = [0.0; 20];
            for e in 0..4 {
                for i in 0..5 {
                    p[5 * e + i] =
                        h / 6.0 * (f1[e][i] + 2.0 * k2[e][i] + 2.0 * k3[e][i] + k4[e][i]);
                }
            }
            p[0] += 1.0;
            p[15] += 1.0;
            p
        })
        .collect()
}
