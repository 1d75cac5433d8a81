//! CathSense's simulators: the digital twin of the cath-lab bench and a
//! simulator for every device, each speaking the real device's protocol so
//! the real plugins are what the tests and `serve --rig` exercise.
//!
//! - [`rig`]: the phantom, the catheter in it, the scripted operator, the
//!   rendering cameras and the rig as a live shape sensor.
//! - [`render`]: camera images of a catheter and of a checkerboard.
//! - [`stereo_bench`]: a synthetic stereo bench (cameras, catheter, boards).
//! - device simulators, named by device: [`robot`] (CSR1), [`tormag`]
//!   (TMG1), [`dc_motor`] (DCM1), [`wristband`] (MiCarp datagrams),
//!   [`netft`] (RDT), [`mini40`] (the rig's reference sensor).
//! - [`tty`]: the device side of a simulated serial device.

pub mod dc_motor;
pub mod mini40;
pub mod netft;
pub mod render;
pub mod rig;
pub mod robot;
pub mod stereo_bench;
pub mod tormag;
pub mod tty;
pub mod wristband;
