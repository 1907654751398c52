//! Least-squares trigonometric fit of S in time with H harmonics of the
//! heart rate: S, S_t and S_tt become analytic and periodic.

use nalgebra::DMatrix;

use super::error::InputError;

/// Basis of the fit: index 0 is the constant, 2k-1 is cos(k w t), 2k is sin(k w t).
#[derive(Debug, Clone, Copy)]
pub struct TrigBasis {
    pub harmonics: usize,
    pub omega: f64,
}

impl TrigBasis {
    pub fn new(harmonics: usize, period_s: f64) -> Self {
        Self {
            harmonics,
            omega: 2.0 * std::f64::consts::PI / period_s,
        }
    }

    pub fn len(&self) -> usize {
        2 * self.harmonics + 1
    }

    pub fn is_empty(&self) -> bool {
        false
    }

    /// Values of the basis functions and of their first and second time
    /// derivatives at time `t` (seconds), written into the three slices.
    pub fn eval(&self, t: f64, v: &mut [f64], d1: &mut [f64], d2: &mut [f64]) {
        v[0] = 1.0;
        d1[0] = 0.0;
        d2[0] = 0.0;
        let (s1, c1) = (self.omega * t).sin_cos();
        // cos/sin of k w t by the angle-addition recurrence: one sin_cos per time.
        let (mut ck, mut sk) = (1.0, 0.0);
        for k in 1..=self.harmonics {
            (ck, sk) = (ck * c1 - sk * s1, sk * c1 + ck * s1);
            let w = k as f64 * self.omega;
            v[2 * k - 1] = ck;
            v[2 * k] = sk;
            d1[2 * k - 1] = -w * sk;
            d1[2 * k] = w * ck;
            d2[2 * k - 1] = -w * w * ck;
            d2[2 * k] = -w * w * sk;
        }
    }
}

/// The fitted coefficients at every table position, and the fit's misfit.
#[derive(Debug, Clone)]
pub struct TrigFit {
    pub basis: TrigBasis,
    /// `coeffs[m][j]`: coefficient of basis function m at position j.
    pub coeffs: Vec<Vec<f64>>,
    /// RMS of (data - fit) over all samples, cm².
    pub residual_rms_cm2: f64,
    /// RMS of the pulsatile part of the fit (all harmonics k >= 1), cm².
    pub pulsatile_rms_cm2: f64,
}

/// Fits every column (position) of `areas[i][j]` sampled at `times_s[i]`.
pub fn fit(basis: TrigBasis, times_s: &[f64], areas: &[Vec<f64>]) -> Result<TrigFit, InputError> {
    let n = times_s.len();
    let m = basis.len();
    let nx = areas.first().map_or(0, Vec::len);
    let mut design = DMatrix::<f64>::zeros(n, m);
    let (mut v, mut d1, mut d2) = (vec![0.0; m], vec![0.0; m], vec![0.0; m]);
    for (i, &t) in times_s.iter().enumerate() {
        basis.eval(t, &mut v, &mut d1, &mut d2);
        for (k, &b) in v.iter().enumerate() {
            design[(i, k)] = b;
        }
    }
    let svd = design.clone().svd(true, true);
    let smax = svd.singular_values.max();
    let smin = svd.singular_values.min();
    if smin.is_nan() || smin <= 1e-8 * smax {
        return Err(InputError::new(
            "phases",
            format!(
                "the phases cannot determine {} harmonics (they are too unevenly spread over the cycle)",
                basis.harmonics
            ),
        ));
    }
    let pinv = svd
        .pseudo_inverse(1e-12 * smax)
        .map_err(|e| InputError::new("phases", format!("trigonometric fit failed: {e}")))?;
    let data = DMatrix::from_fn(n, nx, |i, j| areas[i][j]);
    let c = &pinv * &data;
    let resid = &data - &design * &c;
    let residual_rms_cm2 = (resid.norm_squared() / (n * nx).max(1) as f64).sqrt();
    let mut pulsatile = c.clone();
    pulsatile.row_mut(0).fill(0.0);
    let pulsatile_rms_cm2 = ((&design * &pulsatile).norm_squared() / (n * nx).max(1) as f64).sqrt();
    let coeffs = (0..m).map(|k| c.row(k).iter().copied().collect()).collect();
    Ok(TrigFit {
        basis,
        coeffs,
        residual_rms_cm2,
        pulsatile_rms_cm2,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn recovers_a_trigonometric_polynomial_and_its_derivatives() {
        let period = 0.8;
        let basis = TrigBasis::new(3, period);
        let w = basis.omega;
        let f = |t: f64| {
            5.0 + 0.3 * (w * t).cos() - 0.2 * (2.0 * w * t).sin() + 0.05 * (3.0 * w * t).cos()
        };
        let ft = |t: f64| {
            -0.3 * w * (w * t).sin()
                - 0.4 * w * (2.0 * w * t).cos()
                - 0.15 * w * (3.0 * w * t).sin()
        };
        let times: Vec<f64> = (0..10).map(|i| i as f64 * period / 10.0).collect();
        let areas: Vec<Vec<f64>> = times.iter().map(|&t| vec![f(t), 2.0 * f(t)]).collect();
        let fit = fit(basis, &times, &areas).unwrap();
        assert!(fit.residual_rms_cm2 < 1e-12);
        let m = basis.len();
        let (mut v, mut d1, mut d2) = (vec![0.0; m], vec![0.0; m], vec![0.0; m]);
        for t in [0.013, 0.31, 0.77] {
            basis.eval(t, &mut v, &mut d1, &mut d2);
            let s: f64 = (0..m).map(|k| fit.coeffs[k][1] * v[k]).sum();
            let st: f64 = (0..m).map(|k| fit.coeffs[k][0] * d1[k]).sum();
            assert!((s - 2.0 * f(t)).abs() < 1e-12);
            assert!((st - ft(t)).abs() < 1e-10);
        }
    }

    #[test]
    fn clustered_phases_are_refused() {
        let basis = TrigBasis::new(3, 1.0);
        let times: Vec<f64> = (0..7).map(|i| i as f64 * 1e-9).collect();
        let areas = vec![vec![1.0]; 7];
        let err = fit(basis, &times, &areas).unwrap_err();
        assert_eq!(err.field, "phases");
    }
}
