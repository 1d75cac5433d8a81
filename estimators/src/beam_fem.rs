//! The geometrically nonlinear 3D beam FEM that iFEM inverts (thesis
//! Chapter 3: 100 elements, the load applied in 20 increments, Eq. 34).
//! The printed element matrices (Eq. 37-38) are lost from the text
//! (docs/thesis.md), so the element here is a standard geometrically exact one:
//! Simo-Reissner two-node elements with one-point (mid-element) strains,
//! which do not lock in shear.
//!
//! Nodes carry a position x_i and a rotation R_i (columns d1 d2 d3, d1 the
//! director along the rod). For element (a, b) of rest length l0:
//! - curvature-twist kappa = log(R_a^T R_b) / l0 (material frame);
//! - axial-shear strain gamma = R_m^T (x_b - x_a) / l0 - e1, with the
//!   mid-element rotation R_m = R_a exp(phi / 2), phi = log(R_a^T R_b);
//! - energy l0 (gamma^T C_g gamma + kappa^T C_k kappa) / 2,
//!   C_g = diag(EA, GA, GA), C_k = diag(GJ, EI, EI).
//!
//! The element's internal force (the energy's gradient with respect to
//! node displacements and spatial rotation increments R <- exp([t]) R) is
//! analytic, through the SO(3) Jacobians of the logarithm; its tangent is
//! that gradient's derivative (analytic along the displacements, the
//! central difference along the rotations, 12 DOF per element),
//! symmetrised, assembled banded (half-bandwidth 11) and factorised by
//! banded Cholesky. Newton per load increment with a step limit and, when
//! the tangent is not positive definite, a diagonal shift. Loads are dead
//! (fixed in the world): point forces at arc lengths (shared linearly by the
//! two nearest nodes), a tip force and a tip moment. The base node is
//! clamped.
//!
//! Checked against closed-form large deflection (the circular arc under a
//! tip moment, Bisshopp-Drucker's elastica under a tip load) and against the
//! independent shooting solver `rod` in 3D.

use crate::banded::BandedSymmetric;
use nalgebra::{Matrix3, Rotation3, Vector3};

/// Section stiffnesses and discretisation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BeamModel {
    pub length_mm: f64,
    pub elements: usize,
    /// Bending stiffness EI, N*mm^2.
    pub ei_nmm2: f64,
    /// Torsional stiffness GJ, N*mm^2.
    pub gj_nmm2: f64,
    /// Axial stiffness EA and shear stiffness GA, N.
    pub ea_n: f64,
    pub ga_n: f64,
    /// Newton iterations per load increment at most.
    pub newton_iterations: usize,
}

impl BeamModel {
    /// 100 elements (the thesis), GJ = EI / (1 + nu) with nu = 0.395, and a
    /// thin tube's axial and shear stiffnesses for a catheter of about 2 mm:
    /// EA = EI A / I with I / A = (OD^2 + ID^2) / 16 = 0.5 mm^2 (the RunWay
    /// 6Fr: 1432 N against E A = 1447 N), GA = EA / (2 (1 + nu)) / 2 (thin-
    /// tube shear coefficient 1/2). Under 0.5 N the catheter stretches by
    /// 3e-4: it is nearly inextensible, as the other models assume.
    pub fn new(length_mm: f64, ei_nmm2: f64) -> BeamModel {
        let ea = 2.0 * ei_nmm2;
        BeamModel {
            length_mm,
            elements: 100,
            ei_nmm2,
            gj_nmm2: ei_nmm2 / 1.395,
            ea_n: ea,
            ga_n: ea / (2.0 * 1.395) / 2.0,
            newton_iterations: 40,
        }
    }

    fn element_length(&self) -> f64 {
        self.length_mm / self.elements as f64
    }
}

/// Dead loads on the beam (world frame).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct BeamLoads {
    /// (arc length mm, force N).
    pub points: Vec<(f64, Vector3<f64>)>,
    pub tip_force_n: Vector3<f64>,
    pub tip_moment_nmm: Vector3<f64>,
}

/// A solved beam.
#[derive(Debug, Clone)]
pub struct BeamSolution {
    pub position_mm: Vec<Vector3<f64>>,
    pub rotation: Vec<Matrix3<f64>>,
    /// Newton iterations over all increments.
    pub iterations: usize,
    /// Norm of the out-of-balance force at the end, N (and N*mm).
    pub residual: f64,
    /// The last tangent's factor (for sensitivities), DOFs node-major,
    /// 6 per free node: displacement then rotation.
    tangent: Option<BandedSymmetric>,
}

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum FemError {
    #[error("invalid beam: {0}")]
    Invalid(String),
    #[error("no equilibrium at load step {step} (residual {residual:.3e})")]
    Diverged { step: usize, residual: f64 },
}

pub(crate) fn skew(v: &Vector3<f64>) -> Matrix3<f64> {
    Matrix3::new(0.0, -v.z, v.y, v.z, 0.0, -v.x, -v.y, v.x, 0.0)
}

pub(crate) fn exp_so3(v: &Vector3<f64>) -> Matrix3<f64> {
    *Rotation3::new(*v).matrix()
}

/// The rotation vector of `r`, robust where the trace rounds past 3 (an
/// arccos of the trace would give NaN there): theta = atan2(|w|, (tr - 1)/2)
/// with w the axial vector of the skew part; valid below pi, far beyond an
/// element's relative rotation.
fn log_so3(r: &Matrix3<f64>) -> Vector3<f64> {
    let w = Vector3::new(
        r[(2, 1)] - r[(1, 2)],
        r[(0, 2)] - r[(2, 0)],
        r[(1, 0)] - r[(0, 1)],
    ) * 0.5;
    let s = w.norm();
    let c = (r.trace() - 1.0) * 0.5;
    let theta = s.atan2(c);
    if s < 1e-12 {
        w
    } else {
        w * (theta / s)
    }
}

/// The maps of an element's relative rotation phi that its gradient needs,
/// from one sine and cosine of |phi|/2: exp(phi/2) (Rodrigues), the right
/// Jacobian of SO(3) at phi/2, and the inverse right Jacobian at phi, whose
/// [phi]^2 coefficient 1/t^2 - (1 + cos t)/(2 t sin t) is
/// 1/t^2 - cot(t/2)/(2 t).
fn half_angle_maps(phi: &Vector3<f64>) -> (Matrix3<f64>, Matrix3<f64>, Matrix3<f64>) {
    let t = phi.norm();
    let h = 0.5 * t;
    let k = skew(phi);
    let k2 = k * k;
    // exp(u) = I + s_u [u] + a_u [u]^2, J_r(u) = I - a_u [u] + b_u [u]^2 at
    // u = phi/2 ([u] = K/2), and the J_r^-1(phi) coefficient c.
    let (s_u, a_u, b_u, c) = if t < 1e-4 {
        let h2 = h * h;
        (
            1.0 - h2 / 6.0,
            0.5 - h2 / 24.0,
            1.0 / 6.0 - h2 / 120.0,
            1.0 / 12.0 + t * t / 720.0,
        )
    } else {
        let (sh, ch) = h.sin_cos();
        (
            sh / h,
            (1.0 - ch) / (h * h),
            (h - sh) / (h * h * h),
            1.0 / (t * t) - ch / (sh * 2.0 * t),
        )
    };
    let identity = Matrix3::identity();
    let exp_half = identity + k * (0.5 * s_u) + k2 * (0.25 * a_u);
    let jr_half = identity - k * (0.5 * a_u) + k2 * (0.25 * b_u);
    let jr_inv = identity + k * 0.5 + k2 * c;
    (exp_half, jr_half, jr_inv)
}

/// exp([d]) for a finite-difference increment (|d| about 1e-6): to second
/// order, exact to rounding there.
fn exp_so3_small(d: &Vector3<f64>) -> Matrix3<f64> {
    let k = skew(d);
    Matrix3::identity() + k + k * k * 0.5
}

/// One element's state.
#[derive(Clone, Copy)]
struct Element<'a> {
    model: &'a BeamModel,
    xa: Vector3<f64>,
    xb: Vector3<f64>,
    ra: Matrix3<f64>,
    rb: Matrix3<f64>,
}

impl Element<'_> {
    fn strains(&self) -> (Vector3<f64>, Vector3<f64>, Matrix3<f64>) {
        let l0 = self.model.element_length();
        let phi = log_so3(&(self.ra.transpose() * self.rb));
        let rm = self.ra * exp_so3(&(phi * 0.5));
        let gamma = rm.transpose() * (self.xb - self.xa) / l0 - Vector3::x();
        (phi, gamma, rm)
    }

    /// The state the gradient and its derivative share: phi, w =
    /// R_m^T (x_b - x_a) / l0 (gamma = w - e1), R_m, and the maps of
    /// [`half_angle_maps`].
    fn kinematics(&self) -> Kinematics {
        let l0 = self.model.element_length();
        let phi = log_so3(&(self.ra.transpose() * self.rb));
        let (exp_half, jr_half, jr_inv) = half_angle_maps(&phi);
        let rm = self.ra * exp_half;
        let w = rm.transpose() * (self.xb - self.xa) / l0;
        Kinematics {
            phi,
            w,
            rm,
            exp_half,
            jr_half,
            jr_inv,
        }
    }

    fn stiffness(&self) -> (Vector3<f64>, Vector3<f64>) {
        let m = self.model;
        (
            Vector3::new(m.ea_n, m.ga_n, m.ga_n),
            Vector3::new(m.gj_nmm2, m.ei_nmm2, m.ei_nmm2),
        )
    }

    fn energy(&self) -> f64 {
        let l0 = self.model.element_length();
        let (phi, gamma, _) = self.strains();
        let kappa = phi / l0;
        let (cg, ck) = self.stiffness();
        0.5 * l0 * (gamma.component_mul(&cg).dot(&gamma) + kappa.component_mul(&ck).dot(&kappa))
    }

    /// Gradient: (x_a, theta_a, x_b, theta_b) with spatial rotation
    /// increments.
    fn gradient(&self) -> [Vector3<f64>; 4] {
        let l0 = self.model.element_length();
        let kin = self.kinematics();
        let (cg, ck) = self.stiffness();
        let g_gamma = (kin.w - Vector3::x()).component_mul(&cg) * l0;
        let g_phi = (kin.phi / l0).component_mul(&ck);
        // d gamma = [w] d psi + R_m^T dv / l0, so the psi coefficient is
        // [w]^T g_gamma.
        let h_psi = skew(&kin.w).transpose() * g_gamma;
        // d psi = R(-phi/2) A + J_r(phi/2) d phi / 2;
        // d phi = J_r^-1(phi) B - J_r^-1(phi)^T A.
        let c_phi = g_phi + kin.jr_half.transpose() * h_psi * 0.5;
        let coef_a = kin.exp_half * h_psi - kin.jr_inv * c_phi;
        let coef_b = kin.jr_inv.transpose() * c_phi;
        let f_xb = kin.rm * g_gamma / l0;
        [-f_xb, self.ra * coef_a, f_xb, self.rb * coef_b]
    }

    /// The gradient's derivative (rows as [`Element::gradient`], flattened)
    /// along each of the 12 DOFs (x_a, theta_a, x_b, theta_b), column j
    /// the derivative along DOF j. Along x_b it is analytic (phi and R_m do
    /// not move; with P = R_m^T / l0 and g = C_g gamma l0: d f_xb =
    /// R_m C_g R_m^T / l0, d h_psi = (-[w] C_g R_m^T + [g] P) dx_b, and
    /// c_phi, coef_a, coef_b linear in h_psi), x_a its negative; along the
    /// rotations it is the central difference of the analytic gradient.
    fn gradient_derivative(&self) -> [[f64; 12]; 12] {
        let l0 = self.model.element_length();
        let kin = self.kinematics();
        let (cg, _) = self.stiffness();
        let g_gamma = (kin.w - Vector3::x()).component_mul(&cg) * l0;
        let cg_rmt = Matrix3::from_diagonal(&cg) * kin.rm.transpose();
        let d_fxb = kin.rm * cg_rmt / l0;
        let d_hpsi = -skew(&kin.w) * cg_rmt + skew(&g_gamma) * kin.rm.transpose() / l0;
        let d_cphi = kin.jr_half.transpose() * d_hpsi * 0.5;
        let d_coef_a = self.ra * (kin.exp_half * d_hpsi - kin.jr_inv * d_cphi);
        let d_coef_b = self.rb * kin.jr_inv.transpose() * d_cphi;
        let blocks = [-d_fxb, d_coef_a, d_fxb, d_coef_b];
        let mut column = [[0.0; 12]; 12];
        for c in 0..3 {
            for (q, block) in blocks.iter().enumerate() {
                for r in 0..3 {
                    // Along x_b (DOF 6 + c), and x_a (DOF c) negated.
                    column[6 + c][3 * q + r] = block[(r, c)];
                    column[c][3 * q + r] = -block[(r, c)];
                }
            }
        }
        let h = 1e-6;
        for node in 0..2 {
            for c in 0..3 {
                let perturbed = |sign: f64| {
                    let mut el = *self;
                    let mut d = Vector3::zeros();
                    d[c] = sign * h;
                    if node == 0 {
                        el.ra = exp_so3_small(&d) * el.ra;
                    } else {
                        el.rb = exp_so3_small(&d) * el.rb;
                    }
                    el.gradient()
                };
                let (plus, minus) = (perturbed(1.0), perturbed(-1.0));
                let j = 6 * node + 3 + c;
                for q in 0..4 {
                    for r in 0..3 {
                        column[j][3 * q + r] = (plus[q][r] - minus[q][r]) / (2.0 * h);
                    }
                }
            }
        }
        column
    }
}

/// See [`Element::kinematics`].
struct Kinematics {
    phi: Vector3<f64>,
    w: Vector3<f64>,
    rm: Matrix3<f64>,
    exp_half: Matrix3<f64>,
    jr_half: Matrix3<f64>,
    jr_inv: Matrix3<f64>,
}

/// The nodes' state and the solver.
struct Beam<'a> {
    model: &'a BeamModel,
    x: Vec<Vector3<f64>>,
    r: Vec<Matrix3<f64>>,
    /// External nodal forces and the tip moment at full load.
    f_ext: Vec<Vector3<f64>>,
    m_tip: Vector3<f64>,
}

const DOF: usize = 6;

impl Beam<'_> {
    fn element(&self, e: usize) -> Element<'_> {
        Element {
            model: self.model,
            xa: self.x[e],
            xb: self.x[e + 1],
            ra: self.r[e],
            rb: self.r[e + 1],
        }
    }

    fn free(&self) -> usize {
        (self.x.len() - 1) * DOF
    }

    /// Out-of-balance forces at load factor `lambda` (free DOFs).
    fn residual(&self, lambda: f64) -> Vec<f64> {
        let n = self.x.len();
        let mut r = vec![0.0; self.free()];
        let mut add = |node: usize, k: usize, v: &Vector3<f64>| {
            if node > 0 {
                let base = (node - 1) * DOF + 3 * k;
                for c in 0..3 {
                    r[base + c] += v[c];
                }
            }
        };
        for e in 0..n - 1 {
            let g = self.element(e).gradient();
            add(e, 0, &g[0]);
            add(e, 1, &g[1]);
            add(e + 1, 0, &g[2]);
            add(e + 1, 1, &g[3]);
        }
        for (node, f) in self.f_ext.iter().enumerate() {
            add(node, 0, &(-f * lambda));
        }
        add(n - 1, 1, &(-self.m_tip * lambda));
        r
    }

    /// The tangent from each element's gradient derivative (analytic along
    /// the displacements, central differences of the analytic gradient along
    /// the rotations: forward differences, half the cost, stall Newton near
    /// 1e-5 N on strongly bent beams), symmetrised.
    fn tangent(&self) -> BandedSymmetric {
        let n = self.x.len();
        let mut k = BandedSymmetric::zeros(self.free(), 2 * DOF - 1);
        for e in 0..n - 1 {
            let column = self.element(e).gradient_derivative();
            for i in 0..12 {
                for j in 0..=i {
                    let (ni, nj) = (e + i / 6, e + j / 6);
                    if ni == 0 || nj == 0 {
                        continue;
                    }
                    let gi = (ni - 1) * DOF + i % 6;
                    let gj = (nj - 1) * DOF + j % 6;
                    let v = 0.5 * (column[j][i] + column[i][j]);
                    k.set(gi, gj, k.get(gi, gj) + v);
                }
            }
        }
        k
    }

    /// The tangent's Cholesky factor, shifted on the diagonal as little as
    /// makes it positive definite.
    fn factored_tangent(&self) -> Option<BandedSymmetric> {
        let k = self.tangent();
        let mut shift = 0.0;
        for _ in 0..16 {
            let mut trial = k.clone();
            trial.add_diagonal(shift);
            if let Some(l) = trial.cholesky() {
                return Some(l);
            }
            shift = if shift == 0.0 {
                1e-6 * self.model.ei_nmm2
            } else {
                shift * 10.0
            };
        }
        None
    }

    fn apply(&mut self, step: &[f64], scale: f64) {
        for node in 1..self.x.len() {
            let b = (node - 1) * DOF;
            let dx = Vector3::new(step[b], step[b + 1], step[b + 2]) * scale;
            let dr = Vector3::new(step[b + 3], step[b + 4], step[b + 5]) * scale;
            self.x[node] += dx;
            self.r[node] = exp_so3(&dr) * self.r[node];
        }
    }

    /// Newton to equilibrium at `lambda`; returns (iterations, residual,
    /// last factor).
    /// Newton to equilibrium at `lambda`, modified: a tangent factor is
    /// kept while it converges (the residual falls below a quarter per
    /// iteration) and refreshed when it does not. Returns (iterations,
    /// residual, the factor in use).
    fn equilibrate(
        &mut self,
        lambda: f64,
        scale: f64,
        mut factor: Option<BandedSymmetric>,
    ) -> (usize, f64, Option<BandedSymmetric>) {
        let mut norm = f64::INFINITY;
        let most = self.model.newton_iterations.max(1);
        for it in 0..most {
            let r = self.residual(lambda);
            let previous = norm;
            norm = r.iter().map(|v| v * v).sum::<f64>().sqrt();
            if norm < 1e-9 * scale || !norm.is_finite() {
                return (it, norm, factor);
            }
            if factor.is_none() || norm > 0.25 * previous {
                factor = self.factored_tangent();
            }
            let Some(l) = factor.as_ref() else {
                return (it, f64::INFINITY, None);
            };
            let minus_r: Vec<f64> = r.iter().map(|v| -v).collect();
            let step = l.cholesky_solve(&minus_r);
            // Limit a step to 0.3 rad of rotation and a tenth of the length.
            let mut largest_rot: f64 = 0.0;
            let mut largest_x: f64 = 0.0;
            for node in 0..self.x.len() - 1 {
                let b = node * DOF;
                largest_x = largest_x.max(Vector3::new(step[b], step[b + 1], step[b + 2]).norm());
                largest_rot =
                    largest_rot.max(Vector3::new(step[b + 3], step[b + 4], step[b + 5]).norm());
            }
            let limit = (0.3 / largest_rot.max(1e-300))
                .min(0.1 * self.model.length_mm / largest_x.max(1e-300))
                .min(1.0);
            self.apply(&step, limit);
        }
        (most, norm, factor)
    }
}

/// Solves the clamped beam: base at `base_mm` with orientation
/// `base_rotation` (d1 = first column), the loads applied in `increments`
/// equal steps. `start` warm-starts from an earlier solution of the same
/// model (one increment is then usually enough).
pub fn solve(
    model: &BeamModel,
    base_mm: Vector3<f64>,
    base_rotation: &Matrix3<f64>,
    loads: &BeamLoads,
    increments: usize,
    start: Option<&BeamSolution>,
) -> Result<BeamSolution, FemError> {
    solve_inner(
        model,
        base_mm,
        base_rotation,
        loads,
        increments,
        start,
        false,
    )
}

/// [`solve`], with the tangent factorised afresh at the equilibrium, so
/// that [`BeamSolution::position_sensitivity`] is the exact linear response
/// (after `solve` the factor may be one a modified-Newton step reused).
pub fn solve_with_tangent(
    model: &BeamModel,
    base_mm: Vector3<f64>,
    base_rotation: &Matrix3<f64>,
    loads: &BeamLoads,
    increments: usize,
    start: Option<&BeamSolution>,
) -> Result<BeamSolution, FemError> {
    solve_inner(
        model,
        base_mm,
        base_rotation,
        loads,
        increments,
        start,
        true,
    )
}

fn solve_inner(
    model: &BeamModel,
    base_mm: Vector3<f64>,
    base_rotation: &Matrix3<f64>,
    loads: &BeamLoads,
    increments: usize,
    start: Option<&BeamSolution>,
    fresh_tangent: bool,
) -> Result<BeamSolution, FemError> {
    if !(model.length_mm > 0.0 && model.ei_nmm2 > 0.0 && model.gj_nmm2 > 0.0 && model.elements >= 2)
    {
        return Err(FemError::Invalid(format!("{model:?}")));
    }
    let n = model.elements + 1;
    let l0 = model.element_length();
    let d1 = base_rotation.column(0).into_owned();
    let (x, r) = match start {
        Some(s) if s.position_mm.len() == n => (s.position_mm.clone(), s.rotation.clone()),
        _ => (
            (0..n).map(|i| base_mm + d1 * (i as f64 * l0)).collect(),
            vec![*base_rotation; n],
        ),
    };
    let mut f_ext = vec![Vector3::zeros(); n];
    for (s, f) in &loads.points {
        if !(0.0..=model.length_mm).contains(s) {
            return Err(FemError::Invalid(format!(
                "point load at {s} mm outside the beam (0-{} mm)",
                model.length_mm
            )));
        }
        let u = s / l0;
        let i = (u.floor() as usize).min(n - 2);
        let t = u - i as f64;
        f_ext[i] += f * (1.0 - t);
        f_ext[i + 1] += f * t;
    }
    f_ext[n - 1] += loads.tip_force_n;
    let mut beam = Beam {
        model,
        x,
        r,
        f_ext,
        m_tip: loads.tip_moment_nmm,
    };
    let scale = (model.ei_nmm2 / model.length_mm).max(1e-12);
    let steps = increments.max(1);
    let mut iterations = 0;
    let mut last = (
        0,
        0.0,
        start
            .filter(|s| s.position_mm.len() == n)
            .and_then(|s| s.tangent.clone()),
    );
    for k in 1..=steps {
        let lambda = k as f64 / steps as f64;
        last = beam.equilibrate(lambda, scale, last.2.take());
        iterations += last.0;
        if last.1.is_nan() || last.1 >= 1e-6 * scale {
            return Err(FemError::Diverged {
                step: k,
                residual: last.1,
            });
        }
    }
    // At equilibrium already (no Newton step was needed): factor the
    // tangent there, for the sensitivities.
    let tangent = if fresh_tangent {
        beam.factored_tangent()
    } else {
        last.2.or_else(|| beam.factored_tangent())
    };
    Ok(BeamSolution {
        position_mm: beam.x,
        rotation: beam.r,
        iterations,
        residual: last.1,
        tangent,
    })
}

impl BeamSolution {
    /// Sensitivity of the node positions to a unit nodal force pattern
    /// `forces` (world frame, per node): the linear response K^-1 f about
    /// this equilibrium, mm per N (exact after [`solve_with_tangent`], with
    /// the last factor used otherwise). None without a factorised tangent.
    pub fn position_sensitivity(&self, forces: &[Vector3<f64>]) -> Option<Vec<Vector3<f64>>> {
        let l = self.tangent.as_ref()?;
        let n = self.position_mm.len();
        let mut rhs = vec![0.0; (n - 1) * DOF];
        for (node, f) in forces.iter().enumerate().skip(1).take(n - 1) {
            for c in 0..3 {
                rhs[(node - 1) * DOF + c] = f[c];
            }
        }
        let dq = l.cholesky_solve(&rhs);
        let mut out = vec![Vector3::zeros(); n];
        for node in 1..n {
            let b = (node - 1) * DOF;
            out[node] = Vector3::new(dq[b], dq[b + 1], dq[b + 2]);
        }
        Some(out)
    }

    /// Total elastic energy, N*mm (for checks).
    pub fn energy_nmm(&self, model: &BeamModel) -> f64 {
        (0..self.position_mm.len() - 1)
            .map(|e| {
                Element {
                    model,
                    xa: self.position_mm[e],
                    xb: self.position_mm[e + 1],
                    ra: self.rotation[e],
                    rb: self.rotation[e + 1],
                }
                .energy()
            })
            .sum()
    }
}

#[cfg(test)]
mod tests;
