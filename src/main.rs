use std::io::Write;
use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{Context, Result};
use clap::{Parser, Subcommand};

use ctaflow::cli;
use ctaflow::engine;
use ctaflow::engine::window::WindowShape;
use ctaflow::phantom::render::RenderSpec;
use ctaflow::phantom::tube::{InflowShape, PhantomSpec};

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
    /// Run the HTTP analysis service.
    Serve(Box<ctaflow::service::config::ServeConfig>),
    /// Exit 0 when a running server answers GET /healthz (for container health checks).
    Healthcheck {
        #[arg(
            long,
            env = "CTAFLOW_HEALTHCHECK_URL",
            default_value = "http://127.0.0.1:8080/healthz"
        )]
        url: String,
    },
    /// Reconstruct the flow from an area table (JSON, or CSV with --heart-rate),
    /// or from a 4D CT study (a directory of DICOM files, or a zip of them):
    /// the aorta is segmented, its areas measured, then the flow analysed.
    Analyze(AnalyzeArgs),
    /// Write a phantom area table with a known answer (a reflecting elastic tube).
    ///
    /// With --dicom DIR, also render the same phantom as a 4D CTA study: a
    /// contrast-filled lumen of the table's cross-sections around a straight
    /// centerline (tilted by --tilt-deg from the z axis, in the x-z plane),
    /// a spine-like bone disc and a second vessel, with partial volume, blur
    /// and noise; axial slices every 1 mm, 10 mm beyond both ends of the
    /// segment, one DICOM series per phase. Standard error then gives the
    /// seed point (the centerline at the heart end, inside the lumen) and
    /// the centerline's direction, in patient coordinates (LPS, mm).
    Phantom(PhantomArgs),
    /// Before the scan: the precision a CT protocol will give (the robust
    /// method's on a model vessel with the published inflow), the chance of
    /// a "measured" verdict, and which single change helps most.
    Plan(PlanArgs),
}

// The arguments of `ctaflow plan` (its help is the variant's).
#[derive(clap::Args)]
struct PlanArgs {
    /// Segment of descending aorta covered, cm.
    #[arg(
        long,
        value_name = "CM",
        required_unless_present = "study",
        allow_negative_numbers = true
    )]
    length_cm: Option<f64>,
    /// Cardiac phases reconstructed over the R-R interval.
    #[arg(long, required_unless_present = "study", allow_negative_numbers = true)]
    phases: Option<usize>,
    /// The scanner's temporal window (full width at half maximum), s.
    #[arg(
        long,
        value_name = "S",
        required_unless_present = "study",
        allow_negative_numbers = true
    )]
    temporal_window_s: Option<f64>,
    #[arg(long, value_name = "MM", default_value_t = 1.0)]
    slice_thickness_mm: f64,
    #[arg(long, value_name = "MM", default_value_t = 1.0)]
    slice_spacing_mm: f64,
    #[arg(long, value_name = "MM", default_value_t = 0.7)]
    pixel_mm: f64,
    /// Image noise in the aorta (standard deviation per pixel), HU.
    #[arg(
        long,
        value_name = "HU",
        required_unless_present = "study",
        allow_negative_numbers = true
    )]
    noise_hu: Option<f64>,
    #[arg(long, value_name = "BPM", default_value_t = 60.0)]
    heart_rate: f64,
    /// Wave speed to plan for, m/s: one (5) or a range (4-12).
    #[arg(long, value_name = "M_S", default_value = "4-12", value_parser = cli::parse_wave_speeds)]
    wave_speed: ctaflow::plan::WaveSpeeds,
    /// Contrast in the lumen, HU.
    #[arg(long, value_name = "HU", default_value_t = 350.0)]
    lumen_hu: f64,
    /// A stored study (a directory, searched recursively, or a zip of DICOM
    /// files) whose protocol is read from its DICOM and images instead of
    /// the flags (as GET /v1/studies/{uid}/plan reads it).
    #[arg(long, value_name = "DIR_OR_ZIP", conflicts_with_all = ["length_cm", "phases", "temporal_window_s", "noise_hu"])]
    study: Option<PathBuf>,
    /// Print the plan as JSON (the body of POST /v1/plan's answer; with
    /// --study, of GET /v1/studies/{uid}/plan's).
    #[arg(long)]
    json: bool,
}

// The arguments of `ctaflow analyze` (its help is the variant's).
#[derive(clap::Args)]
struct AnalyzeArgs {
    /// Area table file (docs/method.md section 3), or - for standard input.
    #[arg(
        long,
        value_name = "TABLE",
        required_unless_present = "study",
        conflicts_with = "study"
    )]
    areas: Option<PathBuf>,
    /// A study: a directory (searched recursively) or a zip of DICOM files.
    #[arg(long, value_name = "DIR_OR_ZIP")]
    study: Option<PathBuf>,
    /// With --study: a point inside the descending aorta, patient mm (found automatically otherwise).
    #[arg(long, value_name = "X,Y,Z", value_parser = cli::parse_point, allow_hyphen_values = true)]
    seed: Option<[f64; 3]>,
    /// With --study: where the segment starts, patient mm (by default 1 cm below where the aorta followed upwards stops).
    #[arg(long, value_name = "X,Y,Z", value_parser = cli::parse_point, allow_hyphen_values = true)]
    segment_start: Option<[f64; 3]>,
    /// With --study: the longest segment, cm (by default as far as the aorta can be followed, at most 40).
    #[arg(long, value_name = "CM")]
    segment_length: Option<f64>,
    /// Heart rate in beats per minute (required for CSV tables; overrides a JSON table's).
    #[arg(long, value_name = "BPM")]
    heart_rate: Option<f64>,
    /// Analysis options as JSON; every field optional.
    #[arg(long, value_name = "OPTIONS.json")]
    options: Option<PathBuf>,
    /// Write the result here instead of standard output.
    #[arg(long, value_name = "RESULT.json")]
    output: Option<PathBuf>,
}

// The arguments of `ctaflow phantom` (its help is the variant's).
#[derive(clap::Args)]
struct PhantomArgs {
    /// Pulse-wave velocity of the tube, m/s.
    #[arg(long, default_value_t = 5.0)]
    wave_speed: f64,
    /// Outlet reflection coefficient, in [0, 1).
    #[arg(long, default_value_t = 0.5)]
    reflection: f64,
    #[arg(long, default_value_t = 60.0, value_name = "BPM")]
    heart_rate: f64,
    /// Mean lumen area, cm².
    #[arg(long, default_value_t = 4.0)]
    area: f64,
    /// Mean flow, cm³/s.
    #[arg(long, default_value_t = 80.0)]
    mean_flow: f64,
    /// Inflow waveform.
    #[arg(long, value_enum, default_value_t = InflowArg::Harmonic)]
    inflow: InflowArg,
    /// Cardiac phases sampled over the R-R interval.
    #[arg(long, default_value_t = 20)]
    phases: usize,
    /// Slice spacing along the centerline, mm.
    #[arg(long, default_value_t = 1.0)]
    spacing_mm: f64,
    /// Segment length, cm.
    #[arg(long, default_value_t = 10.0)]
    length_cm: f64,
    /// Standard deviation of white noise on every area, cm².
    #[arg(long, default_value_t = 0.0)]
    noise: f64,
    /// Seed of the noise (on the areas, and in the images with --dicom).
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// The scanner's temporal window each phase is seen through, seconds
    /// (full width at half maximum; 0: instantaneous samples). With
    /// --dicom the study records it in its acquisition timing.
    #[arg(long, default_value_t = 0.0, value_name = "SECONDS")]
    temporal_window_s: f64,
    /// The window's profile: box, or a smooth (Hann) one of the same width.
    #[arg(long, value_enum, default_value_t = ShapeArg::Box)]
    window_shape: ShapeArg,
    /// Write the area table here instead of standard output.
    #[arg(long, value_name = "TABLE.json")]
    output: Option<PathBuf>,
    /// Also write the true alpha and inlet flow Q(t).
    #[arg(long, value_name = "TRUTH.json")]
    truth: Option<PathBuf>,
    /// Also render the phantom as a 4D CTA study into this directory (DICOM, one series per phase).
    #[arg(long, value_name = "DIR")]
    dicom: Option<PathBuf>,
    /// Tilt of the centerline from the z axis, degrees (with --dicom).
    #[arg(long, default_value_t = RenderSpec::default().tilt_deg, allow_negative_numbers = true)]
    tilt_deg: f64,
    /// Standard deviation of the image noise, HU (with --dicom).
    #[arg(long, default_value_t = RenderSpec::default().noise_hu)]
    noise_hu: f64,
    /// Image rows (with --dicom; 0.7 mm pixels).
    #[arg(long, default_value_t = RenderSpec::default().rows)]
    rows: u32,
    /// Image columns (with --dicom; 0.7 mm pixels).
    #[arg(long, default_value_t = RenderSpec::default().columns)]
    columns: u32,
    /// With --dicom, render the anatomical phantom instead (aortic wall,
    /// fat, lung, spine, plaques, branches, motion, a curved and tilted
    /// centerline, pixel model): a JSON object of its settings, each
    /// optional (docs/api.md, "Phantoms"). Its own fields replace --tilt-deg,
    /// --noise-hu, --rows, --columns and the image seed.
    #[arg(long, value_name = "SPEC.json", requires = "dicom",
          conflicts_with_all = ["tilt_deg", "noise_hu", "rows", "columns"])]
    anatomy: Option<PathBuf>,
}

#[derive(Clone, Copy, clap::ValueEnum)]
enum InflowArg {
    Harmonic,
    Physiological,
}

#[derive(Clone, Copy, clap::ValueEnum)]
enum ShapeArg {
    Box,
    Hann,
}

/// Exit codes of `analyze` by verdict (docs/api.md, "Analyze, the verdict and exit codes"); 2 is an error.
const EXIT_BOUNDED_BY_PRIORS: u8 = 3;
const EXIT_NOT_MEASURABLE: u8 = 4;

/// What a finished command leaves to say.
enum Done {
    Quiet,
    /// An analysis and its verdict.
    Analysed(Option<Box<engine::verdict::Verdict>>),
}

fn run(cli: Cli) -> Result<Done> {
    match cli.command {
        Command::Healthcheck { url } => cli::healthcheck(&url).map(|()| Done::Quiet),
        Command::Serve(config) => {
            let runtime =
                tokio::runtime::Runtime::new().context("cannot start the async runtime")?;
            runtime
                .block_on(ctaflow::service::serve(*config))
                .map(|()| Done::Quiet)
        }
        Command::Analyze(args) => analyze(args),
        Command::Phantom(args) => phantom(args),
        Command::Plan(args) => plan(args).map(|()| Done::Quiet),
    }
}

fn plan(args: PlanArgs) -> Result<()> {
    if let Some(study) = &args.study {
        return plan_study(study, args.json);
    }
    let (Some(length_cm), Some(phases), Some(temporal_window_s), Some(noise_hu)) = (
        args.length_cm,
        args.phases,
        args.temporal_window_s,
        args.noise_hu,
    ) else {
        anyhow::bail!(
            "give --length-cm, --phases, --temporal-window-s and --noise-hu, or --study DIR_OR_ZIP"
        );
    };
    let protocol = ctaflow::plan::Protocol {
        length_cm,
        phases,
        temporal_window_s,
        slice_thickness_mm: args.slice_thickness_mm,
        slice_spacing_mm: args.slice_spacing_mm,
        pixel_mm: args.pixel_mm,
        noise_hu,
        heart_rate_bpm: args.heart_rate,
        wave_speed_m_s: args.wave_speed,
        lumen_hu: args.lumen_hu,
    };
    let plan = ctaflow::plan::plan(&protocol).map_err(cli::plan_error)?;
    if args.json {
        return cli::write_json(&plan, None);
    }
    let mut out = std::io::stdout().lock();
    writeln!(out, "{}", cli::plan_text(&plan)).context("cannot write the plan to standard output")
}

/// `ctaflow plan --study`: the protocol read from the study, and its plan.
fn plan_study(study: &std::path::Path, json: bool) -> Result<()> {
    let (instances, _temp) = cli::read_study(study)?;
    let planned =
        ctaflow::pipeline::protocol::plan_instances(instances).map_err(cli::study_plan_error)?;
    if json {
        return cli::write_json(&planned, None);
    }
    let mut out = std::io::stdout().lock();
    let mut text = cli::plan_text(&planned.plan);
    for (field, from) in &planned.read_from {
        text.push_str(&format!("\n{field}: {from}"));
    }
    writeln!(out, "{text}").context("cannot write the plan to standard output")
}

fn analyze(args: AnalyzeArgs) -> Result<Done> {
    let options = match &args.options {
        Some(p) => cli::parse_options(&cli::read_input(p)?, &p.display().to_string())?,
        None => engine::AnalysisOptions::default(),
    };
    if let Some(dir) = &args.study {
        let request = ctaflow::pipeline::StudyRequest {
            seed_mm: args.seed,
            segment: Some(ctaflow::pipeline::SegmentSpec {
                start_mm: args.segment_start,
                length_cm: args.segment_length,
            }),
            heart_rate_bpm: args.heart_rate,
            options,
        };
        request.validate()?;
        let (instances, _temp) = cli::read_study(dir)?;
        let out = ctaflow::pipeline::analyze_study(&request, instances, &|_, stage| {
            eprintln!("ctaflow: {stage}");
            true
        })?;
        if let Some(reason) = &out.reconstruction.reason
            && out.reconstruction.status != engine::Status::NotRun
        {
            eprintln!("ctaflow: no answer: {reason}");
        }
        cli::write_json(&out.document, args.output.as_deref())?;
        return Ok(Done::Analysed(
            out.reconstruction.verdict.clone().map(Box::new),
        ));
    }
    let Some(areas) = &args.areas else {
        anyhow::bail!("give --areas TABLE or --study DIR_OR_ZIP");
    };
    let source = areas.display().to_string();
    let table = cli::parse_area_table(&cli::read_input(areas)?, &source, args.heart_rate)?;
    let result = engine::reconstruct(&table, &options)?;
    // With method = "robust" the paper's method is not run: not a failure.
    if let Some(reason) = &result.reason
        && result.status != engine::Status::NotRun
    {
        eprintln!("ctaflow: no answer: {reason}");
    }
    cli::write_json(&result, args.output.as_deref())?;
    Ok(Done::Analysed(result.verdict.map(Box::new)))
}

fn phantom(args: PhantomArgs) -> Result<Done> {
    let PhantomArgs {
        wave_speed,
        reflection,
        heart_rate,
        area,
        mean_flow,
        inflow,
        phases,
        spacing_mm,
        length_cm,
        noise,
        seed,
        temporal_window_s,
        window_shape,
        output,
        truth,
        dicom,
        tilt_deg,
        noise_hu,
        rows,
        columns,
        anatomy,
    } = args;
    let spec = PhantomSpec {
        wave_speed_cm_s: wave_speed * 100.0,
        reflection,
        heart_rate_bpm: heart_rate,
        mean_area_cm2: area,
        mean_flow_cm3_s: mean_flow,
        inflow: match inflow {
            InflowArg::Harmonic => InflowShape::Harmonic,
            InflowArg::Physiological => InflowShape::Physiological,
        },
        phases,
        spacing_cm: spacing_mm / 10.0,
        segment_length_cm: length_cm,
        noise_cm2: noise,
        seed,
        temporal_window_s,
        window_shape: match window_shape {
            ShapeArg::Box => WindowShape::Box,
            ShapeArg::Hann => WindowShape::Hann,
        },
    };
    let render = RenderSpec {
        tilt_deg,
        noise_hu,
        rows,
        columns,
        seed,
        ..RenderSpec::default()
    };
    let anatomy = anatomy.map(|p| cli::read_anatomy_spec(&p)).transpose()?;
    if dicom.is_some() && anatomy.is_none() {
        render.validate().context("cannot render the phantom")?;
    }
    let phantom = spec.build().context("cannot build the phantom")?;
    match (dicom, anatomy) {
        (Some(dir), Some(a)) => cli::write_anatomy_study(&a, &phantom.table, &dir)?,
        (Some(dir), None) => cli::write_rendered_study(&render, &phantom.table, &dir)?,
        _ => {}
    }
    if let Some(p) = truth {
        cli::write_json(&phantom.truth, Some(&p))?;
    }
    cli::write_json(&phantom.table, output.as_deref()).map(|()| Done::Quiet)
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    match run(cli) {
        Ok(Done::Quiet | Done::Analysed(None)) => ExitCode::SUCCESS,
        Ok(Done::Analysed(Some(v))) => {
            // After the JSON: one line for whoever watches the terminal.
            eprintln!("ctaflow: {}", v.headline);
            match v.verdict {
                engine::verdict::VerdictKind::Measured => ExitCode::SUCCESS,
                engine::verdict::VerdictKind::BoundedByPriors => {
                    ExitCode::from(EXIT_BOUNDED_BY_PRIORS)
                }
                engine::verdict::VerdictKind::NotMeasurable => ExitCode::from(EXIT_NOT_MEASURABLE),
            }
        }
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::from(2)
        }
    }
}
