//! Catheter shape from ordered 3D points (thesis Sec. 3.2.2, 4.2.2-4.2.3,
//! Appendix A, with the corrections of docs/thesis.md).
//!
//! [`fit`] turns the points of one frame (port first, tip last, mm) into a
//! [`Shape`]: a differentiable centerline with its arc length, the
//! rotation-minimising frame (d1 tangent, d2, d3), curvature kappa, its
//! components (kappa_g, kappa_n) in that frame and the Cosserat bending
//! vector u. Every query takes the normalised arc length `s` in [0, 1].
//!
//! Two centerline models:
//! - `Bezier` (the published option, Eq. 47-51): one Bezier of degree <= 10,
//!   least squares by QR. Degree rule: the lowest degree, searched from the
//!   previous frame's, whose length is within 5 % of the inserted length (the
//!   thesis's rule, when the inserted length is known) **and** whose
//!   residuals look like the noise: RSS / sigma^2 within the upper 5-sigma
//!   bound of a chi-square with 3 (m - n - 1) degrees of freedom, and no
//!   correlation along the curve (Ljung-Box over K = min(20, m / 10) lags per
//!   axis, within the 5-sigma bound of a chi-square with 3 K dof). sigma is
//!   the sensor's noise ([`FitOptions::noise_mm`]) or estimated from the
//!   points. The whiteness test matters: a systematic misfit as small as the
//!   noise passes the chi-square yet bends the curvature by tens of percent.
//!   When no degree <= 10 passes, the Bezier under-fits.
//! - `Composite` (the default wherever the Bezier under-fits): a quintic
//!   B-spline on uniform knots (continuous curvature and curvature rate),
//!   penalised least squares, smoothing chosen so the residual matches the
//!   noise estimated from the points (discrepancy principle, see [`bspline`]).
//!
//! Parameters: chord length (Eq. 45) is biased under noise (summed noisy
//! chords overestimate the length), so after each fit every point is
//! re-projected onto the curve (Newton on |c(u) - p|^2, "parameter
//! correction") and the curve refitted, [`FitOptions::parameter_iterations`]
//! times. The first point stays at u = 0 (the port), the last at u = 1.

pub mod bezier;
pub mod bspline;
pub mod curve;
pub mod frame;
pub(crate) mod lstsq;
mod noise;
pub mod quadrature;

use noise::{chi2_upper, ljung_box, whiteness_lags};
pub use noise::{noise_covariance_mm2, noise_estimate_mm};

use curve::{CurveDerivatives, ParametricCurve};
use frame::{ArcLengthTable, Frame, FrameTable};
use nalgebra::{Matrix3, Vector3};

/// Why a frame's points could not be fitted.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ShapeError {
    #[error("needs at least {needed} distinct points, got {got}")]
    TooFewPoints { needed: usize, got: usize },
    #[error("point {index} is not finite")]
    NotFinite { index: usize },
    #[error("point {index} has a coordinate of {value_mm:e} mm, beyond the {max_mm} mm an imaged catheter can lie from the origin")]
    OutOfRange {
        index: usize,
        value_mm: f64,
        max_mm: f64,
    },
    #[error("points are not ordered along the catheter: a jump of {jump_mm:.1} mm between points {index} and {next} (median spacing {median_mm:.2} mm)", next = index + 1)]
    Unordered {
        index: usize,
        jump_mm: f64,
        median_mm: f64,
    },
    #[error("points do not lie along one curve: residual {residual_mm:.2} mm RMS against {noise_mm:.2} mm of noise")]
    NotACurve { residual_mm: f64, noise_mm: f64 },
    #[error("the least-squares problem is rank deficient")]
    IllConditioned,
    #[error("the fitted centerline bends at a radius of {radius_mm:.2} mm at s = {s:.3}, tighter than a catheter can ({min_radius_mm:.2} mm, its outer diameter): the points are not one catheter's (a crossing in the images, a mismatched tip?)")]
    Kinked {
        radius_mm: f64,
        /// Normalised arc length of the tightest bend.
        s: f64,
        min_radius_mm: f64,
    },
}

/// Fewest points for the composite curve (3 per coefficient of a one-piece
/// quintic); smaller frames are fitted with the Bezier.
pub const MIN_COMPOSITE_POINTS: usize = 3 * (bspline::DEGREE + 1);

/// Which centerline model to fit.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum CurveModel {
    /// Bezier when it fits to the noise level, composite otherwise (default).
    #[default]
    Auto,
    /// The published single Bezier (degree <= 10), even when it under-fits.
    Bezier,
    /// The composite quintic B-spline.
    Composite,
}

/// Settings of [`fit`]; the defaults are the product's.
#[derive(Debug, Clone, PartialEq)]
pub struct FitOptions {
    pub model: CurveModel,
    /// Robot-reported inserted length, mm: the published 5 % length check.
    pub inserted_length_mm: Option<f64>,
    /// Published length tolerance (fraction).
    pub length_tolerance: f64,
    /// Degree chosen for the previous frame (warm start of the search).
    pub previous_degree: Option<usize>,
    /// The composite curve's smoothing weight on the previous frame (where
    /// the search for this one's starts: the GCV minimum nearest it).
    pub previous_smoothing: Option<f64>,
    /// Parameter-correction passes after the chord-length fit.
    pub parameter_iterations: usize,
    /// Target knot spacing of the composite curve, mm.
    pub segment_length_mm: f64,
    /// Per-axis RMS noise of the points, mm, when the sensor knows it (its
    /// calibration's reprojection RMS); None estimates it from the points.
    pub noise_mm: Option<f64>,
    /// Noise assumed at least, mm per axis (so noise-free input has a finite
    /// chi-square).
    pub noise_floor_mm: f64,
    /// The tightest bend the catheter can take, mm (its outer diameter: a
    /// tube bent tighter than that kinks, its outer fibre stretched by half);
    /// a fitted centerline bent tighter is refused ([`ShapeError::Kinked`]).
    /// None: any bend.
    pub min_bend_radius_mm: Option<f64>,
}

impl Default for FitOptions {
    fn default() -> Self {
        FitOptions {
            model: CurveModel::Auto,
            inserted_length_mm: None,
            length_tolerance: 0.05,
            previous_degree: None,
            previous_smoothing: None,
            parameter_iterations: 3,
            segment_length_mm: 8.0,
            noise_mm: None,
            noise_floor_mm: 1e-4,
            min_bend_radius_mm: None,
        }
    }
}

/// The centerline model that was fitted.
#[derive(Debug, Clone, PartialEq)]
pub enum FittedModel {
    Bezier {
        degree: usize,
        control_points_mm: Vec<Vector3<f64>>,
    },
    Composite {
        segments: usize,
        lambda: f64,
        effective_dof: f64,
        control_points_mm: Vec<Vector3<f64>>,
    },
}

/// How the fit went.
#[derive(Debug, Clone, PartialEq)]
pub struct FitReport {
    pub model: FittedModel,
    /// RMS distance of the points from the curve, mm.
    pub residual_rms_mm: f64,
    /// Noise per axis estimated from the points' second differences, mm
    /// (root of the mean of the three axes' variances).
    pub noise_estimate_mm: f64,
    /// The noise's covariance, mm^2, world axes (its trace is 3
    /// `noise_estimate_mm`^2): see [`noise_covariance_mm2`].
    pub noise_covariance_mm2: Matrix3<f64>,
    /// Points used, after dropping consecutive duplicates and stray points.
    pub points_used: usize,
    pub duplicates_dropped: usize,
    /// Runs of one or two points off the curve and back (or off an end),
    /// dropped: a stereo match on the wrong neighbour.
    pub stray_points_dropped: usize,
    /// The single Bezier did not reach the noise level at any degree <= 10
    /// (with `CurveModel::Bezier` the under-fitting curve is kept anyway).
    pub bezier_underfit: bool,
    /// Estimated error of the curve length from quadrature, mm.
    pub length_quadrature_error_mm: f64,
}

/// A fitted centerline, queried by normalised arc length s in [0, 1].
#[derive(Debug, Clone)]
pub struct Shape {
    curve: Curve,
    arc: ArcLengthTable,
    frames: FrameTable,
    residuals: Vec<PointResidual>,
    pub report: FitReport,
}

/// One fitted point's offset from the centerline at its foot point.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PointResidual {
    /// Normalised arc length of the foot point.
    pub s: f64,
    /// Point minus centerline, mm (world axes).
    pub residual_mm: Vector3<f64>,
}

#[derive(Debug, Clone)]
enum Curve {
    Bezier(bezier::Bezier),
    Spline(bspline::BSpline),
}

impl Curve {
    fn as_dyn(&self) -> &dyn ParametricCurve {
        match self {
            Curve::Bezier(b) => b,
            Curve::Spline(b) => b,
        }
    }
}

/// Geometry of the centerline at one s.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ShapeSample {
    /// Normalised arc length from the port.
    pub s: f64,
    pub position_mm: Vector3<f64>,
    /// Rotation-minimising frame: d1 tangent, d2, d3 normal-plane axes.
    pub frame: Frame,
    /// kappa = |c' x c''| / |c'|^3, 1/mm (Appendix A (5)).
    pub curvature_per_mm: f64,
    /// Curvature vector component along d2, 1/mm.
    pub kappa_g_per_mm: f64,
    /// Curvature vector component along d3, 1/mm.
    pub kappa_n_per_mm: f64,
    /// Cosserat bending/twist vector u in the local frame (d1, d2, d3),
    /// 1/mm, with d_i' = u x d_i: (0, -kappa_n, kappa_g). The twist u1 is 0
    /// in this frame: material twist is not visible from a centerline.
    pub bending_u_per_mm: Vector3<f64>,
}

impl Shape {
    pub fn length_mm(&self) -> f64 {
        self.arc.length_mm()
    }

    /// Curve parameter at normalised arc length s.
    fn u_at(&self, s: f64) -> f64 {
        self.arc.u_at(self.curve.as_dyn(), s)
    }

    pub fn position_mm(&self, s: f64) -> Vector3<f64> {
        self.curve.as_dyn().derivatives(self.u_at(s)).position
    }

    /// Position, frame and curvature at normalised arc length s.
    pub fn sample(&self, s: f64) -> ShapeSample {
        let s = s.clamp(0.0, 1.0);
        self.sample_at_u(s, self.u_at(s))
    }

    /// [`Self::sample`] at arc length s to 10 um (the arc-length table's
    /// interpolant, [`frame::ArcLengthTable::u_near`]): without its Newton
    /// steps' quadratures, for searches that evaluate many s.
    pub fn sample_near(&self, s: f64) -> ShapeSample {
        let s = s.clamp(0.0, 1.0);
        self.sample_at_u(s, self.arc.u_near(s))
    }

    fn sample_at_u(&self, s: f64, u: f64) -> ShapeSample {
        let derivatives: CurveDerivatives = self.curve.as_dyn().derivatives(u);
        let frame = self.frames.at_derivatives(u, &derivatives);
        let k = derivatives.curvature_vector();
        let kappa_g = k.dot(&frame.d2);
        let kappa_n = k.dot(&frame.d3);
        ShapeSample {
            s,
            position_mm: derivatives.position,
            frame,
            curvature_per_mm: k.norm(),
            kappa_g_per_mm: kappa_g,
            kappa_n_per_mm: kappa_n,
            bending_u_per_mm: Vector3::new(0.0, -kappa_n, kappa_g),
        }
    }

    /// `n` samples at evenly spaced s from 0 to 1 (n >= 2).
    pub fn samples(&self, n: usize) -> Vec<ShapeSample> {
        let n = n.max(2);
        (0..n)
            .map(|i| self.sample(i as f64 / (n - 1) as f64))
            .collect()
    }

    /// Frenet torsion at s, 1/mm; None where the curve is straight.
    pub fn torsion_per_mm(&self, s: f64) -> Option<f64> {
        self.curve.as_dyn().derivatives(self.u_at(s)).torsion()
    }

    /// The points the curve was fitted to, as offsets from it at their
    /// foot points (ordered from the port): what a model of the loaded
    /// rod linearised about the fit is measured against.
    pub fn point_residuals(&self) -> &[PointResidual] {
        &self.residuals
    }

    /// The composite curve's smoothing weight, if that is the model.
    pub fn smoothing(&self) -> Option<f64> {
        match &self.report.model {
            FittedModel::Composite { lambda, .. } => Some(*lambda),
            FittedModel::Bezier { .. } => None,
        }
    }

    /// Degree of the Bezier, if that is the model.
    pub fn bezier_degree(&self) -> Option<usize> {
        match &self.report.model {
            FittedModel::Bezier { degree, .. } => Some(*degree),
            FittedModel::Composite { .. } => None,
        }
    }
}

/// Largest coordinate a fitted point may have, mm: far beyond any imaging
/// volume, small enough that no squared distance overflows.
pub const MAX_COORDINATE_MM: f64 = 1e5;

/// Validated points: finite and in range, consecutive duplicates and stray
/// points dropped (how many of each), ordered.
struct CleanPoints {
    points: Vec<Vector3<f64>>,
    duplicates: usize,
    strays: usize,
}

fn clean_points(points: &[[f64; 3]]) -> Result<CleanPoints, ShapeError> {
    let mut clean: Vec<Vector3<f64>> = Vec::with_capacity(points.len());
    let mut duplicates = 0;
    for (index, p) in points.iter().enumerate() {
        if !p.iter().all(|x| x.is_finite()) {
            return Err(ShapeError::NotFinite { index });
        }
        if let Some(&value_mm) = p.iter().find(|x| x.abs() > MAX_COORDINATE_MM) {
            return Err(ShapeError::OutOfRange {
                index,
                value_mm,
                max_mm: MAX_COORDINATE_MM,
            });
        }
        let v = Vector3::new(p[0], p[1], p[2]);
        if clean
            .last()
            .is_some_and(|last: &Vector3<f64>| (last - v).norm() < 1e-9)
        {
            duplicates += 1;
            continue;
        }
        clean.push(v);
    }
    if clean.len() < 2 {
        return Err(ShapeError::TooFewPoints {
            needed: 2,
            got: clean.len(),
        });
    }
    let median = median_chord_mm(&clean);
    let jump = |a: &Vector3<f64>, b: &Vector3<f64>| {
        let c = (b - a).norm();
        c > JUMP_PER_MEDIAN * median && c > 1.0
    };
    let listed = clean.clone();
    let mut strays = drop_stray_points(&mut clean, median);
    if strays > MAX_STRAY_RUN.max(listed.len() / MAX_STRAYS_PER) {
        // Not a few strays: points out of order, refused as listed.
        (clean, strays) = (listed, 0);
    }
    if let Some(index) = clean.windows(2).position(|w| jump(&w[0], &w[1])) {
        return Err(ShapeError::Unordered {
            index,
            jump_mm: (clean[index + 1] - clean[index]).norm(),
            median_mm: median,
        });
    }
    Ok(CleanPoints {
        points: clean,
        duplicates,
        strays,
    })
}

/// A chord this many times the median between two consecutive points (and
/// over 1 mm) is a jump: the points are not in order along the catheter.
const JUMP_PER_MEDIAN: f64 = 20.0;

/// A chord over this many local spacings (and 1 mm) leaves the curve:
/// stereo noise (0.2-0.35 mm) moves a point a fraction of a 1-2 mm spacing.
const STRAY_PER_SPACING: f64 = 3.0;

/// A chord across dropped points may be this many local spacings per
/// point spanned.
const SPAN_PER_SPACING: f64 = 1.5;

/// Most consecutive points one stray run may have (see
/// [`drop_stray_points`]).
const MAX_STRAY_RUN: usize = 8;

/// At most one point in this many (and [`MAX_STRAY_RUN`] in any case) may
/// be dropped as strays; more is a curve listed out of order.
const MAX_STRAYS_PER: usize = 50;

/// The median distance between consecutive points, mm.
fn median_chord_mm(points: &[Vector3<f64>]) -> f64 {
    let mut chords: Vec<f64> = points.windows(2).map(|w| (w[1] - w[0]).norm()).collect();
    chords.sort_by(f64::total_cmp);
    chords[chords.len() / 2]
}

/// Drops stray points, returns how many: after a chord of over
/// [`STRAY_PER_SPACING`] local spacings (the median of the few chords
/// before it), the fewest next points (up to [`MAX_STRAY_RUN`]) whose
/// removal leaves a chord the points between would span at
/// [`SPAN_PER_SPACING`] spacings each (a stereo match on the wrong
/// neighbour, or a stretch of the catheter along the epipolar lines where
/// the depth scatters), or a run off either end. A sparse but consistent
/// stretch (a gap in the view) keeps its points; the order is checked
/// after.
fn drop_stray_points(points: &mut Vec<Vector3<f64>>, median_mm: f64) -> usize {
    let before = points.len();
    let mut k = 0;
    while k + 1 < points.len() {
        let spacing = if k >= 2 {
            median_chord_mm(&points[k.saturating_sub(5)..=k])
        } else {
            median_mm
        };
        let chord = |a: usize, b: usize| (points[b] - points[a]).norm();
        if chord(k, k + 1) <= (STRAY_PER_SPACING * spacing).max(1.0) {
            k += 1;
            continue;
        }
        let rest = points.len() - (k + 1);
        let run = (1..=MAX_STRAY_RUN.min(rest)).find(|&n| {
            k + n + 1 == points.len()
                || chord(k, k + n + 1) <= (n + 1) as f64 * SPAN_PER_SPACING * spacing
        });
        match run {
            Some(n) => {
                points.drain(k + 1..=k + n);
                // The chord across the run was judged: on from its end.
                k += 1;
            }
            None if k < MAX_STRAY_RUN && points.len() > 2 * MAX_STRAY_RUN + 2 => {
                // The port end strays: the points before the chord.
                points.drain(..=k);
                k = 0;
            }
            None => k += 1,
        }
    }
    before - points.len()
}

/// Chord-length parameters (Eq. 45), normalised so the last point is at 1.
fn chord_parameters(points: &[Vector3<f64>]) -> Vec<f64> {
    let mut params = Vec::with_capacity(points.len());
    let mut total = 0.0;
    params.push(0.0);
    for w in points.windows(2) {
        total += (w[1] - w[0]).norm();
        params.push(total);
    }
    params.iter().map(|p| p / total).collect()
}

/// Parameter correction: each interior point's u moves to its foot point on
/// the curve (two Newton steps on |c(u) - p|^2).
fn reproject(curve: &dyn ParametricCurve, points: &[Vector3<f64>], params: &mut [f64]) {
    let last = params.len() - 1;
    for (j, (u, p)) in params.iter_mut().zip(points).enumerate() {
        if j == 0 || j == last {
            continue;
        }
        for _ in 0..2 {
            let d = curve.derivatives(*u);
            let r = d.position - p;
            let g = r.dot(&d.d1);
            let h = d.d1.norm_squared() + r.dot(&d.d2);
            if h <= 0.0 {
                break;
            }
            *u = (*u - g / h).clamp(0.0, 1.0);
        }
    }
}

fn rss(curve: &dyn ParametricCurve, points: &[Vector3<f64>], params: &[f64]) -> f64 {
    points
        .iter()
        .zip(params)
        .map(|(p, &u)| (curve.derivatives(u).position - p).norm_squared())
        .sum()
}

/// A Bezier of `degree` with parameter correction; returns it with its RSS.
fn fit_bezier(
    points: &[Vector3<f64>],
    degree: usize,
    iterations: usize,
) -> Result<(bezier::Bezier, Vec<f64>, f64), ShapeError> {
    let mut params = chord_parameters(points);
    let mut curve = bezier::fit(points, &params, degree)?;
    for _ in 0..iterations {
        reproject(&curve, points, &mut params);
        curve = bezier::fit(points, &params, degree)?;
    }
    let r = rss(&curve, points, &params);
    Ok((curve, params, r))
}

/// Fits a centerline to one frame's points (port first).
pub fn fit(points: &[[f64; 3]], options: &FitOptions) -> Result<Shape, ShapeError> {
    let CleanPoints {
        points,
        duplicates: duplicates_dropped,
        strays: stray_points_dropped,
    } = clean_points(points)?;
    let m = points.len();
    // The noise's covariance: the sensor's (isotropic) when it gives one,
    // else estimated; at least the floor on every axis.
    let mut noise_covariance_mm2 = options.noise_mm.map_or_else(
        || noise_covariance_mm2(&points),
        |sd| Matrix3::from_diagonal_element(sd * sd),
    );
    let floor2 = options.noise_floor_mm * options.noise_floor_mm;
    let mean_variance = noise_covariance_mm2.trace() / 3.0;
    if mean_variance < floor2 {
        noise_covariance_mm2 += Matrix3::from_diagonal_element(floor2 - mean_variance);
    }
    let noise = (noise_covariance_mm2.trace() / 3.0).sqrt();

    let mut bezier_choice: Option<(bezier::Bezier, Vec<f64>, f64)> = None;
    let mut bezier_underfit = false;
    // A quintic spline needs a few points per coefficient; frames with fewer
    // points than that get the Bezier whatever the model asked for.
    let composite_possible = m >= MIN_COMPOSITE_POINTS;
    if options.model != CurveModel::Composite || !composite_possible {
        let max_degree = bezier::MAX_DEGREE.min(m.saturating_sub(2)).max(1);
        let accept = |curve: &bezier::Bezier, params: &[f64], rss_mm2: f64| -> bool {
            let n = curve.degree();
            let dof = 3.0 * (m as f64 - n as f64 - 1.0);
            let chi2_ok = dof > 0.0 && rss_mm2 / (noise * noise) <= chi2_upper(dof);
            let residuals: Vec<Vector3<f64>> = points
                .iter()
                .zip(params)
                .map(|(p, &u)| p - curve.derivatives(u).position)
                .collect();
            let lags = whiteness_lags(m);
            // A residual a tenth of the noise or less leaves nothing to
            // detect (and round-off residuals are correlated by nature).
            let negligible = rss_mm2 <= 0.01 * dof * noise * noise;
            let white = m < 20
                || negligible
                || ljung_box(&residuals, lags) <= chi2_upper(3.0 * lags as f64);
            let length_ok = options.inserted_length_mm.is_none_or(|target| {
                let speed = |u: f64| curve.derivatives(u).d1.norm();
                let length =
                    quadrature::composite(&speed, 0.0, 1.0, 16, &quadrature::gauss_legendre(5));
                (length - target).abs() <= options.length_tolerance * target
            });
            chi2_ok && white && length_ok
        };
        // Warm start at the previous degree; go down while the lower degree
        // still passes, else up until one passes.
        let start = options.previous_degree.unwrap_or(1).clamp(1, max_degree);
        let mut results: Vec<Option<BezierTrial>> = vec![None; max_degree + 1];
        let evaluate =
            |n: usize, results: &mut Vec<Option<BezierTrial>>| -> Result<bool, ShapeError> {
                if results[n].is_none() {
                    let (curve, params, r) = fit_bezier(&points, n, options.parameter_iterations)?;
                    let ok = accept(&curve, &params, r);
                    results[n] = Some((curve, params, r, ok));
                }
                Ok(results[n].as_ref().map(|x| x.3).unwrap_or(false))
            };
        // The degree rule is monotone in practice (a lower degree fits no
        // better): when the highest degree fails, every degree does, and the
        // frame goes to the composite curve after one Bezier fit.
        let chosen = if !evaluate(max_degree, &mut results)? {
            None
        } else if evaluate(start, &mut results)? {
            let mut n = start;
            while n > 1 && evaluate(n - 1, &mut results)? {
                n -= 1;
            }
            Some(n)
        } else {
            let mut found = None;
            for n in start + 1..=max_degree {
                if evaluate(n, &mut results)? {
                    found = Some(n);
                    break;
                }
            }
            found
        };
        match chosen {
            Some(n) => {
                let (curve, params, r, _) = results[n].take().expect("evaluated");
                bezier_choice = Some((curve, params, r));
            }
            None => {
                bezier_underfit = true;
                if options.model == CurveModel::Bezier || !composite_possible {
                    let best = results
                        .into_iter()
                        .flatten()
                        .max_by_key(|x| x.0.degree())
                        .expect("degree 1 at least");
                    bezier_choice = Some((best.0, best.1, best.2));
                }
            }
        }
    }

    let (curve, params, rss_mm2, model) = match bezier_choice {
        Some((curve, params, r)) => {
            let model = FittedModel::Bezier {
                degree: curve.degree(),
                control_points_mm: curve.control_points_mm.clone(),
            };
            (Curve::Bezier(curve), params, r, model)
        }
        None => fit_composite(&points, noise, options)?,
    };
    let residual_rms_mm = (rss_mm2 / m as f64).sqrt();
    if residual_rms_mm > 10.0 * noise && residual_rms_mm > 1.0 {
        return Err(ShapeError::NotACurve {
            residual_mm: residual_rms_mm,
            noise_mm: noise,
        });
    }
    let arc = ArcLengthTable::new(curve.as_dyn());
    if let Some(min_radius_mm) = options.min_bend_radius_mm {
        if let Some((radius_mm, u)) = tightest_bend(curve.as_dyn(), &params) {
            if radius_mm < min_radius_mm {
                return Err(ShapeError::Kinked {
                    radius_mm,
                    s: arc.s_at(curve.as_dyn(), u),
                    min_radius_mm,
                });
            }
        }
    }
    let length_quadrature_error_mm = arc.length_error_estimate_mm();
    let frames = FrameTable::new(curve.as_dyn());
    let residuals = points
        .iter()
        .zip(&params)
        .map(|(p, &u)| PointResidual {
            s: arc.s_at(curve.as_dyn(), u),
            residual_mm: p - curve.as_dyn().derivatives(u).position,
        })
        .collect();
    Ok(Shape {
        curve,
        arc,
        frames,
        residuals,
        report: FitReport {
            model,
            residual_rms_mm,
            noise_estimate_mm: noise,
            noise_covariance_mm2,
            points_used: m,
            duplicates_dropped,
            stray_points_dropped,
            bezier_underfit,
            length_quadrature_error_mm,
        },
    })
}

/// The tightest bend of `curve` (radius mm, curve parameter) at the points'
/// parameters `params` and midway between them, the two at either end
/// left out, one evaluation each (a kink between two
/// points still bends the curve tight at their midpoint: the spline's
/// pieces span several points). The ends are left to the image pipeline's
/// last point on the silhouette's round cap, which curls the fitted tip
/// without making its forces wild (interior kinks do).
fn tightest_bend(curve: &dyn ParametricCurve, params: &[f64]) -> Option<(f64, f64)> {
    let interior = params.get(2..params.len().saturating_sub(2)).unwrap_or(&[]);
    let midpoints = interior.windows(2).map(|w| 0.5 * (w[0] + w[1]));
    interior
        .iter()
        .copied()
        .chain(midpoints)
        .map(|u| (curve.derivatives(u).curvature_vector().norm(), u))
        .max_by(|a, b| a.0.total_cmp(&b.0))
        .map(|(kappa, u)| (1.0 / kappa, u))
}

/// A Bezier fit of one degree: curve, the points' parameters, RSS (mm^2),
/// whether it passed.
type BezierTrial = (bezier::Bezier, Vec<f64>, f64, bool);

/// The composite curve, the points' parameters, its RSS (mm^2) and model.
fn fit_composite(
    points: &[Vector3<f64>],
    noise: f64,
    options: &FitOptions,
) -> Result<(Curve, Vec<f64>, f64, FittedModel), ShapeError> {
    let m = points.len();
    let polyline_mm: f64 = {
        // Length of the polyline through every 5th point: less inflated by
        // noise than the full polyline.
        let coarse: Vec<&Vector3<f64>> = points.iter().step_by(5).chain(points.last()).collect();
        coarse.windows(2).map(|w| (w[1] - w[0]).norm()).sum()
    };
    let max_segments = (m / 3).saturating_sub(bspline::DEGREE).max(1);
    let mut segments = ((polyline_mm / options.segment_length_mm).round() as usize)
        .clamp(1, max_segments.min(200));
    let mut params = chord_parameters(points);
    loop {
        let attempt = (|| {
            let mut fitted = bspline::fit_penalized(
                points,
                &params,
                segments,
                noise,
                options.previous_smoothing,
            )?;
            for _ in 0..options.parameter_iterations {
                reproject(&fitted.curve, points, &mut params);
                let near = Some(fitted.lambda);
                fitted = bspline::fit_penalized(points, &params, segments, noise, near)?;
            }
            Ok::<_, ShapeError>(fitted)
        })();
        match attempt {
            Ok(fitted) => {
                let model = FittedModel::Composite {
                    segments,
                    lambda: fitted.lambda,
                    effective_dof: fitted.effective_dof,
                    control_points_mm: fitted.curve.control_points_mm.clone(),
                };
                let r = rss(&fitted.curve, points, &params);
                return Ok((Curve::Spline(fitted.curve), params, r, model));
            }
            Err(ShapeError::IllConditioned) if segments > 1 => {
                segments = (segments * 2 / 3).max(1);
                params = chord_parameters(points);
            }
            Err(e) => return Err(e),
        }
    }
}

#[cfg(test)]
mod tests;
