//! The PDF report a clinician reads: the verdict and its headline, the key
//! numbers of each method with units and whether each is measured or from
//! a prior, the inlet flow plot with its band, the segment, the warnings.
//! A4, drawn with krilla in the DejaVu Sans font shipped in assets/fonts
//! (no system fonts); the plot is the SVG of `plots`, drawn as vectors.
//! Its first page is what a clinician files: the patient and study (from
//! the study's DICOM, as a report in the PACS is read without its header),
//! the verdict, the measured figures with their intervals and the flow
//! plot; each method's numbers, the reasons, the segment and the warnings
//! follow.

use std::sync::{Arc, OnceLock};

use krilla::Document;
use krilla::color::rgb;
use krilla::geom::{PathBuilder, Point, Rect, Size};
use krilla::num::NormalizedF32;
use krilla::page::PageSettings;
use krilla::paint::{Fill, FillRule};
use krilla::surface::Surface;
use krilla::text::{Font, TextDirection};
use krilla_svg::{SurfaceExt, SvgSettings};

use super::findings::{Findings, Quantity, Source};
use crate::engine::flow_figures::FlowExtreme;
use crate::engine::result::{Basis, Figure};

static REGULAR_TTF: &[u8] = include_bytes!("../../assets/fonts/DejaVuSans.ttf");
static BOLD_TTF: &[u8] = include_bytes!("../../assets/fonts/DejaVuSans-Bold.ttf");

#[derive(Debug, thiserror::Error)]
pub enum PdfError {
    #[error("the shipped font cannot be read")]
    Font,
    #[error("the plot is not valid SVG: {0}")]
    Svg(String),
    #[error("cannot write the PDF: {0}")]
    Write(String),
}

/// Who and what a study analysis is about, from the study's DICOM.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Identity {
    pub patient_name: Option<String>,
    pub patient_id: Option<String>,
    pub birth_date: Option<String>,
    pub accession_number: Option<String>,
    pub referring_physician: Option<String>,
}

/// What the report says about where it comes from.
pub struct Context<'a> {
    /// None for an area-table analysis (no patient).
    pub identity: Option<&'a Identity>,
    pub analysis_id: &'a str,
    /// When the analysis finished, as text (UTC).
    pub finished: &'a str,
    /// "study" or "area table".
    pub source: &'a str,
    pub study_description: Option<&'a str>,
    pub study_date: Option<&'a str>,
}

const PAGE: (f32, f32) = (595.0, 842.0);
const MARGIN: f32 = 50.0;
const WIDTH: f32 = PAGE.0 - 2.0 * MARGIN;

#[derive(Clone, Copy)]
enum Face {
    Regular,
    Bold,
}

type Rgb = (u8, u8, u8);
const BLACK: Rgb = (0, 0, 0);
const GREY: Rgb = (90, 90, 90);

enum Op {
    Text {
        x: f32,
        y: f32,
        size: f32,
        face: Face,
        color: Rgb,
        text: String,
    },
    Rect {
        rect: (f32, f32, f32, f32),
        color: Rgb,
    },
    Svg {
        x: f32,
        y: f32,
        w: f32,
        h: f32,
    },
}

fn faces() -> &'static (ttf_parser::Face<'static>, ttf_parser::Face<'static>) {
    static FACES: OnceLock<Option<(ttf_parser::Face<'static>, ttf_parser::Face<'static>)>> =
        OnceLock::new();
    FACES
        .get_or_init(|| {
            Some((
                ttf_parser::Face::parse(REGULAR_TTF, 0).ok()?,
                ttf_parser::Face::parse(BOLD_TTF, 0).ok()?,
            ))
        })
        .as_ref()
        .expect("the shipped fonts parse (checked by a test)")
}

/// Width of `text` at `size` points, from the font's advances.
fn text_width(text: &str, size: f32, face: Face) -> f32 {
    let (regular, bold) = faces();
    let f = match face {
        Face::Regular => regular,
        Face::Bold => bold,
    };
    let units: f32 = text
        .chars()
        .map(|c| {
            f.glyph_index(c)
                .and_then(|g| f.glyph_hor_advance(g))
                .map_or(f32::from(f.units_per_em()) * 0.6, f32::from)
        })
        .sum();
    units / f32::from(f.units_per_em()) * size
}

/// Greedy word wrap to `width` points.
fn wrap(text: &str, size: f32, face: Face, width: f32) -> Vec<String> {
    let mut lines = Vec::new();
    let mut line = String::new();
    for word in text.split_whitespace() {
        let candidate = if line.is_empty() {
            word.to_owned()
        } else {
            format!("{line} {word}")
        };
        if text_width(&candidate, size, face) > width && !line.is_empty() {
            lines.push(std::mem::replace(&mut line, word.to_owned()));
        } else {
            line = candidate;
        }
    }
    if !line.is_empty() {
        lines.push(line);
    }
    lines
}

/// Lays the report out into pages of drawing operations.
struct Layout {
    pages: Vec<Vec<Op>>,
    y: f32,
}

impl Layout {
    fn new() -> Self {
        Self {
            pages: vec![Vec::new()],
            y: MARGIN,
        }
    }

    fn ops(&mut self) -> &mut Vec<Op> {
        if self.pages.is_empty() {
            self.pages.push(Vec::new());
        }
        let last = self.pages.len() - 1;
        &mut self.pages[last]
    }

    /// Room for `h` more points on this page, or a new page.
    fn need(&mut self, h: f32) {
        if self.y + h > PAGE.1 - MARGIN {
            self.pages.push(Vec::new());
            self.y = MARGIN;
        }
    }

    fn text_at(&mut self, x: f32, size: f32, face: Face, color: Rgb, text: &str) {
        let y = self.y + size;
        self.ops().push(Op::Text {
            x,
            y,
            size,
            face,
            color,
            text: text.to_owned(),
        });
    }

    fn line(&mut self, size: f32, face: Face, color: Rgb, text: &str) {
        self.need(size * 1.4);
        self.text_at(MARGIN, size, face, color, text);
        self.y += size * 1.4;
    }

    fn paragraph(&mut self, size: f32, face: Face, color: Rgb, text: &str, indent: f32) {
        for l in wrap(text, size, face, WIDTH - indent) {
            self.need(size * 1.35);
            self.text_at(MARGIN + indent, size, face, color, &l);
            self.y += size * 1.35;
        }
    }

    fn gap(&mut self, h: f32) {
        self.y += h;
    }

    fn new_page(&mut self) {
        self.pages.push(Vec::new());
        self.y = MARGIN;
    }

    /// Room left on this page, points.
    fn room(&self) -> f32 {
        PAGE.1 - MARGIN - self.y
    }

    fn heading(&mut self, text: &str) {
        self.need(40.0);
        self.gap(8.0);
        self.paragraph(12.5, Face::Bold, BLACK, text, 0.0);
        self.gap(3.0);
    }
}

fn verdict_color(code: &str) -> (Rgb, Rgb) {
    match code {
        "measured" => ((225, 242, 228), (20, 100, 40)),
        "bounded_by_priors" => ((253, 240, 213), (140, 85, 0)),
        _ => ((246, 224, 224), (150, 30, 30)),
    }
}

/// The value as the report prints it (units apart).
pub fn format_value(q: Quantity, v: f64) -> String {
    match q {
        Quantity::PulseWaveVelocity | Quantity::CardiacOutput => format!("{v:.2}"),
        Quantity::Alpha => format!("{v:.3e}"),
        Quantity::StrokeVolume | Quantity::MeanFlow | Quantity::PeakFlow => format!("{v:.1}"),
    }
}

fn source_color(s: Source) -> Rgb {
    match s {
        Source::Measured => (20, 100, 40),
        Source::Prior => (140, 85, 0),
        Source::NotIdentified => (150, 30, 30),
        Source::PulsatileMeasured => (20, 100, 40),
    }
}

fn verdict_box(l: &mut Layout, f: &Findings) {
    let lines = wrap(&f.verdict.headline, 11.0, Face::Regular, WIDTH - 20.0);
    let h = 34.0 + lines.len() as f32 * 15.0;
    l.need(h + 10.0);
    let (bg, fg) = verdict_color(&f.verdict.code);
    let top = l.y;
    l.ops().push(Op::Rect {
        rect: (MARGIN, top, WIDTH, h),
        color: bg,
    });
    l.y = top + 8.0;
    l.text_at(
        MARGIN + 10.0,
        14.0,
        Face::Bold,
        fg,
        &format!("Verdict: {}", f.verdict.label()),
    );
    l.y += 24.0;
    for line in lines {
        l.text_at(MARGIN + 10.0, 11.0, Face::Regular, BLACK, &line);
        l.y += 15.0;
    }
    l.y = top + h + 6.0;
}

fn numbers(l: &mut Layout, f: &Findings) {
    for m in &f.methods {
        l.heading(&format!(
            "{}: wave speed identified {}",
            m.method.label(),
            if m.identified { "yes" } else { "no" }
        ));
        for x in &m.measurements {
            l.need(15.0);
            let unit = x.quantity.unit().ucum;
            let mut value = format!("{} {unit}", format_value(x.quantity, x.value));
            if let Some([lo, hi]) = x.ci90 {
                let end =
                    |v: Option<f64>| v.map_or("open".to_owned(), |v| format_value(x.quantity, v));
                value.push_str(&format!(" (90 %: {} to {})", end(lo), end(hi)));
            }
            l.text_at(
                MARGIN + 10.0,
                10.0,
                Face::Regular,
                BLACK,
                x.quantity.label(),
            );
            let vx = MARGIN + 290.0 - text_width(&value, 10.0, Face::Bold);
            l.text_at(vx, 10.0, Face::Bold, BLACK, &value);
            l.text_at(
                MARGIN + 300.0,
                9.0,
                Face::Regular,
                source_color(x.source),
                x.source.label(),
            );
            l.y += 15.0;
        }
        if let Some(note) = &m.note {
            l.paragraph(10.0, Face::Regular, GREY, note, 10.0);
        }
    }
}

fn mm(p: &[f64; 3]) -> String {
    format!("({:.1}, {:.1}, {:.1}) mm", p[0], p[1], p[2])
}

fn segment(l: &mut Layout, f: &Findings) {
    l.heading("Segment");
    let s = &f.segment;
    let mut text = format!("{:.1} cm of descending aorta", s.length_cm);
    if let (Some(a), Some(b)) = (&s.start_mm, &s.end_mm) {
        text.push_str(&format!(
            " along the centerline from {} to {} (patient LPS)",
            mm(a),
            mm(b)
        ));
    }
    text.push('.');
    if let Some(seed) = &s.seed_mm {
        text.push_str(&format!(
            " Seed {} ({}).",
            mm(seed),
            s.seed_source.as_deref().unwrap_or("given")
        ));
    }
    text.push_str(&format!(
        " Heart rate {:.0} bpm (R-R {:.3} s).",
        f.heart_rate_bpm, f.period_s
    ));
    l.paragraph(10.5, Face::Regular, BLACK, &text, 0.0);
}

/// "Family, Given" of a DICOM person name ("Family^Given^...").
fn person(pn: &str) -> String {
    let parts: Vec<&str> = pn
        .split('^')
        .map(str::trim)
        .filter(|p| !p.is_empty())
        .collect();
    parts.join(", ")
}

/// YYYY-MM-DD of a DICOM date (YYYYMMDD), as it is otherwise.
pub fn date(da: &str) -> String {
    let d = da.trim();
    if d.len() == 8 && d.bytes().all(|b| b.is_ascii_digit()) {
        format!("{}-{}-{}", &d[..4], &d[4..6], &d[6..])
    } else {
        d.to_owned()
    }
}

/// The header of page 1: the patient and the study, or that there is none.
fn identity(l: &mut Layout, ctx: &Context) {
    let dash = |v: Option<&String>| v.map_or("-".to_owned(), |s| s.clone());
    let lines = match ctx.identity {
        Some(id) => vec![
            format!(
                "Patient: {}    ID: {}    Born: {}",
                id.patient_name.as_deref().map_or("-".to_owned(), person),
                dash(id.patient_id.as_ref()),
                id.birth_date.as_deref().map_or("-".to_owned(), date)
            ),
            format!(
                "Study: {}    Date: {}    Accession: {}",
                ctx.study_description
                    .filter(|d| !d.is_empty())
                    .unwrap_or("-"),
                ctx.study_date.filter(|d| !d.is_empty()).unwrap_or("-"),
                dash(id.accession_number.as_ref())
            ),
            format!(
                "Referring physician: {}",
                id.referring_physician
                    .as_deref()
                    .map_or("-".to_owned(), person)
            ),
        ],
        None => vec!["No patient: an analysis of an area table, not of a study.".to_owned()],
    };
    let h = 10.0 + lines.len() as f32 * 15.0;
    let top = l.y;
    l.ops().push(Op::Rect {
        rect: (MARGIN, top, WIDTH, h),
        color: (238, 241, 246),
    });
    l.y = top + 5.0;
    for line in lines {
        l.text_at(MARGIN + 10.0, 10.5, Face::Bold, BLACK, &line);
        l.y += 15.0;
    }
    l.y = top + h + 6.0;
}

fn interval(ci: Option<[Option<f64>; 2]>, scale: f64, digits: usize) -> String {
    let end = |v: Option<f64>| v.map_or("open".to_owned(), |v| format!("{:.digits$}", v * scale));
    match ci {
        Some([lo, hi]) => format!(" (90 %: {} to {})", end(lo), end(hi)),
        None => String::new(),
    }
}

/// The summary's figures, in a clinician's order: what the data measure
/// (with their intervals), then what is the prior and where it came from.
fn summary_rows(f: &Findings) -> Vec<(String, String, String)> {
    let Some(x) = f.figures.as_ref() else {
        return Vec::new();
    };
    let basis = |b: Basis| match b {
        Basis::Measured => "measured",
        Basis::Prior => "prior",
        Basis::MeasuredOnPrior => "pulsatile part measured, mean from prior",
    };
    let mut rows = Vec::new();
    if let Some(w) = &x.wave_speed_m_s {
        let value = format!("{:.1} m/s{}", w.value, interval(w.ci90, 1.0, 1));
        rows.push(("Pulse-wave velocity".into(), value, basis(w.basis).into()));
    }
    let extreme = |label: &str, fig: &Option<Figure>, e: Option<&FlowExtreme>| {
        fig.as_ref().map(|g| {
            let mut value = format!("{:.0} ml/s{}", g.value, interval(g.ci90, 1.0, 0));
            if let Some(e) = e {
                value.push_str(&format!(
                    " at {:.0} % of R-R: mean {:.0} (prior) {} {:.0} pulsatile (measured)",
                    100.0 * e.t_s / f.period_s,
                    g.value - e.pulsatile_cm3_s,
                    if e.pulsatile_cm3_s < 0.0 { "-" } else { "+" },
                    e.pulsatile_cm3_s.abs()
                ));
            }
            (label.to_owned(), value, basis(g.basis).to_owned())
        })
    };
    let flow = f.flow.as_ref();
    rows.extend(extreme(
        "Peak flow",
        &x.peak_flow_ml_s,
        flow.map(|f| &f.peak),
    ));
    rows.extend(extreme(
        "Minimum flow",
        &x.minimum_flow_ml_s,
        flow.map(|f| &f.minimum),
    ));
    if let Some(b) = &x.backward_flow_fraction {
        let value = format!(
            "{:.1} % of forward volume{}",
            100.0 * b.value,
            interval(b.ci90, 100.0, 1)
        );
        rows.push(("Backward flow".into(), value, basis(b.basis).into()));
    }
    let prior = x
        .mean_flow_prior
        .as_ref()
        .map_or("prior".to_owned(), |p| format!("prior: {p}"));
    if let Some(v) = &x.stroke_volume_ml {
        rows.push((
            "Stroke volume".into(),
            format!("{:.1} ml", v.value),
            prior.clone(),
        ));
    }
    if let Some(v) = &x.cardiac_output_l_min {
        rows.push((
            "Cardiac output".into(),
            format!("{:.2} l/min", v.value),
            prior,
        ));
    }
    rows
}

fn summary(l: &mut Layout, f: &Findings) {
    let rows = summary_rows(f);
    if rows.is_empty() {
        return;
    }
    l.heading("Measured figures");
    for (label, value, basis) in rows {
        let lines = wrap(&value, 10.0, Face::Bold, WIDTH - 120.0);
        l.need(14.0 * (lines.len() + 2) as f32);
        l.text_at(MARGIN + 5.0, 10.0, Face::Regular, BLACK, &label);
        for line in lines {
            l.text_at(MARGIN + 115.0, 10.0, Face::Bold, BLACK, &line);
            l.y += 13.0;
        }
        for line in wrap(&basis, 9.0, Face::Regular, WIDTH - 120.0) {
            l.text_at(MARGIN + 115.0, 9.0, Face::Regular, GREY, &line);
            l.y += 11.0;
        }
        l.y += 4.0;
    }
}

/// The inlet flow plot with its heading, fitted into what page 1 has left
/// (never split from its heading).
fn flow_plot(l: &mut Layout, plot: Option<(f32, f32)>) {
    match plot {
        Some((w, h)) => {
            let full = WIDTH / w;
            let fit = ((l.room() - 30.0) / h).min(full);
            // Below half its width a plot is not worth reading on this page.
            let scale = if fit >= 0.5 * full { fit } else { full };
            l.need(h * scale + 30.0);
            l.heading("Inlet flow");
            let y = l.y;
            l.ops().push(Op::Svg {
                x: MARGIN + 0.5 * (WIDTH - w * scale),
                y,
                w: w * scale,
                h: h * scale,
            });
            l.y += h * scale + 4.0;
        }
        None => {
            l.heading("Inlet flow");
            l.paragraph(
                10.0,
                Face::Regular,
                GREY,
                "No flow curve to plot: neither method measured the flow (see why above).",
                0.0,
            );
        }
    }
}

fn layout(f: &Findings, plot: Option<(f32, f32)>, ctx: &Context) -> Layout {
    let mut l = Layout::new();
    l.line(20.0, Face::Bold, BLACK, "Aortic flow report");
    identity(&mut l, ctx);
    let article = if ctx.source.starts_with(['a', 'e', 'i', 'o', 'u']) {
        "an"
    } else {
        "a"
    };
    let about = format!(
        "Analysis {} of {article} {}, finished {} UTC.",
        ctx.analysis_id, ctx.source, ctx.finished
    );
    l.paragraph(9.0, Face::Regular, GREY, &about, 0.0);
    l.gap(4.0);
    verdict_box(&mut l, f);
    summary(&mut l, f);
    flow_plot(&mut l, plot);
    // The rest after the summary page.
    l.new_page();
    l.heading("Why this verdict");
    for r in &f.verdict.reasons {
        l.paragraph(10.0, Face::Regular, BLACK, &format!("- {r}"), 0.0);
    }
    numbers(&mut l, f);
    segment(&mut l, f);
    if !f.warnings.is_empty() {
        l.heading("Warnings");
        for w in &f.warnings {
            l.paragraph(9.0, Face::Regular, BLACK, &format!("- {w}"), 0.0);
        }
    }
    l.gap(10.0);
    l.paragraph(
        8.5,
        Face::Regular,
        GREY,
        &format!(
            "ctaflow {}. Values marked \"from prior\" are assumptions (the cardiac-output bounds or a given \
             cardiac output), not measurements; \"not identified\" values are computed but the data do not \
             determine them; a peak flow's pulsatile part is measured where its mean is the prior's.",
            env!("CARGO_PKG_VERSION")
        ),
        0.0,
    );
    l
}

fn fill(color: Rgb) -> Fill {
    Fill {
        paint: rgb::Color::new(color.0, color.1, color.2).into(),
        opacity: NormalizedF32::ONE,
        rule: FillRule::NonZero,
    }
}

fn draw(surface: &mut Surface, op: &Op, fonts: &(Font, Font), svg: Option<&usvg::Tree>) {
    match op {
        Op::Text {
            x,
            y,
            size,
            face,
            color,
            text,
        } => {
            surface.set_fill(Some(fill(*color)));
            let font = match face {
                Face::Regular => fonts.0.clone(),
                Face::Bold => fonts.1.clone(),
            };
            surface.draw_text(
                Point::from_xy(*x, *y),
                font,
                *size,
                text,
                false,
                TextDirection::Auto,
            );
        }
        Op::Rect { rect, color } => {
            if let Some(r) = Rect::from_xywh(rect.0, rect.1, rect.2, rect.3) {
                let mut pb = PathBuilder::new();
                pb.push_rect(r);
                if let Some(path) = pb.finish() {
                    surface.set_fill(Some(fill(*color)));
                    surface.draw_path(&path);
                }
            }
        }
        Op::Svg { x, y, w, h } => {
            if let (Some(tree), Some(size)) = (svg, Size::from_wh(*w, *h)) {
                surface.push_transform(&krilla::geom::Transform::from_translate(*x, *y));
                surface.draw_svg(tree, size, SvgSettings::default());
                surface.pop();
            }
        }
    }
}

/// The plot's SVG parsed with the shipped font as its sans-serif.
fn parse_svg(svg: &str) -> Result<usvg::Tree, PdfError> {
    let mut db = usvg::fontdb::Database::new();
    db.load_font_data(REGULAR_TTF.to_vec());
    db.load_font_data(BOLD_TTF.to_vec());
    db.set_sans_serif_family("DejaVu Sans");
    let options = usvg::Options {
        fontdb: Arc::new(db),
        font_family: "DejaVu Sans".to_owned(),
        ..Default::default()
    };
    usvg::Tree::from_str(svg, &options).map_err(|e| PdfError::Svg(e.to_string()))
}

/// The report as PDF bytes; `plot_svg` is the inlet flow plot, if any.
pub fn render(f: &Findings, plot_svg: Option<&str>, ctx: &Context) -> Result<Vec<u8>, PdfError> {
    let tree = plot_svg.map(parse_svg).transpose()?;
    let fonts = (
        Font::new(REGULAR_TTF.into(), 0).ok_or(PdfError::Font)?,
        Font::new(BOLD_TTF.into(), 0).ok_or(PdfError::Font)?,
    );
    let plot = tree.as_ref().map(|t| (t.size().width(), t.size().height()));
    let laid = layout(f, plot, ctx);
    let mut doc = Document::new();
    doc.set_metadata(
        krilla::metadata::Metadata::new()
            .title("Aortic flow report".to_owned())
            .creator(format!("ctaflow {}", env!("CARGO_PKG_VERSION"))),
    );
    for ops in &laid.pages {
        let settings = PageSettings::from_wh(PAGE.0, PAGE.1).ok_or(PdfError::Font)?;
        let mut page = doc.start_page_with(settings);
        let mut surface = page.surface();
        for op in ops {
            draw(&mut surface, op, &fonts, tree.as_ref());
        }
        surface.finish();
        page.finish();
    }
    doc.finish().map_err(|e| PdfError::Write(format!("{e:?}")))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_shipped_fonts_measure_text() {
        let w = text_width("Mean flow", 10.0, Face::Regular);
        assert!(w > 30.0 && w < 70.0, "{w}");
        assert!(text_width("Mean flow", 10.0, Face::Bold) > w);
        let lines = wrap(&"word ".repeat(200), 10.0, Face::Regular, WIDTH);
        assert!(lines.len() > 5);
        assert!(
            lines
                .iter()
                .all(|l| text_width(l, 10.0, Face::Regular) <= WIDTH)
        );
    }
}
