//! The PDF report a clinician reads: the verdict and its headline, the key
//! numbers of each method with units and whether each is measured or from
//! a prior, the inlet flow plot with its band, the segment, the warnings.
//! A4, drawn with krilla in the DejaVu Sans font shipped in assets/fonts
//! (no system fonts); the plot is the SVG of `plots`, drawn as vectors.
//! The PDF names no patient: the DICOM object that wraps it does.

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

/// What the report says about where it comes from (no patient data).
pub struct Context<'a> {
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
    }
}

fn verdict_box(l: &mut Layout, f: &Findings) {
    let mut lines = wrap(&f.verdict.headline, 11.0, Face::Regular, WIDTH - 20.0);
    // The reasons, one bullet each, under the headline.
    for r in &f.verdict.reasons {
        for (i, line) in wrap(r, 11.0, Face::Regular, WIDTH - 34.0)
            .into_iter()
            .enumerate()
        {
            lines.push(format!("{} {line}", if i == 0 { "-" } else { " " }));
        }
    }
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
            let value = format!("{} {unit}", format_value(x.quantity, x.value));
            l.text_at(
                MARGIN + 10.0,
                10.5,
                Face::Regular,
                BLACK,
                x.quantity.label(),
            );
            let vx = MARGIN + 300.0 - text_width(&value, 10.5, Face::Bold);
            l.text_at(vx, 10.5, Face::Bold, BLACK, &value);
            l.text_at(
                MARGIN + 320.0,
                10.5,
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

fn layout(f: &Findings, plot: Option<(f32, f32)>, ctx: &Context) -> Layout {
    let mut l = Layout::new();
    l.line(20.0, Face::Bold, BLACK, "Aortic flow report");
    let article = if ctx.source.starts_with(['a', 'e', 'i', 'o', 'u']) {
        "an"
    } else {
        "a"
    };
    let mut about = format!(
        "Analysis {} of {article} {}, finished {} UTC.",
        ctx.analysis_id, ctx.source, ctx.finished
    );
    if let Some(d) = ctx.study_description.filter(|d| !d.is_empty()) {
        about.push_str(&format!(" Study: {d}."));
    }
    if let Some(d) = ctx.study_date.filter(|d| !d.is_empty()) {
        about.push_str(&format!(" Study date {d}."));
    }
    l.paragraph(9.0, Face::Regular, GREY, &about, 0.0);
    l.gap(6.0);
    verdict_box(&mut l, f);
    numbers(&mut l, f);
    l.heading("Inlet flow");
    match plot {
        Some((w, h)) => {
            let scale = WIDTH / w;
            l.need(h * scale + 4.0);
            let y = l.y;
            l.ops().push(Op::Svg {
                x: MARGIN,
                y,
                w: WIDTH,
                h: h * scale,
            });
            l.y += h * scale + 4.0;
        }
        None => l.paragraph(
            10.0,
            Face::Regular,
            GREY,
            "No flow curve to plot: neither method measured the flow (see why above).",
            0.0,
        ),
    }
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
             determine them.",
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
