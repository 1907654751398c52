//! The paper's figures as SVG, drawn server-side from a reconstruction:
//! local flows (Fig. 1), the phase picture with the nullclines (Fig. 2), the
//! sensitivity P(t) (Fig. 3), Reynolds and Womersley numbers along the
//! segment (Fig. 4), I(alpha) around alpha_opt, the area S(t, x), and the
//! robust estimate's inlet flow with its band beside the paper's.

use plotters::chart::MeshStyle;
use plotters::coord::Shift;
use plotters::coord::ranged1d::ValueFormatter;
use plotters::prelude::*;
use plotters::style::full_palette::{GREY_600, ORANGE_800};

use crate::engine::result::{Reconstruction, RobustCurves};
use crate::engine::table::AreaTable;

/// Every plot, by the name used in `/plots/{name}.svg`.
pub const PLOTS: [&str; 7] = [
    "local_flows",
    "robust_flow",
    "phase_picture",
    "sensitivity",
    "reynolds_womersley",
    "consistency",
    "areas",
];

#[derive(Debug, thiserror::Error)]
pub enum PlotError {
    #[error(
        "no plot named '{0}' (plots: local_flows, phase_picture, sensitivity, reynolds_womersley, consistency, areas)"
    )]
    Unknown(String),
    #[error("nothing to plot: {0}")]
    NoData(String),
    #[error("drawing failed: {0}")]
    Draw(String),
}

fn draw_err<E: std::fmt::Debug>(e: E) -> PlotError {
    PlotError::Draw(format!("{e:?}"))
}

const SIZE: (u32, u32) = (800, 480);
const FONT: &str = "sans-serif";
// Text sizes as plotters takes them; its SVG says 1/1.24 of that in px
// (20: 16.1 px). The dashboard shows a plot 600-800 px wide (85 % of its
// size on a 768 px tablet), so ticks and legends stay at 12 px or more as
// displayed.
const CAPTION: u32 = 26;
const TICKS: u32 = 20;
const AXIS: u32 = 22;
/// The smallest text in the SVG, px.
#[cfg(test)]
const MIN_TEXT_PX: f64 = 16.0;
const X_LABELS: u32 = 60;
const Y_LABELS: u32 = 90;
const COLORS: [RGBColor; 4] = [
    RGBColor(0, 90, 181),
    RGBColor(220, 50, 32),
    RGBColor(0, 130, 60),
    ORANGE_800,
];

/// Renders plot `name`; `areas` is the analysed table (for the heat map).
pub fn render(
    name: &str,
    r: &Reconstruction,
    areas: Option<&AreaTable>,
) -> Result<String, PlotError> {
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, SIZE).into_drawing_area();
        root.fill(&WHITE).map_err(draw_err)?;
        match name {
            "local_flows" => local_flows(&root, r)?,
            "phase_picture" => phase_picture(&root, r)?,
            "sensitivity" => sensitivity(&root, r)?,
            "reynolds_womersley" => reynolds_womersley(&root, r)?,
            "consistency" => consistency(&root, r)?,
            "robust_flow" => robust_flow(&root, r)?,
            "areas" => area_map(
                &root,
                areas.ok_or_else(|| PlotError::NoData("no area table".into()))?,
            )?,
            other => return Err(PlotError::Unknown(other.to_owned())),
        }
        root.present().map_err(draw_err)?;
    }
    Ok(svg)
}

fn no_curves(r: &Reconstruction) -> PlotError {
    PlotError::NoData(
        r.reason
            .clone()
            .unwrap_or_else(|| "the reconstruction has no flow curves".to_owned()),
    )
}

/// [min, max] of the values, widened by 5 % (and made non-empty).
fn range<'a>(values: impl IntoIterator<Item = &'a f64>) -> std::ops::Range<f64> {
    let (lo, hi) = values
        .into_iter()
        .filter(|v| v.is_finite())
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &v| {
            (a.min(v), b.max(v))
        });
    if !lo.is_finite() {
        return 0.0..1.0;
    }
    let pad = ((hi - lo) * 0.05).max(1e-9 * lo.abs().max(1.0));
    (lo - pad)..(hi + pad)
}

fn percent(t: &[f64], period: f64) -> Vec<f64> {
    t.iter().map(|t| 100.0 * t / period).collect()
}

type Area<'a> = DrawingArea<SVGBackend<'a>, Shift>;

/// The boxed legend every chart uses, in the band [`with_legend_room`]
/// keeps free at the top of the plot.
fn legend<'a, CT: plotters::coord::CoordTranslate>(
    chart: &mut ChartContext<'a, SVGBackend<'a>, CT>,
    position: SeriesLabelPosition,
) -> Result<(), PlotError> {
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .label_font((FONT, TICKS))
        .position(position)
        .draw()
        .map_err(draw_err)
}

/// `y` raised at the top so that a legend of `entries` lines fits above
/// the data instead of over it (a line is about 24 px of the ~360 px the
/// plotting area has).
fn with_legend_room(y: std::ops::Range<f64>, entries: usize) -> std::ops::Range<f64> {
    let share = ((entries as f64 * 24.0 + 24.0) / 360.0).min(0.6);
    y.start..(y.start + (y.end - y.start) / (1.0 - share))
}

/// A chart with the common caption, margins and label areas.
fn chart_on<'a, 'b>(root: &'a Area<'b>, caption: &str) -> ChartBuilder<'a, 'b, SVGBackend<'b>> {
    let mut b = ChartBuilder::on(root);
    b.caption(caption, (FONT, CAPTION))
        .margin(12)
        .x_label_area_size(X_LABELS)
        .y_label_area_size(Y_LABELS);
    b
}

/// The x axis of the charts over the cycle.
const CYCLE: &str = "Cardiac cycle (% of R-R)";

/// The mesh every chart draws: the common fonts and the axes' descriptions.
fn mesh<'a, 'b, DB, X, Y, XT, YT>(
    chart: &'b mut ChartContext<'a, DB, Cartesian2d<X, Y>>,
    x_desc: &str,
    y_desc: &str,
) -> MeshStyle<'a, 'b, X, Y, DB>
where
    DB: DrawingBackend,
    X: Ranged<ValueType = XT> + ValueFormatter<XT>,
    Y: Ranged<ValueType = YT> + ValueFormatter<YT>,
{
    let mut mesh = chart.configure_mesh();
    mesh.label_style((FONT, TICKS))
        .axis_desc_style((FONT, AXIS))
        .x_desc(x_desc)
        .y_desc(y_desc);
    mesh
}

/// The short line a legend entry shows.
fn sample(x: i32, y: i32, style: ShapeStyle) -> PathElement<(i32, i32)> {
    PathElement::new(vec![(x, y), (x + 24, y)], style)
}

/// The robust method's local flows with their bands (and the paper's,
/// dashed, where it identifies alpha); the paper's alone without robust curves.
fn local_flows(root: &Area, r: &Reconstruction) -> Result<(), PlotError> {
    match r.robust.as_ref().and_then(|rb| rb.curves.as_ref()) {
        Some(c) => robust_local_flows(root, r, c),
        None => paper_local_flows(root, r),
    }
}

fn robust_local_flows(root: &Area, r: &Reconstruction, c: &RobustCurves) -> Result<(), PlotError> {
    let x = percent(&c.t_s, r.period_s);
    let paper = r.curves.as_ref();
    let all = c.local_flows.iter().flat_map(|l| {
        l.flow_cm3_s
            .iter()
            .chain(l.flow_q05_cm3_s.iter().flatten())
            .chain(l.flow_q95_cm3_s.iter().flatten())
    });
    let paper_values = paper
        .into_iter()
        .flat_map(|p| p.local_flows.iter().flat_map(|l| l.flow_cm3_s.iter()));
    let entries = c.local_flows.len() + 1 + usize::from(paper.is_some());
    let y = with_legend_room(range(all.chain(paper_values)), entries);
    let mut chart = chart_on(root, "Local flow rate over the cardiac cycle")
        .build_cartesian_2d(0.0..100.0, y)
        .map_err(draw_err)?;
    mesh(&mut chart, CYCLE, "Local flow rate (cm³/s)")
        .draw()
        .map_err(draw_err)?;
    for (k, lf) in c.local_flows.iter().enumerate() {
        let color = COLORS[k % COLORS.len()];
        if let (Some(lo), Some(hi)) = (&lf.flow_q05_cm3_s, &lf.flow_q95_cm3_s) {
            let band = color.mix(0.15);
            let outline: Vec<(f64, f64)> = x
                .iter()
                .copied()
                .zip(lo.iter().copied())
                .chain(x.iter().copied().zip(hi.iter().copied()).rev())
                .collect();
            let s = chart
                .draw_series(std::iter::once(Polygon::new(outline, band.filled())))
                .map_err(draw_err)?;
            if k == 0 {
                s.label("5-95 % bands").legend(move |(x, y)| {
                    Rectangle::new([(x, y - 5), (x + 24, y + 5)], COLORS[0].mix(0.2).filled())
                });
            }
        }
    }
    for (k, lf) in c.local_flows.iter().enumerate() {
        let style = COLORS[k % COLORS.len()].stroke_width(3);
        chart
            .draw_series(LineSeries::new(
                x.iter().copied().zip(lf.flow_cm3_s.iter().copied()),
                style,
            ))
            .map_err(draw_err)?
            .label(format!(
                "{:.0} % of the segment ({:.1} cm)",
                100.0 * lf.fraction,
                lf.position_cm
            ))
            .legend(move |(x, y)| sample(x, y, style));
    }
    if let Some(p) = paper {
        let style = GREY_600.stroke_width(2);
        for (k, lf) in p.local_flows.iter().enumerate() {
            let s = chart
                .draw_series(DashedLineSeries::new(
                    x.iter().copied().zip(lf.flow_cm3_s.iter().copied()),
                    8,
                    5,
                    style,
                ))
                .map_err(draw_err)?;
            if k == 0 {
                s.label("paper's block method (dashed)")
                    .legend(move |(x, y)| sample(x, y, style));
            }
        }
    }
    legend(&mut chart, SeriesLabelPosition::UpperRight)
}

fn paper_local_flows(root: &Area, r: &Reconstruction) -> Result<(), PlotError> {
    let c = r.curves.as_ref().ok_or_else(|| no_curves(r))?;
    let x = percent(&c.t_s, r.period_s);
    let y = range(c.local_flows.iter().flat_map(|l| l.flow_cm3_s.iter()));
    let y = with_legend_room(y, c.local_flows.len());
    let mut chart = chart_on(root, "Local flow rate over the cardiac cycle")
        .build_cartesian_2d(0.0..100.0, y)
        .map_err(draw_err)?;
    mesh(&mut chart, CYCLE, "Local flow rate (cm³/s)")
        .draw()
        .map_err(draw_err)?;
    for (k, lf) in c.local_flows.iter().enumerate() {
        let color = COLORS[k % COLORS.len()];
        // The paper's styles: thick, solid, dashed.
        let style = color.stroke_width(if k == 0 { 4 } else { 2 });
        let points: Vec<(f64, f64)> = x
            .iter()
            .copied()
            .zip(lf.flow_cm3_s.iter().copied())
            .collect();
        let label = format!(
            "{:.0} % of the segment ({:.1} cm)",
            100.0 * lf.fraction,
            lf.position_cm
        );
        let series = if k == 2 {
            chart.draw_series(DashedLineSeries::new(points, 8, 5, style))
        } else {
            chart.draw_series(LineSeries::new(points, style))
        };
        series
            .map_err(draw_err)?
            .label(label)
            .legend(move |(x, y)| sample(x, y, style));
    }
    legend(&mut chart, SeriesLabelPosition::UpperRight)
}

fn phase_picture(root: &Area, r: &Reconstruction) -> Result<(), PlotError> {
    let c = r.curves.as_ref().ok_or_else(|| no_curves(r))?;
    let q = &c.inlet_flow_cm3_s;
    let y = range(q);
    let span = y.end - y.start;
    let y = (y.start - span)..(y.end + span);
    let x = percent(&c.t_s, r.period_s);
    let mut chart = chart_on(root, "Phase picture: periodic solution and nullclines")
        .build_cartesian_2d(0.0..100.0, with_legend_room(y.clone(), 2))
        .map_err(draw_err)?;
    mesh(&mut chart, CYCLE, "Flow rate Q (cm³/s)")
        .draw()
        .map_err(draw_err)?;
    // Nullclines: A Q² + B Q + C = 0, two branches where real; drawn in
    // pieces that stay inside the plotted range.
    for sign in [1.0, -1.0] {
        let mut pieces: Vec<Vec<(f64, f64)>> = vec![Vec::new()];
        for (k, &xk) in x.iter().enumerate() {
            let (a, b, cc) = (c.riccati_a[k], c.riccati_b[k], c.riccati_c[k]);
            let disc = b * b - 4.0 * a * cc;
            let root = if a != 0.0 && disc >= 0.0 {
                Some((-b + sign * disc.sqrt()) / (2.0 * a))
            } else if a == 0.0 && b != 0.0 && sign > 0.0 {
                Some(-cc / b)
            } else {
                None
            };
            match root.filter(|v| y.contains(v)) {
                Some(v) => pieces.last_mut().map_or((), |p| p.push((xk, v))),
                None if pieces.last().is_some_and(|p| !p.is_empty()) => pieces.push(Vec::new()),
                None => {}
            }
        }
        for (i, piece) in pieces.into_iter().filter(|p| p.len() > 1).enumerate() {
            let s = chart
                .draw_series(LineSeries::new(piece, GREY_600.stroke_width(2)))
                .map_err(draw_err)?;
            if i == 0 && sign > 0.0 {
                s.label("nullcline A Q² + B Q + C = 0").legend(|(x, y)| {
                    PathElement::new(vec![(x, y), (x + 24, y)], GREY_600.stroke_width(2))
                });
            }
        }
    }
    chart
        .draw_series(LineSeries::new(
            x.iter().copied().zip(q.iter().copied()),
            COLORS[0].stroke_width(4),
        ))
        .map_err(draw_err)?
        .label("periodic solution Q(t)")
        .legend(move |(x, y)| sample(x, y, COLORS[0].stroke_width(4)));
    legend(&mut chart, SeriesLabelPosition::UpperRight)
}

fn sensitivity(root: &Area, r: &Reconstruction) -> Result<(), PlotError> {
    let c = r.curves.as_ref().ok_or_else(|| no_curves(r))?;
    let p = c.sensitivity_s.as_ref().ok_or_else(|| {
        PlotError::NoData("the sensitivity is not unique (Floquet multiplier 1)".to_owned())
    })?;
    let x = percent(&c.t_s, r.period_s);
    let mut chart = chart_on(root, "Sensitivity coefficient P = dQ/dalpha")
        .build_cartesian_2d(0.0..100.0, range(p))
        .map_err(draw_err)?;
    mesh(&mut chart, CYCLE, "P = dQ/dalpha (s)")
        .y_label_formatter(&|v| format!("{v:.2e}"))
        .draw()
        .map_err(draw_err)?;
    chart
        .draw_series(LineSeries::new(
            x.iter().copied().zip(p.iter().copied()),
            COLORS[0].stroke_width(3),
        ))
        .map_err(draw_err)?;
    Ok(())
}

/// Reynolds numbers of the robust flow at the inlet and the report
/// fractions (the paper's along the segment, dashed, where it identifies
/// alpha), or the paper's alone; Womersley numbers along the segment.
fn reynolds_womersley(root: &Area, r: &Reconstruction) -> Result<(), PlotError> {
    let (re, paper) = match r.robust_flow.as_ref() {
        Some(f) => (&f.reynolds, r.reynolds.as_ref()),
        None => (r.reynolds.as_ref().ok_or_else(|| no_curves(r))?, None),
    };
    let wo = &r.womersley;
    let entries = 3 + 2 * usize::from(paper.is_some());
    let x = range(re.position_cm.iter().chain(&wo.position_cm));
    let all_re = re.mean.iter().chain(&re.peak);
    let paper_re = paper.into_iter().flat_map(|p| p.mean.iter().chain(&p.peak));
    let y = with_legend_room(range(all_re.chain(paper_re).chain([0.0].iter())), entries);
    let y2 = with_legend_room(range(wo.value.iter().chain([0.0].iter())), entries);
    let mut chart = chart_on(root, "Reynolds and Womersley numbers along the segment")
        .right_y_label_area_size(Y_LABELS)
        .build_cartesian_2d(x.clone(), y)
        .map_err(draw_err)?
        .set_secondary_coord(x, y2);
    mesh(
        &mut chart,
        "Distance from the start of the segment (cm)",
        "Reynolds number (dimensionless)",
    )
    .draw()
    .map_err(draw_err)?;
    chart
        .configure_secondary_axes()
        .label_style((FONT, TICKS))
        .axis_desc_style((FONT, AXIS))
        .y_desc("Womersley number (dimensionless)")
        .draw()
        .map_err(draw_err)?;
    let marked = r.robust_flow.is_some();
    let series = [
        ("Reynolds, time mean", &re.mean, COLORS[0]),
        ("Reynolds, peak", &re.peak, COLORS[1]),
    ];
    for (label, values, color) in series {
        let points: Vec<(f64, f64)> = re
            .position_cm
            .iter()
            .copied()
            .zip(values.iter().copied())
            .collect();
        chart
            .draw_series(LineSeries::new(points.clone(), color.stroke_width(3)))
            .map_err(draw_err)?
            .label(label)
            .legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 24, y)], color.stroke_width(3))
            });
        if marked {
            chart
                .draw_series(
                    points
                        .into_iter()
                        .map(|p| Circle::new(p, 6, color.filled())),
                )
                .map_err(draw_err)?;
        }
    }
    if let Some(p) = paper {
        for (label, values, color) in [
            ("paper's method, mean (dashed)", &p.mean, COLORS[0]),
            ("paper's method, peak (dashed)", &p.peak, COLORS[1]),
        ] {
            let style = color.mix(0.6).stroke_width(2);
            chart
                .draw_series(DashedLineSeries::new(
                    p.position_cm.iter().copied().zip(values.iter().copied()),
                    8,
                    5,
                    style,
                ))
                .map_err(draw_err)?
                .label(label)
                .legend(move |(x, y)| sample(x, y, style));
        }
    }
    let style = COLORS[2].stroke_width(3);
    chart
        .draw_secondary_series(DashedLineSeries::new(
            wo.position_cm.iter().copied().zip(wo.value.iter().copied()),
            8,
            5,
            style,
        ))
        .map_err(draw_err)?
        .label("Womersley (right axis)")
        .legend(move |(x, y)| sample(x, y, style));
    legend(&mut chart, SeriesLabelPosition::UpperRight)
}

fn consistency(root: &Area, r: &Reconstruction) -> Result<(), PlotError> {
    let profile = r.consistency_profile.as_ref().ok_or_else(|| {
        PlotError::NoData(
            r.reason
                .clone()
                .unwrap_or_else(|| "no feasible alpha".to_owned()),
        )
    })?;
    let points: Vec<(f64, f64)> = profile
        .alpha
        .iter()
        .zip(&profile.consistency)
        .filter_map(|(&a, i)| i.map(|i| (a.log10(), i)))
        .collect();
    if points.len() < 2 {
        return Err(PlotError::NoData(
            "I(alpha) is undefined over the feasible set".to_owned(),
        ));
    }
    // x is log10(alpha) on a linear axis: ticks land inside narrow ranges too.
    let (lo, hi) = (
        profile.alpha[0].log10(),
        profile.alpha[profile.alpha.len() - 1].log10(),
    );
    let y = with_legend_room(range(points.iter().map(|p| &p.1).chain([0.0].iter())), 2);
    let mut chart = chart_on(
        root,
        "Consistency functional I(alpha) over the feasible set",
    )
    .build_cartesian_2d(lo..hi, y.clone())
    .map_err(draw_err)?;
    mesh(&mut chart, "alpha (cm³/s²)", "I(alpha) ((cm³/s)² s)")
        .x_label_formatter(&|v| format!("{:.3e}", 10f64.powf(*v)))
        .y_label_formatter(&|v| format!("{v:.2e}"))
        .draw()
        .map_err(draw_err)?;
    chart
        .draw_series(LineSeries::new(points, COLORS[0].stroke_width(3)))
        .map_err(draw_err)?
        .label("I(alpha)")
        .legend(move |(x, y)| sample(x, y, COLORS[0].stroke_width(3)));
    if let Some(a) = r.alpha_opt {
        let style = COLORS[1].stroke_width(2);
        chart
            .draw_series(DashedLineSeries::new(
                [(a.log10(), y.start), (a.log10(), y.end)],
                6,
                4,
                style,
            ))
            .map_err(draw_err)?
            .label(format!("alpha_opt = {a:.4e}"))
            .legend(move |(x, y)| sample(x, y, style));
    }
    legend(&mut chart, SeriesLabelPosition::UpperRight)
}

fn robust_flow(root: &Area, r: &Reconstruction) -> Result<(), PlotError> {
    let rb = r.robust.as_ref().ok_or_else(|| {
        PlotError::NoData("the robust method was not run (options.method = \"paper\")".to_owned())
    })?;
    let c = rb.curves.as_ref().ok_or_else(|| {
        PlotError::NoData("the robust method found no pulsatile signal in the areas".to_owned())
    })?;
    let x = percent(&c.t_s, r.period_s);
    let paper = r.curves.as_ref().map(|p| &p.inlet_flow_cm3_s);
    let all = c
        .inlet_flow_cm3_s
        .iter()
        .chain(c.inlet_flow_q05_cm3_s.iter().flatten())
        .chain(c.inlet_flow_q95_cm3_s.iter().flatten())
        .chain(paper.into_iter().flatten());
    let entries = 2 + usize::from(paper.is_some());
    let caption = if paper.is_some() {
        "Inlet flow: robust estimate (5-95 % band) and the paper's method"
    } else {
        "Inlet flow: robust estimate with its 5-95 % band"
    };
    let mut chart = chart_on(root, caption)
        .build_cartesian_2d(0.0..100.0, with_legend_room(range(all), entries))
        .map_err(draw_err)?;
    mesh(&mut chart, CYCLE, "Inlet flow rate (cm³/s)")
        .draw()
        .map_err(draw_err)?;
    if let (Some(lo), Some(hi)) = (&c.inlet_flow_q05_cm3_s, &c.inlet_flow_q95_cm3_s) {
        let band_color = COLORS[0].mix(0.2);
        let outline: Vec<(f64, f64)> = x
            .iter()
            .copied()
            .zip(lo.iter().copied())
            .chain(x.iter().copied().zip(hi.iter().copied()).rev())
            .collect();
        chart
            .draw_series(std::iter::once(Polygon::new(outline, band_color.filled())))
            .map_err(draw_err)?
            .label("robust 5-95 % band")
            .legend(move |(x, y)| {
                Rectangle::new([(x, y - 5), (x + 24, y + 5)], band_color.filled())
            });
    }
    let style = COLORS[0].stroke_width(3);
    chart
        .draw_series(LineSeries::new(
            x.iter().copied().zip(c.inlet_flow_cm3_s.iter().copied()),
            style,
        ))
        .map_err(draw_err)?
        .label(format!(
            "robust (mean flow {:.1} cm³/s is a prior)",
            rb.mean_flow
        ))
        .legend(move |(x, y)| sample(x, y, style));
    if let Some(p) = paper {
        let style = COLORS[1].stroke_width(2);
        chart
            .draw_series(DashedLineSeries::new(
                x.iter().copied().zip(p.iter().copied()),
                8,
                5,
                style,
            ))
            .map_err(draw_err)?
            .label("paper's block method")
            .legend(move |(x, y)| sample(x, y, style));
    }
    legend(&mut chart, SeriesLabelPosition::UpperRight)
}

fn area_map(root: &Area, t: &AreaTable) -> Result<(), PlotError> {
    if t.positions_cm.len() < 2 || t.phases.is_empty() {
        return Err(PlotError::NoData("the area table is empty".to_owned()));
    }
    let (main, bar) = root.split_horizontally(SIZE.0 - 110);
    let s = range(t.areas_cm2.iter().flatten());
    let (x0, x1) = (t.positions_cm[0], t.positions_cm[t.positions_cm.len() - 1]);
    let mut chart = chart_on(&main, "Cross-sectional area S(t, x)")
        .build_cartesian_2d(x0..x1, 0.0..100.0)
        .map_err(draw_err)?;
    mesh(&mut chart, "Position along the centerline (cm)", CYCLE)
        .disable_mesh()
        .draw()
        .map_err(draw_err)?;
    let nx = t.positions_cm.len();
    let np = t.phases.len();
    let edge = |v: &[f64], k: usize, last: f64| -> (f64, f64) {
        let lo = if k == 0 {
            v[0]
        } else {
            0.5 * (v[k - 1] + v[k])
        };
        let hi = if k + 1 == v.len() {
            last
        } else {
            0.5 * (v[k] + v[k + 1])
        };
        (lo, hi)
    };
    let phases: Vec<f64> = t.phases.iter().map(|p| 100.0 * p).collect();
    let cells = (0..np).flat_map(|i| (0..nx).map(move |j| (i, j)));
    chart
        .draw_series(cells.map(|(i, j)| {
            let (xa, xb) = edge(&t.positions_cm, j, x1);
            let (ya, yb) = edge(&phases, i, 100.0);
            let color = ViridisRGB::get_color_normalized(t.areas_cm2[i][j], s.start, s.end);
            Rectangle::new([(xa, ya), (xb, yb)], color.filled())
        }))
        .map_err(draw_err)?;
    // Colour bar.
    let mut scale = ChartBuilder::on(&bar)
        .margin_top(50)
        .margin_bottom(72)
        .margin_right(10)
        .y_label_area_size(60)
        .caption("S (cm²)", (FONT, TICKS))
        .build_cartesian_2d(0.0..1.0, s.clone())
        .map_err(draw_err)?;
    scale
        .configure_mesh()
        .label_style((FONT, TICKS))
        .axis_desc_style((FONT, AXIS))
        .disable_mesh()
        .disable_x_axis()
        .y_label_style((FONT, TICKS))
        .y_label_formatter(&|v| format!("{v:.2}"))
        .draw()
        .map_err(draw_err)?;
    let steps = 64;
    scale
        .draw_series((0..steps).map(|k| {
            let a = s.start + (s.end - s.start) * k as f64 / steps as f64;
            let b = s.start + (s.end - s.start) * (k + 1) as f64 / steps as f64;
            Rectangle::new(
                [(0.0, a), (1.0, b)],
                ViridisRGB::get_color_normalized(a, s.start, s.end).filled(),
            )
        }))
        .map_err(draw_err)?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::engine::{AnalysisOptions, reconstruct};
    use crate::phantom::tube::PhantomSpec;

    fn texts(doc: &roxmltree::Document) -> Vec<String> {
        doc.descendants()
            .filter(|n| n.has_tag_name("text"))
            .map(|n| n.descendants().filter_map(|d| d.text()).collect::<String>())
            .collect()
    }

    /// Lines drawn with at least `min_points` points: the data, not the axes.
    fn data_lines(doc: &roxmltree::Document, min_points: usize) -> usize {
        doc.descendants()
            .filter(|n| n.has_tag_name("polyline"))
            .filter(|n| {
                n.attribute("points")
                    .is_some_and(|p| p.split_whitespace().count() >= min_points)
            })
            .count()
    }

    #[test]
    fn every_plot_is_well_formed_svg_with_axes_and_data() {
        let phantom = PhantomSpec::default().build().unwrap();
        let options = AnalysisOptions {
            harmonics: Some(8),
            ..Default::default()
        };
        let r = reconstruct(&phantom.table, &options).unwrap();
        let expect: [(&str, &[&str], usize); 7] = [
            (
                "robust_flow",
                &[
                    "Inlet flow rate (cm³/s)",
                    "robust 5-95 % band",
                    "paper's block method",
                ],
                1,
            ),
            (
                "local_flows",
                &[
                    "Cardiac cycle (% of R-R)",
                    "Local flow rate (cm³/s)",
                    "10 % of the segment",
                ],
                2,
            ),
            (
                "phase_picture",
                &[
                    "Cardiac cycle (% of R-R)",
                    "Flow rate Q (cm³/s)",
                    "periodic solution Q(t)",
                ],
                1,
            ),
            (
                "sensitivity",
                &["Cardiac cycle (% of R-R)", "P = dQ/dalpha (s)"],
                1,
            ),
            (
                "reynolds_womersley",
                &[
                    "Reynolds number (dimensionless)",
                    "Womersley number (dimensionless)",
                    "Reynolds, peak",
                ],
                0,
            ),
            (
                "consistency",
                &["alpha (cm³/s²)", "I(alpha) ((cm³/s)² s)", "alpha_opt"],
                1,
            ),
            (
                "areas",
                &[
                    "Position along the centerline (cm)",
                    "Cardiac cycle (% of R-R)",
                    "S (cm²)",
                ],
                0,
            ),
        ];
        for (name, labels, lines) in expect {
            let svg = render(name, &r, Some(&phantom.table)).unwrap();
            let doc = roxmltree::Document::parse(&svg)
                .unwrap_or_else(|e| panic!("{name}: not well-formed: {e}"));
            assert_eq!(doc.root_element().tag_name().name(), "svg");
            let t = texts(&doc);
            for l in labels {
                assert!(
                    t.iter().any(|s| s.contains(l)),
                    "{name}: no text '{l}' in {t:?}"
                );
            }
            assert!(
                data_lines(&doc, 20) >= lines,
                "{name}: fewer than {lines} data lines"
            );
            // Every text at least the tick size: 12 px or more as the
            // dashboard shows it (the browser test measures that).
            for n in doc.descendants().filter(|n| n.has_tag_name("text")) {
                let size: f64 = n
                    .attribute("font-size")
                    .and_then(|v| v.trim_end_matches("px").parse().ok())
                    .unwrap_or_else(|| panic!("{name}: a text without a size"));
                assert!(size >= MIN_TEXT_PX, "{name}: {size} px {:?}", n.text());
            }
            // One time axis: the cardiac cycle in % of R-R, never seconds.
            assert!(!t.iter().any(|s| s.contains("Time (s)")), "{name}");
        }
        // The robust band is a filled polygon.
        let svg = render("robust_flow", &r, None).unwrap();
        let doc = roxmltree::Document::parse(&svg).unwrap();
        assert!(
            doc.descendants().any(|n| n.has_tag_name("polygon")),
            "no band"
        );
        // The heat map has one cell per sample.
        let svg = render("areas", &r, Some(&phantom.table)).unwrap();
        let doc = roxmltree::Document::parse(&svg).unwrap();
        let cells = doc.descendants().filter(|n| n.has_tag_name("rect")).count();
        assert!(cells >= phantom.table.phases.len() * phantom.table.positions_cm.len());
        assert!(matches!(
            render("nope", &r, None),
            Err(PlotError::Unknown(_))
        ));
        assert!(matches!(
            render("areas", &r, None),
            Err(PlotError::NoData(_))
        ));
    }

    /// The 25 cm study the robust method measures (docs/method.md section 7):
    /// every plot is drawn, from the robust flow where the paper's method
    /// does not identify alpha, but for the three only that method gives.
    #[test]
    fn a_measured_long_segment_draws_every_plot_from_the_robust_flow() {
        let phantom = PhantomSpec {
            segment_length_cm: 25.0,
            temporal_window_s: 0.1,
            noise_cm2: 0.003,
            ..Default::default()
        }
        .build()
        .unwrap();
        let r = reconstruct(&phantom.table, &AnalysisOptions::default()).unwrap();
        assert!(r.robust.as_ref().unwrap().identified);
        assert!(r.curves.is_none(), "the paper's method identifies this one");
        for name in ["robust_flow", "local_flows", "reynolds_womersley", "areas"] {
            let svg = render(name, &r, Some(&phantom.table))
                .unwrap_or_else(|e| panic!("{name} not drawn: {e}"));
            let doc = roxmltree::Document::parse(&svg).unwrap();
            let t = texts(&doc);
            assert!(!t.iter().any(|s| s.contains("paper's")), "{name}: {t:?}");
        }
        // Local flows: three lines, each with its band.
        let svg = render("local_flows", &r, None).unwrap();
        let doc = roxmltree::Document::parse(&svg).unwrap();
        assert_eq!(data_lines(&doc, 50), 3);
        let polygons = doc
            .descendants()
            .filter(|n| n.has_tag_name("polygon"))
            .count();
        assert!(polygons >= 3, "{polygons} bands");
        assert!(
            texts(&doc)
                .iter()
                .any(|s| s.contains("90 % of the segment (22.5 cm)"))
        );
        // Reynolds at the inlet and the three positions, mean and peak, marked.
        let svg = render("reynolds_womersley", &r, None).unwrap();
        let doc = roxmltree::Document::parse(&svg).unwrap();
        let marks = doc
            .descendants()
            .filter(|n| n.has_tag_name("circle"))
            .count();
        assert!(marks >= 8, "{marks} markers");
        // The paper's own plots say why they are not drawn.
        for name in ["phase_picture", "sensitivity"] {
            assert!(
                matches!(render(name, &r, None), Err(PlotError::NoData(_))),
                "{name}"
            );
        }
    }

    #[test]
    fn plots_of_a_result_without_an_answer_say_why() {
        let phantom = PhantomSpec::default().build().unwrap();
        let options = AnalysisOptions {
            mean_flow_min_cm3_s: 1000.0,
            mean_flow_max_cm3_s: 2000.0,
            ..Default::default()
        };
        let r = reconstruct(&phantom.table, &options).unwrap();
        match render("local_flows", &r, None) {
            Err(PlotError::NoData(why)) => assert!(why.contains("1000"), "{why}"),
            other => panic!("expected NoData, got {other:?}"),
        }
    }
}
