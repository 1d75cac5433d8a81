//! Least squares by Householder QR (numerically sound; never forms the
//! normal equations of Eq. 51).

use nalgebra::DMatrix;

/// Minimises ||A x - B||_F for full-column-rank A (m >= n); None when A is
/// numerically rank deficient.
pub fn solve_qr(a: DMatrix<f64>, b: DMatrix<f64>) -> Option<DMatrix<f64>> {
    let n = a.ncols();
    let qr = a.qr();
    let r = qr.r();
    let scale = (0..n).map(|i| r[(i, i)].abs()).fold(0.0, f64::max);
    if (0..n).any(|i| r[(i, i)].abs() <= 1e-12 * scale) {
        return None;
    }
    let mut qtb = b;
    qr.q_tr_mul(&mut qtb);
    r.solve_upper_triangular(&qtb.rows(0, n).into_owned())
}
