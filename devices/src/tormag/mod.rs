//! TorMag, the magnetorheological haptic brake (thesis Chapter 7): the
//! desired feedback force becomes a torque on the roller, the torque a
//! magnet separation on the MRE's calibration curve.
//!
//! - [`curve`]: the torque-separation calibration (Eq. 204), its inversion
//!   and refit, and the force plan of `cathsense tormag plan`.
//! - [`control`]: the magnet-separation PID on the identified drive (Eq. 206).
//! - [`wire`]: the serial protocol (`TMG1`).
//! - [`plugin`]: the serial plugin that renders the force estimate, with
//!   its ramps and its fall-back to the lowest renderable force.
//! - [`simulated`]: the drive, firmware PID and torque sensor behind a tty.
//! - [`dc_motor`]: the active alternative (Sec. 3.3.3): a DC motor under PI
//!   current control rendering T = F r.

pub mod control;
pub mod curve;
pub mod dc_motor;
pub mod plugin;
pub mod simulated;
pub mod wire;
