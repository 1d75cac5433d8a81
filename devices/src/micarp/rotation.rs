//! The signed, unwrapped rotation about the catheter axis, and the grasp
//! logic that turns it into robot increments.
//!
//! Gravity seen by the boards (board 2 rotated into board 1's frame, the two
//! averaged) is projected on the plane normal to the catheter axis k; its
//! angle there, relative to the first valid sample, is minus the device's
//! roll (a roll by +a about k turns gravity by -a in the device's frame).
//! With gyros the roll rate about k (bias removed, both boards averaged) is
//! integrated and pulled towards the gravity angle with a time constant
//! [`FUSION_TIME_CONSTANT_S`] (a complementary filter: the gyro carries fast
//! motion and wrist acceleration, gravity removes the drift). Without gyros
//! the gravity angle is used as it is.

use super::calibration::{MicarpCalibration, FALSE_ZERO_G};
use crate::input::ImuSample;
use nalgebra::{Matrix3, Vector3};
use serde::Serialize;

/// Below this angle between gravity and the catheter axis the roll is not
/// observable from the accelerometers, deg.
pub const MIN_OBSERVABLE_TILT_DEG: f64 = 20.0;
/// Time constant of the gravity correction of the gyro angle, s.
pub const FUSION_TIME_CONSTANT_S: f64 = 0.5;

/// One output sample of `cathsense micarp angles`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct AngleSample {
    pub t: f64,
    /// Rotation about the catheter axis since the first valid sample, deg.
    pub angle_deg: f64,
    /// Whether the catheter is grasped (pressure below the threshold).
    pub grasp: bool,
    /// Rotation since the last grasp-ON while grasped (what the robot
    /// replicates), deg; 0 when released.
    pub increment_deg: f64,
    /// False when the sample was rejected (false zero) or the roll is not
    /// observable and no gyro carries it.
    pub valid: bool,
}

fn v(a: &[f64; 3]) -> Vector3<f64> {
    Vector3::new(a[0], a[1], a[2])
}

/// Tracks the roll and the grasp over a stream of samples.
pub struct RotationTracker {
    r: Matrix3<f64>,
    axis: Vector3<f64>,
    bias1: Vector3<f64>,
    bias2: Vector3<f64>,
    offset1: Vector3<f64>,
    offset2: Vector3<f64>,
    threshold_v: f64,
    reference: Option<(Vector3<f64>, Vector3<f64>)>,
    angle_rad: Option<f64>,
    gravity_angle_rad: f64,
    last_t: Option<f64>,
    grasp_origin_rad: Option<f64>,
}

impl RotationTracker {
    pub fn new(calibration: &MicarpCalibration) -> RotationTracker {
        let c = calibration;
        RotationTracker {
            r: Matrix3::from_fn(|i, j| c.r_1_from_2[i][j]),
            axis: v(&c.catheter_axis).normalize(),
            bias1: c.gyro_bias1.map_or(Vector3::zeros(), |b| v(&b)),
            bias2: c.gyro_bias2.map_or(Vector3::zeros(), |b| v(&b)),
            offset1: v(&c.accel_offset1_g),
            offset2: v(&c.accel_offset2_g),
            threshold_v: c.grasp_threshold_v,
            reference: None,
            angle_rad: None,
            gravity_angle_rad: 0.0,
            last_t: None,
            grasp_origin_rad: None,
        }
    }

    /// The gravity angle about the axis, unwrapped against the last one, or
    /// None when unobservable.
    fn gravity_angle(&mut self, g: &Vector3<f64>) -> Option<f64> {
        let across = g - self.axis * self.axis.dot(g);
        if across.norm() < MIN_OBSERVABLE_TILT_DEG.to_radians().sin() {
            return None;
        }
        let (e1, e2) = *self.reference.get_or_insert_with(|| {
            let e1 = across.normalize();
            (e1, self.axis.cross(&e1))
        });
        let raw = -(across.dot(&e2)).atan2(across.dot(&e1));
        let previous = self.gravity_angle_rad;
        let wrapped = (raw - previous + std::f64::consts::PI)
            .rem_euclid(2.0 * std::f64::consts::PI)
            - std::f64::consts::PI;
        self.gravity_angle_rad = previous + wrapped;
        Some(self.gravity_angle_rad)
    }

    /// Takes one sample.
    pub fn update(&mut self, s: &ImuSample) -> AngleSample {
        let dt = self.last_t.map_or(0.0, |t| (s.t_s - t).max(0.0));
        self.last_t = Some(s.t_s);
        let (a1, a2) = (v(&s.a1_g), v(&s.a2_g));
        let false_zero = a1.norm() < FALSE_ZERO_G || a2.norm() < FALSE_ZERO_G;
        let rate = match (s.w1_rad_s, s.w2_rad_s) {
            (Some(w1), Some(w2)) => {
                Some(((v(&w1) - self.bias1) + self.r * (v(&w2) - self.bias2)) / 2.0)
            }
            (Some(w1), None) => Some(v(&w1) - self.bias1),
            (None, Some(w2)) => Some(self.r * (v(&w2) - self.bias2)),
            (None, None) => None,
        };
        let gravity = if false_zero {
            None
        } else {
            let g = ((a1 - self.offset1).normalize() + self.r * (a2 - self.offset2).normalize())
                .normalize();
            self.gravity_angle(&g)
        };
        let (angle, valid) = match (self.angle_rad, rate, gravity) {
            (None, _, Some(g)) => (Some(g), true),
            (None, _, None) => (None, false),
            (Some(previous), Some(w), g) => {
                let predicted = previous + w.dot(&self.axis) * dt;
                let k = dt / (FUSION_TIME_CONSTANT_S + dt);
                (
                    Some(g.map_or(predicted, |g| predicted + k * (g - predicted))),
                    !false_zero,
                )
            }
            (Some(_), None, Some(g)) => (Some(g), true),
            (Some(previous), None, None) => (Some(previous), false),
        };
        if let Some(a) = angle {
            self.angle_rad = Some(a);
        }
        let current = self.angle_rad.unwrap_or(0.0);
        // Grasp: a slip (pressure back up) stops tracking at once; a new
        // grasp starts a new increment from the current angle.
        let grasp = s.pressure_v < self.threshold_v;
        if grasp {
            self.grasp_origin_rad.get_or_insert(current);
        } else {
            self.grasp_origin_rad = None;
        }
        AngleSample {
            t: s.t_s,
            angle_deg: current.to_degrees(),
            grasp,
            increment_deg: self
                .grasp_origin_rad
                .map_or(0.0, |o| (current - o).to_degrees()),
            valid,
        }
    }
}
