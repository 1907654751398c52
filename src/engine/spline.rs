//! Cubic spline interpolation in x (not-a-knot ends, so the distal blocks at
//! the end of the segment are as accurate as the middle), with exact
//! integrals of the spline and of the spline times a linear weight.

/// A cubic Hermite spline through (x_j, y_j) with slopes s_j.
#[derive(Debug, Clone)]
pub struct Spline {
    x: Vec<f64>,
    y: Vec<f64>,
    s: Vec<f64>,
    /// ∫ from x[0] to x[k], so integrals from the first knot cost O(1).
    cumulative: Vec<f64>,
}

/// 3-point Gauss-Legendre on [-1, 1]: exact for degree 5, so for a cubic
/// times a linear weight.
const GL_X: [f64; 3] = [-0.774_596_669_241_483_4, 0.0, 0.774_596_669_241_483_4];
const GL_W: [f64; 3] = [5.0 / 9.0, 8.0 / 9.0, 5.0 / 9.0];

impl Spline {
    /// `x` strictly increasing, at least 2 points (checked by the table's validation).
    pub fn new(x: &[f64], y: &[f64]) -> Self {
        let n = x.len();
        let s = match n {
            0 | 1 => vec![0.0; n],
            2 => {
                let d = (y[1] - y[0]) / (x[1] - x[0]);
                vec![d, d]
            }
            3 => {
                // The parabola through the three points.
                let (h0, h1) = (x[1] - x[0], x[2] - x[1]);
                let (d0, d1) = ((y[1] - y[0]) / h0, (y[2] - y[1]) / h1);
                let c = (d1 - d0) / (h0 + h1);
                vec![d0 - c * h0, d0 + c * h0, d1 + c * h1]
            }
            _ => not_a_knot_slopes(x, y),
        };
        // Exact integral of a Hermite cubic over its interval.
        let mut cumulative = vec![0.0; n];
        for i in 1..n {
            let h = x[i] - x[i - 1];
            cumulative[i] =
                cumulative[i - 1] + h * (y[i - 1] + y[i]) / 2.0 + h * h * (s[i - 1] - s[i]) / 12.0;
        }
        Self {
            x: x.to_vec(),
            y: y.to_vec(),
            s,
            cumulative,
        }
    }

    /// ∫ from the first knot to `t`.
    fn antiderivative(&self, t: f64) -> f64 {
        if self.x.len() < 2 {
            return 0.0;
        }
        let i = self.interval(t).min(self.x.len() - 2);
        let from = if t < self.x[0] { t } else { self.x[i] };
        let base = if t < self.x[0] {
            0.0
        } else {
            self.cumulative[i]
        };
        let partial = self.integral_weighted(from, t.max(from), 1.0, 0.0);
        if t < self.x[0] {
            -self.integral_weighted(t, self.x[0], 1.0, 0.0)
        } else {
            base + partial
        }
    }

    fn interval(&self, t: f64) -> usize {
        let n = self.x.len();
        match self.x.partition_point(|&xi| xi <= t) {
            0 => 0,
            k if k >= n => n - 2,
            k => k - 1,
        }
    }

    /// Value at `t` (extrapolates the end pieces outside the knots).
    pub fn eval(&self, t: f64) -> f64 {
        if self.x.len() < 2 {
            return self.y.first().copied().unwrap_or(0.0);
        }
        let i = self.interval(t);
        let h = self.x[i + 1] - self.x[i];
        let u = (t - self.x[i]) / h;
        let (h00, h10, h01, h11) = (
            (1.0 + 2.0 * u) * (1.0 - u) * (1.0 - u),
            u * (1.0 - u) * (1.0 - u),
            u * u * (3.0 - 2.0 * u),
            u * u * (u - 1.0),
        );
        h00 * self.y[i] + h10 * h * self.s[i] + h01 * self.y[i + 1] + h11 * h * self.s[i + 1]
    }

    /// ∫_a^b w(y) S(y) dy with the weight w(y) = w0 + w1 y, exact.
    pub fn integral_weighted(&self, a: f64, b: f64, w0: f64, w1: f64) -> f64 {
        if b <= a || self.x.len() < 2 {
            return 0.0;
        }
        let mut total = 0.0;
        let mut lo = a;
        while lo < b {
            let i = self.interval(lo);
            let hi = if i + 2 >= self.x.len() {
                b
            } else {
                self.x[i + 1].min(b)
            };
            let hi = if hi <= lo { b } else { hi };
            let (mid, half) = (0.5 * (lo + hi), 0.5 * (hi - lo));
            for (gx, gw) in GL_X.iter().zip(GL_W) {
                let y = mid + half * gx;
                total += gw * half * (w0 + w1 * y) * self.eval(y);
            }
            lo = hi;
        }
        total
    }

    /// ∫_a^b S(y) dy, exact.
    pub fn integral(&self, a: f64, b: f64) -> f64 {
        self.antiderivative(b) - self.antiderivative(a)
    }
}

/// Slopes of the not-a-knot cubic spline (third derivative continuous at
/// the second and the second-to-last knot), by a tridiagonal solve.
fn not_a_knot_slopes(x: &[f64], y: &[f64]) -> Vec<f64> {
    let n = x.len();
    let dx: Vec<f64> = x.windows(2).map(|w| w[1] - w[0]).collect();
    let slope: Vec<f64> = (0..n - 1).map(|i| (y[i + 1] - y[i]) / dx[i]).collect();
    let (mut sub, mut diag, mut sup, mut rhs) =
        (vec![0.0; n], vec![0.0; n], vec![0.0; n], vec![0.0; n]);
    let d = x[2] - x[0];
    diag[0] = dx[1];
    sup[0] = d;
    rhs[0] = ((dx[0] + 2.0 * d) * dx[1] * slope[0] + dx[0] * dx[0] * slope[1]) / d;
    for i in 1..n - 1 {
        sub[i] = dx[i];
        diag[i] = 2.0 * (dx[i - 1] + dx[i]);
        sup[i] = dx[i - 1];
        rhs[i] = 3.0 * (dx[i] * slope[i - 1] + dx[i - 1] * slope[i]);
    }
    let d = x[n - 1] - x[n - 3];
    diag[n - 1] = dx[n - 3];
    sub[n - 1] = d;
    rhs[n - 1] = (dx[n - 2] * dx[n - 2] * slope[n - 3]
        + (2.0 * d + dx[n - 2]) * dx[n - 3] * slope[n - 2])
        / d;
    // Thomas algorithm; the system is well conditioned for increasing knots.
    for i in 1..n {
        let m = sub[i] / diag[i - 1];
        diag[i] -= m * sup[i - 1];
        rhs[i] -= m * rhs[i - 1];
    }
    let mut s = vec![0.0; n];
    s[n - 1] = rhs[n - 1] / diag[n - 1];
    for i in (0..n - 1).rev() {
        s[i] = (rhs[i] - sup[i] * s[i + 1]) / diag[i];
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reproduces_cubics_exactly_on_uneven_knots() {
        let x = [0.0, 0.3, 0.5, 1.1, 1.2, 2.0, 2.6];
        let f = |t: f64| 1.0 - 2.0 * t + 0.5 * t * t - 0.25 * t * t * t;
        let y: Vec<f64> = x.iter().map(|&t| f(t)).collect();
        let sp = Spline::new(&x, &y);
        for t in [0.0, 0.1, 0.77, 1.15, 2.59] {
            assert!((sp.eval(t) - f(t)).abs() < 1e-12, "at {t}");
        }
        // ∫_0.2^2.5 f and ∫ (2.5 - y) f, by the antiderivatives.
        let big_f = |t: f64| t - t * t + t.powi(3) / 6.0 - t.powi(4) / 16.0;
        let tf = |t: f64| t * t / 2.0 - 2.0 * t.powi(3) / 3.0 + t.powi(4) / 8.0 - t.powi(5) / 20.0;
        let exact = big_f(2.5) - big_f(0.2);
        assert!((sp.integral(0.2, 2.5) - exact).abs() < 1e-12);
        let weighted = 2.5 * exact - (tf(2.5) - tf(0.2));
        assert!((sp.integral_weighted(0.2, 2.5, 2.5, -1.0) - weighted).abs() < 1e-12);
    }

    #[test]
    fn smooth_function_converges_at_fourth_order() {
        let err = |n: usize| {
            let x: Vec<f64> = (0..=n).map(|i| i as f64 / n as f64).collect();
            let y: Vec<f64> = x.iter().map(|&t| (3.0 * t).sin()).collect();
            let sp = Spline::new(&x, &y);
            (0..1000)
                .map(|k| {
                    let t = k as f64 / 999.0;
                    (sp.eval(t) - (3.0 * t).sin()).abs()
                })
                .fold(0.0, f64::max)
        };
        let order = (err(10) / err(20)).log2();
        assert!(order > 3.7, "observed order {order}");
    }
}
