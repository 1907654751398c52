//! The model vessel a protocol is planned on, and what its images will
//! err by. The vessel is the forward solver's default tube in linear
//! theory: a descending aorta of 4 cm² carrying 80 cm³/s on average with
//! the published physiological inflow, a forward wave and its reflection
//! (coefficient 0.5) from an outlet half the segment's length beyond its
//! end. Its noise-free table, seen through the protocol's window, is what
//! the robust method's precision is evaluated on.

use std::f64::consts::{PI, TAU};

use nalgebra::Complex;

use crate::engine::AreaTable;
use crate::engine::window::{self, TemporalWindow, WindowShape};

type C64 = Complex<f64>;

/// The model vessel's fixed properties (reported beside every plan).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Vessel {
    pub mean_area_cm2: f64,
    pub mean_flow_cm3_s: f64,
    pub reflection: f64,
    /// The reflecting outlet's distance beyond the segment's end over the
    /// segment's length.
    pub outlet_beyond: f64,
    /// The scanner's in-plane blur (Gaussian σ), mm.
    pub psf_sigma_mm: f64,
    /// The wall around the lumen, HU.
    pub wall_hu: f64,
}

pub const VESSEL: Vessel = Vessel {
    mean_area_cm2: 4.0,
    mean_flow_cm3_s: 80.0,
    reflection: 0.5,
    outlet_beyond: 0.5,
    psf_sigma_mm: 0.6,
    wall_hu: 45.0,
};

/// Area-table positions, cm (the imaging's own spacing).
const SPACING_CM: f64 = 0.1;

/// How much larger one slice's area error is than the edge-noise estimate
/// of [`slice_area_sd_cm2`] says without it: the segmentation's own
/// efficiency, measured on renderings of the anatomical phantom (lumen
/// 350 HU in a 45 HU wall, 0.7 mm pixels, 0.6 mm blur, 1 mm slices; the
/// table's stated error at 10 and 20 HU gave 4.56 and 4.71). Run
/// `cargo test --release --test integration surveys::plan -- --ignored --nocapture`
/// to measure it again.
pub const SEGMENTATION_FACTOR: f64 = 4.65;

/// One phase's area error on one slice, cm²: noise σ_HU moves the lumen's
/// edge by σ_HU over the edge's slope, which a blur σₑ (the scanner's and
/// the pixel's) makes ΔHU / (√(2π) σₑ); that shift is independent from
/// pixel to pixel along the perimeter P, so the area errs by about
/// σ_HU σₑ √(P p) / ΔHU, times [`SEGMENTATION_FACTOR`].
pub fn slice_area_sd_cm2(noise_hu: f64, lumen_hu: f64, pixel_mm: f64) -> f64 {
    let v = VESSEL;
    let contrast = (lumen_hu - v.wall_hu).max(1.0);
    let blur = (v.psf_sigma_mm.powi(2) + pixel_mm * pixel_mm / 12.0).sqrt();
    let perimeter_mm = 2.0 * (PI * v.mean_area_cm2 * 100.0).sqrt();
    let mm2 = SEGMENTATION_FACTOR * noise_hu / contrast * blur * (perimeter_mm * pixel_mm).sqrt();
    mm2 / 100.0
}

/// The errors a table of such slices states: per position (after the wall
/// smoother shares each slice's error over
/// [`crate::imaging::ERROR_CORRELATION_SLICES`] slices) and their
/// correlation length. Slices thicker than their spacing overlap, so
/// only one per thickness carries independent noise.
pub fn table_errors(slice_sd_cm2: f64, thickness_mm: f64, spacing_mm: f64) -> (f64, f64) {
    let slices = crate::imaging::ERROR_CORRELATION_SLICES;
    let correlation_mm = slices * spacing_mm;
    let independent_mm = thickness_mm.max(spacing_mm);
    (
        slice_sd_cm2 * (independent_mm / correlation_mm).sqrt(),
        correlation_mm,
    )
}

/// The inflow's complex harmonics q_k (k = 1..=k_max) of
/// q(t) = Q + Σ 2 Re(q_k e^(ikωt)), by the trapezoid rule over its samples.
pub fn inflow_harmonics(heart_rate_bpm: f64, k_max: usize) -> Vec<C64> {
    let (t, q) = crate::reference::physiological_inflow(heart_rate_bpm, VESSEL.mean_flow_cm3_s);
    let n = t.len().max(1) as f64;
    (1..=k_max)
        .map(|k| {
            let w = TAU * k as f64 / n;
            q.iter()
                .enumerate()
                .map(|(i, &v)| C64::from_polar(v / n, -w * i as f64))
                .sum()
        })
        .collect()
}

/// The fraction of the pulsatile inflow (RMS over the cycle) in harmonics
/// above `k`: what no table of those harmonics holds.
pub fn floor_above(heart_rate_bpm: f64, k: usize) -> f64 {
    let q = inflow_harmonics(heart_rate_bpm, 60);
    let power = |it: &[C64]| it.iter().map(|z| z.norm_sqr()).sum::<f64>();
    let total = power(&q);
    if total > 0.0 {
        (power(&q[k.min(q.len())..]) / total).sqrt()
    } else {
        0.0
    }
}

/// What a table is made of: the protocol's sampling and the errors its
/// images will state.
pub struct Sampling {
    pub length_cm: f64,
    pub phases: usize,
    pub window_s: f64,
    pub heart_rate_bpm: f64,
    pub error_sd_cm2: f64,
    pub error_correlation_mm: f64,
}

/// The noise-free table of the model vessel at wave speed `c` (cm/s),
/// sampled as `s` says and stating its errors: in linear theory harmonic
/// k is a forward wave a e^(-iκ₊x) and its reflection b e^(iκ₋x),
/// κ± = kω/(c ± U), with inlet flow (c + U) a - (c - U) b = q_k and
/// b = R a e^(-i(κ₊+κ₋)L_r); the window's gain scales it.
pub fn table(c: f64, s: &Sampling) -> AreaTable {
    let v = VESSEL;
    let period = 60.0 / s.heart_rate_bpm;
    let omega = TAU / period;
    let u = v.mean_flow_cm3_s / v.mean_area_cm2;
    let bins = (s.phases.max(3) - 1) / 2;
    let q = inflow_harmonics(s.heart_rate_bpm, bins);
    let taper = WindowShape::default().taper();
    let outlet = s.length_cm * (1.0 + v.outlet_beyond);
    let n = (s.length_cm / SPACING_CM).round().max(2.0) as usize;
    let positions_cm: Vec<f64> = (0..=n).map(|j| j as f64 * SPACING_CM).collect();
    let waves: Vec<(f64, f64, C64, C64)> = (1..=bins)
        .map(|k| {
            let kw = k as f64 * omega;
            let (kp, km) = (kw / (c + u), kw / (c - u));
            let r = C64::from_polar(v.reflection, -(kp + km) * outlet);
            let a = q[k - 1] / ((c + u) - (c - u) * r);
            let gain = window::transfer(k as f64 * s.window_s / period, taper);
            (kp, km, a * gain, a * r * gain)
        })
        .collect();
    let phases: Vec<f64> = (0..s.phases).map(|i| i as f64 / s.phases as f64).collect();
    let areas_cm2 = phases
        .iter()
        .map(|&f| {
            positions_cm
                .iter()
                .map(|&x| {
                    let pulse: f64 = waves
                        .iter()
                        .enumerate()
                        .map(|(i, &(kp, km, a, b))| {
                            let k = (i + 1) as f64;
                            let sk = a * C64::from_polar(1.0, -kp * x)
                                + b * C64::from_polar(1.0, km * x);
                            2.0 * (sk * C64::from_polar(1.0, TAU * k * f)).re
                        })
                        .sum();
                    v.mean_area_cm2 + pulse
                })
                .collect()
        })
        .collect();
    AreaTable {
        heart_rate_bpm: s.heart_rate_bpm,
        phases,
        areas_cm2,
        temporal_window_s: Some(s.window_s),
        error_correlation_mm: Some(s.error_correlation_mm),
        area_error_sd_cm2: Some(vec![s.error_sd_cm2; positions_cm.len()]),
        positions_cm,
    }
}

/// The window the estimator will assume for such a table.
pub fn window_of(s: &Sampling) -> TemporalWindow {
    TemporalWindow {
        width_s: s.window_s,
        period_s: 60.0 / s.heart_rate_bpm,
        source: window::WindowSource::Options,
    }
}
