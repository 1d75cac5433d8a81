//! What every centerline model provides: position and its first three
//! derivatives with respect to the model's own parameter u in [0, 1].

use nalgebra::Vector3;

/// c(u), c'(u), c''(u), c'''(u) (mm, mm per unit u, ...).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CurveDerivatives {
    pub position: Vector3<f64>,
    pub d1: Vector3<f64>,
    pub d2: Vector3<f64>,
    pub d3: Vector3<f64>,
}

impl CurveDerivatives {
    /// Curvature vector kappa N = (c' x c'') x c' / |c'|^4, 1/mm: finite and
    /// zero where the curve is straight (never divides by |c' x c''|).
    pub fn curvature_vector(&self) -> Vector3<f64> {
        let speed2 = self.d1.norm_squared();
        if speed2 == 0.0 {
            return Vector3::zeros();
        }
        self.d1.cross(&self.d2).cross(&self.d1) / (speed2 * speed2)
    }

    /// Frenet torsion (c' x c'') . c''' / |c' x c''|^2, 1/mm; None where the
    /// curvature (relative to the speed) vanishes and torsion is undefined.
    pub fn torsion(&self) -> Option<f64> {
        let b = self.d1.cross(&self.d2);
        let b2 = b.norm_squared();
        let speed = self.d1.norm();
        // |c' x c''| / |c'|^3 is the curvature: require it above 1e-9 / mm.
        if b2 <= (1e-9 * speed.powi(3)).powi(2) {
            return None;
        }
        Some(b.dot(&self.d3) / b2)
    }
}

/// A differentiable centerline parameterised over u in [0, 1].
pub trait ParametricCurve {
    fn derivatives(&self, u: f64) -> CurveDerivatives;
}
