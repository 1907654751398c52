//! Reference data the product carries: the published physiological inflow
//! waveform of the upper thoracic aorta (Boileau et al. 2015, assets/),
//! which the phantom's physiological pulse and the protocol planner's model
//! vessel both use.

const PHYSIOLOGICAL_INFLOW: &str = include_str!("../assets/boileau2015_uta_inlet.dat");

/// The waveform's own cycle, s (its last sample repeats t = 0 a cycle later).
const CYCLE_S: f64 = 0.955;

/// The waveform over one beat of `heart_rate_bpm`, its mean set to
/// `mean_cm3_s`: sample times (s, from 0, equally spaced) and flows (cm³/s).
pub fn physiological_inflow(heart_rate_bpm: f64, mean_cm3_s: f64) -> (Vec<f64>, Vec<f64>) {
    let (t, q): (Vec<f64>, Vec<f64>) = PHYSIOLOGICAL_INFLOW
        .lines()
        .filter_map(|l| {
            let mut it = l.split_whitespace().map(str::parse::<f64>);
            Some((it.next()?.ok()?, it.next()?.ok()? * 1e6))
        })
        .filter(|(t, _)| *t < CYCLE_S * (1.0 - 1e-9))
        .unzip();
    let period = 60.0 / heart_rate_bpm;
    let mean = q.iter().sum::<f64>() / q.len().max(1) as f64;
    (
        t.iter().map(|t| t * period / CYCLE_S).collect(),
        q.iter().map(|q| q * mean_cm3_s / mean).collect(),
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The file's samples over one cycle, rescaled: the mean asked for,
    /// times within the beat, and a systolic peak several times the mean.
    #[test]
    fn the_waveform_is_one_beat_at_the_mean_asked_for() {
        let (t, q) = physiological_inflow(75.0, 80.0);
        assert!(t.len() > 50, "{} samples", t.len());
        let mean = q.iter().sum::<f64>() / q.len() as f64;
        assert!((mean - 80.0).abs() < 1e-9, "{mean}");
        assert!(t[0] == 0.0 && *t.last().unwrap() < 0.8, "{:?}", t.last());
        let peak = q.iter().copied().fold(f64::MIN, f64::max);
        assert!(peak > 3.0 * mean, "{peak}");
    }
}
