//! Friction from the material velocity (NOTES.md). The thesis's Eq. 69
//! takes the sliding direction from c_dot at a fixed curve parameter, which
//! misses axial sliding entirely (a catheter pushed along a fixed path does
//! not change shape at fixed s). A catheter is inextensible, so a material
//! point keeps its distance from the tip: its velocity is
//!   v(d) = (c_now(L_now - d) - c_prev(L_prev - d)) / dt,
//! the insertion rate along the path plus the shape's change at that
//! distance from the tip. A contact with normal force f_n then carries the
//! kinetic friction -mu |f_n| sgn(v . d1) d1 on the catheter (Coulomb,
//! along the rod: transverse sliding at a wall contact is the normal
//! direction's business). Where the sliding speed is below
//! [`STATIC_SPEED_MM_S`] the contact is taken as sticking and its friction
//! left out (static friction is indeterminate from one frame).

use super::moment_balance::Balance;
use crate::shape::Shape;
use nalgebra::{DVector, Vector3};

/// Sliding speed below which a contact is taken as sticking, mm/s.
pub const STATIC_SPEED_MM_S: f64 = 0.5;

/// Kinetic friction with the material velocity of the frame.
#[derive(Debug, Clone, PartialEq)]
pub struct Friction {
    /// Kinetic friction coefficient.
    pub mu: f64,
    /// Material velocity at s = k / (n - 1) of the current frame, mm/s.
    velocity_mm_s: Vec<Vector3<f64>>,
}

impl Friction {
    /// From the previous and the current frame's fitted shapes, `dt_s` apart.
    pub fn from_frames(mu: f64, previous: &Shape, current: &Shape, dt_s: f64) -> Option<Friction> {
        if !(dt_s > 0.0 && dt_s.is_finite() && mu >= 0.0) {
            return None;
        }
        let (l_now, l_prev) = (current.length_mm(), previous.length_mm());
        let n = 101;
        let velocity_mm_s = (0..n)
            .map(|k| {
                let s = k as f64 / (n - 1) as f64;
                let d = (1.0 - s) * l_now;
                let before = if d <= l_prev {
                    previous.position_mm(1.0 - d / l_prev)
                } else {
                    // The point was outside the view (proximal of the port):
                    // it came in along the port tangent.
                    let port = previous.sample(0.0);
                    port.position_mm - port.frame.d1 * (d - l_prev)
                };
                (current.position_mm(s) - before) / dt_s
            })
            .collect();
        Some(Friction { mu, velocity_mm_s })
    }

    /// Material velocity at s, mm/s (linear between the samples).
    pub fn velocity_mm_s(&self, s: f64) -> Vector3<f64> {
        let n = self.velocity_mm_s.len();
        let x = (s.clamp(0.0, 1.0) * (n - 1) as f64).min((n - 1) as f64 - 1e-12);
        let i = x.floor() as usize;
        let t = x - i as f64;
        self.velocity_mm_s[i] * (1.0 - t) + self.velocity_mm_s[i + 1] * t
    }

    /// The friction on the catheter at a contact of normal force `normal_n`
    /// at s with tangent `d1`, N.
    pub fn force_n(&self, s: f64, d1: &Vector3<f64>, normal_n: &Vector3<f64>) -> Vector3<f64> {
        let sliding = self.velocity_mm_s(s).dot(d1);
        if sliding.abs() < STATIC_SPEED_MM_S {
            return Vector3::zeros();
        }
        -d1 * (self.mu * normal_n.norm() * sliding.signum())
    }
}

/// A contact's point of application for friction: its locus, position and
/// tangent, and the normal-plane axes its two coefficients act along.
#[derive(Debug, Clone, Copy)]
pub(crate) struct FrictionPoint {
    pub s: f64,
    pub position: Vector3<f64>,
    pub tangent: Vector3<f64>,
    pub normal_axes: [Vector3<f64>; 2],
}

/// Kinetic friction iterated with the normal forces it depends on: its
/// moments enter the balance, so re-solve the normal coefficients with the
/// measured moments less the friction's, a few fixed-point passes (a small
/// correction to the bending). `solve` maps measured moments (2 J, the
/// balance's rows) to (coefficients, RSS). Returns the solution and the
/// friction forces, or the frictionless solution with zero friction when
/// the iteration does not settle or feeds the friction back into ever
/// larger normal forces (an ill-conditioned frame).
pub(crate) fn iterate(
    model: &Friction,
    balance: &Balance,
    points: &[FrictionPoint],
    frictionless: (DVector<f64>, f64),
    solve: impl Fn(&DVector<f64>) -> Option<(DVector<f64>, f64)>,
) -> ((DVector<f64>, f64), Vec<Vector3<f64>>) {
    let mut friction = vec![Vector3::zeros(); points.len()];
    let mut current = frictionless.clone();
    for _ in 0..8 {
        let next: Vec<Vector3<f64>> = points
            .iter()
            .enumerate()
            .map(|(k, p)| {
                let normal =
                    p.normal_axes[0] * current.0[2 * k] + p.normal_axes[1] * current.0[2 * k + 1];
                model.force_n(p.s, &p.tangent, &normal)
            })
            .collect();
        let change = next
            .iter()
            .zip(&friction)
            .map(|(a, b)| (a - b).norm())
            .fold(0.0, f64::max);
        friction = next;
        let mut moments = balance.rhs.clone();
        for (p, f) in points.iter().zip(&friction) {
            for (row, st) in balance.stations.iter().enumerate() {
                if p.s > st.s {
                    let m = (p.position - st.position).cross(f);
                    moments[2 * row] -= m.dot(&st.d2);
                    moments[2 * row + 1] -= m.dot(&st.d3);
                }
            }
        }
        if let Some(solved) = solve(&moments) {
            current = solved;
        }
        if change < 1e-6 {
            let total = |x: &DVector<f64>| x.norm();
            if total(&current.0) < 3.0 * total(&frictionless.0) + 0.1 {
                return (current, friction);
            }
            break;
        }
    }
    (frictionless, vec![Vector3::zeros(); points.len()])
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::estimate::balance::{self, BalanceOptions};
    use crate::rod::{solve_clamped, PointLoad, RodLoads, RodProperties};
    use crate::shape::{fit, FitOptions};
    use crate::synthetic::loaded_catheter;
    use nalgebra::Rotation3;

    const EI: f64 = 715.7;

    /// A catheter pushed 1 mm along its own path in 50 ms with wall contacts
    /// `spec` carrying kinetic friction mu |f_n| against the motion: the
    /// shapes from the forward rod, the loads dead at their solved values.
    /// Returns (current shape, friction model, true port force, true total
    /// friction).
    fn pushed(
        spec: &[crate::synthetic::LoadSpec],
        mu: f64,
    ) -> (Shape, Friction, Vector3<f64>, Vector3<f64>) {
        let (length, step_mm, dt) = (60.0, 1.0, 0.05);
        let normal = loaded_catheter(length, EI, spec, None, 400, 0).unwrap();
        let props = RodProperties {
            length_mm: length,
            ei_nmm2: EI,
            gj_nmm2: EI / 1.395,
        };
        // Friction opposes the sliding, which is along +d1 while inserting.
        let mut loads = RodLoads::default();
        let mut friction_truth = Vector3::zeros();
        for l in &normal.loads {
            let k = normal
                .rod
                .s_mm
                .partition_point(|x| *x < l.s_mm)
                .min(normal.rod.s_mm.len() - 1);
            let d1 = normal.rod.rotation[k] * Vector3::x();
            let f = -d1 * (mu * l.force_n.norm());
            friction_truth += f;
            loads.points.push(*l);
            loads.points.push(PointLoad {
                s_mm: l.s_mm,
                force_n: f,
            });
        }
        let rod =
            solve_clamped(&props, Vector3::zeros(), Rotation3::identity(), &loads, 600).unwrap();
        let sample = |upto: f64| -> Vec<[f64; 3]> {
            (0..400)
                .map(|j| {
                    let p = rod.position_at(upto * j as f64 / 399.0);
                    [p.x, p.y, p.z]
                })
                .collect()
        };
        let current = fit(&sample(length), &FitOptions::default()).unwrap();
        let previous = fit(&sample(length - step_mm), &FitOptions::default()).unwrap();
        let model = Friction::from_frames(mu, &previous, &current, dt).unwrap();
        // The material moves along the rod at the insertion rate.
        let v = model.velocity_mm_s(0.6);
        assert!(
            (v.norm() - step_mm / dt).abs() < 0.1 * step_mm / dt,
            "{v:?}"
        );
        (current, model, rod.base_force_n(), friction_truth)
    }

    #[test]
    fn friction_along_the_material_velocity_recovers_the_port_force() {
        let (current, model, truth, friction_truth) =
            pushed(&[(35.0, 0.3, 0.5), (60.0, 0.15, 2.0)], 0.3);
        let frictionless = balance::estimate(&current, &BalanceOptions::new(EI, 0.0));
        let with = balance::estimate(
            &current,
            &BalanceOptions {
                friction: Some(model),
                ..BalanceOptions::new(EI, 0.0)
            },
        );
        let before = (frictionless.base_force_n - truth).norm();
        let after = (with.base_force_n - truth).norm();
        eprintln!(
            "friction: truth {:.3} N (friction {:.3} N); frictionless error {before:.4} N, with friction {after:.4} N, friction estimated {:.3} N",
            truth.norm(),
            friction_truth.norm(),
            with.friction_n.norm()
        );
        assert!(
            after < 0.25 * before,
            "{after} N against {before} N without"
        );
        assert!((with.friction_n - friction_truth).norm() < 0.3 * friction_truth.norm());
    }

    #[test]
    fn a_still_catheter_has_no_kinetic_friction() {
        let c = loaded_catheter(60.0, EI, &[(60.0, 0.2, 0.0)], None, 400, 0).unwrap();
        let shape = fit(&c.points_mm, &FitOptions::default()).unwrap();
        let model = Friction::from_frames(0.3, &shape, &shape, 0.05).unwrap();
        let d1 = shape.sample(1.0).frame.d1;
        assert_eq!(
            model.force_n(1.0, &d1, &Vector3::new(0.0, 0.2, 0.0)),
            Vector3::zeros()
        );
        assert!(Friction::from_frames(0.3, &shape, &shape, 0.0).is_none());
    }
}
