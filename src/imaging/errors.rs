//! How large the area errors of a segmented table are, read from the
//! contours themselves. A contour's pulsatile area (its area less the
//! slice's mean over the phases, which takes out what the anatomy puts
//! into every phase alike) changes smoothly from slice to slice where the
//! vessel does; what its second difference along the slices shows beyond
//! that is the contour's own error, independent between slices (the image
//! noise of one slice is not the next's). The wall smoother then shares
//! it over `ERROR_CORRELATION_SLICES`, which divides its variance by as
//! much; the cut perpendicular to a centerline tilted by θ sees it times
//! cos θ, spread over 1 / cos θ as much length.

use super::contour::PhaseContours;
use super::surface::ERROR_CORRELATION_SLICES;

/// Slices either side whose second differences estimate one slice's error:
/// about the smoother's own reach, so the estimate follows what the
/// smoother averages.
const HALF_WINDOW: usize = 12;

/// The error of one phase's area, cm², at positions whose slice-axis
/// coordinate is `position_w` (mm), from the contours of the tracked
/// slices (`tracked`, at `slice_w`; those the wall surface passes over
/// left out), for a centerline tilted `tilt_deg`
/// from the slice normal. None when too few slices or phases tell it.
pub(super) fn area_error_sd(
    contours: &[PhaseContours],
    tracked: &[usize],
    passed_over: &[bool],
    slice_w: &[f64],
    position_w: &[f64],
    tilt_deg: f64,
) -> Option<Vec<f64>> {
    let (np, ns) = (contours.len(), tracked.len());
    if np < 3 || ns < 5 {
        return None;
    }
    // Pulsatile areas, cm², [phase][tracked slice]; NaN where bridged.
    let areas: Vec<Vec<f64>> = contours
        .iter()
        .map(|pc| {
            tracked
                .iter()
                .zip(passed_over)
                .map(|(&k, &over)| {
                    pc.slices
                        .iter()
                        .find(|c| c.slice == k && !over)
                        .map_or(f64::NAN, |c| c.area_mm2 / 100.0)
                })
                .collect()
        })
        .collect();
    let mean: Vec<f64> = (0..ns)
        .map(|i| {
            let v: Vec<f64> = areas
                .iter()
                .map(|row| row[i])
                .filter(|v| !v.is_nan())
                .collect();
            v.iter().sum::<f64>() / v.len() as f64
        })
        .collect();
    // Per slice: the squared second differences over the phases and how
    // many; white errors of variance v give 6 v (N - 1) / N each.
    let mut sq = vec![(0.0, 0usize); ns];
    for row in &areas {
        let z: Vec<f64> = row.iter().zip(&mean).map(|(a, m)| a - m).collect();
        for (i, w) in z.windows(3).enumerate() {
            let d = w[0] - 2.0 * w[1] + w[2];
            if d.is_finite() {
                sq[i + 1].0 += d * d;
                sq[i + 1].1 += 1;
            }
        }
    }
    let per = 6.0 * (np as f64 - 1.0) / np as f64;
    let variance: Vec<f64> = (0..ns)
        .map(|i| {
            let (a, b) = (
                i.saturating_sub(HALF_WINDOW).max(1),
                (i + HALF_WINDOW).min(ns - 2),
            );
            let (total, count) = sq[a..=b]
                .iter()
                .fold((0.0, 0), |(t, c), (s, n)| (t + s, c + n));
            total / (count as f64 * per)
        })
        .collect();
    let cos = tilt_deg.to_radians().cos().abs().max(0.1);
    let scale = cos / ERROR_CORRELATION_SLICES.sqrt();
    let increasing = slice_w[ns - 1] >= slice_w[0];
    let sd: Vec<f64> = position_w
        .iter()
        .map(|&w| {
            let i = if increasing {
                slice_w.partition_point(|&s| s < w)
            } else {
                slice_w.partition_point(|&s| s > w)
            };
            variance[i.min(ns - 1)].sqrt() * scale
        })
        .collect();
    sd.iter().all(|v| v.is_finite() && *v > 0.0).then_some(sd)
}

/// The length along the centerline over which the smoother shares an
/// error, mm, for slices `slice_mm` apart and a tilt of `tilt_deg`.
pub(super) fn correlation_mm(slice_mm: f64, tilt_deg: f64) -> f64 {
    let cos = tilt_deg.to_radians().cos().abs().max(0.1);
    ERROR_CORRELATION_SLICES * slice_mm / cos
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::imaging::contour::SliceContour;
    use rand::SeedableRng;
    use rand_distr::{Distribution, StandardNormal};

    /// Contours whose areas are a smooth pulsation plus white errors of a
    /// known size per slice (larger down the stack): the estimate is that
    /// size through the smoother, within the scatter of its window.
    #[test]
    fn the_error_is_read_from_the_contours_scatter() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
        let (np, ns) = (10, 240);
        let sd_mm2 = |i: usize| 1.0 + 2.0 * i as f64 / ns as f64;
        let contours: Vec<PhaseContours> = (0..np)
            .map(|p| PhaseContours {
                phase_percent: 10.0 * p as f64,
                slices: (0..ns)
                    .map(|i| {
                        let t = std::f64::consts::TAU * p as f64 / np as f64;
                        let x = i as f64 / 100.0;
                        let e: f64 = StandardNormal.sample(&mut rng);
                        SliceContour {
                            slice: i,
                            points_px: Vec::new(),
                            area_mm2: 400.0 + 30.0 * (t - x).cos() + 5.0 * x + sd_mm2(i) * e,
                            converged: true,
                            bridged: false,
                            calcium: false,
                        }
                    })
                    .collect(),
            })
            .collect();
        let tracked: Vec<usize> = (0..ns).collect();
        let w: Vec<f64> = (0..ns).map(|i| -(i as f64)).collect();
        let at: Vec<f64> = [30.0, 120.0, 210.0].iter().map(|v| -v).collect();
        let over = vec![false; ns];
        let sd = area_error_sd(&contours, &tracked, &over, &w, &at, 0.0).unwrap();
        for (v, i) in sd.iter().zip([30, 120, 210]) {
            let truth = sd_mm2(i) / 100.0 / ERROR_CORRELATION_SLICES.sqrt();
            assert!((v / truth - 1.0).abs() < 0.15, "slice {i}: {v} vs {truth}");
        }
        // A tilted centerline's cut sees cos θ of it.
        let tilted = area_error_sd(&contours, &tracked, &over, &w, &at, 30.0).unwrap();
        assert!((tilted[1] / sd[1] - 30f64.to_radians().cos()).abs() < 1e-12);
    }
}
