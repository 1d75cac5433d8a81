//! Stereo (and monoplane) shape sensing: images of the catheter to ordered
//! 3D points (thesis Sec. 4.2.1).
//!
//! - [`calibrate`]: checkerboard stereo calibration (pinhole and Psi), JSON.
//! - [`camera`]: the pinhole model (world -> camera -> pixel).
//! - [`plugin`]: the stereo cameras as a shape-sensor plugin (JSON config).
//! - [`psi`]: the thesis's linear 3 x 5 mapping Psi (Eq. 43-44).
//! - [`render`]: synthetic camera images of a catheter (tests, simulated rig).
//! - [`segment`]: catheter mask, skeleton and ordered centerline pixels.
//! - [`sensor`]: stereo and monoplane shape sensors (images to a `Frame`).
//! - [`source`]: V4L2 cameras, video files and image sequences.
//! - [`synthetic`]: a synthetic stereo bench (cameras, catheter, board poses).
//! - [`triangulate`]: left/right correspondence and triangulation (pinhole or Psi).

pub mod calibrate;
pub mod camera;
pub mod plugin;
pub mod psi;
pub mod render;
pub mod segment;
pub mod sensor;
pub mod source;
pub mod synthetic;
pub mod triangulate;
