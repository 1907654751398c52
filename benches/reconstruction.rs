//! The whole reconstruction (alpha search and every output) on phantom tables:
//! 20 phases x 101 positions with 8 harmonics, and 10 phases with 3; and the
//! robust estimator (bootstrap band included) alone and beside the paper's
//! method on the 20-phase table with white area noise of 0.01 cm², and on a
//! physiological pulse at 2 m/s, whose short aliased waves are fitted too;
//! and both methods on windowed 10-phase tables of 10, 25 and 40 cm.

use std::hint::black_box;

use criterion::{Criterion, criterion_group, criterion_main};

use rand::SeedableRng;
use rand_distr::{Distribution, Normal};

use ctaflow::engine::{AnalysisOptions, AreaTable, Method, reconstruct};
use ctaflow::phantom::forward::{ForwardSpec, Inflow, solve};
use ctaflow::phantom::tube::{InflowShape, PhantomSpec};

fn phantom(phases: usize) -> AreaTable {
    let spec = ForwardSpec {
        alpha: ForwardSpec::wave_speed_alpha(500.0, 4.0),
        heart_rate_bpm: 60.0,
        inlet_mean_area_cm2: 4.0,
        tube_length_cm: 15.0,
        reflection: 0.5,
        inflow: Inflow::Harmonic {
            mean_cm3_s: 80.0,
            cos_sin: vec![(60.0, 20.0), (15.0, -25.0), (-8.0, 5.0)],
        },
        time_nodes: 64,
        dx_cm: 0.025,
    };
    let sol = solve(&spec).expect("forward solve");
    let phases: Vec<f64> = (0..phases).map(|i| i as f64 / phases as f64).collect();
    let positions_cm: Vec<f64> = (0..=100).map(|j| j as f64 * 0.1).collect();
    let areas_cm2 = sol.sample_areas(&phases, &positions_cm).expect("sampling");
    AreaTable {
        heart_rate_bpm: 60.0,
        phases,
        positions_cm,
        areas_cm2,
        temporal_window_s: Some(0.0),
        error_correlation_mm: None,
        area_error_sd_cm2: None,
    }
}

fn noisy(mut table: AreaTable, sigma: f64) -> AreaTable {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
    let normal = Normal::new(0.0, sigma).expect("sigma");
    table
        .areas_cm2
        .iter_mut()
        .flatten()
        .for_each(|s| *s += normal.sample(&mut rng));
    table
}

fn bench(c: &mut Criterion) {
    let cases = [(20, 8), (10, 3)];
    for (phases, harmonics) in cases {
        let table = phantom(phases);
        let options = AnalysisOptions {
            harmonics: Some(harmonics),
            method: Method::Paper,
            ..Default::default()
        };
        c.bench_function(
            &format!("reconstruct {phases} phases x 101 positions, {harmonics} harmonics"),
            |b| {
                b.iter(|| reconstruct(black_box(&table), black_box(&options)).expect("reconstruct"))
            },
        );
    }
}

fn bench_robust(c: &mut Criterion) {
    let table = noisy(phantom(20), 0.01);
    for (method, name) in [(Method::Robust, "robust"), (Method::Both, "paper + robust")] {
        let options = AnalysisOptions {
            harmonics: Some(8),
            method,
            ..Default::default()
        };
        c.bench_function(
            &format!("{name}, 20 phases x 101 positions, noise 0.01 cm², 50-draw band"),
            |b| {
                b.iter(|| reconstruct(black_box(&table), black_box(&options)).expect("reconstruct"))
            },
        );
    }
}

fn bench_robust_aliased(c: &mut Criterion) {
    let table = PhantomSpec {
        wave_speed_cm_s: 200.0,
        inflow: InflowShape::Physiological,
        noise_cm2: 0.01,
        seed: 7,
        ..Default::default()
    }
    .build()
    .expect("phantom")
    .table;
    let options = AnalysisOptions {
        method: Method::Robust,
        ..Default::default()
    };
    let r = reconstruct(&table, &options).expect("reconstruct");
    let aliased = r
        .robust
        .as_ref()
        .map(|rb| rb.diagnostics.aliased_harmonics.clone());
    c.bench_function(
        &format!(
            "robust, physiological pulse at 2 m/s, 20 phases, noise 0.01 cm², aliases {aliased:?}"
        ),
        |b| b.iter(|| reconstruct(black_box(&table), black_box(&options)).expect("reconstruct")),
    );
}

/// The case: a 25 cm segment (10 phases x 251 positions) seen
/// through a 0.15 s window, both methods with the bootstrap band; and how
/// the time grows with the segment's length (10, 25, 40 cm).
fn bench_long_segment(c: &mut Criterion) {
    for length in [10.0, 25.0, 40.0] {
        let table = PhantomSpec {
            wave_speed_cm_s: 500.0,
            inflow: InflowShape::Physiological,
            phases: 10,
            segment_length_cm: length,
            noise_cm2: 0.003,
            seed: 7,
            temporal_window_s: 0.15,
            ..Default::default()
        }
        .build()
        .expect("phantom")
        .table;
        let options = AnalysisOptions::default();
        let n = table.positions_cm.len();
        c.bench_function(
            &format!("paper + robust, {length} cm: 10 phases x {n} positions, 0.15 s window, 50-draw band"),
            |b| b.iter(|| reconstruct(black_box(&table), black_box(&options)).expect("reconstruct")),
        );
    }
}

criterion_group!(
    benches,
    bench,
    bench_robust,
    bench_robust_aliased,
    bench_long_segment
);
criterion_main!(benches);
