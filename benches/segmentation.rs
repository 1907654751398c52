//! A whole-aorta study from stored files to the finished result: 10 phases
//! x 300 slices of 512 x 512 (3,000 files, 1.5 GB of pixels), automatic
//! seed, default segment (requirement: under 10 s on this 2-core machine,
//! memory above one phase under 150 MB). Prints each stage's time and the
//! peak memory above the baseline. Run with `cargo bench --bench segmentation`.

use std::sync::Mutex;
use std::time::Instant;

use ctaflow::phantom::render::{RenderSpec, Renderer};
use ctaflow::phantom::tube::PhantomSpec;

fn vm_kb(field: &str) -> u64 {
    std::fs::read_to_string("/proc/self/status")
        .unwrap_or_default()
        .lines()
        .find_map(|l| l.strip_prefix(field))
        .and_then(|v| v.trim().trim_end_matches("kB").trim().parse().ok())
        .unwrap_or(0)
}

/// Resets the peak resident size (VmHWM) to the current one.
fn reset_peak() {
    let _ = std::fs::write("/proc/self/clear_refs", b"5");
}

fn main() {
    let table = PhantomSpec {
        phases: 10,
        segment_length_cm: 25.9,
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
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("target/segmentation-bench");
    let marker = dir.join(format!("done-{}", r.slices()));
    if !marker.exists() {
        let _ = std::fs::remove_dir_all(&dir);
        let t = Instant::now();
        r.write_study(&dir).expect("write the study");
        std::fs::write(&marker, b"").expect("marker");
        println!(
            "wrote {} phases x {} slices x 512 x 512 in {:.1} s",
            r.phases(),
            r.slices(),
            t.elapsed().as_secs_f64()
        );
    }
    let mut files = Vec::new();
    for e in std::fs::read_dir(&dir).expect("dir").flatten() {
        if e.path().extension().is_some_and(|x| x == "dcm") {
            files.push(e.path());
        }
    }
    let phase_mb = (r.slices() * 512 * 512 * 2) as f64 / 1e6;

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
    let stages: Mutex<Vec<(Instant, String)>> = Mutex::new(Vec::new());
    let before = vm_kb("VmRSS:");
    reset_peak();
    let t = Instant::now();
    let out = ctaflow::pipeline::analyze_study(&request, instances.clone(), &|_, stage| {
        let mut s = stages.lock().expect("stages");
        if s.last().is_none_or(|(_, last)| last != stage) {
            s.push((Instant::now(), stage.to_owned()));
        }
        true
    })
    .expect("pipeline");
    let total_s = t.elapsed().as_secs_f64();
    let end = Instant::now();
    let peak = vm_kb("VmHWM:");
    // Decoding alone, phase by phase (what the pipeline's stages include).
    let (layout, by_uid) = ctaflow::pipeline::arrange(instances);
    let locate = |uid: &str| by_uid.get(uid).cloned();
    let t = Instant::now();
    for k in 0..layout.phases.len() {
        let hu = ctaflow::imaging::volume::load_phase(&layout, k, &locate).expect("decode");
        std::hint::black_box(hu);
    }
    let decode_s = t.elapsed().as_secs_f64();

    let stages = stages.into_inner().expect("stages");
    println!(
        "{} files: headers read in {index_s:.2} s; all pixels decoded alone in {decode_s:.2} s",
        files.len()
    );
    println!(
        "stored files to result: {total_s:.2} s (automatic seed, {} cm segment; robust c {} cm/s, identified {})",
        out.document["segmentation"]["extent"]["length_cm"],
        out.document["robust"]["wave_speed_cm_s"],
        out.document["robust"]["identified"]
    );
    let mut phases_s = 0.0;
    for (i, (at, name)) in stages.iter().enumerate() {
        let next = stages.get(i + 1).map_or(end, |s| s.0);
        let secs = (next - *at).as_secs_f64();
        if name.starts_with("segmenting") {
            phases_s += secs;
        } else {
            println!("  {name}: {secs:.2} s");
        }
    }
    println!(
        "  segmenting {} phases (decode included): {phases_s:.2} s",
        layout.phases.len()
    );
    println!(
        "peak memory {} MB above the baseline; one phase is {phase_mb:.0} MB, so {:.0} MB above one phase",
        peak.saturating_sub(before) / 1024,
        (peak.saturating_sub(before) as f64 / 1024.0 - phase_mb).max(0.0)
    );
}
