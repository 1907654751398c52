//! What a report says, taken once from a stored result: the verdict, the
//! key numbers of each method with their units and whether each is measured
//! or comes from a prior, and where the segment lay. The SR and the PDF are
//! both drawn from this, so they cannot disagree.

use serde_json::Value;

use crate::engine::result::{Reconstruction, Status};

/// Where a number comes from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Source {
    /// Determined by the data.
    Measured,
    /// Set by a prior or by the bounds (the cardiac-output bounds, a given
    /// cardiac output), not by the data.
    Prior,
    /// Computed, but the data do not identify it (the method says so).
    NotIdentified,
    /// The pulsatile part measured, on the mean flow of the prior (a peak flow).
    PulsatileMeasured,
}

impl Source {
    pub fn label(self) -> &'static str {
        match self {
            Self::Measured => "measured",
            Self::Prior => "from prior",
            Self::NotIdentified => "not identified",
            Self::PulsatileMeasured => "pulsatile part measured, mean from prior",
        }
    }
}

/// A UCUM unit: its code and how people write it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Unit {
    pub ucum: &'static str,
    pub meaning: &'static str,
}

impl Unit {
    const fn new(ucum: &'static str, meaning: &'static str) -> Self {
        Self { ucum, meaning }
    }
}

pub const M_PER_S: Unit = Unit::new("m/s", "meter per second");
pub const ML: Unit = Unit::new("ml", "milliliter");
pub const L_PER_MIN: Unit = Unit::new("l/min", "liter per minute");
pub const ML_PER_S: Unit = Unit::new("ml/s", "milliliter per second");
pub const ALPHA: Unit = Unit::new("cm3/s2", "cubic centimeter per square second");

/// The quantities reported, in the order they are listed.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Quantity {
    PulseWaveVelocity,
    Alpha,
    StrokeVolume,
    CardiacOutput,
    MeanFlow,
    PeakFlow,
}

impl Quantity {
    pub fn label(self) -> &'static str {
        match self {
            Self::PulseWaveVelocity => "Pulse wave velocity",
            Self::Alpha => "Wall stiffness alpha",
            Self::StrokeVolume => "Stroke volume",
            Self::CardiacOutput => "Cardiac output",
            Self::MeanFlow => "Mean flow",
            Self::PeakFlow => "Peak flow",
        }
    }

    pub fn unit(self) -> Unit {
        match self {
            Self::PulseWaveVelocity => M_PER_S,
            Self::Alpha => ALPHA,
            Self::StrokeVolume => ML,
            Self::CardiacOutput => L_PER_MIN,
            Self::MeanFlow | Self::PeakFlow => ML_PER_S,
        }
    }
}

#[derive(Debug, Clone, PartialEq)]
pub struct Measurement {
    pub quantity: Quantity,
    /// In [`Quantity::unit`].
    pub value: f64,
    /// The 90 % interval (an end None where open), where the method gives one.
    pub ci90: Option<[Option<f64>; 2]>,
    pub source: Source,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Method {
    /// The paper's block method (Riccati consistency).
    Paper,
    /// The robust estimator (two-wave fit and momentum balance).
    Robust,
}

impl Method {
    pub fn label(self) -> &'static str {
        match self {
            Self::Paper => "Block method (Riccati consistency)",
            Self::Robust => "Robust method (two-wave fit, momentum balance)",
        }
    }
}

#[derive(Debug, Clone, PartialEq)]
pub struct MethodFindings {
    pub method: Method,
    /// Whether the method says the data identify its wave speed.
    pub identified: bool,
    pub measurements: Vec<Measurement>,
    /// Why it has no numbers, when it has none.
    pub note: Option<String>,
}

/// Where the verdict came from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum VerdictOrigin {
    /// The result's own `verdict` field.
    Result,
    /// Derived here from `status` and the methods' identification.
    Derived,
}

#[derive(Debug, Clone, PartialEq)]
pub struct Verdict {
    /// `measured`, `bounded_by_priors` or `not_measurable`.
    pub code: String,
    /// One sentence a clinician can read.
    pub headline: String,
    /// Why, in sentences (the result's verdict reasons; empty when derived).
    pub reasons: Vec<String>,
    pub origin: VerdictOrigin,
}

impl Verdict {
    pub fn label(&self) -> &str {
        match self.code.as_str() {
            "measured" => "Measured",
            "bounded_by_priors" => "Bounded by priors",
            "not_measurable" => "Not measurable",
            other => other,
        }
    }
}

/// Where the analysed segment lay (study analyses).
#[derive(Debug, Clone, PartialEq)]
pub struct Segment {
    pub length_cm: f64,
    pub start_mm: Option<[f64; 3]>,
    pub end_mm: Option<[f64; 3]>,
    pub seed_mm: Option<[f64; 3]>,
    pub seed_source: Option<String>,
}

#[derive(Debug, Clone, PartialEq)]
pub struct Findings {
    pub verdict: Verdict,
    /// The verdict's figures (each with its interval and basis) and the
    /// robust flow's times of peak and minimum, for the summary; None for a
    /// result stored before verdicts had them.
    pub figures: Option<crate::engine::result::Figures>,
    pub flow: Option<crate::engine::flow_figures::RobustFlow>,
    pub methods: Vec<MethodFindings>,
    pub heart_rate_bpm: f64,
    pub period_s: f64,
    pub segment: Segment,
    pub warnings: Vec<String>,
}

fn point(v: &Value) -> Option<[f64; 3]> {
    let a = v.as_array()?;
    Some([
        a.first()?.as_f64()?,
        a.get(1)?.as_f64()?,
        a.get(2)?.as_f64()?,
    ])
}

fn finite(v: Option<f64>) -> Option<f64> {
    v.filter(|x| x.is_finite())
}

fn peak(values: Option<&Vec<f64>>) -> Option<f64> {
    finite(
        values?
            .iter()
            .copied()
            .filter(|v| v.is_finite())
            .reduce(f64::max),
    )
}

fn push(out: &mut Vec<Measurement>, quantity: Quantity, value: Option<f64>, source: Source) {
    if let Some(value) = finite(value) {
        out.push(Measurement {
            quantity,
            value,
            ci90: None,
            source,
        });
    }
}

/// Sets the interval of the last measurement pushed, if it is of `quantity`.
fn with_interval(out: &mut [Measurement], quantity: Quantity, ci90: [Option<f64>; 2]) {
    if let Some(m) = out.last_mut().filter(|m| m.quantity == quantity) {
        m.ci90 = Some(ci90);
    }
}

/// The pulse-wave velocity (from cm/s to m/s) and the wall stiffness alpha.
fn push_stiffness(
    out: &mut Vec<Measurement>,
    wave_speed_cm_s: Option<f64>,
    alpha: Option<f64>,
    source: Source,
) {
    push(
        out,
        Quantity::PulseWaveVelocity,
        wave_speed_cm_s.map(|c| c / 100.0),
        source,
    );
    push(out, Quantity::Alpha, alpha, source);
}

fn paper(r: &Reconstruction) -> MethodFindings {
    let identified = r.diagnostics.identified;
    let mut m = Vec::new();
    let note = match r.status {
        Status::Ok => None,
        Status::NotRun => Some("not run (options.method = \"robust\")".to_owned()),
        _ => Some(r.reason.clone().unwrap_or_else(|| "no answer".to_owned())),
    };
    if r.status == Status::Ok {
        // Not identified: the optimum sits on the cardiac-output bounds or
        // I has no curvature; on an edge the numbers are the bounds'.
        let source = if identified {
            Source::Measured
        } else if r.diagnostics.optimum_on_edge.is_some() {
            Source::Prior
        } else {
            Source::NotIdentified
        };
        push_stiffness(&mut m, r.wave_speed_cm_s, r.alpha_opt, source);
        push(
            &mut m,
            Quantity::StrokeVolume,
            r.mean_flow.map(|q| q * r.period_s),
            source,
        );
        push(
            &mut m,
            Quantity::CardiacOutput,
            r.mean_flow.map(|q| q * 0.06),
            source,
        );
        push(&mut m, Quantity::MeanFlow, r.mean_flow, source);
        push(
            &mut m,
            Quantity::PeakFlow,
            peak(r.curves.as_ref().map(|c| &c.inlet_flow_cm3_s)),
            source,
        );
    }
    MethodFindings {
        method: Method::Paper,
        identified,
        measurements: m,
        note,
    }
}

fn robust(r: &Reconstruction) -> Option<MethodFindings> {
    let rb = r.robust.as_ref()?;
    let speed = if rb.identified {
        Source::Measured
    } else {
        Source::NotIdentified
    };
    let mut m = Vec::new();
    push(
        &mut m,
        Quantity::PulseWaveVelocity,
        rb.wave_speed_cm_s.map(|c| c / 100.0),
        speed,
    );
    with_interval(
        &mut m,
        Quantity::PulseWaveVelocity,
        rb.wave_speed_ci90_cm_s.map(|e| e.map(|c| c / 100.0)),
    );
    push(&mut m, Quantity::Alpha, rb.alpha, speed);
    // The robust mean flow is always the prior (mean_flow_source), and so
    // are the stroke volume and cardiac output made from it; the peak sits
    // on that mean, its pulsatile part measured where the speed is.
    push(
        &mut m,
        Quantity::StrokeVolume,
        Some(rb.stroke_volume_ml),
        Source::Prior,
    );
    push(
        &mut m,
        Quantity::CardiacOutput,
        Some(rb.cardiac_output_l_min),
        Source::Prior,
    );
    push(
        &mut m,
        Quantity::MeanFlow,
        Some(rb.mean_flow),
        Source::Prior,
    );
    push(
        &mut m,
        Quantity::PeakFlow,
        peak(rb.curves.as_ref().map(|c| &c.inlet_flow_cm3_s)),
        if rb.identified {
            Source::PulsatileMeasured
        } else {
            Source::Prior
        },
    );
    if let Some(band) = r.robust_flow.as_ref().and_then(|f| f.peak.band_cm3_s) {
        with_interval(&mut m, Quantity::PeakFlow, band.map(Some));
    }
    let note = rb.curves.is_none().then(|| {
        rb.curves_withheld
            .clone()
            .unwrap_or_else(|| "no pulsatile signal in the areas".to_owned())
    });
    Some(MethodFindings {
        method: Method::Robust,
        identified: rb.identified,
        measurements: m,
        note,
    })
}

fn number(methods: &[MethodFindings], method: Method, q: Quantity) -> Option<f64> {
    methods
        .iter()
        .find(|m| m.method == method)?
        .measurements
        .iter()
        .find(|m| m.quantity == q)
        .map(|m| m.value)
}

/// The verdict when the result carries none: measured when the block
/// method identifies alpha; bounded by priors when numbers exist but the
/// data do not set them (or only the robust wave speed is measured, its
/// mean flow being a prior); otherwise not measurable.
fn derived_verdict(r: &Reconstruction, methods: &[MethodFindings]) -> Verdict {
    let pwv = |m| number(methods, m, Quantity::PulseWaveVelocity);
    let (code, headline) = if r.status == Status::Ok && r.diagnostics.identified {
        let q = r.mean_flow.unwrap_or(f64::NAN);
        (
            "measured",
            format!(
                "Flow measured: mean flow {q:.1} ml/s, pulse wave velocity {:.2} m/s (block method).",
                pwv(Method::Paper).unwrap_or(f64::NAN)
            ),
        )
    } else if let Some(rb) = r.robust.as_ref().filter(|rb| rb.identified) {
        (
            "bounded_by_priors",
            format!(
                "Wave speed measured ({:.2} m/s, robust method); the mean flow {:.1} ml/s and the cardiac output are assumed from the prior, not measured.",
                pwv(Method::Robust).unwrap_or(f64::NAN),
                rb.mean_flow
            ),
        )
    } else if methods.iter().any(|m| !m.measurements.is_empty()) {
        (
            "bounded_by_priors",
            "Numbers exist but the data do not determine them: they are set by the priors and bounds.".to_owned(),
        )
    } else {
        (
            "not_measurable",
            format!(
                "Flow not measurable: {}.",
                r.reason
                    .as_deref()
                    .unwrap_or("the reconstruction found no answer")
            ),
        )
    };
    Verdict {
        code: code.to_owned(),
        headline,
        reasons: Vec::new(),
        origin: VerdictOrigin::Derived,
    }
}

/// The result's own verdict (the engine's `verdict`), if it carries one:
/// the report quotes it, so the PDF, the SR, the API and the dashboard say
/// the same. A document stored with the verdict as a bare string or an
/// object of `code`/`value` and `headline` is read too.
fn stated_verdict(r: &Reconstruction, doc: &Value) -> Option<Verdict> {
    if let Some(v) = &r.verdict {
        let code = serde_json::to_value(v.verdict)
            .ok()
            .and_then(|c| c.as_str().map(str::to_owned))?;
        return Some(Verdict {
            code,
            headline: v.headline.clone(),
            reasons: v.reasons.iter().map(|x| x.message.clone()).collect(),
            origin: VerdictOrigin::Result,
        });
    }
    let v = doc.get("verdict")?;
    let code = v
        .as_str()
        .or_else(|| v.get("verdict").and_then(Value::as_str))
        .or_else(|| v.get("code").and_then(Value::as_str))
        .or_else(|| v.get("value").and_then(Value::as_str))?;
    let headline = doc
        .get("headline")
        .or_else(|| v.get("headline"))
        .and_then(Value::as_str)
        .unwrap_or_default();
    Some(Verdict {
        code: code.to_owned(),
        headline: headline.to_owned(),
        reasons: Vec::new(),
        origin: VerdictOrigin::Result,
    })
}

fn segment(r: &Reconstruction, doc: &Value) -> Segment {
    let seg = &doc["segmentation"];
    let centerline = seg["centerline_mm"].as_array();
    Segment {
        length_cm: r.segment_length_cm,
        start_mm: centerline.and_then(|c| c.first()).and_then(point),
        end_mm: centerline.and_then(|c| c.last()).and_then(point),
        seed_mm: point(&seg["seed"]["position_mm"]),
        seed_source: seg["seed"]["source"].as_str().map(str::to_owned),
    }
}

impl Findings {
    /// `doc` is the stored result document (the engine's result, plus
    /// `areas` and `segmentation` for a study analysis).
    pub fn from_result(r: &Reconstruction, doc: &Value) -> Self {
        let mut methods = vec![paper(r)];
        methods.extend(robust(r));
        let mut verdict = stated_verdict(r, doc).unwrap_or_else(|| derived_verdict(r, &methods));
        if verdict.headline.is_empty() {
            verdict.headline = derived_verdict(r, &methods).headline;
        }
        Self {
            verdict,
            figures: r.verdict.as_ref().map(|v| v.figures.clone()),
            flow: r.robust_flow.clone(),
            methods,
            heart_rate_bpm: r.heart_rate_bpm,
            period_s: r.period_s,
            segment: segment(r, doc),
            warnings: r.warnings.clone(),
        }
    }
}
