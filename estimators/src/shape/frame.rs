//! Arc length and the rotation-minimising frame along a fitted centerline.
//!
//! The thesis's "Darboux frame" (Appendix A (1)-(4)) is the Frenet frame
//! rotated about the tangent by alpha = -integral of torsion over arc length:
//! the rotation-minimising (Bishop, parallel-transport) frame, in which the
//! geodesic torsion vanishes and (kappa_g, kappa_n) = kappa (cos alpha,
//! sin alpha) (docs/thesis.md). It is computed here by the double-reflection method
//! (Wang, Juttler, Zheng, Liu 2008, fourth-order accurate), which stays defined
//! where the curvature vanishes: nothing divides by |c' x c''|.

use super::curve::{CurveDerivatives, ParametricCurve};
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
    /// The speed ds/du = |c'(u)| there, mm (the Hermite start of
    /// [`Self::u_at`]).
    speed_mm: Vec<f64>,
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
        let speed_mm = (0..=TABLE_INTERVALS).map(|k| speed(k as f64 * h)).collect();
        ArcLengthTable {
            cumulative_mm,
            speed_mm,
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
    /// bracket, a start from the cubic Hermite interpolant of s(u) on it
    /// (the nodes' arc lengths and speeds: O(h^4), about 1e-7 mm on the
    /// fitted catheters), then Newton on s(u) - s L = 0 with ds/du = |c'(u)|
    /// until a step is below 1e-6 of the interval, after which what is left
    /// is of the order of its square: one step (6 curve evaluations) from
    /// the Hermite start, where three from a linear start took 18.
    pub fn u_at(&self, curve: &dyn ParametricCurve, s: f64) -> f64 {
        let (k, target) = self.interval_of(s);
        let h = 1.0 / TABLE_INTERVALS as f64;
        let a = k as f64 * h;
        let mut u = a + h * self.hermite_start(k, target);
        for _ in 0..4 {
            let partial = arc_between(curve, a, u);
            let speed = curve.derivatives(u).d1.norm();
            if speed <= 0.0 {
                break;
            }
            let next = (u - (self.cumulative_mm[k] + partial - target) / speed).clamp(a, a + h);
            let step = (next - u).abs();
            u = next;
            if step < 1e-6 * h {
                break;
            }
        }
        u
    }

    /// Curve parameter near normalised arc length s: the cubic Hermite
    /// interpolant of s(u) between the table's nodes alone, without
    /// [`Self::u_at`]'s Newton steps (each a quadrature of the speed). Its
    /// error along the curve is of the order of the interval's length to
    /// the fourth power times s(u)'s fourth derivative (checked in the
    /// tests: 7 um on 60-370 mm catheters); a search over loci that only
    /// needs a smooth, consistent s does not need more.
    pub fn u_near(&self, s: f64) -> f64 {
        let (k, target) = self.interval_of(s);
        let h = 1.0 / TABLE_INTERVALS as f64;
        k as f64 * h + h * self.hermite_start(k, target)
    }

    /// The table interval holding normalised arc length s, and s's arc
    /// length from the start, mm.
    fn interval_of(&self, s: f64) -> (usize, f64) {
        let target = s.clamp(0.0, 1.0) * self.length_mm();
        let k = self
            .cumulative_mm
            .partition_point(|&x| x <= target)
            .clamp(1, TABLE_INTERVALS)
            - 1;
        (k, target)
    }

    /// The fraction t in [0, 1] of table interval k at which the cubic
    /// Hermite interpolant of s(u) (ends' arc lengths and speeds) reaches
    /// `target_mm`: Newton on the cubic from the linear guess, kept in the
    /// interval.
    fn hermite_start(&self, k: usize, target_mm: f64) -> f64 {
        let h = 1.0 / TABLE_INTERVALS as f64;
        let (s0, s1) = (self.cumulative_mm[k], self.cumulative_mm[k + 1]);
        if s1 <= s0 {
            return 0.0;
        }
        let (m0, m1) = (self.speed_mm[k] * h, self.speed_mm[k + 1] * h);
        let delta = s1 - s0;
        // s(t) = s0 + m0 t + (3 delta - 2 m0 - m1) t^2 + (m0 + m1 - 2 delta) t^3
        let (c2, c3) = (3.0 * delta - 2.0 * m0 - m1, m0 + m1 - 2.0 * delta);
        let mut t = ((target_mm - s0) / delta).clamp(0.0, 1.0);
        for _ in 0..4 {
            let value = s0 + t * (m0 + t * (c2 + t * c3)) - target_mm;
            let slope = m0 + t * (2.0 * c2 + 3.0 * t * c3);
            if slope <= 0.0 {
                break;
            }
            t = (t - value / slope).clamp(0.0, 1.0);
        }
        t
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
        self.at_derivatives(u, &curve.derivatives(u))
    }

    /// [`Self::at`] from the curve's derivatives `here` at u (in [0, 1]),
    /// when the caller has them.
    pub fn at_derivatives(&self, u: f64, here: &CurveDerivatives) -> Frame {
        let k = ((u * TABLE_INTERVALS as f64).floor() as usize).min(TABLE_INTERVALS);
        let (x0, f0) = self.entries[k];
        let t1 = unit_tangent(&here.d1, Some(&f0.d1));
        let d2 = double_reflection(&x0, &f0.d1, &f0.d2, &here.position, &t1);
        Frame {
            d1: t1,
            d2,
            d3: t1.cross(&d2),
        }
    }
}
