//! Bezier curves (thesis Eq. 47-49) evaluated by de Casteljau, derivatives
//! from hodograph control points (Appendix A (7), with its P_{i+4} typo
//! corrected to P_{i+3}), and the least-squares fit of Eq. 50-51 solved by
//! QR instead of the explicit normal-equation inverse.

use super::curve::{CurveDerivatives, ParametricCurve};
use super::ShapeError;
use nalgebra::{DMatrix, Vector3};

/// Highest degree the published method uses.
pub const MAX_DEGREE: usize = 10;

/// A Bezier curve c(u) = sum_i b_{i,n}(u) p_i, u in [0, 1], positions in mm.
#[derive(Debug, Clone, PartialEq)]
pub struct Bezier {
    pub control_points_mm: Vec<Vector3<f64>>,
    /// Hodograph control points of c', c'', c''' (each one fewer).
    derivatives: [Vec<Vector3<f64>>; 3],
}

impl Bezier {
    pub fn new(control_points_mm: Vec<Vector3<f64>>) -> Bezier {
        assert!(
            !control_points_mm.is_empty(),
            "a Bezier curve needs a control point"
        );
        let d1 = hodograph(&control_points_mm);
        let d2 = hodograph(&d1);
        let d3 = hodograph(&d2);
        Bezier {
            control_points_mm,
            derivatives: [d1, d2, d3],
        }
    }

    pub fn degree(&self) -> usize {
        self.control_points_mm.len() - 1
    }
}

/// Control points of the derivative: n (p_{i+1} - p_i), degree n - 1; the
/// derivative of a constant is the zero curve.
fn hodograph(points: &[Vector3<f64>]) -> Vec<Vector3<f64>> {
    let n = points.len().saturating_sub(1);
    if n == 0 {
        return vec![Vector3::zeros()];
    }
    points
        .windows(2)
        .map(|w| (w[1] - w[0]) * n as f64)
        .collect()
}

/// de Casteljau evaluation at u.
fn de_casteljau(points: &[Vector3<f64>], u: f64) -> Vector3<f64> {
    let mut work: [Vector3<f64>; MAX_DEGREE + 1] = [Vector3::zeros(); MAX_DEGREE + 1];
    let n = points.len();
    if n > work.len() {
        let mut v = points.to_vec();
        for level in 1..n {
            for i in 0..n - level {
                v[i] = v[i] * (1.0 - u) + v[i + 1] * u;
            }
        }
        return v[0];
    }
    work[..n].copy_from_slice(points);
    for level in 1..n {
        for i in 0..n - level {
            work[i] = work[i] * (1.0 - u) + work[i + 1] * u;
        }
    }
    work[0]
}

impl ParametricCurve for Bezier {
    /// One scalar Bernstein triangle to degree n gives the bases of degrees
    /// n - 3 .. n on the way; each derivative is its hodograph's points
    /// weighted by the basis of its degree (a tenth of de Casteljau's work
    /// on four point sets).
    fn derivatives(&self, u: f64) -> CurveDerivatives {
        let n = self.degree();
        if n > MAX_DEGREE {
            return CurveDerivatives {
                position: de_casteljau(&self.control_points_mm, u),
                d1: de_casteljau(&self.derivatives[0], u),
                d2: de_casteljau(&self.derivatives[1], u),
                d3: de_casteljau(&self.derivatives[2], u),
            };
        }
        let mut basis = [0.0; MAX_DEGREE + 1];
        let mut out = [Vector3::zeros(); 4];
        basis[0] = 1.0;
        let weigh = |basis: &[f64], points: &[Vector3<f64>]| -> Vector3<f64> {
            points
                .iter()
                .zip(basis)
                .fold(Vector3::zeros(), |sum, (p, &b)| sum + p * b)
        };
        // Degree j's basis after step j; derivative k uses degree n - k (a
        // Bezier of degree n < k has a zero k-th derivative: one zero point).
        for j in 0..=n {
            if j > 0 {
                raise_degree(&mut basis[..=j], u);
            }
            let k = n - j;
            if k <= 3 {
                let points = if k == 0 {
                    &self.control_points_mm
                } else {
                    &self.derivatives[k - 1]
                };
                out[k] = weigh(&basis[..=j], points);
            }
        }
        CurveDerivatives {
            position: out[0],
            d1: out[1],
            d2: out[2],
            d3: out[3],
        }
    }
}

pub fn bernstein(n: usize, u: f64) -> Vec<f64> {
    let mut b = vec![0.0; n + 1];
    b[0] = 1.0;
    for j in 1..=n {
        raise_degree(&mut b[..=j], u);
    }
    b
}

/// One step of the Bernstein triangle: `basis[..j]` holds the degree
/// j - 1 basis at u, `basis` (length j + 1) becomes degree j's.
fn raise_degree(basis: &mut [f64], u: f64) {
    let j = basis.len() - 1;
    let v = 1.0 - u;
    let mut saved = 0.0;
    for i in 0..j {
        let temp = basis[i];
        basis[i] = saved + v * temp;
        saved = u * temp;
    }
    basis[j] = saved;
}

/// Least-squares Bezier of `degree` through `points` at parameters `params`
/// (Eq. 50), by Householder QR of the m x (n+1) Bernstein matrix.
pub fn fit(points: &[Vector3<f64>], params: &[f64], degree: usize) -> Result<Bezier, ShapeError> {
    let m = points.len();
    if m < degree + 1 {
        return Err(ShapeError::TooFewPoints {
            needed: degree + 1,
            got: m,
        });
    }
    let mut basis = DMatrix::zeros(m, degree + 1);
    for (row, &u) in params.iter().enumerate() {
        for (col, b) in bernstein(degree, u).into_iter().enumerate() {
            basis[(row, col)] = b;
        }
    }
    let rhs = DMatrix::from_fn(m, 3, |row, col| points[row][col]);
    let solution = super::lstsq::solve_qr(basis, rhs).ok_or(ShapeError::IllConditioned)?;
    Ok(Bezier::new(
        (0..=degree)
            .map(|i| Vector3::new(solution[(i, 0)], solution[(i, 1)], solution[(i, 2)]))
            .collect(),
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn derivatives_match_the_analytic_cubic() {
        // c(u) = (u, u^2, u^3) as a cubic Bezier: p = (0,0,0), (1/3,0,0), (2/3,1/3,0), (1,1,1).
        let curve = Bezier::new(vec![
            Vector3::new(0.0, 0.0, 0.0),
            Vector3::new(1.0 / 3.0, 0.0, 0.0),
            Vector3::new(2.0 / 3.0, 1.0 / 3.0, 0.0),
            Vector3::new(1.0, 1.0, 1.0),
        ]);
        for &u in &[0.0, 0.3, 0.7, 1.0] {
            let d = curve.derivatives(u);
            assert!((d.position - Vector3::new(u, u * u, u * u * u)).norm() < 1e-14);
            assert!((d.d1 - Vector3::new(1.0, 2.0 * u, 3.0 * u * u)).norm() < 1e-13);
            assert!((d.d2 - Vector3::new(0.0, 2.0, 6.0 * u)).norm() < 1e-13);
            assert!((d.d3 - Vector3::new(0.0, 0.0, 6.0)).norm() < 1e-12);
        }
    }

    #[test]
    fn derivatives_by_the_bernstein_triangle_match_de_casteljau() {
        for n in 0..=MAX_DEGREE {
            let points: Vec<Vector3<f64>> = (0..=n)
                .map(|i| {
                    let x = i as f64;
                    Vector3::new(30.0 * x, 40.0 * (0.7 * x).sin(), 25.0 * (0.3 * x).cos())
                })
                .collect();
            let curve = Bezier::new(points);
            for &u in &[0.0, 0.17, 0.5, 0.83, 1.0] {
                let d = curve.derivatives(u);
                let expected = [
                    de_casteljau(&curve.control_points_mm, u),
                    de_casteljau(&curve.derivatives[0], u),
                    de_casteljau(&curve.derivatives[1], u),
                    de_casteljau(&curve.derivatives[2], u),
                ];
                for (k, (got, want)) in [d.position, d.d1, d.d2, d.d3]
                    .iter()
                    .zip(&expected)
                    .enumerate()
                {
                    assert!(
                        (got - want).norm() <= 1e-10 * want.norm().max(1.0),
                        "degree {n}, u {u}, derivative {k}: {got} vs {want}"
                    );
                }
            }
        }
    }

    #[test]
    fn bernstein_basis_is_a_partition_of_unity() {
        for n in 0..=10 {
            for &u in &[0.0, 0.1, 0.5, 0.93, 1.0] {
                let b = bernstein(n, u);
                assert!((b.iter().sum::<f64>() - 1.0).abs() < 1e-14);
                let i = 2.min(n);
                let binom = (0..i).fold(1.0, |acc, k| acc * (n - k) as f64 / (k + 1) as f64);
                let direct = binom * (1.0 - u).powi((n - i) as i32) * u.powi(i as i32);
                assert!((b[i] - direct).abs() < 1e-14);
            }
        }
    }

    #[test]
    fn fit_recovers_a_polynomial_curve_exactly() {
        let truth = Bezier::new(vec![
            Vector3::new(0.0, 0.0, 0.0),
            Vector3::new(20.0, 5.0, 0.0),
            Vector3::new(35.0, -10.0, 4.0),
            Vector3::new(60.0, 8.0, 1.0),
            Vector3::new(80.0, 0.0, -3.0),
        ]);
        let params: Vec<f64> = (0..50).map(|k| k as f64 / 49.0).collect();
        let points: Vec<Vector3<f64>> = params
            .iter()
            .map(|&u| truth.derivatives(u).position)
            .collect();
        let fitted = fit(&points, &params, 4).unwrap();
        for (a, b) in fitted
            .control_points_mm
            .iter()
            .zip(&truth.control_points_mm)
        {
            assert!((a - b).norm() < 1e-9, "{a} vs {b}");
        }
        assert!(matches!(
            fit(&points[..3], &params[..3], 4),
            Err(ShapeError::TooFewPoints { .. })
        ));
    }
}
