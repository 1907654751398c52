//! From a 4D volume to the area table S(t, x): seed, balloon snake on every
//! axial slice of every phase (the contour of one slice starts the next),
//! the wall smoothed into a surface (in z by a penalised spline, in time by
//! the trigonometric fit the engine uses), the centerline from the surface,
//! and the area cut perpendicular to the centerline every 1 mm.
//!
//! Phases are loaded one at a time through a callback, so memory holds one
//! phase and the contours, whatever the number of phases.

use serde::Serialize;

use crate::engine::AreaTable;

use super::arch;
use super::contour::{EdgeRead, LEAK_JUMP, MIN_CIRCULARITY, Stop, Stops};
pub use super::contour::{MeasureError, PhaseContours, SliceContour};
use super::layout::{Geometry, dot};
use super::seed::{self, CONTRAST_MIN_HU};
use super::snake::{Snake, SnakeParams, centroid, circularity};
use super::surface::{Cycle, Surface};
use super::track::{self, shrink, track_slice};
use super::volume::VolumeError;

/// The longest stretch of slices, mm, where the contour may leave the
/// lumen and the aorta still be followed on below it (bridged): a side
/// branch of up to 3 mm radius takes the contour off the lumen over about
/// its diameter (4 mm on 1 mm slices, more where the aorta is tilted).
const MAX_BRIDGE_MM: f64 = 10.0;
/// A stretch longer than this, mm, that also adds a third to the area is
/// a large branch (the coeliac trunk: 6 mm): the segment ends there.
const LARGE_BRANCH_MM: f64 = 5.5;
/// The longest segment measured.
pub const MAX_SEGMENT_CM: f64 = 40.0;
/// The default segment starts this far below the upper end of the lumen
/// followed (the arch), mm.
const BELOW_ARCH_MM: f64 = 10.0;
/// Edge blur (sigma, as measured: the scanner's point spread with the
/// edge search's own smoothing) beyond which the aortic wall's outer edge,
/// about 2 mm out, merges with the lumen's and areas come out too large.
/// Measured on anatomical phantoms (`appearance::` matrix, 0.7 mm pixels):
/// +0.1 % at 0.84 mm, +0.9 % at 0.97 mm, +6 % at 1.12 mm.
const MAX_EDGE_SIGMA_MM: f64 = 0.95;

/// Above this the areas are flagged as read through noise: the area on
/// single edge profiles exceeds the reported one (on averaged profiles) by
/// this fraction. Measured on anatomical phantoms, lumen 250 HU (reading,
/// then the areas' true bias; `appearance::survey` with `SURVEY_SET`):
/// 20 HU noise 0.22 % (+0.27 %), 25 HU 0.50 % (+0.57 %), 28 HU 0.70 %
/// (+0.86 %), 25 HU correlated over 0.5 mm 0.85 % (+1.53 %), 30 HU
/// correlated over 0.4 mm 1.03 % (+2.48 %); within 0.1 % of zero on every
/// other rendering of the matrix.
const MAX_EDGE_NOISE_BIAS: f64 = 0.005;

#[derive(Debug, Clone, Default, Serialize, PartialEq)]
pub struct SegmentRequest {
    /// A point inside the aorta (patient coordinates, mm); found
    /// automatically when absent.
    pub seed_mm: Option<[f64; 3]>,
    /// Where the segment starts (x = 0); when absent, 1 cm below where the
    /// lumen followed upwards stops (the arch) or the stack ends.
    pub start_mm: Option<[f64; 3]>,
    /// At most this long; when absent, as far as the aorta can be followed
    /// (at most [`MAX_SEGMENT_CM`]).
    pub length_cm: Option<f64>,
    /// Harmonics of the wall's periodic fit over the cycle. Null: every
    /// harmonic the phases resolve (the analysis chooses from the table).
    pub harmonics: Option<usize>,
}

#[derive(Debug, Clone, Serialize)]
pub struct SeedReport {
    pub position_mm: [f64; 3],
    /// `given` or `automatic`.
    pub source: &'static str,
    pub detail: String,
}

#[derive(Debug, Clone, Serialize)]
pub struct Quality {
    pub contours: usize,
    pub not_converged: usize,
    pub leaks: usize,
    /// Contours that left the lumen for a few slices (a side branch, a
    /// plaque) and that the wall surface passes over.
    pub bridged: usize,
    /// Contours with a calcified plaque just outside, which the wall
    /// surface passes over too.
    pub calcium: usize,
    /// Slices the wall surface passes over in every phase: bridged ones,
    /// those with calcium, those whose contours stand out of their
    /// neighbours', and the slices either side.
    pub passed_over: usize,
    pub min_circularity: f64,
    /// Median blur of the lumen edge, mm.
    pub edge_sigma_mm: f64,
    /// Median over the contours of how much larger the area read on single
    /// edge profiles is than the area reported (a fraction): noise moving
    /// the edge towards the wall, and about the reported areas' own bias.
    pub edge_noise_bias: f64,
    /// Tilt of the centerline from the slice normal, degrees (mean over
    /// the segment and the cycle).
    pub tilt_deg: f64,
}

/// Where the measured segment lies and why it starts and ends there.
#[derive(Debug, Clone, Serialize)]
pub struct Extent {
    /// The centerline at the segment's start and end (phase mean), mm.
    pub start_mm: [f64; 3],
    pub end_mm: [f64; 3],
    pub length_cm: f64,
    /// `requested` (segment.start_mm), `below_arch` (1 cm below where the
    /// centerline bends into the arch, or where the lumen followed upwards
    /// stops being a round vessel), `stack_top`
    /// (1 cm below the top of the stack).
    pub start_reason: &'static str,
    /// `length` (segment.length_cm, or the 40 cm cap), `branch` (the area
    /// jumps: a large branch, such as the coeliac trunk, or a leak),
    /// `lumen_lost` (the contour stops being a round lumen), `stack_end`.
    pub end_reason: &'static str,
    /// The same in words.
    pub detail: String,
}

#[derive(Debug, Clone, Serialize)]
pub struct Measurement {
    pub areas: AreaTable,
    pub extent: Extent,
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

/// The study's frame (at its first slice) and every slice's position in it,
/// when there are enough slices and phases to measure.
fn frame_of(grid: &StudyGrid) -> Result<(Frame, Vec<[f64; 3]>), MeasureError> {
    let nslices = grid.slice_positions_mm.len();
    let nphases = grid.phases_percent.len();
    if nslices < 5 || nphases == 0 {
        return Err(MeasureError::Segment(format!(
            "{nslices} slices and {nphases} phases; at least 5 slices are needed"
        )));
    }
    let frame = Frame::new(grid.geometry, grid.slice_positions_mm[0]);
    let slice_local: Vec<[f64; 3]> = grid
        .slice_positions_mm
        .iter()
        .map(|p| frame.local(*p))
        .collect();
    Ok((frame, slice_local))
}

impl Cut {
    fn length_cm(&self) -> f64 {
        self.positions.last().copied().unwrap_or(0.0)
    }

    /// Where the segment lies (`centerline_mm`: its centerline in patient
    /// coordinates) and why.
    fn extent(&self, centerline_mm: &[[f64; 3]]) -> Extent {
        let length_cm = self.length_cm();
        Extent {
            start_mm: centerline_mm.first().copied().unwrap_or_default(),
            end_mm: centerline_mm.last().copied().unwrap_or_default(),
            length_cm,
            start_reason: self.start_reason,
            end_reason: self.end_reason,
            detail: describe_extent(length_cm, self.start_reason, self.arch, self.end_reason),
        }
    }
}

/// The slices as the seed is looked for and located on: their frame,
/// their positions in it, and the rows and columns of a slice.
struct Stack<'a> {
    frame: &'a Frame,
    slice_local: &'a [[f64; 3]],
    /// The slices' positions along the normal, mm.
    w: &'a [f64],
    shape: [usize; 2],
    /// The slice index's step away from the heart.
    step: i64,
}

/// The segment cut from the wall: areas, centerline (frame coordinates),
/// positions and tilt as [`Surface::cut`] gives them, and why it starts
/// and ends where it does.
struct Cut {
    areas_cm2: Vec<Vec<f64>>,
    centerline: Vec<[f64; 3]>,
    positions: Vec<f64>,
    tilt: f64,
    start_reason: &'static str,
    end_reason: &'static str,
    /// The lumen followed upwards bent into the arch.
    arch: bool,
}

impl Stack<'_> {
    /// The seed (given or found on the first phase), its slice and pixel;
    /// a requested start is checked to lie in the stack too.
    fn seed(
        &self,
        request: &SegmentRequest,
        first: &[i16],
        warnings: &mut Vec<String>,
    ) -> Result<(SeedReport, usize, [f64; 2]), MeasureError> {
        let [rows, cols] = self.shape;
        let seed = match request.seed_mm {
            Some(p) => SeedReport {
                position_mm: p,
                source: "given",
                detail: "given in the request".into(),
            },
            None => find_seed(first, rows, cols, self.step, self.frame, self.slice_local)?,
        };
        let locate = |p: [f64; 3]| locate(self.frame, self.slice_local, self.shape, p);
        let (seed_slice, seed_px) = locate(seed.position_mm)?;
        if let Some(start) = request.start_mm {
            locate(start)?;
        }
        let seed_hu = first[seed_slice * rows * cols
            + seed_px[0].round() as usize * cols
            + seed_px[1].round() as usize];
        if f32::from(seed_hu) < CONTRAST_MIN_HU {
            warnings.push(format!(
                "the seed lies at {seed_hu} HU, outside contrast-filled blood (>= {CONTRAST_MIN_HU} HU)"
            ));
        }
        Ok((seed, seed_slice, seed_px))
    }

    /// The wall through the `tracked` slices' contours over `cycle`, and
    /// the slices it passes over.
    fn wall(
        &self,
        contours: &[PhaseContours],
        tracked: &[usize],
        cycle: Cycle,
    ) -> Result<(Surface, Vec<bool>), MeasureError> {
        let passed_over = super::surface::passed_over(contours, tracked);
        let surface = Surface::build(
            contours,
            tracked,
            &passed_over,
            self.slice_local,
            self.frame.spacing,
            cycle,
        )?;
        Ok((surface, passed_over))
    }

    /// How far the lumen may leave the contour and still be followed
    /// (bridged), and from how far on that is a large branch, in slices.
    fn reach(&self) -> track::Reach {
        track::Reach {
            until: None,
            bridge: ((MAX_BRIDGE_MM / slice_mm(self.w)).floor() as usize).max(1),
            large: (LARGE_BRANCH_MM / slice_mm(self.w)).floor() as usize,
        }
    }

    /// The segment from its start (requested, or below the heart end
    /// `top` of the slices followed) down to the length asked for or the
    /// `[up, down]` stops.
    fn cut(
        &self,
        surface: &Surface,
        request: &SegmentRequest,
        top: usize,
        [up_stop, down_stop]: [Option<(usize, Stop)>; 2],
        warnings: &mut Vec<String>,
    ) -> Result<Cut, MeasureError> {
        // Down is away from the heart.
        let down_w = self.step as f64 * w_sign(self.w);
        let arch = up_stop.is_some_and(|(_, why)| why == Stop::Arch);
        let (start_w, start_reason) =
            segment_start(request, self.frame, self.w[top], down_w, up_stop)?;
        let limit_cm = request
            .length_cm
            .unwrap_or(MAX_SEGMENT_CM)
            .min(MAX_SEGMENT_CM);
        let (areas_cm2, centerline, positions, tilt) = surface.cut(start_w, down_w, limit_cm)?;
        let length_cm = positions.last().copied().unwrap_or(0.0);
        let end_reason = segment_end(request, length_cm, limit_cm, down_stop, warnings);
        Ok(Cut {
            areas_cm2,
            centerline,
            positions,
            tilt,
            start_reason,
            end_reason,
            arch,
        })
    }
}

/// Why the segment ends where it does (said in `warnings` when it is
/// shorter than the length asked for).
fn segment_end(
    request: &SegmentRequest,
    length_cm: f64,
    limit_cm: f64,
    down_stop: Option<(usize, Stop)>,
    warnings: &mut Vec<String>,
) -> &'static str {
    let end_reason = if (length_cm - limit_cm).abs() <= 0.05 {
        "length"
    } else {
        down_stop.map_or("stack_end", |(_, why)| why.code())
    };
    if request.length_cm.is_some() && end_reason != "length" {
        warnings.push(format!(
            "the segment ends {length_cm:.1} cm along ({end_reason}); the table is shorter than the {limit_cm:.1} cm asked for"
        ));
    }
    end_reason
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
    let (frame, slice_local) = frame_of(grid)?;
    let nslices = slice_local.len();
    let w: Vec<f64> = slice_local.iter().map(|l| l[2]).collect();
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

    let stack = Stack {
        frame: &frame,
        slice_local: &slice_local,
        w: &w,
        shape: [rows, cols],
        step,
    };
    let (seed, seed_slice, seed_px) = stack.seed(request, &first, &mut warnings)?;

    let Tracked {
        mut contours,
        edge_reads,
        stops,
    } = follow_phases(
        first,
        load_phase,
        progress,
        grid.phases_percent,
        [rows, cols, nslices],
        frame.spacing,
        FollowFrom {
            slice: seed_slice,
            px: seed_px,
            reach: stack.reach(),
        },
    )?;
    // `up` indexes `stops` for the heart end: +1 in index.
    let (up, down) = if step < 0 { (1, 0) } else { (0, 1) };
    let (stops, lo, hi) = trim(
        &mut contours,
        stops,
        &slice_local,
        frame.spacing,
        seed_slice,
        up,
    )?;
    let tracked: Vec<usize> = (lo..=hi).collect();
    let mut quality = assess(&contours, &edge_reads, frame.spacing[0], &mut warnings);

    if !progress(0.85, "surface") {
        return Err(MeasureError::Canceled);
    }
    let cycle = Cycle {
        harmonics: request.harmonics,
        phases_percent: grid.phases_percent,
        heart_rate,
    };
    let (surface, passed_over) = stack.wall(&contours, &tracked, cycle)?;
    quality.passed_over = passed_over.iter().filter(|&&p| p).count();
    let top = if step < 0 { hi } else { lo };
    let cut = stack.cut(
        &surface,
        request,
        top,
        [stops[up], stops[down]],
        &mut warnings,
    )?;
    quality.tilt_deg = cut.tilt;
    let position_w: Vec<f64> = cut.centerline.iter().map(|l| l[2]).collect();
    let slice_w: Vec<f64> = tracked.iter().map(|&k| w[k]).collect();
    let area_error_sd_cm2 = super::errors::area_error_sd(
        &contours,
        &tracked,
        &passed_over,
        &slice_w,
        &position_w,
        cut.tilt,
    );
    let centerline_mm: Vec<[f64; 3]> = cut.centerline.iter().map(|&l| frame.patient(l)).collect();
    let extent = cut.extent(&centerline_mm);
    let areas = AreaTable {
        heart_rate_bpm: heart_rate,
        phases: grid.phases_percent.iter().map(|p| p / 100.0).collect(),
        positions_cm: cut.positions,
        areas_cm2: cut.areas_cm2,
        temporal_window_s: None,
        error_correlation_mm: Some(super::errors::correlation_mm(slice_mm(&w), cut.tilt)),
        area_error_sd_cm2,
    };
    Ok(Measurement {
        areas,
        extent,
        seed,
        centerline_mm,
        contours,
        quality,
        warnings,
    })
}

/// The slice nearest a point (patient mm) and its pixel there; an error
/// when it lies outside the imaged volume.
fn locate(
    frame: &Frame,
    slice_local: &[[f64; 3]],
    [rows, cols]: [usize; 2],
    p: [f64; 3],
) -> Result<(usize, [f64; 2]), MeasureError> {
    let l = frame.local(p);
    let w = |k: usize| slice_local[k][2];
    let k = (0..slice_local.len())
        .min_by(|&a, &b| (w(a) - l[2]).abs().total_cmp(&(w(b) - l[2]).abs()))
        .unwrap_or(0);
    let sl = slice_local[k];
    let px = [
        (l[1] - sl[1]) / frame.spacing[0],
        (l[0] - sl[0]) / frame.spacing[1],
    ];
    if (l[2] - w(k)).abs() > 2.0 * (w(1) - w(0)).abs().max(1.0)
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
}

/// Where the segment starts along the stack (local w, mm) and why: where
/// the request says, else a little below the arch or the stack's top
/// (`top_w`, `down_w` the sign of w away from the heart).
fn segment_start(
    request: &SegmentRequest,
    frame: &Frame,
    top_w: f64,
    down_w: f64,
    up_stop: Option<(usize, Stop)>,
) -> Result<(f64, &'static str), MeasureError> {
    let arch = up_stop.is_some_and(|(_, why)| why == Stop::Arch);
    Ok(match request.start_mm {
        Some(p) => {
            let start_w = frame.local(p)[2];
            check_requested_start(p, (start_w - top_w) * down_w, arch)?;
            (start_w, "requested")
        }
        None => (
            top_w + down_w * BELOW_ARCH_MM,
            if up_stop.is_some() {
                "below_arch"
            } else {
                "stack_top"
            },
        ),
    })
}

/// What following the lumen in every phase gives.
struct Tracked {
    contours: Vec<PhaseContours>,
    edge_reads: Vec<EdgeRead>,
    stops: Stops,
}

/// Where following starts (the seed's slice and pixel) and how far past a
/// branch it looks.
struct FollowFrom {
    slice: usize,
    px: [f64; 2],
    reach: track::Reach,
}

/// Every slice of every phase followed from the seed, up and down, until the lumen is lost (the arch above, a large branch
/// below) or the stack ends; phases loaded one at a time, `first` given.
fn follow_phases(
    first: Vec<i16>,
    load_phase: &mut dyn FnMut(usize) -> Result<Vec<i16>, VolumeError>,
    progress: &dyn Fn(f64, &str) -> bool,
    phases_percent: &[f64],
    [rows, cols, nslices]: [usize; 3],
    spacing: [f64; 2],
    from: FollowFrom,
) -> Result<Tracked, MeasureError> {
    let FollowFrom {
        slice: seed_slice,
        px: seed_px,
        reach: bridge,
    } = from;
    let nphases = phases_percent.len();
    let plane = rows * cols;
    let snake = Snake::new(SnakeParams::default());
    let mut contours: Vec<PhaseContours> = Vec::with_capacity(nphases);
    let mut seed_contour: Option<Vec<[f64; 2]>> = None;
    let mut edge_reads = Vec::new();
    let mut stops: Stops = [None, None];
    let mut data = Some(first);
    for (p, &phase_percent) in phases_percent.iter().enumerate() {
        let label = format!("segmenting phase {}/{nphases}", p + 1);
        if !progress(0.05 + 0.8 * p as f64 / nphases as f64, &label) {
            return Err(MeasureError::Canceled);
        }
        let hu = match data.take() {
            Some(d) => d,
            None => load_phase(p)?,
        };
        let snake_at = |k: usize, init: &[[f64; 2]]| {
            let slice = &hu[k * plane..(k + 1) * plane];
            track_slice(&snake, slice, k, [rows, cols], spacing, init)
        };
        let start_init = match &seed_contour {
            Some(c) => shrink(c, 0.7),
            None => snake.circle(seed_px, 3.0 / spacing[0]),
        };
        let (c0, s0) = snake_at(seed_slice, &start_init);
        edge_reads.push(s0);
        if seed_contour.is_none() {
            seed_contour = Some(c0.points_px.clone());
        }
        let mut slices = vec![c0.clone()];
        let ways = track::track_phase(&c0, nslices, &stops, contours.last(), bridge, &snake_at)?;
        for (d, way) in ways.into_iter().enumerate() {
            let dir = [-1i64, 1][d];
            edge_reads.extend(way.reads);
            if let Some((k, why)) = way.stop {
                let nearer = stops[d].is_none_or(|(j, _)| (k as i64 - j as i64) * dir < 0);
                if nearer {
                    stops[d] = Some((k, why));
                }
            }
            slices.extend(way.run);
        }
        slices.sort_by_key(|c| c.slice);
        contours.push(PhaseContours {
            phase_percent,
            slices,
        });
    }
    Ok(Tracked {
        contours,
        edge_reads,
        stops,
    })
}

/// Keeps the slices every phase followed, below the arch's bend (found on
/// the phase-mean centerline, `up` the heart end's index in `stops`): the
/// stops with the arch's, and the first and last slice kept.
fn trim(
    contours: &mut [PhaseContours],
    mut stops: Stops,
    slice_local: &[[f64; 3]],
    spacing: [f64; 2],
    seed_slice: usize,
    up: usize,
) -> Result<(Stops, usize, usize), MeasureError> {
    let nslices = slice_local.len();
    let (mut lo, mut hi) = followed(&stops, nslices);
    for pc in contours.iter_mut() {
        pc.slices.retain(|c| (lo..=hi).contains(&c.slice));
    }
    if hi >= lo + 4 {
        let centerline = mean_centroids(contours, lo, hi, slice_local, spacing);
        let seed_i = seed_slice.clamp(lo, hi) - lo;
        if let Some(i) = arch::arch_start(&centerline, seed_i, [-1, 1][up]) {
            stops[up] = Some((lo + i, Stop::Arch));
            (lo, hi) = followed(&stops, nslices);
            for pc in contours.iter_mut() {
                pc.slices.retain(|c| (lo..=hi).contains(&c.slice));
            }
        }
    }
    if hi < lo + 4 {
        return Err(MeasureError::Segment(format!(
            "the lumen could be followed over {} slices from the seed only",
            (hi + 1).saturating_sub(lo)
        )));
    }
    Ok((stops, lo, hi))
}

/// The slices between the stops, each way (inclusive).
fn followed(stops: &Stops, nslices: usize) -> (usize, usize) {
    (
        stops[0].map_or(0, |(k, _)| k + 1),
        stops[1].map_or(nslices - 1, |(k, _)| k.saturating_sub(1)),
    )
}

/// The lumen's centroid on slices lo..=hi, mean over the phases (the
/// cycle's motion averages out), local mm.
fn mean_centroids(
    contours: &[PhaseContours],
    lo: usize,
    hi: usize,
    slice_local: &[[f64; 3]],
    spacing: [f64; 2],
) -> Vec<[f64; 3]> {
    let mut sum = vec![[0.0; 2]; hi - lo + 1];
    let mut count = vec![0usize; hi - lo + 1];
    for c in contours.iter().flat_map(|pc| &pc.slices) {
        if (lo..=hi).contains(&c.slice) {
            let [row, col] = centroid(&c.points_px);
            sum[c.slice - lo][0] += col;
            sum[c.slice - lo][1] += row;
            count[c.slice - lo] += 1;
        }
    }
    (lo..=hi)
        .map(|k| {
            let n = count[k - lo].max(1) as f64;
            let o = slice_local[k];
            [
                o[0] + sum[k - lo][0] / n * spacing[1],
                o[1] + sum[k - lo][1] / n * spacing[0],
                o[2],
            ]
        })
        .collect()
}

/// A requested start above the top of what was followed (`below_top_mm`
/// < 0) is refused by name: where the top is the arch's bend, the arch (its
/// branches are not in the model); else the end of the lumen followed.
fn check_requested_start(p: [f64; 3], below_top_mm: f64, arch: bool) -> Result<(), MeasureError> {
    if below_top_mm >= 0.0 {
        return Ok(());
    }
    let at = format!("[{:.1}, {:.1}, {:.1}] mm", p[0], p[1], p[2]);
    let above = -below_top_mm;
    Err(MeasureError::Segment(if arch {
        format!(
            "the requested start {at} lies {above:.0} mm above where the centerline bends into the arch: \
             the segment must start below the arch (its branches are not in the model); \
             ask for a start at least {BELOW_ARCH_MM:.0} mm below the bend, or leave segment.start_mm out"
        )
    } else {
        format!(
            "the requested start {at} lies {above:.0} mm beyond the upper end of the lumen that could be followed \
             (every phase must be followed there); ask for a start below it, or leave segment.start_mm out"
        )
    }))
}

/// The mean distance between neighbouring slices, mm.
fn slice_mm(w: &[f64]) -> f64 {
    match (w.first(), w.last()) {
        (Some(a), Some(b)) if w.len() > 1 => (b - a).abs() / (w.len() - 1) as f64,
        _ => 1.0,
    }
}

fn describe_extent(length_cm: f64, start: &str, bend: bool, end: &str) -> String {
    let from = match start {
        "requested" => "from the requested start",
        "below_arch" if bend => "from 1 cm below where the centerline bends into the arch",
        "below_arch" => {
            "from 1 cm below where the lumen followed upwards stops being round (the arch)"
        }
        _ => "from 1 cm below the top of the stack",
    };
    let to = match end {
        "length" => "to the length asked for (or the 40 cm limit)",
        "branch" => {
            "to where the area jumps between slices (a large branch such as the coeliac trunk, or a leak)"
        }
        "lumen_lost" => "to where the contour stops being a round lumen",
        _ => "to the end of the stack",
    };
    format!("{length_cm:.1} cm of aorta, {from}, {to}")
}

/// Counts over the kept contours, and their warnings.
fn assess(
    contours: &[PhaseContours],
    edge_reads: &[EdgeRead],
    pixel_mm: f64,
    warnings: &mut Vec<String>,
) -> Quality {
    let mut quality = Quality {
        contours: 0,
        not_converged: 0,
        leaks: 0,
        bridged: 0,
        calcium: 0,
        passed_over: 0,
        min_circularity: 1.0,
        edge_sigma_mm: 0.0,
        edge_noise_bias: 0.0,
        tilt_deg: 0.0,
    };
    for pc in contours {
        let mut last: Option<&SliceContour> = None;
        for c in &pc.slices {
            quality.contours += 1;
            if c.bridged {
                quality.bridged += 1;
                continue;
            }
            quality.calcium += usize::from(c.calcium);
            if !c.converged {
                quality.not_converged += 1;
            }
            if last.is_some_and(|l| (c.area_mm2 / l.area_mm2 - 1.0).abs() > LEAK_JUMP) {
                quality.leaks += 1;
            }
            quality.min_circularity = quality.min_circularity.min(circularity(&c.points_px));
            last = Some(c);
        }
    }
    let median = |value: fn(&EdgeRead) -> f64| {
        let mut v: Vec<f64> = edge_reads.iter().map(value).collect();
        v.sort_by(f64::total_cmp);
        v.get(v.len() / 2).copied().unwrap_or(0.0)
    };
    quality.edge_sigma_mm = median(|e| e.sigma_px) * pixel_mm;
    quality.edge_noise_bias = median(|e| e.noise_bias);
    if quality.leaks > 0 {
        warnings.push(format!(
            "{} contours differ in area by more than {:.0} % from the neighbouring slice (a leak or a branch)",
            quality.leaks,
            LEAK_JUMP * 100.0
        ));
    }
    if quality.bridged > 0 {
        warnings.push(format!(
            "{} contours left the lumen for a few slices (a side branch or a plaque) and the wall surface passes over them",
            quality.bridged
        ));
    }
    if quality.calcium > 0 {
        warnings.push(format!(
            "{} contours have calcium (a plaque, or bone) just outside the lumen; the wall surface passes over them where fewer than half the slices have it",
            quality.calcium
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
    if quality.edge_sigma_mm > MAX_EDGE_SIGMA_MM {
        warnings.push(format!(
            "the lumen's edge is blurred over {:.2} mm (sigma, above {MAX_EDGE_SIGMA_MM} mm): the aortic wall's outer edge merges with it and the areas may be too large (by up to 6 %); a sharper reconstruction kernel avoids it",
            quality.edge_sigma_mm
        ));
    }
    if quality.edge_noise_bias > MAX_EDGE_NOISE_BIAS {
        warnings.push(format!(
            "the lumen's edge is noisy: read on single profiles the areas are {:.1} % larger than on profiles averaged along the contour, and the averaged areas are likely too large by as much or more (noise puts the edge towards the wall); a lower-noise reconstruction or a brighter contrast phase avoids it",
            100.0 * quality.edge_noise_bias
        ));
    }
    quality
}

/// +1 when the slice offsets increase with the index.
fn w_sign(w: &[f64]) -> f64 {
    if w[w.len() - 1] >= w[0] { 1.0 } else { -1.0 }
}

/// How far below the first slice with a find the seed search goes on
/// looking when that slice has a round bright structure behind the find
/// that did not count: in the arch's bend the descending aorta may move
/// too fast from one slice to the next to count where the ascending one
/// already does, mm.
const SEED_LOOK_ON_MM: f64 = 10.0;

fn find_seed(
    phase: &[i16],
    rows: usize,
    cols: usize,
    step: i64,
    frame: &Frame,
    slice_local: &[[f64; 3]],
) -> Result<SeedReport, MeasureError> {
    let nslices = slice_local.len();
    // From the top (the heart end) downwards, every 2nd slice of the upper
    // quarter.
    let spacing = slice_gap_mm(slice_local);
    let top: i64 = if step < 0 { nslices as i64 - 1 } else { 0 };
    let at = |k: usize, c: &seed::Candidate| {
        let o = slice_local[k];
        frame.patient([
            o[0] + c.center_px[1] * frame.spacing[1],
            o[1] + c.center_px[0] * frame.spacing[0],
            o[2],
        ])
    };
    let mut finds: Vec<(usize, seed::Candidate)> = Vec::new();
    let mut look_on = false;
    let mut k = top;
    for _ in 0..nslices / 4 {
        if let Some((k0, _)) = finds.first()
            && (!look_on || (k - *k0 as i64).abs() as f64 * spacing > SEED_LOOK_ON_MM)
        {
            break;
        }
        let Some((here, rest)) = persisting(phase, [rows, cols], k, step, frame, slice_local)
        else {
            break;
        };
        let ku = k as usize;
        if finds.is_empty() && !here.is_empty() {
            let y = here.iter().map(|c| at(ku, c)[1]).fold(f64::MIN, f64::max);
            look_on = rest.iter().any(|c| at(ku, c)[1] > y);
        }
        finds.extend(here.into_iter().map(|c| (ku, c)));
        k += 2 * step;
        if k < 0 || k >= nslices as i64 {
            break;
        }
    }
    // Below the arch the ascending aorta (and the pulmonary trunk) are
    // round and bright too: the descending aorta is the hindmost (+y).
    let (k, c) = finds
        .iter()
        .max_by(|(ka, a), (kb, b)| at(*ka, a)[1].total_cmp(&at(*kb, b)[1]))
        .ok_or_else(|| {
            MeasureError::Seed(
                "no round contrast-filled structure 1.5-3.5 cm across in the upper slices; give seed_mm"
                    .into(),
            )
        })?;
    // The seed goes a little below the top, so the surface has slices on
    // both sides of the segment's start.
    let ks = (*k as i64 + 3 * step).clamp(0, nslices as i64 - 1) as usize;
    Ok(SeedReport {
        position_mm: at(ks, c),
        source: "automatic",
        detail: format!(
            "the hindmost round contrast-filled structure ({:.1} mm across, {:.0} HU, roundness {:.2}) nearest the top of the stack, also present 5 mm below",
            c.diameter_mm, c.mean_hu, c.roundness
        ),
    })
}

/// The distance between the stack's first two slices, mm (at least 0.1).
fn slice_gap_mm(slice_local: &[[f64; 3]]) -> f64 {
    match slice_local {
        [a, b, ..] => (b[2] - a[2]).abs().max(0.1),
        _ => 1.0,
    }
}

/// The candidates of slice k that are also there 5 mm further down (within
/// 5 mm, their diameter within 20 %), and the others; None when the stack
/// ends first.
fn persisting(
    phase: &[i16],
    [rows, cols]: [usize; 2],
    k: i64,
    step: i64,
    frame: &Frame,
    slice_local: &[[f64; 3]],
) -> Option<(Vec<seed::Candidate>, Vec<seed::Candidate>)> {
    let plane = rows * cols;
    let below = (5.0 / slice_gap_mm(slice_local)).round().max(1.0) as i64;
    let kb = k + below * step;
    if kb < 0 || kb >= slice_local.len() as i64 {
        return None;
    }
    let slice = |k: i64| &phase[k as usize * plane..(k as usize + 1) * plane];
    let there = seed::candidates(slice(kb), rows, cols, frame.spacing);
    let here = seed::candidates(slice(k), rows, cols, frame.spacing);
    Some(here.into_iter().partition(|c| {
        there.iter().any(|d| {
            let dy = (c.center_px[0] - d.center_px[0]) * frame.spacing[0];
            let dx = (c.center_px[1] - d.center_px[1]) * frame.spacing[1];
            (dy * dy + dx * dx).sqrt() < 5.0 && (d.diameter_mm / c.diameter_mm - 1.0).abs() < 0.2
        })
    }))
}
