//! `steerable`: tip force of a tendon-driven catheter from its tip position
//! (thesis Chapter 5), planar.
//!
//! In the bending plane, with the base at the origin and tangent +x, a tip
//! at (x, y) and bending-section length L:
//! - constant curvature: r = (x^2 + y^2) / (2 y) (signed), phi = L / r (Eq. 88-89);
//! - a cubic Bezier p0 = 0, p1 = lambda L e_x, p2 = tip - lambda L (cos phi,
//!   sin phi), p3 = tip (Eq. 84-87), with lambda from the midpoint condition
//!   (Eq. 91) in closed form, lambda = 4 tan(phi / 4) / (3 phi) (docs/thesis.md:
//!   the printed Eq. 93 is garbled);
//! - the moment balance along the catheter, m_tip + (r_tip - r(s)) x f = EI
//!   kappa(s) e_z (Eq. 99-101), with the tip force normal to the tip, f = f_n
//!   (-sin phi, cos phi) (Eq. 105 without tan phi, which blows up at 90 deg),
//!   minimised in least squares along the length (Eq. 102-110): f_n =
//!   -int eta g / int g^2 with eta = m_tip - EI kappa, g = cos phi (x -
//!   x(s)) + sin phi (y - y(s)).
//!
//! Deviations from the printed text, both physics: the planar curvature is
//! signed as the moment balance needs (positive counter-clockwise; Eq. 94
//! carries a stray minus), and the integrals run over arc length (the
//! Bezier parameter is not arc length).

use super::super::shape::bezier::Bezier;
use super::super::shape::curve::ParametricCurve;
use super::super::shape::quadrature::gauss_legendre;
use nalgebra::{Vector2, Vector3};

/// The steerable estimate in the bending plane.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SteerableEstimate {
    /// Tip force on the catheter, N, bending-plane coordinates.
    pub tip_force_n: Vector2<f64>,
    /// Signed normal component f_n, N.
    pub normal_force_n: f64,
    /// Bending angle phi, rad.
    pub bending_angle_rad: f64,
    /// Shape parameter lambda.
    pub lambda: f64,
}

/// lambda of the cubic Bezier that matches a circular arc of angle phi at
/// its midpoint: 4 tan(phi / 4) / (3 phi), 1/3 for a straight section.
pub fn lambda(phi_rad: f64) -> f64 {
    if phi_rad.abs() < 1e-6 {
        1.0 / 3.0
    } else {
        4.0 * (phi_rad / 4.0).tan() / (3.0 * phi_rad)
    }
}

/// Estimates the tip force from the tip position (mm, bending plane), the
/// bending-section length (mm), EI (N*mm^2) and the tendons' tip moment
/// about the plane normal (N*mm).
pub fn estimate(
    tip_mm: Vector2<f64>,
    length_mm: f64,
    ei_nmm2: f64,
    tip_moment_nmm: f64,
) -> SteerableEstimate {
    let (x, y) = (tip_mm.x, tip_mm.y);
    let phi = if y.abs() < 1e-9 * length_mm {
        0.0
    } else {
        length_mm * 2.0 * y / (x * x + y * y)
    };
    let lam = lambda(phi);
    let (c, s) = (phi.cos(), phi.sin());
    let curve = Bezier::new(vec![
        Vector3::zeros(),
        Vector3::new(lam * length_mm, 0.0, 0.0),
        Vector3::new(x - lam * length_mm * c, y - lam * length_mm * s, 0.0),
        Vector3::new(x, y, 0.0),
    ]);
    let (nodes, weights) = gauss_legendre(8);
    let (mut numerator, mut denominator) = (0.0, 0.0);
    const PANELS: usize = 8;
    for panel in 0..PANELS {
        let (a, b) = (
            panel as f64 / PANELS as f64,
            (panel + 1) as f64 / PANELS as f64,
        );
        for (node, w) in nodes.iter().zip(&weights) {
            let u = 0.5 * (a + b) + 0.5 * (b - a) * node;
            let d = curve.derivatives(u);
            let speed = d.d1.norm();
            let kappa = (d.d1.x * d.d2.y - d.d1.y * d.d2.x) / speed.powi(3);
            let eta = tip_moment_nmm - ei_nmm2 * kappa;
            let g = c * (x - d.position.x) + s * (y - d.position.y);
            let ds = 0.5 * (b - a) * w * speed;
            numerator += eta * g * ds;
            denominator += g * g * ds;
        }
    }
    let normal_force_n = if denominator > 0.0 {
        -numerator / denominator
    } else {
        0.0
    };
    SteerableEstimate {
        tip_force_n: Vector2::new(-s, c) * normal_force_n,
        normal_force_n,
        bending_angle_rad: phi,
        lambda: lam,
    }
}

#[cfg(test)]
mod tests;
