//! Command-line helpers shared by the subcommands: reading area tables and
//! options from files, writing results.

use std::io::Write;
use std::path::Path;

use anyhow::{Context, Result, bail};

use crate::engine::{AnalysisOptions, AreaTable};
use crate::phantom::anatomy::{Anatomy, AnatomySpec};
use crate::phantom::render::{RenderSpec, Renderer};

/// Reads a file, or standard input for "-".
pub fn read_input(path: &Path) -> Result<String> {
    if path.as_os_str() == "-" {
        let mut s = String::new();
        std::io::Read::read_to_string(&mut std::io::stdin(), &mut s)
            .context("cannot read standard input")?;
        Ok(s)
    } else {
        std::fs::read_to_string(path).with_context(|| format!("cannot read {}", path.display()))
    }
}

/// An area table from JSON (docs/method.md section 3) or CSV rows
/// `phase,position_cm,area_cm2` (then the heart rate must be given).
pub fn parse_area_table(
    text: &str,
    source: &str,
    heart_rate_bpm: Option<f64>,
) -> Result<AreaTable> {
    let looks_json = text.trim_start().starts_with('{');
    let table = if looks_json {
        let mut table: AreaTable = serde_json::from_str(text)
            .with_context(|| format!("{source} is not a valid area table"))?;
        if let Some(hr) = heart_rate_bpm {
            table.heart_rate_bpm = hr;
        }
        table
    } else {
        let Some(hr) = heart_rate_bpm else {
            bail!("{source} is a CSV area table: give the heart rate with --heart-rate BPM");
        };
        AreaTable::from_csv(text, hr)
            .with_context(|| format!("{source} is not a valid CSV area table"))?
    };
    table
        .validate()
        .with_context(|| format!("{source} is not a valid area table"))?;
    Ok(table)
}

pub fn parse_options(text: &str, source: &str) -> Result<AnalysisOptions> {
    let options: AnalysisOptions = serde_json::from_str(text)
        .with_context(|| format!("{source} is not a valid options file"))?;
    options
        .validate()
        .with_context(|| format!("{source} is not a valid options file"))?;
    Ok(options)
}

/// Writes `value` as pretty JSON to `path`, or to standard output.
pub fn write_json(value: &impl serde::Serialize, path: Option<&Path>) -> Result<()> {
    let text = serde_json::to_string_pretty(value).context("cannot encode the result as JSON")?;
    match path {
        Some(p) => {
            std::fs::write(p, text + "\n").with_context(|| format!("cannot write {}", p.display()))
        }
        // A closed pipe (`| head`) is an error to report, not a panic.
        None => writeln!(std::io::stdout().lock(), "{text}")
            .context("cannot write the result to standard output"),
    }
}

/// Renders the phantom table as a DICOM study into `dir` and says on
/// standard error what was written and where the lumen is.
pub fn write_rendered_study(spec: &RenderSpec, table: &AreaTable, dir: &Path) -> Result<()> {
    let renderer = Renderer::new(spec, table).context("cannot render the phantom")?;
    let paths = renderer
        .write_study(dir)
        .with_context(|| format!("cannot write the study into {}", dir.display()))?;
    let written = Written {
        files: paths.len(),
        dir,
        phases: renderer.phases(),
        slices: renderer.slices(),
        size: [spec.rows, spec.columns],
        spacing_mm: [spec.pixel_spacing_mm, spec.slice_spacing_mm],
        seed_mm: renderer.seed_mm(),
        direction: renderer.direction(),
    };
    eprintln!("{}", written.say());
    Ok(())
}

/// What a phantom writer wrote, said on standard error (the tests read
/// the seed point from it).
struct Written<'a> {
    files: usize,
    dir: &'a Path,
    phases: usize,
    slices: usize,
    size: [u32; 2],
    spacing_mm: [f64; 2],
    seed_mm: [f64; 3],
    /// The centerline's direction at the start of the stack.
    direction: [f64; 3],
}

impl Written<'_> {
    fn say(&self) -> String {
        let [x, y, z] = self.seed_mm;
        let [dx, dy, dz] = self.direction;
        format!(
            "wrote {} DICOM files to {}: {} phases x {} slices of {}x{} at {} mm, {} mm apart; \
             seed point ({x:.2}, {y:.2}, {z:.2}) mm, centerline direction ({dx:.4}, {dy:.4}, {dz:.4})",
            self.files,
            self.dir.display(),
            self.phases,
            self.slices,
            self.size[0],
            self.size[1],
            self.spacing_mm[0],
            self.spacing_mm[1],
        )
    }
}

/// The anatomical phantom's settings from a JSON file; an unknown field or
/// a bad value is named, and the values are checked before any rendering.
pub fn read_anatomy_spec(path: &Path) -> Result<AnatomySpec> {
    let text = read_input(path)?;
    let spec: AnatomySpec = serde_json::from_str(&text)
        .with_context(|| format!("{}: not an anatomy phantom's settings", path.display()))?;
    spec.validate()
        .with_context(|| format!("{}: cannot render this anatomy", path.display()))?;
    Ok(spec)
}

/// Renders `table` as the anatomical phantom into `dir` and says where the
/// seed point is, as [`write_rendered_study`] does.
pub fn write_anatomy_study(spec: &AnatomySpec, table: &AreaTable, dir: &Path) -> Result<()> {
    let anatomy = Anatomy::new(spec, table).context("cannot render the anatomy phantom")?;
    let paths = anatomy
        .write_study(dir)
        .with_context(|| format!("cannot write the study into {}", dir.display()))?;
    let (a, b) = (anatomy.centerline_mm(0.0), anatomy.centerline_mm(1.0));
    let d = [b[0] - a[0], b[1] - a[1], b[2] - a[2]];
    let n = d.iter().map(|v| v * v).sum::<f64>().sqrt();
    let written = Written {
        files: paths.len(),
        dir,
        phases: table.phases.len(),
        slices: anatomy.slices(),
        size: [spec.rows, spec.columns],
        spacing_mm: [spec.pixel_spacing_mm, spec.slice_spacing_mm],
        seed_mm: anatomy.seed_mm(),
        direction: d.map(|v| v / n),
    };
    eprintln!("{}", written.say());
    Ok(())
}

/// GET `url` (plain http) and succeed on a 200 answer within 5 s.
pub fn healthcheck(url: &str) -> Result<()> {
    use std::io::{Read, Write};
    let rest = url
        .strip_prefix("http://")
        .with_context(|| format!("{url}: only http:// URLs are supported"))?;
    let (host, path) = rest
        .split_once('/')
        .map_or((rest, "/".to_owned()), |(h, p)| (h, format!("/{p}")));
    let addr = std::net::ToSocketAddrs::to_socket_addrs(host)
        .with_context(|| format!("cannot resolve {host}"))?
        .next()
        .with_context(|| format!("cannot resolve {host}"))?;
    let timeout = std::time::Duration::from_secs(5);
    let mut stream = std::net::TcpStream::connect_timeout(&addr, timeout)
        .with_context(|| format!("cannot connect to {host}"))?;
    stream.set_read_timeout(Some(timeout))?;
    write!(
        stream,
        "GET {path} HTTP/1.1\r\nHost: {host}\r\nConnection: close\r\n\r\n"
    )?;
    let mut head = [0u8; 64];
    let n = stream.read(&mut head)?;
    let line = String::from_utf8_lossy(&head[..n]);
    if line.starts_with("HTTP/1.1 200") || line.starts_with("HTTP/1.0 200") {
        Ok(())
    } else {
        bail!("{url} answered: {}", line.lines().next().unwrap_or(""))
    }
}

/// A study's instances and the file each is in.
pub type StudyFiles = Vec<(crate::imaging::InstanceMeta, std::path::PathBuf)>;

/// Most entries and expanded bytes of a study zip read by the CLI.
const ZIP_MAX_ENTRIES: usize = 100_000;
const ZIP_MAX_BYTES: u64 = 16 << 30;

/// A study's instances from a directory (searched recursively) or a zip
/// (expanded into a temporary directory, returned to keep it alive). Files
/// that are not usable DICOM are reported on standard error and skipped;
/// with several studies, the largest is taken.
pub fn read_study(path: &Path) -> Result<(StudyFiles, Option<tempfile::TempDir>)> {
    let mut files = Vec::new();
    let mut temp = None;
    if path.is_dir() {
        collect_files(path, &mut files)?;
    } else {
        let dir = tempfile::tempdir().context("cannot create a temporary directory")?;
        expand_zip(path, dir.path(), &mut files)?;
        temp = Some(dir);
    }
    let mut by_study: std::collections::BTreeMap<String, Vec<_>> = Default::default();
    let mut refused = 0;
    for f in files {
        match crate::imaging::read_instance(&f) {
            Ok(m) => by_study
                .entry(m.study_uid.clone())
                .or_default()
                .push((m, f)),
            Err(e) => {
                refused += 1;
                eprintln!("ctaflow: skipped {}: {e}", f.display());
            }
        }
    }
    if by_study.is_empty() {
        bail!(
            "{}: no readable DICOM instances ({refused} files refused)",
            path.display()
        );
    }
    if by_study.len() > 1 {
        eprintln!(
            "ctaflow: {} studies in {}; analysing the one with the most instances",
            by_study.len(),
            path.display()
        );
    }
    let (_, instances) = by_study
        .into_iter()
        .max_by_key(|(_, v)| v.len())
        .context("no study")?;
    Ok((instances, temp))
}

fn collect_files(dir: &Path, out: &mut Vec<std::path::PathBuf>) -> Result<()> {
    let entries =
        std::fs::read_dir(dir).with_context(|| format!("cannot read {}", dir.display()))?;
    for e in entries {
        let p = e
            .with_context(|| format!("cannot read {}", dir.display()))?
            .path();
        if p.is_dir() {
            collect_files(&p, out)?;
        } else if p.file_name().is_some_and(|n| n != "DICOMDIR") {
            out.push(p);
        }
    }
    out.sort();
    Ok(())
}

fn expand_zip(path: &Path, dir: &Path, out: &mut Vec<std::path::PathBuf>) -> Result<()> {
    use std::io::Read;
    let file =
        std::fs::File::open(path).with_context(|| format!("cannot open {}", path.display()))?;
    let mut za = zip::ZipArchive::new(file).with_context(|| {
        format!(
            "{} is neither a directory nor a readable zip",
            path.display()
        )
    })?;
    if za.len() > ZIP_MAX_ENTRIES {
        bail!(
            "{}: {} entries; at most {ZIP_MAX_ENTRIES} are read",
            path.display(),
            za.len()
        );
    }
    let mut left = ZIP_MAX_BYTES;
    for i in 0..za.len() {
        let mut entry = za
            .by_index(i)
            .with_context(|| format!("{}: entry {i}", path.display()))?;
        if entry.is_dir() {
            continue;
        }
        let dest = dir.join(format!("{i:06}.dcm"));
        let mut f = std::fs::File::create(&dest)
            .with_context(|| format!("cannot write {}", dest.display()))?;
        let n = std::io::copy(&mut (&mut entry).take(left + 1), &mut f)
            .with_context(|| format!("{}: entry {i} is corrupt", path.display()))?;
        if n > left {
            bail!("{} expands beyond {ZIP_MAX_BYTES} bytes", path.display());
        }
        left -= n;
        out.push(dest);
    }
    Ok(())
}

/// Why a point given on the command line is not one.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum PointError {
    #[error("'{0}' is not x,y,z in mm")]
    NotNumbers(String),
    #[error("'{0}' is not three numbers x,y,z")]
    NotThree(String),
}

/// `x,y,z` in mm.
pub fn parse_point(text: &str) -> std::result::Result<[f64; 3], PointError> {
    let v: Vec<f64> = text
        .split(',')
        .map(|s| s.trim().parse::<f64>())
        .collect::<std::result::Result<_, _>>()
        .map_err(|_| PointError::NotNumbers(text.to_owned()))?;
    <[f64; 3]>::try_from(v.as_slice()).map_err(|_| PointError::NotThree(text.to_owned()))
}

/// `--wave-speed`: one speed (`5`) or a range (`4-12`), m/s.
pub fn parse_wave_speeds(s: &str) -> Result<crate::plan::WaveSpeeds, String> {
    let number = |v: &str| {
        v.trim()
            .parse::<f64>()
            .map_err(|_| format!("{v:?} is not a wave speed in m/s (give 5, or a range 4-12)"))
    };
    match s.split_once('-') {
        Some((a, b)) => Ok(crate::plan::WaveSpeeds::Range([number(a)?, number(b)?])),
        None => number(s).map(crate::plan::WaveSpeeds::One),
    }
}

/// A planner's refusal, naming the command-line flag of the field.
pub fn plan_error(e: crate::plan::PlanError) -> anyhow::Error {
    match e {
        crate::plan::PlanError::Input(i) => {
            let flag = match i.field.as_str() {
                "heart_rate_bpm" => "heart-rate".to_owned(),
                "wave_speed_m_s" => "wave-speed".to_owned(),
                f => f.replace('_', "-"),
            };
            anyhow::anyhow!("--{flag}: {}", i.message)
        }
        other => anyhow::anyhow!(other),
    }
}

/// A study's plan refused: the value the study does not give, named.
pub fn study_plan_error(e: crate::pipeline::protocol::StudyPlanError) -> anyhow::Error {
    match e {
        crate::pipeline::protocol::StudyPlanError::Input(i) => {
            anyhow::anyhow!("the study gives no {}: {}", i.field, i.message)
        }
        other => anyhow::anyhow!(other),
    }
}

/// The plan as a person reads it at a terminal.
pub fn plan_text(plan: &crate::plan::Plan) -> String {
    let mut out = plan.summary.clone();
    out.push_str("\n\nwave speed   SD of c   SD of pulsatile flow   P(measured)\n");
    for a in &plan.at_wave_speed {
        out.push_str(&format!(
            "{:>6.1} m/s   {:>6.1} %   {:>20.1} %   {:>10.0} %\n",
            a.wave_speed_m_s,
            100.0 * a.wave_speed_sd,
            100.0 * a.pulsatile_flow_sd,
            100.0 * a.probability_measured
        ));
    }
    out.push_str(&format!(
        "\nareas: {:.4} cm² per slice and phase, {:.4} cm² per position, correlated over {:.0} mm; floor F {:.1} % above harmonic {}",
        plan.errors.slice_sd_cm2,
        plan.errors.area_error_sd_cm2,
        plan.errors.error_correlation_mm,
        100.0 * plan.floor,
        plan.resolved_harmonics
    ));
    out
}
