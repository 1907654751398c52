//! One answer per analysis: whether the data measured the flow, which
//! method's numbers are the headline, and why, in words a clinician reads
//! and codes a script reads.
//!
//! What the data can determine (docs/method.md sections 2, 6 and 7): the wave
//! speed, from how the area harmonics change along the segment, and with
//! it the pulsatile flow; never the mean flow, which is a prior in the
//! robust method and set by the cardiac-output bounds in the paper's. So a
//! stroke volume or cardiac output is always marked as the prior it is.

use super::options::MeanFlowSource;
pub use super::result::{
    Basis, Figure, Figures, HeadlineMethod, Reason, ReasonCode, Verdict, VerdictKind,
};
use super::result::{CurvesBasis, Reconstruction, Status};
use super::window::WindowSource;

/// The phase change of the fundamental across the segment, 2 pi f L / c,
/// below which the wave speed is not identified (10 phases, sigma 0.003 cm^2;
/// docs/method.md section 7).
pub const MIN_PHASE_CHANGE_RAD: f64 = 0.24;
/// The adult wave speeds a needed length is quoted within, cm/s: the lower
/// end of the data's 90 % interval, held to a young adult's 5 m/s and an
/// older adult's 10 m/s (an unidentified estimate can sit anywhere).
const ADULT_WAVE_SPEED_CM_S: [f64; 2] = [500.0, 1000.0];

fn reason(code: ReasonCode, message: impl Into<String>) -> Reason {
    Reason {
        code,
        message: message.into(),
    }
}

fn m_s(cm_s: f64) -> String {
    format!("{:.1}", cm_s / 100.0)
}

/// The segment length the wave speed needs at `c_cm_s`, cm.
pub fn needed_length_cm(c_cm_s: f64, period_s: f64) -> f64 {
    MIN_PHASE_CHANGE_RAD * c_cm_s * period_s / (2.0 * std::f64::consts::PI)
}

/// The verdict on a finished reconstruction.
pub fn judge(r: &Reconstruction) -> Verdict {
    let mut reasons = Vec::new();
    let robust = r.robust.as_ref();
    let robust_measured = robust.is_some_and(|x| x.identified && x.curves.is_some());
    let robust_prior = robust.is_some_and(|x| x.curves_basis == Some(CurvesBasis::Prior));
    let paper_measured = r.status == Status::Ok && r.diagnostics.identified && r.curves.is_some();
    if let Some(x) = robust {
        if x.identified {
            reasons.push(reason(
                ReasonCode::WaveSpeedIdentified,
                "the area waves along the segment determine the wave speed",
            ));
        } else {
            reasons.push(reason(
                ReasonCode::WaveSpeedNotIdentified,
                x.curves_withheld
                    .clone()
                    .unwrap_or_else(|| "the data do not determine the wave speed".into()),
            ));
            if let Some(short) = too_short(r) {
                reasons.push(short);
            }
            if robust_prior {
                reasons.push(reason(
                    ReasonCode::WaveSpeedFromPrior,
                    "the flow curves rest on the wave-speed prior given in the options",
                ));
            }
        }
    }
    if r.status != Status::NotRun {
        if paper_measured {
            reasons.push(reason(
                ReasonCode::PaperIdentified,
                "the paper's method finds an interior, curved consistency minimum",
            ));
        } else {
            reasons.push(reason(
                ReasonCode::PaperNotIdentified,
                r.curves_withheld
                    .clone()
                    .or_else(|| r.reason.clone())
                    .unwrap_or_else(|| "the paper's method does not identify alpha".into()),
            ));
        }
    }
    if r.temporal_window_source == WindowSource::Default {
        reasons.push(reason(
            ReasonCode::TemporalWindowAssumed,
            format!(
                "the scanner's temporal window is not known; {:.0} ms is assumed",
                r.temporal_window_s * 1000.0
            ),
        ));
    }
    let (verdict, method) = if robust_measured {
        (VerdictKind::Measured, Some(HeadlineMethod::Robust))
    } else if paper_measured {
        (VerdictKind::Measured, Some(HeadlineMethod::Paper))
    } else if robust_prior {
        (VerdictKind::BoundedByPriors, Some(HeadlineMethod::Robust))
    } else {
        (VerdictKind::NotMeasurable, None)
    };
    let figures = figures(r, method);
    if figures.stroke_volume_ml.is_some() {
        let from = figures.mean_flow_prior.as_deref().unwrap_or("the prior");
        reasons.push(reason(
            ReasonCode::MeanFlowIsPrior,
            format!(
                "the mean flow (stroke volume, cardiac output) is not measurable from areas: it is the prior ({from})"
            ),
        ));
    }
    let headline = headline(r, verdict, method, &figures, &reasons);
    Verdict {
        verdict,
        headline,
        headline_method: method,
        figures,
        reasons,
    }
}

/// The wave speed a needed length is quoted at, cm/s.
fn reference_speed(r: &Reconstruction) -> f64 {
    let lower = r.robust.as_ref().and_then(|x| x.wave_speed_ci90_cm_s[0]);
    let [lo, hi] = ADULT_WAVE_SPEED_CM_S;
    lower.unwrap_or(lo).clamp(lo, hi)
}

/// The segment-length reason, when the segment is shorter than the wave
/// speed needs.
fn too_short(r: &Reconstruction) -> Option<Reason> {
    let c = reference_speed(r);
    let needed = needed_length_cm(c, r.period_s);
    (r.segment_length_cm < needed).then(|| {
        reason(
            ReasonCode::SegmentTooShort,
            format!(
                "{:.0} cm of aorta is too short to tell the wave speed: at {} m/s and {:.0} bpm it needs at least {:.0} cm",
                r.segment_length_cm,
                m_s(c),
                r.heart_rate_bpm,
                needed.ceil()
            ),
        )
    })
}

fn figures(r: &Reconstruction, method: Option<HeadlineMethod>) -> Figures {
    match method {
        Some(HeadlineMethod::Robust) => {
            let Some(x) = r.robust.as_ref() else {
                return Figures::default();
            };
            let basis = if x.identified {
                Basis::Measured
            } else {
                Basis::Prior
            };
            let on_prior = if x.identified {
                Basis::MeasuredOnPrior
            } else {
                Basis::Prior
            };
            let flow = r.robust_flow.as_ref();
            let banded = |value: f64, band: Option<[f64; 2]>| Figure {
                value,
                ci90: band.map(|[lo, hi]| [Some(lo), Some(hi)]),
                basis: on_prior,
            };
            Figures {
                wave_speed_m_s: x.wave_speed_cm_s.map(|c| Figure {
                    value: c / 100.0,
                    ci90: Some(x.wave_speed_ci90_cm_s.map(|e| e.map(|c| c / 100.0))),
                    basis,
                }),
                stroke_volume_ml: Some(prior(x.stroke_volume_ml)),
                cardiac_output_l_min: Some(prior(x.cardiac_output_l_min)),
                mean_flow_ml_s: Some(prior(x.mean_flow)),
                peak_flow_ml_s: flow.map(|f| banded(f.peak.flow_cm3_s, f.peak.band_cm3_s)),
                minimum_flow_ml_s: flow.map(|f| banded(f.minimum.flow_cm3_s, f.minimum.band_cm3_s)),
                backward_flow_fraction: flow
                    .map(|f| banded(f.backward_flow_fraction, f.backward_flow_fraction_band)),
                mean_flow_prior: Some(prior_words(r, x.mean_flow_source)),
            }
        }
        Some(HeadlineMethod::Paper) => Figures {
            wave_speed_m_s: r.wave_speed_cm_s.map(|c| Figure {
                value: c / 100.0,
                ci90: None,
                basis: Basis::Measured,
            }),
            stroke_volume_ml: r.mean_flow.map(|q| prior(q * r.period_s)),
            cardiac_output_l_min: r.mean_flow.map(|q| prior(q * 0.06)),
            mean_flow_ml_s: r.mean_flow.map(prior),
            mean_flow_prior: Some(format!(
                "the paper's mean-flow bounds {:.1}-{:.1} ml/s",
                r.options.mean_flow_min_cm3_s, r.options.mean_flow_max_cm3_s
            )),
            ..Figures::default()
        },
        None => Figures::default(),
    }
}

/// Where the robust method's mean flow comes from, in words: the
/// clinician's cardiac output or stroke volume with its source and date,
/// or the bounds' middle.
pub fn prior_words(r: &Reconstruction, source: MeanFlowSource) -> String {
    let o = &r.options;
    let given = |what: String| {
        let from = o
            .mean_flow_prior_source
            .as_deref()
            .map_or(String::new(), |s| format!(" from {s}"));
        let on = o
            .mean_flow_prior_date
            .as_deref()
            .map_or(String::new(), |d| format!(" ({d})"));
        format!("{what}{from}{on} given with the analysis")
    };
    match source {
        MeanFlowSource::PriorBoundsMidpoint => format!(
            "assumed: the middle of the mean-flow bounds {:.1}-{:.1} ml/s (no cardiac output given)",
            o.mean_flow_min_cm3_s, o.mean_flow_max_cm3_s
        ),
        MeanFlowSource::CardiacOutput | MeanFlowSource::StrokeVolume => match o.stroke_volume_ml {
            Some(v) => given(format!(
                "stroke volume {v:.0} ml (cardiac output {:.2} l/min at {:.0} bpm)",
                v * r.heart_rate_bpm / 1000.0,
                r.heart_rate_bpm
            )),
            None => given(format!(
                "cardiac output {} l/min",
                o.cardiac_output_l_min
                    .map_or("?".into(), |c| format!("{c:.2}"))
            )),
        },
    }
}

fn prior(value: f64) -> Figure {
    Figure {
        value,
        ci90: None,
        basis: Basis::Prior,
    }
}

fn headline(
    r: &Reconstruction,
    verdict: VerdictKind,
    method: Option<HeadlineMethod>,
    f: &Figures,
    reasons: &[Reason],
) -> String {
    let pwv = f.wave_speed_m_s.as_ref().map(|w| {
        let ci = match w.ci90 {
            Some([Some(lo), Some(hi)]) => format!(" (90 %: {lo:.1}-{hi:.1})"),
            _ => String::new(),
        };
        format!("pulse-wave velocity {:.1} m/s{ci}", w.value)
    });
    let by = match method {
        Some(HeadlineMethod::Robust) => "robust method",
        Some(HeadlineMethod::Paper) => "paper's method",
        None => "",
    };
    match verdict {
        VerdictKind::Measured => format!(
            "Flow measured ({by}): {}; pulsatile flow from the data, mean flow assumed.",
            pwv.unwrap_or_else(|| "wave speed identified".into())
        ),
        VerdictKind::BoundedByPriors => format!(
            "Flow not measured: the curves rest on the wave-speed prior{}, not on the data.",
            pwv.map(|p| format!(" ({p})")).unwrap_or_default()
        ),
        VerdictKind::NotMeasurable => {
            let why = reasons
                .iter()
                .find(|x| x.code == ReasonCode::SegmentTooShort)
                .map(|x| {
                    let needed = needed_length_cm(reference_speed(r), r.period_s);
                    format!(
                        "{}; analyse at least {:.0} cm",
                        x.message.split(':').next().unwrap_or(&x.message),
                        needed.ceil()
                    )
                })
                .unwrap_or_else(|| "the data determine neither the wave speed nor alpha".into());
            format!("Flow not measurable: {why}.")
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_needed_length_is_the_methods() {
        // docs/method.md section 7: about 19 cm at 5 m/s and 30 cm at 8 m/s (60 bpm).
        assert!((needed_length_cm(500.0, 1.0) - 19.1).abs() < 0.05);
        assert!((needed_length_cm(800.0, 1.0) - 30.6).abs() < 0.05);
        // A faster heart shortens it in proportion to the period.
        assert!((needed_length_cm(500.0, 0.5) - 9.55).abs() < 0.05);
    }
}
