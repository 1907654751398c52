//! How precisely the robust method will read the wave speed from a table
//! whose areas err as it states, before any noise is drawn: the variance
//! of the least-squares η̂ under the stated covariance at the truth (the
//! same sandwich the interval is scaled by), and from it the chance that
//! the interval comes out narrow enough to be called measured. The
//! protocol planner evaluates it on a model vessel's noise-free table.

use super::model::{Harmonics, WaveModel};
use super::speed::{IDENTIFIED_MAX_RATIO, Z90, Z99};
use super::wave::{self, Residual};

/// What the estimator is expected to give at the true η.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Precision {
    /// Standard deviation of η̂ = 1/ĉ², s²/cm².
    pub eta_sd: f64,
    /// Standard deviation of ĉ over c (η's halved: c = η^(-1/2)).
    pub wave_speed_sd: f64,
    /// Probability that the 99 % interval, with the model error, is closed
    /// and at most [`IDENTIFIED_MAX_RATIO`] wide: the "measured" verdict.
    pub probability_measured: f64,
}

/// The precision at `eta` for the noise-free harmonics `h` whose errors
/// (`h.errors`, with their stated size) are what the table will state;
/// `model_error` the relative model error on c the interval carries.
/// `efficiency` (>= 1) scales the standard deviation for what the
/// estimator loses against this bound (measured, see the planner).
pub fn at(
    h: &Harmonics,
    model: WaveModel,
    eta: f64,
    model_error: f64,
    efficiency: f64,
) -> Option<Precision> {
    let s = h.errors.stated_sd_cm2()?;
    if !(eta > 0.0 && eta.is_finite()) {
        return None;
    }
    let mut res = Residual::new(h, model);
    let var = wave::eta_variance(&mut res, eta, 4.0 * eta, &h.errors, s * s)?;
    let eta_sd = efficiency * var.sqrt();
    Some(Precision {
        eta_sd,
        wave_speed_sd: 0.5 * eta_sd / eta,
        probability_measured: probability_measured(eta, eta_sd, model_error),
    })
}

/// P(the verdict is "measured") for η̂ ~ N(η, sd²). The 99 % half-width in
/// η is √((z99 sd)² + (z90 2 m η̂)²) (the estimator's, with the model error
/// m), and a c interval at most r wide needs it below t η̂ with
/// t = (r² - 1)/(r² + 1): so η̂ must exceed z99 sd / √(t² - (2 m z90)²).
pub fn probability_measured(eta: f64, sd: f64, model_error: f64) -> f64 {
    let r2 = IDENTIFIED_MAX_RATIO * IDENTIFIED_MAX_RATIO;
    let t = (r2 - 1.0) / (r2 + 1.0);
    let room = t * t - (2.0 * model_error * Z90).powi(2);
    if room <= 0.0 || sd.is_nan() {
        return 0.0;
    }
    if sd <= 0.0 {
        return 1.0;
    }
    let needed = Z99 * sd / room.sqrt();
    normal_cdf((eta - needed) / sd)
}

/// Φ(z).
pub fn normal_cdf(z: f64) -> f64 {
    0.5 * libm::erfc(-z / std::f64::consts::SQRT_2)
}
