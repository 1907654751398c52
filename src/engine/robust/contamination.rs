//! Bins the sampling contaminates too much to tell the wave speed. At N
//! phases harmonic N - m folds into bin m; seen through the window it keeps
//! its gain there. Where the area spectrum is steep enough for that alias to
//! carry a twentieth of the bin's signal and the alias fit cannot separate it,
//! the bin's shape along the segment is the sum of two waves of different
//! wavenumbers, and since the highest bins weigh most in the wave-speed fit
//! they pull c off (by 10-20 % on a physiological pulse at 10 phases with a
//! 0.1 s window, the harmonics then disagreeing tens of times beyond their
//! noise). Such bins are left out of the wave-speed fit (the flow still
//! uses them, their aliases being in its band).

use super::model::Harmonics;
use super::tail::Tail;

/// The share of a bin's measured signal an alias may carry before the bin
/// is left out of the wave-speed fit.
pub const MAX_ALIAS_SHARE: f64 = 0.05;
/// Tapers of the window family the worst case is taken over.
const TAPERS: usize = 8;

/// The predicted share of bin m's measured amplitude that its lowest alias
/// (harmonic N - m) carries: the tail's extrapolated amplitude of that
/// harmonic through the window, over the bin's, for the window shape that
/// makes it largest.
pub fn alias_share(h: &Harmonics, tail: &Tail, m: usize) -> f64 {
    let alias = h.phases - m;
    if alias <= m {
        return 0.0;
    }
    let Some(true_alias) = tail
        .harmonics()
        .find(|&(k, _, _)| k == alias)
        .map(|(_, area, _)| area)
    else {
        return 0.0;
    };
    let j = h.x.len().max(1) as f64;
    let own = 2.0
        * (h.sk[m - 1].iter().map(|z| z.norm_sqr()).sum::<f64>() / j)
            .max(f64::MIN_POSITIVE)
            .sqrt();
    let w = h.window;
    let worst = (0..=TAPERS)
        .map(|i| {
            let r = i as f64 / TAPERS as f64;
            let (ga, gm) = (w.gain(alias, r).abs(), w.gain(m, r).abs());
            // The bin is measured through gm; the tail is of the tube, so
            // the alias arrives with ga, rescaled to this shape's view of m.
            ga * w.nominal_gain(m).abs() / gm.max(f64::MIN_POSITIVE)
        })
        .fold(0.0, f64::max);
    worst * true_alias / own
}

/// The highest bin such that it and every bin below it carry less than
/// [`MAX_ALIAS_SHARE`] of aliased signal (at least 1).
pub fn clean_bins(h: &Harmonics, tail: &Tail) -> usize {
    (1..=h.count())
        .take_while(|&m| alias_share(h, tail, m) < MAX_ALIAS_SHARE)
        .last()
        .unwrap_or(1)
}
