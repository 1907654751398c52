//! The wall of every phase as a smooth surface, and its cut perpendicular
//! to the centerline: centre (u, v) and radius at ANGLES angles per slice,
//! smoothed along the slices by a penalised spline (Whittaker: second
//! differences, factorised once) and over the cycle by the engine's
//! trigonometric fit; then splines in the slice direction, the centerline
//! from the smoothed centres, and the area of the plane cut normal to it.

use nalgebra::{Complex, DMatrix, DVector};

use crate::engine::spline::Spline;
use crate::engine::trig::{TrigBasis, fit};

use super::contour::{MeasureError, PhaseContours, SliceContour};
use super::snake::centroid;

/// Angles of the radial wall function and of the perpendicular cut.
pub const ANGLES: usize = 64;
/// Penalty of the wall smoother along the slices (second differences, per
/// slice): passes wavelengths above ~2 cm at 1 mm slices.
pub const SMOOTHING: f64 = 100.0;
/// Slices that share an area error once the smoother has passed over
/// independent per-slice errors: the integrated correlation time of white
/// noise through it, H(0)² / ∫ H² df with H(f) = 1 / (1 + λ (2 sin πf)⁴)
/// at λ = SMOOTHING.
pub const ERROR_CORRELATION_SLICES: f64 = 11.875;

/// The smoothed wall of every phase: centre (u, v) and radius at ANGLES
/// angles, as splines in w.
pub(super) struct Surface {
    /// [phase] -> (cu, cv, radius splines), all in w.
    phases: Vec<(Spline, Spline, Vec<Spline>)>,
    w_range: (f64, f64),
}

/// The cardiac cycle the wall is fitted over: its phases, the heart rate,
/// and how many harmonics the fit keeps (None: all the phases resolve).
#[derive(Debug, Clone, Copy)]
pub(super) struct Cycle<'a> {
    pub harmonics: Option<usize>,
    pub phases_percent: &'a [f64],
    pub heart_rate: f64,
}

impl Surface {
    pub(super) fn build(
        contours: &[PhaseContours],
        tracked: &[usize],
        passed_over: &[bool],
        slice_local: &[[f64; 3]],
        spacing: [f64; 2],
        cycle: Cycle,
    ) -> Result<Self, MeasureError> {
        let Cycle {
            harmonics,
            phases_percent,
            heart_rate,
        } = cycle;
        let n = tracked.len();
        let np = contours.len();
        let cols = 2 + ANGLES;
        // values[p] is n x cols: cu, cv, r_0..r_{ANGLES-1}, mm.
        let mut values: Vec<DMatrix<f64>> = Vec::with_capacity(np);
        for pc in contours {
            let mut m = DMatrix::<f64>::zeros(n, cols);
            for (i, &k) in tracked.iter().enumerate() {
                let c = pc.slices.iter().find(|c| c.slice == k);
                let c =
                    c.ok_or_else(|| MeasureError::Segment(format!("slice {k} has no contour")))?;
                let o = slice_local[k];
                let mm: Vec<[f64; 2]> = c
                    .points_px
                    .iter()
                    .map(|p| [o[0] + p[1] * spacing[1], o[1] + p[0] * spacing[0]])
                    .collect();
                let (cen, radii) = radial(&mm);
                m[(i, 0)] = cen[0];
                m[(i, 1)] = cen[1];
                for j in 0..ANGLES {
                    m[(i, 2 + j)] = radii[j];
                }
            }
            values.push(m);
        }
        // Along the slices: (I + lambda D'D) y = x, factorised once.
        let mut d = DMatrix::<f64>::zeros(n.saturating_sub(2), n);
        for i in 0..n.saturating_sub(2) {
            d[(i, i)] = 1.0;
            d[(i, i + 1)] = -2.0;
            d[(i, i + 2)] = 1.0;
        }
        let penalty = SMOOTHING * d.transpose() * &d;
        let singular = || MeasureError::Segment("the wall smoother is singular".into());
        let chol = (DMatrix::<f64>::identity(n, n) + &penalty)
            .cholesky()
            .ok_or_else(singular)?;
        // Slices the surface passes over weigh nothing: (W + λ D'D) y = W x.
        let weights: Vec<f64> = passed_over
            .iter()
            .map(|&p| if p { 0.0 } else { 1.0 })
            .collect();
        if weights.iter().all(|&w| w == 1.0) {
            for m in &mut values {
                *m = chol.solve(m);
            }
        } else {
            let w = DMatrix::from_diagonal(&DVector::from_vec(weights));
            let weighted = (&w + &penalty).cholesky().ok_or_else(singular)?;
            for m in &mut values {
                *m = weighted.solve(&(&w * &*m));
            }
        }
        // Over the cycle: the periodic trigonometric fit.
        let period = 60.0 / heart_rate;
        let times: Vec<f64> = phases_percent.iter().map(|p| p / 100.0 * period).collect();
        let h = harmonics
            .unwrap_or(usize::MAX)
            .min(np.saturating_sub(1) / 2);
        if np > 1 && h > 0 {
            let basis = TrigBasis::new(h, period);
            let data: Vec<Vec<f64>> = (0..np)
                .map(|p| values[p].iter().copied().collect())
                .collect();
            let f = fit(basis, &times, &data)
                .map_err(|e| MeasureError::Segment(format!("periodic wall fit: {e}")))?;
            let mb = basis.len();
            let (mut v, mut d1, mut d2) = (vec![0.0; mb], vec![0.0; mb], vec![0.0; mb]);
            for (p, &t) in times.iter().enumerate() {
                basis.eval(t, &mut v, &mut d1, &mut d2);
                let fitted: Vec<f64> = (0..n * cols)
                    .map(|idx| (0..mb).map(|m| f.coeffs[m][idx] * v[m]).sum())
                    .collect();
                values[p] = DMatrix::from_column_slice(n, cols, &fitted);
            }
        }
        let mut ws: Vec<f64> = tracked.iter().map(|&k| slice_local[k][2]).collect();
        let reversed = ws.len() > 1 && ws[0] > ws[ws.len() - 1];
        if reversed {
            ws.reverse();
        }
        let phases = values
            .iter()
            .map(|m| {
                let col = |j: usize| {
                    let mut c: Vec<f64> = m.column(j).iter().copied().collect();
                    if reversed {
                        c.reverse();
                    }
                    Spline::new(&ws, &c)
                };
                (col(0), col(1), (0..ANGLES).map(|j| col(2 + j)).collect())
            })
            .collect();
        Ok(Self {
            phases,
            w_range: (ws[0], ws[ws.len() - 1]),
        })
    }

    /// Areas perpendicular to the centerline every 1 mm from `start_w`,
    /// going in the direction `dir` (+1/-1 in w), up to `length_cm`.
    #[allow(clippy::type_complexity)]
    pub(super) fn cut(
        &self,
        start_w: f64,
        dir: f64,
        length_cm: f64,
    ) -> Result<(Vec<Vec<f64>>, Vec<[f64; 3]>, Vec<f64>, f64), MeasureError> {
        const DW: f64 = 0.05;
        let (wa, wb) = self.w_range;
        // Arc length per phase on a fine grid in w.
        let mut arcs: Vec<Vec<(f64, f64)>> = Vec::new();
        let mut reach = f64::MAX;
        for (cu, cv, _) in &self.phases {
            let mut s = 0.0;
            let mut wv = start_w;
            let mut table = vec![(0.0, wv)];
            let deriv = |sp: &Spline, x: f64| (sp.eval(x + 1e-3) - sp.eval(x - 1e-3)) / 2e-3;
            while (wv + dir * DW - wa) * (wv + dir * DW - wb) <= 0.0 {
                let mid = wv + dir * DW / 2.0;
                let (du, dv) = (deriv(cu, mid), deriv(cv, mid));
                s += DW * (1.0 + du * du + dv * dv).sqrt();
                wv += dir * DW;
                table.push((s, wv));
            }
            reach = reach.min(s);
            arcs.push(table);
        }
        // Stay clear of the last slices, where the smoother has one side only.
        let usable_mm = (length_cm * 10.0).min(reach - 2.0);
        if usable_mm < 10.0 {
            return Err(MeasureError::Segment(format!(
                "only {:.1} mm of vessel could be followed from the start",
                reach.max(0.0)
            )));
        }
        let npos = usable_mm.floor() as usize + 1;
        let positions: Vec<f64> = (0..npos).map(|m| m as f64 / 10.0).collect();
        let mut areas = vec![vec![0.0; npos]; self.phases.len()];
        let mut center_sum = vec![[0.0; 3]; npos];
        let mut cos_sum = 0.0;
        for (p, (cu, cv, radii)) in self.phases.iter().enumerate() {
            let table = &arcs[p];
            let mut j = 0;
            for m in 0..npos {
                let s = m as f64;
                while j + 1 < table.len() && table[j + 1].0 < s {
                    j += 1;
                }
                let (s0, w0) = table[j];
                let (s1, w1) = table[(j + 1).min(table.len() - 1)];
                let wm = if s1 > s0 {
                    w0 + (s - s0) / (s1 - s0) * (w1 - w0)
                } else {
                    w0
                };
                let c = [cu.eval(wm), cv.eval(wm), wm];
                let deriv = |sp: &Spline| (sp.eval(wm + 1e-3) - sp.eval(wm - 1e-3)) / 2e-3;
                let t = normalize([deriv(cu), deriv(cv), 1.0]);
                cos_sum += t[2];
                areas[p][m] = perpendicular_area(c, t, cu, cv, radii) / 100.0;
                for k in 0..3 {
                    center_sum[m][k] += c[k] / self.phases.len() as f64;
                }
            }
        }
        let tilt = (cos_sum / (npos * self.phases.len()) as f64)
            .clamp(-1.0, 1.0)
            .acos()
            .to_degrees();
        Ok((areas, center_sum, positions, tilt))
    }
}

/// Per tracked slice, whether the wall surface passes over it (fitted
/// with weight 0): where any phase's contour was bridged, has calcium
/// beside it, or stands out of its neighbours (see [`outliers`]), and the
/// slices either side, in every phase alike. An error that differs
/// between phases is pulsatile, and the wave speed reads the pulsation:
/// passing over a slice in some phases only would leave it there. Calcium
/// and outliers are passed over only while they are a minority of the
/// slices (else the surface would have too little left to pass over them
/// with).
pub(super) fn passed_over(contours: &[PhaseContours], tracked: &[usize]) -> Vec<bool> {
    let flagged = |test: fn(&SliceContour) -> bool| -> Vec<bool> {
        tracked
            .iter()
            .map(|&k| {
                contours
                    .iter()
                    .any(|pc| pc.slices.iter().any(|c| c.slice == k && test(c)))
            })
            .collect()
    };
    let bridged = flagged(|c| c.bridged);
    let minority = |v: Vec<bool>| {
        let n = v.iter().filter(|&&c| c).count();
        if 3 * n < v.len() {
            v
        } else {
            vec![false; v.len()]
        }
    };
    let calcium = minority(flagged(|c| c.calcium));
    let odd = minority(outliers(contours, tracked, &bridged));
    let out: Vec<bool> = (0..tracked.len())
        .map(|i| bridged[i] || calcium[i] || odd[i])
        .collect();
    (0..tracked.len())
        .map(|i| (i.saturating_sub(1)..=(i + 1).min(tracked.len() - 1)).any(|j| out[j]))
        .collect()
}

/// Slices whose contours stand out of their neighbours' beyond what the
/// noise does: a small branch's or a plaque's leak that neither jumps the
/// area by a fifth nor breaks the contour's roundness still adds a few per
/// cent to the area and a third to its pulsation on a slice or two (seen
/// on anatomical phantoms). Per slice, the second difference along the
/// slices of the phases' mean area, beyond 6 robust standard deviations
/// of all slices', or the sum over phases of the squared second
/// differences of the pulsatile area, beyond 4 times its median (for 10
/// phases, a chance of about 1 in 10,000 per slice); neither scatter is
/// taken below [`OUTLIER_FLOOR`] of the area.
/// The least scatter of the outlier test, as a fraction of the area.
const OUTLIER_FLOOR: f64 = 1e-3;

fn outliers(contours: &[PhaseContours], tracked: &[usize], skip: &[bool]) -> Vec<bool> {
    let (n, np) = (tracked.len(), contours.len());
    if n < 7 || np == 0 {
        return vec![false; n];
    }
    let area: Vec<Vec<f64>> = contours
        .iter()
        .map(|pc| {
            tracked
                .iter()
                .zip(skip)
                .map(|(&k, &s)| {
                    let c = pc.slices.iter().find(|c| c.slice == k);
                    match c {
                        Some(c) if !s => c.area_mm2,
                        _ => f64::NAN,
                    }
                })
                .collect()
        })
        .collect();
    let mean: Vec<f64> = (0..n)
        .map(|i| area.iter().map(|a| a[i]).sum::<f64>() / np as f64)
        .collect();
    let second = |v: &[f64], i: usize| v[i - 1] - 2.0 * v[i] + v[i + 1];
    let (mut d_mean, mut d_pulse) = (vec![f64::NAN; n], vec![f64::NAN; n]);
    for i in 1..n - 1 {
        d_mean[i] = second(&mean, i);
        d_pulse[i] = area
            .iter()
            .map(|a| {
                let z: Vec<f64> = (i - 1..=i + 1).map(|j| a[j] - mean[j]).collect();
                (z[0] - 2.0 * z[1] + z[2]).powi(2)
            })
            .sum();
    }
    let median = |v: &[f64]| -> f64 {
        let mut w: Vec<f64> = v.iter().copied().filter(|x| x.is_finite()).collect();
        if w.is_empty() {
            return f64::NAN;
        }
        let k = w.len() / 2;
        *w.select_nth_unstable_by(k, f64::total_cmp).1
    };
    // Noise-free images leave almost no scatter: a floor of 0.1 % of the
    // area keeps the pixel grid's own wiggles from counting as outliers.
    let floor = OUTLIER_FLOOR * median(&mean);
    let centre = median(&d_mean);
    let deviations: Vec<f64> = d_mean.iter().map(|d| (d - centre).abs()).collect();
    let spread = (1.4826 * median(&deviations)).max(floor);
    let pulse = median(&d_pulse).max(floor * floor * np as f64);
    (0..n)
        .map(|i| (d_mean[i] - centre).abs() > 6.0 * spread || d_pulse[i] > 4.0 * pulse)
        .collect()
}

fn normalize(v: [f64; 3]) -> [f64; 3] {
    let n = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
    [v[0] / n, v[1] / n, v[2] / n]
}

fn cross(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    super::layout::cross(a, b)
}

/// Radius of the wall at angle `theta` around its centre, at `w`.
fn radius_at(radii: &[Spline], theta: f64, w: f64) -> f64 {
    let x = theta.rem_euclid(std::f64::consts::TAU) / std::f64::consts::TAU * ANGLES as f64;
    let j = x.floor() as usize % ANGLES;
    let f = x - x.floor();
    (1.0 - f) * radii[j].eval(w) + f * radii[(j + 1) % ANGLES].eval(w)
}

/// The area of the wall's cut by the plane through `c` normal to `t`: the
/// polar integral 1/2 sum rho² dphi over ANGLES rays from c.
fn perpendicular_area(c: [f64; 3], t: [f64; 3], cu: &Spline, cv: &Spline, radii: &[Spline]) -> f64 {
    let a = if t[0].abs() < 0.9 {
        [1.0, 0.0, 0.0]
    } else {
        [0.0, 1.0, 0.0]
    };
    let e1 = normalize(cross(t, a));
    let e2 = cross(t, e1);
    let r_guess = radius_at(radii, 0.0, c[2]);
    let mut sum = 0.0;
    for j in 0..ANGLES {
        let phi = std::f64::consts::TAU * j as f64 / ANGLES as f64;
        let dir = [
            phi.cos() * e1[0] + phi.sin() * e2[0],
            phi.cos() * e1[1] + phi.sin() * e2[1],
            phi.cos() * e1[2] + phi.sin() * e2[2],
        ];
        let outside = |s: f64| {
            let q = [c[0] + s * dir[0], c[1] + s * dir[1], c[2] + s * dir[2]];
            let (du, dv) = (q[0] - cu.eval(q[2]), q[1] - cv.eval(q[2]));
            (du * du + dv * dv).sqrt() - radius_at(radii, dv.atan2(du), q[2])
        };
        let (mut lo, mut hi) = (0.0, 3.0 * r_guess.max(1.0));
        if outside(hi) < 0.0 {
            sum += hi * hi;
            continue;
        }
        for _ in 0..40 {
            let mid = 0.5 * (lo + hi);
            if outside(mid) < 0.0 {
                lo = mid;
            } else {
                hi = mid;
            }
            if hi - lo < 1e-6 {
                break;
            }
        }
        let rho = 0.5 * (lo + hi);
        sum += rho * rho;
    }
    0.5 * sum * std::f64::consts::TAU / ANGLES as f64
}

/// Harmonics of the radial function fitted to a contour's points: features
/// down to 2π/32 of the circumference (2.3 mm on a 12 mm lumen).
const RADIAL_HARMONICS: usize = 16;

/// Centroid (u, v) of a contour in mm and its radius at ANGLES angles: the
/// least-squares Fourier series of the points' radius in angle
/// (RADIAL_HARMONICS harmonics), exact for a circle. Every point then
/// weighs the same in the area. Reading the radius between the two points
/// either side of each of ANGLES rays instead weighs the points by where
/// they fall between the rays (with 96 points on 64 rays, in a pattern of
/// period three points), so the edge's pixel-scale errors along the
/// contour reach the area: ±0.001 cm² on a lumen of 4 cm², the same along
/// a straight vessel that stays put on the grid and different in each
/// phase (the contours' own areas: ±0.00025).
fn radial(pts: &[[f64; 2]]) -> ([f64; 2], Vec<f64>) {
    let (c, polar) = polar(pts);
    let radii = fourier_radii(&polar).unwrap_or_else(|| interpolated_radii(polar));
    (c, radii)
}

/// A contour's centroid and its points' (angle, radius) about it.
fn polar(pts: &[[f64; 2]]) -> ([f64; 2], Vec<(f64, f64)>) {
    let c = centroid(pts);
    let polar = pts
        .iter()
        .map(|p| {
            let (du, dv) = (p[0] - c[0], p[1] - c[1]);
            (dv.atan2(du), (du * du + dv * dv).sqrt())
        })
        .collect();
    (c, polar)
}

/// The radial function's least-squares Fourier series at ANGLES angles,
/// None where the points cannot determine it. The normal equations'
/// entries are sums of products of harmonics, so all of them come from the
/// points' power sums S_m = Σ e^(i m θ) for m up to twice the harmonics
/// (a few thousand operations a contour rather than a product of the
/// whole design matrix).
fn fourier_radii(polar: &[(f64, f64)]) -> Option<Vec<f64>> {
    let k = RADIAL_HARMONICS.min(polar.len().saturating_sub(1) / 4);
    if k == 0 {
        return None;
    }
    let mut sums = vec![Complex::new(0.0, 0.0); 2 * k + 1];
    let mut rhs = vec![Complex::new(0.0, 0.0); k + 1];
    for &(th, r) in polar {
        let z = Complex::from_polar(1.0, th);
        let mut zm = Complex::new(1.0, 0.0);
        for (m, s) in sums.iter_mut().enumerate() {
            *s += zm;
            if m <= k {
                rhs[m] += zm * r;
            }
            zm *= z;
        }
    }
    // S_-m is the conjugate of S_m.
    let s = |m: i64| {
        let v = sums[m.unsigned_abs() as usize];
        if m < 0 { v.conj() } else { v }
    };
    // Column j: 0 the constant (cos 0θ), 2h - 1 cos hθ, 2h sin hθ.
    let dot = |i: usize, j: usize| -> f64 {
        let part = |c: usize| c.div_ceil(2) as i64;
        let (h, g) = (part(i), part(j));
        match (i == 0 || i % 2 == 1, j == 0 || j % 2 == 1) {
            (true, true) => 0.5 * (s(h - g).re + s(h + g).re),
            (false, false) => 0.5 * (s(h - g).re - s(h + g).re),
            // cos hθ sin gθ.
            (true, false) => 0.5 * (s(g + h).im + s(g - h).im),
            (false, true) => 0.5 * (s(h + g).im + s(h - g).im),
        }
    };
    let m = 2 * k + 1;
    let ata = DMatrix::from_fn(m, m, dot);
    let atb = DVector::from_fn(m, |i, _| match i {
        0 => rhs[0].re,
        i if i % 2 == 1 => rhs[i.div_ceil(2)].re,
        i => rhs[i / 2].im,
    });
    let coef = ata.cholesky()?.solve(&atb);
    let radii = (0..ANGLES)
        .map(|j| {
            let th = std::f64::consts::TAU * j as f64 / ANGLES as f64;
            (1..=k).fold(coef[0], |acc, h| {
                let (sn, cs) = (h as f64 * th).sin_cos();
                acc + coef[2 * h - 1] * cs + coef[2 * h] * sn
            })
        })
        .collect();
    Some(radii)
}

/// The radius at ANGLES angles, linear in angle between the points either
/// side (exact for a circle).
fn interpolated_radii(mut polar: Vec<(f64, f64)>) -> Vec<f64> {
    polar
        .iter_mut()
        .for_each(|p| p.0 = p.0.rem_euclid(std::f64::consts::TAU));
    polar.sort_by(|a, b| a.0.total_cmp(&b.0));
    let n = polar.len();
    (0..ANGLES)
        .map(|j| {
            let th = std::f64::consts::TAU * j as f64 / ANGLES as f64;
            let k = polar.partition_point(|p| p.0 < th);
            let a = if k == 0 {
                (polar[n - 1].0 - std::f64::consts::TAU, polar[n - 1].1)
            } else {
                polar[k - 1]
            };
            let b = if k == n {
                (polar[0].0 + std::f64::consts::TAU, polar[0].1)
            } else {
                polar[k]
            };
            let f = if b.0 > a.0 {
                (th - a.0) / (b.0 - a.0)
            } else {
                0.0
            };
            a.1 + f * (b.1 - a.1)
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A contour's edge errors that alternate from point to point (here of
    /// period three points, 0.01 mm on a 15 mm circle of 96 points) leave
    /// the area from the radial function at the circle's, whatever the
    /// points' rotation against the rays: within 10⁻⁴ mm². Read between the
    /// points either side of each ray, the same errors move it by up to
    /// 0.24 mm², differently at each rotation.
    #[test]
    fn every_contour_point_weighs_the_same_in_the_area() {
        let fan = |radii: &[f64]| {
            radii.iter().map(|r| r * r).sum::<f64>() * 0.5 * std::f64::consts::TAU / ANGLES as f64
        };
        let (r0, n) = (15.0, 96);
        let truth = std::f64::consts::PI * r0 * r0;
        let mut interpolated_worst: f64 = 0.0;
        for step in 0..12 {
            let rot = step as f64 * 0.01;
            let pts: Vec<[f64; 2]> = (0..n)
                .map(|i| {
                    let th = rot + std::f64::consts::TAU * i as f64 / n as f64;
                    let r = r0 + 0.01 * (std::f64::consts::TAU * i as f64 / 3.0).cos();
                    [10.0 + r * th.cos(), 20.0 + r * th.sin()]
                })
                .collect();
            let (_, radii) = radial(&pts);
            assert!(
                (fan(&radii) - truth).abs() < 1e-4,
                "rotation {rot}: {}",
                fan(&radii) - truth
            );
            let (_, points) = polar(&pts);
            interpolated_worst =
                interpolated_worst.max((fan(&interpolated_radii(points)) - truth).abs());
        }
        assert!(interpolated_worst > 0.1, "{interpolated_worst}");
    }

    /// The series from power sums is the least-squares fit: against the
    /// design matrix solved by SVD, on 90 unevenly spaced points of a
    /// wobbly ellipse, to 10⁻⁹ mm at every ray.
    #[test]
    fn the_power_sums_give_the_least_squares_series() {
        let k = RADIAL_HARMONICS;
        let polar: Vec<(f64, f64)> = (0..90)
            .map(|i| {
                let th = std::f64::consts::TAU * (i as f64 + 0.4 * (i as f64 * 1.7).sin()) / 90.0;
                (
                    th,
                    12.0 + 1.2 * (2.0 * th).cos() + 0.3 * (5.0 * th + 1.0).sin(),
                )
            })
            .collect();
        let fast = fourier_radii(&polar).expect("series");
        // Column j of the series at angle th.
        let basis = |j: usize, th: f64| {
            let h = j.div_ceil(2) as f64;
            match j {
                0 => 1.0,
                j if j % 2 == 1 => (h * th).cos(),
                _ => (h * th).sin(),
            }
        };
        let design = DMatrix::from_fn(polar.len(), 2 * k + 1, |i, j| basis(j, polar[i].0));
        let r = DVector::from_iterator(polar.len(), polar.iter().map(|p| p.1));
        let coef = design.svd(true, true).solve(&r, 1e-12).expect("svd");
        for (j, f) in fast.iter().enumerate() {
            let th = std::f64::consts::TAU * j as f64 / ANGLES as f64;
            let slow: f64 = (0..2 * k + 1).map(|c| coef[c] * basis(c, th)).sum();
            assert!((f - slow).abs() < 1e-9, "ray {j}: {f} against {slow}");
        }
    }

    /// The stated correlation against a quadrature of the smoother's
    /// transfer function on 2·10⁵ points.
    #[test]
    fn the_smoother_shares_an_error_over_the_stated_slices() {
        let points = 200_000;
        let integral: f64 = (0..points)
            .map(|i| {
                let f = -0.5 + (i as f64 + 0.5) / points as f64;
                let s = 2.0 * (std::f64::consts::PI * f).sin();
                (1.0 / (1.0 + SMOOTHING * s.powi(4))).powi(2) / points as f64
            })
            .sum();
        assert!((1.0 / integral / ERROR_CORRELATION_SLICES - 1.0).abs() < 1e-3);
    }
}
