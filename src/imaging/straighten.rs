//! A straightened view of the segment: the volume of one phase resampled
//! on the surface that contains the centerline and, at every point of it,
//! the image's row direction made perpendicular to the centerline. Rows of
//! the view run along the segment, columns across it, so the lumen becomes
//! a straight band whose edges a reader can hold against the measured wall.

use super::layout::Geometry;

/// HU outside the imaged volume.
const OUTSIDE_HU: i16 = -1024;

/// The straightened view, rows x columns, HU; `step_mm` apart both ways;
/// column `columns / 2` is the centerline.
#[derive(Debug, Clone, PartialEq)]
pub struct Straightened {
    pub rows: usize,
    pub columns: usize,
    pub step_mm: f64,
    pub hu: Vec<i16>,
    /// Distance along the centerline of each row, mm.
    pub arc_mm: Vec<f64>,
}

/// One phase's voxels (slice x row x column, HU) and where they lie.
pub struct PhaseVolume<'a> {
    pub geometry: &'a Geometry,
    /// Patient position (mm) of the first pixel of each slice, in order.
    pub slice_positions_mm: &'a [[f64; 3]],
    pub hu: &'a [i16],
}

fn sub(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

fn dot(a: [f64; 3], b: [f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

fn unit(a: [f64; 3]) -> Option<[f64; 3]> {
    let n = dot(a, a).sqrt();
    (n > 1e-12).then(|| [a[0] / n, a[1] / n, a[2] / n])
}

impl PhaseVolume<'_> {
    /// Trilinear HU at a patient point (mm); `OUTSIDE_HU` beyond the volume.
    pub fn sample(&self, p: [f64; 3]) -> f64 {
        let g = self.geometry;
        let (rows, cols) = (g.rows as usize, g.columns as usize);
        let n = self.slice_positions_mm.len();
        if n == 0 || self.hu.len() < n * rows * cols {
            return f64::from(OUTSIDE_HU);
        }
        let o = g.orientation;
        let (row_dir, col_dir) = ([o[0], o[1], o[2]], [o[3], o[4], o[5]]);
        let offsets: Vec<f64> = self
            .slice_positions_mm
            .iter()
            .map(|s| dot(*s, g.normal))
            .collect();
        let along = dot(p, g.normal);
        // Fractional slice index between the two slices around `along`.
        let s = if n == 1 {
            0.0
        } else {
            let k = offsets
                .windows(2)
                .position(|w| (w[0] <= along && along <= w[1]) || (w[1] <= along && along <= w[0]));
            match k {
                Some(k) => {
                    let span = offsets[k + 1] - offsets[k];
                    k as f64
                        + if span == 0.0 {
                            0.0
                        } else {
                            (along - offsets[k]) / span
                        }
                }
                None => return f64::from(OUTSIDE_HU),
            }
        };
        let k0 = (s.floor() as usize).min(n - 1);
        let k1 = (k0 + 1).min(n - 1);
        let fs = s - k0 as f64;
        let plane = |k: usize| {
            let d = sub(p, self.slice_positions_mm[k]);
            let c = dot(d, row_dir) / g.pixel_spacing_mm[1];
            let r = dot(d, col_dir) / g.pixel_spacing_mm[0];
            self.bilinear(k, r, c)
        };
        match (plane(k0), plane(k1)) {
            (Some(a), Some(b)) => a + fs * (b - a),
            _ => f64::from(OUTSIDE_HU),
        }
    }

    fn bilinear(&self, k: usize, r: f64, c: f64) -> Option<f64> {
        let (rows, cols) = (self.geometry.rows as usize, self.geometry.columns as usize);
        if !(r >= 0.0 && c >= 0.0 && r <= (rows - 1) as f64 && c <= (cols - 1) as f64) {
            return None;
        }
        let (r0, c0) = (r.floor() as usize, c.floor() as usize);
        let (r1, c1) = ((r0 + 1).min(rows - 1), (c0 + 1).min(cols - 1));
        let (fr, fc) = (r - r0 as f64, c - c0 as f64);
        let at = |r: usize, c: usize| f64::from(self.hu[(k * rows + r) * cols + c]);
        let top = at(r0, c0) + fc * (at(r0, c1) - at(r0, c0));
        let bottom = at(r1, c0) + fc * (at(r1, c1) - at(r1, c0));
        Some(top + fr * (bottom - top))
    }
}

/// Resamples `volume` along `centerline_mm` (points in order, patient mm)
/// every `step_mm`, `half_width_mm` to each side.
pub fn straighten(
    volume: &PhaseVolume,
    centerline_mm: &[[f64; 3]],
    half_width_mm: f64,
    step_mm: f64,
) -> Straightened {
    let half = (half_width_mm / step_mm).round().max(1.0) as usize;
    let columns = 2 * half + 1;
    let o = volume.geometry.orientation;
    let row_dir = [o[0], o[1], o[2]];
    // Cumulative arc length at each centerline point.
    let mut cum = vec![0.0];
    for w in centerline_mm.windows(2) {
        let d = sub(w[1], w[0]);
        cum.push(cum[cum.len() - 1] + dot(d, d).sqrt());
    }
    let total = cum.last().copied().unwrap_or(0.0);
    let (mut hu, mut arc_mm) = (Vec::new(), Vec::new());
    let mut seg = 0;
    let mut s = 0.0;
    while centerline_mm.len() >= 2 && s <= total + 1e-9 {
        while seg + 2 < cum.len() && cum[seg + 1] < s {
            seg += 1;
        }
        let (a, b) = (centerline_mm[seg], centerline_mm[seg + 1]);
        let len = cum[seg + 1] - cum[seg];
        let f = if len > 0.0 { (s - cum[seg]) / len } else { 0.0 };
        let c = [
            a[0] + f * (b[0] - a[0]),
            a[1] + f * (b[1] - a[1]),
            a[2] + f * (b[2] - a[2]),
        ];
        let t = unit(sub(b, a)).unwrap_or(volume.geometry.normal);
        // The image's row direction, made perpendicular to the centerline.
        let k = dot(row_dir, t);
        let across = unit(sub(row_dir, [k * t[0], k * t[1], k * t[2]])).unwrap_or(row_dir);
        for j in 0..columns {
            let v = (j as f64 - half as f64) * step_mm;
            let p = [
                c[0] + v * across[0],
                c[1] + v * across[1],
                c[2] + v * across[2],
            ];
            hu.push(volume.sample(p).round() as i16);
        }
        arc_mm.push(s);
        s += step_mm;
    }
    Straightened {
        rows: arc_mm.len(),
        columns,
        step_mm,
        hu,
        arc_mm,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A volume whose HU is a known linear function of the patient
    /// position, and a bright cylinder along an oblique centerline.
    fn geometry(n: usize) -> Geometry {
        Geometry {
            rows: 40,
            columns: 80,
            pixel_spacing_mm: [0.5, 0.5],
            orientation: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0],
            normal: [0.0, 0.0, 1.0],
            slice_offsets_mm: (0..n).map(|k| k as f64).collect(),
            slice_spacing_mm: Some(1.0),
            frame_of_reference_uid: None,
        }
    }

    #[test]
    fn sampling_is_exact_on_a_linear_field_and_outside_is_air() {
        let n = 10;
        let g = geometry(n);
        let positions: Vec<[f64; 3]> = (0..n).map(|k| [0.0, 0.0, k as f64]).collect();
        // Whole HU at every voxel centre (x, y on a 0.5 mm grid).
        let f = |p: [f64; 3]| 2.0 * p[0] - 4.0 * p[1] + 5.0 * p[2];
        let mut hu = Vec::new();
        for k in 0..n {
            for r in 0..40 {
                for c in 0..80 {
                    hu.push(f([c as f64 * 0.5, r as f64 * 0.5, k as f64]) as i16);
                }
            }
        }
        let v = PhaseVolume {
            geometry: &g,
            slice_positions_mm: &positions,
            hu: &hu,
        };
        for p in [[3.25, 7.5, 2.5], [10.0, 1.0, 8.75], [0.0, 0.0, 0.0]] {
            assert!((v.sample(p) - f(p)).abs() < 1e-9, "{p:?}");
        }
        assert_eq!(v.sample([45.0, 1.0, 1.0]), f64::from(OUTSIDE_HU));
        assert_eq!(v.sample([1.0, 1.0, 9.5]), f64::from(OUTSIDE_HU));
    }

    #[test]
    fn a_tilted_tube_becomes_a_straight_band_of_its_width() {
        // A cylinder of radius 4 mm around the line (10, 10, 0) + z (0.5, 0, 1)/|.|.
        let n = 30;
        let g = geometry(n);
        let positions: Vec<[f64; 3]> = (0..n).map(|k| [0.0, 0.0, k as f64]).collect();
        let dir = unit([0.5, 0.0, 1.0]).unwrap();
        let axis = |z: f64| [10.0 + 0.5 * z, 10.0, z];
        let mut hu = Vec::new();
        for k in 0..n {
            for r in 0..40 {
                for c in 0..80 {
                    let p = [c as f64 * 0.5, r as f64 * 0.5, k as f64];
                    let d = sub(p, axis(0.0));
                    let along = dot(d, dir);
                    let perp = sub(d, [along * dir[0], along * dir[1], along * dir[2]]);
                    hu.push(if dot(perp, perp).sqrt() < 4.0 { 400 } else { 0 });
                }
            }
        }
        let v = PhaseVolume {
            geometry: &g,
            slice_positions_mm: &positions,
            hu: &hu,
        };
        let centerline: Vec<[f64; 3]> = (4..20).map(|z| axis(z as f64)).collect();
        let s = straighten(&v, &centerline, 8.0, 0.5);
        assert_eq!(s.columns, 33);
        let length = 15.0 * (1.0f64 + 0.25).sqrt();
        assert_eq!(s.rows, (length / 0.5).floor() as usize + 1);
        // Every row: bright within 3 mm of the centre, dark beyond 5 mm
        // (voxels of 0.5 x 0.5 x 1 mm blur the edge between).
        for r in 0..s.rows {
            for j in 0..s.columns {
                let u = (j as f64 - 16.0).abs() * 0.5;
                let h = s.hu[r * s.columns + j];
                if u <= 3.0 {
                    assert!(h > 300, "row {r} col {j}: {h}");
                } else if u >= 5.0 {
                    assert!(h < 100, "row {r} col {j}: {h}");
                }
            }
        }
    }
}
