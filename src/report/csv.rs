//! The flow curves of a reconstruction as CSV: one row per time sample, the
//! paper's method and the robust one side by side.

use crate::engine::result::Reconstruction;

/// 1.0 -> "1", 2.5 -> "2.5": readable column names.
fn trim(x: f64) -> String {
    let s = format!("{x:.4}");
    s.trim_end_matches('0').trim_end_matches('.').to_owned()
}

/// Columns: t_s; the paper's inlet_flow_cm3_s, flow_cm3_s_at_<x>cm and
/// sensitivity_s (empty where P is not unique); the robust method's
/// robust_inlet_flow_cm3_s with its q05/q95 band, its local flows with
/// theirs and the Reynolds number over the cycle at the inlet; the
/// temporal window corrected for and its source, on every row. None when
/// neither method produced curves.
pub fn curves_csv(r: &Reconstruction) -> Option<String> {
    let paper = r.curves.as_ref();
    let robust = r.robust.as_ref().and_then(|rb| rb.curves.as_ref());
    let t = paper.map(|c| &c.t_s).or(robust.map(|c| &c.t_s))?;
    let mut columns: Vec<(String, Vec<Option<f64>>)> = Vec::new();
    let some = |v: &Vec<f64>| v.iter().copied().map(Some).collect::<Vec<_>>();
    let band = |v: &Option<Vec<f64>>| v.as_ref().map_or(vec![None; t.len()], some);
    if let Some(c) = paper {
        columns.push(("inlet_flow_cm3_s".into(), some(&c.inlet_flow_cm3_s)));
        for lf in &c.local_flows {
            columns.push((
                format!("flow_cm3_s_at_{}cm", trim(lf.position_cm)),
                some(&lf.flow_cm3_s),
            ));
        }
        columns.push(("sensitivity_s".into(), band(&c.sensitivity_s)));
    }
    if let Some(c) = robust {
        columns.push(("robust_inlet_flow_cm3_s".into(), some(&c.inlet_flow_cm3_s)));
        columns.push((
            "robust_inlet_flow_q05_cm3_s".into(),
            band(&c.inlet_flow_q05_cm3_s),
        ));
        columns.push((
            "robust_inlet_flow_q95_cm3_s".into(),
            band(&c.inlet_flow_q95_cm3_s),
        ));
        for lf in &c.local_flows {
            let x = trim(lf.position_cm);
            columns.push((format!("robust_flow_cm3_s_at_{x}cm"), some(&lf.flow_cm3_s)));
            columns.push((
                format!("robust_flow_q05_cm3_s_at_{x}cm"),
                band(&lf.flow_q05_cm3_s),
            ));
            columns.push((
                format!("robust_flow_q95_cm3_s_at_{x}cm"),
                band(&lf.flow_q95_cm3_s),
            ));
        }
    }
    if let Some(f) = r.robust_flow.as_ref().filter(|_| robust.is_some()) {
        columns.push((
            format!("robust_reynolds_at_{}cm", trim(f.position_cm)),
            some(&f.inlet_reynolds),
        ));
    }
    let mut w = csv::Writer::from_writer(Vec::new());
    let header: Vec<&str> = std::iter::once("t_s")
        .chain(columns.iter().map(|(n, _)| n.as_str()))
        .chain(["temporal_window_s", "temporal_window_source"])
        .collect();
    let source = serde_json::to_value(r.temporal_window_source)
        .ok()
        .and_then(|v| v.as_str().map(str::to_owned))
        .unwrap_or_default();
    // Writing to a Vec cannot fail.
    let _ = w.write_record(&header);
    for (k, tk) in t.iter().enumerate() {
        let row: Vec<String> = std::iter::once(tk.to_string())
            .chain(columns.iter().map(|(_, v)| {
                v.get(k)
                    .copied()
                    .flatten()
                    .map_or(String::new(), |x| x.to_string())
            }))
            .chain([r.temporal_window_s.to_string(), source.clone()])
            .collect();
        let _ = w.write_record(&row);
    }
    Some(String::from_utf8(w.into_inner().unwrap_or_default()).unwrap_or_default())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::engine::{AnalysisOptions, reconstruct};
    use crate::phantom::tube::PhantomSpec;

    #[test]
    fn both_methods_side_by_side_one_row_per_sample() {
        let phantom = PhantomSpec::default().build().unwrap();
        let options = AnalysisOptions {
            harmonics: Some(8),
            ..Default::default()
        };
        let r = reconstruct(&phantom.table, &options).unwrap();
        let text = curves_csv(&r).unwrap();
        let mut reader = csv::Reader::from_reader(text.as_bytes());
        let header: Vec<String> = reader
            .headers()
            .unwrap()
            .iter()
            .map(str::to_owned)
            .collect();
        for col in [
            "t_s",
            "inlet_flow_cm3_s",
            "flow_cm3_s_at_1cm",
            "sensitivity_s",
            "robust_inlet_flow_cm3_s",
            "robust_inlet_flow_q05_cm3_s",
            "robust_inlet_flow_q95_cm3_s",
            "robust_flow_cm3_s_at_9cm",
            "robust_flow_q05_cm3_s_at_9cm",
            "robust_reynolds_at_0cm",
            "temporal_window_s",
            "temporal_window_source",
        ] {
            assert!(
                header.iter().any(|h| h == col),
                "no column {col}: {header:?}"
            );
        }
        let rows: Vec<csv::StringRecord> = reader.records().map(Result::unwrap).collect();
        let curves = r.curves.as_ref().unwrap();
        assert_eq!(rows.len(), curves.t_s.len());
        let k = 37;
        let col = |name: &str| header.iter().position(|h| h == name).unwrap();
        let value = |name: &str| rows[k][col(name)].parse::<f64>().unwrap();
        assert_eq!(value("inlet_flow_cm3_s"), curves.inlet_flow_cm3_s[k]);
        let rb = r.robust.as_ref().unwrap().curves.as_ref().unwrap();
        assert_eq!(value("robust_inlet_flow_cm3_s"), rb.inlet_flow_cm3_s[k]);
        assert!(value("robust_inlet_flow_q05_cm3_s") <= value("robust_inlet_flow_q95_cm3_s"));
        assert_eq!(value("temporal_window_s"), 0.0);
        assert_eq!(&rows[k][col("temporal_window_source")], "table");
    }
}
