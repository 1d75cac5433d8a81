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
//! Numerics: the basis is banded (a point touches six consecutive basis
//! functions), so the normal equations B^T B and the penalty are banded
//! too; each smoothing weight tried costs one banded Cholesky, its solve and
//! the band of the inverse (the hat-matrix trace), O(k) for k coefficients,
//! instead of a dense QR and eigen-decomposition of order k^3.

use super::curve::{CurveDerivatives, ParametricCurve};
use super::ShapeError;
use crate::banded::BandedSymmetric;
use nalgebra::Vector3;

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
    /// The curve on each knot span as a polynomial in the span's local
    /// t in [0, 1]: coefficients of t^0 .. t^degree (Taylor at the span's
    /// start), so an evaluation is one Horner pass per derivative.
    pieces: Vec<[Vector3<f64>; MAX_DEGREE + 1]>,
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
        assert!(degree <= MAX_DEGREE, "degree {degree} above {MAX_DEGREE}");
        let n_ctrl = control_points_mm.len();
        let pieces = (degree..n_ctrl)
            .map(|span| {
                let (start, width) = (knots[span], knots[span + 1] - knots[span]);
                let mut piece = [Vector3::zeros(); MAX_DEGREE + 1];
                if width <= 0.0 {
                    return piece;
                }
                let ders = basis_derivatives(&knots, degree, span, start, degree);
                let mut factor = 1.0; // width^k / k!
                for (k, (coefficient, row)) in
                    piece.iter_mut().zip(&ders).take(degree + 1).enumerate()
                {
                    if k > 0 {
                        factor *= width / k as f64;
                    }
                    *coefficient = row
                        .iter()
                        .take(degree + 1)
                        .zip(&control_points_mm[span - degree..=span])
                        .fold(Vector3::zeros(), |sum, (&b, p)| sum + p * b)
                        * factor;
                }
                piece
            })
            .collect();
        BSpline {
            degree,
            knots,
            control_points_mm,
            pieces,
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
/// Highest derivative evaluated (all of a quintic's, for its pieces).
const MAX_DERIVATIVE: usize = MAX_DEGREE;

/// Nonzero basis functions and their derivatives up to `nder` (<= 5) at u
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
        let (start, width) = (self.knots[span], self.knots[span + 1] - self.knots[span]);
        let piece = &self.pieces[span - self.degree];
        let t = if width > 0.0 {
            (u - start) / width
        } else {
            0.0
        };
        // Horner on the piece and its t-derivatives, then d/du = d/dt / width.
        let p = self.degree;
        let mut out = [Vector3::zeros(); 4];
        let mut scale = 1.0;
        for (k, value) in out.iter_mut().enumerate() {
            if k > p {
                break;
            }
            let falling = |i: usize| (i + 1 - k..=i).map(|x| x as f64).product::<f64>();
            let mut sum = piece[p] * falling(p);
            for i in (k..p).rev() {
                sum = sum * t + piece[i] * falling(i);
            }
            *value = sum * scale;
            if width > 0.0 {
                scale /= width;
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
/// curvature. `near`: the weight of a fit of the same points (at earlier
/// parameters), where the search for this one starts.
pub fn fit_penalized(
    points: &[Vector3<f64>],
    params: &[f64],
    segments: usize,
    noise_mm: f64,
    near: Option<f64>,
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
    // Normal equations, banded (each point touches degree + 1 consecutive
    // basis functions): G = B^T B, g = B^T (y - mean), |y - mean|^2. The
    // mean is taken out so the residual's cancellation is of the catheter's
    // extent, not its distance from the origin (constants are in the
    // penalty's null space and the basis sums to one: the fit is the same).
    let mean = points.iter().sum::<Vector3<f64>>() / m as f64;
    let mut gram = BandedSymmetric::zeros(k, degree);
    let mut moments = [vec![0.0; k], vec![0.0; k], vec![0.0; k]];
    let mut y_norm2 = 0.0;
    for (p, &u) in points.iter().zip(params) {
        let span = find_span(&knots, degree, k, u);
        let values = basis_derivatives(&knots, degree, span, u, 0)[0];
        let first = span - degree;
        let y = p - mean;
        y_norm2 += y.norm_squared();
        for a in 0..=degree {
            for b in 0..=a {
                gram.add(first + a, first + b, values[a] * values[b]);
            }
            for (c, moment) in moments.iter_mut().enumerate() {
                moment[first + a] += values[a] * y[c];
            }
        }
    }
    // A knot span without data leaves G singular: refuse, and let the
    // caller choose fewer segments. (G's Cholesky diagonal is |diag R| of
    // the basis matrix's QR.)
    let gram_factor = gram.cholesky().ok_or(ShapeError::IllConditioned)?;
    let pivot_scale = (0..k).map(|i| gram_factor.get(i, i)).fold(0.0, f64::max);
    if (0..k).any(|i| gram_factor.get(i, i) <= 1e-10 * pivot_scale) {
        return Err(ShapeError::IllConditioned);
    }

    // Difference penalty P = D^T D (order 4), scaled so that it approximates
    // the integral of |c''''(u)|^2 (a q-th difference of coefficients is
    // about h^q c^(q)).
    let q = PENALTY_ORDER;
    let binomial = [1.0, -4.0, 6.0, -4.0, 1.0];
    let h = 1.0 / segments as f64;
    let scale = h.powi(-(q as i32)) * h.sqrt();
    let mut penalty = BandedSymmetric::zeros(k, degree);
    for row in 0..k.saturating_sub(q) {
        for a in 0..=q {
            for b in 0..=a {
                penalty.add(row + a, row + b, binomial[a] * binomial[b] * scale * scale);
            }
        }
    }

    // One smoothing weight: coefficients c = A^-1 g (A = G + lambda P), RSS
    // |y|^2 - 2 c.g + c^T G c, hat trace tr(A^-1 G) from A^-1's band.
    struct Trial {
        coefficients: [Vec<f64>; 3],
        rss: f64,
        trace: f64,
    }
    let solve = |lambda: f64| -> Option<Trial> {
        let factor = gram.plus_scaled(lambda, &penalty).cholesky()?;
        let coefficients = moments.clone().map(|g| factor.cholesky_solve(&g));
        let mut rss = y_norm2;
        for (c, g) in coefficients.iter().zip(&moments) {
            let fitted = gram.multiply(c);
            rss += c
                .iter()
                .zip(g.iter().zip(&fitted))
                .map(|(ci, (gi, fi))| ci * (fi - 2.0 * gi))
                .sum::<f64>();
        }
        let trace = factor.cholesky_inverse_band().trace_of_product(&gram);
        Some(Trial {
            coefficients,
            rss: rss.max(0.0),
            trace,
        })
    };
    let n_obs = 3.0 * m as f64;
    let evaluate = |lambda: f64| -> (f64, f64, f64) {
        match solve(lambda) {
            Some(t) => {
                let denom = (n_obs - 3.0 * t.trace).max(1e-12);
                // (GCV score, kept for diagnostics and tests.)
                (n_obs * t.rss / (denom * denom), t.rss, t.trace)
            }
            None => (f64::INFINITY, f64::INFINITY, 0.0),
        }
    };
    let excess = |lambda: f64| {
        let (_, rss, trace) = evaluate(lambda);
        rss - (n_obs - 3.0 * trace) * noise_mm * noise_mm
    };
    let (lo, hi) = (1e-16f64, 1e8f64);
    let lambda = if excess(lo) >= 0.0 {
        // Not even the unpenalised spline comes down to the noise: the
        // noise estimate (third differences: the white part) is below what
        // these segments can fit (the points' slow errors: the rig's image
        // points have a lag-one correlation of 0.36). No smoothing would
        // be the discrepancy rule's answer, and the ends, held by a few
        // points, hook (on the rig's long insertions 0.2-0.4 rad at the
        // port, curvature 0.3 / mm): generalised cross-validation chooses
        // instead, which needs no noise level.
        gcv_minimum(|lambda| evaluate(lambda).0, lo, hi, near)
    } else if excess(hi) <= 0.0 {
        hi
    } else {
        discrepancy_root(excess, lo, hi, near, 1e-9 * n_obs * noise_mm * noise_mm)
    };
    let Trial {
        coefficients,
        rss,
        trace,
    } = solve(lambda).ok_or(ShapeError::IllConditioned)?;
    let control_points_mm = (0..k)
        .map(|i| mean + Vector3::new(coefficients[0][i], coefficients[1][i], coefficients[2][i]))
        .collect();
    Ok(PenalizedFit {
        curve: BSpline::new(degree, knots, control_points_mm),
        lambda,
        effective_dof: trace,
        rss_mm2: rss,
    })
}

/// The largest lambda in [lo, hi] with `excess(lambda)` <= 0 (to a relative
/// 1e-6, or within `tolerance` of 0), for an excess that rises with lambda
/// and is <= 0 at lo, > 0 at hi: bisection on log lambda down to a bracket
/// of 4 (flat ends), then false position with the Illinois weighting
/// (superlinear: a dozen evaluations instead of bisection's 26); from the
/// bracket of width 4 about `near` when that holds the root.
fn discrepancy_root(
    excess: impl Fn(f64) -> f64,
    lo: f64,
    hi: f64,
    near: Option<f64>,
    tolerance: f64,
) -> f64 {
    let (mut a, mut b) = (lo.ln(), hi.ln());
    let bracket = near
        .filter(|n| n.is_finite() && *n > 0.0)
        .map(|n| ((n.ln() - 2.0).max(a), (n.ln() + 2.0).min(b)))
        .filter(|(x, y)| x < y)
        .map(|(x, y)| (x, y, excess(x.exp()), excess(y.exp())))
        .filter(|&(_, _, fx, fy)| fx <= 0.0 && fy > 0.0);
    let (mut fa, mut fb);
    if let Some((x, y, fx, fy)) = bracket {
        (a, b, fa, fb) = (x, y, fx, fy);
    } else {
        (fa, fb) = (excess(lo), excess(hi));
    }
    while b - a > 4.0 {
        let mid = 0.5 * (a + b);
        let f = excess(mid.exp());
        if f > 0.0 {
            (b, fb) = (mid, f);
        } else {
            (a, fa) = (mid, f);
        }
    }
    let mut kept = 0i8; // which end the last steps kept: -1 a, +1 b
    for _ in 0..100 {
        if b - a <= 1e-6 {
            break;
        }
        let secant = (a * fb - b * fa) / (fb - fa);
        let c = if secant > a && secant < b {
            secant
        } else {
            0.5 * (a + b)
        };
        let fc = excess(c.exp());
        if fc.abs() <= tolerance {
            return c.exp();
        }
        if fc > 0.0 {
            (b, fb) = (c, fc);
            if kept == -1 {
                fa *= 0.5;
            }
            kept = -1;
        } else {
            (a, fa) = (c, fc);
            if kept == 1 {
                fb *= 0.5;
            }
            kept = 1;
        }
    }
    a.exp()
}

/// Where [`gcv_minimum`] stops, in ln lambda: lambda to 1e-6 relative
/// (what 30 golden-section steps from a decade reached).
const GCV_TOLERANCE: f64 = 1e-6;

/// The smoothing weight in [lo, hi] of least GCV score: a log-spaced grid
/// (GCV can have several minima), each point scored once, then
/// golden-section on log lambda about the grid's best, one new score per
/// step (each costs a banded factorisation and its inverse band). With
/// `near` (a fit of the same points), the grid's points about it only,
/// widened while its best is at an edge: the minimum nearest it.
fn gcv_minimum(score: impl Fn(f64) -> f64, lo: f64, hi: f64, near: Option<f64>) -> f64 {
    let (log_lo, log_hi) = (lo.ln(), hi.ln());
    let steps = 48;
    let step = (log_hi - log_lo) / steps as f64;
    let at = |i: usize| {
        let x = log_lo + i as f64 * step;
        (x, score(x.exp()))
    };
    let least = |scored: &[(f64, f64)]| {
        scored
            .iter()
            .copied()
            .enumerate()
            .min_by(|a, b| a.1 .1.total_cmp(&b.1 .1))
            .expect("a grid")
    };
    let best = match near.filter(|n| n.is_finite() && *n > 0.0) {
        None => least(&(0..=steps).map(at).collect::<Vec<_>>()).1,
        Some(n) => {
            let centre = ((n.ln() - log_lo) / step).round().clamp(0.0, steps as f64) as usize;
            let (mut first, mut last) = (centre.saturating_sub(2), (centre + 2).min(steps));
            let mut scored: Vec<(f64, f64)> = (first..=last).map(at).collect();
            loop {
                let (k, best) = least(&scored);
                if k == 0 && first > 0 {
                    first -= 1;
                    scored.insert(0, at(first));
                } else if k == scored.len() - 1 && last < steps {
                    last += 1;
                    scored.push(at(last));
                } else {
                    break best;
                }
            }
        }
    };
    let (a, b) = ((best.0 - step).max(log_lo), (best.0 + step).min(log_hi));
    brent_minimum(|x| score(x.exp()), (a, b), best, GCV_TOLERANCE).exp()
}

/// The minimum of `f` in the bracket `(a, b)` about `start` (x, f(x)) to
/// `tolerance`, by Brent's method: parabolic steps through the three best
/// points where they fall inside the bracket and shrink it, golden-section
/// steps where not (a smooth minimum in a dozen evaluations, where golden
/// section alone takes thirty).
fn brent_minimum(
    f: impl Fn(f64) -> f64,
    (mut a, mut b): (f64, f64),
    start: (f64, f64),
    tolerance: f64,
) -> f64 {
    const GOLDEN: f64 = 0.381_966_011_250_105;
    let (mut x, mut fx) = start;
    let (mut w, mut fw, mut v, mut fv) = (x, fx, x, fx);
    // The step before last and the last (parabolic steps must shrink).
    let (mut e, mut d) = (0.0f64, 0.0f64);
    for _ in 0..100 {
        let middle = 0.5 * (a + b);
        if (x - middle).abs() <= 2.0 * tolerance - 0.5 * (b - a) {
            break;
        }
        let mut parabolic = None;
        if e.abs() > tolerance {
            let r = (x - w) * (fx - fv);
            let q = (x - v) * (fx - fw);
            let p = (x - v) * q - (x - w) * r;
            let (p, q) = if q - r > 0.0 {
                (-p, 2.0 * (q - r))
            } else {
                (p, -2.0 * (q - r))
            };
            if p.abs() < (0.5 * q * e).abs() && p > q * (a - x) && p < q * (b - x) {
                let step = p / q;
                let u = x + step;
                parabolic = Some(if u - a < 2.0 * tolerance || b - u < 2.0 * tolerance {
                    tolerance.copysign(middle - x)
                } else {
                    step
                });
            }
        }
        match parabolic {
            Some(step) => (e, d) = (d, step),
            None => {
                e = if x >= middle { a - x } else { b - x };
                d = GOLDEN * e;
            }
        }
        let u = if d.abs() >= tolerance {
            x + d
        } else {
            x + tolerance.copysign(d)
        };
        let fu = f(u);
        if fu <= fx {
            if u >= x {
                a = x;
            } else {
                b = x;
            }
            (v, fv, w, fw, x, fx) = (w, fw, x, fx, u, fu);
        } else {
            if u < x {
                a = u;
            } else {
                b = u;
            }
            if fu <= fw || w == x {
                (v, fv, w, fw) = (w, fw, u, fu);
            } else if fu <= fv || v == x || v == w {
                (v, fv) = (u, fu);
            }
        }
    }
    x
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

    /// The curve evaluated from its per-span polynomials agrees with the
    /// basis functions' sum (Piegl & Tiller) and its derivatives.
    #[test]
    fn pieces_match_the_basis_functions() {
        for segments in [1, 3, 7] {
            let knots = BSpline::uniform_knots(5, segments);
            let ctrl: Vec<Vector3<f64>> = (0..segments + 5)
                .map(|i| {
                    Vector3::new(
                        40.0 * i as f64,
                        (i as f64 * 0.7).sin(),
                        (i as f64 * 0.3).cos(),
                    )
                })
                .collect();
            let curve = BSpline::new(5, knots.clone(), ctrl.clone());
            for i in 0..=40 {
                let u = i as f64 / 40.0;
                let span = find_span(&knots, 5, ctrl.len(), u);
                let ders = basis_derivatives(&knots, 5, span, u, 3);
                let d = curve.derivatives(u);
                for (k, got) in [d.position, d.d1, d.d2, d.d3].iter().enumerate() {
                    let want = (0..=5).fold(Vector3::zeros(), |sum: Vector3<f64>, j| {
                        sum + ctrl[span - 5 + j] * ders[k][j]
                    });
                    assert!(
                        (got - want).norm() <= 1e-9 * want.norm().max(1.0),
                        "segments {segments}, u {u}, derivative {k}: {got} vs {want}"
                    );
                }
            }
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
    /// `m` points of `curve` at evenly spaced parameters, each coordinate
    /// with 0.1 mm of Gaussian noise drawn from `seed`.
    fn noisy_points(
        seed: u64,
        m: usize,
        curve: impl Fn(f64) -> Vector3<f64>,
    ) -> (Vec<f64>, Vec<Vector3<f64>>) {
        use rand::SeedableRng;
        use rand_distr::{Distribution, Normal};
        let mut rng = rand::rngs::StdRng::seed_from_u64(seed);
        let noise = Normal::new(0.0, 0.1).unwrap();
        let params: Vec<f64> = (0..m).map(|i| i as f64 / (m - 1) as f64).collect();
        let points = params
            .iter()
            .map(|&u| {
                curve(u)
                    + Vector3::new(
                        noise.sample(&mut rng),
                        noise.sample(&mut rng),
                        noise.sample(&mut rng),
                    )
            })
            .collect();
        (params, points)
    }

    #[test]
    fn an_unreachable_noise_level_leaves_the_smoothing_to_cross_validation() {
        let (params, points) = noisy_points(4, 125, |u| Vector3::new(200.0 * u, 0.0, 0.0));
        let fitted = fit_penalized(&points, &params, 25, 0.02, None).unwrap();
        for u in [0.0, 1.0] {
            let tangent = fitted.curve.derivatives(u).d1.normalize();
            let tilt = tangent.cross(&Vector3::x()).norm();
            // Unsmoothed, the ends' tangents swing by the last points' noise
            // over a 1.6 mm spacing (about 0.1 rad).
            assert!(tilt < 0.03, "u = {u}: the end tilts {tilt} rad");
        }
        assert!(fitted.lambda > 1e-12, "lambda {}", fitted.lambda);
    }

    /// Started near another fit's weight (the same points, earlier
    /// parameters), both rules find the weight they find from nothing:
    /// cross-validation (the noise told a fifth of the points') and the
    /// discrepancy rule (told the points' own), from a decade and a half
    /// either side.
    #[test]
    fn a_search_started_near_finds_the_weight_a_cold_one_does() {
        let (params, points) = noisy_points(11, 200, |u| {
            Vector3::new(300.0 * u, 20.0 * (3.0 * u).sin(), 0.0)
        });
        for told_mm in [0.02, 0.1] {
            let cold = fit_penalized(&points, &params, 40, told_mm, None).unwrap();
            for factor in [1.0, 30.0, 1.0 / 30.0] {
                let warm = fit_penalized(&points, &params, 40, told_mm, Some(cold.lambda * factor))
                    .unwrap();
                let relative = (warm.lambda / cold.lambda - 1.0).abs();
                assert!(
                    relative < 1e-5,
                    "noise {told_mm} mm, started at {factor} x: lambda {} against {}",
                    warm.lambda,
                    cold.lambda
                );
            }
        }
    }

    /// Brent's method finds a smooth minimum, a kinked one and one at the
    /// bracket's end to its tolerance, the smooth one in a dozen
    /// evaluations.
    #[test]
    fn brent_finds_smooth_kinked_and_end_minima() {
        // The smooth case's minimum: its derivative's root, by bisection.
        let slope = |x: f64| 2.0 * (x - 0.3) + 2.0 * (x - 0.3).powi(3) + x.cos() * 1e-3;
        let (mut lo, mut hi) = (0.0, 0.6);
        for _ in 0..60 {
            let mid = 0.5 * (lo + hi);
            if slope(mid) > 0.0 {
                hi = mid;
            } else {
                lo = mid;
            }
        }
        type Case<'f> = (&'f dyn Fn(f64) -> f64, f64, usize);
        let cases: [Case; 3] = [
            (
                &|x: f64| (x - 0.3).powi(2) + 0.5 * (x - 0.3).powi(4) + x.sin() * 1e-3,
                lo,
                14,
            ),
            (&|x: f64| (x - 0.3).abs(), 0.3, 60),
            (&|x: f64| x, -1.0, 60),
        ];
        for (k, (f, truth, most)) in cases.into_iter().enumerate() {
            let calls = std::cell::Cell::new(0);
            let counted = |x: f64| {
                calls.set(calls.get() + 1);
                f(x)
            };
            let x = brent_minimum(counted, (-1.0, 1.0), (0.5, f(0.5)), 1e-7);
            assert!((x - truth).abs() < 1e-6, "case {k}: {x} against {truth}");
            assert!(calls.get() <= most, "case {k}: {} evaluations", calls.get());
        }
    }

    #[test]
    fn penalized_fit_reproduces_a_quintic_with_tiny_lambda() {
        let f = |u: f64| Vector3::new(80.0 * u, 10.0 * u * u * u - 5.0 * u, 3.0 * u.powi(5));
        let params: Vec<f64> = (0..120).map(|i| i as f64 / 119.0).collect();
        let points: Vec<Vector3<f64>> = params.iter().map(|&u| f(u)).collect();
        let fit = fit_penalized(&points, &params, 6, 1e-9, None).unwrap();
        for &u in &[0.1, 0.5, 0.9] {
            assert!((fit.curve.derivatives(u).position - f(u)).norm() < 1e-6);
        }
        assert!(fit.rss_mm2 < 1e-8, "{}", fit.rss_mm2);
    }
}
