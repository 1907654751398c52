//! The CTA phantom renderer against its ground truth: the lumen's partial
//! volume in every slice against the analytic section S / cos(tilt), the
//! noise level, and the DICOM study read back through the imaging path.

use std::collections::HashMap;
use std::f64::consts::PI;
use std::path::PathBuf;
use std::process::Command;
use std::sync::OnceLock;

use ctaflow::engine::AreaTable;
use ctaflow::imaging::{StudyLayout, Volume4D, read_instance};
use ctaflow::phantom::render::{self, RenderSpec, Renderer};
use ctaflow::phantom::tube::PhantomSpec;

/// 10 phases of a 2 cm segment at 1 mm: the forward solver's tube.
fn table() -> &'static AreaTable {
    static TABLE: OnceLock<AreaTable> = OnceLock::new();
    TABLE.get_or_init(|| {
        PhantomSpec {
            phases: 10,
            segment_length_cm: 2.0,
            ..Default::default()
        }
        .build()
        .expect("phantom")
        .table
    })
}

/// 128 rows x 96 columns: the spine and the second vessel fit along y.
fn spec(tilt_deg: f64, noise_hu: f64) -> RenderSpec {
    RenderSpec {
        rows: 128,
        columns: 96,
        tilt_deg,
        noise_hu,
        seed: 7,
        ..Default::default()
    }
}

/// The table's S at arc position x (cm), interpolated linearly and held
/// beyond the ends, cm² (written here independently of the renderer).
fn s_cm2(t: &AreaTable, phase: usize, x: f64) -> f64 {
    let (xs, a) = (&t.positions_cm, &t.areas_cm2[phase]);
    if x <= xs[0] {
        return a[0];
    }
    let n = xs.len();
    if x >= xs[n - 1] {
        return a[n - 1];
    }
    let k = xs.partition_point(|&v| v <= x);
    let f = (x - xs[k - 1]) / (xs[k] - xs[k - 1]);
    a[k - 1] + f * (a[k] - a[k - 1])
}

/// An upper bound on sigma * E[(Z - u)+], Z standard normal: the mass a
/// blurred straight edge leaks beyond u sigma, per unit edge length
/// (E[(Z - u)+] = phi(u) - u (1 - Phi(u)) <= phi(u) / u², u > 0).
fn tail_mass(sigma: f64, u: f64) -> f64 {
    assert!(u > 0.0);
    sigma * (-0.5 * u * u).exp() / (2.0 * PI).sqrt() / (u * u)
}

struct SliceCheck {
    worst_mm2: f64,
    worst_relative: f64,
    worst_over_tolerance: f64,
    tolerance_relative: f64,
    worst_centre_mm: f64,
}

/// In every slice of every phase, noise-free and blurred: the lumen's
/// partial-volume integral over a window around the centerline equals
/// S(x(z)) / cos(tilt) within a tolerance made of
/// - the midpoint rule across the lines per row: 0.84 a sqrt(2 / b) h^1.5
///   (two tangent points of the ellipse, |zeta(-1/2, .)| <= 0.21);
/// - the blur's leak across the window edge, out of the lumen and in from
///   the bone;
/// - the tube's departure from a linear S over the section:
///   (2 dev + S'² tan² / (4 pi)) / cos, dev the largest distance of S from
///   its chord over the arc lengths the slab's section covers (exact for a
///   linear S, whose axial sections are ellipses of area
///   (S + S'² tan² / (4 pi)) / cos);
/// - with `rounded`, i16 rounding: 0.5 HU at every window pixel that is
///   neither pure tissue nor pure lumen.
fn check_slices(tilt_deg: f64, rounded: bool) -> SliceCheck {
    let t = table();
    let sp = spec(tilt_deg, 0.0);
    let r = Renderer::new(&sp, t).expect("renderer");
    let (rows, cols) = (sp.rows as usize, sp.columns as usize);
    let (cos, tan) = (
        tilt_deg.to_radians().cos(),
        tilt_deg.to_radians().tan().abs(),
    );
    let px = sp.pixel_spacing_mm;
    let contrast = sp.lumen_hu - sp.tissue_hu;
    let r_max = r.max_radius_mm();
    let margin = 2.5;
    let p0 = r.seed_mm();
    let bone = r.bone().expect("bone");
    let mut out = SliceCheck {
        worst_mm2: 0.0,
        worst_relative: 0.0,
        worst_over_tolerance: 0.0,
        tolerance_relative: f64::INFINITY,
        worst_centre_mm: 0.0,
    };
    // The bone's edge must stay clear of the window.
    let bone_gap = bone.centre_mm[1] - bone.radius_mm - (p0[1] + r_max + margin);
    assert!(bone_gap >= 2.0, "bone {bone_gap} mm from the window");
    for phase in 0..t.phases.len() {
        for slice in 0..r.slices() {
            let z = r.slice_z_mm(slice);
            let x_cm = t.positions_cm[0] + (p0[2] - z) / cos / 10.0;
            let c = r.centerline_mm(x_cm);
            assert!((c[2] - z).abs() < 1e-9);
            let hu: Vec<f64> = if rounded {
                r.render_slice(phase, slice)
                    .iter()
                    .map(|&v| f64::from(v))
                    .collect()
            } else {
                r.render_slice_hu(phase, slice)
            };
            let (half_x, half_y) = (r_max / cos + margin, r_max + margin);
            let (mut sum, mut sx, mut sy, mut mixed) = (0.0, 0.0, 0.0, 0usize);
            for row in 0..rows {
                for col in 0..cols {
                    let q = r.pixel_mm(slice, row, col);
                    if (q[0] - c[0]).abs() > half_x || (q[1] - c[1]).abs() > half_y {
                        continue;
                    }
                    let v = hu[row * cols + col];
                    let f = (v - sp.tissue_hu) / contrast;
                    sum += f;
                    sx += f * q[0];
                    sy += f * q[1];
                    if v != sp.tissue_hu && v != sp.lumen_hu {
                        mixed += 1;
                    }
                }
            }
            let area = sum * px * px;
            let (cx, cy) = (sx / sum, sy / sum);
            let want = 100.0 * s_cm2(t, phase, x_cm) / cos;

            // Arc lengths (cm) the slab's section covers, and S's distance from its chord there.
            let w = (r_max * tan + sp.slice_spacing_mm / (2.0 * cos) + 0.1) / 10.0;
            let (xa, xb) = (x_cm - w, x_cm + w);
            let (sa, sb) = (s_cm2(t, phase, xa), s_cm2(t, phase, xb));
            let chord = |x: f64| sa + (sb - sa) * (x - xa) / (xb - xa);
            let dev = t
                .positions_cm
                .iter()
                .filter(|&&x| x > xa && x < xb)
                .map(|&x| (s_cm2(t, phase, x) - chord(x)).abs())
                .fold(0.0, f64::max)
                * 100.0;
            let slope = 100.0 * (sb - sa) / (10.0 * (xb - xa));
            let shape = (2.0 * dev + slope * slope * tan * tan / (4.0 * PI)) / cos;
            let rad = (want * cos / PI).sqrt();
            let h = px / sp.sub_rows as f64;
            let quadrature = 0.84 * (rad / cos) * (2.0 / rad).sqrt() * h.powf(1.5);
            // Pixels with lumen in them lie within px of the widest lumen, pixels
            // outside the window beyond its margin: the blur bridges margin - px.
            // Likewise bone_gap - px to the bone (a disc within a strip 2 r wide).
            let sigma = sp.blur_sigma_mm;
            let perimeter = 2.0 * PI * r_max / cos;
            let leak = perimeter * tail_mass(sigma, (margin - px) / sigma)
                + 2.0 * bone.radius_mm * (sp.bone_hu - sp.tissue_hu) / contrast
                    * tail_mass(sigma, (bone_gap - px) / sigma);
            let rounding = if rounded {
                0.5 * mixed as f64 / contrast * px * px
            } else {
                0.0
            };
            let tol = quadrature + leak + shape + rounding;
            let err = (area - want).abs();
            assert!(
                err <= tol,
                "tilt {tilt_deg}, phase {phase}, slice {slice} (x = {x_cm:.3} cm): \
                 {area:.4} mm² vs {want:.4} mm², tolerance {tol:.4} \
                 (quadrature {quadrature:.4}, leak {leak:.2e}, shape {shape:.4}, rounding {rounding:.4})"
            );
            // The section is centred on the centerline, up to S' tan / (2 pi cos) mm
            // (the linear tube's ellipse is shifted so), the quadrature's error
            // at the tangent points (about r x its area error / the area, in y),
            // and with `rounded` the rounding's (bounded loosely by 0.02 mm).
            let off = ((cx - c[0]).powi(2) + (cy - c[1]).powi(2)).sqrt();
            let centre_tol = slope.abs() * tan / (2.0 * PI * cos)
                + 2.0 * rad * quadrature / want
                + 1e-4
                + if rounded { 0.02 } else { 0.0 };
            assert!(
                off <= centre_tol,
                "tilt {tilt_deg}, phase {phase}, slice {slice}: centroid ({cx:.4}, {cy:.4}) \
                 vs centerline ({:.4}, {:.4}), {off:.2e} mm off, tolerance {centre_tol:.2e}, S' {slope:.3} mm²/mm",
                c[0],
                c[1]
            );
            out.worst_mm2 = out.worst_mm2.max(err);
            out.worst_relative = out.worst_relative.max(err / want);
            out.worst_over_tolerance = out.worst_over_tolerance.max(err / tol);
            out.tolerance_relative = out.tolerance_relative.min(tol / want);
            out.worst_centre_mm = out.worst_centre_mm.max(off);
        }
    }
    out
}

#[test]
fn every_slice_holds_the_lumen_cross_section_at_tilt_0_and_20_degrees() {
    for tilt in [0.0, 20.0] {
        for rounded in [false, true] {
            let c = check_slices(tilt, rounded);
            eprintln!(
                "tilt {tilt}°, {}: worst |error| {:.4} mm², / area {:.2e} ({:.2} of the tolerance, \
                 smallest tolerance {:.2e} of the area), centroid within {:.4} mm",
                if rounded { "i16" } else { "f64" },
                c.worst_mm2,
                c.worst_relative,
                c.worst_over_tolerance,
                c.tolerance_relative,
                c.worst_centre_mm
            );
        }
    }
}

#[test]
fn the_seed_lies_in_the_lumen_and_the_centerline_follows_the_tilt() {
    let t = table();
    let r = Renderer::new(&spec(20.0, 0.0), t).expect("renderer");
    let p0 = r.seed_mm();
    assert_eq!(r.centerline_mm(t.positions_cm[0]), p0);
    let end = r.centerline_mm(*t.positions_cm.last().unwrap());
    let (s20, c20) = (20f64.to_radians().sin(), 20f64.to_radians().cos());
    for (k, want) in [s20 * 20.0, 0.0, -c20 * 20.0].into_iter().enumerate() {
        assert!((end[k] - p0[k] - want).abs() < 1e-9, "{end:?} {p0:?}");
    }
    // The slices reach 10 mm beyond both ends of the segment.
    let (z0, z1) = (r.slice_z_mm(0), r.slice_z_mm(r.slices() - 1));
    assert!(z1 >= p0[2] + 10.0 - 1e-9 && z1 < p0[2] + 11.0, "{z1}");
    assert!(z0 <= end[2] - 10.0 + 1e-9 && z0 > end[2] - 11.0, "{z0}");
    // The seed voxel is lumen.
    let study = r.study();
    let slice = ((p0[2] - study.origin_mm[2]) / study.slice_spacing_mm).round() as usize;
    let col = ((p0[0] - study.origin_mm[0]) / 0.7).round() as usize;
    let row = ((p0[1] - study.origin_mm[1]) / 0.7).round() as usize;
    let img = r.render_slice(3, slice);
    assert_eq!(img[row * study.columns as usize + col], 350);
    // Bone and vessel sit posterior and anterior of it, inside the image.
    let (bone, vessel) = (r.bone().unwrap(), r.vessel().unwrap());
    assert!(bone.centre_mm[1] > p0[1] && vessel.centre_mm[1] < p0[1]);
    let b = r.pixel_mm(0, 0, 0);
    let e = r.pixel_mm(0, 127, 95);
    for d in [bone, vessel] {
        assert!(d.centre_mm[0] - d.radius_mm > b[0] && d.centre_mm[0] + d.radius_mm < e[0]);
        assert!(d.centre_mm[1] - d.radius_mm > b[1] && d.centre_mm[1] + d.radius_mm < e[1]);
    }
    let bc = (bone.centre_mm[1] / 0.7 - b[1] / 0.7).round() as usize;
    let cc = (bone.centre_mm[0] / 0.7 - b[0] / 0.7).round() as usize;
    assert_eq!(img[bc * 96 + cc], 700);
}

#[test]
fn the_noise_is_white_with_the_requested_deviation_and_repeats_with_its_seed() {
    let t = table();
    let quiet = Renderer::new(&spec(20.0, 0.0), t).expect("renderer");
    let noisy = Renderer::new(&spec(20.0, 20.0), t).expect("renderer");
    let (mut n, mut sum, mut sum2, mut lag) = (0usize, 0.0, 0.0, 0.0);
    let mut slices = Vec::new();
    for (phase, slice) in [(0, 5), (4, 17), (9, 30)] {
        let a = noisy.render_slice_hu(phase, slice);
        let b = quiet.render_slice_hu(phase, slice);
        let d: Vec<f64> = a.iter().zip(&b).map(|(x, y)| x - y).collect();
        for (k, v) in d.iter().enumerate() {
            n += 1;
            sum += v;
            sum2 += v * v;
            if k % 96 != 95 {
                lag += v * d[k + 1];
            }
        }
        slices.push(d);
    }
    let mean = sum / n as f64;
    let std = (sum2 / n as f64 - mean * mean).sqrt();
    let corr = lag / sum2;
    let cross: f64 = slices[0]
        .iter()
        .zip(&slices[1])
        .map(|(x, y)| x * y)
        .sum::<f64>()
        / slices[0].iter().map(|x| x * x).sum::<f64>();
    eprintln!(
        "noise: std {std:.3} HU (20 requested) over {n} voxels, mean {mean:.3}, \
         neighbour correlation {corr:.4}, between slices {cross:.4}"
    );
    assert!((std / 20.0 - 1.0).abs() < 0.1, "std {std}");
    assert!(mean.abs() < 0.5, "mean {mean}");
    assert!(corr.abs() < 0.05 && cross.abs() < 0.05, "{corr} {cross}");
    // In the flat tissue of the rounded image (where the noise-free image is 40 HU).
    let (img, plain) = (noisy.render_slice(2, 20), quiet.render_slice(2, 20));
    let flat: Vec<f64> = img
        .iter()
        .zip(&plain)
        .filter(|&(_, &p)| p == 40)
        .map(|(&v, _)| f64::from(v) - 40.0)
        .collect();
    let std_flat = (flat.iter().map(|v| v * v).sum::<f64>() / flat.len() as f64).sqrt();
    eprintln!(
        "noise in the flat tissue of one slice: {std_flat:.2} HU over {} voxels",
        flat.len()
    );
    assert!(flat.len() > 2000);
    assert!((std_flat / 20.0 - 1.0).abs() < 0.1, "std {std_flat}");
    // Deterministic, slice by slice; another seed gives other noise.
    assert_eq!(noisy.render_slice(4, 17), noisy.render_slice(4, 17));
    let other = Renderer::new(
        &RenderSpec {
            seed: 8,
            ..spec(20.0, 20.0)
        },
        t,
    )
    .expect("renderer");
    assert_ne!(other.render_slice(4, 17), noisy.render_slice(4, 17));
}

#[test]
fn the_written_study_reads_back_voxel_for_voxel() {
    let t = table();
    let sp = spec(20.0, 20.0);
    let dir = tempfile::tempdir().expect("tempdir");
    let paths = render::write_study(&sp, t, dir.path()).expect("write");
    let r = Renderer::new(&sp, t).expect("renderer");
    assert_eq!(paths.len(), 10 * r.slices());
    let mut metas = Vec::new();
    let mut files: HashMap<String, PathBuf> = HashMap::new();
    for p in paths.iter().rev() {
        let m = read_instance(p).unwrap_or_else(|e| panic!("{}: {e}", p.display()));
        files.insert(m.sop_instance_uid.clone(), p.clone());
        metas.push(m);
    }
    let layout = StudyLayout::from_instances(&metas);
    assert!(layout.is_complete(), "{:?}", layout.problems);
    assert!(layout.problems.is_empty(), "{:?}", layout.problems);
    assert_eq!(layout.heart_rate_bpm, Some(t.heart_rate_bpm));
    assert_eq!(layout.phases.len(), 10);
    assert_eq!(layout.slices_per_phase(), r.slices());
    let g = layout.geometry.as_ref().unwrap();
    assert_eq!((g.rows, g.columns), (128, 96));
    assert_eq!(g.pixel_spacing_mm, [0.7, 0.7]);
    assert_eq!(g.normal, [0.0, 0.0, 1.0]);
    assert!((g.slice_spacing_mm.unwrap() - 1.0).abs() < 1e-6);
    let vol = Volume4D::load(&layout, &|uid| files.get(uid).cloned()).expect("load");
    assert_eq!((vol.slices, vol.rows, vol.columns), (r.slices(), 128, 96));
    for (k, (&got, &p)) in vol.phases_percent.iter().zip(&t.phases).enumerate() {
        assert!((got - 100.0 * p).abs() < 1e-3, "phase {k}: {got}% vs {p}");
    }
    for s in 0..r.slices() {
        let want = r.slice_position_mm(s);
        for (a, b) in vol.slice_positions_mm[s].iter().zip(want) {
            assert!((a - b).abs() < 1e-5, "slice {s}: {a} vs {b}");
        }
    }
    for phase in 0..10 {
        let (hu, study) = render::render_phase(&sp, t, phase).expect("render");
        assert_eq!(study.slices, r.slices());
        assert_eq!(study.phases_percent, r.study().phases_percent);
        assert!(vol.phase(phase) == hu.as_slice(), "phase {phase} differs");
    }
}

#[test]
fn the_phantom_command_writes_the_rendered_study() {
    let dir = tempfile::tempdir().expect("tempdir");
    let out = Command::new(env!("CARGO_BIN_EXE_ctaflow"))
        .args([
            "phantom",
            "--phases",
            "4",
            "--length-cm",
            "1",
            "--tilt-deg",
            "-10",
            "--noise-hu",
            "5",
            "--rows",
            "128",
            "--columns",
            "80",
            "--dicom",
        ])
        .arg(dir.path())
        .output()
        .expect("run");
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{err}");
    let table: AreaTable = serde_json::from_slice(&out.stdout).expect("table on stdout");
    assert_eq!(table.phases.len(), 4);
    let files = std::fs::read_dir(dir.path()).unwrap().count();
    // 1 cm at -10°: 9.85 mm plus 2 x 10 mm margins, 1 mm apart.
    assert_eq!(files, 4 * 31, "{err}");
    assert!(err.contains("seed point"), "{err}");
    let bad = Command::new(env!("CARGO_BIN_EXE_ctaflow"))
        .args(["phantom", "--tilt-deg", "75", "--dicom"])
        .arg(dir.path())
        .output()
        .expect("run");
    assert_eq!(bad.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&bad.stderr).contains("tilt_deg"));
}
