//! Small image operations on one slice (or a region of it): Gaussian
//! smoothing, gradients, bilinear sampling.

/// A 2-D image, row-major, f32.
#[derive(Debug, Clone)]
pub struct Plane {
    pub rows: usize,
    pub cols: usize,
    pub data: Vec<f32>,
}

impl Plane {
    pub fn new(rows: usize, cols: usize) -> Self {
        Self {
            rows,
            cols,
            data: vec![0.0; rows * cols],
        }
    }

    /// A region of an i16 slice, rows r0..r0+rows, columns c0..c0+cols
    /// (clamped at the slice's border).
    pub fn crop(
        slice: &[i16],
        slice_cols: usize,
        r0: usize,
        c0: usize,
        rows: usize,
        cols: usize,
    ) -> Self {
        let mut p = Self::new(rows, cols);
        for r in 0..rows {
            let src = &slice[(r0 + r) * slice_cols + c0..(r0 + r) * slice_cols + c0 + cols];
            for (d, &s) in p.data[r * cols..(r + 1) * cols].iter_mut().zip(src) {
                *d = f32::from(s);
            }
        }
        p
    }

    pub fn at(&self, r: usize, c: usize) -> f32 {
        self.data[r * self.cols + c]
    }

    /// Bilinear value at (row y, column x), clamped to the border.
    pub fn sample(&self, y: f64, x: f64) -> f64 {
        let y = y.clamp(0.0, (self.rows - 1) as f64);
        let x = x.clamp(0.0, (self.cols - 1) as f64);
        let (r0, c0) = (y.floor() as usize, x.floor() as usize);
        let (r1, c1) = ((r0 + 1).min(self.rows - 1), (c0 + 1).min(self.cols - 1));
        let (fy, fx) = (y - r0 as f64, x - c0 as f64);
        let v = |r, c| f64::from(self.at(r, c));
        (1.0 - fy) * ((1.0 - fx) * v(r0, c0) + fx * v(r0, c1))
            + fy * ((1.0 - fx) * v(r1, c0) + fx * v(r1, c1))
    }
}

impl Plane {
    /// The gradient (d/dy, d/dx per pixel) at a point of the image smoothed
    /// by a Gaussian of `sigma` pixels (at most 4), the kernel and its
    /// derivative evaluated at the point itself (border values repeated).
    /// Interpolating a gradient computed on the grid instead makes an edge
    /// found on it lock to the grid as the lumen moves across it. The
    /// sampled kernels are corrected to sum exactly as the continuous ones
    /// integrate (the smoothing to 1, the derivative to 0 with unit first
    /// moment), so a flat image has no gradient and a ramp its slope at any
    /// point: summed raw, a 0.7 px derivative kernel leaks 0.04 % of the
    /// image's level into the gradient, by an amount that depends on where
    /// the point sits between pixels.
    pub fn gaussian_gradient_at(&self, y: f64, x: f64, sigma: f64) -> [f64; 2] {
        let (wy, ny) = point_kernels(y, sigma);
        let (wx, nx) = point_kernels(x, sigma);
        let (wy, wx) = (&wy[..ny], &wx[..nx]);
        let (rmax, cmax) = (self.rows as i64 - 1, self.cols as i64 - 1);
        let (mut gy, mut gx) = (0.0, 0.0);
        for &(i, w_y, d_y) in wy {
            let r = i.clamp(0, rmax) as usize;
            let row = &self.data[r * self.cols..(r + 1) * self.cols];
            let (mut sum_w, mut sum_d) = (0.0, 0.0);
            for &(j, w_x, d_x) in wx {
                let v = f64::from(row[j.clamp(0, cmax) as usize]);
                sum_w += v * w_x;
                sum_d += v * d_x;
            }
            gy += d_y * sum_w;
            gx += w_y * sum_d;
        }
        [gy, gx]
    }
}

/// The pixels around `t` with the Gaussian's weight and its derivative's
/// (d/dt), corrected so that the weights sum to 1, the derivative weights
/// to 0 and their first moment to 1.
fn point_kernels(t: f64, sigma: f64) -> ([(i64, f64, f64); 16], usize) {
    let radius = ((3.0 * sigma).ceil() as i64 + 1).min(8);
    let s2 = sigma * sigma;
    // exp(-d² / 2s²) for d = t - i, i rising: each weight is the last times
    // exp((2d - 1) / 2s²), a factor that shrinks by exp(-1 / s²) per step.
    let shrink = (-1.0 / s2).exp();
    let first = t.floor() as i64 - radius + 1;
    let n = 2 * radius as usize;
    let mut d = t - first as f64;
    let mut w = (-0.5 * d * d / s2).exp();
    let mut step = ((2.0 * d - 1.0) / (2.0 * s2)).exp();
    let mut g = [(0i64, 0.0, 0.0); 16];
    for (k, slot) in g.iter_mut().take(n).enumerate() {
        // d/dt of G(t - i) is -(t - i) / s² G.
        *slot = (first + k as i64, w, -w * d / s2);
        w *= step;
        step *= shrink;
        d -= 1.0;
    }
    let (sum_w, sum_d) = g[..n]
        .iter()
        .fold((0.0, 0.0), |(a, b), &(_, w, dw)| (a + w, b + dw));
    for slot in &mut g[..n] {
        slot.1 /= sum_w;
        slot.2 -= slot.1 * sum_d;
    }
    let moment: f64 = g[..n].iter().map(|&(i, _, dw)| dw * (i as f64 - t)).sum();
    if moment.abs() > 0.0 {
        for slot in &mut g[..n] {
            slot.2 /= moment;
        }
    }
    (g, n)
}

fn kernel(sigma: f64) -> Vec<f32> {
    let radius = (3.0 * sigma).ceil().max(1.0) as i64;
    let mut k: Vec<f32> = (-radius..=radius)
        .map(|i| (-(i as f64).powi(2) / (2.0 * sigma * sigma)).exp() as f32)
        .collect();
    let sum: f32 = k.iter().sum();
    k.iter_mut().for_each(|v| *v /= sum);
    k
}

/// Separable Gaussian smoothing (sigma in pixels), border values repeated.
pub fn gaussian(p: &Plane, sigma: f64) -> Plane {
    if sigma <= 0.0 {
        return p.clone();
    }
    let k = kernel(sigma);
    let rad = (k.len() / 2) as i64;
    let mut tmp = Plane::new(p.rows, p.cols);
    for r in 0..p.rows {
        let row = &p.data[r * p.cols..(r + 1) * p.cols];
        for c in 0..p.cols {
            let mut acc = 0.0f32;
            for (i, w) in k.iter().enumerate() {
                let cc = (c as i64 + i as i64 - rad).clamp(0, p.cols as i64 - 1) as usize;
                acc += w * row[cc];
            }
            tmp.data[r * p.cols + c] = acc;
        }
    }
    let mut out = Plane::new(p.rows, p.cols);
    for r in 0..p.rows {
        for (i, w) in k.iter().enumerate() {
            let rr = (r as i64 + i as i64 - rad).clamp(0, p.rows as i64 - 1) as usize;
            let src = &tmp.data[rr * p.cols..(rr + 1) * p.cols];
            for (d, s) in out.data[r * p.cols..(r + 1) * p.cols].iter_mut().zip(src) {
                *d += w * s;
            }
        }
    }
    out
}

/// Central-difference gradient: (d/drow, d/dcolumn), per pixel.
pub fn gradient(p: &Plane) -> (Plane, Plane) {
    let mut gy = Plane::new(p.rows, p.cols);
    let mut gx = Plane::new(p.rows, p.cols);
    for r in 0..p.rows {
        for c in 0..p.cols {
            let (r0, r1) = (r.saturating_sub(1), (r + 1).min(p.rows - 1));
            let (c0, c1) = (c.saturating_sub(1), (c + 1).min(p.cols - 1));
            gy.data[r * p.cols + c] = (p.at(r1, c) - p.at(r0, c)) / (r1 - r0).max(1) as f32;
            gx.data[r * p.cols + c] = (p.at(r, c1) - p.at(r, c0)) / (c1 - c0).max(1) as f32;
        }
    }
    (gy, gx)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// 20 x 30 pixels rising by 1 a column and 2 a row.
    fn ramp() -> Plane {
        let mut p = Plane::new(20, 30);
        for r in 0..20 {
            for c in 0..30 {
                p.data[r * 30 + c] = c as f32 + 2.0 * r as f32;
            }
        }
        p
    }

    #[test]
    fn smoothing_keeps_the_mean_and_a_ramp_has_unit_gradient() {
        let p = ramp();
        let s = gaussian(&p, 1.5);
        // Away from the border a linear ramp is unchanged by a symmetric kernel.
        assert!((s.at(10, 15) - p.at(10, 15)).abs() < 1e-3);
        let (gy, gx) = gradient(&s);
        assert!((gx.at(10, 15) - 1.0).abs() < 1e-3);
        assert!((gy.at(10, 15) - 2.0).abs() < 1e-3);
        assert!((p.sample(3.5, 4.25) - (4.25 + 7.0)).abs() < 1e-9);
    }

    /// The gradient at any point of a ramp is the ramp's slope, and of a
    /// blurred step its derivative-of-Gaussian value, whatever the point's
    /// place between pixel centres (a flat image none).
    #[test]
    fn the_gradient_at_a_point_is_exact_between_pixels() {
        let p = ramp();
        for (y, x) in [(10.0, 15.0), (9.37, 14.81), (10.5, 15.5)] {
            let [gy, gx] = p.gaussian_gradient_at(y, x, 0.7);
            assert!(
                (gy - 2.0).abs() < 1e-9 && (gx - 1.0).abs() < 1e-9,
                "{gy} {gx}"
            );
        }
        // A step at x = 15.2 blurred by 1 px (sampled exactly): the gradient
        // at the edge is the height over sqrt(2 pi (1 + 0.7²)).
        let mut step = Plane::new(8, 40);
        for c in 0..40 {
            let v = 100.0 * 0.5 * (1.0 + libm_erf((c as f64 - 15.2) / std::f64::consts::SQRT_2));
            for r in 0..8 {
                step.data[r * 40 + c] = v as f32;
            }
        }
        let mut flat = Plane::new(10, 10);
        flat.data.iter_mut().for_each(|v| *v = 350.0);
        let [fy, fx] = flat.gaussian_gradient_at(4.3, 5.8, 0.7);
        assert!(fy.abs() < 1e-9 && fx.abs() < 1e-9, "{fy} {fx}");
        let peak = 100.0 / (std::f64::consts::TAU * (1.0 + 0.49)).sqrt();
        for x in [15.2, 15.2 + 0.3] {
            let [_, gx] = step.gaussian_gradient_at(4.0, x, 0.7);
            let want = peak * (-0.5 * (x - 15.2f64).powi(2) / 1.49).exp();
            // (The sampled step holds a little beyond the sampling limit:
            // 0.5 % of aliasing at 1 px blur.)
            assert!(
                (gx / want - 1.0).abs() < 1e-2,
                "at {x}: {gx} against {want}"
            );
        }
    }

    /// erf by its Taylor series (exact enough for |z| < 6).
    fn libm_erf(z: f64) -> f64 {
        let (mut term, mut sum) = (z, z);
        for n in 1..200 {
            term *= -z * z / n as f64;
            sum += term / (2 * n + 1) as f64;
        }
        (2.0 / std::f64::consts::PI.sqrt() * sum).clamp(-1.0, 1.0)
    }
}
