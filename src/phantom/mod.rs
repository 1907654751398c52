//! Ground truth for checking the product: phantoms whose answer is known.
//! Not a production path; `ctaflow phantom` and the tests use it.
//!
//! - [`anatomy`]: a CTA study with the anatomy around the aorta that real
//!   scans show (wall, fat, lung, spine, plaques, branches, motion, a
//!   curved centerline), rendered by point sampling.

pub mod anatomy;
