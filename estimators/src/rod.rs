//! Static Kirchhoff rod (inextensible, unshearable; thesis Sec. 3.2.4-3.2.5,
//! 4.2.4-4.2.5) clamped at its base, under dead point loads, uniform patch
//! loads, and a tip force and moment: the forward model that generates ground
//! truth for the estimators, independent of them.
//!
//! Equations (arc length s from the base, world frame):
//!   r' = d1,  R' = R u^,  u = K^-1 R^T m,  K = diag(GJ, EI, EI),
//!   n' + f = 0,  m' + r' x n = 0,
//! with n(s) the force the distal part exerts across the section at s: for
//! dead loads it is the sum of the loads distal to s, known without
//! integrating; the base moment m(0) is found by shooting (Newton with a
//! finite-difference Jacobian, load continuation when Newton alone does not
//! converge) so that m(L) equals the applied tip moment. Integration: RK4 on
//! (r, R, m), re-orthonormalising R each step, with step boundaries on every
//! point load and patch end.

use nalgebra::{Matrix3, Rotation3, Vector3};

/// Section stiffnesses and length.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RodProperties {
    pub length_mm: f64,
    /// Bending stiffness EI, N*mm^2.
    pub ei_nmm2: f64,
    /// Torsional stiffness GJ, N*mm^2.
    pub gj_nmm2: f64,
}

/// A force at one arc length, fixed in the world frame (dead load).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PointLoad {
    pub s_mm: f64,
    pub force_n: Vector3<f64>,
}

/// A uniform line load over [s0, s1], N/mm, fixed in the world frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PatchLoad {
    pub s0_mm: f64,
    pub s1_mm: f64,
    pub force_per_mm: Vector3<f64>,
}

impl PatchLoad {
    pub fn total_force_n(&self) -> Vector3<f64> {
        self.force_per_mm * (self.s1_mm - self.s0_mm)
    }
}

/// Every load on the rod besides the base reaction.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct RodLoads {
    pub points: Vec<PointLoad>,
    pub patches: Vec<PatchLoad>,
    pub tip_force_n: Vector3<f64>,
    pub tip_moment_nmm: Vector3<f64>,
}

impl RodLoads {
    /// The internal force n(s): all loads distal to s (dead loads).
    pub fn internal_force_n(&self, s: f64) -> Vector3<f64> {
        let mut n = self.tip_force_n;
        for p in &self.points {
            if p.s_mm > s {
                n += p.force_n;
            }
        }
        for patch in &self.patches {
            let overlap = (patch.s1_mm - s.max(patch.s0_mm)).max(0.0);
            n += patch.force_per_mm * overlap;
        }
        n
    }

    /// The same loads scaled by `k` (load continuation).
    fn scaled(&self, k: f64) -> RodLoads {
        RodLoads {
            points: self
                .points
                .iter()
                .map(|p| PointLoad {
                    s_mm: p.s_mm,
                    force_n: p.force_n * k,
                })
                .collect(),
            patches: self
                .patches
                .iter()
                .map(|p| PatchLoad {
                    force_per_mm: p.force_per_mm * k,
                    ..*p
                })
                .collect(),
            tip_force_n: self.tip_force_n * k,
            tip_moment_nmm: self.tip_moment_nmm * k,
        }
    }
}

/// The solved rod at the integration nodes.
#[derive(Debug, Clone)]
pub struct RodSolution {
    pub s_mm: Vec<f64>,
    pub position_mm: Vec<Vector3<f64>>,
    pub rotation: Vec<Rotation3<f64>>,
    /// Internal moment m(s), N*mm, world frame.
    pub moment_nmm: Vec<Vector3<f64>>,
    /// Internal force n(s), N, world frame.
    pub force_n: Vec<Vector3<f64>>,
    /// |m(L) - applied tip moment| after shooting, N*mm.
    pub shooting_residual_nmm: f64,
}

impl RodSolution {
    /// The force the base (port) exerts on the rod, N: minus every load.
    pub fn base_force_n(&self) -> Vector3<f64> {
        -self.force_n[0]
    }

    /// The unit normal to the tip tangent, in the plane of the bending moment
    /// at the base, on the side whose moment about the base opposes that
    /// bending: the direction of a tip force that opens the bend.
    pub fn opening_normal_at_tip(&self) -> Vector3<f64> {
        let t = self.rotation.last().expect("nodes") * Vector3::x();
        let m0 = self.moment_nmm[0];
        let n = m0.cross(&t).normalize();
        let arm = self.position_mm.last().expect("nodes") - self.position_mm[0];
        if arm.cross(&n).dot(&m0) > 0.0 {
            -n
        } else {
            n
        }
    }

    /// Position at arc length s by cubic Hermite interpolation (tangent d1).
    pub fn position_at(&self, s: f64) -> Vector3<f64> {
        let k = self
            .s_mm
            .partition_point(|&x| x <= s)
            .clamp(1, self.s_mm.len() - 1);
        let (s0, s1) = (self.s_mm[k - 1], self.s_mm[k]);
        let h = s1 - s0;
        if h <= 0.0 {
            return self.position_mm[k];
        }
        let t = ((s - s0) / h).clamp(0.0, 1.0);
        let (p0, p1) = (self.position_mm[k - 1], self.position_mm[k]);
        let (m0, m1) = (
            self.rotation[k - 1] * Vector3::x() * h,
            self.rotation[k] * Vector3::x() * h,
        );
        let (t2, t3) = (t * t, t * t * t);
        p0 * (2.0 * t3 - 3.0 * t2 + 1.0)
            + m0 * (t3 - 2.0 * t2 + t)
            + p1 * (-2.0 * t3 + 3.0 * t2)
            + m1 * (t3 - t2)
    }
}

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum RodError {
    #[error("shooting did not converge (residual {residual_nmm:.3e} N*mm)")]
    NoConvergence { residual_nmm: f64 },
    #[error("invalid rod: {0}")]
    Invalid(String),
}

fn hat(v: &Vector3<f64>) -> Matrix3<f64> {
    Matrix3::new(0.0, -v.z, v.y, v.z, 0.0, -v.x, -v.y, v.x, 0.0)
}

/// Integration grid: about `steps` uniform steps plus every load boundary
/// and a rest curvature's onset.
fn grid(
    props: &RodProperties,
    loads: &RodLoads,
    rest: Option<&RestCurvature>,
    steps: usize,
) -> Vec<f64> {
    let mut s: Vec<f64> = (0..=steps)
        .map(|k| props.length_mm * k as f64 / steps as f64)
        .collect();
    s.extend(rest.map(|r| r.from_s_mm));
    for p in &loads.points {
        s.push(p.s_mm);
    }
    for p in &loads.patches {
        s.push(p.s0_mm);
        s.push(p.s1_mm);
    }
    s.retain(|x| (0.0..=props.length_mm).contains(x));
    s.sort_by(f64::total_cmp);
    s.dedup_by(|a, b| (*a - *b).abs() < 1e-9);
    s
}

/// A pre-curved distal segment: its rest curvature, constant from
/// `from_s_mm` to the tip, in the material frame (1/mm; components along
/// d1, d2, d3: twist and the two bending curvatures). The elastic moment is
/// K (u - u0).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RestCurvature {
    pub from_s_mm: f64,
    pub u0_per_mm: Vector3<f64>,
}

impl RestCurvature {
    fn at(rest: Option<&RestCurvature>, s: f64) -> Vector3<f64> {
        rest.filter(|r| s >= r.from_s_mm)
            .map_or_else(Vector3::zeros, |r| r.u0_per_mm)
    }
}

struct Integrated {
    position: Vec<Vector3<f64>>,
    rotation: Vec<Matrix3<f64>>,
    moment: Vec<Vector3<f64>>,
}

/// RK4 from the base with moment m0; n(s) is evaluated just inside each
/// step (so a point load at a step boundary acts on the right side), the
/// rest curvature at its middle (its onset is a grid node).
fn integrate(
    props: &RodProperties,
    loads: &RodLoads,
    rest: Option<&RestCurvature>,
    s: &[f64],
    r0: Vector3<f64>,
    rot0: Matrix3<f64>,
    m0: Vector3<f64>,
) -> Integrated {
    let k_inv = Matrix3::from_diagonal(&Vector3::new(
        1.0 / props.gj_nmm2,
        1.0 / props.ei_nmm2,
        1.0 / props.ei_nmm2,
    ));
    let derivative = |rot: &Matrix3<f64>, m: &Vector3<f64>, n: &Vector3<f64>, u0: &Vector3<f64>| {
        let d1 = rot.column(0).into_owned();
        let u = k_inv * (rot.transpose() * m) + u0;
        (d1, rot * hat(&u), -d1.cross(n))
    };
    let mut out = Integrated {
        position: vec![r0],
        rotation: vec![rot0],
        moment: vec![m0],
    };
    let (mut r, mut rot, mut m) = (r0, rot0, m0);
    for w in s.windows(2) {
        let h = w[1] - w[0];
        let mid = 0.5 * (w[0] + w[1]);
        let n = loads.internal_force_n(mid);
        // Patches vary n linearly inside a step: evaluate at the RK nodes.
        let n_at = |x: f64| {
            if loads.patches.is_empty() {
                n
            } else {
                loads.internal_force_n(x)
            }
        };
        let (n0, n1, n2) = (n_at(w[0] + 1e-12 * h), n_at(mid), n_at(w[1] - 1e-12 * h));
        let u0 = RestCurvature::at(rest, mid);
        let (k1r, k1q, k1m) = derivative(&rot, &m, &n0, &u0);
        let (k2r, k2q, k2m) =
            derivative(&(rot + k1q * (0.5 * h)), &(m + k1m * (0.5 * h)), &n1, &u0);
        let (k3r, k3q, k3m) =
            derivative(&(rot + k2q * (0.5 * h)), &(m + k2m * (0.5 * h)), &n1, &u0);
        let (k4r, k4q, k4m) = derivative(&(rot + k3q * h), &(m + k3m * h), &n2, &u0);
        r += (k1r + k2r * 2.0 + k3r * 2.0 + k4r) * (h / 6.0);
        rot += (k1q + k2q * 2.0 + k3q * 2.0 + k4q) * (h / 6.0);
        m += (k1m + k2m * 2.0 + k3m * 2.0 + k4m) * (h / 6.0);
        // Re-orthonormalise: two Bjorck steps towards the nearest rotation
        // (R <- R (3 I - R^T R) / 2, quadratic; an RK4 step leaves R
        // orthogonal to O(h^5)).
        for _ in 0..2 {
            rot = rot * (Matrix3::identity() * 3.0 - rot.transpose() * rot) * 0.5;
        }
        out.position.push(r);
        out.rotation.push(rot);
        out.moment.push(m);
    }
    out
}

/// Solves the clamped rod: base at `base_mm` with orientation `base_rotation`
/// (d1 = first column, the tangent), `steps` integration steps.
pub fn solve_clamped(
    props: &RodProperties,
    base_mm: Vector3<f64>,
    base_rotation: Rotation3<f64>,
    loads: &RodLoads,
    steps: usize,
) -> Result<RodSolution, RodError> {
    solve_clamped_from(props, base_mm, base_rotation, loads, steps, None, None)
}

/// [`solve_clamped`] with the shooting started from `base_moment_guess_nmm`
/// (world frame) when given, else from the straight rod's base moment (a
/// rod solved again under nearly the same loads converges in a step or
/// two), and a pre-curved distal segment `rest` (the moments returned are
/// the elastic ones, K (u - u0)).
pub fn solve_clamped_from(
    props: &RodProperties,
    base_mm: Vector3<f64>,
    base_rotation: Rotation3<f64>,
    loads: &RodLoads,
    steps: usize,
    base_moment_guess_nmm: Option<Vector3<f64>>,
    rest: Option<&RestCurvature>,
) -> Result<RodSolution, RodError> {
    if !(props.length_mm > 0.0 && props.ei_nmm2 > 0.0 && props.gj_nmm2 > 0.0) {
        return Err(RodError::Invalid(format!("{props:?}")));
    }
    for p in &loads.points {
        if !(0.0..=props.length_mm).contains(&p.s_mm) {
            return Err(RodError::Invalid(format!(
                "point load at {} mm outside [0, {}] mm",
                p.s_mm, props.length_mm
            )));
        }
    }
    let s = grid(props, loads, rest, steps);
    let rot0 = *base_rotation.matrix();
    let tolerance = 1e-10 * (props.ei_nmm2 / props.length_mm).max(1.0);
    // Initial guess: the base moment of the undeformed straight rod.
    let straight_moment = |l: &RodLoads| -> Vector3<f64> {
        let d1 = rot0.column(0).into_owned();
        let mut m = l.tip_moment_nmm + (d1 * props.length_mm).cross(&l.tip_force_n);
        for p in &l.points {
            m += (d1 * p.s_mm).cross(&p.force_n);
        }
        for p in &l.patches {
            m += (d1 * (0.5 * (p.s0_mm + p.s1_mm))).cross(&p.total_force_n());
        }
        m
    };
    let residual = |l: &RodLoads, m0: &Vector3<f64>| {
        let out = integrate(props, l, rest, &s, base_mm, rot0, *m0);
        out.moment.last().copied().expect("nodes") - l.tip_moment_nmm
    };
    let newton = |l: &RodLoads, mut m0: Vector3<f64>| -> Option<Vector3<f64>> {
        for _ in 0..30 {
            let g = residual(l, &m0);
            if g.norm() < tolerance {
                return Some(m0);
            }
            let eps = 1e-6 * (m0.norm() + props.ei_nmm2 / props.length_mm);
            let mut jacobian = Matrix3::zeros();
            for k in 0..3 {
                let mut dm = m0;
                dm[k] += eps;
                jacobian.set_column(k, &((residual(l, &dm) - g) / eps));
            }
            let step = jacobian.lu().solve(&(-g))?;
            m0 += step;
            if !m0.iter().all(|x| x.is_finite()) {
                return None;
            }
        }
        (residual(l, &m0).norm() < tolerance * 1e3).then_some(m0)
    };
    // Continuation: full load first; if Newton fails, ramp the load.
    let mut m0 = newton(
        loads,
        base_moment_guess_nmm.unwrap_or_else(|| straight_moment(loads)),
    );
    if m0.is_none() {
        let mut guess = Vector3::zeros();
        let increments = 20;
        for k in 1..=increments {
            let l = loads.scaled(k as f64 / increments as f64);
            match newton(
                &l,
                guess
                    + (straight_moment(&l)
                        - straight_moment(&loads.scaled((k - 1) as f64 / increments as f64))),
            ) {
                Some(m) => guess = m,
                None => {
                    return Err(RodError::NoConvergence {
                        residual_nmm: residual(&l, &guess).norm(),
                    })
                }
            }
        }
        m0 = Some(guess);
    }
    let m0 = m0.expect("solved");
    let out = integrate(props, loads, rest, &s, base_mm, rot0, m0);
    let shooting_residual_nmm =
        (out.moment.last().copied().expect("nodes") - loads.tip_moment_nmm).norm();
    let force_n = s.iter().map(|&x| loads.internal_force_n(x)).collect();
    Ok(RodSolution {
        rotation: out
            .rotation
            .iter()
            .map(|r| Rotation3::from_matrix_unchecked(*r))
            .collect(),
        s_mm: s,
        position_mm: out.position,
        moment_nmm: out.moment,
        force_n,
        shooting_residual_nmm,
    })
}

/// A contact load of fixed magnitude kept normal to the deformed rod at its
/// locus (frictionless contact), starting from `initial_direction`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NormalLoad {
    pub s_mm: f64,
    pub magnitude_n: f64,
    pub initial_direction: Vector3<f64>,
}

/// Solves the clamped rod under `normal` loads that stay normal to the rod
/// where they act, plus the fixed `other` loads: an under-relaxed fixed point
/// (each load turned 30 % of the way to the normal plane per pass; a load
/// kept normal is a follower load, and the plain iteration oscillates at
/// large deflections), until every load is normal to within 1e-4 (cosine).
/// Returns the solution and the loads as they finally act.
pub fn solve_with_normal_loads(
    props: &RodProperties,
    base_mm: Vector3<f64>,
    base_rotation: Rotation3<f64>,
    normal: &[NormalLoad],
    other: &RodLoads,
    steps: usize,
) -> Result<(RodSolution, Vec<PointLoad>), RodError> {
    let mut directions: Vec<Vector3<f64>> = normal
        .iter()
        .map(|l| l.initial_direction.normalize())
        .collect();
    let loads_with = |directions: &[Vector3<f64>]| {
        let mut loads = other.clone();
        loads
            .points
            .extend(normal.iter().zip(directions).map(|(l, d)| PointLoad {
                s_mm: l.s_mm,
                force_n: d * l.magnitude_n,
            }));
        loads
    };
    for _ in 0..300 {
        let loads = loads_with(&directions);
        let rod = solve_clamped(props, base_mm, base_rotation, &loads, steps)?;
        let tangent = |s_mm: f64| {
            let k = rod
                .s_mm
                .partition_point(|&x| x < s_mm - 1e-9)
                .min(rod.s_mm.len() - 1);
            rod.rotation[k] * Vector3::x()
        };
        let mut worst: f64 = 0.0;
        for (load, d) in normal.iter().zip(directions.iter_mut()) {
            let t = tangent(load.s_mm);
            worst = worst.max(t.dot(d).abs());
            let in_plane = *d - t * t.dot(d);
            if in_plane.norm() > 0.0 {
                *d = (*d * 0.7 + in_plane.normalize() * 0.3).normalize();
            }
        }
        if worst < 1e-4 {
            let acting = loads.points[other.points.len()..].to_vec();
            return Ok((rod, acting));
        }
    }
    Err(RodError::NoConvergence {
        residual_nmm: f64::NAN,
    })
}

#[cfg(test)]
mod tests;
