//! MiCarp, the wrist rotation sensor (thesis Chapter 6): two IMU boards on a
//! wristband, 120 deg apart about the forearm, and a grasp pressure sensor.
//!
//! - [`calibration`]: relative rotation of the boards (Kabsch, closed form),
//!   the catheter (roll) axis, gyro biases, the grasp threshold.
//! - [`rotation`]: the signed, unwrapped rotation about the catheter axis
//!   (the product's default), with the observability condition, gyro
//!   fusion, false-zero rejection and the grasp logic that turns it into
//!   robot increments.
//!
//! Observability: accelerometers see gravity only, so a rotation about the
//! vertical is invisible to them. The roll about the catheter axis k is
//! observable from gravity only while gravity has a component across k:
//! samples where the angle between gravity and k is below
//! [`rotation::MIN_OBSERVABLE_TILT_DEG`] are flagged (gyros carry the angle
//! through them where present).

pub mod calibration;
pub mod plugin;
pub mod published;
pub mod rotation;
pub mod wire;
