//! Command-line helpers shared by the subcommands: reading area tables and
//! options from files, writing results.

use std::path::Path;

use anyhow::{Context, Result, bail};

use crate::engine::{AnalysisOptions, AreaTable};
use crate::imaging::render::{RenderSpec, Renderer};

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

/// An area table from JSON (design.md section 3) or CSV rows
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
        None => {
            println!("{text}");
            Ok(())
        }
    }
}

/// Renders the phantom table as a DICOM study into `dir` and says on
/// standard error what was written and where the lumen is.
pub fn write_rendered_study(spec: &RenderSpec, table: &AreaTable, dir: &Path) -> Result<()> {
    let renderer = Renderer::new(spec, table).context("cannot render the phantom")?;
    let paths = renderer
        .write_study(dir)
        .with_context(|| format!("cannot write the study into {}", dir.display()))?;
    let [x, y, z] = renderer.seed_mm();
    let [dx, dy, dz] = renderer.direction();
    eprintln!(
        "wrote {} DICOM files to {}: {} phases x {} slices of {}x{} at {} mm, {} mm apart; \
         seed point ({x:.2}, {y:.2}, {z:.2}) mm, centerline direction ({dx:.4}, {dy:.4}, {dz:.4})",
        paths.len(),
        dir.display(),
        renderer.phases(),
        renderer.slices(),
        spec.rows,
        spec.columns,
        spec.pixel_spacing_mm,
        spec.slice_spacing_mm,
    );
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
