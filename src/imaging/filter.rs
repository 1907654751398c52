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
    /// by a Gaussian of `sigma` pixels, the kernel's derivative evaluated
    /// at the point itself (border values repeated). Unlike interpolating a
    /// gradient computed on the grid, this has no pixel-grid ripple (under
    /// 1e-4 of the signal for sigma >= 0.7 px), so an edge found on it does
    /// not lock to the grid as the lumen moves across it.
    pub fn gaussian_gradient_at(&self, y: f64, x: f64, sigma: f64) -> [f64; 2] {
        let radius = (3.0 * sigma).ceil() as i64 + 1;
        let weights = |t: f64| {
            let base = t.floor() as i64;
            let mut g = Vec::with_capacity(2 * radius as usize);
            for i in base - radius + 1..=base + radius {
                let d = t - i as f64;
                let w = (-0.5 * d * d / (sigma * sigma)).exp();
                g.push((i, w, w * d / (sigma * sigma)));
            }
            g
        };
        let (wy, wx) = (weights(y), weights(x));
        let norm = 1.0 / (std::f64::consts::TAU * sigma * sigma);
        let (rmax, cmax) = (self.rows as i64 - 1, self.cols as i64 - 1);
        let (mut gy, mut gx) = (0.0, 0.0);
        for &(i, w_y, d_y) in &wy {
            let r = i.clamp(0, rmax) as usize;
            let row = &self.data[r * self.cols..(r + 1) * self.cols];
            let (mut sum_w, mut sum_d) = (0.0, 0.0);
            for &(j, w_x, d_x) in &wx {
                let v = f64::from(row[j.clamp(0, cmax) as usize]);
                sum_w += v * w_x;
                sum_d += v * d_x;
            }
            // d/dy of sum I G(y - i) is sum I G' = -sum I (y - i) / s² G.
            gy -= d_y * sum_w;
            gx -= w_y * sum_d;
        }
        [gy * norm, gx * norm]
    }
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

    #[test]
    fn smoothing_keeps_the_mean_and_a_ramp_has_unit_gradient() {
        let mut p = Plane::new(20, 30);
        for r in 0..20 {
            for c in 0..30 {
                p.data[r * 30 + c] = c as f32 + 2.0 * r as f32;
            }
        }
        let s = gaussian(&p, 1.5);
        // Away from the border a linear ramp is unchanged by a symmetric kernel.
        assert!((s.at(10, 15) - p.at(10, 15)).abs() < 1e-3);
        let (gy, gx) = gradient(&s);
        assert!((gx.at(10, 15) - 1.0).abs() < 1e-3);
        assert!((gy.at(10, 15) - 2.0).abs() < 1e-3);
        assert!((p.sample(3.5, 4.25) - (4.25 + 7.0)).abs() < 1e-9);
    }
}
