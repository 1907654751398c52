//! The flow curves of a reconstruction as CSV: one row per time sample.

use crate::engine::result::Curves;

/// Columns: t_s, inlet_flow_cm3_s, flow_cm3_s_at_<x>cm for every local flow,
/// sensitivity_s (empty where P is not unique).
pub fn curves_csv(curves: &Curves) -> String {
    let mut w = csv::Writer::from_writer(Vec::new());
    let mut header = vec!["t_s".to_owned(), "inlet_flow_cm3_s".to_owned()];
    header.extend(
        curves
            .local_flows
            .iter()
            .map(|lf| format!("flow_cm3_s_at_{}cm", trim(lf.position_cm))),
    );
    header.push("sensitivity_s".to_owned());
    // Writing to a Vec cannot fail; a failure would only drop the row.
    let _ = w.write_record(&header);
    for (k, t) in curves.t_s.iter().enumerate() {
        let mut row = vec![t.to_string(), curves.inlet_flow_cm3_s[k].to_string()];
        row.extend(
            curves
                .local_flows
                .iter()
                .map(|lf| lf.flow_cm3_s[k].to_string()),
        );
        row.push(
            curves
                .sensitivity_s
                .as_ref()
                .map_or(String::new(), |p| p[k].to_string()),
        );
        let _ = w.write_record(&row);
    }
    String::from_utf8(w.into_inner().unwrap_or_default()).unwrap_or_default()
}

/// 1.0 -> "1", 2.5 -> "2.5": readable column names.
fn trim(x: f64) -> String {
    let s = format!("{x:.4}");
    s.trim_end_matches('0').trim_end_matches('.').to_owned()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::engine::result::LocalFlow;

    #[test]
    fn one_row_per_sample_with_named_columns() {
        let curves = Curves {
            t_s: vec![0.0, 0.5, 1.0],
            inlet_flow_cm3_s: vec![1.0, 2.0, 1.0],
            local_flows: vec![LocalFlow {
                position_cm: 1.0,
                fraction: 0.1,
                flow_cm3_s: vec![3.0, 4.0, 3.0],
            }],
            sensitivity_s: None,
            positions_cm: vec![],
            flow_field_cm3_s: vec![],
            riccati_a: vec![],
            riccati_b: vec![],
            riccati_c: vec![],
        };
        let text = curves_csv(&curves);
        let lines: Vec<&str> = text.lines().collect();
        assert_eq!(
            lines[0],
            "t_s,inlet_flow_cm3_s,flow_cm3_s_at_1cm,sensitivity_s"
        );
        assert_eq!(lines[2], "0.5,2,4,");
        assert_eq!(lines.len(), 4);
    }
}
