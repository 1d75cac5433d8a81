//! The vessel model a cath lab would have: the phantom as registered to the
//! imaging, with a registration error (a rigid rotation about the port and
//! a translation) drawn per seed. What `simulate` writes as `vessels.json`;
//! no estimator ever reads the exact phantom.

use super::phantom::{PhantomSpec, RegistrationSpec};
use nalgebra::{Rotation3, Vector3};
use rand::SeedableRng;
use rand_distr::{Distribution, Normal};
use serde::Serialize;

/// Default registration error: 1 mm RMS translation, 1 deg RMS rotation
/// about the port (a CT roadmap registered to the imaging).
pub const DEFAULT_TRANSLATION_RMS_MM: f64 = 1.0;
pub const DEFAULT_ROTATION_RMS_DEG: f64 = 1.0;

/// One drawn registration error: the model is the phantom rotated about
/// the port by `rotation_deg` about `rotation_axis`, then moved by
/// `translation_mm`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct RegistrationError {
    pub translation_mm: [f64; 3],
    pub rotation_axis: [f64; 3],
    pub rotation_deg: f64,
    /// The RMS it was drawn with (what the model declares).
    pub translation_rms_mm: f64,
    pub rotation_rms_deg: f64,
}

impl RegistrationError {
    /// Draws an error of RMS `translation_rms_mm` (magnitude) and
    /// `rotation_rms_deg` (angle), isotropic, seeded by `seed` (its own
    /// stream: the run's other draws do not change).
    pub fn draw(seed: u64, translation_rms_mm: f64, rotation_rms_deg: f64) -> RegistrationError {
        let mut rng = rand::rngs::StdRng::seed_from_u64(seed ^ 0x5245_4749_5354_4552);
        let per_axis = |rms: f64| Normal::new(0.0, rms / 3f64.sqrt()).expect("finite sd");
        let t = per_axis(translation_rms_mm);
        let r = per_axis(rotation_rms_deg);
        let translation_mm = [0; 3].map(|_| t.sample(&mut rng));
        let rotation = Vector3::from([0; 3].map(|_| r.sample(&mut rng)));
        let rotation_deg = rotation.norm();
        let rotation_axis = if rotation_deg > 0.0 {
            (rotation / rotation_deg).into()
        } else {
            [1.0, 0.0, 0.0]
        };
        RegistrationError {
            translation_mm,
            rotation_axis,
            rotation_deg,
            translation_rms_mm,
            rotation_rms_deg,
        }
    }

    /// Where the model puts the phantom point `x_mm`, for a port at
    /// `port_mm`.
    pub fn apply(&self, port_mm: &Vector3<f64>, x_mm: &Vector3<f64>) -> Vector3<f64> {
        // x + (R - I)(x - port) + t: exactly x when there is no error.
        let arm = x_mm - port_mm;
        x_mm + (self.rotation() * arm - arm) + Vector3::from(self.translation_mm)
    }

    fn rotation(&self) -> Rotation3<f64> {
        Rotation3::from_axis_angle(
            &nalgebra::Unit::new_normalize(Vector3::from(self.rotation_axis)),
            self.rotation_deg.to_radians(),
        )
    }

    /// The phantom as the registered model: every centerline point and the
    /// port moved, radii kept, the declared RMS recorded.
    pub fn registered(&self, spec: &PhantomSpec) -> PhantomSpec {
        let port = Vector3::from(spec.port.position);
        let mut model = spec.clone();
        for vessel in &mut model.vessels {
            for p in &mut vessel.points {
                let x = self.apply(&port, &Vector3::new(p[0], p[1], p[2]));
                p[..3].copy_from_slice(x.as_slice());
            }
        }
        model.port.position = self.apply(&port, &port).into();
        model.port.direction = (self.rotation() * Vector3::from(spec.port.direction)).into();
        model.registration = Some(RegistrationSpec {
            translation_rms_mm: self.translation_rms_mm,
            rotation_rms_deg: self.rotation_rms_deg,
        });
        model
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rig::phantom;

    #[test]
    fn draws_are_seeded_and_of_the_asked_rms() {
        assert_eq!(
            RegistrationError::draw(3, 1.0, 1.0),
            RegistrationError::draw(3, 1.0, 1.0)
        );
        let n = 4000;
        let (mut t2, mut r2) = (0.0, 0.0);
        for seed in 0..n {
            let e = RegistrationError::draw(seed, 1.0, 2.0);
            t2 += Vector3::from(e.translation_mm).norm_squared();
            r2 += e.rotation_deg * e.rotation_deg;
        }
        let (t_rms, r_rms) = ((t2 / n as f64).sqrt(), (r2 / n as f64).sqrt());
        assert!((t_rms - 1.0).abs() < 0.05, "translation RMS {t_rms} mm");
        assert!((r_rms - 2.0).abs() < 0.1, "rotation RMS {r_rms} deg");
    }

    /// The model is the phantom moved rigidly: distances between its points
    /// and its radii are kept, the port moves by the translation only, and
    /// a point 100 mm from the port by at most the translation plus the
    /// rotation's arc.
    #[test]
    fn the_registered_model_is_the_phantom_moved_rigidly() {
        let phantom = phantom::thesis();
        let e = RegistrationError::draw(7, 1.0, 1.0);
        let model = e.registered(&phantom.spec);
        let port = Vector3::from(phantom.spec.port.position);
        let moved = Vector3::from(model.port.position) - port;
        assert!((moved - Vector3::from(e.translation_mm)).norm() < 1e-12);
        let t = Vector3::from(e.translation_mm).norm();
        for (v, m) in phantom.spec.vessels.iter().zip(&model.vessels) {
            for (p, q) in v.points.iter().zip(&m.points) {
                assert_eq!(p[3], q[3], "radius kept");
                let x = Vector3::new(p[0], p[1], p[2]);
                let y = Vector3::new(q[0], q[1], q[2]);
                let arc = (x - port).norm() * e.rotation_deg.to_radians();
                assert!((y - x).norm() <= t + arc + 1e-9);
            }
            let (a, b) = (v.points[0], v.points[v.points.len() - 1]);
            let (c, d) = (m.points[0], m.points[m.points.len() - 1]);
            let span = |p: [f64; 4], q: [f64; 4]| {
                (Vector3::new(p[0], p[1], p[2]) - Vector3::new(q[0], q[1], q[2])).norm()
            };
            assert!((span(a, b) - span(c, d)).abs() < 1e-9);
        }
        assert_eq!(
            model.registration,
            Some(RegistrationSpec {
                translation_rms_mm: 1.0,
                rotation_rms_deg: 1.0
            })
        );
        // No error, no change.
        let exact = RegistrationError::draw(7, 0.0, 0.0).registered(&phantom.spec);
        for (v, m) in phantom.spec.vessels.iter().zip(&exact.vessels) {
            assert_eq!(v.points, m.points);
        }
    }
}
