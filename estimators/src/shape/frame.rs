//! Arc length and the rotation-minimising frame along a fitted centerline.
//!
//! The thesis's "Darboux frame" (Appendix A (1)-(4)) is the Frenet frame
//! rotated about the tangent by alpha = -integral of torsion over arc length:
//! the rotation-minimising (Bishop, parallel-transport) frame, in which the
//! geodesic torsion vanishes and (kappa_g, kappa_n) = kappa (cos alpha,
//! sin alpha) (NOTES.md). It is computed here by the double-reflection method
//! (Wang, Juttler, Zheng, Liu 2008, fourth-order accurate), which stays defined
//! where the curvature vanishes: nothing divides by |c' x c''|.

use super::curve::ParametricCurve;
use super::quadrature::{composite, gauss_legendre, gauss_legendre_5};
use nalgebra::Vector3;

/// Intervals of the arc-length and frame tables.
pub const TABLE_INTERVALS: usize = 128;

/// Cumulative arc length s(u) on a uniform u grid, 5-node Gauss-Legendre on
/// each of the [`TABLE_INTERVALS`] intervals, with a checked error: the same
/// rule on half as many intervals differs from it by about the coarse rule's
/// error, which bounds this one's (the 5-node composite error falls as h^10).
#[derive(Debug, Clone)]
pub struct ArcLengthTable {
    /// Arc length from u = 0 to u = k / TABLE_INTERVALS, mm.
    cumulative_mm: Vec<f64>,
    /// |L(TABLE_INTERVALS) - L(TABLE_INTERVALS / 2)|, mm.
    error_estimate_mm: f64,
}

impl ArcLengthTable {
    pub fn new(curve: &dyn ParametricCurve) -> ArcLengthTable {
        let rule = gauss_legendre(5);
        let speed = |u: f64| curve.derivatives(u).d1.norm();
        let h = 1.0 / TABLE_INTERVALS as f64;
        let mut cumulative_mm = Vec::with_capacity(TABLE_INTERVALS + 1);
        cumulative_mm.push(0.0);
        let mut total = 0.0;
        for k in 0..TABLE_INTERVALS {
            total += composite(&speed, k as f64 * h, (k + 1) as f64 * h, 1, &rule);
            cumulative_mm.push(total);
        }
        let coarse = composite(&speed, 0.0, 1.0, TABLE_INTERVALS / 2, &rule);
        ArcLengthTable {
            cumulative_mm,
            error_estimate_mm: (total - coarse).abs(),
        }
    }

    /// Estimated quadrature error of [`Self::length_mm`], mm.
    pub fn length_error_estimate_mm(&self) -> f64 {
        self.error_estimate_mm
    }

    pub fn length_mm(&self) -> f64 {
        self.cumulative_mm[TABLE_INTERVALS]
    }

    /// The curve parameter u at normalised arc length s in [0, 1]: table
    /// bracket, then Newton on s(u) - s L = 0 with ds/du = |c'(u)|.
    pub fn u_at(&self, curve: &dyn ParametricCurve, s: f64) -> f64 {
        let target = s.clamp(0.0, 1.0) * self.length_mm();
        let k = self
            .cumulative_mm
            .partition_point(|&x| x <= target)
            .clamp(1, TABLE_INTERVALS)
            - 1;
        let h = 1.0 / TABLE_INTERVALS as f64;
        let (s0, s1) = (self.cumulative_mm[k], self.cumulative_mm[k + 1]);
        let mut u = k as f64 * h
            + if s1 > s0 {
                (target - s0) / (s1 - s0) * h
            } else {
                0.0
            };
        for _ in 0..3 {
            let a = k as f64 * h;
            let partial = arc_between(curve, a, u);
            let speed = curve.derivatives(u).d1.norm();
            if speed <= 0.0 {
                break;
            }
            u = (u - (s0 + partial - target) / speed).clamp(a, a + h);
        }
        u
    }

    /// Normalised arc length s at curve parameter u in [0, 1]: the table's
    /// interval, then 5-node Gauss-Legendre over its part up to u.
    pub fn s_at(&self, curve: &dyn ParametricCurve, u: f64) -> f64 {
        let u = u.clamp(0.0, 1.0);
        let h = 1.0 / TABLE_INTERVALS as f64;
        let k = ((u / h) as usize).min(TABLE_INTERVALS - 1);
        let partial = arc_between(curve, k as f64 * h, u);
        ((self.cumulative_mm[k] + partial) / self.length_mm()).clamp(0.0, 1.0)
    }
}

/// Arc length from parameter a to u (within one table interval), mm, by
/// 5-node Gauss-Legendre.
fn arc_between(curve: &dyn ParametricCurve, a: f64, u: f64) -> f64 {
    let (nodes, weights) = gauss_legendre_5();
    let half = 0.5 * (u - a);
    nodes
        .iter()
        .zip(weights.iter())
        .map(|(x, w)| w * curve.derivatives(a + half * (1.0 + x)).d1.norm())
        .sum::<f64>()
        * half
}

/// An orthonormal frame: d1 tangent, d2 and d3 spanning the normal plane.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Frame {
    pub d1: Vector3<f64>,
    pub d2: Vector3<f64>,
    pub d3: Vector3<f64>,
}

/// One double-reflection step: transports `d2` from (x0, t0) to (x1, t1).
fn double_reflection(
    x0: &Vector3<f64>,
    t0: &Vector3<f64>,
    d2: &Vector3<f64>,
    x1: &Vector3<f64>,
    t1: &Vector3<f64>,
) -> Vector3<f64> {
    let v1 = x1 - x0;
    let c1 = v1.norm_squared();
    let (r_l, t_l) = if c1 > 0.0 {
        (
            d2 - v1 * (2.0 / c1 * v1.dot(d2)),
            t0 - v1 * (2.0 / c1 * v1.dot(t0)),
        )
    } else {
        (*d2, *t0)
    };
    let v2 = t1 - t_l;
    let c2 = v2.norm_squared();
    let r = if c2 > 0.0 {
        r_l - v2 * (2.0 / c2 * v2.dot(&r_l))
    } else {
        r_l
    };
    // Remove the O(h^5) drift so the frame stays orthonormal to round-off.
    let r = r - t1 * t1.dot(&r);
    r.normalize()
}

/// The rotation-minimising frame at the table's u grid.
#[derive(Debug, Clone)]
pub struct FrameTable {
    /// (position, frame) at u = k / TABLE_INTERVALS.
    entries: Vec<(Vector3<f64>, Frame)>,
}

/// Unit tangent, with a fallback where the curve has zero speed.
fn unit_tangent(d1: &Vector3<f64>, previous: Option<&Vector3<f64>>) -> Vector3<f64> {
    let n = d1.norm();
    if n > 0.0 {
        d1 / n
    } else {
        previous.copied().unwrap_or_else(Vector3::x)
    }
}

/// d2 at the base: world z projected into the normal plane (world y when the
/// tangent is nearly vertical), so the frame is reproducible across frames.
pub fn initial_normal(d1: &Vector3<f64>) -> Vector3<f64> {
    let reference = if d1.z.abs() < 0.9 {
        Vector3::z()
    } else {
        Vector3::y()
    };
    let d2 = reference - d1 * d1.dot(&reference);
    d2.normalize()
}

impl FrameTable {
    pub fn new(curve: &dyn ParametricCurve) -> FrameTable {
        let mut entries = Vec::with_capacity(TABLE_INTERVALS + 1);
        let start = curve.derivatives(0.0);
        let t0 = unit_tangent(&start.d1, None);
        let d2 = initial_normal(&t0);
        entries.push((
            start.position,
            Frame {
                d1: t0,
                d2,
                d3: t0.cross(&d2),
            },
        ));
        for k in 1..=TABLE_INTERVALS {
            let (x0, f0) = entries[k - 1];
            let here = curve.derivatives(k as f64 / TABLE_INTERVALS as f64);
            let t1 = unit_tangent(&here.d1, Some(&f0.d1));
            let d2 = double_reflection(&x0, &f0.d1, &f0.d2, &here.position, &t1);
            entries.push((
                here.position,
                Frame {
                    d1: t1,
                    d2,
                    d3: t1.cross(&d2),
                },
            ));
        }
        FrameTable { entries }
    }

    /// The frame at curve parameter u: one more double-reflection step from
    /// the grid point below u.
    pub fn at(&self, curve: &dyn ParametricCurve, u: f64) -> Frame {
        let u = u.clamp(0.0, 1.0);
        let k = ((u * TABLE_INTERVALS as f64).floor() as usize).min(TABLE_INTERVALS);
        let (x0, f0) = self.entries[k];
        let here = curve.derivatives(u);
        let t1 = unit_tangent(&here.d1, Some(&f0.d1));
        let d2 = double_reflection(&x0, &f0.d1, &f0.d2, &here.position, &t1);
        Frame {
            d1: t1,
            d2,
            d3: t1.cross(&d2),
        }
    }
}
