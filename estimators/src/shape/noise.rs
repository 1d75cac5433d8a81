//! The points' noise: its level and covariance from third differences,
//! and the whiteness test of a fit's residuals.

use nalgebra::{Matrix3, Vector3};

/// Per-axis noise from third differences: for a smooth curve sampled
/// densely, p_{j+3} - 3 p_{j+2} + 3 p_{j+1} - p_j is noise of variance
/// 20 sigma^2 (the curve itself contributes about kappa^2 h^3, far below
/// stereo noise; second differences would mistake kappa h^2 for noise on
/// tight bends). Robust (median absolute deviation). Returns the root of the
/// mean of the three axes' variances, mm.
///
/// Valid for noise that is independent from point to point. Noise that is
/// correlated along the curve partly cancels in the differences and is
/// underestimated: pass the sensor's calibrated noise as
/// [`FitOptions::noise_mm`] instead.
pub fn noise_estimate_mm(points: &[Vector3<f64>]) -> f64 {
    (noise_covariance_mm2(points).trace() / 3.0).sqrt()
}

/// The points' noise covariance, mm^2 (world axes), from the same third
/// differences: each axis's variance, and each pair's covariance from the
/// variances of their sum and difference, (var(a + b) - var(a - b)) / 4,
/// all robust (median absolute deviation); eigenvalues below zero (a
/// robust estimate need not be positive) are set to zero. Stereo noise is
/// anisotropic (the thesis's calibration: 0.21 / 0.07 / 0.35 mm per axis,
/// Sec. 4.2.1): the estimators weigh the points by its inverse.
pub fn noise_covariance_mm2(points: &[Vector3<f64>]) -> Matrix3<f64> {
    if points.len() < 4 {
        return Matrix3::zeros();
    }
    let third: Vec<Vector3<f64>> = points
        .windows(4)
        .map(|w| w[3] - 3.0 * w[2] + 3.0 * w[1] - w[0])
        .collect();
    // Robust variance of one noise component u . p (third differences
    // have 20 times the points' variance).
    let variance_along = |u: &Vector3<f64>| {
        let mut d: Vec<f64> = third.iter().map(|t| t.dot(u)).collect();
        d.sort_by(f64::total_cmp);
        let median = d[d.len() / 2];
        let mut dev: Vec<f64> = d.iter().map(|x| (x - median).abs()).collect();
        dev.sort_by(f64::total_cmp);
        let sigma = 1.4826 * dev[dev.len() / 2];
        sigma * sigma / 20.0
    };
    let axis = |k: usize| Vector3::ith(k, 1.0);
    let mut covariance = Matrix3::zeros();
    for a in 0..3 {
        covariance[(a, a)] = variance_along(&axis(a));
        for b in 0..a {
            let c =
                (variance_along(&(axis(a) + axis(b))) - variance_along(&(axis(a) - axis(b)))) / 4.0;
            covariance[(a, b)] = c;
            covariance[(b, a)] = c;
        }
    }
    let eigen = covariance.symmetric_eigen();
    let clipped = eigen.eigenvalues.map(|l| l.max(0.0));
    eigen.eigenvectors * Matrix3::from_diagonal(&clipped) * eigen.eigenvectors.transpose()
}

/// Ljung-Box statistic of the residuals, summed over the three axes: under
/// independent noise it follows a chi-square with 3 K degrees of freedom; a
/// curve that misses the shape leaves residuals correlated along the curve
/// and a large statistic.
pub(super) fn ljung_box(residuals: &[Vector3<f64>], lags: usize) -> f64 {
    let m = residuals.len();
    let mut q = 0.0;
    for axis in 0..3 {
        let mean = residuals.iter().map(|r| r[axis]).sum::<f64>() / m as f64;
        let x: Vec<f64> = residuals.iter().map(|r| r[axis] - mean).collect();
        let c0: f64 = x.iter().map(|v| v * v).sum();
        if c0 <= 0.0 {
            continue;
        }
        for k in 1..=lags {
            let ck: f64 = x.windows(k + 1).map(|w| w[0] * w[k]).sum();
            let rho = ck / c0;
            q += rho * rho / (m - k) as f64;
        }
    }
    q * m as f64 * (m as f64 + 2.0)
}

/// Lags of the whiteness test for m residuals.
pub(super) fn whiteness_lags(m: usize) -> usize {
    (m / 10).clamp(1, 20)
}

/// Upper 5-sigma bound of a chi-square with `dof` degrees of freedom.
pub(super) fn chi2_upper(dof: f64) -> f64 {
    dof + 5.0 * (2.0 * dof).sqrt()
}
