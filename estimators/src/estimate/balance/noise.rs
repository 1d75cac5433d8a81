//! The points' noise as the balance's misfit sees it.

use super::*;

/// Independent observations in the position misfit: three coordinates per
/// effective parameter of the shape fit, less the five free rigid motions.
pub(super) fn position_samples(shape: &Shape) -> f64 {
    1.5 * effective_samples(shape) - 5.0
}

/// The variance to give each row of the position misfit, mm^2: the points'
/// per-axis noise (the fit's estimate, or its residual when that is larger:
/// a noise-free frame is limited by how well the curve model follows the
/// rod), times stations / points, since the misfit samples at `stations`
/// arc lengths a curve fitted to `points` points (the least-squares
/// covariance of a load is then the one the points themselves would give).
pub(super) fn row_variance_mm2(shape: &Shape, stations: usize) -> f64 {
    let noise = shape
        .report
        .noise_estimate_mm
        .max(shape.report.residual_rms_mm / 3f64.sqrt())
        .max(1e-5);
    let points = shape.report.points_used.max(1) as f64;
    noise * noise * stations as f64 / points
}

/// The covariance the position misfit's stations are weighed by, mm^2: the
/// points' noise, plus, when the fit's residual exceeds it (a noise-free
/// frame, limited by how well the curve model follows the rod), the excess
/// isotropic (what [`row_variance_mm2`] assumes).
pub(super) fn noise_covariance_mm2(shape: &Shape) -> Matrix3<f64> {
    let noise = &shape.report.noise_covariance_mm2;
    let excess = (shape.report.residual_rms_mm.powi(2) / 3.0 - noise.trace() / 3.0).max(0.0);
    noise + Matrix3::from_diagonal_element(excess)
}
