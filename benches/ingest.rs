//! Ingestion throughput and the server's peak memory: a 1 GB study
//! (10 phases x 200 slices x 512 x 512, 16-bit) posted by STOW-RS as one
//! request with a Content-Length, the same request chunked, as a zip, and
//! sent by DCMTK's `storescu` over DIMSE, each to a fresh release server.
//! Run with `cargo bench --bench ingest` (needs curl and storescu);
//! `INGEST_BENCH=dimse` runs the DIMSE case only; `INGEST_BENCH=orthanc`
//! posts the same STOW-RS body with the same client to ctaflow and to
//! Orthanc with its DICOMweb plugin (Debian `orthanc`, `orthanc-dicomweb`),
//! alternately, three times each. Prints seconds, MB/s and the server's
//! VmHWM. `CTAFLOW_BENCH_SLICES=40` makes a 200 MB study instead, for
//! quick runs.

use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::Instant;

use ctaflow::phantom::writer::{StudySpec, write_slice};

/// 73 characters, as Orthanc sends.
const BOUNDARY: &str = "ctaflow-bench-boundary-0123456789abcdef0123456789abcdef0123456789abcdef01";

fn study(dir: &Path, slices: usize) -> Vec<PathBuf> {
    let mut spec = StudySpec::axial("ingest-bench", 512, 512, slices);
    spec.phases_percent = (0..10).map(|k| 10.0 * f64::from(k)).collect();
    std::fs::create_dir_all(dir).expect("bench dir");
    let mut paths = Vec::new();
    let mut plane = vec![0i16; 512 * 512];
    for p in 0..10 {
        for s in 0..slices {
            let path = dir.join(format!("p{p:02}_s{s:04}.dcm"));
            if !path.exists() {
                for (i, v) in plane.iter_mut().enumerate() {
                    *v = ((i % 512 + i / 512 + s + 7 * p) % 400) as i16 - 100;
                }
                write_slice(&spec, p, s, &plane, &path).expect("write slice");
            }
            paths.push(path);
        }
    }
    paths
}

fn related_body(paths: &[PathBuf], out: &Path) {
    let mut w = BufWriter::new(std::fs::File::create(out).expect("body"));
    for p in paths {
        write!(w, "--{BOUNDARY}\r\nContent-Type: application/dicom\r\n\r\n").unwrap();
        std::io::copy(&mut std::fs::File::open(p).unwrap(), &mut w).unwrap();
        w.write_all(b"\r\n").unwrap();
    }
    write!(w, "--{BOUNDARY}--\r\n").unwrap();
}

fn zip_body(paths: &[PathBuf], out: &Path) {
    let mut z = zip::ZipWriter::new(std::fs::File::create(out).expect("zip"));
    let options = zip::write::SimpleFileOptions::default()
        .compression_method(zip::CompressionMethod::Stored)
        .large_file(false);
    for p in paths {
        z.start_file(p.file_name().unwrap().to_string_lossy(), options)
            .unwrap();
        std::io::copy(&mut std::fs::File::open(p).unwrap(), &mut z).unwrap();
    }
    z.finish().unwrap();
}

fn vm_hwm_kb(pid: u32) -> u64 {
    let status = std::fs::read_to_string(format!("/proc/{pid}/status")).unwrap_or_default();
    status
        .lines()
        .find_map(|l| l.strip_prefix("VmHWM:"))
        .and_then(|v| v.trim().trim_end_matches("kB").trim().parse().ok())
        .unwrap_or(0)
}

fn post(url: &str, content_type: &str, body: &Path, chunked: bool) -> (f64, String) {
    let framing: &[&str] = if chunked {
        &["-H", "Transfer-Encoding: chunked"]
    } else {
        &[]
    };
    let start = Instant::now();
    let out = Command::new("curl")
        .args([
            "-sS",
            "-o",
            "/dev/null",
            "-w",
            "%{http_code}",
            "-X",
            "POST",
            "-H",
        ])
        .arg(format!("Content-Type: {content_type}"))
        .args(framing)
        .arg("-T")
        .arg(body)
        .arg(url)
        .output()
        .expect("curl");
    (
        start.elapsed().as_secs_f64(),
        String::from_utf8_lossy(&out.stdout).into_owned(),
    )
}

fn main() {
    let slices: usize = std::env::var("CTAFLOW_BENCH_SLICES")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(200);
    let root = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("target/ingest-bench")
        .join(format!("slices-{slices}"));
    let paths = study(&root.join("study"), slices);
    let bytes: u64 = paths
        .iter()
        .map(|p| std::fs::metadata(p).map_or(0, |m| m.len()))
        .sum();
    let related = root.join("body.multipart");
    let zip = root.join("study.zip");
    if !related.exists() {
        related_body(&paths, &related);
    }
    if !zip.exists() {
        zip_body(&paths, &zip);
    }
    let mb = bytes as f64 / 1e6;
    println!("study: {} files, {mb:.0} MB", paths.len());

    let only = std::env::var("INGEST_BENCH").unwrap_or_default();
    if only.is_empty() || only == "dimse" {
        dimse(&root, &root.join("study"), mb);
    }
    if only == "dimse" {
        return;
    }
    if only == "orthanc" {
        against_orthanc(&root, &related, mb);
        return;
    }
    let stow = format!("multipart/related; type=\"application/dicom\"; boundary={BOUNDARY}");
    for (name, content_type, body, route, chunked) in [
        (
            "STOW-RS",
            stow.clone(),
            &related,
            "/dicomweb/studies",
            false,
        ),
        ("STOW-RS chunked", stow, &related, "/dicomweb/studies", true),
        (
            "zip",
            "application/zip".to_owned(),
            &zip,
            "/v1/studies",
            false,
        ),
    ] {
        let data = root.join(format!("data-{}", name.replace(' ', "-")));
        let (server, base) = ctaflow_server(&data);
        let url = format!("{base}{route}");
        measure(server, &data, &format!("{name:16}"), mb, || {
            post(&url, &content_type, body, chunked)
        });
    }
}

/// Runs `send` against `server`, prints its time, rate and the server's
/// peak memory, then stops the server and removes `data`; the seconds.
fn measure(
    mut server: std::process::Child,
    data: &Path,
    label: &str,
    mb: f64,
    send: impl FnOnce() -> (f64, String),
) -> f64 {
    let idle = vm_hwm_kb(server.id());
    let (secs, status) = send();
    let peak = vm_hwm_kb(server.id());
    println!(
        "{label} HTTP {status}: {secs:.1} s, {:.0} MB/s; server VmHWM {:.0} MB (idle {:.0} MB)",
        mb / secs,
        peak as f64 / 1024.0,
        idle as f64 / 1024.0
    );
    let _ = server.kill();
    let _ = server.wait();
    let _ = std::fs::remove_dir_all(data);
    secs
}

/// A fresh release server on `data` with no workers, and its base URL.
fn ctaflow_server(data: &Path) -> (std::process::Child, String) {
    let _ = std::fs::remove_dir_all(data);
    let port = free_port();
    let server = Command::new(env!("CARGO_BIN_EXE_ctaflow"))
        .args(["serve", "--workers", "0", "--listen"])
        .arg(format!("127.0.0.1:{port}"))
        .arg("--data-dir")
        .arg(data)
        .env("RUST_LOG", "warn")
        .stderr(Stdio::null())
        .spawn()
        .expect("server");
    let base = format!("http://127.0.0.1:{port}");
    wait_for(&format!("{base}/healthz"));
    (server, base)
}

fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .and_then(|l| l.local_addr())
        .map(|a| a.port())
        .expect("a free port")
}

fn wait_for(url: &str) {
    for _ in 0..300 {
        if Command::new("curl")
            .args(["-sf", "-o", "/dev/null", url])
            .status()
            .is_ok_and(|s| s.success())
        {
            return;
        }
        std::thread::sleep(std::time::Duration::from_millis(100));
    }
    panic!("{url} did not answer");
}

/// A fresh Orthanc with its DICOMweb plugin, storage under `dir`; its base URL.
fn orthanc_server(dir: &Path) -> (std::process::Child, String) {
    let _ = std::fs::remove_dir_all(dir);
    std::fs::create_dir_all(dir).expect("orthanc dir");
    let http = free_port();
    let config = serde_json::json!({
        "Name": "ingest-bench",
        "StorageDirectory": dir.join("storage"),
        "IndexDirectory": dir.join("index"),
        "HttpPort": http,
        "DicomServerEnabled": false,
        "RemoteAccessAllowed": false,
        "AuthenticationEnabled": false,
        "HttpTimeout": 600,
        "Plugins": ["/usr/share/orthanc/plugins/libOrthancDicomWeb.so"],
        "DicomWeb": {"Enable": true, "Root": "/dicom-web/"},
    });
    let path = dir.join("orthanc.json");
    std::fs::write(&path, config.to_string()).expect("orthanc config");
    let server = Command::new("Orthanc")
        .arg(&path)
        .current_dir(dir)
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .expect("Orthanc (Debian: orthanc, orthanc-dicomweb)");
    let base = format!("http://127.0.0.1:{http}");
    wait_for(&format!("{base}/system"));
    (server, base)
}

/// The same STOW-RS body, the same client (curl), to ctaflow and to
/// Orthanc, alternately: the rate of each and their ratio.
fn against_orthanc(root: &Path, body: &Path, mb: f64) {
    let stow = format!("multipart/related; type=\"application/dicom\"; boundary={BOUNDARY}");
    let mut rates = [Vec::new(), Vec::new()];
    for round in 0..3 {
        for (k, name) in ["ctaflow", "Orthanc"].into_iter().enumerate() {
            let dir = root.join(format!("data-vs-{name}"));
            let (server, url) = match k {
                0 => {
                    let (s, b) = ctaflow_server(&dir);
                    (s, format!("{b}/dicomweb/studies"))
                }
                _ => {
                    let (s, b) = orthanc_server(&dir);
                    (s, format!("{b}/dicom-web/studies"))
                }
            };
            let label = format!("round {round} {name:8}");
            let secs = measure(server, &dir, &label, mb, || post(&url, &stow, body, false));
            rates[k].push(mb / secs);
        }
    }
    let median = |v: &mut Vec<f64>| {
        v.sort_by(f64::total_cmp);
        v[v.len() / 2]
    };
    let (c, o) = (median(&mut rates[0].clone()), median(&mut rates[1].clone()));
    println!(
        "median: ctaflow {c:.0} MB/s, Orthanc {o:.0} MB/s: {:.2}x",
        c / o
    );
}

/// The study sent by `storescu` (one association, every file) to the DIMSE
/// listener.
fn dimse(root: &Path, study: &Path, mb: f64) {
    let data = root.join("data-dimse");
    let _ = std::fs::remove_dir_all(&data);
    let port = 19_000 + (std::process::id() % 1000) as u16;
    let mut server = Command::new(env!("CARGO_BIN_EXE_ctaflow"))
        .args(["serve", "--workers", "0", "--listen", "127.0.0.1:0"])
        .arg("--dicom-listen")
        .arg(format!("127.0.0.1:{port}"))
        .arg("--data-dir")
        .arg(&data)
        .env("RUST_LOG", "warn")
        .stderr(Stdio::null())
        .spawn()
        .expect("server");
    for _ in 0..100 {
        if std::net::TcpStream::connect(("127.0.0.1", port)).is_ok() {
            break;
        }
        std::thread::sleep(std::time::Duration::from_millis(100));
    }
    let idle = vm_hwm_kb(server.id());
    let start = Instant::now();
    let out = Command::new("storescu")
        .args(["-aet", "BENCH", "-aec", "CTAFLOW", "+sd"])
        .arg("127.0.0.1")
        .arg(port.to_string())
        .arg(study)
        .output()
        .expect("storescu");
    let secs = start.elapsed().as_secs_f64();
    let peak = vm_hwm_kb(server.id());
    println!(
        "DIMSE    storescu {}: {secs:.1} s, {:.0} MB/s; server VmHWM {:.0} MB (idle {:.0} MB)",
        if out.status.success() { "ok" } else { "FAILED" },
        mb / secs,
        peak as f64 / 1024.0,
        idle as f64 / 1024.0
    );
    let _ = server.kill();
    let _ = server.wait();
    let _ = std::fs::remove_dir_all(&data);
}
