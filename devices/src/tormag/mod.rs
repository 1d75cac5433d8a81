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
//! - [`magnetoelastic`]: the MRE ring's radial equilibrium under the
//!   magnets' field (Sec. 7.2.4-7.2.8, re-derived), fitted to Table 7.6:
//!   the design tool of `cathsense tormag model`.
//! - [`dc_motor`]: the active alternative (Sec. 3.3.3): a DC motor under PI
//!   current control rendering T = F r.

pub mod control;
pub mod curve;
pub mod dc_motor;
pub mod magnetoelastic;
pub mod plugin;
pub mod wire;
