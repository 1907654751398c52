//! Finding the descending aorta without help (docs/method.md section 2): on
//! axial slices near the top of the stack, the bright (contrast-filled),
//! round structure 1.5-3.5 cm across, that is also there 5 mm further down
//! (the caller takes the hindmost of several: below the arch the ascending
//! aorta is one too).
//! Bone is brighter than contrast blood and its rim is a ring, not a disc;
//! smaller vessels are too small.

use super::filter::{Plane, gaussian};

/// Contrast-filled blood after smoothing, HU.
pub const CONTRAST_MIN_HU: f32 = 150.0;
const CONTRAST_MAX_HU: f32 = 600.0;
const MEAN_MIN_HU: f64 = 200.0;
const MEAN_MAX_HU: f64 = 550.0;
const DIAMETER_MM: (f64, f64) = (15.0, 35.0);

#[derive(Debug, Clone, PartialEq)]
pub struct Candidate {
    /// (row, column) of the centroid, pixels.
    pub center_px: [f64; 2],
    pub diameter_mm: f64,
    pub mean_hu: f64,
    /// Minor over major axis of the moment ellipse (1 for a disc).
    pub roundness: f64,
    /// Pixels over the moment ellipse's area (1 for a filled ellipse).
    pub fill: f64,
}

/// The round contrast-filled structures of one slice, roundest first.
pub fn candidates(slice: &[i16], rows: usize, cols: usize, spacing_mm: [f64; 2]) -> Vec<Candidate> {
    let smooth = gaussian(&Plane::crop(slice, cols, 0, 0, rows, cols), 1.0);
    let inside = |i: usize| (CONTRAST_MIN_HU..=CONTRAST_MAX_HU).contains(&smooth.data[i]);
    let mut label = vec![false; rows * cols];
    let mut out = Vec::new();
    let mut stack = Vec::new();
    let pixel_mm2 = spacing_mm[0] * spacing_mm[1];
    for start in 0..rows * cols {
        if label[start] || !inside(start) {
            continue;
        }
        // Flood fill (4-connected), accumulating moments.
        let (mut n, mut sr, mut sc, mut srr, mut scc, mut src, mut shu) =
            (0f64, 0f64, 0f64, 0f64, 0f64, 0f64, 0f64);
        label[start] = true;
        stack.push(start);
        while let Some(i) = stack.pop() {
            let (r, c) = ((i / cols) as f64, (i % cols) as f64);
            n += 1.0;
            sr += r;
            sc += c;
            srr += r * r;
            scc += c * c;
            src += r * c;
            shu += f64::from(smooth.data[i]);
            let (ri, ci) = (i / cols, i % cols);
            let mut visit = |j: usize| {
                if !label[j] && inside(j) {
                    label[j] = true;
                    stack.push(j);
                }
            };
            if ri > 0 {
                visit(i - cols);
            }
            if ri + 1 < rows {
                visit(i + cols);
            }
            if ci > 0 {
                visit(i - 1);
            }
            if ci + 1 < cols {
                visit(i + 1);
            }
        }
        let area_mm2 = n * pixel_mm2;
        let diameter_mm = 2.0 * (area_mm2 / std::f64::consts::PI).sqrt();
        if !(DIAMETER_MM.0..=DIAMETER_MM.1).contains(&diameter_mm) {
            continue;
        }
        let (mr, mc) = (sr / n, sc / n);
        // Moment ellipse in mm.
        let vrr = (srr / n - mr * mr) * spacing_mm[0] * spacing_mm[0];
        let vcc = (scc / n - mc * mc) * spacing_mm[1] * spacing_mm[1];
        let vrc = (src / n - mr * mc) * spacing_mm[0] * spacing_mm[1];
        let tr = vrr + vcc;
        let det = vrr * vcc - vrc * vrc;
        let disc = (tr * tr / 4.0 - det).max(0.0).sqrt();
        let (l1, l2) = (tr / 2.0 + disc, (tr / 2.0 - disc).max(1e-12));
        let roundness = (l2 / l1).sqrt();
        let ellipse_mm2 = std::f64::consts::PI * 4.0 * (l1 * l2).sqrt();
        let fill = area_mm2 / ellipse_mm2;
        let mean_hu = shu / n;
        if roundness < 0.7
            || !(0.85..=1.15).contains(&fill)
            || !(MEAN_MIN_HU..=MEAN_MAX_HU).contains(&mean_hu)
        {
            continue;
        }
        out.push(Candidate {
            center_px: [mr, mc],
            diameter_mm,
            mean_hu,
            roundness,
            fill,
        });
    }
    out.sort_by(|a, b| b.roundness.total_cmp(&a.roundness));
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_round_contrast_disc_is_found_and_bone_and_small_vessels_are_not() {
        let (rows, cols) = (100, 120);
        let mut s = vec![40i16; rows * cols];
        let mut disc = |cr: f64, cc: f64, r: f64, hu: i16| {
            for i in 0..rows {
                for j in 0..cols {
                    if (i as f64 - cr).powi(2) + (j as f64 - cc).powi(2) < r * r {
                        s[i * cols + j] = hu;
                    }
                }
            }
        };
        disc(40.0, 40.0, 16.0, 350); // aorta, 22 mm at 0.7 mm
        disc(82.0, 40.0, 18.0, 800); // bone, 5 mm behind
        disc(30.0, 95.0, 7.0, 350); // a 10 mm vessel
        let c = candidates(&s, rows, cols, [0.7, 0.7]);
        assert_eq!(c.len(), 1, "{c:?}");
        assert!((c[0].center_px[0] - 40.0).abs() < 0.5 && (c[0].center_px[1] - 40.0).abs() < 0.5);
        assert!((c[0].diameter_mm - 22.4).abs() < 2.0);
    }
}
