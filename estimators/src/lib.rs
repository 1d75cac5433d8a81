//! CathSense's own science, as pure functions: no I/O, no OpenCV, no async.
//!
//! Modules so far:
//! - [`catheter`]: the catheter library (geometry, material, derived section
//!   properties such as the bending stiffness EI that every force scales with).
//!
//! Shape fitting, rod statics and the force estimators arrive with their
//! issues; see ARCHITECTURE.md for the data flow they slot into.

pub mod catheter;
