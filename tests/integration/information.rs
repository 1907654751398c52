//! What the data hold, whatever the estimator: the Cramér–Rao bound on the
//! wave speed and on the pulsatile inlet flow from a windowed area table
//! with white area noise.
//!
//! The model is the one every estimator that does not know the outlet must
//! allow: at each resolved harmonic k the area along the segment is any sum
//! of a forward and a backward wave, S_k(x) = P_k f1(x) + Q_k f2(x) (the
//! two-wave basis of design.md section 6, with the mean velocity U), with
//! P_k and Q_k free complex numbers and η = 1/c² shared. Its parameters at
//! the truth are fitted to the noise-free windowed table at the true η. The
//! inlet flow's harmonic follows from the linear momentum balance,
//! q_k = 2U S_k + i (c² − U²) S_k'(0) / (kω), divided by the window's gain
//! (the estimator is told the window). The bound is J⁻¹ with J the Fisher
//! information of the harmonics' real and imaginary parts, each of variance
//! σ²/(2N) for N phases of white noise σ.

use ctaflow::engine::AreaTable;
use ctaflow::engine::window::WindowShape;
use ctaflow::phantom::tube::InflowShape;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};

use crate::support::information::{C64, fit};
use crate::support::information::{Setting, bound, harmonics, pulsatile_rms};
use crate::support::windowed::Case;

/// The bound is what an efficient estimator reaches on data that follow the
/// model exactly: 300 tables of the model's own harmonics plus white noise
/// on every sample, fitted by least squares in η, P and Q, spread as the
/// bound says (c and the inlet flow, each within 15 %; the sampling error of
/// a standard deviation from 300 draws is 4 %).
#[test]
fn an_exact_fit_reaches_the_bound() {
    let case = Case {
        c: 500.0,
        inflow: InflowShape::Harmonic,
        phases: 10,
        sigma: 0.003,
        width_s: 0.15,
        shape: WindowShape::Box,
        length_cm: 25.0,
    };
    let b = bound(&case);
    let s = Setting::new(&case);
    let clean = s.profiles(s.eta0, &s.coefs);
    let q_true = s.inlet_flow(s.eta0, &s.coefs);
    let normal = Normal::new(0.0, case.sigma).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let draws = 300;
    let (mut c_sq, mut flow_sq) = (0.0, 0.0);
    for _ in 0..draws {
        let noise = AreaTable {
            heart_rate_bpm: 60.0,
            phases: (0..case.phases)
                .map(|i| i as f64 / case.phases as f64)
                .collect(),
            positions_cm: s.x.clone(),
            areas_cm2: (0..case.phases)
                .map(|_| s.x.iter().map(|_| normal.sample(&mut rng)).collect())
                .collect(),
            temporal_window_s: None,
            error_correlation_mm: None,
            area_error_sd_cm2: None,
        };
        let data: Vec<Vec<C64>> = harmonics(&noise, s.bins)
            .iter()
            .zip(&clean)
            .map(|(n, c)| n.iter().zip(c).map(|(a, b)| a + b).collect())
            .collect();
        let eta = s.best_eta(&data);
        c_sq += (s.eta0 / eta).sqrt().ln().powi(2);
        let coefs: Vec<[C64; 2]> = (1..=s.bins)
            .map(|k| fit(&data[k - 1], &s.x, &s.basis(k, eta)).0)
            .collect();
        flow_sq += 2.0
            * s.inlet_flow(eta, &coefs)
                .iter()
                .zip(&q_true)
                .map(|(a, b)| (a - b).norm_sqr())
                .sum::<f64>();
    }
    let c_sd = (c_sq / draws as f64).sqrt();
    let flow_sd = (flow_sq / draws as f64).sqrt() / pulsatile_rms(&case);
    println!(
        "c sd {:.2} % (bound {:.2} %), flow sd {:.2} % (bound {:.2} %)",
        100.0 * c_sd,
        100.0 * b.c_sd,
        100.0 * flow_sd,
        100.0 * b.flow_sd
    );
    assert!((c_sd / b.c_sd - 1.0).abs() < 0.15, "{c_sd} against {b:?}");
    assert!(
        (flow_sd / b.flow_sd - 1.0).abs() < 0.15,
        "{flow_sd} against {b:?}"
    );
}
