//! Scalar root bracketing and minimisation on a bracket. Small and local on
//! purpose: the objective is partial (undefined where no admissible solution
//! exists), which the general-purpose solvers do not model.

/// Illinois (modified regula falsi) root of `f` on [a, b] where f(a) and
/// f(b) have opposite signs; falls back to bisection when `f` is undefined
/// (NaN) at a trial point. Stops when the bracket is narrower than `xtol`.
pub fn root_bracketed(mut f: impl FnMut(f64) -> f64, mut a: f64, mut b: f64, xtol: f64) -> f64 {
    let (mut fa, mut fb) = (f(a), f(b));
    if fa == 0.0 {
        return a;
    }
    if fb == 0.0 {
        return b;
    }
    let mut side = 0i8;
    for _ in 0..200 {
        if (b - a).abs() <= xtol {
            break;
        }
        let mut x = (a * fb - b * fa) / (fb - fa);
        if !x.is_finite() || x <= a.min(b) || x >= a.max(b) {
            x = 0.5 * (a + b);
        }
        let mut fx = f(x);
        if fx.is_nan() {
            x = 0.5 * (a + b);
            fx = f(x);
            if fx.is_nan() {
                // Undefined in the middle: shrink towards the defined end a.
                b = x;
                fb = f64::NAN;
                continue;
            }
        }
        if fx == 0.0 {
            return x;
        }
        if fb.is_nan() || (fx > 0.0) == (fb > 0.0) {
            b = x;
            fb = fx;
            if side == -1 {
                fa *= 0.5;
            }
            side = -1;
        } else {
            a = x;
            fa = fx;
            if side == 1 {
                fb *= 0.5;
            }
            side = 1;
        }
    }
    0.5 * (a + b)
}

/// Bisection for the boundary between `pred(a) == true` and `pred(b) == false`.
/// Returns the point on the `true` side.
pub fn boundary(mut pred: impl FnMut(f64) -> bool, mut a: f64, mut b: f64, xtol: f64) -> f64 {
    for _ in 0..200 {
        if (b - a).abs() <= xtol {
            break;
        }
        let m = 0.5 * (a + b);
        if pred(m) {
            a = m;
        } else {
            b = m;
        }
    }
    a
}

/// Brent's minimisation of `f` on [a, b] (golden section with parabolic
/// steps). Non-finite values are treated as worse than any finite one.
pub fn minimize(mut f: impl FnMut(f64) -> f64, a: f64, b: f64, xtol: f64) -> (f64, f64) {
    const GOLD: f64 = 0.381_966_011_250_105;
    let (mut a, mut b) = (a.min(b), a.max(b));
    let mut fv_of = |x: f64| {
        let y = f(x);
        if y.is_finite() { y } else { f64::MAX }
    };
    let mut x = a + GOLD * (b - a);
    let mut fx = fv_of(x);
    let (mut w, mut v, mut fw, mut fv) = (x, x, fx, fx);
    let (mut d, mut e) = (0.0f64, 0.0f64);
    for _ in 0..200 {
        let xm = 0.5 * (a + b);
        let tol1 = xtol + 1e-12 * x.abs();
        let tol2 = 2.0 * tol1;
        if (x - xm).abs() <= tol2 - 0.5 * (b - a) {
            break;
        }
        let mut golden = true;
        if e.abs() > tol1 && fx < f64::MAX && fw < f64::MAX && fv < f64::MAX {
            let r = (x - w) * (fx - fv);
            let mut q = (x - v) * (fx - fw);
            let mut p = (x - v) * q - (x - w) * r;
            q = 2.0 * (q - r);
            if q > 0.0 {
                p = -p;
            }
            q = q.abs();
            if p.abs() < (0.5 * q * e).abs() && p > q * (a - x) && p < q * (b - x) {
                e = d;
                d = p / q;
                let u = x + d;
                if u - a < tol2 || b - u < tol2 {
                    d = if xm >= x { tol1 } else { -tol1 };
                }
                golden = false;
            }
        }
        if golden {
            e = if x >= xm { a - x } else { b - x };
            d = GOLD * e;
        }
        let u = if d.abs() >= tol1 {
            x + d
        } else {
            x + tol1.copysign(d)
        };
        let fu = fv_of(u);
        if fu <= fx {
            if u >= x {
                a = x;
            } else {
                b = x;
            }
            (v, fv, w, fw, x, fx) = (w, fw, x, fx, u, fu);
        } else {
            if u < x {
                a = u;
            } else {
                b = u;
            }
            if fu <= fw || w == x {
                (v, fv, w, fw) = (w, fw, u, fu);
            } else if fu <= fv || v == x || v == w {
                (v, fv) = (u, fu);
            }
        }
    }
    (x, fx)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn finds_roots_and_minima_of_known_functions() {
        let r = root_bracketed(|x| x * x * x - 2.0, 0.0, 3.0, 1e-14);
        assert!((r - 2f64.cbrt()).abs() < 1e-12);
        // Undefined (NaN) beyond 1.5: the root at sqrt(2) is still found.
        let r = root_bracketed(
            |x| if x > 1.5 { f64::NAN } else { x * x - 2.0 },
            0.0,
            3.0,
            1e-13,
        );
        assert!((r - 2f64.sqrt()).abs() < 1e-11, "{r}");
        let b = boundary(|x| x < 0.3, 0.0, 1.0, 1e-12);
        assert!((b - 0.3).abs() < 1e-11);
        let (x, fx) = minimize(|x| (x - 0.7).powi(2) + 1.0, -2.0, 5.0, 1e-10);
        assert!((x - 0.7).abs() < 1e-7 && (fx - 1.0).abs() < 1e-12);
        // Minimum at the bracket's edge.
        let (x, _) = minimize(|x| x, 1.0, 2.0, 1e-10);
        assert!((x - 1.0).abs() < 1e-8);
        let (x, _) = minimize(
            |x| {
                if x < 0.2 {
                    f64::INFINITY
                } else {
                    (x - 0.5).abs()
                }
            },
            0.0,
            1.0,
            1e-10,
        );
        assert!((x - 0.5).abs() < 1e-8);
    }
}
