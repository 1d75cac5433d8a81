//! Composite centerline: a B-spline of degree 5 (C4, so curvature
//! and its first derivatives are continuous) on uniform knots, fitted by
//! penalised least squares (P-spline, Eilers & Marx 1996) with a
//! fourth-difference penalty on the control points (about the integral of
//! |c''''|^2). The penalty's null space is the cubics, so curvature and its
//! rate of change are free at the ends; a third-difference penalty pulls the
//! curvature slope to zero at the ends and biases the tip region. The smoothing weight follows the discrepancy
//! principle against the noise estimated from the points (see
//! [`fit_penalized`]).
//!
//! Numerics: one Householder QR of the basis matrix B = Q R, then the
//! symmetric eigen-decomposition R^-T P R^-1 = U diag(e) U^T (Demmler-Reinsch),
//! after which the fit, its residual and the hat-matrix trace are O(k) for
//! every smoothing weight (no normal-equation inverse).

use super::curve::{CurveDerivatives, ParametricCurve};
use super::ShapeError;
use nalgebra::{DMatrix, Vector3};

/// Degree of the composite curve.
pub const DEGREE: usize = 5;
/// Order of the difference penalty.
const PENALTY_ORDER: usize = 4;

/// A B-spline curve over u in [0, 1], control points in mm.
#[derive(Debug, Clone, PartialEq)]
pub struct BSpline {
    degree: usize,
    /// Knot vector; the curve is defined on [knots[degree], knots[n + 1]] = [0, 1].
    knots: Vec<f64>,
    pub control_points_mm: Vec<Vector3<f64>>,
}

impl BSpline {
    /// Uniform knots extended beyond [0, 1] (spacing 1 / segments, `degree`
    /// knots on either side), so every basis function has the same shape and
    /// coefficient differences approximate derivatives everywhere, ends
    /// included (a clamped knot vector bunches the end coefficients and a
    /// difference penalty then distorts the curve near the ends).
    pub fn uniform_knots(degree: usize, segments: usize) -> Vec<f64> {
        let h = 1.0 / segments as f64;
        (0..segments + 2 * degree + 1)
            .map(|j| (j as f64 - degree as f64) * h)
            .collect()
    }

    pub fn new(degree: usize, knots: Vec<f64>, control_points_mm: Vec<Vector3<f64>>) -> BSpline {
        assert_eq!(
            knots.len(),
            control_points_mm.len() + degree + 1,
            "knots and control points disagree"
        );
        BSpline {
            degree,
            knots,
            control_points_mm,
        }
    }

    /// Number of polynomial pieces.
    pub fn segments(&self) -> usize {
        self.control_points_mm.len() - self.degree
    }

    fn span(&self, u: f64) -> usize {
        find_span(&self.knots, self.degree, self.control_points_mm.len(), u)
    }
}

/// The knot span index i with knots[i] <= u < knots[i+1] (last span at u = 1).
fn find_span(knots: &[f64], degree: usize, n_ctrl: usize, u: f64) -> usize {
    let n = n_ctrl - 1;
    if u >= knots[n + 1] {
        return n;
    }
    if u <= knots[degree] {
        return degree;
    }
    let (mut lo, mut hi) = (degree, n + 1);
    while hi - lo > 1 {
        let mid = (lo + hi) / 2;
        if u < knots[mid] {
            hi = mid;
        } else {
            lo = mid;
        }
    }
    lo
}

/// Highest degree the fixed-size evaluation arrays hold.
const MAX_DEGREE: usize = DEGREE;
/// Highest derivative evaluated.
const MAX_DERIVATIVE: usize = 3;

/// Nonzero basis functions and their derivatives up to `nder` (<= 3) at u
/// (Piegl & Tiller, The NURBS Book, A2.3), allocation-free:
/// out[k][j] = d^k N_{span-p+j} / du^k.
fn basis_derivatives(
    knots: &[f64],
    degree: usize,
    span: usize,
    u: f64,
    nder: usize,
) -> [[f64; MAX_DEGREE + 1]; MAX_DERIVATIVE + 1] {
    let p = degree;
    debug_assert!(p <= MAX_DEGREE && nder <= MAX_DERIVATIVE);
    let mut ndu = [[0.0; MAX_DEGREE + 1]; MAX_DEGREE + 1];
    let mut left = [0.0; MAX_DEGREE + 1];
    let mut right = [0.0; MAX_DEGREE + 1];
    ndu[0][0] = 1.0;
    for j in 1..=p {
        left[j] = u - knots[span + 1 - j];
        right[j] = knots[span + j] - u;
        let mut saved = 0.0;
        for r in 0..j {
            ndu[j][r] = right[r + 1] + left[j - r];
            let temp = ndu[r][j - 1] / ndu[j][r];
            ndu[r][j] = saved + right[r + 1] * temp;
            saved = left[j - r] * temp;
        }
        ndu[j][j] = saved;
    }
    let mut ders = [[0.0; MAX_DEGREE + 1]; MAX_DERIVATIVE + 1];
    for j in 0..=p {
        ders[0][j] = ndu[j][p];
    }
    let mut a = [[0.0; MAX_DEGREE + 1]; 2];
    for r in 0..=p {
        let (mut s1, mut s2) = (0usize, 1usize);
        a[0][0] = 1.0;
        for k in 1..=nder.min(p) {
            let mut d = 0.0;
            let rk = r as isize - k as isize;
            let pk = p - k;
            if r >= k {
                a[s2][0] = a[s1][0] / ndu[pk + 1][rk as usize];
                d = a[s2][0] * ndu[rk as usize][pk];
            }
            let j1 = if rk >= -1 { 1 } else { (-rk) as usize };
            let j2 = if r as isize - 1 <= pk as isize {
                k - 1
            } else {
                p - r
            };
            for j in j1..=j2 {
                let idx = (rk + j as isize) as usize;
                a[s2][j] = (a[s1][j] - a[s1][j - 1]) / ndu[pk + 1][idx];
                d += a[s2][j] * ndu[idx][pk];
            }
            if r <= pk {
                a[s2][k] = -a[s1][k - 1] / ndu[pk + 1][r];
                d += a[s2][k] * ndu[r][pk];
            }
            ders[k][r] = d;
            std::mem::swap(&mut s1, &mut s2);
        }
    }
    let mut factor = p as f64;
    for k in 1..=nder.min(p) {
        for j in 0..=p {
            ders[k][j] *= factor;
        }
        factor *= (p - k) as f64;
    }
    ders
}

impl ParametricCurve for BSpline {
    fn derivatives(&self, u: f64) -> CurveDerivatives {
        let u = u.clamp(0.0, 1.0);
        let span = self.span(u);
        let ders = basis_derivatives(&self.knots, self.degree, span, u, 3);
        let mut out = [Vector3::zeros(); 4];
        for (k, row) in ders.iter().enumerate() {
            for (j, &b) in row.iter().take(self.degree + 1).enumerate() {
                out[k] += self.control_points_mm[span - self.degree + j] * b;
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

/// Result of a penalised fit.
#[derive(Debug, Clone)]
pub struct PenalizedFit {
    pub curve: BSpline,
    /// Smoothing weight applied (dimensionless, u in [0, 1]).
    pub lambda: f64,
    /// Effective number of parameters per coordinate (trace of the hat matrix).
    pub effective_dof: f64,
    /// Residual sum of squares over all coordinates, mm^2.
    pub rss_mm2: f64,
}

/// Penalised least-squares B-spline through `points` at `params` with
/// `segments` pieces. The smoothing weight follows Morozov's discrepancy
/// principle: the largest lambda whose residual does not exceed the noise,
/// RSS(lambda) <= (3 m - 3 tr H(lambda)) sigma^2, for the per-axis noise
/// `noise_mm` (bisection on log lambda; RSS and the hat trace are O(k) per
/// lambda). It smooths more than GCV, which optimises position, not
/// curvature.
pub fn fit_penalized(
    points: &[Vector3<f64>],
    params: &[f64],
    segments: usize,
    noise_mm: f64,
) -> Result<PenalizedFit, ShapeError> {
    let degree = DEGREE;
    let knots = BSpline::uniform_knots(degree, segments);
    let k = segments + degree;
    let m = points.len();
    if m < k.min(degree + 2) {
        return Err(ShapeError::TooFewPoints {
            needed: degree + 2,
            got: m,
        });
    }
    // Basis matrix, m x k (banded, stored dense: k is at most a few hundred).
    let mut basis = DMatrix::zeros(m, k);
    for (row, &u) in params.iter().enumerate() {
        let span = find_span(&knots, degree, k, u);
        let values = basis_derivatives(&knots, degree, span, u, 0);
        for (j, &b) in values[0].iter().take(degree + 1).enumerate() {
            basis[(row, span - degree + j)] = b;
        }
    }
    let y = DMatrix::from_fn(m, 3, |row, col| points[row][col]);
    let y_norm2 = y.norm_squared();

    // Difference penalty P = D^T D (order 4), scaled so that it approximates
    // the integral of |c''''(u)|^2 (a q-th difference of coefficients is
    // about h^q c^(q)).
    let q = PENALTY_ORDER;
    let mut d = DMatrix::zeros(k - q, k);
    let binomial = [1.0, -4.0, 6.0, -4.0, 1.0];
    let h = 1.0 / segments as f64;
    let scale = h.powi(-(q as i32)) * h.sqrt();
    for row in 0..k - q {
        for (j, b) in binomial.iter().enumerate() {
            d[(row, row + j)] = b * scale;
        }
    }
    let penalty = d.transpose() * &d;

    let qr = basis.qr();
    let r = qr.r();
    let r_scale = (0..k).map(|i| r[(i, i)].abs()).fold(0.0, f64::max);
    // A knot span without data leaves R singular: refuse, and let the caller
    // choose fewer segments.
    if (0..k).any(|i| r[(i, i)].abs() <= 1e-10 * r_scale) {
        return Err(ShapeError::IllConditioned);
    }
    let mut qty = y.clone();
    qr.q_tr_mul(&mut qty);
    let qty = qty.rows(0, k).into_owned();
    let r_inv = r
        .solve_upper_triangular(&DMatrix::identity(k, k))
        .ok_or(ShapeError::IllConditioned)?;
    let s = r_inv.transpose() * &penalty * &r_inv;
    let s = (&s + s.transpose()) * 0.5;
    let eigen = nalgebra::SymmetricEigen::new(s);
    let e = eigen.eigenvalues.map(|x| x.max(0.0));
    let z = eigen.eigenvectors.transpose() * &qty; // k x 3
    let base_rss = (y_norm2 - qty.norm_squared()).max(0.0);

    let evaluate = |lambda: f64| -> (f64, f64, f64) {
        let mut rss = base_rss;
        let mut trace = 0.0;
        for i in 0..k {
            let shrink = 1.0 / (1.0 + lambda * e[i]);
            trace += shrink;
            let residual_factor = lambda * e[i] * shrink;
            for c in 0..3 {
                rss += (residual_factor * z[(i, c)]).powi(2);
            }
        }
        let n_obs = 3.0 * m as f64;
        let denom = (n_obs - 3.0 * trace).max(1e-12);
        // (GCV score, kept for diagnostics and tests.)
        (n_obs * rss / (denom * denom), rss, trace)
    };
    let excess = |lambda: f64| {
        let (_, rss, trace) = evaluate(lambda);
        rss - (3.0 * m as f64 - 3.0 * trace) * noise_mm * noise_mm
    };
    let (mut lo, mut hi) = (1e-16f64, 1e8f64);
    let lambda = if excess(lo) >= 0.0 {
        // Not even the unpenalised spline comes down to the noise: the
        // noise estimate (third differences: the white part) is below what
        // these segments can fit (the points' slow errors: the rig's image
        // points have a lag-one correlation of 0.36). No smoothing would
        // be the discrepancy rule's answer, and the ends, held by a few
        // points, hook (on the rig's long insertions 0.2-0.4 rad at the
        // port, curvature 0.3 / mm): generalised cross-validation chooses
        // instead, which needs no noise level.
        gcv_minimum(|lambda| evaluate(lambda).0, lo, hi)
    } else if excess(hi) <= 0.0 {
        hi
    } else {
        for _ in 0..60 {
            let mid = (lo * hi).sqrt();
            if excess(mid) > 0.0 {
                hi = mid;
            } else {
                lo = mid;
            }
        }
        lo
    };
    let (_, rss, trace) = evaluate(lambda);
    let shrunk = DMatrix::from_fn(k, 3, |i, c| z[(i, c)] / (1.0 + lambda * e[i]));
    let coefficients = &r_inv * (&eigen.eigenvectors * shrunk);
    let control_points_mm = (0..k)
        .map(|i| {
            Vector3::new(
                coefficients[(i, 0)],
                coefficients[(i, 1)],
                coefficients[(i, 2)],
            )
        })
        .collect();
    Ok(PenalizedFit {
        curve: BSpline::new(degree, knots, control_points_mm),
        lambda,
        effective_dof: trace,
        rss_mm2: rss,
    })
}

/// The smoothing weight in [lo, hi] of least GCV score: a log-spaced grid
/// (GCV can have several minima), then golden-section on log lambda about
/// the grid's best.
fn gcv_minimum(score: impl Fn(f64) -> f64, lo: f64, hi: f64) -> f64 {
    let (log_lo, log_hi) = (lo.ln(), hi.ln());
    let steps = 48;
    let step = (log_hi - log_lo) / steps as f64;
    let best = (0..=steps)
        .map(|i| log_lo + i as f64 * step)
        .min_by(|a, b| score(a.exp()).total_cmp(&score(b.exp())))
        .expect("a grid");
    let (mut a, mut b) = ((best - step).max(log_lo), (best + step).min(log_hi));
    for _ in 0..30 {
        let (x1, x2) = (b - 0.618 * (b - a), a + 0.618 * (b - a));
        if score(x1.exp()) < score(x2.exp()) {
            b = x2;
        } else {
            a = x1;
        }
    }
    (0.5 * (a + b)).exp()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn basis_derivatives_match_finite_differences() {
        let knots = BSpline::uniform_knots(5, 7);
        let ctrl: Vec<Vector3<f64>> = (0..12)
            .map(|i| Vector3::new(i as f64, (i as f64 * 0.7).sin(), (i as f64 * 0.3).cos()))
            .collect();
        let curve = BSpline::new(5, knots, ctrl);
        for &u in &[0.05, 0.33, 0.5, 0.77, 0.95] {
            let d = curve.derivatives(u);
            let h = 1e-5;
            let plus = curve.derivatives(u + h);
            let minus = curve.derivatives(u - h);
            assert!(
                ((plus.position - minus.position) / (2.0 * h) - d.d1).norm()
                    < 1e-6 * d.d1.norm().max(1.0)
            );
            assert!(((plus.d1 - minus.d1) / (2.0 * h) - d.d2).norm() < 1e-5 * d.d2.norm().max(1.0));
            assert!(((plus.d2 - minus.d2) / (2.0 * h) - d.d3).norm() < 1e-4 * d.d3.norm().max(1.0));
        }
    }

    #[test]
    fn extended_uniform_basis_is_a_partition_of_unity_on_the_unit_interval() {
        let segments = 7;
        let knots = BSpline::uniform_knots(5, segments);
        assert_eq!(knots.len(), segments + 5 + 5 + 1);
        for &u in &[0.0, 1e-9, 0.2, 0.5, 0.999, 1.0] {
            let span = find_span(&knots, 5, segments + 5, u);
            let values = basis_derivatives(&knots, 5, span, u, 1);
            assert!(
                (values[0].iter().sum::<f64>() - 1.0).abs() < 1e-12,
                "u = {u}"
            );
            assert!(values[1].iter().sum::<f64>().abs() < 1e-9, "u = {u}");
        }
    }

    /// Told a noise level a fifth of the points' (the third-difference
    /// estimate on points whose errors are partly slow), the discrepancy
    /// rule cannot be met even unpenalised; cross-validation then chooses
    /// the smoothing, and the ends do not hook. 125 points along 200 mm in
    /// 25 segments, as on the rig's long insertions.
    #[test]
    fn an_unreachable_noise_level_leaves_the_smoothing_to_cross_validation() {
        use rand::SeedableRng;
        use rand_distr::{Distribution, Normal};
        let mut rng = rand::rngs::StdRng::seed_from_u64(4);
        let noise = Normal::new(0.0, 0.1).unwrap();
        let m = 125;
        let params: Vec<f64> = (0..m).map(|i| i as f64 / (m - 1) as f64).collect();
        let points: Vec<Vector3<f64>> = params
            .iter()
            .map(|&u| {
                Vector3::new(
                    200.0 * u + noise.sample(&mut rng),
                    noise.sample(&mut rng),
                    noise.sample(&mut rng),
                )
            })
            .collect();
        let fitted = fit_penalized(&points, &params, 25, 0.02).unwrap();
        for u in [0.0, 1.0] {
            let tangent = fitted.curve.derivatives(u).d1.normalize();
            let tilt = tangent.cross(&Vector3::x()).norm();
            // Unsmoothed, the ends' tangents swing by the last points' noise
            // over a 1.6 mm spacing (about 0.1 rad).
            assert!(tilt < 0.03, "u = {u}: the end tilts {tilt} rad");
        }
        assert!(fitted.lambda > 1e-12, "lambda {}", fitted.lambda);
    }

    #[test]
    fn penalized_fit_reproduces_a_quintic_with_tiny_lambda() {
        let f = |u: f64| Vector3::new(80.0 * u, 10.0 * u * u * u - 5.0 * u, 3.0 * u.powi(5));
        let params: Vec<f64> = (0..120).map(|i| i as f64 / 119.0).collect();
        let points: Vec<Vector3<f64>> = params.iter().map(|&u| f(u)).collect();
        let fit = fit_penalized(&points, &params, 6, 1e-9).unwrap();
        for &u in &[0.1, 0.5, 0.9] {
            assert!((fit.curve.derivatives(u).position - f(u)).norm() < 1e-6);
        }
        assert!(fit.rss_mm2 < 1e-8, "{}", fit.rss_mm2);
    }
}
