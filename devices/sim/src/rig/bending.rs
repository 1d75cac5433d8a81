//! Discrete elastic rod energies on node positions (Bergou et al., "Discrete
//! Elastic Rods", SIGGRAPH 2008): stretching of each edge and bending at
//! each interior node through the curvature binormal
//! kappa_b = 2 e1 x e2 / (|e1||e2| + e1 . e2), |kappa_b| = 2 tan(theta / 2),
//! with energy EI / (|e1_rest| + |e2_rest|) |kappa_b - kappa_b_rest|^2, which
//! tends to the Kirchhoff rod's (1/2) EI |kappa - kappa_rest|^2 ds.
//! Torsion is not modelled: the rod is taken as torsionally rigid, its
//! material frame parallel-transported from the port (see `catheter_sim`).
//!
//! This is an independent discretisation from `estimators::rod` (a shooting
//! solver of the continuous Kirchhoff equations), so one can check the other.

use nalgebra::Vector3;

/// The curvature binormal of two consecutive edges.
pub fn curvature_binormal(e1: &Vector3<f64>, e2: &Vector3<f64>) -> Vector3<f64> {
    let d = e1.norm() * e2.norm() + e1.dot(e2);
    e1.cross(e2) * (2.0 / d)
}

/// Bending energy of one node, N*mm, and its gradient with respect to the
/// two edges (e1 = x_i - x_{i-1}, e2 = x_{i+1} - x_i).
/// `stiffness` = EI / (|e1_rest| + |e2_rest|), N*mm.
pub fn bending_energy(
    e1: &Vector3<f64>,
    e2: &Vector3<f64>,
    rest_binormal: &Vector3<f64>,
    stiffness: f64,
) -> (f64, Vector3<f64>, Vector3<f64>) {
    let (l1, l2) = (e1.norm(), e2.norm());
    let d = l1 * l2 + e1.dot(e2);
    let c = e1.cross(e2);
    let kb = c * (2.0 / d);
    let r = kb - rest_binormal;
    let energy = stiffness * r.norm_squared();
    // d kb / d e1 ^T r = 2 (e2 x r) / d - 2 (c . r) (l2 e1 / l1 + e2) / d^2
    let cr = c.dot(&r);
    let w1 = e1 * (l2 / l1) + e2;
    let w2 = e2 * (l1 / l2) + e1;
    let g1 = (e2.cross(&r) * (2.0 / d) - w1 * (2.0 * cr / (d * d))) * (2.0 * stiffness);
    let g2 = (-e1.cross(&r) * (2.0 / d) - w2 * (2.0 * cr / (d * d))) * (2.0 * stiffness);
    (energy, g1, g2)
}

/// Stretching energy of one edge, N*mm, and its gradient with respect to the
/// edge vector; `ea_n` = EA, N.
pub fn stretching_energy(e: &Vector3<f64>, rest_mm: f64, ea_n: f64) -> (f64, Vector3<f64>) {
    let l = e.norm();
    let k = ea_n / rest_mm;
    let strain_mm = l - rest_mm;
    (0.5 * k * strain_mm * strain_mm, e * (k * strain_mm / l))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn gradients_match_finite_differences() {
        let e1 = Vector3::new(4.0, 0.7, -0.3);
        let e2 = Vector3::new(3.5, 2.0, 0.9);
        let rest = Vector3::new(0.01, -0.05, 0.12);
        let (_, g1, g2) = bending_energy(&e1, &e2, &rest, 71.6);
        let h = 1e-6;
        for k in 0..3 {
            let mut d = Vector3::zeros();
            d[k] = h;
            let fd1 = (bending_energy(&(e1 + d), &e2, &rest, 71.6).0
                - bending_energy(&(e1 - d), &e2, &rest, 71.6).0)
                / (2.0 * h);
            let fd2 = (bending_energy(&e1, &(e2 + d), &rest, 71.6).0
                - bending_energy(&e1, &(e2 - d), &rest, 71.6).0)
                / (2.0 * h);
            assert!(
                (fd1 - g1[k]).abs() < 1e-6 * (1.0 + fd1.abs()),
                "e1[{k}]: {fd1} vs {}",
                g1[k]
            );
            assert!(
                (fd2 - g2[k]).abs() < 1e-6 * (1.0 + fd2.abs()),
                "e2[{k}]: {fd2} vs {}",
                g2[k]
            );
        }
        let (_, gs) = stretching_energy(&e1, 4.0, 1433.0);
        let fd = (stretching_energy(&(e1 + Vector3::x() * h), 4.0, 1433.0).0
            - stretching_energy(&(e1 - Vector3::x() * h), 4.0, 1433.0).0)
            / (2.0 * h);
        assert!((fd - gs.x).abs() < 1e-5);
    }

    #[test]
    fn a_bent_node_stores_the_kirchhoff_energy() {
        // Two 5 mm edges turning by theta: curvature theta / 5 mm over 5 mm.
        let theta: f64 = 0.1;
        let e1 = Vector3::new(5.0, 0.0, 0.0);
        let e2 = Vector3::new(theta.cos(), theta.sin(), 0.0) * 5.0;
        let ei = 715.7;
        let (energy, _, _) = bending_energy(&e1, &e2, &Vector3::zeros(), ei / 10.0);
        let kirchhoff = 0.5 * ei * (theta / 5.0).powi(2) * 5.0;
        assert!(
            (energy / kirchhoff - 1.0).abs() < 2e-3,
            "{energy} vs {kirchhoff}"
        );
    }
}
