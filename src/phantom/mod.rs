//! Ground truth for checking the product: phantoms whose answer is known.
//! Not a production path; `ctaflow phantom` and the tests use it. Nothing
//! in the engine, imaging or the service depends on it.
//!
//! - [`forward`]: the forward solver, the tube's exact S(t, x) and Q(t, x)
//!   for a prescribed inflow, wall stiffness and outlet reflection.
//! - [`tube`]: an area table (and its truth) from the forward solution,
//!   sampled instantaneously or through a temporal window, with noise.
//! - [`render`]: that tube rendered into CT slices by exact chords.
//! - [`anatomy`]: a CTA study with the anatomy around the aorta that real
//!   scans show (wall, fat, lung, spine, plaques, branches, motion, a
//!   curved centerline), rendered by point sampling.
//! - [`writer`]: a synthetic multiphase CT study, written as DICOM.

pub mod anatomy;
pub mod forward;
pub mod render;
pub mod tube;
pub mod writer;

pub use writer::{PhaseTagging, StudySpec};
