//! From a 4D volume to the area table S(t, x): seed, balloon snake on every
//! axial slice of every phase (the contour of one slice starts the next),
//! the wall smoothed into a surface (in z by a penalised spline, in time by
//! the trigonometric fit the engine uses), the centerline from the surface,
//! and the area cut perpendicular to the centerline every 1 mm.
//!
//! Phases are loaded one at a time through a callback, so memory holds one
//! phase and the contours, whatever the number of phases.

use nalgebra::DMatrix;
use serde::Serialize;

use crate::engine::AreaTable;
use crate::engine::spline::Spline;
use crate::engine::trig::{TrigBasis, fit};

use super::filter::Plane;
use super::layout::{Geometry, dot};
use super::seed::{self, CONTRAST_MIN_HU};
use super::snake::{EdgeMap, Snake, SnakeParams, centroid, polygon_area};
use super::volume::VolumeError;

/// Angles of the radial wall function and of the perpendicular cut.
const ANGLES: usize = 64;
/// Penalty of the wall smoother along the slices (second differences, per
/// slice): passes wavelengths above ~2 cm at 1 mm slices.
const SMOOTHING: f64 = 100.0;
/// Area change between neighbouring slices that counts as a leak.
const LEAK_JUMP: f64 = 0.2;
const MIN_CIRCULARITY: f64 = 0.8;

#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct SegmentRequest {
    /// A point inside the aorta (patient coordinates, mm); found
    /// automatically when absent.
    pub seed_mm: Option<[f64; 3]>,
    /// Where the segment starts (x = 0); the seed when absent.
    pub start_mm: Option<[f64; 3]>,
    pub length_cm: f64,
    /// Harmonics of the wall's periodic fit over the cycle.
    pub harmonics: usize,
}

impl Default for SegmentRequest {
    fn default() -> Self {
        Self {
            seed_mm: None,
            start_mm: None,
            length_cm: 10.0,
            harmonics: 3,
        }
    }
}

#[derive(Debug, thiserror::Error)]
pub enum MeasureError {
    #[error("{0}")]
    Volume(#[from] VolumeError),
    #[error("no seed: {0}")]
    Seed(String),
    #[error("the segment cannot be measured: {0}")]
    Segment(String),
    #[error("the study has no heart rate; give heart_rate_bpm with the analysis")]
    NoHeartRate,
    #[error("canceled")]
    Canceled,
}

#[derive(Debug, Clone, Serialize)]
pub struct SeedReport {
    pub position_mm: [f64; 3],
    /// `given` or `automatic`.
    pub source: &'static str,
    pub detail: String,
}

/// One slice's contour, for viewers: pixel coordinates (row, column) of the
/// slice image, rounded to 0.01 px.
#[derive(Debug, Clone, Serialize)]
pub struct SliceContour {
    pub slice: usize,
    pub points_px: Vec<[f64; 2]>,
    pub area_mm2: f64,
    pub converged: bool,
}

#[derive(Debug, Clone, Serialize)]
pub struct PhaseContours {
    pub phase_percent: f64,
    pub slices: Vec<SliceContour>,
}

#[derive(Debug, Clone, Serialize)]
pub struct Quality {
    pub contours: usize,
    pub not_converged: usize,
    pub leaks: usize,
    pub min_circularity: f64,
    /// Median blur of the lumen edge, mm.
    pub edge_sigma_mm: f64,
    /// Tilt of the centerline from the slice normal, degrees (mean over
    /// the segment and the cycle).
    pub tilt_deg: f64,
}

#[derive(Debug, Clone, Serialize)]
pub struct Measurement {
    pub areas: AreaTable,
    pub seed: SeedReport,
    /// Patient coordinates (mm) of the centerline at each position, phase-mean.
    pub centerline_mm: Vec<[f64; 3]>,
    pub contours: Vec<PhaseContours>,
    pub quality: Quality,
    pub warnings: Vec<String>,
}

/// The study as the measurement sees it.
pub struct StudyGrid<'a> {
    pub geometry: &'a Geometry,
    pub slice_positions_mm: &'a [[f64; 3]],
    pub phases_percent: &'a [f64],
    pub heart_rate_bpm: Option<f64>,
}

struct Frame {
    row_dir: [f64; 3],
    col_dir: [f64; 3],
    normal: [f64; 3],
    origin: [f64; 3],
    spacing: [f64; 2],
}

impl Frame {
    fn new(g: &Geometry, origin: [f64; 3]) -> Self {
        let o = g.orientation;
        Self {
            row_dir: [o[0], o[1], o[2]],
            col_dir: [o[3], o[4], o[5]],
            normal: g.normal,
            origin,
            spacing: g.pixel_spacing_mm,
        }
    }

    /// (u, v, w) in mm: along rows' direction, columns' direction, normal.
    fn local(&self, p: [f64; 3]) -> [f64; 3] {
        let d = [
            p[0] - self.origin[0],
            p[1] - self.origin[1],
            p[2] - self.origin[2],
        ];
        [
            dot(d, self.row_dir),
            dot(d, self.col_dir),
            dot(d, self.normal),
        ]
    }

    fn patient(&self, l: [f64; 3]) -> [f64; 3] {
        std::array::from_fn(|k| {
            self.origin[k] + l[0] * self.row_dir[k] + l[1] * self.col_dir[k] + l[2] * self.normal[k]
        })
    }
}

/// Measures S(t, x). `load_phase(k)` returns phase k, slice x row x column
/// HU; `progress(fraction, stage)` returns false to stop.
pub fn measure(
    grid: &StudyGrid,
    request: &SegmentRequest,
    load_phase: &mut dyn FnMut(usize) -> Result<Vec<i16>, VolumeError>,
    progress: &dyn Fn(f64, &str) -> bool,
) -> Result<Measurement, MeasureError> {
    let g = grid.geometry;
    let heart_rate = grid.heart_rate_bpm.ok_or(MeasureError::NoHeartRate)?;
    let (rows, cols) = (g.rows as usize, g.columns as usize);
    let nslices = grid.slice_positions_mm.len();
    let nphases = grid.phases_percent.len();
    if nslices < 5 || nphases == 0 {
        return Err(MeasureError::Segment(format!(
            "{nslices} slices and {nphases} phases; at least 5 slices are needed"
        )));
    }
    let frame = Frame::new(g, grid.slice_positions_mm[0]);
    let slice_local: Vec<[f64; 3]> = grid
        .slice_positions_mm
        .iter()
        .map(|p| frame.local(*p))
        .collect();
    let w: Vec<f64> = slice_local.iter().map(|l| l[2]).collect();
    let plane = rows * cols;
    let mut warnings = Vec::new();

    if !progress(0.0, "loading") {
        return Err(MeasureError::Canceled);
    }
    let first = load_phase(0)?;
    // Away from the heart is towards the feet: decreasing patient z.
    let step: i64 = if g.normal[2] >= 0.0 { -1 } else { 1 };
    if g.normal[2].abs() < 0.5 {
        warnings
            .push("the slices are not axial; the segment is followed along the slice order".into());
    }

    let seed = match request.seed_mm {
        Some(p) => SeedReport {
            position_mm: p,
            source: "given",
            detail: "given in the request".into(),
        },
        None => find_seed(&first, rows, cols, step, &frame, &slice_local)?,
    };
    let locate = |p: [f64; 3]| -> Result<(usize, [f64; 2]), MeasureError> {
        let l = frame.local(p);
        let k = (0..nslices)
            .min_by(|&a, &b| (w[a] - l[2]).abs().total_cmp(&(w[b] - l[2]).abs()))
            .unwrap_or(0);
        let sl = slice_local[k];
        let px = [
            (l[1] - sl[1]) / frame.spacing[0],
            (l[0] - sl[0]) / frame.spacing[1],
        ];
        if (l[2] - w[k]).abs() > 2.0 * (w[1] - w[0]).abs().max(1.0)
            || px[0] < 2.0
            || px[1] < 2.0
            || px[0] > rows as f64 - 3.0
            || px[1] > cols as f64 - 3.0
        {
            return Err(MeasureError::Seed(format!(
                "the point {p:?} mm is outside the imaged volume"
            )));
        }
        Ok((k, px))
    };
    let (seed_slice, seed_px) = locate(seed.position_mm)?;
    let start = request.start_mm.unwrap_or(seed.position_mm);
    let (start_slice, _) = locate(start)?;
    let seed_hu = first
        [seed_slice * plane + seed_px[0].round() as usize * cols + seed_px[1].round() as usize];
    if f32::from(seed_hu) < CONTRAST_MIN_HU {
        warnings.push(format!(
            "the seed lies at {seed_hu} HU, outside contrast-filled blood (>= {CONTRAST_MIN_HU} HU)"
        ));
    }

    // The slices to follow: from a little above the start to well past the
    // segment's end (the tilt is not known yet), within the stack.
    let spacing = (w[1] - w[0]).abs();
    let need = (request.length_cm * 10.0 / spacing * 1.5).ceil() as i64 + 4;
    let clamp = |k: i64| k.clamp(0, nslices as i64 - 1) as usize;
    let a = clamp(start_slice as i64 - 3 * step);
    let b = clamp(start_slice as i64 + need * step);
    let (lo, hi) = (a.min(b).min(seed_slice), a.max(b).max(seed_slice));
    let tracked: Vec<usize> = (lo..=hi).collect();

    let snake = Snake::new(SnakeParams::default());
    let mut contours: Vec<PhaseContours> = Vec::with_capacity(nphases);
    let mut seed_contour: Option<Vec<[f64; 2]>> = None;
    let mut quality = Quality {
        contours: 0,
        not_converged: 0,
        leaks: 0,
        min_circularity: 1.0,
        edge_sigma_mm: 0.0,
        tilt_deg: 0.0,
    };
    let mut sigmas = Vec::new();
    let mut data = Some(first);
    for p in 0..nphases {
        let label = format!("segmenting phase {}/{nphases}", p + 1);
        if !progress(0.05 + 0.8 * p as f64 / nphases as f64, &label) {
            return Err(MeasureError::Canceled);
        }
        let hu = match data.take() {
            Some(d) => d,
            None => load_phase(p)?,
        };
        let mut by_slice: Vec<Option<SliceContour>> = vec![None; nslices];
        let snake_at = |k: usize, init: &[[f64; 2]]| {
            let slice = &hu[k * plane..(k + 1) * plane];
            track_slice(&snake, slice, rows, cols, init)
        };
        let start_init = match &seed_contour {
            Some(c) => shrink(c, 0.7),
            None => snake.circle(seed_px, 3.0 / frame.spacing[0]),
        };
        let (c0, s0) = snake_at(seed_slice, &start_init);
        let c0 = scale(c0, seed_slice, frame.spacing);
        sigmas.push(s0);
        if seed_contour.is_none() {
            seed_contour = Some(c0.points_px.clone());
        }
        let seed_area = c0.area_mm2;
        let mut prev_seed = c0.points_px.clone();
        by_slice[seed_slice] = Some(c0);
        for dir in [-1i64, 1] {
            let mut prev = prev_seed.clone();
            let mut prev_area = seed_area;
            let mut k = seed_slice as i64 + dir;
            while k >= lo as i64 && k <= hi as i64 {
                let ku = k as usize;
                let (c, s) = snake_at(ku, &shrink(&prev, 0.8));
                sigmas.push(s);
                let c = scale(c, ku, frame.spacing);
                if (c.area_mm2 / prev_area - 1.0).abs() > LEAK_JUMP {
                    quality.leaks += 1;
                }
                prev_area = c.area_mm2;
                prev = c.points_px.clone();
                by_slice[ku] = Some(c);
                k += dir;
            }
            prev_seed = by_slice[seed_slice]
                .as_ref()
                .map(|c| c.points_px.clone())
                .unwrap_or_default();
        }
        let slices: Vec<SliceContour> = by_slice.into_iter().flatten().collect();
        for c in &slices {
            quality.contours += 1;
            if !c.converged {
                quality.not_converged += 1;
            }
            let circ = circularity(&c.points_px);
            quality.min_circularity = quality.min_circularity.min(circ);
        }
        contours.push(PhaseContours {
            phase_percent: grid.phases_percent[p],
            slices,
        });
    }
    sigmas.sort_by(f64::total_cmp);
    quality.edge_sigma_mm = sigmas.get(sigmas.len() / 2).copied().unwrap_or(0.0) * frame.spacing[0];
    if quality.leaks > 0 {
        warnings.push(format!(
            "{} contours differ in area by more than {:.0} % from the neighbouring slice (a leak or a branch)",
            quality.leaks,
            LEAK_JUMP * 100.0
        ));
    }
    if quality.not_converged > 0 {
        warnings.push(format!(
            "{} contours did not converge",
            quality.not_converged
        ));
    }
    if quality.min_circularity < MIN_CIRCULARITY {
        warnings.push(format!(
            "a contour has circularity {:.2} (below {MIN_CIRCULARITY}): the lumen is not round there, or the contour left it",
            quality.min_circularity
        ));
    }

    if !progress(0.85, "surface") {
        return Err(MeasureError::Canceled);
    }
    let surface = Surface::build(
        &contours,
        &tracked,
        &slice_local,
        &frame,
        request.harmonics,
        grid.phases_percent,
        heart_rate,
    )?;
    let start_w = frame.local(start)[2];
    let (areas_cm2, centerline, positions, tilt) =
        surface.cut(start_w, step as f64 * w_sign(&w), request.length_cm)?;
    quality.tilt_deg = tilt;
    if (positions.last().copied().unwrap_or(0.0) - request.length_cm).abs() > 0.05 {
        warnings.push(format!(
            "the stack ends {:.1} cm along the segment; the table is shorter than the {:.1} cm asked for",
            positions.last().copied().unwrap_or(0.0),
            request.length_cm
        ));
    }
    let centerline_mm = centerline.into_iter().map(|l| frame.patient(l)).collect();
    let areas = AreaTable {
        heart_rate_bpm: heart_rate,
        phases: grid.phases_percent.iter().map(|p| p / 100.0).collect(),
        positions_cm: positions,
        areas_cm2,
    };
    Ok(Measurement {
        areas,
        seed,
        centerline_mm,
        contours,
        quality,
        warnings,
    })
}

/// +1 when the slice offsets increase with the index.
fn w_sign(w: &[f64]) -> f64 {
    if w[w.len() - 1] >= w[0] { 1.0 } else { -1.0 }
}

fn find_seed(
    phase: &[i16],
    rows: usize,
    cols: usize,
    step: i64,
    frame: &Frame,
    slice_local: &[[f64; 3]],
) -> Result<SeedReport, MeasureError> {
    let plane = rows * cols;
    let nslices = slice_local.len();
    let w: Vec<f64> = slice_local.iter().map(|l| l[2]).collect();
    // From the top (the heart end) downwards, every 2nd slice of the upper
    // half; a find must be there 5 mm further down as well.
    let spacing = (w[1] - w[0]).abs().max(0.1);
    let below = (5.0 / spacing).round().max(1.0) as i64;
    let top: i64 = if step < 0 { nslices as i64 - 1 } else { 0 };
    let mut k = top;
    for _ in 0..nslices / 4 {
        let kb = k + below * step;
        if kb < 0 || kb >= nslices as i64 {
            break;
        }
        let ku = k as usize;
        let here = seed::candidates(
            &phase[ku * plane..(ku + 1) * plane],
            rows,
            cols,
            frame.spacing,
        );
        let there = seed::candidates(
            &phase[kb as usize * plane..(kb as usize + 1) * plane],
            rows,
            cols,
            frame.spacing,
        );
        let found = here.iter().find(|c| {
            there.iter().any(|d| {
                let dy = (c.center_px[0] - d.center_px[0]) * frame.spacing[0];
                let dx = (c.center_px[1] - d.center_px[1]) * frame.spacing[1];
                (dy * dy + dx * dx).sqrt() < 5.0
                    && (d.diameter_mm / c.diameter_mm - 1.0).abs() < 0.2
            })
        });
        if let Some(c) = found {
            // The seed goes a little below the top, so the surface has
            // slices on both sides of the segment's start.
            let ks = (k + 3 * step).clamp(0, nslices as i64 - 1) as usize;
            let o = slice_local[ks];
            let p = frame.patient([
                o[0] + c.center_px[1] * frame.spacing[1],
                o[1] + c.center_px[0] * frame.spacing[0],
                o[2],
            ]);
            return Ok(SeedReport {
                position_mm: p,
                source: "automatic",
                detail: format!(
                    "the round contrast-filled structure ({:.1} mm across, {:.0} HU, roundness {:.2}) nearest the top of the stack, also present 5 mm below",
                    c.diameter_mm, c.mean_hu, c.roundness
                ),
            });
        }
        k += 2 * step;
        if k < 0 || k >= nslices as i64 {
            break;
        }
    }
    Err(MeasureError::Seed(
        "no round contrast-filled structure 1.5-3.5 cm across in the upper slices; give seed_mm"
            .into(),
    ))
}

/// The snake on one slice, in a region around the start contour.
fn track_slice(
    snake: &Snake,
    slice: &[i16],
    rows: usize,
    cols: usize,
    init: &[[f64; 2]],
) -> (SliceContour, f64) {
    let (mut r0, mut r1, mut c0, mut c1) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
    for p in init {
        r0 = r0.min(p[0]);
        r1 = r1.max(p[0]);
        c0 = c0.min(p[1]);
        c1 = c1.max(p[1]);
    }
    let margin = (r1 - r0).max(c1 - c0).max(20.0) + 12.0;
    let ra = (r0 - margin).max(0.0) as usize;
    let rb = ((r1 + margin) as usize).min(rows - 1);
    let ca = (c0 - margin).max(0.0) as usize;
    let cb = ((c1 + margin) as usize).min(cols - 1);
    let region = Plane::crop(slice, cols, ra, ca, rb - ra + 1, cb - ca + 1);
    let local: Vec<[f64; 2]> = init
        .iter()
        .map(|p| [p[0] - ra as f64, p[1] - ca as f64])
        .collect();
    let levels = lumen_levels(&region, &local);
    let edges = EdgeMap::new(region, snake.params().smooth_px, levels);
    let c = snake.run(&edges, &local);
    let points_px: Vec<[f64; 2]> = c
        .points
        .iter()
        .map(|p| [p[0] + ra as f64, p[1] + ca as f64])
        .collect();
    (
        SliceContour {
            slice: 0,
            area_mm2: 0.0,
            points_px,
            converged: c.converged,
        },
        c.edge_sigma_px,
    )
}

/// Lumen level: the median inside the start contour (it starts inside);
/// surroundings: the region's 30th percentile (mostly tissue around a
/// vessel that fills a small part of it). None without contrast.
fn lumen_levels(region: &Plane, init: &[[f64; 2]]) -> Option<(f64, f64)> {
    let s = super::filter::gaussian(region, 1.0);
    let c = centroid(init);
    let inner: Vec<f64> = init
        .iter()
        .flat_map(|p| {
            [0.25, 0.5].map(|f| s.sample(c[0] + f * (p[0] - c[0]), c[1] + f * (p[1] - c[1])))
        })
        .collect();
    let quantile = |mut v: Vec<f64>, q: f64| {
        v.sort_by(f64::total_cmp);
        v[((v.len() - 1) as f64 * q) as usize]
    };
    let inside = quantile(inner, 0.5);
    let outside = quantile(s.data.iter().map(|&v| f64::from(v)).collect(), 0.3);
    (inside - outside > 80.0).then_some((inside, outside))
}

fn scale(mut c: SliceContour, slice: usize, spacing: [f64; 2]) -> SliceContour {
    c.slice = slice;
    c.area_mm2 = polygon_area(&c.points_px).abs() * spacing[0] * spacing[1];
    c
}

fn shrink(pts: &[[f64; 2]], f: f64) -> Vec<[f64; 2]> {
    let c = centroid(pts);
    pts.iter()
        .map(|p| [c[0] + f * (p[0] - c[0]), c[1] + f * (p[1] - c[1])])
        .collect()
}

fn circularity(pts: &[[f64; 2]]) -> f64 {
    let n = pts.len();
    let per: f64 = (0..n)
        .map(|i| {
            let (a, b) = (pts[i], pts[(i + 1) % n]);
            ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)).sqrt()
        })
        .sum();
    4.0 * std::f64::consts::PI * polygon_area(pts).abs() / (per * per)
}

/// The smoothed wall of every phase: centre (u, v) and radius at ANGLES
/// angles, as splines in w.
struct Surface {
    /// [phase] -> (cu, cv, radius splines), all in w.
    phases: Vec<(Spline, Spline, Vec<Spline>)>,
    w_range: (f64, f64),
}

impl Surface {
    #[allow(clippy::too_many_arguments)]
    fn build(
        contours: &[PhaseContours],
        tracked: &[usize],
        slice_local: &[[f64; 3]],
        frame: &Frame,
        harmonics: usize,
        phases_percent: &[f64],
        heart_rate: f64,
    ) -> Result<Self, MeasureError> {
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
                    .map(|p| {
                        [
                            o[0] + p[1] * frame.spacing[1],
                            o[1] + p[0] * frame.spacing[0],
                        ]
                    })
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
        let a = DMatrix::<f64>::identity(n, n) + SMOOTHING * d.transpose() * &d;
        let chol = a
            .cholesky()
            .ok_or_else(|| MeasureError::Segment("the wall smoother is singular".into()))?;
        for m in &mut values {
            *m = chol.solve(m);
        }
        // Over the cycle: the periodic trigonometric fit.
        let period = 60.0 / heart_rate;
        let times: Vec<f64> = phases_percent.iter().map(|p| p / 100.0 * period).collect();
        let h = harmonics.min(np.saturating_sub(1) / 2);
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
    fn cut(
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

/// Centroid (u, v) of a contour in mm and its radius at ANGLES angles
/// (linear in angle between the contour's points, exact for a circle).
fn radial(pts: &[[f64; 2]]) -> ([f64; 2], Vec<f64>) {
    let c = centroid(pts);
    let mut polar: Vec<(f64, f64)> = pts
        .iter()
        .map(|p| {
            let (du, dv) = (p[0] - c[0], p[1] - c[1]);
            (
                dv.atan2(du).rem_euclid(std::f64::consts::TAU),
                (du * du + dv * dv).sqrt(),
            )
        })
        .collect();
    polar.sort_by(|a, b| a.0.total_cmp(&b.0));
    let n = polar.len();
    let radii = (0..ANGLES)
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
        .collect();
    (c, radii)
}
