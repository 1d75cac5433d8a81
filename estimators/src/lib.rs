//! CathSense's own science, as pure functions: no I/O, no OpenCV, no async.
//!
//! Modules so far:
//! - [`catheter`]: the catheter library (geometry, material, derived section
//!   properties such as the bending stiffness EI that every force scales with).
//! - [`shape`]: ordered 3D points to a differentiable centerline (published
//!   single Bezier, or composite quintic B-spline), its arc length,
//!   rotation-minimising frame, curvature and bending vector.
//!
//! - [`rod`]: the forward static Kirchhoff rod (ground truth).
//! - [`estimate`]: force estimators (`balance`, `steerable`).
//! - [`synthetic`]: loaded catheters from the forward rod for tests and benches.
//! - [`vessels`]: a vessel tree (tube network) and its lumen's clearance.
//! - [`metrics`]: procedure metrics of a force series (mean, max, FIT,
//!   peaks, minimum detectable force, MAE, MA10) and the Wilcoxon test.
//!
//! See ARCHITECTURE.md for the data flow they slot into.

// Numerical kernels index arrays the way the published algorithms are written
// (de Casteljau, The NURBS Book A2.3); iterator rewrites would obscure them.
#![allow(clippy::needless_range_loop)]

pub mod banded;
pub mod beam_fem;
pub mod catheter;
pub mod estimate;
pub mod metrics;
pub mod rod;
pub mod shape;
pub mod stiffness;
pub mod synthetic;
pub mod vessels;
