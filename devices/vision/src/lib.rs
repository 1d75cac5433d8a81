//! Stereo (and monoplane) shape sensing: images of the catheter to ordered
//! 3D points (thesis Sec. 4.2.1). The images the tests and the simulated rig
//! feed it are rendered by the `sim` crate.
//!
//! - [`calibrate`]: checkerboard stereo calibration (pinhole and Psi), JSON.
//! - [`camera`]: the pinhole model (world -> camera -> pixel).
//! - [`plugin`]: the stereo cameras as a shape-sensor plugin (JSON config).
//! - [`preview`]: downscaled JPEG previews with the segmentation overlay.
//! - [`psi`]: the thesis's linear 3 x 5 mapping Psi (Eq. 43-44).
//! - [`segment`]: catheter mask, skeleton and ordered centerline pixels.
//! - [`sensor`]: stereo and monoplane shape sensors (images to a `Frame`).
//! - [`source`]: V4L2 cameras, video files and image sequences.
//! - [`triangulate`]: left/right correspondence and triangulation (pinhole or Psi).

pub mod calibrate;
pub mod camera;
pub mod plugin;
pub mod preview;
pub mod psi;
pub mod segment;
pub mod sensor;
pub mod source;
pub mod triangulate;
