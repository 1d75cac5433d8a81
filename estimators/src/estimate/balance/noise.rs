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
/// covariance of a load is then the one the points themselves would give),
/// times [`correlation_inflation`] (points whose noise is correlated along
/// the curve average less).
pub(super) fn row_variance_mm2(shape: &Shape, stations: usize) -> f64 {
    let noise = shape
        .report
        .noise_estimate_mm
        .max(shape.report.residual_rms_mm / 3f64.sqrt())
        .max(1e-5);
    let points = shape.report.points_used.max(1) as f64;
    noise * noise * stations as f64 / points * correlation_inflation(shape)
}

/// Below this per-axis noise, mm, the points are noise-free (a simulation's
/// own): their residual is the curve model's smooth error, not noise, and
/// [`correlation_inflation`] leaves it as it is.
const NOISE_FREE_MM: f64 = 1e-3;

/// The largest lag-1 correlation [`correlation_inflation`] takes (a factor
/// of 19): beyond it the points are a few independent ones, drawn out.
const MAX_LAG_CORRELATION: f64 = 0.9;

/// How much more a station's mean offset varies than independent points'
/// would, (1 + r) / (1 - r) for the residuals' lag-1 correlation r along
/// the curve (an AR(1) noise's factor for the mean of many samples; 1 for
/// white noise): noise correlated along the curve looks like shape, and a
/// misfit weighed as if it were white buys a contact with every wiggle.
/// 1 on noise-free points ([`NOISE_FREE_MM`]).
pub(super) fn correlation_inflation(shape: &Shape) -> f64 {
    if shape.report.noise_estimate_mm < NOISE_FREE_MM {
        return 1.0;
    }
    let residuals = shape.point_residuals();
    let (mut lagged, mut power) = (0.0, 0.0);
    for pair in residuals.windows(2) {
        lagged += pair[0].residual_mm.dot(&pair[1].residual_mm);
        power += pair[0].residual_mm.norm_squared();
    }
    if power <= 0.0 {
        return 1.0;
    }
    let r = (lagged / power).clamp(0.0, MAX_LAG_CORRELATION);
    (1.0 + r) / (1.0 - r)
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::shape::{fit, FitOptions};
    use crate::synthetic::{correlated_noise, loaded_catheter, STEREO_NOISE_MM};

    /// White noise leaves the misfit's weight as it was; the same RMS
    /// correlated over 5 mm along the curve weighs each station several
    /// times less (its mean averages fewer independent points).
    #[test]
    fn noise_correlated_along_the_curve_weighs_each_station_less() {
        let spec = [(150.0, 0.01, 0.0), (220.0, 0.01, 1.0)];
        let clean = loaded_catheter(250.0, 715.7, &spec, None, 400, 0).unwrap();
        let white = loaded_catheter(250.0, 715.7, &spec, Some(STEREO_NOISE_MM), 400, 1).unwrap();
        let correlated = correlated_noise(&clean.points_mm, 250.0 / 399.0, 5.0, 2);
        let inflation = |points: &[[f64; 3]]| {
            correlation_inflation(&fit(points, &FitOptions::default()).unwrap())
        };
        let (white, correlated) = (inflation(&white.points_mm), inflation(&correlated));
        assert!((1.0..1.3).contains(&white), "white: {white}");
        assert!(correlated > 2.5, "correlated: {correlated}");
    }
}
