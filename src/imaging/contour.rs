//! The contours the segmentation's steps pass between them (tracking a
//! slice, smoothing the wall, estimating the errors), why following the
//! lumen stopped, and what can go wrong: shared by measure.rs and the
//! modules it calls, so that none of them reaches back into measure.rs.

use serde::Serialize;

use super::volume::VolumeError;

/// Area change between neighbouring slices that counts as a leak.
pub(super) const LEAK_JUMP: f64 = 0.2;
pub(super) const MIN_CIRCULARITY: f64 = 0.8;
/// What a contour's edge read gives beside its points.
#[derive(Debug, Clone, Copy)]
pub(super) struct EdgeRead {
    /// The edge's blur, px.
    pub sigma_px: f64,
    /// See `Quality::edge_noise_bias` (measure.rs).
    pub noise_bias: f64,
}

#[derive(Debug, thiserror::Error)]
pub enum MeasureError {
    #[error(transparent)]
    Volume(#[from] VolumeError),
    #[error("no seed: {0}")]
    Seed(String),
    #[error("the segment cannot be measured: {0}")]
    Segment(String),
    #[error("the study has no heart rate; give heart_rate_bpm with the analysis")]
    NoHeartRate,
    #[error("canceled")]
    Canceled,
}

/// One slice's contour, for viewers: pixel coordinates (row, column) of the
/// slice image, rounded to 0.01 px.
#[derive(Debug, Clone, Serialize)]
pub struct SliceContour {
    pub slice: usize,
    pub points_px: Vec<[f64; 2]>,
    pub area_mm2: f64,
    pub converged: bool,
    /// The contour left the lumen here (a side branch, a plaque) and the
    /// lumen resumed within a few millimetres: shown, but the wall surface
    /// passes over it.
    #[serde(skip_serializing_if = "std::ops::Not::not")]
    pub bridged: bool,
    /// A calcified plaque (or bone) lies just outside the contour: its
    /// blur moves the edge found with the cycle, so the wall surface
    /// passes over this slice too (unless most slices have one).
    #[serde(skip_serializing_if = "std::ops::Not::not")]
    pub calcium: bool,
}

#[derive(Debug, Clone, Serialize)]
pub struct PhaseContours {
    pub phase_percent: f64,
    pub slices: Vec<SliceContour>,
}

/// Why following the lumen from one slice to the next stopped.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) enum Stop {
    Branch,
    LumenLost,
    /// The centerline bends into the arch.
    Arch,
}

/// The first slice, each way (down, up in slice index), where some phase
/// lost the lumen, and why.
pub(super) type Stops = [Option<(usize, Stop)>; 2];

impl Stop {
    pub(super) fn code(self) -> &'static str {
        match self {
            Stop::Branch => "branch",
            Stop::LumenLost => "lumen_lost",
            Stop::Arch => "arch",
        }
    }
}
