//! Segmentation and area measurement of a 10-phase x 150-slice x 512 x 512
//! study (requirement: under 15 s on 2 cores), and the memory it adds on
//! top of the volume. Run with `cargo bench --bench segmentation`.

use std::time::Instant;

use ctaflow::engine::phantom::PhantomSpec;
use ctaflow::imaging::layout::Geometry;
use ctaflow::imaging::measure::{SegmentRequest, StudyGrid, measure};
use ctaflow::imaging::render::{RenderSpec, Renderer};

fn vm_kb(field: &str) -> u64 {
    std::fs::read_to_string("/proc/self/status")
        .unwrap_or_default()
        .lines()
        .find_map(|l| l.strip_prefix(field))
        .and_then(|v| v.trim().trim_end_matches("kB").trim().parse().ok())
        .unwrap_or(0)
}

fn main() {
    let table = PhantomSpec {
        phases: 10,
        ..PhantomSpec::default()
    }
    .build()
    .expect("phantom")
    .table;
    let spec = RenderSpec {
        rows: 512,
        columns: 512,
        margin_mm: 28.0,
        tilt_deg: 20.0,
        ..RenderSpec::default()
    };
    let r = Renderer::new(&spec, &table).expect("renderer");
    let t = Instant::now();
    let volume: Vec<Vec<i16>> = (0..r.phases()).map(|p| r.render_phase(p)).collect();
    println!(
        "rendered {} phases x {} slices x 512 x 512 in {:.1} s ({} MB as i16)",
        r.phases(),
        r.slices(),
        t.elapsed().as_secs_f64(),
        volume.iter().map(Vec::len).sum::<usize>() * 2 / 1_000_000
    );
    let positions: Vec<[f64; 3]> = (0..r.slices()).map(|s| r.slice_position_mm(s)).collect();
    let geometry = Geometry {
        rows: 512,
        columns: 512,
        pixel_spacing_mm: [spec.pixel_spacing_mm; 2],
        orientation: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0],
        normal: [0.0, 0.0, 1.0],
        slice_offsets_mm: positions.iter().map(|p| p[2]).collect(),
        slice_spacing_mm: Some(spec.slice_spacing_mm),
        frame_of_reference_uid: None,
    };
    let phases: Vec<f64> = table.phases.iter().map(|p| p * 100.0).collect();
    // From DICOM files: the same study written once, read back phase by phase.
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("target/segmentation-bench");
    if !dir.join("done").exists() {
        let _ = std::fs::remove_dir_all(&dir);
        r.write_study(&dir).expect("write the study");
        std::fs::write(dir.join("done"), b"").expect("marker");
    }
    let mut files = Vec::new();
    for e in std::fs::read_dir(&dir).expect("dir").flatten() {
        if e.path().extension().is_some_and(|x| x == "dcm") {
            files.push(e.path());
        }
    }
    let t = Instant::now();
    let instances: Vec<_> = files
        .iter()
        .map(|p| {
            (
                ctaflow::imaging::read_instance(p).expect("instance"),
                p.clone(),
            )
        })
        .collect();
    let index_s = t.elapsed().as_secs_f64();
    let request = ctaflow::pipeline::StudyRequest::default();
    let t = Instant::now();
    let out =
        ctaflow::pipeline::analyze_study(&request, instances, &|_, _| true).expect("pipeline");
    println!(
        "from {} DICOM files: header check {index_s:.1} s; decode + segmentation + areas + flow {:.1} s (automatic seed, status {:?})",
        files.len(),
        t.elapsed().as_secs_f64(),
        out.reconstruction.status
    );
    for (label, seed) in [("given seed", Some(r.seed_mm())), ("automatic seed", None)] {
        let grid = StudyGrid {
            geometry: &geometry,
            slice_positions_mm: &positions,
            phases_percent: &phases,
            heart_rate_bpm: Some(table.heart_rate_bpm),
        };
        let request = SegmentRequest {
            seed_mm: seed,
            ..SegmentRequest::default()
        };
        let before = vm_kb("VmRSS:");
        let t = Instant::now();
        // The loader hands out one phase at a time, as the DICOM loader does.
        let mut load = |k: usize| Ok(volume[k].clone());
        let m = measure(&grid, &request, &mut load, &|_, _| true).expect("measure");
        let secs = t.elapsed().as_secs_f64();
        let peak = vm_kb("VmHWM:");
        println!(
            "{label}: {secs:.2} s for {} contours ({:.2} ms each); {} positions; peak RSS {} MB, {} MB above the volume",
            m.quality.contours,
            1000.0 * secs / m.quality.contours as f64,
            m.areas.positions_cm.len(),
            peak / 1024,
            peak.saturating_sub(before) / 1024
        );
    }
}
