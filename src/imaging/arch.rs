//! Where the descending aorta turns into the arch: the centerline's
//! curvature, from the lumen's centroids slice by slice.
//!
//! Followed upwards on axial slices, the lumen stays round well into the
//! arch (an oblique cut of a bending tube is only a little elongated until
//! the bend is steep), so where the tracking loses it is no guide to where
//! the bend begins. The curvature is: the descending aorta bends with a
//! radius of 300 mm or more, the arch with 25-40 mm.

use nalgebra::{Matrix3, Vector3};

/// Curvature (1/mm) from which the centerline counts as the arch: 1/100 mm,
/// three times the straightest descending aorta's and a third of a wide
/// arch's. Where the fit window straddles the bend's beginning it sees
/// about half the arch's curvature, so the beginning is found within a few
/// mm.
pub const ARCH_CURVATURE_PER_MM: f64 = 0.01;
/// Half the height over which a parabola is fitted at each slice, mm: long
/// enough to average the centroids' noise, short against the arch.
const FIT_HALF_MM: f64 = 8.0;
/// Fewer points than this in a window give no curvature.
const FIT_MIN_POINTS: usize = 5;

/// Curvature (1/mm) of a centerline given as points (u, v, w), w along the
/// slice normal and strictly monotonic: at each point, from parabolas
/// u(w), v(w) fitted over [`FIT_HALF_MM`] either side. None where the
/// window holds too few points.
pub fn curvature(points: &[[f64; 3]]) -> Vec<Option<f64>> {
    (0..points.len())
        .map(|i| {
            let w0 = points[i][2];
            let near: Vec<&[f64; 3]> = points
                .iter()
                .filter(|p| (p[2] - w0).abs() <= FIT_HALF_MM + 1e-9)
                .collect();
            if near.len() < FIT_MIN_POINTS {
                return None;
            }
            let [u1, u2] = derivatives(&near, w0, 0)?;
            let [v1, v2] = derivatives(&near, w0, 1)?;
            // |r' x r''| / |r'|³ for r(w) = (u, v, w).
            let cross = Vector3::new(-v2, u2, u1 * v2 - v1 * u2);
            let speed = (u1 * u1 + v1 * v1 + 1.0).sqrt();
            Some(cross.norm() / speed.powi(3))
        })
        .collect()
}

/// First and second derivative at w0 of coordinate `axis` of the points,
/// by least squares on a parabola.
fn derivatives(near: &[&[f64; 3]], w0: f64, axis: usize) -> Option<[f64; 2]> {
    let mut m = Matrix3::zeros();
    let mut b = Vector3::zeros();
    for p in near {
        let t = p[2] - w0;
        let row = Vector3::new(1.0, t, t * t);
        m += row * row.transpose();
        b += row * p[axis];
    }
    let a = m.lu().solve(&b)?;
    Some([a[1], 2.0 * a[2]])
}

/// Index of the first point of the arch, from the seed's index `seed`
/// going up (`up` = +1 or -1 in index): out of any bend the seed lies in
/// first, then up to where the curvature reaches
/// [`ARCH_CURVATURE_PER_MM`] and stays there for the next point too (one
/// noisy point is not an arch). None when the centerline does not bend.
pub fn arch_start(points: &[[f64; 3]], seed: usize, up: i64) -> Option<usize> {
    let kappa = curvature(points);
    let n = points.len() as i64;
    let bent = |i: i64| {
        (0..n).contains(&i) && kappa[i as usize].is_some_and(|k| k >= ARCH_CURVATURE_PER_MM)
    };
    let mut i = seed as i64;
    while bent(i) {
        i -= up;
    }
    if !(0..n).contains(&i) {
        return None;
    }
    while (0..n).contains(&i) {
        let next_known = (0..n).contains(&(i + up)) && kappa[(i + up) as usize].is_some();
        if bent(i) && (bent(i + up) || !next_known) {
            return Some(i as usize);
        }
        i += up;
    }
    None
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A centerline sampled every `dz` mm in w: straight (tilted `tilt`
    /// degrees from w in the u-w plane) below w = 0, then bending with
    /// radius `r` (mm) towards -v, as the arch bends to the front.
    fn path(dz: f64, tilt_deg: f64, r: f64, w_top: f64) -> Vec<[f64; 3]> {
        let t = tilt_deg.to_radians();
        let mut pts = Vec::new();
        let mut w = -120.0;
        while w <= w_top {
            let along = w / t.cos();
            let (u, v) = if w <= 0.0 {
                (along * t.sin(), 0.0)
            } else {
                // Circle in the plane of the tangent and -v: height h above
                // the bend's start at angle phi, h = r sin(phi).
                let h = along.min(0.999 * r);
                let phi = (h / r).asin();
                (along * t.sin(), -(r - r * phi.cos()))
            };
            pts.push([u, v, w]);
            w += dz;
        }
        pts
    }

    #[test]
    fn a_straight_line_has_no_curvature() {
        let pts = path(1.0, 30.0, 1e9, 0.0);
        for k in curvature(&pts).into_iter().flatten() {
            assert!(k < 1e-9, "{k}");
        }
        assert_eq!(arch_start(&pts, 50, 1), None);
    }

    #[test]
    fn a_circle_has_its_curvature() {
        // A circle of radius 300 mm in the u-w plane, w = 300 sin(phi).
        let pts: Vec<[f64; 3]> = (0..200)
            .map(|i| {
                let w = -100.0 + i as f64;
                [300.0 - (300.0f64 * 300.0 - w * w).sqrt(), 0.0, w]
            })
            .collect();
        let k: Vec<f64> = curvature(&pts).into_iter().flatten().collect();
        assert!(k.len() > 150);
        for k in k {
            assert!((k * 300.0 - 1.0).abs() < 0.03, "{}", 1.0 / k);
        }
        assert_eq!(arch_start(&pts, 100, 1), None);
    }

    #[test]
    fn the_bend_is_found_where_it_begins() {
        for (dz, tilt) in [(1.0, 0.0), (2.0, 0.0), (1.0, 20.0), (2.0, 10.0), (0.7, 0.0)] {
            for r in [25.0, 30.0, 40.0] {
                let pts = path(dz, tilt, r, 0.8 * r);
                let seed = pts.iter().position(|p| p[2] > -40.0).unwrap_or(0);
                let i = arch_start(&pts, seed, 1).expect("an arch");
                let w = pts[i][2];
                assert!(
                    (-4.0..=4.0).contains(&w),
                    "dz {dz} tilt {tilt} r {r}: {w} mm"
                );
                // Also from a seed inside the bend, and with the index
                // running down the body.
                let inside = pts.iter().position(|p| p[2] > 0.5 * r).unwrap_or(0);
                assert_eq!(arch_start(&pts, inside, 1), Some(i));
                let mut rev = pts.clone();
                rev.reverse();
                let j = arch_start(&rev, rev.len() - 1 - seed, -1);
                assert_eq!(j, Some(rev.len() - 1 - i));
            }
        }
    }

    #[test]
    fn noisy_centroids_of_a_curved_descending_aorta_are_no_arch() {
        // R 300 mm, tilting from 10 to 40 degrees, every 2 mm, the
        // centroids off by up to 0.05 mm (uniform, seeded; on anatomical
        // phantoms at 15 HU the phase means jitter by 0.01-0.02 mm).
        let mut state = 12345u64;
        let mut noise = || {
            state = state
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((state >> 11) as f64 / (1u64 << 53) as f64 - 0.5) * 0.1
        };
        let t = 10f64.to_radians();
        let pts: Vec<[f64; 3]> = (0..78)
            .map(|i| {
                let s = 2.0 * i as f64;
                let phi = t + s / 300.0;
                let u = 300.0 * (t.cos() - phi.cos());
                let w = 300.0 * (phi.sin() - t.sin());
                [u + noise(), noise(), w]
            })
            .collect();
        let max = curvature(&pts).into_iter().flatten().fold(0.0, f64::max);
        assert!(max < 0.75 * ARCH_CURVATURE_PER_MM, "{max}");
        assert_eq!(arch_start(&pts, 10, 1), None);
    }
}
