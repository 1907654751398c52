use ctaflow::engine::forward::{ForwardSpec, Inflow, solve};
use ctaflow::engine::{AnalysisOptions, AreaTable, reconstruct};

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let c: f64 = args.get(1).and_then(|s| s.parse().ok()).unwrap_or(500.0);
    let phases_n: usize = args.get(2).and_then(|s| s.parse().ok()).unwrap_or(20);
    let h: usize = args.get(3).and_then(|s| s.parse().ok()).unwrap_or(8);
    let spec = ForwardSpec {
        alpha: ForwardSpec::wave_speed_alpha(c, 4.0),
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
    let t0 = std::time::Instant::now();
    let sol = solve(&spec).unwrap();
    eprintln!(
        "forward {:?} iters {}",
        t0.elapsed(),
        sol.newton_iterations()
    );
    let phases: Vec<f64> = (0..phases_n).map(|i| i as f64 / phases_n as f64).collect();
    let xs: Vec<f64> = (0..=100).map(|j| j as f64 * 0.1).collect();
    let areas = sol.sample_areas(&phases, &xs).unwrap();
    let table = AreaTable {
        heart_rate_bpm: 60.0,
        phases,
        positions_cm: xs,
        areas_cm2: areas,
    };
    let opts = AnalysisOptions {
        harmonics: h,
        ..Default::default()
    };
    let t0 = std::time::Instant::now();
    let reps: usize = std::env::var("REPS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(1);
    for _ in 1..reps {
        let _ = reconstruct(&table, &opts).unwrap();
    }
    let t1 = std::time::Instant::now();
    let r = reconstruct(&table, &opts).unwrap();
    eprintln!("one reconstruct {:?}", t1.elapsed());
    eprintln!("reconstruct {:?}", t0.elapsed());
    eprintln!(
        "true alpha {:.6e} opt {:?} min {:?} max {:?} mse {:?} mean {:?} status {:?}",
        spec.alpha, r.alpha_opt, r.alpha_min, r.alpha_max, r.mse, r.mean_flow, r.status
    );
    eprintln!("pieces {:?}", r.feasible_set);
    eprintln!("diag {:?}", r.diagnostics);
    eprintln!("warnings {:#?}", r.warnings);
    if let Some(cv) = &r.curves {
        let mut e2 = 0.0;
        let mut n2 = 0.0;
        for (t, q) in cv.t_s.iter().zip(&cv.inlet_flow_cm3_s) {
            let qt = sol.inlet_flow(*t);
            e2 += (q - qt).powi(2);
            n2 += qt * qt;
        }
        eprintln!("inlet rel L2 {:.3e}", (e2 / n2).sqrt());
    }
}
