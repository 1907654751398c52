//! What people read from a reconstruction: CSV, SVG plots, the slice with
//! its contour, and the report (findings, PDF) with its DICOM objects (SR,
//! Encapsulated PDF). Depends on the engine's result types only.

pub mod csv;
pub mod dicom;
pub mod encapsulated;
pub mod findings;
pub mod pdf;
pub mod plots;
pub mod slice;
pub mod sr;
