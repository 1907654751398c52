//! The area table S(t, x): the contract shared by the CLI, the API, imaging
//! and the tests (docs/method.md section 3).

use serde::{Deserialize, Serialize};

use super::error::{InputError, num};

/// The largest tables accepted (openapi.yaml and docs/operations.md state the same):
/// a 4D CTA gives 10-40 phases and a position per millimetre over 10-50 cm.
pub mod limits {
    pub const PHASES: usize = 100;
    pub const POSITIONS: usize = 2000;
    /// phases x positions.
    pub const CELLS: usize = 100_000;
    /// |position| and the segment's length, cm.
    pub const POSITION_CM: f64 = 1000.0;
    pub const SEGMENT_CM: f64 = 100.0;
    /// The smallest spacing of adjacent positions, cm.
    pub const SPACING_CM: f64 = 1e-3;
    /// Areas, cm².
    pub const AREA_MIN_CM2: f64 = 1e-4;
    pub const AREA_MAX_CM2: f64 = 1000.0;
    /// CSV rows (one per cell).
    pub const CSV_ROWS: usize = CELLS;
}

/// Cross-sectional areas of one vessel segment over one cardiac cycle.
/// `areas_cm2[i][j]` is the area at phase `phases[i]` (fraction of the R-R
/// interval) and position `positions_cm[j]` (x = 0 nearest the heart).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AreaTable {
    pub heart_rate_bpm: f64,
    pub phases: Vec<f64>,
    pub positions_cm: Vec<f64>,
    pub areas_cm2: Vec<Vec<f64>>,
    /// The scanner's temporal window the phase images were reconstructed
    /// over, seconds (its full width at half maximum; 0: instantaneous
    /// samples), when the table's maker knows it. A phantom table states it;
    /// a measured one carries the study's.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub temporal_window_s: Option<f64>,
    /// The length along the segment over which the table's maker shares an
    /// area error (the integrated correlation length of its smoothing), mm,
    /// when it knows it: a segmented table states its wall smoother's. The
    /// robust estimator takes at least this much correlation.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub error_correlation_mm: Option<f64>,
    /// The standard deviation of one phase's area error at each position,
    /// cm², when the table's maker can tell it (a segmented table reads it
    /// from the images: the contours' scatter between neighbouring slices,
    /// through its smoothing). With `error_correlation_mm` it is the
    /// shape of the covariance the robust estimator fits with (its scale
    /// comes from the fit's residual, so what the model leaves unexplained
    /// stays in the interval).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub area_error_sd_cm2: Option<Vec<f64>>,
}

impl AreaTable {
    /// Cardiac period in seconds.
    pub fn period_s(&self) -> f64 {
        60.0 / self.heart_rate_bpm
    }

    /// `error_correlation_mm` in the table's position steps (at least 1).
    pub fn error_correlation_samples(&self) -> f64 {
        let steps = self.positions_cm.len().saturating_sub(1).max(1) as f64;
        let step_mm = 10.0 * self.length_cm() / steps;
        match self.error_correlation_mm {
            Some(l) if step_mm > 0.0 && l.is_finite() => (l / step_mm).max(1.0),
            _ => 1.0,
        }
    }

    fn validate_error_sd(&self, sd: &[f64]) -> Result<(), InputError> {
        if sd.len() != self.positions_cm.len() {
            return Err(InputError::new(
                "area_error_sd_cm2",
                format!(
                    "must have one value per position: {} positions but {} values",
                    self.positions_cm.len(),
                    sd.len()
                ),
            ));
        }
        match sd
            .iter()
            .position(|v| !v.is_finite() || *v <= 0.0 || *v > limits::AREA_MAX_CM2)
        {
            Some(j) => Err(InputError::new(
                format!("area_error_sd_cm2[{j}]"),
                format!(
                    "must be a positive area of at most {} cm², got {}",
                    limits::AREA_MAX_CM2,
                    num(sd[j])
                ),
            )),
            None => Ok(()),
        }
    }

    /// Segment length in cm.
    pub fn length_cm(&self) -> f64 {
        match (self.positions_cm.first(), self.positions_cm.last()) {
            (Some(a), Some(b)) => b - a,
            _ => 0.0,
        }
    }

    /// Checks the table's shape and values; the first problem found is
    /// returned with the path of the value at fault.
    pub fn validate(&self) -> Result<(), InputError> {
        self.validate_heart_rate()?;
        self.validate_phases()?;
        if self.positions_cm.len() < 2 {
            return Err(InputError::new(
                "positions_cm",
                format!(
                    "needs at least 2 positions along the centerline, got {}",
                    self.positions_cm.len()
                ),
            ));
        }
        self.validate_positions()?;
        let cells = self.phases.len() * self.positions_cm.len();
        if cells > limits::CELLS {
            return Err(InputError::new(
                "areas_cm2",
                format!(
                    "{} phases x {} positions is {cells} areas; at most {} are accepted",
                    self.phases.len(),
                    self.positions_cm.len(),
                    limits::CELLS
                ),
            ));
        }
        if let Some(l) = self.error_correlation_mm
            && (!l.is_finite() || l < 0.0 || l > 10.0 * self.length_cm())
        {
            return Err(InputError::new(
                "error_correlation_mm",
                format!(
                    "{l} mm is not a length along the segment (0 to its {:.1} cm)",
                    self.length_cm()
                ),
            ));
        }
        if let Some(sd) = &self.area_error_sd_cm2 {
            self.validate_error_sd(sd)?;
        }
        if let Some(w) = self.temporal_window_s {
            crate::engine::window::check_width("temporal_window_s", w, self.period_s())?;
        }
        self.validate_areas()?;
        Ok(())
    }

    /// A finite heart rate in the physiological range.
    fn validate_heart_rate(&self) -> Result<(), InputError> {
        let hr = self.heart_rate_bpm;
        if !hr.is_finite() || hr <= 0.0 {
            return Err(InputError::new(
                "heart_rate_bpm",
                format!(
                    "must be a positive finite number of beats per minute, got {}",
                    num(hr)
                ),
            ));
        }
        if !(20.0..=250.0).contains(&hr) {
            return Err(InputError::new(
                "heart_rate_bpm",
                format!("{} bpm is outside the physiological range 20-250", num(hr)),
            ));
        }
        Ok(())
    }

    /// At least one phase, at most so many, increasing strictly in [0, 1).
    fn validate_phases(&self) -> Result<(), InputError> {
        if self.phases.is_empty() {
            return Err(InputError::new("phases", "must not be empty"));
        }
        if self.phases.len() > limits::PHASES {
            return Err(InputError::new(
                "phases",
                format!(
                    "at most {} phases are accepted, got {}",
                    limits::PHASES,
                    self.phases.len()
                ),
            ));
        }
        for (i, &p) in self.phases.iter().enumerate() {
            if !p.is_finite() || !(0.0..1.0).contains(&p) {
                return Err(InputError::new(
                    format!("phases[{i}]"),
                    format!(
                        "must be a fraction of the R-R interval in [0, 1), got {}",
                        num(p)
                    ),
                ));
            }
            if i > 0 && p <= self.phases[i - 1] {
                return Err(InputError::new(
                    format!("phases[{i}]"),
                    format!(
                        "phases must increase strictly, but {} follows {}",
                        num(p),
                        num(self.phases[i - 1])
                    ),
                ));
            }
        }
        Ok(())
    }

    /// One row per phase, one positive area in range per position.
    fn validate_areas(&self) -> Result<(), InputError> {
        if self.areas_cm2.len() != self.phases.len() {
            return Err(InputError::new(
                "areas_cm2",
                format!(
                    "must have one row per phase: {} phases but {} rows",
                    self.phases.len(),
                    self.areas_cm2.len()
                ),
            ));
        }
        let nx = self.positions_cm.len();
        for (i, row) in self.areas_cm2.iter().enumerate() {
            if row.len() != nx {
                return Err(InputError::new(
                    format!("areas_cm2[{i}]"),
                    format!(
                        "must have one area per position: {nx} positions but {} values",
                        row.len()
                    ),
                ));
            }
            for (j, &s) in row.iter().enumerate() {
                if !s.is_finite() || s <= 0.0 {
                    return Err(InputError::new(
                        format!("areas_cm2[{i}][{j}]"),
                        format!("must be a positive finite area in cm², got {}", num(s)),
                    ));
                }
                if !(limits::AREA_MIN_CM2..=limits::AREA_MAX_CM2).contains(&s) {
                    return Err(InputError::new(
                        format!("areas_cm2[{i}][{j}]"),
                        format!(
                            "must be an area between {} and {} cm², got {}",
                            num(limits::AREA_MIN_CM2),
                            num(limits::AREA_MAX_CM2),
                            num(s)
                        ),
                    ));
                }
            }
        }
        Ok(())
    }

    /// Positions: at most [`limits::POSITIONS`], finite, within
    /// [`limits::POSITION_CM`], increasing by at least [`limits::SPACING_CM`],
    /// over at most [`limits::SEGMENT_CM`] (the work of both methods grows
    /// with the segment's length over its spacing).
    fn validate_positions(&self) -> Result<(), InputError> {
        let x = &self.positions_cm;
        if x.len() > limits::POSITIONS {
            return Err(InputError::new(
                "positions_cm",
                format!(
                    "at most {} positions are accepted, got {}",
                    limits::POSITIONS,
                    x.len()
                ),
            ));
        }
        for (j, &v) in x.iter().enumerate() {
            if !v.is_finite() || v.abs() > limits::POSITION_CM {
                return Err(InputError::new(
                    format!("positions_cm[{j}]"),
                    format!(
                        "must be a finite position within ±{} cm, got {}",
                        num(limits::POSITION_CM),
                        num(v)
                    ),
                ));
            }
            if j > 0 && v <= x[j - 1] {
                return Err(InputError::new(
                    format!("positions_cm[{j}]"),
                    format!(
                        "positions must increase strictly, but {} follows {}",
                        num(v),
                        num(x[j - 1])
                    ),
                ));
            }
            if j > 0 && v - x[j - 1] < limits::SPACING_CM {
                return Err(InputError::new(
                    format!("positions_cm[{j}]"),
                    format!(
                        "positions must be at least {} cm apart, but {} follows {}",
                        num(limits::SPACING_CM),
                        num(v),
                        num(x[j - 1])
                    ),
                ));
            }
        }
        let length = self.length_cm();
        if length > limits::SEGMENT_CM {
            return Err(InputError::new(
                "positions_cm",
                format!(
                    "the segment is {} cm long; at most {} cm is accepted",
                    num(length),
                    num(limits::SEGMENT_CM)
                ),
            ));
        }
        Ok(())
    }

    /// Reads `phase,position_cm,area_cm2` rows (a header line is required; rows
    /// may come in any order but must form a complete grid).
    pub fn from_csv(text: &str, heart_rate_bpm: f64) -> Result<Self, InputError> {
        let mut reader = csv::ReaderBuilder::new()
            .trim(csv::Trim::All)
            .comment(Some(b'#'))
            .from_reader(text.as_bytes());
        let headers = reader
            .headers()
            .map_err(|e| InputError::new("csv", format!("cannot read the header line: {e}")))?
            .clone();
        let want = ["phase", "position_cm", "area_cm2"];
        let col = |name: &str| headers.iter().position(|h| h == name);
        let idx: Vec<usize> = want
            .iter()
            .map(|w| {
                col(w).ok_or_else(|| {
                    InputError::new(
                        "csv",
                        format!("the header must name the columns phase,position_cm,area_cm2; '{w}' is missing"),
                    )
                })
            })
            .collect::<Result<_, _>>()?;
        let mut rows: Vec<(f64, f64, f64)> = Vec::new();
        for (k, rec) in reader.records().enumerate() {
            let line = k + 2;
            if k >= limits::CSV_ROWS {
                return Err(InputError::new(
                    "csv",
                    format!("at most {} data rows are accepted", limits::CSV_ROWS),
                ));
            }
            let rec =
                rec.map_err(|e| InputError::new(format!("csv line {line}"), e.to_string()))?;
            let mut vals = [0.0; 3];
            for (v, (&c, name)) in vals.iter_mut().zip(idx.iter().zip(want)) {
                let cell = rec.get(c).unwrap_or("");
                *v = cell.parse::<f64>().map_err(|_| {
                    InputError::new(
                        format!("csv line {line}, column {name}"),
                        format!("expected a number, got '{cell}'"),
                    )
                })?;
            }
            rows.push((vals[0], vals[1], vals[2]));
        }
        if rows.is_empty() {
            return Err(InputError::new("csv", "has no data rows"));
        }
        let mut phases: Vec<f64> = rows.iter().map(|r| r.0).collect();
        let mut positions: Vec<f64> = rows.iter().map(|r| r.1).collect();
        for v in [&mut phases, &mut positions] {
            v.sort_by(f64::total_cmp);
            v.dedup();
        }
        let (np, nx) = (phases.len(), positions.len());
        // Before the grid is allocated: scattered rows would ask for np x nx cells.
        if np.checked_mul(nx) != Some(rows.len()) {
            return Err(InputError::new(
                "csv",
                format!(
                    "rows must form a complete grid: {np} phases x {nx} positions needs {} rows, got {}",
                    np.saturating_mul(nx),
                    rows.len()
                ),
            ));
        }
        let mut areas = vec![vec![f64::NAN; nx]; np];
        let find = |v: &[f64], x: f64| v.binary_search_by(|p| p.total_cmp(&x)).ok();
        for (k, &(p, x, s)) in rows.iter().enumerate() {
            let (Some(i), Some(j)) = (find(&phases, p), find(&positions, x)) else {
                continue;
            };
            if !areas[i][j].is_nan() {
                return Err(InputError::new(
                    format!("csv line {}", k + 2),
                    format!("duplicate row for phase {}, position {} cm", num(p), num(x)),
                ));
            }
            areas[i][j] = s;
        }
        let table = AreaTable {
            heart_rate_bpm,
            phases,
            positions_cm: positions,
            areas_cm2: areas,
            temporal_window_s: None,
            error_correlation_mm: None,
            area_error_sd_cm2: None,
        };
        table.validate()?;
        Ok(table)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn good() -> AreaTable {
        AreaTable {
            heart_rate_bpm: 60.0,
            phases: (0..10).map(|i| i as f64 / 10.0).collect(),
            positions_cm: (0..=30).map(|j| j as f64 * 0.1).collect(),
            areas_cm2: vec![vec![4.0; 31]; 10],
            temporal_window_s: None,
            error_correlation_mm: None,
            area_error_sd_cm2: None,
        }
    }

    fn field_of(t: AreaTable) -> String {
        t.validate().unwrap_err().field
    }

    #[test]
    fn every_bad_table_names_its_field() {
        assert!(good().validate().is_ok());
        let mut t = good();
        t.heart_rate_bpm = f64::NAN;
        assert_eq!(field_of(t), "heart_rate_bpm");
        let mut t = good();
        t.phases.clear();
        assert_eq!(field_of(t), "phases");
        let mut t = good();
        t.phases[3] = 0.15;
        assert_eq!(field_of(t), "phases[3]");
        let mut t = good();
        t.phases[9] = 1.0;
        assert_eq!(field_of(t), "phases[9]");
        let mut t = good();
        t.phases[0] = -0.1;
        assert_eq!(field_of(t), "phases[0]");
        let mut t = good();
        t.positions_cm[5] = t.positions_cm[4];
        assert_eq!(field_of(t), "positions_cm[5]");
        let mut t = good();
        t.positions_cm.truncate(1);
        assert_eq!(field_of(t), "positions_cm");
        let mut t = good();
        t.areas_cm2.pop();
        assert_eq!(field_of(t), "areas_cm2");
        let mut t = good();
        t.areas_cm2[2].pop();
        assert_eq!(field_of(t), "areas_cm2[2]");
        let mut t = good();
        t.areas_cm2[4][7] = f64::NAN;
        assert_eq!(field_of(t.clone()), "areas_cm2[4][7]");
        t.areas_cm2[4][7] = f64::INFINITY;
        assert_eq!(field_of(t.clone()), "areas_cm2[4][7]");
        t.areas_cm2[4][7] = 0.0;
        assert_eq!(field_of(t.clone()), "areas_cm2[4][7]");
        t.areas_cm2[4][7] = -1.0;
        assert_eq!(field_of(t), "areas_cm2[4][7]");
        let mut t = good();
        t.areas_cm2.iter_mut().for_each(Vec::clear);
        assert_eq!(field_of(t), "areas_cm2[0]");
        // A shared-error length is a length along the 3 cm segment.
        for bad in [f64::NAN, -1.0, 30.5] {
            let mut t = good();
            t.error_correlation_mm = Some(bad);
            assert_eq!(field_of(t), "error_correlation_mm", "{bad}");
        }
        let mut t = good();
        t.error_correlation_mm = Some(30.0);
        assert!(t.validate().is_ok());
        // In position steps (1 mm here), at least one.
        assert_eq!(t.error_correlation_samples(), 30.0);
        t.error_correlation_mm = Some(0.2);
        assert_eq!(t.error_correlation_samples(), 1.0);
        // One error size per position, each a positive area.
        let mut t = good();
        let n = t.positions_cm.len();
        t.area_error_sd_cm2 = Some(vec![0.002; n - 1]);
        assert_eq!(field_of(t.clone()), "area_error_sd_cm2");
        for bad in [f64::NAN, 0.0, -0.001, 2000.0] {
            let mut sd = vec![0.002; n];
            sd[3] = bad;
            t.area_error_sd_cm2 = Some(sd);
            assert_eq!(field_of(t.clone()), "area_error_sd_cm2[3]", "{bad}");
        }
        t.area_error_sd_cm2 = Some(vec![0.002; n]);
        assert!(t.validate().is_ok());
    }

    #[test]
    fn tables_beyond_the_limits_are_refused_with_short_numbers() {
        let mut t = good();
        t.positions_cm.iter_mut().for_each(|x| *x *= 1e300);
        let e = t.validate().unwrap_err();
        assert_eq!(e.field, "positions_cm[1]");
        assert!(e.message.contains("1e299"), "{e}");
        let mut t = good();
        t.positions_cm[30] = 200.0;
        assert_eq!(field_of(t), "positions_cm");
        let mut t = good();
        t.positions_cm[1] = t.positions_cm[0] + 1e-5;
        assert_eq!(field_of(t), "positions_cm[1]");
        let mut t = good();
        t.phases = (0..101).map(|i| i as f64 / 101.0).collect();
        assert_eq!(field_of(t), "phases");
        let mut t = good();
        t.areas_cm2[0][0] = 1e6;
        assert_eq!(field_of(t), "areas_cm2[0][0]");
        let t = AreaTable {
            heart_rate_bpm: 60.0,
            phases: (0..100).map(|i| i as f64 / 100.0).collect(),
            positions_cm: (0..1001).map(|j| j as f64 * 0.01).collect(),
            areas_cm2: vec![vec![4.0; 1001]; 100],
            temporal_window_s: None,
            error_correlation_mm: None,
            area_error_sd_cm2: None,
        };
        assert_eq!(field_of(t), "areas_cm2");
        // Scattered rows: refused before a 40,000 x 40,000 grid is allocated.
        let mut text = String::from("phase,position_cm,area_cm2\n");
        for k in 0..40_000 {
            text += &format!("{},{},4\n", k as f64 / 40_000.0, k as f64 * 0.001);
        }
        let e = AreaTable::from_csv(&text, 60.0).unwrap_err();
        assert!(e.message.contains("complete grid"), "{e}");
    }

    #[test]
    fn csv_tables_round_trip_and_report_gaps() {
        let t = good();
        let mut text = String::from("phase,position_cm,area_cm2\n");
        for (i, p) in t.phases.iter().enumerate() {
            for (j, x) in t.positions_cm.iter().enumerate() {
                text += &format!("{p},{x},{}\n", t.areas_cm2[i][j]);
            }
        }
        assert_eq!(AreaTable::from_csv(&text, 60.0).unwrap(), t);
        let missing: String = text
            .lines()
            .enumerate()
            .filter(|(k, _)| *k != 40)
            .map(|(_, l)| format!("{l}\n"))
            .collect();
        assert!(
            AreaTable::from_csv(&missing, 60.0)
                .unwrap_err()
                .message
                .contains("complete grid")
        );
        let bad = text.replacen("0.1,0.2,4", "0.1,0.2,four", 1);
        let err = AreaTable::from_csv(&bad, 60.0).unwrap_err();
        assert!(err.field.contains("column area_cm2"), "{err}");
        let err = AreaTable::from_csv("phase,x,area_cm2\n0,0,1\n", 60.0).unwrap_err();
        assert!(err.message.contains("position_cm"), "{err}");
    }
}
