//! The thesis's MiCarp pipeline (Sec. 6.2.4-6.2.5), kept as a labelled
//! **reproduction**, not the product's estimator (that is
//! [`super::rotation`]):
//! 1. roll and pitch of each board from its accelerometer (Eq. 129);
//! 2. "yaw targets" for the calibration samples: the (psi1, psi2) that make
//!    Eq. 130 consistent, R_z(psi1) = Lambda(psi2) with Lambda = R_y(theta1)^T
//!    R_x(phi1)^T R_x(phi2) R_y(theta2) R_z(psi2) 2R1, solved for the
//!    admissibility conditions (Eq. 144; the thesis used SQP, here a grid of
//!    psi2 refined by golden section, psi1 = atan2(Lambda21, Lambda11));
//! 3. a 4-10-2 feed-forward network (ReLU hidden layer) trained on the
//!    normalised (phi1, phi2, theta1, theta2) (Eq. 145-146) to predict them;
//! 4. the spatial angle of board 1's rotation R_x R_y R_z since the first
//!    sample, alpha = arccos((tr R - 1) / 2).
//!
//! docs/thesis.md: accelerometers cannot observe a rotation about the vertical,
//! so the yaw targets are artefacts of the solver, and alpha is unsigned and
//! limited to [0, 180] deg. The printed network puts a ReLU on its outputs
//! too, which would clip every negative yaw: the outputs here are linear.

// Index loops mirror the network's equations.
#![allow(clippy::needless_range_loop)]

use super::calibration::MicarpCalibration;
use crate::input::ImuSample;
use nalgebra::{Matrix3, Rotation3, Vector3};
use rand::{Rng, SeedableRng};

fn rx(a: f64) -> Matrix3<f64> {
    *Rotation3::from_axis_angle(&Vector3::x_axis(), a).matrix()
}
fn ry(a: f64) -> Matrix3<f64> {
    *Rotation3::from_axis_angle(&Vector3::y_axis(), a).matrix()
}
fn rz(a: f64) -> Matrix3<f64> {
    *Rotation3::from_axis_angle(&Vector3::z_axis(), a).matrix()
}

/// Eq. 129: (roll phi, pitch theta) from an accelerometer reading, rad.
pub fn roll_pitch(a: &Vector3<f64>) -> (f64, f64) {
    let theta = (-a.x).atan2((a.y * a.y + a.z * a.z).sqrt());
    let phi = a.y.atan2(a.z);
    (phi, theta)
}

/// The offset-corrected accelerations of a sample, g.
fn accelerations(s: &ImuSample, c: &MicarpCalibration) -> (Vector3<f64>, Vector3<f64>) {
    let v = |a: [f64; 3]| Vector3::new(a[0], a[1], a[2]);
    (
        v(s.a1_g) - v(c.accel_offset1_g),
        v(s.a2_g) - v(c.accel_offset2_g),
    )
}

/// The four inputs (phi1, phi2, theta1, theta2) of a sample.
fn inputs(s: &ImuSample, c: &MicarpCalibration) -> [f64; 4] {
    let (a1, a2) = accelerations(s, c);
    let (phi1, theta1) = roll_pitch(&a1);
    let (phi2, theta2) = roll_pitch(&a2);
    [phi1, phi2, theta1, theta2]
}

/// Eq. 130-144: the yaw pair that makes the two boards' attitudes agree,
/// (psi1, psi2), rad.
pub fn solve_yaw(x: &[f64; 4], r_2_from_1: &Matrix3<f64>) -> (f64, f64) {
    let [phi1, phi2, theta1, theta2] = *x;
    let lambda = |psi2: f64| {
        ry(theta1).transpose()
            * rx(phi1).transpose()
            * rx(phi2)
            * ry(theta2)
            * rz(psi2)
            * r_2_from_1
    };
    // Admissibility (Eq. 144): Lambda's upper 2x2 block is a rotation about z.
    let cost = |psi2: f64| {
        let l = lambda(psi2);
        (l[(0, 0)] - l[(1, 1)]).powi(2) + (l[(0, 1)] + l[(1, 0)]).powi(2)
    };
    let pi = std::f64::consts::PI;
    let mut best = (f64::INFINITY, 0.0);
    for k in 0..360 {
        let psi2 = -pi + 2.0 * pi * k as f64 / 360.0;
        let c = cost(psi2);
        if c < best.0 {
            best = (c, psi2);
        }
    }
    let (mut a, mut b) = (best.1 - pi / 180.0, best.1 + pi / 180.0);
    let g = 0.5 * (5f64.sqrt() - 1.0);
    for _ in 0..40 {
        let (c, d) = (b - g * (b - a), a + g * (b - a));
        if cost(c) < cost(d) {
            b = d;
        } else {
            a = c;
        }
    }
    let psi2 = 0.5 * (a + b);
    let l = lambda(psi2);
    (l[(1, 0)].atan2(l[(0, 0)]), psi2)
}

/// A 4-10-2 feed-forward network: ReLU hidden layer, linear outputs.
#[derive(Debug, Clone)]
pub struct Network {
    w1: [[f64; 4]; 10],
    b1: [f64; 10],
    w2: [[f64; 10]; 2],
    b2: [f64; 2],
}

impl Network {
    fn new(seed: u64) -> Network {
        let mut rng = rand::rngs::StdRng::seed_from_u64(seed);
        let mut u = |scale: f64| rng.random_range(-scale..scale);
        Network {
            w1: std::array::from_fn(|_| std::array::from_fn(|_| u(1.0))),
            b1: std::array::from_fn(|_| u(0.1)),
            w2: std::array::from_fn(|_| std::array::from_fn(|_| u(0.3))),
            b2: [0.0; 2],
        }
    }

    fn hidden(&self, x: &[f64; 4]) -> [f64; 10] {
        std::array::from_fn(|j| {
            (self.b1[j] + (0..4).map(|i| self.w1[j][i] * x[i]).sum::<f64>()).max(0.0)
        })
    }

    pub fn predict(&self, x: &[f64; 4]) -> [f64; 2] {
        let h = self.hidden(x);
        std::array::from_fn(|k| self.b2[k] + (0..10).map(|j| self.w2[k][j] * h[j]).sum::<f64>())
    }

    /// Full-batch gradient descent with momentum on the mean squared error.
    fn train(&mut self, data: &[([f64; 4], [f64; 2])], epochs: usize) {
        let n = data.len() as f64;
        let rate = 0.05;
        let mut velocity = Network {
            w1: [[0.0; 4]; 10],
            b1: [0.0; 10],
            w2: [[0.0; 10]; 2],
            b2: [0.0; 2],
        };
        for _ in 0..epochs {
            let mut g = Network {
                w1: [[0.0; 4]; 10],
                b1: [0.0; 10],
                w2: [[0.0; 10]; 2],
                b2: [0.0; 2],
            };
            for (x, y) in data {
                let h = self.hidden(x);
                let out = self.predict(x);
                for k in 0..2 {
                    let e = 2.0 * (out[k] - y[k]) / n;
                    g.b2[k] += e;
                    for j in 0..10 {
                        g.w2[k][j] += e * h[j];
                        if h[j] > 0.0 {
                            let back = e * self.w2[k][j];
                            g.b1[j] += back;
                            for i in 0..4 {
                                g.w1[j][i] += back * x[i];
                            }
                        }
                    }
                }
            }
            let step = |v: &mut f64, p: &mut f64, grad: f64| {
                *v = 0.9 * *v - rate * grad;
                *p += *v;
            };
            for j in 0..10 {
                for i in 0..4 {
                    step(&mut velocity.w1[j][i], &mut self.w1[j][i], g.w1[j][i]);
                }
                step(&mut velocity.b1[j], &mut self.b1[j], g.b1[j]);
                for k in 0..2 {
                    step(&mut velocity.w2[k][j], &mut self.w2[k][j], g.w2[k][j]);
                }
            }
            for k in 0..2 {
                step(&mut velocity.b2[k], &mut self.b2[k], g.b2[k]);
            }
        }
    }
}

/// The published pipeline, trained on a calibration recording.
#[derive(Debug, Clone)]
pub struct PublishedTracker {
    calibration: MicarpCalibration,
    network: Network,
    /// Eq. 145-146: (mean, max - min) of each input over the training data.
    normalisation: [(f64, f64); 4],
    initial: Option<Matrix3<f64>>,
    /// MAE of the network against its yaw targets on the training data, deg.
    pub training_mae_deg: f64,
}

impl PublishedTracker {
    pub fn train(
        calibration: &MicarpCalibration,
        recording: &[ImuSample],
        seed: u64,
    ) -> PublishedTracker {
        let r_1_from_2 = Matrix3::from_fn(|i, j| calibration.r_1_from_2[i][j]);
        let r_2_from_1 = r_1_from_2.transpose();
        let samples: Vec<[f64; 4]> = recording
            .iter()
            .filter(|s| s.a1_g != [0.0; 3] && s.a2_g != [0.0; 3])
            .step_by(3)
            .map(|s| inputs(s, calibration))
            .collect();
        let normalisation: [(f64, f64); 4] = std::array::from_fn(|i| {
            let values = samples.iter().map(|x| x[i]);
            let mean = values.clone().sum::<f64>() / samples.len().max(1) as f64;
            let (lo, hi) = values.fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| {
                (lo.min(v), hi.max(v))
            });
            (mean, (hi - lo).max(1e-9))
        });
        let normalise = |x: &[f64; 4]| {
            std::array::from_fn(|i| (x[i] - normalisation[i].0) / normalisation[i].1)
        };
        let data: Vec<([f64; 4], [f64; 2])> = samples
            .iter()
            .map(|x| {
                let (psi1, psi2) = solve_yaw(x, &r_2_from_1);
                (normalise(x), [psi1, psi2])
            })
            .collect();
        let mut network = Network::new(seed);
        network.train(&data, 1500);
        let training_mae_deg = data
            .iter()
            .map(|(x, y)| {
                let p = network.predict(x);
                0.5 * ((p[0] - y[0]).abs() + (p[1] - y[1]).abs())
            })
            .sum::<f64>()
            / data.len().max(1) as f64;
        PublishedTracker {
            calibration: calibration.clone(),
            network,
            normalisation,
            initial: None,
            training_mae_deg: training_mae_deg.to_degrees(),
        }
    }

    /// The spatial angle of board 1 since the first sample, deg (unsigned,
    /// [0, 180]); None for a false zero sample.
    pub fn update(&mut self, s: &ImuSample) -> Option<f64> {
        if s.a1_g == [0.0; 3] || s.a2_g == [0.0; 3] {
            return None;
        }
        let x = inputs(s, &self.calibration);
        let normalised: [f64; 4] =
            std::array::from_fn(|i| (x[i] - self.normalisation[i].0) / self.normalisation[i].1);
        let [psi1, _] = self.network.predict(&normalised);
        let r1 = rx(x[0]) * ry(x[2]) * rz(psi1);
        let initial = *self.initial.get_or_insert(r1);
        let cos = (((r1 * initial.transpose()).trace() - 1.0) / 2.0).clamp(-1.0, 1.0);
        Some(cos.acos().to_degrees())
    }
}
