//! A synthetic 4D CTA phantom: a contrast-filled lumen whose cross-section
//! S(t, x) is an [`AreaTable`], around a straight (optionally tilted)
//! centerline, rendered into axial CT slices with partial volume, blur and
//! noise, and written as DICOM (one series per cardiac phase) through
//! [`writer::write_slice`]. It is the ground truth for segmentation: the
//! centerline, the seed point and every slice's lumen are known exactly.
//!
//! Geometry (patient coordinates, LPS, mm). Slices are axial (orientation
//! [1,0,0, 0,1,0], normal +z), slice 0 the lowest. The centerline starts at
//! the seed point P0 (the table's first position, the heart end, near the
//! top of the stack) and runs along d = (sin tilt, 0, -cos tilt), towards
//! the feet, in the x-z plane. The lumen is the solid of points within
//! r(x) of the centerline line, x the arc length of the point's foot on the
//! line and pi r(x)^2 = S(t, x), S interpolated linearly between the table's
//! positions and held at the end values beyond them (so the tube continues
//! through the margins above and below the segment). An axial plane cuts it
//! in an ellipse of semi-axes r/cos(tilt) (along x) and r (along y), of area
//! S / cos(tilt).
//!
//! Partial volume. A voxel's value is the fraction of its volume (pixel x
//! slice thickness = slice spacing) inside each structure. The fraction is
//! integrated along `sub_rows` lines per pixel row and `sub_planes` planes
//! per slice (midpoint rule), and *exactly* along each line: because S is
//! piecewise linear in x, r^2 is too, and the lumen's chord on a line
//! parallel to the image x axis is found with the quadratic formula on each
//! linear piece. A chord covers whole pixels in one step (a difference
//! array), so only the pixels at its two ends get fractional coverage: the
//! cost is per line, not per sub-sample, and pixels wholly inside or outside
//! cost nothing extra. The sum of the fractions over a slice is the midpoint
//! rule applied to the chord length as a function of y, whose only
//! non-smooth points are the ellipse's tangents to the lines (a square-root
//! behaviour): its error is about 0.21 * 2 * (2 a sqrt(2 / b)) * h^1.5 for
//! an ellipse of semi-axes a (x) and b (y) and line spacing h: 0.04 mm²
//! (1e-4) for a 4 cm² lumen at 20° tilt with 0.7 mm pixels and 16 lines per
//! row (0.015 mm² measured). Per voxel, an edge parallel to the lines is
//! resolved to 1 / (2 sub_rows) of a voxel, an edge across them exactly (at
//! most 0.01 of a voxel off a 64 x 64 reference, measured).
//!
//! The spine-like bone disc, the second vessel (both cylinders along z) and
//! the body outline (an ellipse with air outside, when the field of view is
//! large enough to hold a body around the structures) get the same
//! treatment. The image is then blurred in-plane (separable Gaussian,
//! normalised kernel, edges clamped), Gaussian white noise is added
//! (ChaCha8 seeded per spec seed, phase and slice, so any slice can be
//! rendered alone and always comes out the same), and values are rounded to
//! i16.

use std::path::{Path, PathBuf};

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};

use crate::engine::{AreaTable, InputError};

use super::writer::{self, PhaseTagging, StudySpec, WriteError};

/// How to render a phantom; every field has a default.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RenderSpec {
    pub rows: u32,
    pub columns: u32,
    /// In-plane, both directions, mm.
    pub pixel_spacing_mm: f64,
    /// Between slices, mm; also the slice thickness.
    pub slice_spacing_mm: f64,
    /// Angle of the centerline from the z axis, in the x-z plane, degrees
    /// (positive: the centerline moves to +x, patient left, going down).
    pub tilt_deg: f64,
    pub lumen_hu: f64,
    pub tissue_hu: f64,
    /// Outside the body outline (when there is one).
    pub air_hu: f64,
    /// Standard deviation of the white noise added after the blur, HU.
    pub noise_hu: f64,
    /// In-plane Gaussian blur (point spread function), mm; 0 for none.
    pub blur_sigma_mm: f64,
    /// Slices extend this far beyond both ends of the segment along z, mm.
    pub margin_mm: f64,
    /// Seeds the noise.
    pub seed: u64,
    /// The spine-like disc posterior (+y) of the aorta; diameter 0 for none.
    pub bone_hu: f64,
    pub bone_diameter_mm: f64,
    /// Tissue between the aorta's wall (at its widest) and the bone, mm.
    pub bone_gap_mm: f64,
    /// A second, smaller contrast vessel anterior (-y) of the aorta, along
    /// z; diameter 0 for none.
    pub vessel_hu: f64,
    pub vessel_diameter_mm: f64,
    /// From the aorta's centerline to the vessel's centre, along y, mm.
    pub vessel_distance_mm: f64,
    /// Lines per pixel row along which the partial volume is integrated.
    pub sub_rows: usize,
    /// Planes per slice along which the partial volume is integrated.
    pub sub_planes: usize,
}

impl Default for RenderSpec {
    fn default() -> Self {
        Self {
            rows: 128,
            columns: 128,
            pixel_spacing_mm: 0.7,
            slice_spacing_mm: 1.0,
            tilt_deg: 0.0,
            lumen_hu: 350.0,
            tissue_hu: 40.0,
            air_hu: -1000.0,
            noise_hu: 20.0,
            blur_sigma_mm: 0.6,
            margin_mm: 10.0,
            seed: 1,
            bone_hu: 700.0,
            bone_diameter_mm: 25.0,
            bone_gap_mm: 5.0,
            vessel_hu: 350.0,
            vessel_diameter_mm: 10.0,
            vessel_distance_mm: 30.0,
            sub_rows: 16,
            sub_planes: 4,
        }
    }
}

/// Clearance kept between the aorta and the edge of the field of view, mm.
const FOV_CLEARANCE_MM: f64 = 3.0;
/// Largest body outline, semi-axes along x and y, mm.
const BODY_SEMI_AXES_MM: [f64; 2] = [170.0, 125.0];
/// Tissue kept between the structures and the body outline, mm.
const BODY_CLEARANCE_MM: f64 = 15.0;

/// `Ok` when `ok`, else an input error naming `field`.
pub(crate) fn check(
    ok: bool,
    field: &str,
    message: impl std::fmt::Display,
) -> Result<(), InputError> {
    if ok {
        Ok(())
    } else {
        Err(InputError::new(field, message))
    }
}

/// Each value a finite positive number.
pub(crate) fn check_positive(values: &[(&str, f64)]) -> Result<(), InputError> {
    for &(field, v) in values {
        check(
            v.is_finite() && v > 0.0,
            field,
            format!("must be positive, got {v}"),
        )?;
    }
    Ok(())
}

/// Each image size (rows, columns) within `range`.
pub(crate) fn check_sizes(
    values: &[(&str, u32)],
    range: std::ops::RangeInclusive<u32>,
) -> Result<(), InputError> {
    for &(field, v) in values {
        check(
            range.contains(&v),
            field,
            format!("must be {}-{}, got {v}", range.start(), range.end()),
        )?;
    }
    Ok(())
}

/// Each value a CT number of a stored image, -1024 to 3071 HU (NaN is not).
pub(crate) fn check_hu(values: &[(&str, f64)]) -> Result<(), InputError> {
    for &(field, v) in values {
        check(
            (-1024.0..=3071.0).contains(&v),
            field,
            format!("must be a CT value in [-1024, 3071] HU, got {v}"),
        )?;
    }
    Ok(())
}

impl RenderSpec {
    pub fn validate(&self) -> Result<(), InputError> {
        check_sizes(&[("rows", self.rows), ("columns", self.columns)], 8..=4096)?;
        check_positive(&[
            ("pixel_spacing_mm", self.pixel_spacing_mm),
            ("slice_spacing_mm", self.slice_spacing_mm),
        ])?;
        check(
            self.tilt_deg.is_finite() && self.tilt_deg.abs() <= 60.0,
            "tilt_deg",
            format!("must lie in [-60, 60] degrees, got {}", self.tilt_deg),
        )?;
        check_hu(&[
            ("lumen_hu", self.lumen_hu),
            ("tissue_hu", self.tissue_hu),
            ("air_hu", self.air_hu),
            ("bone_hu", self.bone_hu),
            ("vessel_hu", self.vessel_hu),
        ])?;
        for (field, v) in [
            ("noise_hu", self.noise_hu),
            ("blur_sigma_mm", self.blur_sigma_mm),
            ("margin_mm", self.margin_mm),
            ("bone_diameter_mm", self.bone_diameter_mm),
            ("bone_gap_mm", self.bone_gap_mm),
            ("vessel_diameter_mm", self.vessel_diameter_mm),
            ("vessel_distance_mm", self.vessel_distance_mm),
        ] {
            check(
                v.is_finite() && v >= 0.0,
                field,
                format!("must be non-negative, got {v}"),
            )?;
        }
        for (field, v) in [("sub_rows", self.sub_rows), ("sub_planes", self.sub_planes)] {
            check(
                (1..=256).contains(&v),
                field,
                format!("must be 1-256, got {v}"),
            )?;
        }
        Ok(())
    }
}

/// A disc in every axial slice (a cylinder along z).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Disc {
    /// Patient x, y of the centre, mm.
    pub centre_mm: [f64; 2],
    pub radius_mm: f64,
    pub hu: f64,
}

/// The body outline: tissue inside, air outside.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Body {
    pub centre_mm: [f64; 2],
    /// Along x, along y, mm.
    pub semi_axes_mm: [f64; 2],
}

/// One linear piece of r^2(s) = alpha + beta s over s in [lo, hi] (mm, mm²).
#[derive(Debug, Clone, Copy)]
struct Piece {
    lo: f64,
    hi: f64,
    alpha: f64,
    beta: f64,
}

/// A phantom ready to render: the spec, the table, and the geometry derived
/// from both.
#[derive(Debug, Clone)]
pub struct Renderer {
    spec: RenderSpec,
    table: AreaTable,
    study: StudySpec,
    /// Seed point P0, mm.
    p0: [f64; 3],
    /// sin, cos of the tilt.
    sin: f64,
    cos: f64,
    /// Arc length of each table position from P0, mm.
    knots_mm: Vec<f64>,
    /// Lumen r^2 at each phase and knot, mm².
    r2_mm2: Vec<Vec<f64>>,
    r_max_mm: f64,
    bone: Option<Disc>,
    vessel: Option<Disc>,
    body: Option<Body>,
    /// Rows x columns: everything but the lumen, partial volume, before blur.
    background: Vec<f64>,
}

impl Renderer {
    /// Lays the phantom out: the stack covers the segment plus the margins,
    /// and the field of view is centred on the structures (on the aorta
    /// alone when they do not all fit; then the others are cut by the image
    /// edge). Fails when the aorta itself does not fit.
    pub fn new(spec: &RenderSpec, table: &AreaTable) -> Result<Self, InputError> {
        spec.validate()?;
        table.validate()?;
        let tilt = spec.tilt_deg.to_radians();
        let (sin, cos) = (tilt.sin(), tilt.cos());
        let x0 = table.positions_cm[0];
        let knots_mm: Vec<f64> = table.positions_cm.iter().map(|x| 10.0 * (x - x0)).collect();
        let r2_mm2: Vec<Vec<f64>> = table
            .areas_cm2
            .iter()
            .map(|row| {
                row.iter()
                    .map(|s| 100.0 * s / std::f64::consts::PI)
                    .collect()
            })
            .collect();
        let r_max_mm = r2_mm2
            .iter()
            .flatten()
            .fold(0.0f64, |m, &v| m.max(v))
            .sqrt();
        let length_mm = 10.0 * table.length_cm();

        // The stack, with P0 at z = 0: from below the segment's end to above P0.
        let dz = spec.slice_spacing_mm;
        let (slices, z_first) = stack(spec, length_mm * cos)?;
        let steps = (slices - 1) as f64;

        // Structures relative to the centerline at P0 (local coordinates).
        // The centre of the aorta in a plane z is at x = -z tan(tilt).
        let tan = sin / cos;
        let (za, zb) = (z_first - dz / 2.0, z_first + steps * dz + dz / 2.0);
        let (xa, xb) = (-za * tan, -zb * tan);
        let (sweep_lo, sweep_hi) = (xa.min(xb), xa.max(xb));
        let half_x = r_max_mm / cos;
        let aorta_box = [sweep_lo - half_x, sweep_hi + half_x, -r_max_mm, r_max_mm];
        let x_mid = (sweep_lo + sweep_hi) / 2.0;
        let bone_local = (spec.bone_diameter_mm > 0.0).then(|| {
            let r = spec.bone_diameter_mm / 2.0;
            Disc {
                centre_mm: [x_mid - r / 2.0, r_max_mm + spec.bone_gap_mm + r],
                radius_mm: r,
                hu: spec.bone_hu,
            }
        });
        let vessel_local = (spec.vessel_diameter_mm > 0.0).then(|| Disc {
            centre_mm: [x_mid, -spec.vessel_distance_mm],
            radius_mm: spec.vessel_diameter_mm / 2.0,
            hu: spec.vessel_hu,
        });
        if let Some(v) = vessel_local {
            check(
                spec.vessel_distance_mm >= r_max_mm + v.radius_mm + 1.0,
                "vessel_distance_mm",
                format!(
                    "the second vessel (radius {:.1} mm) would touch the aorta (radius up to {r_max_mm:.1} mm) at {} mm",
                    v.radius_mm, spec.vessel_distance_mm
                ),
            )?;
        }
        let mut all_box = aorta_box;
        for d in bone_local.iter().chain(&vessel_local) {
            all_box[0] = all_box[0].min(d.centre_mm[0] - d.radius_mm);
            all_box[1] = all_box[1].max(d.centre_mm[0] + d.radius_mm);
            all_box[2] = all_box[2].min(d.centre_mm[1] - d.radius_mm);
            all_box[3] = all_box[3].max(d.centre_mm[1] + d.radius_mm);
        }
        let px = spec.pixel_spacing_mm;
        let (width, height) = (f64::from(spec.columns) * px, f64::from(spec.rows) * px);
        let fits = |b: &[f64; 4]| {
            b[1] - b[0] <= width - 2.0 * FOV_CLEARANCE_MM
                && b[3] - b[2] <= height - 2.0 * FOV_CLEARANCE_MM
        };
        check(
            fits(&aorta_box),
            "columns",
            format!(
                "the aorta spans {:.1} x {:.1} mm over the stack but the field of view is {width:.1} x {height:.1} mm: \
                 use more rows or columns, a larger pixel spacing, a smaller tilt or a shorter segment",
                aorta_box[1] - aorta_box[0],
                aorta_box[3] - aorta_box[2]
            ),
        )?;
        let b = if fits(&all_box) { all_box } else { aorta_box };
        // The field of view is centred on patient (0, 0); local -> patient adds `shift`.
        let shift = [-(b[0] + b[1]) / 2.0, -(b[2] + b[3]) / 2.0];
        let place = |d: Disc| Disc {
            centre_mm: [d.centre_mm[0] + shift[0], d.centre_mm[1] + shift[1]],
            ..d
        };
        let (bone, vessel) = (bone_local.map(place), vessel_local.map(place));
        let body = body_around(all_box, shift, [width, height]);

        let mut r = Self {
            spec: spec.clone(),
            table: table.clone(),
            study: study_spec(spec, table, z_first, slices),
            p0: [shift[0], shift[1], 0.0],
            sin,
            cos,
            knots_mm,
            r2_mm2,
            r_max_mm,
            bone,
            vessel,
            body,
            background: Vec::new(),
        };
        r.background = r.background();
        Ok(r)
    }

    pub fn spec(&self) -> &RenderSpec {
        &self.spec
    }

    pub fn table(&self) -> &AreaTable {
        &self.table
    }

    /// The DICOM study written: geometry, phases (100 x the table's), heart rate.
    pub fn study(&self) -> &StudySpec {
        &self.study
    }

    pub fn phases(&self) -> usize {
        self.table.phases.len()
    }

    pub fn slices(&self) -> usize {
        self.study.slices
    }

    /// Position of the first pixel (centre) of a slice, mm.
    pub fn slice_position_mm(&self, slice: usize) -> [f64; 3] {
        self.study.slice_position_mm(slice)
    }

    /// z of a slice's centre plane, mm.
    pub fn slice_z_mm(&self, slice: usize) -> f64 {
        self.slice_position_mm(slice)[2]
    }

    /// Patient coordinates (mm) of a pixel centre.
    pub fn pixel_mm(&self, slice: usize, row: usize, column: usize) -> [f64; 3] {
        let o = self.study.origin_mm;
        let px = self.spec.pixel_spacing_mm;
        [
            o[0] + column as f64 * px,
            o[1] + row as f64 * px,
            self.slice_z_mm(slice),
        ]
    }

    /// The seed point P0: the centerline at the table's first position (the
    /// heart end of the segment), inside the lumen, mm.
    pub fn seed_mm(&self) -> [f64; 3] {
        self.p0
    }

    /// Unit vector along the centerline, from the heart end.
    pub fn direction(&self) -> [f64; 3] {
        [self.sin, 0.0, -self.cos]
    }

    /// The centerline point at table position `x_cm`, mm (beyond the
    /// segment the line continues).
    pub fn centerline_mm(&self, x_cm: f64) -> [f64; 3] {
        let s = 10.0 * (x_cm - self.table.positions_cm[0]);
        let d = self.direction();
        [
            self.p0[0] + s * d[0],
            self.p0[1] + s * d[1],
            self.p0[2] + s * d[2],
        ]
    }

    /// Table position (cm) where the centerline crosses the plane z.
    pub fn centerline_x_cm(&self, z_mm: f64) -> f64 {
        self.table.positions_cm[0] + (self.p0[2] - z_mm) / self.cos / 10.0
    }

    /// The lumen's cross-section perpendicular to the centerline at table
    /// position `x_cm`, cm²: the table interpolated linearly, held beyond
    /// its ends.
    pub fn area_cm2(&self, phase: usize, x_cm: f64) -> f64 {
        let s = 10.0 * (x_cm - self.table.positions_cm[0]);
        let p = self.piece(&self.r2_mm2[phase], s);
        (p.alpha + p.beta * s) * std::f64::consts::PI / 100.0
    }

    /// The lumen's section by the axial plane z at the centerline,
    /// S / cos(tilt), mm² (exact for S linear along the centerline over the
    /// section, up to S'² tan² / (4 pi cos), S' in mm²/mm).
    pub fn axial_area_mm2(&self, phase: usize, z_mm: f64) -> f64 {
        100.0 * self.area_cm2(phase, self.centerline_x_cm(z_mm)) / self.cos
    }

    /// Largest lumen radius over the table, mm.
    pub fn max_radius_mm(&self) -> f64 {
        self.r_max_mm
    }

    pub fn bone(&self) -> Option<Disc> {
        self.bone
    }

    pub fn vessel(&self) -> Option<Disc> {
        self.vessel
    }

    /// The body outline, when the field of view holds one; otherwise the
    /// whole image is tissue.
    pub fn body(&self) -> Option<Body> {
        self.body
    }

    /// The linear piece of r^2 that holds arc length s.
    fn piece(&self, r2: &[f64], s: f64) -> Piece {
        let k = self.knots_mm.partition_point(|&v| v < s);
        self.piece_at(r2, k)
    }

    /// Piece k: (-inf, s_0] for k = 0, [s_{k-1}, s_k] for 0 < k < n,
    /// [s_{n-1}, inf) for k = n.
    fn piece_at(&self, r2: &[f64], k: usize) -> Piece {
        let s = &self.knots_mm;
        let n = s.len();
        if k == 0 {
            Piece {
                lo: f64::NEG_INFINITY,
                hi: s[0],
                alpha: r2[0],
                beta: 0.0,
            }
        } else if k >= n {
            Piece {
                lo: s[n - 1],
                hi: f64::INFINITY,
                alpha: r2[n - 1],
                beta: 0.0,
            }
        } else {
            let beta = (r2[k] - r2[k - 1]) / (s[k] - s[k - 1]);
            Piece {
                lo: s[k - 1],
                hi: s[k],
                alpha: r2[k - 1] - beta * s[k - 1],
                beta,
            }
        }
    }

    /// Calls `emit(x0, x1)` (patient x, mm) for the lumen's chord on the line
    /// at patient y, z parallel to the x axis (disjoint intervals).
    fn lumen_chord(&self, r2: &[f64], y: f64, z: f64, mut emit: impl FnMut(f64, f64)) {
        let (yp, zp) = (y - self.p0[1], z - self.p0[2]);
        let (st, ct) = (self.sin, self.cos);
        if st.abs() < 1e-12 {
            let s = -zp * ct;
            let p = self.piece(r2, s);
            let h2 = p.alpha + p.beta * s - yp * yp;
            if h2 > 0.0 {
                let h = h2.sqrt();
                emit(self.p0[0] - h, self.p0[0] + h);
            }
            return;
        }
        // With u = x - x(P0): rho^2 = ct² u² + 2 st ct zp u + yp² + zp² st²,
        // s = u st - zp ct, inside where rho^2 <= alpha + beta s.
        let roots = |alpha: f64, beta: f64| {
            let a = ct * ct;
            let b = 2.0 * st * ct * zp - beta * st;
            let c = yp * yp + zp * zp * st * st - alpha + beta * zp * ct;
            let disc = b * b - 4.0 * a * c;
            if disc <= 0.0 {
                return None;
            }
            let q = -0.5 * (b + b.signum() * disc.sqrt());
            let (u1, u2) = if q == 0.0 {
                let h = (-c / a).sqrt();
                (-h, h)
            } else {
                (q / a, c / q)
            };
            Some((u1.min(u2), u1.max(u2)))
        };
        let r2max = self.r_max_mm * self.r_max_mm;
        let Some((ua, ub)) = roots(r2max, 0.0) else {
            return;
        };
        let s_of = |u: f64| u * st - zp * ct;
        let u_of = |s: f64| (s + zp * ct) / st;
        let (sa, sb) = (s_of(ua).min(s_of(ub)), s_of(ua).max(s_of(ub)));
        let k0 = self.knots_mm.partition_point(|&v| v < sa);
        let k1 = self.knots_mm.partition_point(|&v| v < sb);
        for k in k0..=k1 {
            let p = self.piece_at(r2, k);
            let Some((u1, u2)) = roots(p.alpha, p.beta) else {
                continue;
            };
            let (pa, pb) = (u_of(p.lo), u_of(p.hi));
            let (lo, hi) = (pa.min(pb).max(u1), pa.max(pb).min(u2));
            if hi > lo {
                emit(self.p0[0] + lo, self.p0[0] + hi);
            }
        }
    }

    /// Column coordinate of patient x: pixel c covers [c, c + 1).
    fn column_coord(&self, x: f64) -> f64 {
        (x - self.study.origin_mm[0]) / self.spec.pixel_spacing_mm + 0.5
    }

    /// Patient y of sub-line `i` of row `row`.
    fn sub_row_y(&self, row: usize, i: usize) -> f64 {
        let n = self.spec.sub_rows as f64;
        self.study.origin_mm[1]
            + self.spec.pixel_spacing_mm * (row as f64 + (i as f64 + 0.5) / n - 0.5)
    }

    /// Rows x columns: air, tissue, bone and vessel with partial volume.
    fn background(&self) -> Vec<f64> {
        let (rows, cols) = (self.spec.rows as usize, self.spec.columns as usize);
        let sp = &self.spec;
        let w = 1.0 / sp.sub_rows as f64;
        let mut out = vec![0.0; rows * cols];
        let mut cov = Coverage::new(cols);
        for row in 0..rows {
            let line = &mut out[row * cols..(row + 1) * cols];
            let base = match self.body {
                Some(b) => {
                    cov.clear();
                    for i in 0..sp.sub_rows {
                        let y = self.sub_row_y(row, i) - b.centre_mm[1];
                        let t = 1.0 - (y / b.semi_axes_mm[1]).powi(2);
                        if t > 0.0 {
                            let h = b.semi_axes_mm[0] * t.sqrt();
                            cov.add(
                                self.column_coord(b.centre_mm[0] - h),
                                self.column_coord(b.centre_mm[0] + h),
                                w,
                            );
                        }
                    }
                    cov.finish_into(line, sp.tissue_hu - sp.air_hu);
                    sp.air_hu
                }
                None => sp.tissue_hu,
            };
            for d in self.bone.iter().chain(&self.vessel) {
                cov.clear();
                for i in 0..sp.sub_rows {
                    let y = self.sub_row_y(row, i) - d.centre_mm[1];
                    let h2 = d.radius_mm * d.radius_mm - y * y;
                    if h2 > 0.0 {
                        let h = h2.sqrt();
                        cov.add(
                            self.column_coord(d.centre_mm[0] - h),
                            self.column_coord(d.centre_mm[0] + h),
                            w,
                        );
                    }
                }
                cov.finish_into(line, d.hu - sp.tissue_hu);
            }
            for v in line.iter_mut() {
                *v += base;
            }
        }
        out
    }

    /// Rows x columns: the fraction of each voxel of a slice inside the lumen.
    pub fn lumen_fraction(&self, phase: usize, slice: usize) -> Vec<f64> {
        let mut out = vec![0.0; self.spec.rows as usize * self.spec.columns as usize];
        self.add_lumen(phase, slice, 1.0, &mut out);
        out
    }

    /// Adds `scale` x the lumen fraction of every voxel of a slice to `out`.
    fn add_lumen(&self, phase: usize, slice: usize, scale: f64, out: &mut [f64]) {
        let sp = &self.spec;
        let cols = sp.columns as usize;
        let r2 = &self.r2_mm2[phase];
        let z_centre = self.slice_z_mm(slice);
        let w = 1.0 / (sp.sub_rows * sp.sub_planes) as f64;
        let mut cov = Coverage::new(cols);
        for row in 0..sp.rows as usize {
            let y_row = self.study.origin_mm[1] + row as f64 * sp.pixel_spacing_mm;
            if (y_row - self.p0[1]).abs() > self.r_max_mm + sp.pixel_spacing_mm {
                continue;
            }
            cov.clear();
            for j in 0..sp.sub_planes {
                let z = z_centre
                    + sp.slice_spacing_mm * ((j as f64 + 0.5) / sp.sub_planes as f64 - 0.5);
                for i in 0..sp.sub_rows {
                    self.lumen_chord(r2, self.sub_row_y(row, i), z, |a, b| {
                        cov.add(self.column_coord(a), self.column_coord(b), w);
                    });
                }
            }
            cov.finish_into(&mut out[row * cols..(row + 1) * cols], scale);
        }
    }

    /// One slice in HU before rounding: partial volume, blur, noise.
    pub fn render_slice_hu(&self, phase: usize, slice: usize) -> Vec<f64> {
        let sp = &self.spec;
        let mut hu = self.background.clone();
        self.add_lumen(phase, slice, sp.lumen_hu - sp.tissue_hu, &mut hu);
        if sp.blur_sigma_mm > 0.0 {
            blur(
                &mut hu,
                sp.rows as usize,
                sp.columns as usize,
                sp.blur_sigma_mm / sp.pixel_spacing_mm,
            );
        }
        if sp.noise_hu > 0.0 {
            let mut rng = ChaCha8Rng::seed_from_u64(sp.seed);
            rng.set_stream(((phase as u64) << 32) | slice as u64);
            if let Ok(normal) = Normal::new(0.0, sp.noise_hu) {
                for v in hu.iter_mut() {
                    *v += normal.sample(&mut rng);
                }
            }
        }
        hu
    }

    /// One slice, rows x columns, HU as written.
    pub fn render_slice(&self, phase: usize, slice: usize) -> Vec<i16> {
        self.render_slice_hu(phase, slice)
            .iter()
            .map(|&v| v.round().clamp(f64::from(i16::MIN), f64::from(i16::MAX)) as i16)
            .collect()
    }

    /// One phase, slices x rows x columns.
    pub fn render_phase(&self, phase: usize) -> Vec<i16> {
        (0..self.slices())
            .flat_map(|s| self.render_slice(phase, s))
            .collect()
    }

    /// Writes every phase into `dir` (`p{phase}_s{slice}.dcm`), one slice
    /// in memory at a time.
    pub fn write_study(&self, dir: &Path) -> Result<Vec<PathBuf>, WriteError> {
        writer::write_study(&self.study, dir, |p, s| self.render_slice(p, s))
    }
}

/// The slices of the stack, P0 at z = 0, from `below_mm` below it (the
/// segment's end) and a margin beyond either end: how many, and the first's z.
fn stack(spec: &RenderSpec, below_mm: f64) -> Result<(usize, f64), InputError> {
    let dz = spec.slice_spacing_mm;
    let (z_lo, z_hi) = (-below_mm - spec.margin_mm, spec.margin_mm);
    let steps = ((z_hi - z_lo) / dz - 1e-9).ceil().max(0.0);
    check(
        steps < 10_000.0,
        "slice_spacing_mm",
        format!("{} slices are too many", steps + 1.0),
    )?;
    let slices = steps as usize + 1;
    let z_first = z_lo - (steps * dz - (z_hi - z_lo)) / 2.0;
    Ok((slices, z_first))
}

/// The body ellipse, when every corner of the structures' box (`all_box`,
/// local, moved by `shift`) lies inside it with clearance.
fn body_around(all_box: [f64; 4], shift: [f64; 2], [width, height]: [f64; 2]) -> Option<Body> {
    let semi = [
        BODY_SEMI_AXES_MM[0].min(0.47 * width),
        BODY_SEMI_AXES_MM[1].min(0.42 * height),
    ];
    let inside_body = |x: f64, y: f64| (x / semi[0]).powi(2) + (y / semi[1]).powi(2) <= 1.0;
    let c = BODY_CLEARANCE_MM;
    let (bx0, bx1) = (all_box[0] + shift[0] - c, all_box[1] + shift[0] + c);
    let (by0, by1) = (all_box[2] + shift[1] - c, all_box[3] + shift[1] + c);
    [(bx0, by0), (bx0, by1), (bx1, by0), (bx1, by1)]
        .iter()
        .all(|&(x, y)| inside_body(x, y))
        .then_some(Body {
            centre_mm: [0.0, 0.0],
            semi_axes_mm: semi,
        })
}

/// The synthetic study the rendering is written as: its seed from the
/// spec and the table, so that the same inputs give the same UIDs.
fn study_spec(spec: &RenderSpec, table: &AreaTable, z_first: f64, slices: usize) -> StudySpec {
    let px = spec.pixel_spacing_mm;
    let dz = spec.slice_spacing_mm;
    let (width, height) = (f64::from(spec.columns) * px, f64::from(spec.rows) * px);
    let mut hasher = Sha256::new();
    hasher.update(serde_json::to_vec(spec).unwrap_or_default());
    hasher.update(serde_json::to_vec(table).unwrap_or_default());
    let digest = hasher.finalize();
    StudySpec {
        seed: format!("ctaflow-render/{}", hex::encode(&digest[..12])),
        rows: spec.rows,
        columns: spec.columns,
        pixel_spacing_mm: [px, px],
        orientation: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0],
        origin_mm: [(px - width) / 2.0, (px - height) / 2.0, z_first],
        slice_spacing_mm: dz,
        slices,
        phases_percent: table.phases.iter().map(|p| 100.0 * p).collect(),
        heart_rate_bpm: table.heart_rate_bpm,
        tagging: PhaseTagging::NominalPercentage,
        signed: true,
        implicit_vr: false,
        temporal_window_ms: table
            .temporal_window_s
            .filter(|&w| w > 0.0)
            .map(|w| 1e3 * w),
    }
}

/// Renders one phase: slices x rows x columns HU, and the study it belongs to.
pub fn render_phase(
    spec: &RenderSpec,
    table: &AreaTable,
    phase: usize,
) -> Result<(Vec<i16>, StudySpec), InputError> {
    let r = Renderer::new(spec, table)?;
    if phase >= r.phases() {
        return Err(InputError::new(
            "phase",
            format!("the table has {} phases, got phase {phase}", r.phases()),
        ));
    }
    Ok((r.render_phase(phase), r.study))
}

/// Renders and writes the whole study into `dir`, one series per phase.
pub fn write_study(
    spec: &RenderSpec,
    table: &AreaTable,
    dir: &Path,
) -> Result<Vec<PathBuf>, WriteError> {
    Renderer::new(spec, table)
        .map_err(|e| WriteError::Invalid(e.to_string()))?
        .write_study(dir)
}

/// Fractional coverage of one image row by intervals: whole pixels through
/// a difference array, the two end pixels directly.
struct Coverage {
    partial: Vec<f64>,
    diff: Vec<f64>,
}

impl Coverage {
    fn new(n: usize) -> Self {
        Self {
            partial: vec![0.0; n],
            diff: vec![0.0; n + 1],
        }
    }

    fn clear(&mut self) {
        self.partial.fill(0.0);
        self.diff.fill(0.0);
    }

    /// Adds weight `w` x the length of [a, b] (column coordinates) in each pixel.
    fn add(&mut self, a: f64, b: f64, w: f64) {
        let n = self.partial.len() as f64;
        let (a, b) = (a.clamp(0.0, n), b.clamp(0.0, n));
        if b <= a {
            return;
        }
        let (ca, cb) = (a.floor() as usize, b.floor() as usize);
        if ca == cb {
            self.partial[ca] += (b - a) * w;
            return;
        }
        self.partial[ca] += (ca as f64 + 1.0 - a) * w;
        self.diff[ca + 1] += w;
        self.diff[cb] -= w;
        if cb < self.partial.len() {
            self.partial[cb] += (b - cb as f64) * w;
        }
    }

    /// Adds `scale` x the coverage of each pixel to `out`.
    fn finish_into(&self, out: &mut [f64], scale: f64) {
        let mut run = 0.0;
        for ((o, p), d) in out.iter_mut().zip(&self.partial).zip(&self.diff) {
            run += d;
            let c = p + run;
            if c != 0.0 {
                *o += scale * c;
            }
        }
    }
}

/// Separable Gaussian blur of a rows x columns image, sigma in pixels;
/// the kernel is normalised and the image edges are clamped.
pub(crate) fn blur(img: &mut [f64], rows: usize, cols: usize, sigma_px: f64) {
    let radius = (4.0 * sigma_px).ceil() as usize;
    if radius == 0 {
        return;
    }
    let mut k: Vec<f64> = (0..=2 * radius)
        .map(|i| {
            let d = i as f64 - radius as f64;
            (-0.5 * d * d / (sigma_px * sigma_px)).exp()
        })
        .collect();
    let total: f64 = k.iter().sum();
    k.iter_mut().for_each(|v| *v /= total);
    let r = radius as isize;
    let mut tmp = vec![0.0; img.len()];
    for y in 0..rows {
        let line = &img[y * cols..(y + 1) * cols];
        for x in 0..cols {
            let mut acc = 0.0;
            for (i, kv) in k.iter().enumerate() {
                let xi = (x as isize + i as isize - r).clamp(0, cols as isize - 1) as usize;
                acc += kv * line[xi];
            }
            tmp[y * cols + x] = acc;
        }
    }
    for y in 0..rows {
        let out = &mut img[y * cols..(y + 1) * cols];
        out.fill(0.0);
        for (i, kv) in k.iter().enumerate() {
            let yi = (y as isize + i as isize - r).clamp(0, rows as isize - 1) as usize;
            let src = &tmp[yi * cols..(yi + 1) * cols];
            for (o, s) in out.iter_mut().zip(src) {
                *o += kv * s;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn table(area: impl Fn(usize, f64) -> f64, phases: usize, length_cm: f64) -> AreaTable {
        let n = (length_cm / 0.1).round() as usize;
        let positions_cm: Vec<f64> = (0..=n).map(|j| j as f64 * 0.1).collect();
        AreaTable {
            heart_rate_bpm: 60.0,
            phases: (0..phases).map(|i| i as f64 / phases as f64).collect(),
            areas_cm2: (0..phases)
                .map(|i| positions_cm.iter().map(|&x| area(i, x)).collect())
                .collect(),
            positions_cm,
            temporal_window_s: None,
            error_correlation_mm: None,
            area_error_sd_cm2: None,
        }
    }

    fn quiet(tilt_deg: f64) -> RenderSpec {
        RenderSpec {
            rows: 96,
            columns: 96,
            tilt_deg,
            noise_hu: 0.0,
            blur_sigma_mm: 0.0,
            ..Default::default()
        }
    }

    /// Brute-force inside test of the solid: distance to the centerline
    /// against r at the foot of the perpendicular.
    fn inside(r: &Renderer, phase: usize, q: [f64; 3]) -> bool {
        let d = r.direction();
        let w = [q[0] - r.p0[0], q[1] - r.p0[1], q[2] - r.p0[2]];
        let s = w[0] * d[0] + w[1] * d[1] + w[2] * d[2];
        let rho2 = w[0] * w[0] + w[1] * w[1] + w[2] * w[2] - s * s;
        let x_cm = r.table.positions_cm[0] + s / 10.0;
        rho2 <= 100.0 * r.area_cm2(phase, x_cm) / std::f64::consts::PI
    }

    #[test]
    fn coverage_splits_intervals_exactly() {
        let mut c = Coverage::new(5);
        c.add(0.25, 3.5, 1.0);
        c.add(4.5, 9.0, 2.0);
        c.add(-3.0, 0.1, 1.0);
        let mut out = vec![0.0; 5];
        c.finish_into(&mut out, 1.0);
        let want = [0.85, 1.0, 1.0, 0.5, 1.0];
        for (a, b) in out.iter().zip(want) {
            assert!((a - b).abs() < 1e-12, "{out:?}");
        }
    }

    #[test]
    fn chords_agree_with_the_solid_point_by_point() {
        // A steep taper and a bulge so that lines cross several pieces.
        let t = table(
            |i, x| 2.0 + 1.5 * x + 0.5 * (7.0 * x + i as f64).sin(),
            3,
            3.0,
        );
        for tilt in [0.0, 25.0, -40.0] {
            let spec = RenderSpec {
                columns: 192,
                ..quiet(tilt)
            };
            let r = Renderer::new(&spec, &t).unwrap();
            let c = r.centerline_mm(1.2);
            for (k, (dy, dz)) in [(0.0, 0.0), (5.0, 1.3), (-9.0, -2.0), (11.5, 0.4)]
                .into_iter()
                .enumerate()
            {
                let (y, z) = (c[1] + dy, c[2] + dz);
                let phase = k % 3;
                let mut chords = Vec::new();
                r.lumen_chord(&r.r2_mm2[phase], y, z, |a, b| chords.push((a, b)));
                for m in 0..4000 {
                    let x = c[0] - 40.0 + 0.02 * m as f64 + 0.0037;
                    let want = inside(&r, phase, [x, y, z]);
                    let got = chords.iter().any(|&(a, b)| a <= x && x <= b);
                    assert_eq!(got, want, "tilt {tilt} x {x} y {y} z {z} {chords:?}");
                }
            }
        }
    }

    /// Per-voxel fractions against a fine reference (64 x 64 sub-lines), and
    /// the slice total against the exact ellipse, at constant S.
    #[test]
    fn partial_volume_error_is_small_per_voxel_and_per_slice() {
        let t = table(|_, _| 4.0, 1, 2.0);
        for tilt in [0.0, 20.0] {
            let r = Renderer::new(&quiet(tilt), &t).unwrap();
            let fine = Renderer::new(
                &RenderSpec {
                    sub_rows: 64,
                    sub_planes: 64,
                    ..quiet(tilt)
                },
                &t,
            )
            .unwrap();
            let slice = r.slices() / 2;
            let (a, b) = (r.lumen_fraction(0, slice), fine.lumen_fraction(0, slice));
            let worst = a
                .iter()
                .zip(&b)
                .map(|(x, y)| (x - y).abs())
                .fold(0.0, f64::max);
            assert!(worst <= 1.0 / 32.0 + 1e-3, "tilt {tilt}: {worst}");
            let px2 = 0.49;
            let total: f64 = a.iter().sum::<f64>() * px2;
            let exact = 400.0 / tilt.to_radians().cos();
            let err = (total - exact).abs();
            // 0.21 * 2 * 2a sqrt(2 / b) h^1.5 with a = r / cos, b = r.
            let rad = (400.0 / std::f64::consts::PI).sqrt();
            let h: f64 = 0.7 / 16.0;
            let bound =
                0.21 * 4.0 * rad / tilt.to_radians().cos() * (2.0 / rad).sqrt() * h.powf(1.5);
            eprintln!(
                "tilt {tilt}: worst voxel {worst:.4}, total {total:.4} vs {exact:.4} mm², bound {bound:.4}"
            );
            assert!(
                err < bound,
                "tilt {tilt}: {total} vs {exact}, bound {bound}"
            );
        }
    }

    #[test]
    fn blur_keeps_the_total_and_flat_regions() {
        let (rows, cols) = (40, 30);
        let mut img = vec![5.0; rows * cols];
        img[20 * cols + 15] += 100.0;
        blur(&mut img, rows, cols, 1.3);
        let total: f64 = img.iter().sum();
        assert!((total - (5.0 * (rows * cols) as f64 + 100.0)).abs() < 1e-9);
        assert!((img[0] - 5.0).abs() < 1e-12);
        assert!(img[20 * cols + 15] > img[20 * cols + 16]);
        assert!((img[20 * cols + 14] - img[20 * cols + 16]).abs() < 1e-12);
    }

    #[test]
    fn a_large_field_of_view_gets_a_body_and_a_small_one_does_not() {
        let t = table(|_, _| 4.0, 1, 2.0);
        let small = Renderer::new(&quiet(0.0), &t).unwrap();
        assert!(small.body().is_none());
        let big = Renderer::new(
            &RenderSpec {
                rows: 512,
                columns: 512,
                ..quiet(0.0)
            },
            &t,
        )
        .unwrap();
        assert!(big.body().is_some());
        let img = big.render_slice(0, 0);
        assert_eq!(img[0], -1000);
        // 98 mm anterior of the centre: inside the body, clear of the structures.
        assert_eq!(img[116 * 512 + 256], 40);
        let err = Renderer::new(
            &RenderSpec {
                tilt_deg: 60.0,
                ..quiet(0.0)
            },
            &table(|_, _| 4.0, 1, 10.0),
        )
        .unwrap_err();
        assert_eq!(err.field, "columns");
    }
}
