//! The patient robot: insertion and rotation axes behind a serial line.
//!
//! - [`wire`]: the versioned line protocol (`CSR1`), both directions.
//! - [`plugin`]: the serial plugin (encoder positions in, commands out,
//!   reconnect with backoff).
//! - [`interlock`]: insertion holds on high, stale or invalid force estimates
//!   until the operator resumes.
//! - [`controls`]: what the server sees and sets of a robot (target,
//!   interlock gate, positions), the wrist follower, and a robot driven on a
//!   serial port of its own.

pub mod controls;
pub mod interlock;
pub mod plugin;
pub mod wire;
