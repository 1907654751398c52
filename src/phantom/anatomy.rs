//! An anatomical CTA phantom for checking segmentation against what real
//! studies show and the tube of [`crate::phantom::render`] lacks: the aortic
//! wall and periaortic fat around the lumen, lung beside it, the spine,
//! correlated noise, a wide point spread, an elliptical lumen, calcified
//! plaques on the wall, small branches, in-plane motion between phases and a
//! curved, tilted centerline. Every factor can be switched off.
//!
//! It is rendered by a different method from the tube's exact chords, on
//! purpose: every voxel is the mean of `sub_px`² x `sub_planes` point
//! samples, each classified by the structure it falls in (calcium, branch,
//! lumen, wall, fat, bone, lung, tissue, air, in that precedence; the
//! boundaries of the lumen's layers drawn as slightly blurred steps), so
//! the two renderers share no code that could hide a common bias.
//!
//! Geometry (patient LPS, mm). The centerline lies in a vertical plane whose
//! horizontal direction is e = (cos beta, sin beta, 0) (beta =
//! `plane_deg`), starts at P0 (arc length 0, the table's first position)
//! heading down at `tilt_deg` from -z, and bends with curvature 1 /
//! `curve_radius_mm` in that plane (0: straight), so its tilt at arc length
//! s is tilt + s / R. The lumen's section perpendicular to the centerline at
//! arc length s is an ellipse of area S(t, s) (the table, linear between its
//! positions, held beyond its ends) and axis ratio `axis_ratio`; the wall
//! and fat are bands of constant thickness outside it. Motion moves every
//! structure of the aorta in-plane by `motion_mm`/2 (cos 2 pi t, 0.6 sin
//! 2 pi t) at phase t; lung, spine and body stay.

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal, StandardUniform};
use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};

use std::path::{Path, PathBuf};

use crate::engine::{AreaTable, InputError};
use crate::phantom::render::{blur, check, check_hu, check_positive, check_sizes};
use crate::phantom::writer::{self, PhaseTagging, StudySpec, WriteError};

/// Sub-pixel samples of a block of pixels, row-major.
struct Fine {
    values: Vec<f64>,
    rows: usize,
    cols: usize,
}

impl Fine {
    /// The mean of pixel (r, c)'s n x n samples.
    fn pixel_mean(&self, r: usize, c: usize, n: usize) -> f64 {
        let mut acc = 0.0;
        for a in r * n..(r + 1) * n {
            acc += self.values[a * self.cols + c * n..a * self.cols + (c + 1) * n]
                .iter()
                .sum::<f64>();
        }
        acc / (n * n) as f64
    }

    /// The value at pixel (r, c)'s centre: its middle sample (n odd), or
    /// the mean of the four around the centre (n even).
    fn pixel_centre(&self, r: usize, c: usize, n: usize) -> f64 {
        let at = |a: usize, b: usize| self.values[a * self.cols + b];
        let (a, b) = (r * n + n / 2, c * n + n / 2);
        if n % 2 == 1 {
            at(a, b)
        } else {
            0.25 * (at(a - 1, b - 1) + at(a - 1, b) + at(a, b - 1) + at(a, b))
        }
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct AnatomySpec {
    pub rows: u32,
    pub columns: u32,
    pub pixel_spacing_mm: f64,
    /// Between slices, mm; also the slice thickness.
    pub slice_spacing_mm: f64,
    /// The centerline's angle from -z at the segment's start, degrees.
    pub tilt_deg: f64,
    /// Radius of the centerline's bend, mm (positive: the tilt grows going
    /// down); 0 for a straight centerline.
    pub curve_radius_mm: f64,
    /// Direction of the centerline's plane from the x axis, degrees.
    pub plane_deg: f64,
    pub lumen_hu: f64,
    pub tissue_hu: f64,
    /// Thickness of the aortic wall, mm (0: none) and its value.
    pub wall_mm: f64,
    pub wall_hu: f64,
    /// Thickness of the periaortic fat outside the wall, mm (0: none).
    pub fat_mm: f64,
    pub fat_hu: f64,
    /// Lung lateral (+x) of the aorta, this far beyond its fat, mm; negative
    /// for no lung.
    pub lung_gap_mm: f64,
    pub lung_hu: f64,
    /// A vertebral body posterior (+y) of the aorta, diameter mm (0: none).
    pub spine_diameter_mm: f64,
    pub spine_hu: f64,
    /// Larger over smaller semi-axis of the lumen's section, and the larger
    /// one's angle from the section's in-plane normal, degrees.
    pub axis_ratio: f64,
    pub axis_deg: f64,
    /// Calcified plaques on the wall, outside the lumen: how many, radius
    /// mm, value HU.
    pub calcifications: usize,
    pub calcium_radius_mm: f64,
    pub calcium_hu: f64,
    /// Small contrast-filled branches leaving the aorta perpendicular to
    /// its centerline: how many, radius mm.
    pub branches: usize,
    pub branch_radius_mm: f64,
    /// A large branch (the coeliac trunk, radius 3.5 mm) leaving anteriorly
    /// this far along the segment, mm; negative for none.
    pub coeliac_mm: f64,
    /// The aortic arch above the segment's start: the radius of its bend,
    /// mm (0: none, the descending aorta goes straight on upwards). From
    /// the start the centerline turns through half a circle towards the
    /// front (-y) and comes down again as the ascending aorta.
    pub arch_radius_mm: f64,
    /// How far the ascending aorta comes down below the arch's end, mm; its
    /// lumen is `ascending_scale` times the descending one's at the start.
    pub ascending_mm: f64,
    pub ascending_scale: f64,
    /// Peak-to-peak in-plane motion of the aorta over the cycle, mm.
    pub motion_mm: f64,
    /// Point spread function (Gaussian sigma), mm.
    pub psf_sigma_mm: f64,
    /// Noise standard deviation, HU, and its correlation length (sigma of
    /// the Gaussian that colours white noise), mm; 0 for white noise.
    pub noise_hu: f64,
    pub noise_correlation_mm: f64,
    /// Slices above the segment's start, and below its end, mm; a negative
    /// margin below ends the stack inside the table (so the images hold a
    /// part of a longer tube, with no held areas beyond its end).
    pub margin_mm: f64,
    pub margin_below_mm: f64,
    /// Point samples per pixel along each in-plane axis, and per slice.
    pub sub_px: usize,
    pub sub_planes: usize,
    /// How a pixel's value forms from the blurred scene (see [`PixelModel`]).
    pub pixel_model: PixelModel,
    pub seed: u64,
}

/// How a pixel's value forms from the scene.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum PixelModel {
    /// The scene's mean over the pixel's square, then blurred on the pixel
    /// grid, as simple renderers do. The pixel's square is a box filter
    /// whose sampled edge keeps content beyond the sampling limit, which a
    /// blur on the pixel grid cannot take out: an edge's apparent position
    /// then depends slightly on where it falls between pixels (by up to
    /// 0.004 px on average around a 14 px disc, enough to turn a lumen's
    /// pulsation into a gain error of 1-2 % where the vessel stays put on
    /// the grid).
    #[default]
    Box,
    /// The scene blurred by the point spread, evaluated at the pixel's
    /// centre: what a CT reconstruction computes. Rendered on the
    /// sub-sample grid around the aorta, blurred there and read at the
    /// centres. Without a point spread, the pixel's mean.
    Point,
}

/// The width of the boundaries' Gaussian profile, in fine samples: at 0.7
/// the sum over a lattice of samples of a blurred disc of 4 cm² is its area
/// to within 10⁻⁶ cm² whatever its radius and centre (0.5 leaves 2·10⁻⁵).
const EDGE_SIGMA_SAMPLES: f64 = 0.7;

impl Default for AnatomySpec {
    fn default() -> Self {
        Self {
            rows: 128,
            columns: 128,
            pixel_spacing_mm: 0.7,
            slice_spacing_mm: 1.0,
            tilt_deg: 0.0,
            curve_radius_mm: 0.0,
            plane_deg: 0.0,
            lumen_hu: 350.0,
            tissue_hu: 40.0,
            wall_mm: 2.0,
            wall_hu: 45.0,
            fat_mm: 4.0,
            fat_hu: -100.0,
            lung_gap_mm: 3.0,
            lung_hu: -850.0,
            spine_diameter_mm: 0.0,
            spine_hu: 600.0,
            axis_ratio: 1.0,
            axis_deg: 0.0,
            calcifications: 0,
            calcium_radius_mm: 1.2,
            calcium_hu: 1000.0,
            branches: 0,
            branch_radius_mm: 1.2,
            coeliac_mm: -1.0,
            arch_radius_mm: 0.0,
            ascending_mm: 60.0,
            ascending_scale: 1.2,
            motion_mm: 0.0,
            psf_sigma_mm: 0.6,
            noise_hu: 15.0,
            noise_correlation_mm: 0.0,
            margin_mm: 10.0,
            margin_below_mm: 10.0,
            sub_px: 4,
            sub_planes: 2,
            pixel_model: PixelModel::Box,
            seed: 1,
        }
    }
}

impl AnatomySpec {
    pub fn validate(&self) -> Result<(), InputError> {
        check_sizes(&[("rows", self.rows), ("columns", self.columns)], 16..=1024)?;
        check_positive(&[
            ("pixel_spacing_mm", self.pixel_spacing_mm),
            ("slice_spacing_mm", self.slice_spacing_mm),
            ("axis_ratio", self.axis_ratio),
        ])?;
        check(
            (1.0..=1.5).contains(&self.axis_ratio),
            "axis_ratio",
            format!("must be 1-1.5, got {}", self.axis_ratio),
        )?;
        let non_negative = [
            ("wall_mm", self.wall_mm),
            ("fat_mm", self.fat_mm),
            ("spine_diameter_mm", self.spine_diameter_mm),
            ("calcium_radius_mm", self.calcium_radius_mm),
            ("branch_radius_mm", self.branch_radius_mm),
            ("motion_mm", self.motion_mm),
            ("arch_radius_mm", self.arch_radius_mm),
            ("ascending_mm", self.ascending_mm),
            ("psf_sigma_mm", self.psf_sigma_mm),
            ("noise_hu", self.noise_hu),
            ("noise_correlation_mm", self.noise_correlation_mm),
            ("margin_mm", self.margin_mm),
            ("curve_radius_mm", self.curve_radius_mm.abs()),
        ];
        for (field, v) in non_negative {
            check(
                v.is_finite() && v >= 0.0,
                field,
                format!("must be non-negative, got {v}"),
            )?;
        }
        check(
            self.arch_radius_mm == 0.0 || (15.0..=80.0).contains(&self.arch_radius_mm),
            "arch_radius_mm",
            format!(
                "must be 0 (no arch) or 15-80 mm, got {}",
                self.arch_radius_mm
            ),
        )?;
        check(
            (0.5..=2.0).contains(&self.ascending_scale),
            "ascending_scale",
            format!("must be 0.5-2, got {}", self.ascending_scale),
        )?;
        check(
            self.curve_radius_mm == 0.0 || self.curve_radius_mm.abs() >= 50.0,
            "curve_radius_mm",
            "must be 0 (straight) or at least 50 mm",
        )?;
        check(
            self.tilt_deg.is_finite() && self.tilt_deg.abs() <= 60.0,
            "tilt_deg",
            format!("must lie in [-60, 60], got {}", self.tilt_deg),
        )?;
        for (field, v) in [("sub_px", self.sub_px), ("sub_planes", self.sub_planes)] {
            check((1..=8).contains(&v), field, format!("must be 1-8, got {v}"))?;
        }
        // Sizes that set the work (kernels, windows, samples): bounded.
        let at_most = [
            ("pixel_spacing_mm", self.pixel_spacing_mm, 5.0),
            ("slice_spacing_mm", self.slice_spacing_mm, 10.0),
            ("wall_mm", self.wall_mm, 10.0),
            ("fat_mm", self.fat_mm, 30.0),
            ("spine_diameter_mm", self.spine_diameter_mm, 100.0),
            ("calcium_radius_mm", self.calcium_radius_mm, 5.0),
            ("branch_radius_mm", self.branch_radius_mm, 5.0),
            ("motion_mm", self.motion_mm, 20.0),
            ("ascending_mm", self.ascending_mm, 300.0),
            ("psf_sigma_mm", self.psf_sigma_mm, 5.0),
            ("noise_correlation_mm", self.noise_correlation_mm, 5.0),
            ("margin_mm", self.margin_mm, 200.0),
            ("margin_below_mm", self.margin_below_mm, 200.0),
            ("calcifications", self.calcifications as f64, 50.0),
            ("branches", self.branches as f64, 50.0),
        ];
        for (field, v, max) in at_most {
            check(v <= max, field, format!("must be at most {max}, got {v}"))?;
        }
        check_hu(&[
            ("lumen_hu", self.lumen_hu),
            ("tissue_hu", self.tissue_hu),
            ("wall_hu", self.wall_hu),
            ("fat_hu", self.fat_hu),
            ("lung_hu", self.lung_hu),
            ("spine_hu", self.spine_hu),
            ("calcium_hu", self.calcium_hu),
        ])
    }
}

/// A ball (a calcified plaque) in the aorta's own coordinates.
#[derive(Debug, Clone, Copy)]
struct Ball {
    centre: [f64; 3],
    radius: f64,
}

/// A branch: a cylinder from `start` along `dir` for `length` mm.
#[derive(Debug, Clone, Copy)]
struct Branch {
    start: [f64; 3],
    dir: [f64; 3],
    length: f64,
    radius: f64,
}

/// The centerline: a circular arc (or a line) in the plane spanned by e and z.
#[derive(Debug, Clone, Copy)]
struct Arc {
    p0: [f64; 3],
    e: [f64; 2],
    tilt: f64,
    kappa: f64,
}

/// Where a point lies relative to the centerline: arc length s of its foot,
/// and its offsets in the normal plane along the in-plane normal (u) and the
/// plane's normal (v).
#[derive(Debug, Clone, Copy)]
struct Local {
    s: f64,
    u: f64,
    v: f64,
}

impl Arc {
    /// (q, z) in the centerline's plane at arc length s, relative to P0.
    fn qz(&self, s: f64) -> [f64; 2] {
        let t = self.tilt;
        if self.kappa == 0.0 {
            [s * t.sin(), -s * t.cos()]
        } else {
            let phi = t + self.kappa * s;
            [
                (t.cos() - phi.cos()) / self.kappa,
                -(phi.sin() - t.sin()) / self.kappa,
            ]
        }
    }

    fn point(&self, s: f64) -> [f64; 3] {
        let [q, z] = self.qz(s);
        [
            self.p0[0] + q * self.e[0],
            self.p0[1] + q * self.e[1],
            self.p0[2] + z,
        ]
    }

    /// Unit tangent (towards the feet) and in-plane normal at s, patient.
    fn frame(&self, s: f64) -> ([f64; 3], [f64; 3]) {
        let phi = self.tilt + self.kappa * s;
        let (sn, cs) = phi.sin_cos();
        (
            [sn * self.e[0], sn * self.e[1], -cs],
            [cs * self.e[0], cs * self.e[1], sn],
        )
    }

    fn binormal(&self) -> [f64; 3] {
        [-self.e[1], self.e[0], 0.0]
    }

    fn local(&self, p: [f64; 3]) -> Local {
        let d = [p[0] - self.p0[0], p[1] - self.p0[1], p[2] - self.p0[2]];
        let q = d[0] * self.e[0] + d[1] * self.e[1];
        let v = -d[0] * self.e[1] + d[1] * self.e[0];
        let z = d[2];
        let t = self.tilt;
        if self.kappa == 0.0 {
            let s = q * t.sin() - z * t.cos();
            let u = q * t.cos() + z * t.sin();
            return Local { s, u, v };
        }
        // The arc's centre, and the point's angle about it.
        let (cq, cz) = (t.cos() / self.kappa, t.sin() / self.kappa);
        let (dq, dz) = (q - cq, z - cz);
        let rho = (dq * dq + dz * dz).sqrt();
        let sign = self.kappa.signum();
        let phi = (-sign * dz).atan2(-sign * dq);
        let mut dphi = phi - t;
        dphi -= (dphi / std::f64::consts::TAU).round() * std::f64::consts::TAU;
        let s = dphi / self.kappa;
        // u along (cos phi, sin phi): towards the centre for kappa > 0.
        let u = sign * (1.0 / self.kappa.abs() - rho);
        Local { s, u, v }
    }
}

/// The aortic arch: half a torus from the segment's start (angle 0) over
/// to the ascending aorta (angle pi), which then runs straight down. In the
/// arch's plane, `e1` points from its centre to the start and `e2` up
/// (against the descending aorta's tangent there); `b` is their normal.
#[derive(Debug, Clone)]
struct Arch {
    centre: [f64; 3],
    e1: [f64; 3],
    e2: [f64; 3],
    b: [f64; 3],
    radius: f64,
    ascending: f64,
    scale: f64,
    /// Points along the arch's and the ascending aorta's centerline.
    points: Vec<[f64; 3]>,
}

impl Arch {
    fn new(arc: &Arc, spec: &AnatomySpec) -> Option<Self> {
        if spec.arch_radius_mm <= 0.0 {
            return None;
        }
        let (t, _) = arc.frame(0.0);
        // The front (-y) made perpendicular to the tangent.
        let front = [0.0, -1.0, 0.0];
        let d = add(front, t, -dot(front, t));
        let n = dot(d, d).sqrt();
        let e1 = [-d[0] / n, -d[1] / n, -d[2] / n];
        let e2 = [-t[0], -t[1], -t[2]];
        let radius = spec.arch_radius_mm;
        let mut arch = Self {
            centre: add(arc.point(0.0), e1, -radius),
            e1,
            e2,
            b: cross(e1, e2),
            radius,
            ascending: spec.ascending_mm,
            scale: spec.ascending_scale,
            points: Vec::new(),
        };
        arch.points = arch.centerline();
        Some(arch)
    }

    /// The same arch moved by `d` (the centerline's start placed in the
    /// field of view).
    fn shifted(mut self, d: [f64; 3]) -> Self {
        self.centre = add(self.centre, d, 1.0);
        for p in &mut self.points {
            *p = add(*p, d, 1.0);
        }
        self
    }

    /// mm beyond the lumen's edge (negative inside) for a lumen of radius
    /// `r` at the start (widening to `scale` r over the arch); None below
    /// the start's normal plane on the descending side, which is the
    /// descending aorta's, and beyond the ascending aorta's end.
    fn out(&self, q: [f64; 3], r: f64) -> Option<f64> {
        let d = add(q, self.centre, -1.0);
        let (x1, x2, w) = (dot(d, self.e1), dot(d, self.e2), dot(d, self.b));
        if x2 >= 0.0 {
            let theta = x2.atan2(x1);
            let rho = x1.hypot(x2);
            let lumen = r * (1.0 + (self.scale - 1.0) * theta / std::f64::consts::PI);
            Some((rho - self.radius).hypot(w) - lumen)
        } else if x1 < 0.0 && -x2 <= self.ascending {
            Some((-x1 - self.radius).hypot(w) - r * self.scale)
        } else {
            None
        }
    }

    fn centerline(&self) -> Vec<[f64; 3]> {
        let on_arch = (0..=24).map(|i| {
            let th = std::f64::consts::PI * i as f64 / 24.0;
            let p = add(self.centre, self.e1, self.radius * th.cos());
            add(p, self.e2, self.radius * th.sin())
        });
        let foot = add(
            add(self.centre, self.e1, -self.radius),
            self.e2,
            -self.ascending,
        );
        on_arch.chain(std::iter::once(foot)).collect()
    }
}

fn cross(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}

/// A phantom ready to render.
#[derive(Debug, Clone)]
pub struct Anatomy {
    spec: AnatomySpec,
    table: AreaTable,
    arc: Arc,
    arch: Option<Arch>,
    /// Arc length of each table position from P0, mm.
    knots_mm: Vec<f64>,
    r_max: f64,
    origin: [f64; 3],
    slices: usize,
    balls: Vec<Ball>,
    branches: Vec<Branch>,
    /// Semi-axis factors of the ellipse: a = r k_a, b = r / k_a.
    k_a: f64,
    axis: (f64, f64),
}

fn add(a: [f64; 3], b: [f64; 3], f: f64) -> [f64; 3] {
    [a[0] + f * b[0], a[1] + f * b[1], a[2] + f * b[2]]
}

fn dot(a: [f64; 3], b: [f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

impl Anatomy {
    pub fn new(spec: &AnatomySpec, table: &AreaTable) -> Result<Self, InputError> {
        spec.validate()?;
        table.validate()?;
        let x0 = table.positions_cm[0];
        let knots_mm: Vec<f64> = table.positions_cm.iter().map(|x| 10.0 * (x - x0)).collect();
        let s_max = table
            .areas_cm2
            .iter()
            .flatten()
            .fold(0.0f64, |m, &v| m.max(v));
        let r_max = (100.0 * s_max / std::f64::consts::PI).sqrt();
        let length = *knots_mm.last().unwrap_or(&0.0);
        let kappa = if spec.curve_radius_mm == 0.0 {
            0.0
        } else {
            1.0 / spec.curve_radius_mm
        };
        let beta = spec.plane_deg.to_radians();
        let mut arc = Arc {
            p0: [0.0; 3],
            e: [beta.cos(), beta.sin()],
            tilt: spec.tilt_deg.to_radians(),
            kappa,
        };
        check(
            spec.margin_below_mm.is_finite() && spec.margin_below_mm > -0.5 * length,
            "margin_below_mm",
            format!(
                "must be above minus half the segment ({:.0} mm)",
                -0.5 * length
            ),
        )?;
        let end_tilt = (arc.tilt + kappa * (length + spec.margin_below_mm)).to_degrees();
        check(
            end_tilt.abs() <= 60.0,
            "curve_radius_mm",
            format!(
                "the centerline would tilt {end_tilt:.0} degrees at the segment's end (at most 60)"
            ),
        )?;
        // The stack covers the centerline from margin above P0 to margin
        // below the end; the field of view is centred on its sweep.
        let (a, b) = (
            arc.point(-spec.margin_mm),
            arc.point(length + spec.margin_below_mm),
        );
        let dz = spec.slice_spacing_mm;
        let reach = r_max * spec.axis_ratio.sqrt() + spec.wall_mm + spec.fat_mm + spec.motion_mm;
        // The arch and the ascending aorta, with P0 at the origin for now.
        let arch = Arch::new(&arc, spec);
        let arch_points: &[[f64; 3]] = arch.as_ref().map_or(&[], |a| &a.points);
        let arch_top = arch_points
            .iter()
            .map(|p| p[2] + reach * spec.ascending_scale + 3.0)
            .fold(f64::MIN, f64::max);
        let (z_lo, z_hi) = (b[2].min(a[2]), b[2].max(a[2]).max(arch_top));
        let slices = ((z_hi - z_lo) / dz).ceil() as usize + 1;
        check_size(spec, slices, table.phases.len())?;
        // The ascending aorta is wider: its sweep is padded by the difference.
        let pad = (spec.ascending_scale - 1.0).max(0.0) * r_max;
        // With an arch, the descending aorta begins at the start.
        let s_top = if arch_points.is_empty() {
            -spec.margin_mm
        } else {
            0.0
        };
        let ([xl, xh], [yl, yh]) = sweep(
            &arc,
            arch_points,
            [s_top, length + spec.margin_below_mm],
            pad,
        );
        let px = spec.pixel_spacing_mm;
        let (w, h) = (f64::from(spec.columns) * px, f64::from(spec.rows) * px);
        let cos_max = (arc.tilt.abs().max((end_tilt.to_radians()).abs())).cos();
        check(
            xh - xl + 2.0 * reach / cos_max + 6.0 <= w
                && yh - yl + 2.0 * reach / cos_max + 6.0 <= h,
            "columns",
            format!("the aorta does not fit the {w:.0} x {h:.0} mm field of view"),
        )?;
        arc.p0 = [-(xl + xh) / 2.0, -(yl + yh) / 2.0, 0.0];
        let origin = [
            (px - w) / 2.0,
            (px - h) / 2.0,
            z_lo - (slices as f64 * dz - (z_hi - z_lo)) / 2.0,
        ];
        let k_a = spec.axis_ratio.sqrt();
        let axis = spec.axis_deg.to_radians().sin_cos();
        let mut me = Self {
            spec: spec.clone(),
            table: table.clone(),
            arc,
            arch: arch.map(|a| a.shifted(arc.p0)),
            knots_mm,
            r_max,
            origin,
            slices,
            balls: Vec::new(),
            branches: Vec::new(),
            k_a,
            axis,
        };
        me.place_details(length);
        me.place_coeliac();
        Ok(me)
    }

    /// Plaques and branches at fixed, seeded places along the segment.
    fn place_details(&mut self, length: f64) {
        let mut rng = ChaCha8Rng::seed_from_u64(self.spec.seed ^ 0x5eed);
        let mut uniform = |lo: f64, hi: f64| {
            let u: f64 = StandardUniform.sample(&mut rng);
            lo + (hi - lo) * u
        };
        let n = self.spec.calcifications;
        for i in 0..n {
            let s = length * (i as f64 + 0.5) / n as f64;
            let theta = uniform(0.0, std::f64::consts::TAU);
            let r = self.radius_along(s, theta) + self.spec.calcium_radius_mm + 0.2;
            let centre = self.offset_point(s, theta, r + 0.3 * self.spec.wall_mm);
            self.balls.push(Ball {
                centre,
                radius: self.spec.calcium_radius_mm,
            });
        }
        let m = self.spec.branches;
        for i in 0..m {
            let s = length * (i as f64 + 0.3) / m as f64;
            let theta = uniform(0.0, std::f64::consts::TAU);
            let (_, nrm) = self.arc.frame(s);
            let b = self.arc.binormal();
            let (st, ct) = theta.sin_cos();
            let dir = [
                ct * nrm[0] + st * b[0],
                ct * nrm[1] + st * b[1],
                ct * nrm[2] + st * b[2],
            ];
            self.branches.push(Branch {
                start: self.arc.point(s),
                dir,
                length: self.r_max * 1.5 + self.spec.wall_mm + self.spec.fat_mm + 8.0,
                radius: self.spec.branch_radius_mm,
            });
        }
    }

    /// The coeliac trunk, anterior (-y): the in-plane direction closest to it.
    fn place_coeliac(&mut self) {
        let s = self.spec.coeliac_mm;
        if s < 0.0 {
            return;
        }
        let (t, _) = self.arc.frame(s);
        // -y made perpendicular to the tangent.
        let a = [0.0, -1.0, 0.0];
        let along = dot(a, t);
        let d = add(a, t, -along);
        let norm = dot(d, d).sqrt();
        self.branches.push(Branch {
            start: self.arc.point(s),
            dir: [d[0] / norm, d[1] / norm, d[2] / norm],
            length: self.r_max * 1.5 + self.spec.wall_mm + self.spec.fat_mm + 15.0,
            radius: 3.5,
        });
    }

    /// The largest lumen radius over the cycle at s in direction theta of the
    /// normal plane, mm.
    fn radius_along(&self, s: f64, theta: f64) -> f64 {
        (0..self.table.phases.len())
            .map(|p| {
                let r = self.radius(p, s);
                let (u, v) = (theta.cos(), theta.sin());
                let (a, b) = self.rotate(u, v);
                r / ((a / self.k_a).powi(2) + (b * self.k_a).powi(2)).sqrt()
            })
            .fold(0.0, f64::max)
    }

    fn offset_point(&self, s: f64, theta: f64, r: f64) -> [f64; 3] {
        let (_, nrm) = self.arc.frame(s);
        let p = add(self.arc.point(s), nrm, r * theta.cos());
        add(p, self.arc.binormal(), r * theta.sin())
    }

    fn rotate(&self, u: f64, v: f64) -> (f64, f64) {
        let (sn, cs) = self.axis;
        (u * cs + v * sn, -u * sn + v * cs)
    }

    /// The lumen's equivalent radius sqrt(S / pi) at phase p, arc length s, mm.
    fn radius(&self, p: usize, s: f64) -> f64 {
        (100.0 * self.area_at(p, s) / std::f64::consts::PI).sqrt()
    }

    fn area_at(&self, p: usize, s: f64) -> f64 {
        let k = &self.knots_mm;
        let row = &self.table.areas_cm2[p];
        if s <= k[0] {
            return row[0];
        }
        if s >= k[k.len() - 1] {
            return row[row.len() - 1];
        }
        let j = k.partition_point(|&x| x <= s).clamp(1, k.len() - 1);
        let f = (s - k[j - 1]) / (k[j] - k[j - 1]);
        row[j - 1] + f * (row[j] - row[j - 1])
    }

    fn motion(&self, p: usize) -> [f64; 3] {
        let t = std::f64::consts::TAU * self.table.phases[p];
        let a = self.spec.motion_mm / 2.0;
        [a * t.cos(), 0.6 * a * t.sin(), 0.0]
    }

    /// The value at one point of phase p (HU).
    fn sample(&self, p: usize, x: [f64; 3], shift: [f64; 3]) -> f64 {
        let sp = &self.spec;
        let q = [x[0] - shift[0], x[1] - shift[1], x[2]];
        if self.balls.iter().any(|b| {
            let d = [q[0] - b.centre[0], q[1] - b.centre[1], q[2] - b.centre[2]];
            dot(d, d) < b.radius * b.radius
        }) {
            return sp.calcium_hu;
        }
        if self.branches.iter().any(|b| {
            let d = [q[0] - b.start[0], q[1] - b.start[1], q[2] - b.start[2]];
            let t = dot(d, b.dir);
            (0.0..b.length).contains(&t) && dot(d, d) - t * t < b.radius * b.radius
        }) {
            return sp.lumen_hu;
        }
        let l = self.arc.local(q);
        // Beyond the lumen's edge along the ray from the centre, mm
        // (negative inside); above the start, the arch's where there is one.
        // With it, the edge's distance from the centre along that ray.
        let (mut out, mut edge) = (f64::INFINITY, 0.0);
        if self.arch.is_none() || l.s >= 0.0 {
            let r = self.radius(p, l.s);
            let (a, b) = self.rotate(l.u, l.v);
            let rho = ((a / (r * self.k_a)).powi(2) + (b * self.k_a / r).powi(2)).sqrt();
            let along = (a * a + b * b).sqrt();
            out = along * (1.0 - 1.0 / rho.max(1e-12));
            edge = along / rho.max(1e-12);
        }
        if let Some((o, arch_r)) = self.arch.as_ref().and_then(|arch| {
            let r = self.radius(p, 0.0);
            arch.out(q, r).map(|o| (o, r))
        }) && o < out
        {
            (out, edge) = (o, arch_r);
        }
        self.layers(out, edge, x, l.s)
    }

    /// The Gaussian profile (sigma, mm) the boundaries are drawn with on
    /// the fine grid, or 0 for a ramp one sample wide (no point spread to
    /// take it out of).
    fn edge_sigma_mm(&self) -> f64 {
        let sp = &self.spec;
        let sigma = EDGE_SIGMA_SAMPLES * sp.pixel_spacing_mm / sp.sub_px.max(1) as f64;
        if sp.psf_sigma_mm > sigma { sigma } else { 0.0 }
    }

    /// The blur left to apply once the boundaries are drawn, mm: the point
    /// spread less the edge profile's own.
    fn remaining_psf_mm(&self) -> f64 {
        let (psf, edge) = (self.spec.psf_sigma_mm, self.edge_sigma_mm());
        (psf * psf - edge * edge).max(0.0).sqrt()
    }

    /// Lumen, wall, fat and surroundings at `out` mm beyond the lumen's
    /// edge, which is `edge` mm from the centre along the ray. Each boundary
    /// is drawn as a Gaussian-blurred step ([`Anatomy::edge_sigma_mm`], the
    /// point spread then blurs by the rest), centred where a blurred
    /// circle's share of its cells sums to its area (radius √(B² - σ²)): the
    /// samples' sum then follows the area as the lumen pulsates and moves
    /// over the grid (to 10⁻⁶ cm² on the fine lattice; the rendered slice's
    /// voxel sum to 5·10⁻⁵ of the area RMS, HU rounding included). A step
    /// leaves a lattice error of about 0.07 % of the area, and a linear ramp
    /// one sample wide (used without a point spread) still up to 3·10⁻⁴ at
    /// 3 samples per pixel, different at every radius and centre: where the
    /// vessel stays put on the grid, an error coherent along the whole
    /// segment in every phase, more than the pulsation's signal of the wave
    /// speed.
    fn layers(&self, out: f64, edge: f64, x: [f64; 3], s: f64) -> f64 {
        let sp = &self.spec;
        let sigma = self.edge_sigma_mm();
        let w = sp.pixel_spacing_mm / sp.sub_px.max(1) as f64;
        // The share of the point beyond the boundary d mm out.
        let beyond = |d: f64| {
            if sigma > 0.0 {
                let b = (edge + d).max(0.0);
                let centre = (b * b - sigma * sigma).max(0.0).sqrt();
                0.5 * libm::erfc(-(out - d + b - centre) / (sigma * std::f64::consts::SQRT_2))
            } else {
                (0.5 + (out - d) / w).clamp(0.0, 1.0)
            }
        };
        let outer = sp.wall_mm + sp.fat_mm;
        let mut v = sp.lumen_hu
            + (sp.wall_hu - sp.lumen_hu) * beyond(0.0)
            + (sp.fat_hu - sp.wall_hu) * beyond(sp.wall_mm);
        let rest = beyond(outer);
        if rest > 0.0 {
            v += (self.surroundings(x, s) - sp.fat_hu) * rest;
        }
        v
    }

    /// Spine, lung or tissue at a point outside the aorta.
    fn surroundings(&self, x: [f64; 3], s: f64) -> f64 {
        let sp = &self.spec;
        let c = self.arc.point(s);
        let reach = self.r_max * self.k_a + sp.wall_mm + sp.fat_mm;
        if sp.spine_diameter_mm > 0.0 {
            let rs = sp.spine_diameter_mm / 2.0;
            let centre = [c[0] - 0.4 * rs, c[1] + reach + sp.motion_mm + 3.0 + rs];
            if (x[0] - centre[0]).powi(2) + (x[1] - centre[1]).powi(2) < rs * rs {
                return sp.spine_hu;
            }
        }
        if sp.lung_gap_mm >= 0.0 && x[0] > c[0] + reach + sp.motion_mm + sp.lung_gap_mm {
            return sp.lung_hu;
        }
        sp.tissue_hu
    }

    pub fn spec(&self) -> &AnatomySpec {
        &self.spec
    }

    pub fn table(&self) -> &AreaTable {
        &self.table
    }

    pub fn slices(&self) -> usize {
        self.slices
    }

    /// The first pixel's centre of slice k (slice 0 the lowest), mm.
    pub fn slice_position_mm(&self, k: usize) -> [f64; 3] {
        [
            self.origin[0],
            self.origin[1],
            self.origin[2] + k as f64 * self.spec.slice_spacing_mm,
        ]
    }

    /// A point on the centerline at the segment's start, mm.
    pub fn seed_mm(&self) -> [f64; 3] {
        self.arc.point(0.0)
    }

    /// The centerline at arc length s (mm from the table's first position),
    /// at the cycle's mean position.
    pub fn centerline_mm(&self, s_mm: f64) -> [f64; 3] {
        self.arc.point(s_mm)
    }

    /// The table position (cm) of the centerline point nearest `p`.
    pub fn position_cm(&self, p: [f64; 3]) -> f64 {
        self.table.positions_cm[0] + self.arc.local(p).s / 10.0
    }

    /// The true section perpendicular to the centerline at table position
    /// `x_cm`, cm².
    pub fn area_cm2(&self, phase: usize, x_cm: f64) -> f64 {
        self.area_at(phase, 10.0 * (x_cm - self.table.positions_cm[0]))
    }

    /// Arc lengths (mm) of the branches' origins.
    pub fn branch_positions_mm(&self) -> Vec<f64> {
        self.branches
            .iter()
            .map(|b| self.arc.local(b.start).s)
            .collect()
    }

    /// One slice of phase p, rows x columns HU.
    pub fn render_slice(&self, p: usize, k: usize) -> Vec<i16> {
        self.with_noise(self.render_clean(p, k), p, k, self.spec.seed)
    }

    /// One slice of phase p before its noise, HU: with [`Self::with_noise`]
    /// what [`Self::render_slice`] gives, so that many noise draws can share
    /// one rendering of the scene.
    pub fn render_clean(&self, p: usize, k: usize) -> Vec<f64> {
        let sp = &self.spec;
        let (rows, cols) = (sp.rows as usize, sp.columns as usize);
        let px = sp.pixel_spacing_mm;
        let o = self.slice_position_mm(k);
        let shift = self.motion(p);
        let n = sp.sub_px.max(1);
        let sigma_px = self.remaining_psf_mm() / px;
        let window = self.aorta_window(o[2], shift, rows, cols);
        let point = sp.pixel_model == PixelModel::Point && sigma_px > 0.0;
        // Finely sampled: the window, and for point pixels a margin that the
        // fine blur reaches across.
        let margin = if point {
            (4.0 * sigma_px).ceil() as usize + 1
        } else {
            0
        };
        let region = window.map(|[r0, r1, c0, c1]| {
            [
                r0.saturating_sub(margin),
                (r1 + margin).min(rows - 1),
                c0.saturating_sub(margin),
                (c1 + margin).min(cols - 1),
            ]
        });
        let fine = region.map(|r| self.fine_samples(p, o, shift, r));
        let mut img = vec![0.0; rows * cols];
        for r in 0..rows {
            for c in 0..cols {
                let centre = [o[0] + c as f64 * px, o[1] + r as f64 * px, o[2]];
                img[r * cols + c] = match (&fine, region) {
                    (Some(f), Some([r0, r1, c0, c1]))
                        if (r0..=r1).contains(&r) && (c0..=c1).contains(&c) =>
                    {
                        f.pixel_mean(r - r0, c - c0, n)
                    }
                    _ => self.sample(p, centre, shift),
                };
            }
        }
        if sigma_px > 0.0 {
            blur(&mut img, rows, cols, sigma_px);
        }
        if let (true, Some(mut f), Some(reg), Some([r0, r1, c0, c1])) =
            (point, fine, region, window)
        {
            blur(&mut f.values, f.rows, f.cols, sigma_px * n as f64);
            for r in r0..=r1 {
                for c in c0..=c1 {
                    img[r * cols + c] = f.pixel_centre(r - reg[0], c - reg[2], n);
                }
            }
        }
        img
    }

    /// A clean slice (of [`Self::render_clean`]) with the noise of `seed`,
    /// stored as the scanner stores it.
    pub fn with_noise(&self, mut img: Vec<f64>, p: usize, k: usize, seed: u64) -> Vec<i16> {
        let (rows, cols) = (self.spec.rows as usize, self.spec.columns as usize);
        self.add_noise(&mut img, p, k, rows, cols, seed);
        img.iter()
            .map(|&v| v.round().clamp(-1024.0, 3071.0) as i16)
            .collect()
    }

    /// The scene at `sub_px`² points per pixel of `region` (rows and
    /// columns, inclusive), each the mean over `sub_planes` planes of the
    /// slice.
    fn fine_samples(&self, p: usize, o: [f64; 3], shift: [f64; 3], region: [usize; 4]) -> Fine {
        let sp = &self.spec;
        let (n, m) = (sp.sub_px.max(1), sp.sub_planes.max(1));
        let px = sp.pixel_spacing_mm;
        let [r0, r1, c0, c1] = region;
        let (frows, fcols) = ((r1 - r0 + 1) * n, (c1 - c0 + 1) * n);
        let f = |q: usize, nq: usize| (q as f64 + 0.5) / nq as f64 - 0.5;
        let mut values = vec![0.0; frows * fcols];
        for a in 0..frows {
            let y = o[1] + ((r0 + a / n) as f64 + f(a % n, n)) * px;
            for b in 0..fcols {
                let x = o[0] + ((c0 + b / n) as f64 + f(b % n, n)) * px;
                let acc: f64 = (0..m)
                    .map(|l| self.sample(p, [x, y, o[2] + f(l, m) * sp.slice_spacing_mm], shift))
                    .sum();
                values[a * fcols + b] = acc / m as f64;
            }
        }
        Fine {
            values,
            rows: frows,
            cols: fcols,
        }
    }

    /// Rows and columns (inclusive) around the aorta in a slice at height z,
    /// where voxels are sampled finely.
    fn aorta_window(
        &self,
        z: f64,
        shift: [f64; 3],
        rows: usize,
        cols: usize,
    ) -> Option<[usize; 4]> {
        let sp = &self.spec;
        let length = *self.knots_mm.last().unwrap_or(&0.0);
        let (mut lo, mut hi) = (
            -3.0 * sp.margin_mm - 50.0,
            length + 3.0 * sp.margin_mm + 50.0,
        );
        // The centerline descends monotonically (tilt below 90 degrees).
        for _ in 0..60 {
            let mid = 0.5 * (lo + hi);
            if self.arc.point(mid)[2] > z {
                lo = mid;
            } else {
                hi = mid;
            }
        }
        let c = self.arc.point(0.5 * (lo + hi));
        let tilt = (self.arc.tilt + self.arc.kappa * lo).cos().abs().max(0.3);
        let branch = self.branches.iter().map(|b| b.length).fold(0.0, f64::max);
        let reach = (self.r_max * self.k_a + sp.wall_mm + sp.fat_mm) / tilt
            + sp.calcium_radius_mm
            + sp.motion_mm
            + branch
            + 4.0;
        let px = sp.pixel_spacing_mm;
        let o = self.origin;
        let to_px =
            |v: f64, origin: f64, n: usize| ((v - origin) / px).clamp(0.0, (n - 1) as f64) as usize;
        // [y lo, y hi, x lo, x hi], mm.
        let mut bounds = [
            c[1] + shift[1] - reach,
            c[1] + shift[1] + reach,
            c[0] + shift[0] - reach,
            c[0] + shift[0] + reach,
        ];
        if let Some(arch) = &self.arch {
            // Every slice the arch or the ascending aorta crosses holds
            // the whole of both.
            let pts = &arch.points;
            let wide = (self.r_max + sp.wall_mm + sp.fat_mm) * arch.scale + sp.motion_mm + 4.0;
            let zs = pts.iter().map(|p| p[2]);
            let (z0, z1) = zs.fold((f64::MAX, f64::MIN), |(l, h), z| (l.min(z), h.max(z)));
            if (z0 - wide..=z1 + wide).contains(&z) {
                for p in pts {
                    bounds[0] = bounds[0].min(p[1] + shift[1] - wide);
                    bounds[1] = bounds[1].max(p[1] + shift[1] + wide);
                    bounds[2] = bounds[2].min(p[0] + shift[0] - wide);
                    bounds[3] = bounds[3].max(p[0] + shift[0] + wide);
                }
            }
        }
        Some([
            to_px(bounds[0], o[1], rows),
            to_px(bounds[1], o[1], rows),
            to_px(bounds[2], o[0], cols),
            to_px(bounds[3], o[0], cols),
        ])
    }

    fn add_noise(&self, img: &mut [f64], p: usize, k: usize, rows: usize, cols: usize, seed: u64) {
        let sp = &self.spec;
        if sp.noise_hu <= 0.0 {
            return;
        }
        let mut rng = ChaCha8Rng::seed_from_u64(
            seed.wrapping_mul(0x9e37_79b9_7f4a_7c15) ^ ((p as u64) << 32) ^ k as u64,
        );
        let mut noise: Vec<f64> = (0..img.len())
            .map(|_| StandardNormal.sample(&mut rng))
            .collect();
        let mut gain = 1.0;
        if sp.noise_correlation_mm > 0.0 {
            let sigma = sp.noise_correlation_mm / sp.pixel_spacing_mm;
            blur(&mut noise, rows, cols, sigma);
            // A normalised kernel k leaves white noise a variance of sum k²
            // (per axis; the blur is separable).
            let radius = (4.0 * sigma).ceil() as i64;
            let w: Vec<f64> = (-radius..=radius)
                .map(|d| (-0.5 * (d * d) as f64 / (sigma * sigma)).exp())
                .collect();
            let total: f64 = w.iter().sum();
            let sum2: f64 = w.iter().map(|v| (v / total).powi(2)).sum();
            gain = 1.0 / sum2;
        }
        for (v, n) in img.iter_mut().zip(&noise) {
            *v += sp.noise_hu * gain * n;
        }
    }

    /// The DICOM study this phantom is written as: one series per phase,
    /// axial slices, the table's heart rate and temporal window.
    pub fn study(&self) -> StudySpec {
        let px = self.spec.pixel_spacing_mm;
        // The same spec and table always write the same UIDs.
        let digest =
            Sha256::digest(serde_json::to_vec(&(&self.spec, &self.table)).unwrap_or_default());
        StudySpec {
            seed: format!("ctaflow-anatomy/{}", hex::encode(&digest[..12])),
            rows: self.spec.rows,
            columns: self.spec.columns,
            pixel_spacing_mm: [px, px],
            orientation: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0],
            origin_mm: self.origin,
            slice_spacing_mm: self.spec.slice_spacing_mm,
            slices: self.slices,
            phases_percent: self.table.phases.iter().map(|p| 100.0 * p).collect(),
            heart_rate_bpm: self.table.heart_rate_bpm,
            tagging: PhaseTagging::NominalPercentage,
            signed: true,
            implicit_vr: false,
            temporal_window_ms: self
                .table
                .temporal_window_s
                .filter(|&w| w > 0.0)
                .map(|w| 1e3 * w),
        }
    }

    /// Writes every phase into `dir`, one slice in memory at a time.
    pub fn write_study(&self, dir: &Path) -> Result<Vec<PathBuf>, WriteError> {
        writer::write_study(&self.study(), dir, |p, k| self.render_slice(p, k))
    }

    /// One phase, slices x rows x columns.
    pub fn render_phase(&self, p: usize) -> Vec<i16> {
        (0..self.slices)
            .flat_map(|k| self.render_slice(p, k))
            .collect()
    }
}

/// At most 2000 slices and 1.5e9 voxels over `phases` phases.
fn check_size(spec: &AnatomySpec, slices: usize, phases: usize) -> Result<(), InputError> {
    check(
        slices <= 2000,
        "slice_spacing_mm",
        format!("{slices} slices are too many"),
    )?;
    let voxels = slices as f64 * f64::from(spec.rows) * f64::from(spec.columns);
    check(
        voxels * phases as f64 <= 1.5e9,
        "rows",
        format!(
            "{phases} phases x {slices} slices of {}x{} are more than 1.5e9 voxels",
            spec.rows, spec.columns
        ),
    )?;
    Ok(())
}

/// The extent in x and y of the centerline from `s_top` to `s_end` along
/// it, and of the arch's points padded by `pad` (the wider ascending aorta).
fn sweep(
    arc: &Arc,
    arch_points: &[[f64; 3]],
    [s_top, s_end]: [f64; 2],
    pad: f64,
) -> ([f64; 2], [f64; 2]) {
    let span = s_end - s_top;
    let (xs, ys): (Vec<f64>, Vec<f64>) = (0..=40)
        .map(|i| arc.point(s_top + span * i as f64 / 40.0))
        .chain(
            arch_points
                .iter()
                .flat_map(|p| [-pad, pad].map(|d| [p[0] + d, p[1] + d, p[2]])),
        )
        .map(|p| (p[0], p[1]))
        .unzip();
    let span = |v: &[f64]| {
        v.iter()
            .fold((f64::MAX, f64::MIN), |(l, h), &x| (l.min(x), h.max(x)))
    };
    let ((xl, xh), (yl, yh)) = (span(&xs), span(&ys));
    ([xl, xh], [yl, yh])
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The lumen alone at 1000 HU on 0 HU: no wall, fat, lung, blur or noise.
    fn lumen_alone() -> AnatomySpec {
        AnatomySpec {
            lumen_hu: 1000.0,
            tissue_hu: 0.0,
            wall_mm: 0.0,
            fat_mm: 0.0,
            lung_gap_mm: -1.0,
            psf_sigma_mm: 0.0,
            noise_hu: 0.0,
            sub_planes: 4,
            ..AnatomySpec::default()
        }
    }

    fn table(s0: f64) -> AreaTable {
        AreaTable {
            heart_rate_bpm: 60.0,
            phases: vec![0.0, 0.5],
            positions_cm: (0..31).map(|j| j as f64 / 10.0).collect(),
            areas_cm2: vec![vec![s0; 31], vec![1.2 * s0; 31]],
            temporal_window_s: None,
            error_correlation_mm: None,
            area_error_sd_cm2: None,
        }
    }

    /// Lumen alone at 1000 HU on 0 HU, no blur or noise: the voxel sum of a
    /// slice is the axial section, S / cos(tilt) for a straight centerline
    /// (an ellipse cut obliquely), S / (cos tilt) with the axis ratio too,
    /// to 0.05 % at every slice (the lattice error of point sampling,
    /// about 0.07 % at 3 x 3 samples, would fail it).
    #[test]
    fn a_slice_holds_the_axial_section_of_the_lumen() {
        for (tilt, ratio, axis, sub) in [
            (0.0, 1.0, 0.0, 3),
            (30.0, 1.0, 0.0, 3),
            (20.0, 1.15, 40.0, 4),
        ] {
            let spec = AnatomySpec {
                tilt_deg: tilt,
                axis_ratio: ratio,
                axis_deg: axis,
                sub_px: sub,
                ..lumen_alone()
            };
            let a = Anatomy::new(&spec, &table(4.0)).expect("anatomy");
            for (k, p) in (a.slices() / 4..a.slices() * 3 / 4).flat_map(|k| [(k, 0), (k, 1)]) {
                let img = a.render_slice(p, k);
                let sum: f64 = img.iter().map(|&v| f64::from(v)).sum();
                let area_mm2 = sum / 1000.0 * 0.49;
                let truth = 400.0 * [1.0, 1.2][p] / tilt.to_radians().cos();
                assert!(
                    (area_mm2 / truth - 1.0).abs() < 0.0005,
                    "tilt {tilt} ratio {ratio} slice {k}: {area_mm2} mm² against {truth}"
                );
            }
        }
    }

    /// With a point spread, the voxel sum of a slice follows the area as it
    /// pulsates, whatever its radius and where it falls on the grid: over
    /// 24 areas 0.1 % apart at 3 x 3 samples, for point and box pixels
    /// alike, within 10⁻⁴ of the area and 5·10⁻⁵ RMS (boundaries drawn as a
    /// ramp one sample wide are off by up to 3·10⁻⁴, 1.6·10⁻⁴ RMS, smoothly
    /// in the radius: a pulsating lumen's lattice error).
    #[test]
    fn a_blurred_lumen_s_voxel_sum_is_its_area_at_every_radius() {
        for model in [PixelModel::Point, PixelModel::Box] {
            let spec = AnatomySpec {
                psf_sigma_mm: 0.6,
                sub_px: 3,
                sub_planes: 1,
                pixel_model: model,
                ..lumen_alone()
            };
            let errors: Vec<f64> = (0..24)
                .map(|i| {
                    let s0 = 4.0 * (1.0 + 0.001 * i as f64);
                    let a = Anatomy::new(&spec, &table(s0)).expect("anatomy");
                    let img = a.render_slice(0, a.slices() / 2);
                    let sum: f64 = img.iter().map(|&v| f64::from(v)).sum();
                    sum / 1000.0 * 0.49 / (100.0 * s0) - 1.0
                })
                .collect();
            let rms = (errors.iter().map(|e| e * e).sum::<f64>() / errors.len() as f64).sqrt();
            let worst = errors.iter().fold(0.0f64, |m, e| m.max(e.abs()));
            assert!(
                worst < 1e-4 && rms < 5e-5,
                "{model:?}: worst {worst:e}, RMS {rms:e}"
            );
        }
    }

    /// Point pixels are the blurred scene at the pixel centre: around a
    /// disc of radius R blurred by a Gaussian of sigma, the value at radius
    /// r is Phi((R − sigma²/2R − r) / sigma), to within 3 HU of a 1000 HU
    /// contrast at every pixel near the edge. Box pixels differ from it by
    /// the pixel's own blur (more than 10 HU), which this test tells apart.
    #[test]
    fn point_pixels_are_the_blurred_scene_at_the_pixel_centre() {
        // The normal distribution function by the midpoint rule.
        let phi = |x: f64| {
            let h = x / 400.0;
            let sum: f64 = (0..400)
                .map(|i| (-0.5 * ((i as f64 + 0.5) * h).powi(2)).exp())
                .sum();
            0.5 + sum * h / std::f64::consts::TAU.sqrt()
        };
        let worst = |model: PixelModel| {
            let spec = AnatomySpec {
                lumen_hu: 1000.0,
                tissue_hu: 0.0,
                wall_mm: 0.0,
                fat_mm: 0.0,
                lung_gap_mm: -1.0,
                psf_sigma_mm: 0.6,
                noise_hu: 0.0,
                sub_px: 5,
                pixel_model: model,
                ..AnatomySpec::default()
            };
            let a = Anatomy::new(&spec, &table(4.0)).expect("anatomy");
            let k = a.slices() / 2;
            let img = a.render_slice(0, k);
            let o = a.slice_position_mm(k);
            let c = a.arc.point(0.0);
            let (r_mm, sigma) = ((400.0 / std::f64::consts::PI).sqrt(), 0.6);
            let px = spec.pixel_spacing_mm;
            let mut worst: f64 = 0.0;
            for (i, &v) in img.iter().enumerate() {
                let (row, col) = (i / spec.columns as usize, i % spec.columns as usize);
                let (x, y) = (o[0] + col as f64 * px - c[0], o[1] + row as f64 * px - c[1]);
                let r = x.hypot(y);
                if (r - r_mm).abs() < 2.0 {
                    let want = 1000.0 * phi((r_mm - sigma * sigma / (2.0 * r_mm) - r) / sigma);
                    worst = worst.max((f64::from(v) - want).abs());
                }
            }
            worst
        };
        let (point, boxed) = (worst(PixelModel::Point), worst(PixelModel::Box));
        assert!(point < 3.0, "point pixels off by {point} HU");
        assert!(boxed > 10.0, "box pixels within {boxed} HU");
    }

    /// On a curved centerline the foot of a point found from the arc is the
    /// nearest centerline point: its offset is perpendicular to the tangent.
    /// The arch, lumen alone at 1000 HU on 0 HU, no blur or noise: below
    /// the start an axial slice holds the descending section S and, two arch
    /// radii in front (-y), the ascending aorta's, `ascending_scale`² S; a
    /// slice above the arch's top holds nothing.
    #[test]
    fn the_arch_joins_the_descending_aorta_to_a_wider_ascending_one() {
        let spec = AnatomySpec {
            arch_radius_mm: 30.0,
            rows: 160,
            columns: 160,
            sub_px: 3,
            ..lumen_alone()
        };
        let a = Anatomy::new(&spec, &table(4.0)).expect("anatomy");
        let p0 = a.seed_mm();
        let px = spec.pixel_spacing_mm;
        let slice_at = |z: f64| {
            (0..a.slices())
                .min_by(|&i, &j| {
                    let d = |k: usize| (a.slice_position_mm(k)[2] - z).abs();
                    d(i).total_cmp(&d(j))
                })
                .expect("slices")
        };
        for p in 0..2 {
            let k = slice_at(p0[2] - 20.0);
            let img = a.render_slice(p, k);
            let o = a.slice_position_mm(k);
            // (behind, in front of) the line halfway between the two, mm².
            let mut sums = [0.0; 2];
            for (i, v) in img.iter().enumerate() {
                let y = o[1] + (i / 160) as f64 * px;
                sums[usize::from(y < p0[1] - 30.0)] += f64::from(*v) / 1000.0 * px * px;
            }
            let s = 400.0 * [1.0, 1.2][p];
            for (sum, truth) in sums.into_iter().zip([s, 1.44 * s]) {
                assert!(
                    (sum / truth - 1.0).abs() < 0.0005,
                    "phase {p}: {sum} mm² against {truth}"
                );
            }
        }
        let top = a.render_slice(1, slice_at(p0[2] + 30.0 + 16.0));
        assert!(top.iter().all(|&v| v == 0));
    }

    #[test]
    fn the_foot_of_a_point_is_perpendicular_on_a_curved_centerline() {
        for radius in [300.0, -250.0] {
            let spec = AnatomySpec {
                curve_radius_mm: radius,
                tilt_deg: 10.0,
                plane_deg: 35.0,
                rows: 200,
                columns: 200,
                ..AnatomySpec::default()
            };
            let a = Anatomy::new(&spec, &table(4.0)).expect("anatomy");
            for (s, u, v) in [(5.0, 8.0, -3.0), (22.0, -11.0, 6.0)] {
                let (t, n) = a.arc.frame(s);
                let p = add(add(a.arc.point(s), n, u), a.arc.binormal(), v);
                let l = a.arc.local(p);
                assert!(
                    (l.s - s).abs() < 1e-9 && (l.u - u).abs() < 1e-9 && (l.v - v).abs() < 1e-9,
                    "{l:?}"
                );
                assert!(dot(t, n).abs() < 1e-12);
            }
        }
    }
}
