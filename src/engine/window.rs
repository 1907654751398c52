//! A CT phase is a temporal window, not an instant (docs/method.md section 7):
//! each phase image is reconstructed from projections spread over the
//! scanner's temporal window, so it shows the tube averaged over that
//! window. In time that is a convolution, which multiplies harmonic m of
//! S by the window's transfer function before the phases sample it.
//!
//! The window's width is its full width at half maximum (the usual measure
//! of a CT temporal sensitivity profile; a box's length). Its shape is not
//! known from the images, so the estimators assume a profile in the Tukey
//! family between a box (taper 0) and a Hann profile (taper 1) of that
//! width, take the family's mean transfer as nominal, and carry the spread
//! over the family into their uncertainty.

use std::f64::consts::PI;

use serde::{Deserialize, Serialize};

use super::error::InputError;

/// The default window when neither the options nor the study give one,
/// seconds: the middle of current scanners' 75-175 ms.
pub const DEFAULT_WIDTH_S: f64 = 0.125;
/// The range of windows a default stands for, seconds.
pub const DEFAULT_RANGE_S: [f64; 2] = [0.075, 0.175];
/// A harmonic the window leaves below this fraction of its amplitude (for
/// some shape of the family) is not resolved: undoing it would mostly
/// amplify noise and the shape's uncertainty.
pub const MIN_GAIN: f64 = 0.3;
/// Nodes of the average over the family's tapers.
const TAPER_NODES: usize = 16;

/// A window profile: what the phantom renders and the family the
/// estimators average over.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum WindowShape {
    /// Uniform weight over the width.
    #[default]
    Box,
    /// cos² over twice the width (half maximum at ± width / 2).
    Hann,
}

impl WindowShape {
    pub fn taper(self) -> f64 {
        match self {
            WindowShape::Box => 0.0,
            WindowShape::Hann => 1.0,
        }
    }
}

/// Where the window an analysis used came from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum WindowSource {
    /// options.temporal_window_s.
    Options,
    /// The study's acquisition timing (DICOM).
    Dicom,
    /// The area table's own temporal_window_s.
    Table,
    /// Not known: [`DEFAULT_WIDTH_S`], said in a warning.
    Default,
}

/// The window of an analysis: its width as a fraction of the cardiac
/// cycle, and where it came from.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TemporalWindow {
    pub width_s: f64,
    pub period_s: f64,
    pub source: WindowSource,
}

/// The widest window accepted, seconds: twice the slowest scanner's.
pub const MAX_WIDTH_S: f64 = 0.5;

/// Checks a window width (seconds) on its own and against the cycle.
pub fn check_width(field: &str, width_s: f64, period_s: f64) -> Result<(), InputError> {
    if !width_s.is_finite() || !(0.0..=MAX_WIDTH_S).contains(&width_s) {
        return Err(InputError::new(
            field,
            format!("must be a temporal window of 0-{MAX_WIDTH_S} s, got {width_s:.4e}"),
        ));
    }
    if width_s >= 0.5 * period_s {
        return Err(InputError::new(
            field,
            format!(
                "a temporal window of {width_s} s is half the cardiac cycle ({period_s:.3} s) or more: the phases would not resolve its first harmonic"
            ),
        ));
    }
    Ok(())
}

/// The window an analysis uses: the options', else the table's (called
/// `table_source`: the table's own, or the study's DICOM when imaging
/// measured it), else the default.
pub fn resolve(
    options_width_s: Option<f64>,
    table_width_s: Option<f64>,
    table_source: WindowSource,
    period_s: f64,
) -> TemporalWindow {
    let (width_s, source) = match (options_width_s, table_width_s) {
        (Some(w), _) => (w, WindowSource::Options),
        (None, Some(w)) => (w, table_source),
        (None, None) => (DEFAULT_WIDTH_S, WindowSource::Default),
    };
    TemporalWindow {
        width_s,
        period_s,
        source,
    }
}

/// sin(x)/x.
fn sinc(x: f64) -> f64 {
    if x.abs() < 1e-8 {
        1.0 - x * x / 6.0
    } else {
        x.sin() / x
    }
}

/// Transfer function at frequency `f` (cycles per width: harmonic m of a
/// window of width w over period T has f = m w / T) of the Tukey profile
/// with taper `r` and unit width at half maximum. That profile is a box of
/// the width convolved with a half-sine lobe of width b = r / (2 - r), so
/// its transfer is sinc(π f) cos(π f b) / (1 - (2 f b)²).
pub fn transfer(f: f64, taper: f64) -> f64 {
    let b = taper / (2.0 - taper);
    let y = 2.0 * f * b;
    let lobe = if (1.0 - y * y).abs() < 1e-6 {
        // cos(πy/2)/(1-y²) at y = 1.
        PI / 4.0
    } else {
        (PI * f * b).cos() / (1.0 - y * y)
    };
    sinc(PI * f) * lobe
}

/// The weight of the Tukey profile with taper `r` and unit width at half
/// maximum at offset `s` (in widths) from its centre; zero outside.
pub fn profile(s: f64, taper: f64) -> f64 {
    let support = 1.0 / (1.0 - 0.5 * taper);
    let flat = 0.5 * (1.0 - taper) * support;
    let a = s.abs();
    if a <= flat {
        1.0
    } else if a >= 0.5 * support {
        0.0
    } else {
        0.5 * (1.0 + (PI * (a - flat) / (0.5 * taper * support)).cos())
    }
}

/// Half the profile's support, in widths.
pub fn half_support(taper: f64) -> f64 {
    0.5 / (1.0 - 0.5 * taper)
}

impl TemporalWindow {
    /// Instantaneous samples.
    pub fn instant(period_s: f64) -> Self {
        Self {
            width_s: 0.0,
            period_s,
            source: WindowSource::Options,
        }
    }

    /// The warning a default window adds.
    pub fn warning(&self) -> Option<String> {
        (self.source == WindowSource::Default).then(|| {
            format!(
                "the scanner's temporal window is not known (neither options.temporal_window_s nor the study gives it): {:.0} ms is assumed, and the flow band spans windows of {:.0}-{:.0} ms",
                1e3 * self.width_s,
                1e3 * DEFAULT_RANGE_S[0],
                1e3 * DEFAULT_RANGE_S[1]
            )
        })
    }

    /// The window's width as a fraction of the cycle.
    pub fn fraction(&self) -> f64 {
        self.width_s / self.period_s
    }

    pub fn is_instant(&self) -> bool {
        self.width_s <= 0.0
    }

    /// Harmonic m's gain for a profile of taper `r`.
    pub fn gain(&self, m: usize, taper: f64) -> f64 {
        transfer(m as f64 * self.fraction(), taper)
    }

    /// Harmonic m's gain for the window as drawn: `width_scale` times the
    /// width (a default window's range), taper `r`.
    pub fn gain_scaled(&self, m: usize, width_scale: f64, taper: f64) -> f64 {
        transfer(m as f64 * self.fraction() * width_scale, taper)
    }

    /// The mean gain of harmonic m over the family's tapers (midpoint rule).
    pub fn nominal_gain(&self, m: usize) -> f64 {
        (0..TAPER_NODES)
            .map(|i| self.gain(m, (i as f64 + 0.5) / TAPER_NODES as f64))
            .sum::<f64>()
            / TAPER_NODES as f64
    }

    /// The smallest and largest gain of harmonic m over the family.
    pub fn gain_range(&self, m: usize) -> (f64, f64) {
        let (a, b) = (self.gain(m, 0.0), self.gain(m, 1.0));
        (a.min(b), a.max(b))
    }

    /// Whether harmonic m keeps at least [`MIN_GAIN`] of its amplitude for
    /// every shape of the family (and, for a default window, its widest).
    pub fn resolves(&self, m: usize) -> bool {
        let widest = if self.source == WindowSource::Default {
            DEFAULT_RANGE_S[1] / DEFAULT_WIDTH_S
        } else {
            1.0
        };
        (0..=TAPER_NODES).all(|i| {
            let r = i as f64 / TAPER_NODES as f64;
            self.gain_scaled(m, widest, r) >= MIN_GAIN
        })
    }

    /// The highest harmonic up to `k_max` that the window resolves (0: none).
    pub fn highest_resolved(&self, k_max: usize) -> usize {
        (1..=k_max)
            .take_while(|&m| self.resolves(m))
            .last()
            .unwrap_or(0)
    }

    /// The range of widths a bootstrap draws, as multiples of the width:
    /// a default stands for any current scanner's.
    pub fn width_scale_range(&self) -> [f64; 2] {
        if self.source == WindowSource::Default {
            [
                DEFAULT_RANGE_S[0] / DEFAULT_WIDTH_S,
                DEFAULT_RANGE_S[1] / DEFAULT_WIDTH_S,
            ]
        } else {
            [1.0, 1.0]
        }
    }
}

/// Gauss-Legendre nodes and weights on [-1, 1] (Newton on P_n).
pub fn gauss_legendre(n: usize) -> Vec<(f64, f64)> {
    (0..n)
        .map(|i| {
            let mut x = (PI * (i as f64 + 0.75) / (n as f64 + 0.5)).cos();
            let mut dp = 1.0;
            for _ in 0..100 {
                let (mut p0, mut p1) = (1.0, x);
                for k in 2..=n {
                    let kf = k as f64;
                    (p0, p1) = (p1, ((2.0 * kf - 1.0) * x * p1 - (kf - 1.0) * p0) / kf);
                }
                dp = n as f64 * (x * p1 - p0) / (x * x - 1.0);
                let dx = p1 / dp;
                x -= dx;
                if dx.abs() < 1e-15 {
                    break;
                }
            }
            (x, 2.0 / ((1.0 - x * x) * dp * dp))
        })
        .collect()
}

/// Quadrature of the profile of `shape` (offsets in widths, weights summing
/// to 1): Gauss-Legendre on each smooth piece, so a phase averaged through
/// it is exact to rounding for the forward solver's trigonometric S.
pub fn quadrature(shape: WindowShape, nodes_per_piece: usize) -> Vec<(f64, f64)> {
    let r = shape.taper();
    let half = half_support(r);
    let flat = 0.5 * (1.0 - r) / (1.0 - 0.5 * r);
    let mut pieces = vec![(-flat, flat)];
    if r > 0.0 {
        pieces.push((-half, -flat));
        pieces.push((flat, half));
    }
    let gl = gauss_legendre(nodes_per_piece);
    let mut out: Vec<(f64, f64)> = Vec::new();
    for (a, b) in pieces {
        if b <= a {
            continue;
        }
        let (mid, h) = (0.5 * (a + b), 0.5 * (b - a));
        out.extend(gl.iter().map(|&(x, w)| {
            let s = mid + h * x;
            (s, w * h * profile(s, r))
        }));
    }
    let total: f64 = out.iter().map(|p| p.1).sum();
    out.into_iter().map(|(s, w)| (s, w / total)).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The transfer functions against direct quadrature of each profile's
    /// Fourier integral on a fine grid (a method independent of the closed
    /// forms), and the half maximum at ± width / 2.
    #[test]
    fn transfer_matches_the_profile() {
        for taper in [0.0, 0.3, 0.5, 1.0] {
            assert!((profile(0.5, taper) - if taper == 0.0 { 1.0 } else { 0.5 }).abs() < 1e-12);
            let half = half_support(taper);
            let n = 200_000;
            for f in [0.1, 0.45, 0.6, 0.9, 1.7] {
                let (mut num, mut den) = (0.0, 0.0);
                for i in 0..=n {
                    let s = -half + 2.0 * half * i as f64 / n as f64;
                    let w = profile(s, taper) * if i == 0 || i == n { 0.5 } else { 1.0 };
                    num += w * (2.0 * PI * f * s).cos();
                    den += w;
                }
                let direct = num / den;
                assert!(
                    (direct - transfer(f, taper)).abs() < 2e-5,
                    "taper {taper}, f {f}: {direct} vs {}",
                    transfer(f, taper)
                );
            }
        }
    }

    #[test]
    fn quadrature_integrates_the_profile_exactly() {
        for shape in [WindowShape::Box, WindowShape::Hann] {
            let q = quadrature(shape, 24);
            for f in [0.2, 0.7, 1.3] {
                let v: f64 = q.iter().map(|(s, w)| w * (2.0 * PI * f * s).cos()).sum();
                assert!(
                    (v - transfer(f, shape.taper())).abs() < 1e-12,
                    "{shape:?} {f}"
                );
            }
        }
    }

    #[test]
    fn a_window_resolves_the_harmonics_it_leaves() {
        let w = TemporalWindow {
            width_s: 0.15,
            period_s: 1.0,
            source: WindowSource::Options,
        };
        // Hann of 0.15 s keeps 0.35 of harmonic 4 and 0.17 of harmonic 5.
        assert_eq!(w.highest_resolved(9), 4);
        assert!((w.gain(4, 1.0) - 0.3544).abs() < 1e-3);
        assert!((w.gain(4, 0.0) - 0.5046).abs() < 1e-3);
        let (lo, hi) = w.gain_range(4);
        let g = w.nominal_gain(4);
        assert!(lo < g && g < hi);
        let instant = TemporalWindow { width_s: 0.0, ..w };
        assert_eq!(instant.highest_resolved(9), 9);
        assert!((instant.nominal_gain(9) - 1.0).abs() < 1e-12);
    }
}
