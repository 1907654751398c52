//! `ctaflow analyze` on bad input: a specific message and a non-zero exit.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_ctaflow"))
}

fn temp_file(name: &str, contents: &str) -> PathBuf {
    let p = crate::support::app::temp_dir("cli").join(name);
    std::fs::write(&p, contents).unwrap();
    p
}

fn analyze(table: &str, options: Option<&str>) -> Output {
    let t = temp_file(&format!("t{}.json", table.len()), table);
    let mut cmd = bin();
    cmd.arg("analyze").arg("--areas").arg(&t);
    if let Some(o) = options {
        cmd.arg("--options")
            .arg(temp_file(&format!("o{}.json", o.len()), o));
    }
    cmd.output().unwrap()
}

fn read_json(path: &Path) -> serde_json::Value {
    serde_json::from_slice(&std::fs::read(path).unwrap()).unwrap()
}

/// `analyze --study STUDY` followed by `args`.
fn analyze_study(study: &Path, args: &[&str]) -> Output {
    bin()
        .args(["analyze", "--study"])
        .arg(study)
        .args(args)
        .output()
        .unwrap()
}

/// `analyze --study STUDY` at `seed` over `segment_length` cm, its result
/// written to `result`.
fn measure_study(study: &Path, seed: &str, segment_length: &str, result: &Path) -> Output {
    bin()
        .args(["analyze", "--study"])
        .arg(study)
        .args([
            "--seed",
            seed,
            "--segment-length",
            segment_length,
            "--output",
        ])
        .arg(result)
        .output()
        .unwrap()
}

/// The "seed point (x, y, z) mm" a phantom writer says, as `x,y,z`.
fn seed_point(said: &str) -> String {
    said.split("seed point (")
        .nth(1)
        .and_then(|s| s.split(')').next())
        .map(|s| s.replace(' ', ""))
        .unwrap_or_else(|| panic!("no seed point in: {said}"))
}

fn table_json(phases: usize, positions: usize, area: impl Fn(usize, usize) -> f64) -> String {
    let ph: Vec<f64> = (0..phases).map(|i| i as f64 / phases as f64).collect();
    let xs: Vec<f64> = (0..positions).map(|j| j as f64 * 0.1).collect();
    let a: Vec<Vec<f64>> = (0..phases)
        .map(|i| (0..positions).map(|j| area(i, j)).collect())
        .collect();
    serde_json::json!({"heart_rate_bpm": 60.0, "phases": ph, "positions_cm": xs, "areas_cm2": a})
        .to_string()
}

/// The exit code says the verdict (0 measured, 3 bounded by priors, 4 not
/// measurable), and standard error ends with its headline.
fn assert_verdict_exit(out: &Output, result: &serde_json::Value) {
    let verdict = &result["verdict"];
    let want = match verdict["verdict"].as_str() {
        Some("measured") => 0,
        Some("bounded_by_priors") => 3,
        Some("not_measurable") => 4,
        other => panic!("no verdict: {other:?}"),
    };
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(want), "{err}");
    let last = err.lines().last().unwrap_or_default();
    assert_eq!(
        last,
        format!("ctaflow: {}", verdict["headline"].as_str().unwrap())
    );
}

fn assert_succeeds(out: &Output) {
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
}

fn assert_fails(out: &Output, needle: &str) {
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "expected failure, got success");
    assert_eq!(out.status.code(), Some(2));
    assert!(
        err.contains(needle),
        "stderr does not mention {needle:?}: {err}"
    );
    assert!(!err.contains("panicked"), "{err}");
}

#[test]
fn bad_tables_and_options_are_refused_with_the_field_named() {
    let ok = |_, _| 4.0;
    assert_fails(&analyze("{not json", None), "not a valid area table");
    assert_fails(
        &analyze(r#"{"heart_rate_bpm": 60}"#, None),
        "missing field `phases`",
    );
    assert_fails(
        &analyze(
            &table_json(10, 31, |i, j| if (i, j) == (3, 7) { -1.0 } else { 4.0 }),
            None,
        ),
        "areas_cm2[3][7]",
    );
    let nan = table_json(10, 31, ok).replacen("4.0", "null", 1);
    assert_fails(&analyze(&nan, None), "invalid type: null");
    let ragged = table_json(10, 31, ok).replacen("[4.0,", "[", 1);
    assert_fails(&analyze(&ragged, None), "areas_cm2[0]");
    let empty = r#"{"heart_rate_bpm": 60, "phases": [], "positions_cm": [], "areas_cm2": []}"#;
    assert_fails(&analyze(empty, None), "phases: must not be empty");
    let unordered = table_json(10, 31, ok).replacen("0.1,", "0.35,", 1);
    assert_fails(&analyze(&unordered, None), "phases[2]");
    let outside = table_json(10, 31, ok).replacen("0.9]", "1.2]", 1);
    assert_fails(&analyze(&outside, None), "phases[9]");
    assert_fails(
        &analyze(&table_json(6, 31, ok), Some(r#"{"harmonics": 3}"#)),
        "3 harmonics need at least 7 phases",
    );
    // Left to the data, the harmonics are at most what the phases resolve.
    assert_fails(
        &analyze(&table_json(2, 31, ok), None),
        "1 harmonics need at least 3 phases",
    );
    assert_fails(
        &analyze(&table_json(10, 15, ok), None),
        "shorter than two blocks",
    );
    let t = table_json(10, 31, ok);
    assert_fails(
        &analyze(&t, Some(r#"{"mean_flow_min_cm3_s": 120}"#)),
        "options.mean_flow_min_cm3_s",
    );
    assert_fails(
        &analyze(
            &t,
            Some(r#"{"alpha_search_min": 1e6, "alpha_search_max": 1e3}"#),
        ),
        "options.alpha_search_min",
    );
    assert_fails(
        &analyze(&t, Some(r#"{"harmonic": 3}"#)),
        "unknown field `harmonic`",
    );
}

#[test]
fn csv_tables_need_a_heart_rate() {
    let csv = temp_file("t.csv", "phase,position_cm,area_cm2\n0,0,4\n");
    let out = bin()
        .args(["analyze", "--areas"])
        .arg(&csv)
        .output()
        .unwrap();
    assert_fails(&out, "--heart-rate");
    let missing = bin()
        .args(["analyze", "--areas", "/nonexistent/table.json"])
        .output()
        .unwrap();
    assert_fails(&missing, "cannot read /nonexistent/table.json");
}

#[test]
fn phantom_then_analyze_recovers_the_true_alpha_from_json_and_csv() {
    let dir = crate::support::app::temp_dir("cli-round-trip");
    let (table, truth) = (dir.join("table.json"), dir.join("truth.json"));
    let out = bin()
        .args(["phantom", "--wave-speed", "5", "--phases", "20", "--output"])
        .arg(&table)
        .arg("--truth")
        .arg(&truth)
        .output()
        .unwrap();
    assert_succeeds(&out);
    let truth = read_json(&truth);
    let alpha_true = truth["alpha"].as_f64().unwrap();
    let options = temp_file("h8.json", r#"{"harmonics": 8}"#);
    let options_instant = temp_file("h8w0.json", r#"{"harmonics": 8, "temporal_window_s": 0}"#);

    let out = bin()
        .args(["analyze", "--areas"])
        .arg(&table)
        .arg("--options")
        .arg(&options)
        .output()
        .unwrap();
    let result: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_verdict_exit(&out, &result);
    println!("phantom table: {}", result["verdict"]["headline"]);
    let alpha = result["alpha_opt"].as_f64().unwrap();
    assert!(
        (alpha / alpha_true - 1.0).abs() < 0.01,
        "{alpha} vs {alpha_true}"
    );
    assert_eq!(result["status"], "ok");
    // The phantom's table says its phases are instantaneous samples.
    assert_eq!(result["temporal_window_s"], 0.0);
    assert_eq!(result["temporal_window_source"], "table");

    // The same table as CSV rows, with the heart rate on the command line.
    let t = read_json(&table);
    let mut csv = String::from("phase,position_cm,area_cm2\n");
    for (i, p) in t["phases"].as_array().unwrap().iter().enumerate() {
        for (j, x) in t["positions_cm"].as_array().unwrap().iter().enumerate() {
            csv += &format!("{p},{x},{}\n", t["areas_cm2"][i][j]);
        }
    }
    let csv_path = dir.join("table.csv");
    std::fs::write(&csv_path, csv).unwrap();
    let result_path = dir.join("result.json");
    let out = bin()
        .args(["analyze", "--heart-rate", "60", "--areas"])
        .arg(&csv_path)
        .arg("--options")
        .arg(&options_instant)
        .arg("--output")
        .arg(&result_path)
        .output()
        .unwrap();
    let from_csv = read_json(&result_path);
    assert_verdict_exit(&out, &from_csv);
    // A CSV table does not say how its phases were sampled: the options do.
    assert_eq!(from_csv["temporal_window_source"], "options");
    assert_eq!(from_csv["alpha_opt"], result["alpha_opt"]);
    // Without either, the default window is assumed, and said so.
    let out = bin()
        .args(["analyze", "--heart-rate", "60", "--areas"])
        .arg(&csv_path)
        .output()
        .unwrap();
    let r: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_verdict_exit(&out, &r);
    assert_eq!(r["temporal_window_source"], "default");
    assert_eq!(r["temporal_window_s"], 0.125);
    assert!(
        r["warnings"][0]
            .as_str()
            .unwrap()
            .contains("temporal window is not known")
    );
}

#[test]
fn analyze_study_segments_a_phantom_written_by_phantom_dicom() {
    let dir = crate::support::app::temp_dir("cli-study");
    let study = dir.join("study");
    let out = bin()
        .args(["phantom", "--phases", "10", "--tilt-deg", "15"])
        .args(["--temporal-window-s", "0.14", "--output"])
        .arg(dir.join("table.json"))
        .arg("--dicom")
        .arg(&study)
        .output()
        .unwrap();
    assert_succeeds(&out);
    // "... seed point (x, y, z) mm ..."
    let said = format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    let seed = seed_point(&said);
    let result = dir.join("result.json");
    let out = measure_study(&study, &seed, "8", &result);
    let r = read_json(&result);
    // 8 cm at 5 m/s and 60 bpm: the wave speed needs 19 cm.
    assert_verdict_exit(&out, &r);
    assert_eq!(
        r["verdict"]["verdict"], "not_measurable",
        "{}",
        r["verdict"]
    );
    assert!(
        r["verdict"]["reasons"]
            .as_array()
            .unwrap()
            .iter()
            .any(|x| x["code"] == "segment_too_short"),
        "{}",
        r["verdict"]
    );
    assert_eq!(r["segmentation"]["seed"]["source"], "given");
    assert_eq!(r["areas"]["positions_cm"].as_array().unwrap().len(), 81);
    let tilt = r["segmentation"]["quality"]["tilt_deg"].as_f64().unwrap();
    assert!((tilt - 15.0).abs() < 1.0, "tilt {tilt}");
    // The measured areas are the phantom's (4 cm² mean lumen).
    let a0 = r["areas"]["areas_cm2"][0][0].as_f64().unwrap();
    assert!((a0 / 4.0 - 1.0).abs() < 0.15, "{a0}");
    assert!(r["alpha_opt"].is_number() || r["reason"].is_string());
    // The window the phantom was seen through, read back from the study's
    // Revolution Time and Reconstruction Angle.
    assert_eq!(r["temporal_window_source"], "dicom");
    let w = r["temporal_window_s"].as_f64().unwrap();
    assert!((w - 0.14).abs() < 1e-9, "{w}");
    assert_eq!(r["areas"]["temporal_window_s"], r["temporal_window_s"]);
    let t = read_json(&dir.join("table.json"));
    assert_eq!(t["temporal_window_s"], 0.14);

    // Bad study input: named, non-zero exit.
    let out = analyze_study(&dir.join("nope"), &[]);
    assert_fails(&out, "nope");
    let out = analyze_study(&study, &["--seed", "1,2"]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("x,y,z"));
    let out = analyze_study(&study, &["--seed", "300,300,0"]);
    assert_fails(&out, "outside the imaged volume");
    // Said once, not repeated by every layer it passed through.
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(err.matches("outside the imaged volume").count(), 1, "{err}");
    let _ = std::fs::remove_dir_all(&dir);
}

/// `phantom --anatomy` renders the anatomical phantom (wall, fat, lung,
/// point pixels, a curved centerline) from a JSON file of its settings;
/// `analyze --study` measures it at the seed it prints, and its areas are
/// the table's. A misspelt field or a bad value is refused with its name.
#[test]
fn phantom_anatomy_renders_a_study_that_analyze_measures() {
    let dir = crate::support::app::temp_dir("cli-anatomy");
    let (study, spec) = (dir.join("study"), dir.join("anatomy.json"));
    std::fs::write(
        &spec,
        r#"{"rows": 96, "columns": 96, "pixel_spacing_mm": 0.8, "curve_radius_mm": 400,
            "tilt_deg": 8, "pixel_model": "point", "sub_px": 3, "noise_hu": 10}"#,
    )
    .unwrap();
    let out = bin()
        .args(["phantom", "--phases", "4", "--length-cm", "3", "--output"])
        .arg(dir.join("table.json"))
        .arg("--dicom")
        .arg(&study)
        .arg("--anatomy")
        .arg(&spec)
        .output()
        .unwrap();
    let said = String::from_utf8_lossy(&out.stderr).into_owned();
    assert!(out.status.success(), "{said}");
    let seed = seed_point(&said);
    let result = dir.join("result.json");
    let out = measure_study(&study, &seed, "2", &result);
    assert!(result.exists(), "{}", String::from_utf8_lossy(&out.stderr));
    let r = read_json(&result);
    let t = read_json(&dir.join("table.json"));
    let mean = |v: &serde_json::Value| {
        let all: Vec<f64> = v
            .as_array()
            .unwrap()
            .iter()
            .flat_map(|row| row.as_array().unwrap().iter().map(|x| x.as_f64().unwrap()))
            .collect();
        all.iter().sum::<f64>() / all.len() as f64
    };
    let (measured, truth) = (mean(&r["areas"]["areas_cm2"]), mean(&t["areas_cm2"]));
    assert!(
        (measured / truth - 1.0).abs() < 0.01,
        "measured {measured} cm² against {truth}"
    );
    assert_eq!(r["segmentation"]["seed"]["source"], "given");

    for (bad, named) in [
        (r#"{"wal_mm": 2}"#, "wal_mm"),
        (r#"{"pixel_model": "smooth"}"#, "smooth"),
        (r#"{"psf_sigma_mm": -1}"#, "psf_sigma_mm"),
        (r#"{"psf_sigma_mm": 1e9}"#, "psf_sigma_mm"),
        (
            r#"{"rows": 1024, "columns": 1024, "slice_spacing_mm": 0.1}"#,
            "1.5e9 voxels",
        ),
    ] {
        std::fs::write(&spec, bad).unwrap();
        let out = bin()
            .args(["phantom", "--phases", "4", "--length-cm", "3", "--dicom"])
            .arg(dir.join("bad"))
            .arg("--anatomy")
            .arg(&spec)
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success(), "{bad} accepted");
        assert!(err.contains(named), "{bad}: {err}");
    }
}

/// `ctaflow plan` with the protocol of a new user's first study answers
/// with the fields openapi.yaml names (checked against its Plan schema),
/// the figures in range; bad values are refused naming the flag.
#[test]
fn plan_answers_for_a_protocol_and_refuses_bad_flags_by_name() {
    let args = [
        "plan",
        "--length-cm",
        "25",
        "--phases",
        "10",
        "--temporal-window-s",
        "0.15",
        "--slice-thickness-mm",
        "1",
        "--slice-spacing-mm",
        "1",
        "--pixel-mm",
        "0.7",
        "--noise-hu",
        "20",
        "--heart-rate",
        "60",
        "--wave-speed",
        "5",
    ];
    let out = bin().args(args).arg("--json").output().unwrap();
    assert_succeeds(&out);
    let plan: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    crate::support::openapi::check_schema("Plan", &plan);
    let sd = plan["wave_speed_sd"].as_f64().unwrap();
    let p = plan["probability_measured"].as_f64().unwrap();
    assert!(sd > 0.0 && sd < 1.0 && (0.0..=1.0).contains(&p), "{plan}");
    assert_eq!(plan["at_wave_speed"].as_array().unwrap().len(), 1);
    assert_eq!(plan["resolved_harmonics"], 4);
    let text = bin().args(args).output().unwrap();
    assert_succeeds(&text);
    assert!(String::from_utf8_lossy(&text.stdout).contains("called measured with probability"));
    for (flag, value) in [
        ("--phases", "3"),
        ("--length-cm", "100"),
        ("--noise-hu", "-5"),
        ("--temporal-window-s", "0.9"),
        ("--heart-rate", "500"),
        ("--wave-speed", "12-4"),
        ("--wave-speed", "fast"),
    ] {
        let mut a: Vec<&str> = args.to_vec();
        let i = a.iter().position(|x| *x == flag).unwrap();
        a[i + 1] = value;
        let out = bin().args(&a).output().unwrap();
        assert_fails(&out, flag);
    }
}

/// `ctaflow plan --study` reads the protocol from a rendered study (the
/// noise the renderer put in, within 10 %) and plans it as the flags of
/// that protocol do; a study that is not there, and --study beside a
/// protocol flag, are refused with a message and a non-zero exit.
#[test]
fn plan_reads_a_studys_protocol_from_its_files() {
    use ctaflow::phantom::render::{RenderSpec, Renderer};
    use ctaflow::phantom::tube::PhantomSpec;
    let table = PhantomSpec {
        phases: 10,
        segment_length_cm: 6.0,
        temporal_window_s: 0.12,
        ..PhantomSpec::default()
    }
    .build()
    .expect("phantom")
    .table;
    let spec = RenderSpec {
        noise_hu: 15.0,
        ..RenderSpec::default()
    };
    let dir = crate::support::app::temp_dir("cli-plan-study");
    Renderer::new(&spec, &table)
        .expect("renderer")
        .write_study(&dir)
        .expect("write the study");
    let out = bin()
        .args(["plan", "--json", "--study"])
        .arg(&dir)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let sp: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let p = &sp["plan"]["protocol"];
    let f = |k: &str| p[k].as_f64().unwrap();
    assert!((f("noise_hu") / 15.0 - 1.0).abs() < 0.1, "{p}");
    assert_eq!(p["phases"], 10, "{p}");
    assert!((f("temporal_window_s") - 0.12).abs() < 1e-9, "{p}");
    let flags = bin()
        .args(["plan", "--json", "--wave-speed", "4-12"])
        .args(["--length-cm", &f("length_cm").to_string()])
        .args(["--phases", "10"])
        .args(["--temporal-window-s", &f("temporal_window_s").to_string()])
        .args(["--slice-thickness-mm", &f("slice_thickness_mm").to_string()])
        .args(["--slice-spacing-mm", &f("slice_spacing_mm").to_string()])
        .args(["--pixel-mm", &f("pixel_mm").to_string()])
        .args(["--noise-hu", &f("noise_hu").to_string()])
        .args(["--heart-rate", &f("heart_rate_bpm").to_string()])
        .args(["--lumen-hu", &f("lumen_hu").to_string()])
        .output()
        .unwrap();
    assert!(
        flags.status.success(),
        "{}",
        String::from_utf8_lossy(&flags.stderr)
    );
    let by_flags: serde_json::Value = serde_json::from_slice(&flags.stdout).unwrap();
    assert_eq!(by_flags, sp["plan"]);

    let missing = bin()
        .args(["plan", "--study", "/nonexistent/study"])
        .output()
        .unwrap();
    assert!(!missing.status.success());
    assert!(
        String::from_utf8_lossy(&missing.stderr).contains("/nonexistent/study"),
        "{}",
        String::from_utf8_lossy(&missing.stderr)
    );
    let both = bin()
        .args(["plan", "--phases", "10", "--study"])
        .arg(&dir)
        .output()
        .unwrap();
    assert_eq!(both.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&both.stderr).contains("--phases"));
}
