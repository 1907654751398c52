//! The work a reconstruction will take, estimated from the sizes a request
//! controls before it runs, so that a job over the budget is refused up
//! front (the time limit in [`super::control`] stops what the estimate
//! misses). The unit is seconds of one core of the reference machine; the
//! coefficients were measured there (`cargo test --release --lib budget --
//! --ignored --nocapture` prints estimate against measurement).

use super::error::{InputError, num};
use super::options::{AnalysisOptions, check_decades, limits};
use super::robust::flow::NODE_SPACING_CM;
use super::table::AreaTable;
use super::trig;

/// Values a result may hold (curves over time at every position, for
/// each method): its JSON is stored and served whole.
pub const MAX_RESULT_VALUES: f64 = 2_000_000.0;

/// The sizes that drive the work, as the engine will see them.
#[derive(Debug, Clone, Copy)]
struct Sizes {
    phases: f64,
    positions: f64,
    harmonics: f64,
    robust_harmonics: f64,
    curve_points: f64,
    reports: f64,
    draws: f64,
    scan_points: f64,
    steps: f64,
    nodes: f64,
}

fn sizes(table: &AreaTable, options: &AnalysisOptions, scan_points: f64) -> Sizes {
    let intervals = options.curve_points.saturating_sub(1).max(1);
    // choose_grid starts at >= 256 steps, a multiple of the intervals, and
    // doubles until the monodromy converges: a few thousand in practice.
    let mut steps = intervals * 2;
    while steps < 2048 {
        steps *= 2;
    }
    let length = table.length_cm().max(0.0);
    let nodes = (length / NODE_SPACING_CM).round().max(2.0) + 1.0;
    Sizes {
        phases: table.phases.len() as f64,
        positions: table.positions_cm.len() as f64,
        harmonics: options
            .harmonics
            .unwrap_or_else(|| trig::max_harmonics(table.phases.len(), limits::HARMONICS))
            as f64,
        robust_harmonics: (table.phases.len().saturating_sub(1) / 2) as f64,
        curve_points: options.curve_points as f64,
        reports: options.report_fractions.len() as f64,
        draws: options.bootstrap_draws as f64,
        scan_points,
        steps: steps as f64,
        nodes,
    }
}

/// One part of the estimate and the field a user would change to shrink it.
#[derive(Debug, Clone, PartialEq)]
pub struct Part {
    pub field: &'static str,
    pub seconds: f64,
}

/// The estimate: its parts, largest first.
#[derive(Debug, Clone, PartialEq)]
pub struct Estimate {
    pub parts: Vec<Part>,
    /// Numbers the result will hold.
    pub result_values: f64,
}

impl Estimate {
    pub fn seconds(&self) -> f64 {
        self.parts.iter().map(|p| p.seconds).sum()
    }
}

// Seconds per unit of each part, measured on the reference machine (the
// calibration test below). The robust figures are about 1.5 times what
// its tubes whose wave speed is identified (so that the bootstrap runs)
// give: 100 phases over 40 cm with 1000 draws and 2001 curve points take
// 2.2-2.5 s, 80 phases over 10 cm with 20 reported positions too 3.6 s,
// 40 phases over 40 cm with 1000 draws 0.4 s, 100 x 990 cells 0.2 s with
// 10 draws.
const FIT: f64 = 4e-8;
const SCAN: f64 = 4e-8;
const SAMPLE: f64 = 3e-9;
const OUTPUT: f64 = 1.1e-7;
const NODE: f64 = 5e-7;
const STATION: f64 = 1e-10;
const REPORT: f64 = 3.2e-9;
const SPATIAL: f64 = 1.5e-5;

/// The alpha scan's points, from the range the paper's method will search
/// (the options', or wave speeds of 0.1-50 m/s at the table's mean area).
fn scan_points(table: &AreaTable, options: &AnalysisOptions) -> Result<f64, InputError> {
    let n = table.areas_cm2.iter().map(Vec::len).sum::<usize>().max(1);
    let sqrt_s = (table.areas_cm2.iter().flatten().sum::<f64>() / n as f64).sqrt();
    let lo = options.alpha_search_min.unwrap_or(100.0 * sqrt_s);
    let hi = options.alpha_search_max.unwrap_or(25e6 * sqrt_s);
    if lo.is_nan() || hi.is_nan() || lo >= hi {
        // validate() refuses an empty range; nothing to scan here.
        return Ok(0.0);
    }
    check_decades(lo, hi)?;
    Ok(((hi / lo).log10() * options.scan_points_per_decade as f64).ceil() + 1.0)
}

/// Estimates the work of `reconstruct(table, options)`; the inputs must
/// have passed their own validation (sizes within their limits).
pub fn estimate(table: &AreaTable, options: &AnalysisOptions) -> Result<Estimate, InputError> {
    let paper = options.method.runs_paper();
    let robust = options.method.runs_robust();
    let s = sizes(
        table,
        options,
        if paper {
            scan_points(table, options)?
        } else {
            0.0
        },
    );
    let cells = s.phases * s.positions;
    let basis = 2.0 * s.harmonics + 1.0;
    let mut parts = Vec::new();
    if paper {
        parts.push(Part {
            field: "options.scan_points_per_decade",
            // Every scan point (and the ~60 of edges and minimisation) is
            // two monodromies of `steps` steps.
            seconds: SCAN * (s.scan_points + 60.0) * s.steps,
        });
        parts.push(Part {
            field: "options.harmonics",
            seconds: FIT * cells * basis + SAMPLE * s.positions * basis * s.steps,
        });
        parts.push(Part {
            field: "options.curve_points",
            seconds: OUTPUT * (s.positions + s.reports) * s.curve_points * basis,
        });
    }
    if robust {
        let k = s.robust_harmonics.max(1.0);
        parts.push(Part {
            field: "phases",
            seconds: FIT * cells * k,
        });
        // The fit and each bootstrap draw: the windows' balance (through
        // the nodes' pair sums, see robust::flow) and the curves at the
        // nodes and at the reported positions (a report's ~30 times a
        // node's); the second is named after whichever of draws and curve
        // points is further above its default.
        let fits = 1.0 + s.draws;
        parts.push(Part {
            field: "options.bootstrap_draws",
            seconds: fits * NODE * s.nodes * k,
        });
        parts.push(Part {
            field: if s.draws / 50.0 >= s.curve_points / 101.0 {
                "options.bootstrap_draws"
            } else {
                "options.curve_points"
            },
            seconds: fits * s.curve_points * k * (STATION * s.nodes + REPORT * s.reports),
        });
        // The harmonics and wave fits along the segment, per position.
        parts.push(Part {
            field: "positions_cm",
            seconds: SPATIAL * s.positions * k,
        });
    }
    parts.sort_by(|a, b| b.seconds.total_cmp(&a.seconds));
    let methods = f64::from(u8::from(paper) + u8::from(robust));
    Ok(Estimate {
        parts,
        result_values: methods * (s.positions + s.reports + 4.0) * s.curve_points,
    })
}

/// Refuses a reconstruction whose estimated work exceeds `max_seconds` or
/// whose result would exceed [`MAX_RESULT_VALUES`], naming the field that
/// contributes most.
pub fn check(
    table: &AreaTable,
    options: &AnalysisOptions,
    max_seconds: f64,
) -> Result<Estimate, InputError> {
    let e = estimate(table, options)?;
    if e.result_values > MAX_RESULT_VALUES {
        return Err(InputError::new(
            "options.curve_points",
            format!(
                "the result would hold {} values (curve_points x positions); at most {} are returned",
                num(e.result_values.round()),
                num(MAX_RESULT_VALUES)
            ),
        ));
    }
    let total = e.seconds();
    if total > max_seconds {
        let field = e.parts.first().map_or("options", |p| p.field);
        return Err(InputError::new(
            field,
            format!(
                "the analysis would take about {} s, over this server's budget of {} s per job; {field} contributes most",
                num((total * 10.0).round() / 10.0),
                num(max_seconds)
            ),
        ));
    }
    Ok(e)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::engine::options::Method;
    use crate::engine::reconstruct::reconstruct_within;
    use crate::engine::stop::Control;
    use std::time::{Duration, Instant};

    /// A reflecting tube at 5 m/s, 1 mm apart.
    fn tube(phases: usize, length_cm: f64) -> AreaTable {
        tube_at(phases, length_cm, 0.1)
    }

    fn tube_at(phases: usize, length_cm: f64, spacing_cm: f64) -> AreaTable {
        crate::phantom::tube::PhantomSpec {
            phases,
            segment_length_cm: length_cm,
            spacing_cm,
            noise_cm2: 0.001,
            ..Default::default()
        }
        .build()
        .expect("phantom")
        .table
    }

    /// A smooth pulsatile table: `phases` x `positions` over `length_cm`.
    fn table(phases: usize, positions: usize, length_cm: f64) -> AreaTable {
        let tau = std::f64::consts::TAU;
        let phases_v: Vec<f64> = (0..phases).map(|i| i as f64 / phases as f64).collect();
        let x: Vec<f64> = (0..positions)
            .map(|j| j as f64 * length_cm / (positions - 1) as f64)
            .collect();
        let areas = phases_v
            .iter()
            .map(|p| {
                x.iter()
                    .map(|xj| {
                        4.0 + 0.3 * (tau * (p - xj / 500.0)).sin() + 0.05 * (2.0 * tau * p).cos()
                    })
                    .collect()
            })
            .collect();
        AreaTable {
            heart_rate_bpm: 60.0,
            phases: phases_v,
            positions_cm: x,
            areas_cm2: areas,
            temporal_window_s: None,
            error_correlation_mm: None,
            area_error_sd_cm2: None,
        }
    }

    #[test]
    fn the_estimate_grows_with_every_size_and_names_the_largest() {
        let t = table(20, 101, 10.0);
        let d = AnalysisOptions {
            harmonics: Some(3),
            ..Default::default()
        };
        let base = estimate(&t, &d).unwrap().seconds();
        // Harmonics left to the data are costed at the most the phases resolve.
        let chosen = estimate(&t, &AnalysisOptions::default()).unwrap().seconds();
        let nine = AnalysisOptions {
            harmonics: Some(9),
            ..d.clone()
        };
        assert_eq!(chosen, estimate(&t, &nine).unwrap().seconds());
        for o in [
            AnalysisOptions {
                bootstrap_draws: 1000,
                ..d.clone()
            },
            AnalysisOptions {
                scan_points_per_decade: 100,
                ..d.clone()
            },
            AnalysisOptions {
                curve_points: 2001,
                ..d.clone()
            },
            AnalysisOptions {
                harmonics: Some(9),
                ..d.clone()
            },
        ] {
            assert!(estimate(&t, &o).unwrap().seconds() > base, "{o:?}");
        }
        assert!(estimate(&table(80, 1000, 50.0), &d).unwrap().seconds() > base);
        let heavy = AnalysisOptions {
            bootstrap_draws: 1000,
            ..d.clone()
        };
        let e = check(&table(80, 1000, 50.0), &heavy, 1.0).unwrap_err();
        assert_eq!(e.field, "options.bootstrap_draws", "{e}");
        let e = check(
            &table(20, 2000, 100.0),
            &AnalysisOptions {
                curve_points: 2001,
                ..d.clone()
            },
            1e9,
        )
        .unwrap_err();
        assert_eq!(e.field, "options.curve_points", "{e}");
        // Alpha ranges beyond 12 decades are refused, even half-given.
        let wide = AnalysisOptions {
            alpha_search_min: Some(1e-10),
            ..d
        };
        assert_eq!(
            estimate(&t, &wide).unwrap_err().field,
            "options.alpha_search_max"
        );
    }

    /// The tables and options `calibration` times: defaults, each method's
    /// heavy options, and tubes whose wave speed is identified.
    fn calibration_cases() -> Vec<(&'static str, AreaTable, AnalysisOptions)> {
        let d = AnalysisOptions::default();
        let robust = |draws| AnalysisOptions {
            method: Method::Robust,
            bootstrap_draws: draws,
            ..d.clone()
        };
        let paper = |o: AnalysisOptions| AnalysisOptions {
            method: Method::Paper,
            ..o
        };
        vec![
            ("default 20x101", table(20, 101, 10.0), d.clone()),
            ("paper 20x101", table(20, 101, 10.0), paper(d.clone())),
            (
                "paper H8 cp2001",
                table(20, 101, 10.0),
                paper(AnalysisOptions {
                    harmonics: Some(8),
                    curve_points: 2001,
                    ..d.clone()
                }),
            ),
            (
                "paper spd100",
                table(20, 101, 10.0),
                paper(AnalysisOptions {
                    scan_points_per_decade: 100,
                    ..d.clone()
                }),
            ),
            ("paper 100x1000", table(100, 1000, 10.0), paper(d.clone())),
            ("robust 20x101 d50", table(20, 101, 10.0), robust(50)),
            ("robust 20x101 d1000", table(20, 101, 10.0), robust(1000)),
            (
                "robust 40x101 d1000 cp1001",
                table(40, 101, 10.0),
                AnalysisOptions {
                    curve_points: 1001,
                    ..robust(1000)
                },
            ),
            ("robust 20x500 50cm d50", table(20, 500, 50.0), robust(50)),
            ("robust 100x1000 d50", table(100, 1000, 10.0), robust(50)),
            (
                "robust 20x1000 100cm d10",
                table(20, 1000, 100.0),
                robust(10),
            ),
            // Tubes whose wave speed is identified, so the bootstrap runs.
            ("tube robust 10x251 d50", tube(10, 25.0), robust(50)),
            ("tube robust 20x251 d1000", tube(20, 25.0), robust(1000)),
            (
                "tube robust 100x401 d1000 cp2001",
                tube(100, 40.0),
                AnalysisOptions {
                    curve_points: 2001,
                    ..robust(1000)
                },
            ),
            ("tube robust 100x401 d10", tube(100, 40.0), robust(10)),
            (
                "tube every option at its maximum 80x101",
                tube(80, 10.0),
                AnalysisOptions {
                    harmonics: Some(32),
                    curve_points: 2001,
                    scan_points_per_decade: 100,
                    bootstrap_draws: 1000,
                    report_fractions: vec![0.5; 20],
                    ..d.clone()
                },
            ),
            (
                "tube paper at its maximum 80x101",
                tube(80, 10.0),
                paper(AnalysisOptions {
                    harmonics: Some(32),
                    curve_points: 2001,
                    scan_points_per_decade: 100,
                    report_fractions: vec![0.5; 20],
                    ..d.clone()
                }),
            ),
            (
                "tube robust at its maximum 80x101",
                tube(80, 10.0),
                AnalysisOptions {
                    curve_points: 2001,
                    report_fractions: vec![0.5; 20],
                    ..robust(1000)
                },
            ),
            (
                "tube robust 100x1000 10cm d10",
                tube_at(100, 9.9, 0.01),
                robust(10),
            ),
            (
                "tube robust 20x1000 40cm d10",
                tube_at(20, 40.0, 0.04),
                robust(10),
            ),
            (
                "tube robust 50x1000 100cm d1000 cp401",
                tube_at(50, 99.9, 0.1),
                AnalysisOptions {
                    curve_points: 401,
                    ..robust(1000)
                },
            ),
            ("tube robust 40x401 d1000", tube(40, 40.0), robust(1000)),
            (
                "tube both 100x401 d1000 cp2001",
                tube(100, 40.0),
                AnalysisOptions {
                    curve_points: 2001,
                    bootstrap_draws: 1000,
                    ..d.clone()
                },
            ),
        ]
    }

    /// Prints estimate against measurement (run with --release and
    /// --ignored --nocapture); each case is stopped at 60 s.
    #[test]
    #[ignore]
    fn calibration() {
        for (name, t, o) in calibration_cases() {
            let e = estimate(&t, &o).unwrap();
            let control = Control {
                cancel: None,
                deadline: Some(Instant::now() + Duration::from_secs(60)),
            };
            let start = Instant::now();
            let r = reconstruct_within(&t, &o, &control);
            let took = start.elapsed().as_secs_f64();
            println!(
                "{name:32} estimate {:8.3} s measured {:8.3} s{} parts {:?}",
                e.seconds(),
                took,
                if r.is_err() { " (stopped)" } else { "" },
                e.parts
                    .iter()
                    .map(|p| format!("{}={:.3}", p.field, p.seconds))
                    .collect::<Vec<_>>()
            );
        }
    }
}
