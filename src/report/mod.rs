//! What people read from a reconstruction: CSV now, plots later. Depends on
//! the engine's result types only.

pub mod csv;
pub mod plots;
pub mod slice;
