//! The simulated rig: a physical digital twin of the cath-lab bench.
//!
//! - [`phantom`]: the vascular phantom (tube network, JSON, built-in anatomy).
//! - [`bending`]: discrete elastic rod energies on node positions.
//! - [`catheter_sim`]: the catheter fed through the port into the phantom,
//!   wall contact and stick-slip friction, solved quasi-statically per frame.
//! - [`scenario`]: the scripted operator, the reference sensor, a run.
//! - [`cameras`]: the two rendering cameras and their stereo pipeline.
//! - [`plugin`]: the rig as `serve`'s live shape sensor.
//! - [`wrist`]: the simulated surgeon's wrist on the MiCarp wristband (UDP).
//! - the banded Cholesky its Newton steps use is `estimators::banded`.

#![allow(clippy::needless_range_loop)]

pub mod bending;
pub mod cameras;
pub mod catheter_sim;
pub mod phantom;
pub mod plugin;
pub mod registration;
pub mod scenario;
pub mod wrist;

#[cfg(test)]
mod tests;
