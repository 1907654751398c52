//! The robust estimator of docs/method.md section 6, beside the paper's block
//! method: the wave speed from the spatial shape of the area harmonics (with
//! a profile-likelihood interval and, optionally, a log-normal prior), the
//! pulsatile flow from the windowed nonlinear momentum balance at that
//! alpha (with a bootstrap band), and the mean flow from the prior, said so.

mod alias;
mod band;
mod contamination;
pub mod covariance;
mod estimator;
pub(crate) mod flow;
mod model;
mod nonlinear;
pub mod precision;
mod pulsatile;
pub mod speed;
mod tail;
mod wave;

pub use estimator::{estimate, harmonics, unavailable, validate};
pub use model::{Harmonics, WaveModel};
