//! Periodic solutions of the Riccati equation Q' = A Q² + B Q + C on one
//! block, by the linearisation Q = u/v:
//!
//! ```text
//! u' = B u + C v,   v' = -A u
//! ```
//!
//! The monodromy matrix M of this system over one period maps (u, v)(0) to
//! (u, v)(T); the Poincaré map of the Riccati equation is the Möbius map of
//! M, so periodic solutions are its fixed points, and a fixed point is a
//! continuous periodic solution only if v never crosses zero. This avoids the
//! finite-time blow-up of the paper's particular solution Q0.

use super::field::Sampled;

/// 2x2 matrix, row-major.
type Mat = [f64; 4];

#[cfg(test)]
fn apply(b: f64, c: f64, a: f64, y: &Mat) -> Mat {
    // F Y with F = [[b, c], [-a, 0]]
    [
        b * y[0] + c * y[2],
        b * y[1] + c * y[3],
        -a * y[0],
        -a * y[1],
    ]
}

#[cfg(test)]
fn axpy(y: &Mat, s: f64, k: &Mat) -> Mat {
    [
        y[0] + s * k[0],
        y[1] + s * k[1],
        y[2] + s * k[2],
        y[3] + s * k[3],
    ]
}

/// The fundamental matrix Y(t_n), n = 0..=steps, Y(0) = I, by classical RK4
/// on the grid of `s`. Written into `out` (reused between calls).
pub fn fundamental(s: &Sampled, alpha: f64, out: &mut Vec<Mat>) {
    out.clear();
    out.reserve(s.grid.steps + 1);
    let mut y: Mat = [1.0, 0.0, 0.0, 1.0];
    out.push(y);
    let horner = |c: &[f64]| (((c[4] * alpha + c[3]) * alpha + c[2]) * alpha + c[1]) * alpha + c[0];
    for p in &s.steps {
        let m = [
            horner(&p[0..5]),
            horner(&p[5..10]),
            horner(&p[10..15]),
            horner(&p[15..20]),
        ];
        y = [
            m[0] * y[0] + m[1] * y[2],
            m[0] * y[1] + m[1] * y[3],
            m[2] * y[0] + m[3] * y[2],
            m[2] * y[1] + m[3] * y[3],
        ];
        out.push(y);
    }
}

/// Plain RK4 on the same grid: the reference the step polynomials are tested against.
#[cfg(test)]
pub fn fundamental_direct(s: &Sampled, alpha: f64) -> Vec<Mat> {
    let h = s.grid.h;
    let mut out = Vec::with_capacity(s.grid.steps + 1);
    let mut y: Mat = [1.0, 0.0, 0.0, 1.0];
    out.push(y);
    for n in 0..s.grid.steps {
        let (p1, p2, p3) = (&s.points[2 * n], &s.points[2 * n + 1], &s.points[2 * n + 2]);
        let (c1, c2, c3) = (
            p1.c0 + alpha * p1.c1,
            p2.c0 + alpha * p2.c1,
            p3.c0 + alpha * p3.c1,
        );
        let k1 = apply(p1.b, c1, p1.a, &y);
        let k2 = apply(p2.b, c2, p2.a, &axpy(&y, 0.5 * h, &k1));
        let k3 = apply(p2.b, c2, p2.a, &axpy(&y, 0.5 * h, &k2));
        let k4 = apply(p3.b, c3, p3.a, &axpy(&y, h, &k3));
        for i in 0..4 {
            y[i] += h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
        }
        out.push(y);
    }
    out
}

/// Why a block has no physically admissible periodic solution at some alpha.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Inadmissible {
    /// The discriminant (tr M)² - 4 det M is negative: no real fixed point.
    NoRealSolution,
    /// Every periodic solution blows up (v crosses zero) within the cycle.
    Discontinuous,
    /// The continuous periodic solutions all have a non-positive mean.
    NonPositiveMean,
    /// The fitted area is not positive on the block.
    InvalidArea,
    /// The monodromy is (numerically) the identity or the values overflow.
    Degenerate,
}

impl Inadmissible {
    pub fn describe(self) -> &'static str {
        match self {
            Self::NoRealSolution => "no real periodic solution (negative discriminant)",
            Self::Discontinuous => "every periodic solution blows up within the cycle",
            Self::NonPositiveMean => "no periodic solution has a positive mean flow",
            Self::InvalidArea => "the fitted area is not positive everywhere",
            Self::Degenerate => "the monodromy is degenerate",
        }
    }
}

/// One continuous periodic solution.
#[derive(Debug, Clone)]
pub struct Periodic {
    /// Q(t_n), n = 0..=steps (the last equals the first up to integration error).
    pub q: Vec<f64>,
    pub mean: f64,
    /// max over t of |u|/c at the block's two ends, with c² = alpha/sqrt(S).
    pub max_velocity_ratio: f64,
    /// Derivative of the Poincaré map at the fixed point, det M / v(T)².
    pub floquet_multiplier: f64,
}

/// All that one block solve at one alpha tells.
#[derive(Debug, Clone)]
pub struct BlockSolve {
    /// (tr M)² - 4 det M.
    pub discriminant: f64,
    /// The admissible solution chosen (the most subsonic one when there are two).
    pub solution: Result<Periodic, Inadmissible>,
    /// How many real fixed points were continuous periodic solutions.
    pub continuous_solutions: usize,
}

/// Roots of a x² + b x + c = 0 without cancellation; infinite roots dropped.
fn quadratic_roots(a: f64, b: f64, c: f64) -> Option<Vec<f64>> {
    let disc = b * b - 4.0 * a * c;
    if disc < 0.0 {
        return None;
    }
    let sq = disc.sqrt();
    let qq = -0.5 * (b + if b >= 0.0 { sq } else { -sq });
    let mut roots = Vec::with_capacity(2);
    if qq != 0.0 {
        roots.push(c / qq);
        if a != 0.0 {
            roots.push(qq / a);
        }
    } else if a != 0.0 {
        roots.push(0.0);
    }
    roots.retain(|r| r.is_finite());
    if roots.len() == 2 && roots[0] == roots[1] {
        roots.pop();
    }
    Some(roots)
}

/// Solves one block at one alpha; `work` holds the fundamental matrix.
pub fn solve_block(s: &Sampled, alpha: f64, work: &mut Vec<Mat>) -> BlockSolve {
    let fail = |why| BlockSolve {
        discriminant: f64::NAN,
        solution: Err(why),
        continuous_solutions: 0,
    };
    if s.points.is_empty() {
        return fail(Inadmissible::InvalidArea);
    }
    fundamental(s, alpha, work);
    let m = work[s.grid.steps];
    if m.iter().any(|v| !v.is_finite()) {
        return fail(Inadmissible::Degenerate);
    }
    let det = m[0] * m[3] - m[1] * m[2];
    let discriminant = (m[0] - m[3]).powi(2) + 4.0 * m[1] * m[2];
    let scale = m.iter().fold(0.0f64, |acc, v| acc.max(v.abs()));
    if (m[0] - 1.0).abs() + (m[3] - 1.0).abs() + m[1].abs() + m[2].abs() < 1e-12 * scale.max(1.0) {
        return fail(Inadmissible::Degenerate);
    }
    // Fixed points of Q -> (m11 Q + m12) / (m21 Q + m22).
    let Some(roots) = quadratic_roots(m[2], m[3] - m[0], -m[1]) else {
        return BlockSolve {
            discriminant,
            solution: Err(Inadmissible::NoRealSolution),
            continuous_solutions: 0,
        };
    };
    let mut best: Option<Periodic> = None;
    let mut continuous = 0;
    let mut any_continuous = false;
    for q0 in roots {
        let mut q = Vec::with_capacity(work.len());
        let mut ok = true;
        for y in work.iter() {
            let (u, v) = (y[0] * q0 + y[1], y[2] * q0 + y[3]);
            if v.is_nan() || v <= 0.0 {
                ok = false;
                break;
            }
            q.push(u / v);
        }
        if !ok {
            continue;
        }
        continuous += 1;
        any_continuous = true;
        let steps = s.grid.steps;
        let mean = q[..steps].iter().sum::<f64>() / steps as f64;
        if mean.is_nan() || mean <= 0.0 {
            continue;
        }
        // (|u|/c)² = q² / (alpha S^(3/2)), without a pow per node.
        let mut ratio2 = 0.0f64;
        for (n, &qn) in q.iter().enumerate() {
            let p = &s.points[2 * n];
            let q_out = qn + p.phi_out;
            ratio2 = ratio2
                .max(qn * qn / (p.s_in * p.s_in.sqrt()))
                .max(q_out * q_out / (p.s_out * p.s_out.sqrt()));
        }
        let ratio = (ratio2 / alpha).sqrt();
        let v_end = m[2] * q0 + m[3];
        let cand = Periodic {
            q,
            mean,
            max_velocity_ratio: ratio,
            floquet_multiplier: det / (v_end * v_end),
        };
        if best
            .as_ref()
            .is_none_or(|b| cand.max_velocity_ratio < b.max_velocity_ratio)
        {
            best = Some(cand);
        }
    }
    let solution = match best {
        Some(p) => Ok(p),
        None if any_continuous => Err(Inadmissible::NonPositiveMean),
        None => Err(Inadmissible::Discontinuous),
    };
    BlockSolve {
        discriminant,
        solution,
        continuous_solutions: continuous,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quadratic_roots_are_stable() {
        let r = quadratic_roots(1.0, -1e8, 1.0).unwrap();
        assert!(r.iter().any(|&x| (x - 1e-8).abs() < 1e-20));
        assert!(r.iter().any(|&x| (x - 1e8).abs() < 1e-4));
        assert_eq!(quadratic_roots(0.0, 2.0, -4.0).unwrap(), vec![2.0]);
        assert!(quadratic_roots(1.0, 0.0, 1.0).is_none());
    }
}

#[cfg(test)]
mod shooting_tests {
    use super::*;
    use crate::engine::field::{AreaField, Block, Scratch, TimeGrid};
    use crate::engine::trig::{TrigBasis, fit};

    /// A narrowing tube with a travelling-and-reflected area wave.
    fn block(period: f64) -> Block {
        let basis = TrigBasis::new(2, period);
        let w = basis.omega;
        let xs: Vec<f64> = (0..=20).map(|j| j as f64 * 0.1).collect();
        let times: Vec<f64> = (0..9).map(|i| i as f64 * period / 9.0).collect();
        let s = |t: f64, x: f64| {
            (5.0 - 0.3 * x)
                * (1.0 + 0.06 * (w * t - 0.4 * x).cos() + 0.02 * (2.0 * w * t + 0.3 * x).sin())
        };
        let areas: Vec<Vec<f64>> = times
            .iter()
            .map(|&t| xs.iter().map(|&x| s(t, x)).collect())
            .collect();
        let fit = fit(basis, &times, &areas).unwrap();
        AreaField::new(&fit, &xs).block(0.0, 2.0)
    }

    /// Dormand-Prince 5(4) with error control, independent of the fixed-step RK4.
    fn dopri(f: &dyn Fn(f64, f64) -> f64, y0: f64, t0: f64, t1: f64, rtol: f64) -> f64 {
        const C: [f64; 7] = [0.0, 0.2, 0.3, 0.8, 8.0 / 9.0, 1.0, 1.0];
        const A: [[f64; 6]; 7] = [
            [0.0; 6],
            [0.2, 0.0, 0.0, 0.0, 0.0, 0.0],
            [3.0 / 40.0, 9.0 / 40.0, 0.0, 0.0, 0.0, 0.0],
            [44.0 / 45.0, -56.0 / 15.0, 32.0 / 9.0, 0.0, 0.0, 0.0],
            [
                19372.0 / 6561.0,
                -25360.0 / 2187.0,
                64448.0 / 6561.0,
                -212.0 / 729.0,
                0.0,
                0.0,
            ],
            [
                9017.0 / 3168.0,
                -355.0 / 33.0,
                46732.0 / 5247.0,
                49.0 / 176.0,
                -5103.0 / 18656.0,
                0.0,
            ],
            [
                35.0 / 384.0,
                0.0,
                500.0 / 1113.0,
                125.0 / 192.0,
                -2187.0 / 6784.0,
                11.0 / 84.0,
            ],
        ];
        const E: [f64; 7] = [
            71.0 / 57600.0,
            0.0,
            -71.0 / 16695.0,
            71.0 / 1920.0,
            -17253.0 / 339200.0,
            22.0 / 525.0,
            -1.0 / 40.0,
        ];
        let (mut t, mut y, mut h) = (t0, y0, (t1 - t0) / 100.0);
        while t < t1 {
            h = h.min(t1 - t);
            let mut k = [0.0; 7];
            for s in 0..7 {
                let yi = y + h * (0..s).map(|j| A[s][j] * k[j]).sum::<f64>();
                k[s] = f(t + C[s] * h, yi);
            }
            let y5 = y + h * (0..6).map(|j| A[6][j] * k[j]).sum::<f64>();
            let err = h * (0..7).map(|j| E[j] * k[j]).sum::<f64>();
            let tol = rtol * (1.0 + y.abs().max(y5.abs()));
            if err.abs() <= tol {
                t += h;
                y = y5;
            }
            h *= (0.9 * (tol / err.abs().max(1e-300)).powf(0.2)).clamp(0.2, 5.0);
        }
        y
    }

    #[test]
    fn monodromy_solution_agrees_with_direct_shooting() {
        let period = 0.9;
        let b = block(period);
        let alpha = 4.0e5;
        let grid = TimeGrid::new(period, 2000);
        let sampled = b.sample(&grid);
        let mut work = Vec::new();
        let solve = solve_block(&sampled, alpha, &mut work);
        for a in [1e3, alpha, 3e7] {
            let direct = fundamental_direct(&sampled, a);
            fundamental(&sampled, a, &mut work);
            for (x, y) in direct.iter().zip(&work) {
                let scale = x.iter().fold(1.0f64, |m, v| m.max(v.abs()));
                for i in 0..4 {
                    assert!(
                        (x[i] - y[i]).abs() < 1e-11 * scale,
                        "step polynomials differ from RK4 at alpha {a}"
                    );
                }
            }
        }
        let p = solve.solution.expect("admissible");
        assert!(
            (p.q[grid.steps] - p.q[0]).abs() < 1e-9 * p.q[0].abs(),
            "Q(T) != Q(0)"
        );

        let rhs = |t: f64, q: f64| {
            let c = b.at(t, &mut Scratch::new(TrigBasis::new(2, period)));
            c.a * q * q + c.b * q + c.c0 + alpha * c.c1
        };
        // Secant iteration on the shooting map g(Q0) = Q(T; Q0) - Q0, started
        // away from the monodromy answer.
        let g = |q0: f64| dopri(&rhs, q0, 0.0, period, 1e-12) - q0;
        let (mut x0, mut x1) = (0.9 * p.q[0], 1.1 * p.q[0]);
        let (mut g0, mut g1) = (g(x0), g(x1));
        for _ in 0..50 {
            let x2 = x1 - g1 * (x1 - x0) / (g1 - g0);
            (x0, g0, x1) = (x1, g1, x2);
            g1 = g(x1);
            if g1.abs() < 1e-11 * x1.abs() {
                break;
            }
        }
        assert!(
            (x1 - p.q[0]).abs() < 1e-8 * p.q[0].abs(),
            "shooting {x1} vs monodromy {}",
            p.q[0]
        );
        // And along the cycle.
        for n in [250, 1000, 1700] {
            let t = n as f64 * grid.h;
            let q = dopri(&rhs, x1, 0.0, t, 1e-12);
            assert!(
                (q - p.q[n]).abs() < 1e-8 * q.abs(),
                "at t = {t}: {q} vs {}",
                p.q[n]
            );
        }
    }
}
