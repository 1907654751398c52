//! The balloon snake (Kass-Witkin-Terzopoulos active contour with Cohen's
//! inflation force) on one slice, solved implicitly: with internal matrix A
//! (elasticity alpha, rigidity beta), each step solves
//! (I + tau A) x_new = x + tau F(x); the matrix depends only on the
//! parameters, so its inverse is computed once per parameter set.
//!
//! After convergence each point is moved along its normal to the sub-pixel
//! maximum of the edge strength, with the lobe of a nearby edge (the aortic
//! wall's outer edge, 2 mm out) separated from the lumen's first, and the
//! known inward shift of a blurred curved edge's gradient maximum
//! (sigma² / 2r) is put back, so the area is not biased by the snake's own
//! forces or the wall.

use nalgebra::DMatrix;

use super::filter::{Plane, gaussian, gradient};

#[derive(Debug, Clone, Copy)]
pub struct SnakeParams {
    pub points: usize,
    /// Elasticity (first-derivative penalty).
    pub alpha: f64,
    /// Rigidity (second-derivative penalty).
    pub beta: f64,
    /// Time step.
    pub tau: f64,
    /// Inflation force, pixels per unit time, along the outward normal.
    pub balloon: f64,
    /// Weight of the image force (gradient of the normalised edge energy).
    pub edge_weight: f64,
    /// Smoothing of the image before the edge energy, pixels.
    pub smooth_px: f64,
    pub max_iterations: usize,
    /// Converged when the points move across the contour less than this in
    /// a step (RMS), pixels.
    pub tolerance_px: f64,
}

impl Default for SnakeParams {
    fn default() -> Self {
        Self {
            points: 96,
            alpha: 0.05,
            beta: 0.02,
            tau: 0.5,
            balloon: 0.4,
            edge_weight: 2.0,
            smooth_px: 1.0,
            max_iterations: 600,
            tolerance_px: 0.02,
        }
    }
}

/// The edge information of one image region.
pub struct EdgeMap {
    /// The smoothed image, for the pressure force.
    smooth: Plane,
    /// Lumen and surroundings levels: the pressure pushes out where the
    /// image is brighter than their midpoint and in where it is darker.
    levels: Option<(f64, f64)>,
    /// Gradient of the normalised edge energy P = |grad I_s|² / max.
    py: Plane,
    px: Plane,
    pub image: Plane,
}

impl EdgeMap {
    /// `levels`: (lumen, surroundings) intensity when known. The edge energy
    /// is then scaled by the lumen edge's own expected strength, so a
    /// brighter neighbour (bone) does not make the lumen's edge look weak;
    /// otherwise by the region's strongest edge.
    pub fn new(image: Plane, smooth_px: f64, levels: Option<(f64, f64)>) -> Self {
        let s = gaussian(&image, smooth_px);
        Self::from_smoothed(image, s, smooth_px, levels)
    }

    /// As [`EdgeMap::new`], with the image already smoothed by `smooth_px`.
    pub fn from_smoothed(
        image: Plane,
        s: Plane,
        smooth_px: f64,
        levels: Option<(f64, f64)>,
    ) -> Self {
        let (gy, gx) = gradient(&s);
        let mut p = Plane::new(image.rows, image.cols);
        let mut max = 0f32;
        for (i, v) in p.data.iter_mut().enumerate() {
            *v = gy.data[i] * gy.data[i] + gx.data[i] * gx.data[i];
            max = max.max(*v);
        }
        let scale = match levels {
            // Peak gradient of a step of height C blurred by sigma: C / (sqrt(2 pi) sigma).
            Some((inside, outside)) => {
                let sigma = (smooth_px * smooth_px + 1.0).sqrt();
                ((inside - outside) / (2.5066 * sigma)).powi(2) as f32
            }
            None => max,
        };
        if scale > 0.0 {
            p.data.iter_mut().for_each(|v| *v = (*v / scale).min(1.5));
        }
        let (py, px) = gradient(&p);
        Self {
            smooth: s,
            levels,
            py,
            px,
            image,
        }
    }

    /// The outward pressure at a point, in [-1, 1].
    fn pressure(&self, y: f64, x: f64) -> f64 {
        match self.levels {
            Some((inside, outside)) => {
                let mid = 0.5 * (inside + outside);
                ((self.smooth.sample(y, x) - mid) / (0.25 * (inside - outside))).clamp(-1.0, 1.0)
            }
            None => 1.0,
        }
    }
}

#[derive(Debug, Clone)]
pub struct Contour {
    /// (row, column) in the region's pixel coordinates, counter-clockwise
    /// in (column, row).
    pub points: Vec<[f64; 2]>,
    pub iterations: usize,
    pub converged: bool,
    /// Blur of the edge estimated from its profile, pixels.
    pub edge_sigma_px: f64,
    /// How much larger the area read on single edge profiles is than the
    /// area given (on profiles averaged along the contour): noise moving
    /// the edge towards the wall.
    pub noise_bias: f64,
}

impl Contour {
    /// Area in pixels² (shoelace).
    pub fn area_px(&self) -> f64 {
        polygon_area(&self.points).abs()
    }

    pub fn centroid(&self) -> [f64; 2] {
        centroid(&self.points)
    }

    /// 4 pi A / perimeter²: 1 for a circle.
    pub fn circularity(&self) -> f64 {
        circularity(&self.points)
    }
}

pub struct Snake {
    params: SnakeParams,
    inverse: DMatrix<f64>,
}

impl Snake {
    pub fn new(params: SnakeParams) -> Self {
        let n = params.points;
        let (a, b, t) = (params.alpha, params.beta, params.tau);
        // Pentadiagonal circulant: -alpha x'' + beta x''''.
        let mut m = DMatrix::<f64>::identity(n, n);
        for i in 0..n {
            let at = |k: i64| ((i as i64 + k).rem_euclid(n as i64)) as usize;
            m[(i, at(0))] += t * (2.0 * a + 6.0 * b);
            m[(i, at(1))] += t * (-a - 4.0 * b);
            m[(i, at(-1))] += t * (-a - 4.0 * b);
            m[(i, at(2))] += t * b;
            m[(i, at(-2))] += t * b;
        }
        let inverse = m.try_inverse().unwrap_or_else(|| DMatrix::identity(n, n));
        Self { params, inverse }
    }

    pub fn params(&self) -> &SnakeParams {
        &self.params
    }

    /// A circle of `radius` pixels around (row, column), as a start.
    pub fn circle(&self, center: [f64; 2], radius: f64) -> Vec<[f64; 2]> {
        let n = self.params.points;
        (0..n)
            .map(|i| {
                let th = 2.0 * std::f64::consts::PI * i as f64 / n as f64;
                [center[0] - radius * th.sin(), center[1] + radius * th.cos()]
            })
            .collect()
    }

    /// Evolves `init` to the edge, then refines to sub-pixel edge positions.
    pub fn run(&self, edges: &EdgeMap, init: &[[f64; 2]]) -> Contour {
        let p = &self.params;
        let mut pts = resample(init, p.points);
        let (rows, cols) = (edges.image.rows as f64, edges.image.cols as f64);
        let mut converged = false;
        let mut iterations = 0;
        for it in 0..p.max_iterations {
            iterations = it + 1;
            let normals = outward_normals(&pts);
            let n = pts.len();
            let mut ry = vec![0.0; n];
            let mut rx = vec![0.0; n];
            for i in 0..n {
                let [y, x] = pts[i];
                let mut ey = p.edge_weight * edges.py.sample(y, x);
                let mut ex = p.edge_weight * edges.px.sample(y, x);
                // A sharp edge's force would overshoot it: at most half a
                // pixel per step, so the explicit image term stays stable.
                let e = (ey * ey + ex * ex).sqrt() * p.tau;
                if e > 0.5 {
                    ey *= 0.5 / e;
                    ex *= 0.5 / e;
                }
                let push = p.balloon * edges.pressure(y, x);
                let fy = ey + push * normals[i][0];
                let fx = ex + push * normals[i][1];
                ry[i] = y + p.tau * fy;
                rx[i] = x + p.tau * fx;
            }
            let ny = &self.inverse * nalgebra::DVector::from_vec(ry);
            let nx = &self.inverse * nalgebra::DVector::from_vec(rx);
            let mut moved = 0f64;
            for i in 0..n {
                let q = [ny[i].clamp(1.0, rows - 2.0), nx[i].clamp(1.0, cols - 2.0)];
                // Only motion across the contour counts: points also slide
                // along it, which resampling undoes.
                let dn = (q[0] - pts[i][0]) * normals[i][0] + (q[1] - pts[i][1]) * normals[i][1];
                moved += dn * dn;
                pts[i] = q;
            }
            let moved = (moved / n as f64).sqrt();
            if it % 5 == 4 {
                pts = resample(&pts, p.points);
            } else if moved < p.tolerance_px {
                converged = true;
                break;
            }
        }
        let refined = refine(edges, &pts);
        Contour {
            points: refined.points,
            iterations,
            converged,
            edge_sigma_px: refined.sigma,
            noise_bias: refined.noise_bias,
        }
    }
}

/// Moves every point along its normal to the lumen's edge: the maximum of
/// the (negative, lumen bright) directional derivative within +-4 px,
/// averaged with its neighbours' along the contour, with the lobes of
/// nearby edges taken out first (see [`separate_edge`]) and a point that
/// found another edge put back with its neighbours ([`reject_jumps`]);
/// then adds back the curvature shift sigma² / (2 r).
///
/// The same is done on the single profiles, and how much larger that area
/// is (`noise_bias`) says how far noise moves the edge towards the wall: it
/// tracks the averaged reading's own bias (see [`Refined`]).
fn refine(edges: &EdgeMap, pts: &[[f64; 2]]) -> Refined {
    let normals = outward_normals(pts);
    let profiles: Vec<Vec<f64>> = pts
        .iter()
        .zip(&normals)
        .map(|(p, n)| {
            (0..=PROFILE_STEPS)
                .map(|k| {
                    let d = -PROFILE_REACH + k as f64 * PROFILE_STEP;
                    let (y, x) = (p[0] + d * n[0], p[1] + d * n[1]);
                    let [gy, gx] = edges.image.gaussian_gradient_at(y, x, FINE_SIGMA_PX);
                    -(gy * n[0] + gx * n[1])
                })
                .collect()
        })
        .collect();
    let averaged = along_the_contour(&profiles, PROFILE_AVERAGE_REACH);
    let (points, blur) = edge_points(&averaged, pts, &normals, None);
    // With the blur found on the averaged profiles: the single ones need
    // one separation of their lobes instead of two, and no blur estimate.
    let (single, _) = edge_points(&profiles, pts, &normals, Some(blur));
    let area = polygon_area(&points).abs();
    let noise_bias = if area > 0.0 {
        polygon_area(&single).abs() / area - 1.0
    } else {
        0.0
    };
    Refined {
        points,
        sigma: blur.edge,
        noise_bias,
    }
}

/// A refined contour.
struct Refined {
    points: Vec<[f64; 2]>,
    /// The edge's blur, px.
    sigma: f64,
    /// The area read on single profiles over the area read on averaged
    /// ones, less 1. Noise puts the peak of a profile on the wall's side
    /// more often than on the other, the more so the more noise; on lumen
    /// 250 HU at 20, 25 and 30 HU noise (the last correlated over 0.4 mm)
    /// this reads +0.22, +0.50 and +1.03 % where the averaged areas are
    /// +0.27, +0.57 and +2.48 % too large, and within 0.1 % of zero at the
    /// noise of a routine CTA.
    noise_bias: f64,
}

/// The edge points (and the edge's blur, px) that `profiles`, taken along
/// `normals` at `pts`, place.
fn edge_points(
    profiles: &[Vec<f64>],
    pts: &[[f64; 2]],
    normals: &[[f64; 2]],
    blur: Option<Blur>,
) -> (Vec<[f64; 2]>, Blur) {
    let c = centroid(pts);
    let peaks: Vec<Option<usize>> = profiles.iter().map(|p| peak_index(p)).collect();
    // The lobe's curvature gives the blur to separate the lobes with; the
    // separated main lobe's second moment gives the blur of the curvature
    // shift (the curvature alone reads a bilinear interpolant's peak as too
    // sharp).
    let separate = |sigma: f64| -> (Vec<Option<Separated>>, f64) {
        let separated: Vec<Option<Separated>> = profiles
            .iter()
            .zip(&peaks)
            .map(|(p, k)| k.map(|k| separate_edge(p, k, sigma / PROFILE_STEP)))
            .collect();
        let mut moments: Vec<f64> = separated.iter().flatten().filter_map(|e| e.1).collect();
        moments.sort_by(f64::total_cmp);
        let sigma = moments.get(moments.len() / 2).copied().unwrap_or(0.0);
        (separated, sigma)
    };
    let (separated, blur) = match blur {
        Some(b) => (separate(b.lobes).0, b),
        None => {
            let mut sigmas: Vec<f64> = profiles
                .iter()
                .zip(&peaks)
                .filter_map(|(p, k)| k.and_then(|k| lobe_sigma(p, k, PROFILE_STEP)))
                .collect();
            sigmas.sort_by(f64::total_cmp);
            let sigma = sigmas.get(sigmas.len() / 2).copied().unwrap_or(0.0);
            // Twice: the second time with the lobes as wide as the first
            // found them.
            let (_, lobes) = separate(sigma);
            let (separated, edge) = separate(lobes);
            (separated, Blur { lobes, edge })
        }
    };
    let sigma = blur.edge;
    let mut shifts: Vec<f64> = separated.iter().map(|e| e.map_or(0.0, |e| e.0)).collect();
    reject_jumps(&mut shifts);
    // Neighbouring edge points see the same edge: a light circular average
    // of the shifts removes pixel-grid jitter (and keeps the area).
    let m = shifts.len();
    for _ in 0..2 {
        shifts = (0..m)
            .map(|i| 0.25 * shifts[(i + m - 1) % m] + 0.5 * shifts[i] + 0.25 * shifts[(i + 1) % m])
            .collect();
    }
    let mut out: Vec<[f64; 2]> = pts
        .iter()
        .zip(normals)
        .zip(&shifts)
        .map(|((p, n), d)| [p[0] + d * n[0], p[1] + d * n[1]])
        .collect();
    if sigma > 0.0 {
        for q in &mut out {
            let r = dist(*q, c).max(1.0);
            let shift = sigma * sigma / (2.0 * r);
            q[0] += shift * (q[0] - c[0]) / r;
            q[1] += shift * (q[1] - c[1]) / r;
        }
    }
    (out, blur)
}

/// The blurs of one contour's edge, px: the lobes' (to separate them with)
/// and the separated edge's (for the curvature shift).
#[derive(Debug, Clone, Copy)]
struct Blur {
    lobes: f64,
    edge: f64,
}

/// Neighbours on each side a profile is averaged with: 96 points on a
/// 15 px lumen are 1 px apart, so 7 profiles span 6 px of an edge that
/// bends little over that. The peak of a noisy profile is found on the wall's
/// side of the lumen's edge more often than on the other (the wall's lobe
/// is there); averaging lowers the noise and so that bias (on lumen 250 HU
/// with 25 HU noise, +1.34 % of the area with single profiles, +0.68 %).
const PROFILE_AVERAGE_REACH: usize = 3;

/// Each profile averaged with its `reach` neighbours on each side
/// (triangular weights).
fn along_the_contour(profiles: &[Vec<f64>], reach: usize) -> Vec<Vec<f64>> {
    let m = profiles.len();
    if reach == 0 || m < 2 * reach + 1 {
        return profiles.to_vec();
    }
    (0..m)
        .map(|i| {
            let mut acc = vec![0.0; profiles[i].len()];
            let mut w_sum = 0.0;
            for d in 0..=2 * reach {
                let w = (reach + 1 - d.abs_diff(reach)) as f64;
                let p = &profiles[(i + m + d - reach) % m];
                acc.iter_mut().zip(p).for_each(|(a, v)| *a += w * v);
                w_sum += w;
            }
            acc.iter_mut().for_each(|a| *a /= w_sum);
            acc
        })
        .collect()
}

/// Neighbours on each side whose median a shift is held to.
const JUMP_REACH: usize = 4;
/// A shift this far (px) from its neighbours' median found another edge.
const JUMP_PX: f64 = 1.0;

/// Puts each edge point whose shift departs from the median of its
/// neighbours' by more than JUMP_PX at that median, and returns how many
/// were. The lumen's edge moves smoothly from point to point; a lone point
/// far from its neighbours took another edge's lobe for the lumen's: at low
/// contrast to noise the wall's outer edge (2 mm out) or a noise peak, where
/// a branch leaves the branch's far wall. Those are mostly outwards, so
/// averaging them in would bias the area up.
fn reject_jumps(shifts: &mut [f64]) -> usize {
    let m = shifts.len();
    if m < 2 * JUMP_REACH + 1 {
        return 0;
    }
    let medians: Vec<f64> = (0..m)
        .map(|i| {
            let mut near: Vec<f64> = (1..=JUMP_REACH)
                .flat_map(|d| [shifts[(i + d) % m], shifts[(i + m - d) % m]])
                .collect();
            near.sort_by(f64::total_cmp);
            0.5 * (near[JUMP_REACH - 1] + near[JUMP_REACH])
        })
        .collect();
    let mut jumps = 0;
    for (v, med) in shifts.iter_mut().zip(medians) {
        if (*v - med).abs() > JUMP_PX {
            *v = med;
            jumps += 1;
        }
    }
    jumps
}

/// An edge's offset along its profile (px) and its main lobe's blur (px).
type Separated = (f64, Option<f64>);

/// Smoothing of the image for the final edge search, pixels.
const FINE_SIGMA_PX: f64 = 0.7;
const PROFILE_REACH: f64 = 4.0;
const PROFILE_STEP: f64 = 0.25;
const PROFILE_STEPS: usize = 32;

/// The sample of a profile's largest positive value, inside the profile.
fn peak_index(prof: &[f64]) -> Option<usize> {
    let (k, &best) = prof.iter().enumerate().max_by(|a, b| a.1.total_cmp(b.1))?;
    (best > 0.0 && k > 0 && k + 1 < prof.len()).then_some(k)
}

/// Sub-sample position of the maximum near `k` (parabola through three samples).
fn sub_sample_peak(prof: &[f64], k: usize) -> f64 {
    let (a, b, c) = (prof[k - 1], prof[k], prof[k + 1]);
    let denom = a - 2.0 * b + c;
    let off = if denom < 0.0 {
        0.5 * (a - c) / denom
    } else {
        0.0
    };
    k as f64 + off.clamp(-0.5, 0.5)
}

/// The lumen edge's offset (px) along a derivative profile whose largest
/// lobe is at sample `k`, every lobe of blur `sigma` (samples).
///
/// The aortic wall is thin (about 2 mm): its outer edge to the fat, a
/// plaque or a neighbour puts a second lobe a few pixels away, and the tail
/// of that lobe moves the maximum towards it (by 0.1 mm, 2 % of the area,
/// for a 2 mm wall at 0.9 mm blur). So the profile is split in two
/// Gaussian lobes of the measured blur: the main lobe is taken out, the
/// largest lobe left at least 1.5 sigma away is found and taken out of the
/// original profile, and the main lobe's peak is found again; three rounds.
fn separate_edge(prof: &[f64], k: usize, sigma: f64) -> Separated {
    let at = |x: f64| -PROFILE_REACH + x * PROFILE_STEP;
    let mut e1 = sub_sample_peak(prof, k);
    if sigma.is_nan() || sigma <= 0.5 {
        return (at(smoothed_peak(prof, e1)), lobe_moment(prof, e1));
    }
    let lobe = |centre: f64, height: f64, j: usize| {
        let d = (j as f64 - centre) / sigma;
        height * (-0.5 * d * d).exp()
    };
    let height_at = |p: &[f64], x: f64| {
        let j = (x.round() as usize).min(p.len() - 1);
        p[j]
    };
    let mut a1 = height_at(prof, e1);
    let n = prof.len();
    let mut rest = vec![0.0; n];
    let mut main = prof.to_vec();
    for _ in 0..3 {
        for j in 0..n {
            rest[j] = prof[j] - lobe(e1, a1, j);
        }
        // A lobe of another edge is on one side; a misfit of the main
        // lobe's width leaves the same shoulder on both, which the mirror
        // image takes out.
        let excess = |j: usize| {
            let mirror = 2.0 * e1 - j as f64;
            let m = if mirror >= 0.0 && mirror <= (n - 1) as f64 {
                rest[mirror.round() as usize]
            } else {
                0.0
            };
            rest[j] - m.max(0.0)
        };
        let second = (0..n)
            .filter(|&j| (j as f64 - e1).abs() >= 1.5 * sigma)
            .max_by(|&a, &b| excess(a).total_cmp(&excess(b)));
        let Some(j2) = second.filter(|&j| excess(j) > 0.1 * a1) else {
            break;
        };
        let e2 = if j2 > 0 && j2 + 1 < n {
            sub_sample_peak(&rest, j2)
        } else {
            j2 as f64
        };
        let a2 = height_at(&rest, e2);
        main = (0..n).map(|j| prof[j] - lobe(e2, a2, j)).collect();
        let lo = (e1 - sigma).floor().max(1.0) as usize;
        let hi = ((e1 + sigma).ceil() as usize).min(n - 2);
        let Some(k1) = (lo..=hi).max_by(|&a, &b| main[a].total_cmp(&main[b])) else {
            break;
        };
        e1 = sub_sample_peak(&main, k1);
        a1 = height_at(&main, e1);
    }
    (at(smoothed_peak(&main, e1)), lobe_moment(&main, e1))
}

/// Smoothing of a lobe along its profile before its peak is placed, px.
const PEAK_SMOOTHING_PX: f64 = 1.0;

/// The peak near `e` (samples) of the profile smoothed along itself by
/// PEAK_SMOOTHING_PX. An image sampled at its pixels holds a little of the
/// edge's content beyond the sampling limit, which folds back as a ripple
/// of one pixel's period on the derivative profile; that moves a peak by up
/// to 0.1 px, by a different amount at every point and as the lumen moves
/// over the grid. Smoothing along the profile removes the ripple and keeps
/// a symmetric lobe's centre (and the curved edge's shift sigma² / 2r: a
/// Gaussian smoothing of G_s(u) (1 - u / 2r) peaks at the same place).
fn smoothed_peak(prof: &[f64], e: f64) -> f64 {
    let s = PEAK_SMOOTHING_PX / PROFILE_STEP;
    let kernel = peak_kernel();
    let reach = (kernel.len() / 2) as i64;
    let n = prof.len() as i64;
    // Only around the peak: the samples searched and their neighbours.
    let lo = (e - s).floor().max(1.0) as usize;
    let hi = ((e + s).ceil() as usize).min(prof.len() - 2);
    let mut smooth = vec![0.0; prof.len()];
    for (j, v) in smooth.iter_mut().enumerate().take(hi + 2).skip(lo - 1) {
        let (mut acc, mut w_sum) = (0.0, 0.0);
        for (d, w) in (-reach..=reach).zip(kernel) {
            let i = j as i64 + d;
            if (0..n).contains(&i) {
                acc += w * prof[i as usize];
                w_sum += w;
            }
        }
        *v = acc / w_sum;
    }
    (lo..=hi)
        .max_by(|&a, &b| smooth[a].total_cmp(&smooth[b]))
        .map_or(e, |k| sub_sample_peak(&smooth, k))
}

/// The Gaussian of PEAK_SMOOTHING_PX over +-3 sigma, in profile samples.
fn peak_kernel() -> &'static [f64] {
    static KERNEL: std::sync::OnceLock<Vec<f64>> = std::sync::OnceLock::new();
    KERNEL.get_or_init(|| {
        let s = PEAK_SMOOTHING_PX / PROFILE_STEP;
        let reach = (3.0 * s).ceil() as i64;
        (-reach..=reach)
            .map(|d| (-0.5 * (d * d) as f64 / (s * s)).exp())
            .collect()
    })
}

/// Edge width (px): the second moment of the derivative profile's positive
/// part about its peak at `centre` (samples), the variance of the edge's
/// blur whatever its shape.
fn lobe_moment(prof: &[f64], centre: f64) -> Option<f64> {
    let (mut m0, mut m2) = (0.0, 0.0);
    for (j, &g) in prof.iter().enumerate() {
        let d = (j as f64 - centre) * PROFILE_STEP;
        if g > 0.0 {
            m0 += g;
            m2 += g * d * d;
        }
    }
    (m0 > 0.0).then(|| (m2 / m0).sqrt())
}

/// The blur of the edge whose derivative peaks at sample `k`, from the
/// peak's own curvature: for a Gaussian lobe ln g is a parabola of second
/// derivative -1 / sigma², taken over +-2 samples. Only the main lobe
/// counts, so the wall's outer edge or a neighbour a few pixels away (whose
/// lobes a second moment over the whole profile would add) does not widen
/// it.
fn lobe_sigma(prof: &[f64], k: usize, step: f64) -> Option<f64> {
    const H: usize = 2;
    if k < H || k + H >= prof.len() {
        return None;
    }
    let (a, b, c) = (prof[k - H], prof[k], prof[k + H]);
    if a <= 0.0 || c <= 0.0 {
        return None;
    }
    let curvature = a.ln() - 2.0 * b.ln() + c.ln();
    let h = H as f64 * step;
    (curvature < 0.0).then(|| (-h * h / curvature).sqrt())
}

fn dist(a: [f64; 2], b: [f64; 2]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)).sqrt()
}

/// Signed area in (column, row) coordinates: positive counter-clockwise
/// on screen (rows grow downwards).
pub fn polygon_area(pts: &[[f64; 2]]) -> f64 {
    let n = pts.len();
    let mut s = 0.0;
    for i in 0..n {
        let (a, b) = (pts[i], pts[(i + 1) % n]);
        s += a[1] * b[0] - b[1] * a[0];
    }
    -0.5 * s
}

/// 4 pi A / perimeter² of a closed polygon: 1 for a circle.
pub fn circularity(pts: &[[f64; 2]]) -> f64 {
    let n = pts.len();
    let perimeter: f64 = (0..n).map(|i| dist(pts[i], pts[(i + 1) % n])).sum();
    4.0 * std::f64::consts::PI * polygon_area(pts).abs() / (perimeter * perimeter)
}

pub fn centroid(pts: &[[f64; 2]]) -> [f64; 2] {
    let n = pts.len();
    let (mut cy, mut cx, mut a2) = (0.0, 0.0, 0.0);
    for i in 0..n {
        let (p, q) = (pts[i], pts[(i + 1) % n]);
        let cross = p[1] * q[0] - q[1] * p[0];
        a2 += cross;
        cx += (p[1] + q[1]) * cross;
        cy += (p[0] + q[0]) * cross;
    }
    if a2.abs() < 1e-12 {
        let m = pts
            .iter()
            .fold([0.0, 0.0], |s, p| [s[0] + p[0], s[1] + p[1]]);
        return [m[0] / n as f64, m[1] / n as f64];
    }
    [cy / (3.0 * a2), cx / (3.0 * a2)]
}

/// Unit normals pointing away from the enclosed region.
fn outward_normals(pts: &[[f64; 2]]) -> Vec<[f64; 2]> {
    let n = pts.len();
    let orient = if polygon_area(pts) >= 0.0 { 1.0 } else { -1.0 };
    (0..n)
        .map(|i| {
            let (a, b) = (pts[(i + n - 1) % n], pts[(i + 1) % n]);
            let (ty, tx) = (b[0] - a[0], b[1] - a[1]);
            let len = (ty * ty + tx * tx).sqrt().max(1e-12);
            // Rotate the tangent: for a counter-clockwise curve (screen) the
            // outward normal of tangent (ty, tx) is (-tx, ty)·orient... in (row, col).
            [orient * tx / len, -orient * ty / len]
        })
        .collect()
}

/// `n` points evenly spaced by arc length along the closed polygon.
pub fn resample(pts: &[[f64; 2]], n: usize) -> Vec<[f64; 2]> {
    let m = pts.len();
    let mut cum = vec![0.0; m + 1];
    for i in 0..m {
        cum[i + 1] = cum[i] + dist(pts[i], pts[(i + 1) % m]);
    }
    let total = cum[m];
    if total <= 0.0 {
        return vec![pts[0]; n];
    }
    let mut out = Vec::with_capacity(n);
    let mut j = 0;
    for k in 0..n {
        let s = total * k as f64 / n as f64;
        while j + 1 < m && cum[j + 1] < s {
            j += 1;
        }
        let seg = (cum[j + 1] - cum[j]).max(1e-12);
        let f = (s - cum[j]) / seg;
        let (a, b) = (pts[j], pts[(j + 1) % m]);
        out.push([a[0] + f * (b[0] - a[0]), a[1] + f * (b[1] - a[1])]);
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A plane whose every pixel is the mean of `value(d)` over `sub` x `sub`
    /// sub-samples, `d` their distance from `c` (px).
    fn radial(size: usize, c: [f64; 2], sub: usize, value: impl Fn(f64) -> f64) -> Plane {
        let mut p = Plane::new(size, size);
        let at = |i: usize, k: usize| i as f64 - 0.5 + (k as f64 + 0.5) / sub as f64;
        for y in 0..size {
            for x in 0..size {
                let mut sum = 0.0;
                for sy in 0..sub {
                    for sx in 0..sub {
                        let (yy, xx) = (at(y, sy), at(x, sx));
                        sum += value(((yy - c[0]).powi(2) + (xx - c[1]).powi(2)).sqrt());
                    }
                }
                p.data[y * size + x] = (sum / (sub * sub) as f64) as f32;
            }
        }
        p
    }

    /// A disc of radius `r` px with partial-volume edges (16x16 sub-samples,
    /// each the share of its cell inside), blurred by `blur` px.
    fn disc(size: usize, center: [f64; 2], r: f64, blur: f64) -> Plane {
        let p = radial(size, center, 16, |d| {
            40.0 + 310.0 * (0.5 + 16.0 * (r - d)).clamp(0.0, 1.0)
        });
        gaussian(&p, blur)
    }

    /// A lumen of `r` px at 250 HU in a wall 2.86 px thick (2 mm at
    /// 0.7 mm) at 45 HU, fat at -100 HU outside (8x8 sub-samples), blurred
    /// by `blur` px, with white noise of `noise` HU drawn from `seed`.
    fn walled_lumen(size: usize, c: [f64; 2], r: f64, blur: f64, noise: f64, seed: u64) -> Plane {
        use rand::SeedableRng;
        use rand_distr::{Distribution, Normal};
        let wall = 2.86;
        let p = radial(size, c, 8, |d| {
            if d < r {
                250.0
            } else if d < r + wall {
                45.0
            } else {
                -100.0
            }
        });
        let mut p = gaussian(&p, blur);
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        let normal = Normal::new(0.0, noise).expect("a noise level");
        p.data
            .iter_mut()
            .for_each(|v| *v += normal.sample(&mut rng) as f32);
        p
    }

    /// At low contrast to noise (lumen 250 HU over a 45 HU wall, 12 HU
    /// noise on the slice's own pixels) the peak of a single profile falls
    /// on the wall's side more often than on the other: with neither the
    /// averaging along the contour nor the jump rejection the area is
    /// +2.9 % off on average over these twelve draws (+1.1 to +4.5 %);
    /// with them +0.5 % (-0.3 to +1.3 %), and the noise is seen.
    #[test]
    fn a_low_contrast_lumen_in_noise_keeps_its_area() {
        let snake = Snake::new(SnakeParams::default());
        let (r, c) = (17.0, [48.3, 47.6]);
        let truth = std::f64::consts::PI * r * r;
        let (errors, noise_bias): (Vec<f64>, Vec<f64>) = (0..12)
            .map(|seed| {
                let img = walled_lumen(96, c, r, 1.1, 12.0, seed);
                let edges = EdgeMap::new(img, 1.0, Some((250.0, 45.0)));
                let out = snake.run(&edges, &snake.circle(c, 6.0));
                (out.area_px() / truth - 1.0, out.noise_bias)
            })
            .unzip();
        // The single profiles' reading says the noise moved the edge (by
        // +0.57 % here, against +0.48 % the averaged areas are off, +0.34 %
        // of it there without noise: the wall's lobe is 2.2 blur widths
        // out); without noise it says nothing.
        let flagged = noise_bias.iter().sum::<f64>() / noise_bias.len() as f64;
        assert!(
            flagged > 0.003,
            "noise bias {flagged:.4} ({noise_bias:.4?})"
        );
        let clean = walled_lumen(96, c, r, 1.1, 1e-9, 0);
        let out = snake.run(
            &EdgeMap::new(clean, 1.0, Some((250.0, 45.0))),
            &snake.circle(c, 6.0),
        );
        assert!(
            out.noise_bias.abs() < 0.001,
            "noise-free: {}",
            out.noise_bias
        );
        let clean_error = out.area_px() / truth - 1.0;
        assert!(
            clean_error.abs() < 0.005,
            "noise-free area error {clean_error:.4}"
        );
        let mean = errors.iter().sum::<f64>() / errors.len() as f64;
        let worst = errors.iter().fold(0f64, |a, e| a.max(e.abs()));
        assert!(
            mean.abs() < 0.008,
            "mean area error {mean:.4} ({errors:.4?})"
        );
        assert!(worst < 0.02, "worst area error {worst:.4} ({errors:.4?})");
    }

    #[test]
    fn a_blurred_disc_is_found_with_its_true_area() {
        let snake = Snake::new(SnakeParams::default());
        for (r, blur) in [(16.0, 0.9), (10.0, 1.2), (22.0, 0.6)] {
            let c = [40.3, 41.7];
            let img = disc(84, c, r, blur);
            let edges = EdgeMap::new(img, 1.0, Some((350.0, 40.0)));
            let out = snake.run(&edges, &snake.circle([c[0] + 2.0, c[1] - 1.0], 4.0));
            let truth = std::f64::consts::PI * r * r;
            let err = out.area_px() / truth - 1.0;
            assert!(out.converged, "r {r}: {} iterations", out.iterations);
            assert!(err.abs() < 0.003, "r {r} blur {blur}: area error {err:.5}");
            let cen = out.centroid();
            assert!(dist(cen, c) < 0.05, "centroid {cen:?}");
            assert!(
                out.circularity() > 0.97,
                "circularity {}",
                out.circularity()
            );
        }
    }

    /// Shifts that follow a smooth edge are kept as they are; a point that
    /// took the wall's outer edge (2.9 px out) or a noise peak (inwards)
    /// is put back on its neighbours' median, and counted.
    #[test]
    fn a_point_on_another_edge_is_put_back_on_its_neighbours() {
        let m = 96;
        let smooth: Vec<f64> = (0..m)
            .map(|i| 0.6 * (2.0 * std::f64::consts::PI * i as f64 / m as f64 * 2.0).sin())
            .collect();
        let mut kept = smooth.clone();
        assert_eq!(reject_jumps(&mut kept), 0);
        assert_eq!(kept, smooth);
        let mut jumped = smooth.clone();
        let wrong = [(5, 2.9), (6, 2.9), (40, 2.9), (70, -1.8)];
        for (i, d) in wrong {
            jumped[i] += d;
        }
        assert_eq!(reject_jumps(&mut jumped), wrong.len());
        for (i, (got, want)) in jumped.iter().zip(&smooth).enumerate() {
            assert!((got - want).abs() < 0.1, "point {i}: {got} against {want}");
        }
    }

    #[test]
    fn resampling_keeps_a_polygon_and_orientation_gives_outward_normals() {
        let snake = Snake::new(SnakeParams::default());
        let c = snake.circle([10.0, 10.0], 5.0);
        assert!(polygon_area(&c) > 0.0);
        let n = outward_normals(&c);
        for (p, q) in c.iter().zip(&n) {
            let out = [p[0] - 10.0, p[1] - 10.0];
            assert!(out[0] * q[0] + out[1] * q[1] > 0.99 * 5.0);
        }
        let r = resample(&c, 40);
        assert_eq!(r.len(), 40);
        assert!((polygon_area(&r) / polygon_area(&c) - 1.0).abs() < 0.01);
    }

    /// The area of a disc does not depend on where it sits on the pixel
    /// grid or on a fraction of a pixel more or less radius: 16 sub-pixel
    /// centres x 6 radii (14 to 14.25 px, a pulsation's range), the spread
    /// of the area error under 0.03 % of the area. A peak found on a
    /// bilinearly interpolated gradient spreads 0.22 %, on the exact
    /// gradient without smoothing along the profile 0.06 %; the pulsatile
    /// area, a few per cent of the area, would carry that as a gain error
    /// that changes from slice to slice as the lumen crosses the grid.
    #[test]
    fn the_area_does_not_lock_to_the_pixel_grid() {
        let snake = Snake::new(SnakeParams::default());
        let r0 = 14.0;
        for blur in [0.8, 1.1] {
            let mut errors = Vec::new();
            for (oy, ox) in (0..4).flat_map(|i| (0..4).map(move |j| (i, j))) {
                let c = [40.03 + oy as f64 * 0.25, 41.11 + ox as f64 * 0.25];
                for kr in 0..6 {
                    let r = r0 + kr as f64 * 0.05;
                    let edges = EdgeMap::new(disc(84, c, r, blur), 1.0, Some((350.0, 40.0)));
                    let out = snake.run(&edges, &snake.circle([c[0] + 1.0, c[1] - 1.0], 6.0));
                    errors.push(out.area_px() / (std::f64::consts::PI * r * r) - 1.0);
                }
            }
            let n = errors.len() as f64;
            let mean = errors.iter().sum::<f64>() / n;
            let sd = (errors.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / n).sqrt();
            assert!(mean.abs() < 0.002, "blur {blur}: mean error {mean:.5}");
            assert!(sd < 0.0003, "blur {blur}: the area error spreads {sd:.5}");
        }
    }
}
