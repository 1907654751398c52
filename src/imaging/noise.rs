//! The image noise and the contrast in the aorta, read from a study before
//! it is segmented (what the protocol planner needs of the images). Inside
//! a contrast-filled vessel, away from its wall, the blood's value is the
//! same in every cardiac phase; the difference of two phases' pixels there
//! is the noise of both, whatever the anatomy (plaques, the wall, the
//! contrast's level) puts into each alike. Its robust spread over √2 is one
//! pixel's noise, correlated or not.

use super::seed;

/// Slices sampled across the stack.
pub const SAMPLED_SLICES: usize = 16;
/// The disc read inside a structure, as a fraction of its radius: clear
/// of the wall's partial volume and of its motion between the phases.
const INNER_FRACTION: f64 = 0.5;
/// A structure of one phase is the other's when their centres lie within
/// this distance, mm, and their diameters within 20 %.
const MATCH_MM: f64 = 3.0;
/// Fewer pixels than this tell no noise.
const MIN_PIXELS: usize = 200;

/// What the images say of the noise and the contrast.
#[derive(Debug, Clone, PartialEq)]
pub struct LumenReading {
    /// Standard deviation of one pixel's noise, HU.
    pub noise_hu: f64,
    /// The median value inside the vessels, HU.
    pub lumen_hu: f64,
    /// Round contrast-filled structures read (over all sampled slices).
    pub structures: usize,
    /// Pixels read.
    pub pixels: usize,
}

/// The slices sampled of a stack of `n`: evenly spread, ends included.
pub fn sampled_slices(n: usize) -> Vec<usize> {
    if n <= SAMPLED_SLICES {
        return (0..n).collect();
    }
    (0..SAMPLED_SLICES)
        .map(|i| i * (n - 1) / (SAMPLED_SLICES - 1))
        .collect()
}

/// Reads the noise and the lumen's value from pairs of the same slice in
/// two phases (`pairs[i] = (phase a, phase b)`, rows × columns HU each).
/// None when too few pixels lie inside round contrast-filled structures.
pub fn read_lumen(
    pairs: &[(&[i16], &[i16])],
    rows: usize,
    cols: usize,
    spacing_mm: [f64; 2],
) -> Option<LumenReading> {
    let mut diffs = Vec::new();
    let mut values = Vec::new();
    let mut structures = 0;
    for (a, b) in pairs {
        let (ca, cb) = (
            seed::candidates(a, rows, cols, spacing_mm),
            seed::candidates(b, rows, cols, spacing_mm),
        );
        for c in &ca {
            let Some(d) = cb.iter().find(|d| same_structure(c, d, spacing_mm)) else {
                continue;
            };
            structures += 1;
            let centre = [
                0.5 * (c.center_px[0] + d.center_px[0]),
                0.5 * (c.center_px[1] + d.center_px[1]),
            ];
            let radius_mm = INNER_FRACTION * 0.5 * c.diameter_mm.min(d.diameter_mm);
            for i in disc(centre, radius_mm, [rows, cols], spacing_mm) {
                let (va, vb) = (f64::from(a[i]), f64::from(b[i]));
                diffs.push(va - vb);
                values.push(0.5 * (va + vb));
            }
        }
    }
    if diffs.len() < MIN_PIXELS {
        return None;
    }
    Some(LumenReading {
        noise_hu: clipped_sd(&mut diffs) / std::f64::consts::SQRT_2,
        lumen_hu: median(&mut values),
        structures,
        pixels: diffs.len(),
    })
}

fn same_structure(c: &seed::Candidate, d: &seed::Candidate, spacing_mm: [f64; 2]) -> bool {
    let dy = (c.center_px[0] - d.center_px[0]) * spacing_mm[0];
    let dx = (c.center_px[1] - d.center_px[1]) * spacing_mm[1];
    (dy * dy + dx * dx).sqrt() < MATCH_MM && (d.diameter_mm / c.diameter_mm - 1.0).abs() < 0.2
}

/// Indices of the pixels whose centres lie within `radius_mm` of `centre`
/// (row, column in pixels).
fn disc(centre: [f64; 2], radius_mm: f64, [rows, cols]: [usize; 2], sp: [f64; 2]) -> Vec<usize> {
    let (rr, rc) = (radius_mm / sp[0], radius_mm / sp[1]);
    let r0 = (centre[0] - rr).floor().max(0.0) as usize;
    let r1 = ((centre[0] + rr).ceil() as usize).min(rows.saturating_sub(1));
    let c0 = (centre[1] - rc).floor().max(0.0) as usize;
    let c1 = ((centre[1] + rc).ceil() as usize).min(cols.saturating_sub(1));
    let mut out = Vec::new();
    for r in r0..=r1 {
        for c in c0..=c1 {
            let dy = (r as f64 - centre[0]) * sp[0];
            let dx = (c as f64 - centre[1]) * sp[1];
            if dy * dy + dx * dx <= radius_mm * radius_mm {
                out.push(r * cols + c);
            }
        }
    }
    out
}

/// The standard deviation of what lies within 4 robust SDs of the median:
/// a plaque's or an edge's pixel does not count, and, unlike the median
/// absolute deviation itself, it is not rounded to the integers the
/// differences of HU are.
fn clipped_sd(v: &mut [f64]) -> f64 {
    let centre = median(v);
    let mut dev: Vec<f64> = v.iter().map(|d| (d - centre).abs()).collect();
    let limit = 4.0 * 1.4826 * median(&mut dev).max(0.5);
    let kept: Vec<f64> = v
        .iter()
        .copied()
        .filter(|d| (d - centre).abs() <= limit)
        .collect();
    let n = kept.len() as f64;
    let mean = kept.iter().sum::<f64>() / n;
    (kept.iter().map(|d| (d - mean).powi(2)).sum::<f64>() / (n - 1.0)).sqrt()
}

fn median(v: &mut [f64]) -> f64 {
    v.sort_by(f64::total_cmp);
    let n = v.len();
    if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::engine::AreaTable;
    use crate::phantom::anatomy::{Anatomy, AnatomySpec};
    use rand::SeedableRng;
    use rand_distr::{Distribution, Normal};

    /// Hand-drawn slices: a 24 mm disc of `lumen` HU that moves 1.5 mm and
    /// swells between the phases, a calcified fleck on its wall, a 40 HU
    /// background with a bright bone beside; white noise of `sd` HU.
    fn drawn(sd: f64, lumen: f64, phase: usize, seed: u64) -> Vec<i16> {
        let (rows, cols) = (120, 120);
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        let noise = Normal::new(0.0, sd).expect("sd");
        let (cy, cx, r) = (60.0 + 2.0 * phase as f64, 55.0, 17.0 + 0.6 * phase as f64);
        (0..rows * cols)
            .map(|i| {
                let (y, x) = ((i / cols) as f64, (i % cols) as f64);
                let d = ((y - cy).powi(2) + (x - cx).powi(2)).sqrt();
                let mut v = if d < r { lumen } else { 40.0 };
                if ((y - cy).powi(2) + (x - cx - r - 1.0).powi(2)).sqrt() < 2.0 {
                    v = 1000.0;
                }
                if ((y - 60.0).powi(2) + (x - 100.0).powi(2)).sqrt() < 12.0 {
                    v = 800.0;
                }
                (v + noise.sample(&mut rng)).round() as i16
            })
            .collect()
    }

    #[test]
    fn the_noise_and_lumen_of_drawn_slices_are_read_within_five_percent() {
        for (sd, lumen) in [(10.0, 300.0), (20.0, 350.0), (30.0, 450.0)] {
            let slices: Vec<(Vec<i16>, Vec<i16>)> = (0..6)
                .map(|k| (drawn(sd, lumen, 0, 2 * k), drawn(sd, lumen, 1, 2 * k + 1)))
                .collect();
            let pairs: Vec<(&[i16], &[i16])> = slices
                .iter()
                .map(|(a, b)| (a.as_slice(), b.as_slice()))
                .collect();
            let r = read_lumen(&pairs, 120, 120, [0.7, 0.7]).expect("read");
            assert!((r.noise_hu / sd - 1.0).abs() < 0.05, "{sd}: {r:?}");
            assert!((r.lumen_hu - lumen).abs() < 0.05 * sd, "{lumen}: {r:?}");
            assert_eq!(r.structures, 6, "{r:?}");
        }
    }

    fn tube(phases: usize) -> AreaTable {
        let positions_cm: Vec<f64> = (0..=40).map(|j| j as f64 * 0.1).collect();
        AreaTable {
            heart_rate_bpm: 60.0,
            phases: (0..phases).map(|i| i as f64 / phases as f64).collect(),
            areas_cm2: (0..phases)
                .map(|i| {
                    let s = (std::f64::consts::TAU * i as f64 / phases as f64).sin();
                    positions_cm.iter().map(|_| 4.0 + 0.3 * s).collect()
                })
                .collect(),
            positions_cm,
            temporal_window_s: None,
            error_correlation_mm: None,
            area_error_sd_cm2: None,
        }
    }

    /// The anatomical phantom: wall, fat, lung, plaques, motion, and noise
    /// coloured over 0.4 mm (the pixel's noise is still `noise_hu`).
    #[test]
    fn the_noise_of_the_anatomical_phantom_is_read_within_ten_percent() {
        for (noise_hu, correlation_mm, lumen_hu) in [(20.0, 0.4, 350.0), (10.0, 0.0, 250.0)] {
            let spec = AnatomySpec {
                noise_hu,
                noise_correlation_mm: correlation_mm,
                lumen_hu,
                calcifications: 3,
                motion_mm: 1.0,
                ..Default::default()
            };
            let a = Anatomy::new(&spec, &tube(4)).expect("anatomy");
            let ks = sampled_slices(a.slices());
            let slices: Vec<(Vec<i16>, Vec<i16>)> = ks
                .iter()
                .map(|&k| (a.render_slice(0, k), a.render_slice(2, k)))
                .collect();
            let pairs: Vec<(&[i16], &[i16])> = slices
                .iter()
                .map(|(x, y)| (x.as_slice(), y.as_slice()))
                .collect();
            let r = read_lumen(&pairs, 128, 128, [0.7, 0.7]).expect("read");
            assert!(
                (r.noise_hu / noise_hu - 1.0).abs() < 0.1,
                "{noise_hu}: {r:?}"
            );
            assert!(
                (r.lumen_hu - lumen_hu).abs() < 0.1 * noise_hu,
                "{lumen_hu}: {r:?}"
            );
        }
    }

    #[test]
    fn slices_without_a_vessel_tell_nothing() {
        let flat = vec![40i16; 100 * 100];
        assert_eq!(read_lumen(&[(&flat, &flat)], 100, 100, [0.7, 0.7]), None);
        assert_eq!(sampled_slices(3), vec![0, 1, 2]);
        let s = sampled_slices(250);
        assert_eq!((s.len(), s[0], s[15]), (16, 0, 249));
    }
}
