//! CathSense device plugins.
//!
//! Every device is a plugin that runs as its own task, publishes typed,
//! time-stamped samples and reports its health through a [`health::DeviceHealth`]
//! that the server turns into [`protocol::DeviceState`] for the console.
//!
//! - [`input`]: line- and field-precise parsing of the JSON Lines file
//!   contracts (frames, ground truth) of DESIGN.md.
//! - [`shape_sensor`]: the plugin trait every shape source implements.
//! - [`stereo`]: stereo (and monoplane) cameras: capture, segmentation,
//!   calibration, triangulation, and the stereo plugin.
//! - [`replay`]: the recorded-frames shape sensor (and the reference force
//!   sensor of a recorded ground truth), replayed at the frames' own
//!   timestamps, looping.

pub mod health;
pub mod input;
pub mod micarp;
pub mod reference;
pub mod replay;
pub mod rig;
pub mod robot;
pub mod serial;
pub mod shape_sensor;
pub mod stereo;
pub mod tormag;
