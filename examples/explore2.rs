use ctaflow::engine::forward::{ForwardSpec, Inflow, solve};
use ctaflow::engine::{AnalysisOptions, AreaTable, reconstruct};

fn main() {
    let spec = ForwardSpec {
        alpha: ForwardSpec::wave_speed_alpha(500.0, 4.0),
        heart_rate_bpm: 60.0,
        inlet_mean_area_cm2: 4.0,
        tube_length_cm: 15.0,
        reflection: 0.5,
        inflow: Inflow::Harmonic { mean_cm3_s: 80.0, cos_sin: vec![(60.0, 20.0), (15.0, -25.0), (-8.0, 5.0)] },
        time_nodes: 64,
        dx_cm: 0.025,
    };
    let sol = solve(&spec).unwrap();
    let phases: Vec<f64> = (0..20).map(|i| i as f64 / 20.0).collect();
    let xs: Vec<f64> = (0..=100).map(|j| j as f64 * 0.1).collect();
    let areas = sol.sample_areas(&phases, &xs).unwrap();
    let table = AreaTable { heart_rate_bpm: 60.0, phases: phases.clone(), positions_cm: xs.clone(), areas_cm2: areas.clone() };
    for (name, o) in [
        ("qmax huge", AnalysisOptions { harmonics: 8, mean_flow_max_cm3_s: 1e5, ..Default::default() }),
        ("bounds high", AnalysisOptions { harmonics: 8, mean_flow_min_cm3_s: 1000.0, mean_flow_max_cm3_s: 2000.0, ..Default::default() }),
    ] {
        let r = reconstruct(&table, &o).unwrap();
        println!("{name}: {:?} {:?} opt {:?} min {:?} max {:?} pieces {:?}", r.status, r.reason, r.alpha_opt, r.alpha_min, r.alpha_max, r.feasible_set);
        let q: Vec<String> = r.scan.alpha.iter().zip(&r.scan.block_mean_flow_cm3_s).map(|(a, q)| format!("{a:.2e}:{}", q.map_or("-".into(), |v| format!("{v:.1}")))).collect();
        println!("  scan {}", q.join(" "));
    }
    // Reversed along x: flow towards x = 0.
    let rev: Vec<Vec<f64>> = areas.iter().map(|r| r.iter().rev().copied().collect()).collect();
    let t = AreaTable { heart_rate_bpm: 60.0, phases, positions_cm: xs, areas_cm2: rev };
    let r = reconstruct(&t, &AnalysisOptions { harmonics: 8, ..Default::default() }).unwrap();
    println!("reversed: {:?} {:?} opt {:?}", r.status, r.reason, r.alpha_opt);
    let q: Vec<String> = r.scan.alpha.iter().zip(&r.scan.block_mean_flow_cm3_s).zip(&r.scan.inadmissible).map(|((a, q), w)| format!("{a:.2e}:{}", q.map_or(format!("{w:?}"), |v| format!("{v:.1}")))).collect();
    println!("  scan {}", q.join(" "));
}
