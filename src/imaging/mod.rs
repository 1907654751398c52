//! Imaging: DICOM instances -> an index of their geometry and cardiac phase
//! -> a 4D volume (phase x slice x row x column, HU). No HTTP, no SQL: the
//! service stores files and rows, this module reads and arranges them.
//!
//! - [`instance`]: one file's header, checked, as an [`InstanceMeta`].
//! - [`structure`]: every declared length checked against the file first.
//! - [`layout`]: which instances form which phase and slice, and what is wrong.
//! - [`volume`]: decoding pixels into HU along that layout.
//! - [`noise`]: the image noise and the lumen's value, read before segmenting.
//! - [`part10`]: where a Part 10 file's meta header ends and its data set begins.
//! - [`filter`], [`snake`], [`seed`], [`track`], [`surface`], [`measure`]: segmentation
//!   (balloon snake per slice and phase), the smoothed wall, and the area
//!   table S(t, x) measured perpendicular to its centerline.

mod arch;
mod contour;
mod errors;
pub mod filter;
pub mod instance;
pub mod layout;
pub mod measure;
pub mod noise;
pub mod part10;
mod seed;
pub mod snake;
pub mod straighten;
mod structure;
mod surface;
mod track;
pub mod volume;

pub use surface::ERROR_CORRELATION_SLICES;

pub use instance::{
    FrameMeta, ImageMeta, InstanceError, InstanceMeta, read_instance, read_instance_bytes,
    read_instance_header,
};
pub use layout::{PhaseSource, StudyLayout};
pub use volume::{Volume4D, VolumeError};
