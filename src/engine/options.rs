//! Analysis options (docs/method.md section 3). Every field is optional in JSON;
//! the defaults are the paper's.

use serde::{Deserialize, Serialize};

use super::error::{InputError, num};

/// Where the robust method's mean flow comes from: never from the areas,
/// which cannot determine it at realistic noise (docs/method.md section 6).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum MeanFlowSource {
    /// The middle of options.mean_flow_min_cm3_s and mean_flow_max_cm3_s.
    PriorBoundsMidpoint,
    /// options.cardiac_output_l_min.
    CardiacOutput,
    /// options.stroke_volume_ml, run as the cardiac output it gives at the
    /// table's heart rate.
    StrokeVolume,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct AnalysisOptions {
    /// Length of each of the two distal blocks, cm.
    pub block_length_cm: f64,
    /// Physiological bounds on the mean flow, cm³/s (cardiac output 4-6 l/min).
    pub mean_flow_min_cm3_s: f64,
    pub mean_flow_max_cm3_s: f64,
    /// Harmonics of the heart rate in the paper method's trigonometric fit
    /// of S in time. Null: chosen from the data ([`super::trig::choose_harmonics`]),
    /// and the result says which.
    pub harmonics: Option<usize>,
    pub blood_density_g_cm3: f64,
    pub blood_viscosity_poise: f64,
    /// Where along the segment local flows are reported (fractions of its length).
    pub report_fractions: Vec<f64>,
    /// The alpha search range, cm³/s². Null: from wave speeds of 0.1-50 m/s
    /// at the table's mean area (alpha = c² sqrt(S)).
    pub alpha_search_min: Option<f64>,
    pub alpha_search_max: Option<f64>,
    /// Points of the log-spaced alpha scan per decade.
    pub scan_points_per_decade: usize,
    /// Samples of the returned curves over one cycle (t = 0 and t = T both included).
    pub curve_points: usize,
    /// Which estimator(s) to run: the paper's block method, the robust one, or both.
    pub method: Method,
    /// A measured cardiac output, l/min: the robust method's mean flow.
    /// Null: the middle of the mean-flow bounds.
    pub cardiac_output_l_min: Option<f64>,
    /// A measured stroke volume, ml, instead of a cardiac output: the mean
    /// flow is it times the table's heart rate.
    pub stroke_volume_ml: Option<f64>,
    /// Where the clinician's cardiac output or stroke volume comes from
    /// ("echo", "MRI", ...) and when it was measured (YYYY-MM-DD): stated in
    /// the verdict and the report.
    pub mean_flow_prior_source: Option<String>,
    pub mean_flow_prior_date: Option<String>,
    /// The robust method's grid of wave speeds, cm/s.
    pub wave_speed_min_cm_s: f64,
    pub wave_speed_max_cm_s: f64,
    /// Log-normal prior on the wave speed for the robust method; null: none
    /// (the estimate and its interval come from the data alone).
    pub wave_speed_prior: Option<WaveSpeedPrior>,
    /// Relative standard deviation of the robust wave speed's model error
    /// (two-wave model vs. a nonlinear tube), added to its interval.
    pub wave_speed_model_error: f64,
    /// Draws of the parametric bootstrap for the robust flow band (0: no band).
    pub bootstrap_draws: usize,
    /// Seed of the bootstrap, so results are reproducible.
    pub bootstrap_seed: u64,
    /// The scanner's temporal window, seconds (full width at half maximum;
    /// 0: the phases are instantaneous samples). Null: the study's
    /// acquisition timing or the table's own, else a default (said so).
    pub temporal_window_s: Option<f64>,
}

/// The estimators `reconstruct` can run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Method {
    /// The paper's block method only.
    Paper,
    /// The robust estimator (docs/method.md section 6) only.
    Robust,
    /// Both.
    #[default]
    Both,
}

impl Method {
    pub fn runs_paper(self) -> bool {
        matches!(self, Method::Paper | Method::Both)
    }

    pub fn runs_robust(self) -> bool {
        matches!(self, Method::Robust | Method::Both)
    }
}

/// A log-normal prior on the pulse-wave velocity: ln c ~ N(ln median, sigma_log²).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct WaveSpeedPrior {
    pub median_cm_s: f64,
    pub sigma_log: f64,
}

impl Default for WaveSpeedPrior {
    fn default() -> Self {
        Self {
            median_cm_s: 500.0,
            sigma_log: 0.5,
        }
    }
}

impl Default for AnalysisOptions {
    fn default() -> Self {
        Self {
            block_length_cm: 1.0,
            mean_flow_min_cm3_s: 66.7,
            mean_flow_max_cm3_s: 100.0,
            harmonics: None,
            blood_density_g_cm3: 1.06,
            blood_viscosity_poise: 0.035,
            report_fractions: vec![0.1, 0.5, 0.9],
            alpha_search_min: None,
            alpha_search_max: None,
            scan_points_per_decade: 12,
            curve_points: 101,
            method: Method::Both,
            cardiac_output_l_min: None,
            stroke_volume_ml: None,
            mean_flow_prior_source: None,
            mean_flow_prior_date: None,
            wave_speed_min_cm_s: 100.0,
            wave_speed_max_cm_s: 5000.0,
            wave_speed_prior: None,
            wave_speed_model_error: 0.03,
            bootstrap_draws: 50,
            bootstrap_seed: 1,
            temporal_window_s: None,
        }
    }
}

/// The largest values a request may give (each bounds the work or memory a
/// job takes; openapi.yaml and docs/operations.md state the same).
pub mod limits {
    pub const HARMONICS: usize = 32;
    pub const REPORT_FRACTIONS: usize = 20;
    pub const SCAN_POINTS_PER_DECADE: usize = 100;
    pub const CURVE_POINTS: usize = 2001;
    pub const BOOTSTRAP_DRAWS: usize = 1000;
    /// Decades the alpha search range may span.
    pub const ALPHA_SEARCH_DECADES: f64 = 12.0;
    pub const BLOCK_LENGTH_CM: f64 = 100.0;
    pub const MEAN_FLOW_CM3_S: f64 = 1e6;
    pub const BLOOD_DENSITY_G_CM3: f64 = 10.0;
    pub const BLOOD_VISCOSITY_POISE: f64 = 10.0;
    pub const CARDIAC_OUTPUT_L_MIN: f64 = 100.0;
    pub const STROKE_VOLUME_ML: f64 = 1000.0;
    /// Characters of options.mean_flow_prior_source.
    pub const PRIOR_SOURCE_CHARS: usize = 64;
    pub const WAVE_SPEED_CM_S: f64 = 100_000.0;
    pub const PRIOR_SIGMA_LOG: f64 = 10.0;
    /// alpha (cm³/s²) beyond which no search is meaningful.
    pub const ALPHA: f64 = 1e15;
}

/// `v` finite and in (0, max].
/// A calendar date YYYY-MM-DD (month 1-12, day 1-31).
fn is_date(d: &str) -> bool {
    let b = d.as_bytes();
    let digits = |r: std::ops::Range<usize>| b[r].iter().all(u8::is_ascii_digit);
    if b.len() != 10
        || b[4] != b'-'
        || b[7] != b'-'
        || !digits(0..4)
        || !digits(5..7)
        || !digits(8..10)
    {
        return false;
    }
    let month: u32 = d[5..7].parse().unwrap_or(0);
    let day: u32 = d[8..10].parse().unwrap_or(0);
    (1..=12).contains(&month) && (1..=31).contains(&day)
}

fn positive_at_most(field: &str, v: f64, max: f64) -> Result<(), InputError> {
    if v.is_finite() && v > 0.0 && v <= max {
        Ok(())
    } else {
        Err(InputError::new(
            format!("options.{field}"),
            format!(
                "must be a positive finite number of at most {}, got {}",
                num(max),
                num(v)
            ),
        ))
    }
}

fn count_in(field: &str, v: usize, lo: usize, hi: usize) -> Result<(), InputError> {
    if (lo..=hi).contains(&v) {
        Ok(())
    } else {
        Err(InputError::new(
            format!("options.{field}"),
            format!("must be between {lo} and {hi}, got {v}"),
        ))
    }
}

/// The alpha scan's length grows with the decades of its range.
pub fn check_decades(lo: f64, hi: f64) -> Result<(), InputError> {
    let decades = (hi / lo).log10();
    if decades.is_finite() && decades <= limits::ALPHA_SEARCH_DECADES {
        Ok(())
    } else {
        Err(InputError::new(
            "options.alpha_search_max",
            format!(
                "the alpha search range [{}, {}] spans {} decades; at most {} are scanned",
                num(lo),
                num(hi),
                num((decades * 10.0).round() / 10.0),
                limits::ALPHA_SEARCH_DECADES
            ),
        ))
    }
}

impl AnalysisOptions {
    /// Checks the options on their own; checks against a table (enough
    /// phases, long enough segment) are in [`AnalysisOptions::validate_for`].
    pub fn validate(&self) -> Result<(), InputError> {
        positive_at_most(
            "block_length_cm",
            self.block_length_cm,
            limits::BLOCK_LENGTH_CM,
        )?;
        self.check_mean_flow()?;
        if let Some(h) = self.harmonics {
            count_in("harmonics", h, 1, limits::HARMONICS)?;
        }
        positive_at_most(
            "blood_density_g_cm3",
            self.blood_density_g_cm3,
            limits::BLOOD_DENSITY_G_CM3,
        )?;
        positive_at_most(
            "blood_viscosity_poise",
            self.blood_viscosity_poise,
            limits::BLOOD_VISCOSITY_POISE,
        )?;
        self.check_report_fractions()?;
        self.check_alpha_search()?;
        count_in(
            "scan_points_per_decade",
            self.scan_points_per_decade,
            2,
            limits::SCAN_POINTS_PER_DECADE,
        )?;
        count_in("curve_points", self.curve_points, 3, limits::CURVE_POINTS)?;
        if let Some(co) = self.cardiac_output_l_min {
            positive_at_most("cardiac_output_l_min", co, limits::CARDIAC_OUTPUT_L_MIN)?;
        }
        self.check_mean_flow_prior()?;
        self.check_wave_speed()?;
        if let Some(w) = self.temporal_window_s {
            crate::engine::window::check_width("options.temporal_window_s", w, f64::INFINITY)?;
        }
        if self.bootstrap_draws > limits::BOOTSTRAP_DRAWS {
            return Err(InputError::new(
                "options.bootstrap_draws",
                format!(
                    "must be at most {}, got {}",
                    limits::BOOTSTRAP_DRAWS,
                    self.bootstrap_draws
                ),
            ));
        }
        Ok(())
    }

    /// The mean-flow bounds: each in range, min below max.
    fn check_mean_flow(&self) -> Result<(), InputError> {
        positive_at_most(
            "mean_flow_min_cm3_s",
            self.mean_flow_min_cm3_s,
            limits::MEAN_FLOW_CM3_S,
        )?;
        positive_at_most(
            "mean_flow_max_cm3_s",
            self.mean_flow_max_cm3_s,
            limits::MEAN_FLOW_CM3_S,
        )?;
        if self.mean_flow_min_cm3_s >= self.mean_flow_max_cm3_s {
            return Err(InputError::new(
                "options.mean_flow_min_cm3_s",
                format!(
                    "must be below mean_flow_max_cm3_s, got min {} >= max {}",
                    num(self.mean_flow_min_cm3_s),
                    num(self.mean_flow_max_cm3_s)
                ),
            ));
        }
        Ok(())
    }

    /// At most so many report positions, each a fraction of the segment.
    fn check_report_fractions(&self) -> Result<(), InputError> {
        if self.report_fractions.len() > limits::REPORT_FRACTIONS {
            return Err(InputError::new(
                "options.report_fractions",
                format!(
                    "at most {} positions can be reported, got {}",
                    limits::REPORT_FRACTIONS,
                    self.report_fractions.len()
                ),
            ));
        }
        for (i, &f) in self.report_fractions.iter().enumerate() {
            if !f.is_finite() || !(0.0..=1.0).contains(&f) {
                return Err(InputError::new(
                    format!("options.report_fractions[{i}]"),
                    format!(
                        "must be a fraction of the segment length in [0, 1], got {}",
                        num(f)
                    ),
                ));
            }
        }
        Ok(())
    }

    /// The alpha search range, where given: in range, min below max, not too wide.
    fn check_alpha_search(&self) -> Result<(), InputError> {
        if let Some(a) = self.alpha_search_min {
            positive_at_most("alpha_search_min", a, limits::ALPHA)?;
        }
        if let Some(a) = self.alpha_search_max {
            positive_at_most("alpha_search_max", a, limits::ALPHA)?;
        }
        if let (Some(lo), Some(hi)) = (self.alpha_search_min, self.alpha_search_max) {
            if lo >= hi {
                return Err(InputError::new(
                    "options.alpha_search_min",
                    format!(
                        "must be below alpha_search_max, got min {} >= max {}",
                        num(lo),
                        num(hi)
                    ),
                ));
            }
            check_decades(lo, hi)?;
        }
        Ok(())
    }

    /// The wave-speed grid, its prior and its model error.
    fn check_wave_speed(&self) -> Result<(), InputError> {
        positive_at_most(
            "wave_speed_min_cm_s",
            self.wave_speed_min_cm_s,
            limits::WAVE_SPEED_CM_S,
        )?;
        positive_at_most(
            "wave_speed_max_cm_s",
            self.wave_speed_max_cm_s,
            limits::WAVE_SPEED_CM_S,
        )?;
        if self.wave_speed_min_cm_s >= self.wave_speed_max_cm_s {
            return Err(InputError::new(
                "options.wave_speed_min_cm_s",
                format!(
                    "must be below wave_speed_max_cm_s, got min {} >= max {}",
                    num(self.wave_speed_min_cm_s),
                    num(self.wave_speed_max_cm_s)
                ),
            ));
        }
        if let Some(p) = &self.wave_speed_prior {
            positive_at_most(
                "wave_speed_prior.median_cm_s",
                p.median_cm_s,
                limits::WAVE_SPEED_CM_S,
            )?;
            positive_at_most(
                "wave_speed_prior.sigma_log",
                p.sigma_log,
                limits::PRIOR_SIGMA_LOG,
            )?;
        }
        let m = self.wave_speed_model_error;
        if !m.is_finite() || !(0.0..=1.0).contains(&m) {
            return Err(InputError::new(
                "options.wave_speed_model_error",
                format!("must be a relative error in [0, 1], got {}", num(m)),
            ));
        }
        Ok(())
    }

    /// A stroke volume and its source and date, checked: one prior, a short
    /// printable source, a calendar date.
    fn check_mean_flow_prior(&self) -> Result<(), InputError> {
        let err = |field: &str, why: String| Err(InputError::new(format!("options.{field}"), why));
        if let Some(sv) = self.stroke_volume_ml {
            positive_at_most("stroke_volume_ml", sv, limits::STROKE_VOLUME_ML)?;
            if self.cardiac_output_l_min.is_some() {
                return err(
                    "stroke_volume_ml",
                    "give a cardiac output or a stroke volume, not both".into(),
                );
            }
        }
        let given = self.cardiac_output_l_min.is_some() || self.stroke_volume_ml.is_some();
        if let Some(src) = &self.mean_flow_prior_source {
            let n = src.chars().count();
            if n == 0 || n > limits::PRIOR_SOURCE_CHARS || src.chars().any(char::is_control) {
                return err(
                    "mean_flow_prior_source",
                    format!(
                        "must be 1-{} printable characters",
                        limits::PRIOR_SOURCE_CHARS
                    ),
                );
            }
        }
        if let Some(d) = &self.mean_flow_prior_date
            && !is_date(d)
        {
            return err(
                "mean_flow_prior_date",
                format!(
                    "must be a date YYYY-MM-DD, got '{}'",
                    d.chars().take(20).collect::<String>()
                ),
            );
        }
        if !given && (self.mean_flow_prior_source.is_some() || self.mean_flow_prior_date.is_some())
        {
            return err(
                "mean_flow_prior_source",
                "a source or date needs cardiac_output_l_min or stroke_volume_ml".into(),
            );
        }
        Ok(())
    }

    /// These options with a stroke volume turned into the cardiac output it
    /// gives at `heart_rate_bpm` (what the estimators take).
    pub fn at_heart_rate(&self, heart_rate_bpm: f64) -> Self {
        let mut o = self.clone();
        if let Some(sv) = self.stroke_volume_ml {
            o.cardiac_output_l_min = Some(sv * heart_rate_bpm / 1000.0);
            o.stroke_volume_ml = None;
        }
        o
    }

    /// The mean flow the robust method assumes, cm³/s, and where it comes from.
    pub fn prior_mean_flow(&self) -> (f64, MeanFlowSource) {
        match self.cardiac_output_l_min {
            Some(co) => (co * 1000.0 / 60.0, MeanFlowSource::CardiacOutput),
            None => (
                0.5 * (self.mean_flow_min_cm3_s + self.mean_flow_max_cm3_s),
                MeanFlowSource::PriorBoundsMidpoint,
            ),
        }
    }

    /// Checks that the paper's method can be applied to a table with `phases`
    /// phases over a segment of `length_cm`.
    pub fn validate_for(&self, phases: usize, length_cm: f64) -> Result<(), InputError> {
        self.validate()?;
        let harmonics = self.harmonics.unwrap_or(1);
        let need = 2 * harmonics + 1;
        if phases < need {
            return Err(InputError::new(
                "phases",
                format!(
                    "{harmonics} harmonics need at least {need} phases, the table has {phases}"
                ),
            ));
        }
        if length_cm < 2.0 * self.block_length_cm * (1.0 - 1e-9) {
            return Err(InputError::new(
                "positions_cm",
                format!(
                    "the segment ({} cm) is shorter than two blocks of {} cm",
                    num(length_cm),
                    num(self.block_length_cm)
                ),
            ));
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bad_options_name_their_field() {
        let d = AnalysisOptions::default();
        assert!(d.validate().is_ok());
        let check = |o: AnalysisOptions, field: &str| {
            let e = o.validate_for(10, 10.0).unwrap_err();
            assert_eq!(e.field, field, "{e}");
        };
        check(
            AnalysisOptions {
                mean_flow_min_cm3_s: 100.0,
                ..d.clone()
            },
            "options.mean_flow_min_cm3_s",
        );
        check(
            AnalysisOptions {
                block_length_cm: -1.0,
                ..d.clone()
            },
            "options.block_length_cm",
        );
        check(
            AnalysisOptions {
                harmonics: Some(0),
                ..d.clone()
            },
            "options.harmonics",
        );
        check(
            AnalysisOptions {
                harmonics: Some(5),
                ..d.clone()
            },
            "phases",
        );
        check(
            AnalysisOptions {
                block_length_cm: 6.0,
                ..d.clone()
            },
            "positions_cm",
        );
        check(
            AnalysisOptions {
                alpha_search_min: Some(5.0),
                alpha_search_max: Some(1.0),
                ..d.clone()
            },
            "options.alpha_search_min",
        );
        check(
            AnalysisOptions {
                report_fractions: vec![0.5, 1.5],
                ..d.clone()
            },
            "options.report_fractions[1]",
        );
        check(
            AnalysisOptions {
                blood_viscosity_poise: f64::NAN,
                ..d.clone()
            },
            "options.blood_viscosity_poise",
        );
        assert!(
            AnalysisOptions {
                harmonics: Some(4),
                ..d
            }
            .validate_for(9, 2.0)
            .is_ok()
        );
    }

    #[test]
    fn robust_options_name_their_field() {
        let d = AnalysisOptions::default();
        let check = |o: AnalysisOptions, field: &str| {
            let e = o.validate().unwrap_err();
            assert_eq!(e.field, field, "{e}");
        };
        check(
            AnalysisOptions {
                cardiac_output_l_min: Some(-1.0),
                ..d.clone()
            },
            "options.cardiac_output_l_min",
        );
        check(
            AnalysisOptions {
                wave_speed_min_cm_s: 6000.0,
                ..d.clone()
            },
            "options.wave_speed_min_cm_s",
        );
        check(
            AnalysisOptions {
                wave_speed_prior: Some(WaveSpeedPrior {
                    sigma_log: 0.0,
                    ..Default::default()
                }),
                ..d.clone()
            },
            "options.wave_speed_prior.sigma_log",
        );
        check(
            AnalysisOptions {
                wave_speed_model_error: 1.5,
                ..d.clone()
            },
            "options.wave_speed_model_error",
        );
        check(
            AnalysisOptions {
                bootstrap_draws: 20_000,
                ..d.clone()
            },
            "options.bootstrap_draws",
        );
        assert_eq!(
            d.prior_mean_flow(),
            (83.35, MeanFlowSource::PriorBoundsMidpoint)
        );
        let co = AnalysisOptions {
            cardiac_output_l_min: Some(6.0),
            ..d
        };
        assert_eq!(co.prior_mean_flow(), (100.0, MeanFlowSource::CardiacOutput));
    }

    #[test]
    fn a_clinicians_prior_is_checked_and_a_stroke_volume_becomes_a_cardiac_output() {
        let d = AnalysisOptions::default();
        let sv = AnalysisOptions {
            stroke_volume_ml: Some(70.0),
            mean_flow_prior_source: Some("echo".into()),
            mean_flow_prior_date: Some("2026-11-30".into()),
            ..d.clone()
        };
        sv.validate().unwrap();
        // 70 ml at 72 bpm: 5.04 l/min, 84 ml/s.
        let at = sv.at_heart_rate(72.0);
        assert!((at.cardiac_output_l_min.unwrap() - 5.04).abs() < 1e-12);
        assert!((at.prior_mean_flow().0 - 84.0).abs() < 1e-9);
        let refused = |o: AnalysisOptions, field: &str| {
            let e = o.validate().unwrap_err();
            assert_eq!(e.field, field, "{e}");
        };
        refused(
            AnalysisOptions {
                cardiac_output_l_min: Some(5.0),
                ..sv.clone()
            },
            "options.stroke_volume_ml",
        );
        for bad in ["30/11/2026", "2026-13-01", "2026-11-3x", ""] {
            refused(
                AnalysisOptions {
                    mean_flow_prior_date: Some(bad.into()),
                    ..sv.clone()
                },
                "options.mean_flow_prior_date",
            );
        }
        refused(
            AnalysisOptions {
                mean_flow_prior_source: Some("x".repeat(65)),
                ..sv.clone()
            },
            "options.mean_flow_prior_source",
        );
        refused(
            AnalysisOptions {
                mean_flow_prior_source: Some("echo".into()),
                ..d
            },
            "options.mean_flow_prior_source",
        );
    }

    #[test]
    fn sizes_and_ranges_have_limits() {
        let d = AnalysisOptions::default();
        let check = |o: AnalysisOptions, field: &str| {
            let e = o.validate().unwrap_err();
            assert_eq!(e.field, field, "{e}");
            assert!(e.message.len() < 200, "{e}");
        };
        check(
            AnalysisOptions {
                report_fractions: vec![0.5; 100_000],
                ..d.clone()
            },
            "options.report_fractions",
        );
        check(
            AnalysisOptions {
                curve_points: 10_000,
                ..d.clone()
            },
            "options.curve_points",
        );
        check(
            AnalysisOptions {
                bootstrap_draws: 1001,
                ..d.clone()
            },
            "options.bootstrap_draws",
        );
        check(
            AnalysisOptions {
                mean_flow_max_cm3_s: 1e300,
                ..d.clone()
            },
            "options.mean_flow_max_cm3_s",
        );
        check(
            AnalysisOptions {
                alpha_search_min: Some(1.0),
                alpha_search_max: Some(1e14),
                ..d
            },
            "options.alpha_search_max",
        );
    }

    #[test]
    fn method_and_prior_read_from_json() {
        let o: AnalysisOptions =
            serde_json::from_str(r#"{"method": "robust", "wave_speed_prior": {}}"#).unwrap();
        assert_eq!(o.method, Method::Robust);
        assert_eq!(o.wave_speed_prior, Some(WaveSpeedPrior::default()));
        assert_eq!(AnalysisOptions::default().method, Method::Both);
        assert!(serde_json::from_str::<AnalysisOptions>(r#"{"method": "fast"}"#).is_err());
        let e = serde_json::from_str::<AnalysisOptions>(r#"{"wave_speed_prior": {"mu": 1}}"#)
            .unwrap_err();
        assert!(e.to_string().contains("mu"), "{e}");
    }

    #[test]
    fn unknown_option_names_are_refused() {
        let e = serde_json::from_str::<AnalysisOptions>(r#"{"harmonic": 3}"#).unwrap_err();
        assert!(e.to_string().contains("harmonic"), "{e}");
        let o: AnalysisOptions = serde_json::from_str(r#"{"harmonics": 8}"#).unwrap();
        assert_eq!(o.harmonics, Some(8));
        assert_eq!(o.block_length_cm, 1.0);
    }
}
