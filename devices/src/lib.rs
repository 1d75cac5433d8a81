//! CathSense device plugins: the real devices and the traits they share.
//!
//! Every device is a plugin that runs as its own task, publishes typed,
//! time-stamped samples and reports its health through a
//! [`health::DeviceHealth`] that the server turns into
//! [`protocol::DeviceState`] for the console. The image science and the
//! stereo plugin are the `vision` crate; the simulated rig and every device
//! simulator are the `sim` crate.
//!
//! - [`health`]: a plugin's status, rate, sample age and error count.
//! - [`file_checks`]: checks of the numbers in calibration files.
//! - [`input`]: line- and field-precise parsing of the JSON Lines file
//!   contracts (frames, ground truth).
//! - [`shape_sensor`]: the plugin trait every shape source implements.
//! - [`replay`]: the recorded-frames shape sensor (and the reference force
//!   sensor of a recorded ground truth), replayed at the frames' own
//!   timestamps, looping.
//! - [`serial`]: raw serial ports, pseudo-terminals, checksummed line framing.
//! - [`robot`]: the patient robot (`CSR1`), its interlock and controls.
//! - [`tormag`]: the TorMag brake (`TMG1`) and the DC-motor renderer (`DCM1`).
//! - [`micarp`]: the MiCarp wrist sensor's datagrams, calibration, rotation.
//! - [`reference`]: the reference force sensor (Net F/T over RDT, CSV).

pub mod file_checks;
pub mod health;
pub mod input;
pub mod micarp;
pub mod reference;
pub mod replay;
pub mod robot;
pub mod serial;
pub mod shape_sensor;
pub mod tormag;
