use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Result;
use clap::{Parser, Subcommand};

use ctaflow::cli;
use ctaflow::engine;

#[derive(Parser)]
#[command(
    name = "ctaflow",
    version,
    about = "Pulsatile aortic blood flow from ECG-gated (4D) CT angiography"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Reconstruct the flow from an area table (JSON, or CSV with --heart-rate).
    Analyze {
        /// Area table file (design.md section 3), or - for standard input.
        #[arg(long, value_name = "TABLE")]
        areas: PathBuf,
        /// Heart rate in beats per minute (required for CSV tables; overrides a JSON table's).
        #[arg(long, value_name = "BPM")]
        heart_rate: Option<f64>,
        /// Analysis options as JSON; every field optional.
        #[arg(long, value_name = "OPTIONS.json")]
        options: Option<PathBuf>,
        /// Write the result here instead of standard output.
        #[arg(long, value_name = "RESULT.json")]
        output: Option<PathBuf>,
    },
}

fn run(cli: Cli) -> Result<()> {
    match cli.command {
        Command::Analyze {
            areas,
            heart_rate,
            options,
            output,
        } => {
            let source = areas.display().to_string();
            let table = cli::parse_area_table(&cli::read_input(&areas)?, &source, heart_rate)?;
            let options = match options {
                Some(p) => cli::parse_options(&cli::read_input(&p)?, &p.display().to_string())?,
                None => engine::AnalysisOptions::default(),
            };
            let result = engine::reconstruct(&table, &options)?;
            if let Some(reason) = &result.reason {
                eprintln!("ctaflow: no answer: {reason}");
            }
            cli::write_json(&result, output.as_deref())
        }
    }
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    match run(cli) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::from(2)
        }
    }
}
