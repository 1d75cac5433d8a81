//! `ifem`: iFEM (thesis Chapter 3) with a real-time inverse solver around
//! the same forward model.
//!
//! 1. Localise: the force indicator Omega(s) = d^2/ds^2 (kappa^2) (Eq. 31)
//!    of the fitted centerline; a concentrated load puts a kink in kappa,
//!    so |Omega| peaks there. Candidate loci are its strongest local maxima
//!    over s > 0.1 (where the fit is reliable) at least `min_separation`
//!    apart, plus the tip.
//! 2. Forward model: the geometrically nonlinear beam FEM (`beam_fem`, 100
//!    elements) clamped at the port in the fitted port frame, the
//!    candidates' normal forces as dead point loads.
//! 3. Inverse (ours, docs/thesis.md: the published particle swarm costs seconds
//!    per frame): Gauss-Newton on the force components, the misfit the FEM
//!    node positions against the fitted centerline at the same arc lengths.
//!    The Jacobian is the FEM's linear response to each load pattern about
//!    the current equilibrium (back-substitutions with the tangent's
//!    factor), each FEM solve warm-started from the last, so one iteration
//!    costs about one Newton solve. Candidates whose force stays below
//!    0.01 N are dropped and the rest refitted.
//!
//! Friction (`IfemOptions::friction`, `estimate::friction`): each locus
//! carries its kinetic friction -signed_mu |f_n| d1 as a dead load with its
//! normal force, and the Jacobian its derivative; a trial step whose
//! equilibrium takes more than [`TRIAL_NEWTON_ITERATIONS`] Newton
//! iterations from the current one ends the search (compressive friction
//! brings the beam near its buckling load, where shorter steps do not
//! settle either).
//!
//! The moment-balance residual of the result is reported (N*mm, as for the
//! other methods); the uncertainty comes from the position misfit through
//! the Gauss-Newton normal equations, plus EI's.

use super::friction::{Friction, FrictionPoint as Locus};
use super::moment_balance::{
    effective_samples, point_load_columns, summarize, Balance, FittedLoads, Station,
    MIN_CONTACT_FORCE_N,
};
use super::{Contact, ForceEstimate};
use crate::beam_fem::{self, BeamLoads, BeamModel, BeamSolution};
use crate::shape::Shape;
use nalgebra::{DMatrix, DVector, Matrix3, Vector3};

/// Newton iterations a Gauss-Newton trial may take from the current
/// equilibrium when the loci carry friction.
const TRIAL_NEWTON_ITERATIONS: usize = 10;

/// Settings of [`estimate`].
#[derive(Debug, Clone, PartialEq)]
pub struct IfemOptions {
    pub ei_nmm2: f64,
    pub ei_rel_uncertainty: f64,
    /// FEM elements (the thesis: 100).
    pub elements: usize,
    /// Candidate loci from the force indicator, besides the tip.
    pub candidates: usize,
    pub s_min: f64,
    /// Smallest distance between two candidates, in s.
    pub min_separation: f64,
    /// Gauss-Newton iterations at most.
    pub iterations: usize,
    /// A known tip moment (steerable catheters), N*mm, world frame.
    pub tip_moment_nmm: Option<Vector3<f64>>,
    /// Kinetic friction along the material velocity (needs the previous
    /// frame); None: frictionless contacts.
    pub friction: Option<Friction>,
}

impl IfemOptions {
    pub fn new(ei_nmm2: f64, ei_rel_uncertainty: f64) -> IfemOptions {
        IfemOptions {
            ei_nmm2,
            ei_rel_uncertainty,
            elements: 100,
            candidates: 5,
            s_min: 0.1,
            min_separation: 0.1,
            iterations: 8,
            tip_moment_nmm: None,
            friction: None,
        }
    }
}

/// Omega(s) = d^2/ds^2 kappa^2 on `n` samples (central differences in s,
/// per mm^4).
pub fn force_indicator(shape: &Shape, n: usize) -> Vec<(f64, f64)> {
    let length = shape.length_mm();
    let h = 1.0 / (n - 1) as f64;
    let k2: Vec<f64> = (0..n)
        .map(|i| shape.sample(i as f64 * h).curvature_per_mm.powi(2))
        .collect();
    (1..n - 1)
        .map(|i| {
            let d2 = (k2[i + 1] - 2.0 * k2[i] + k2[i - 1]) / (h * length).powi(2);
            (i as f64 * h, d2)
        })
        .collect()
}

/// The strongest local maxima of |Omega| above `s_min`, `separation` apart.
fn candidate_loci(shape: &Shape, options: &IfemOptions) -> Vec<f64> {
    let omega = force_indicator(shape, 201);
    let mut peaks: Vec<(f64, f64)> = omega
        .windows(3)
        .filter(|w| {
            w[1].0 > 1.5 * options.s_min
                && w[1].1.abs() >= w[0].1.abs()
                && w[1].1.abs() >= w[2].1.abs()
        })
        .map(|w| (w[1].0, w[1].1.abs()))
        .collect();
    peaks.sort_by(|a, b| b.1.total_cmp(&a.1));
    let mut loci = vec![1.0];
    for (s, _) in peaks {
        if loci.len() > options.candidates {
            break;
        }
        if loci.iter().all(|l| (l - s).abs() >= options.min_separation) {
            loci.push(s);
        }
    }
    // Omega is a fourth derivative of the measured points: under stereo
    // noise its peaks miss loads. A coarse grid where it found none keeps
    // every stretch of the rod a candidate; the selection below decides.
    let mut s = 2.0 * options.s_min;
    while s < 1.0 - 0.5 * options.min_separation {
        if loci
            .iter()
            .all(|l| (l - s).abs() >= 0.5 * options.min_separation)
        {
            loci.push(s);
        }
        s += options.min_separation;
    }
    loci.sort_by(f64::total_cmp);
    loci
}

struct Inverse<'a> {
    model: BeamModel,
    base: Vector3<f64>,
    base_rotation: Matrix3<f64>,
    /// Fitted centerline at the FEM nodes' arc lengths.
    target: Vec<Vector3<f64>>,
    /// Each candidate load's locus, normal-plane axes and friction: the FEM
    /// carries -signed_mu |f_n| tangent there with the normal force f_n (a
    /// dead load).
    loci: Vec<Locus>,
    tip_moment: Vector3<f64>,
    shape: &'a Shape,
}

impl Inverse<'_> {
    fn loads(&self, p: &DVector<f64>) -> BeamLoads {
        let mut loads = BeamLoads {
            tip_moment_nmm: self.tip_moment,
            ..BeamLoads::default()
        };
        for (k, locus) in self.loci.iter().enumerate() {
            let f = locus.force_n(p[2 * k], p[2 * k + 1]);
            loads.points.push((
                (locus.s * self.model.length_mm).min(self.model.length_mm),
                f,
            ));
        }
        loads
    }

    /// Nodal force pattern of parameter `j`: the derivative of the loads
    /// with respect to it at `p` (its normal direction, and the friction's
    /// change with |f_n|).
    fn pattern(&self, j: usize, p: &DVector<f64>) -> Vec<Vector3<f64>> {
        let n = self.model.elements + 1;
        let mut f = vec![Vector3::zeros(); n];
        let (k, c) = (j / 2, j % 2);
        let locus = &self.loci[k];
        let magnitude = p[2 * k].hypot(p[2 * k + 1]);
        let mut d = locus.normal_axes[c];
        if magnitude > 1e-12 {
            d -= locus.tangent * (locus.signed_mu * p[j] / magnitude);
        }
        let u = locus.s * self.model.elements as f64;
        let i = (u.floor() as usize).min(n - 2);
        let t = u - i as f64;
        f[i] += d * (1.0 - t);
        f[i + 1] += d * t;
        f
    }

    fn misfit(&self, sol: &BeamSolution) -> DVector<f64> {
        DVector::from_iterator(
            3 * self.target.len(),
            sol.position_mm.iter().zip(&self.target).flat_map(|(x, t)| {
                let d = x - t;
                [d.x, d.y, d.z]
            }),
        )
    }

    fn solve(
        &self,
        p: &DVector<f64>,
        start: Option<&BeamSolution>,
        steps: usize,
    ) -> Option<BeamSolution> {
        beam_fem::solve(
            &self.model,
            self.base,
            &self.base_rotation,
            &self.loads(p),
            steps,
            start,
        )
        .ok()
    }

    /// Whether any locus carries friction.
    fn with_friction(&self) -> bool {
        self.loci.iter().any(|l| l.signed_mu != 0.0)
    }

    /// A Gauss-Newton trial from the current equilibrium. With friction, a
    /// step whose equilibrium takes more than a few Newton iterations from
    /// there fails instead of being waited on (the beam near its buckling
    /// load under compressive friction; the search then ends);
    /// frictionless, large deflections may take the model's full count
    /// (Table 3.3's 500 mm rods).
    fn trial_solve(&self, p: &DVector<f64>, start: &BeamSolution) -> Option<BeamSolution> {
        let model = BeamModel {
            newton_iterations: if self.with_friction() {
                TRIAL_NEWTON_ITERATIONS
            } else {
                self.model.newton_iterations
            },
            ..self.model
        };
        beam_fem::solve(
            &model,
            self.base,
            &self.base_rotation,
            &self.loads(p),
            1,
            Some(start),
        )
        .ok()
    }

    /// The moment balance's least-squares forces at these loci (the start
    /// of Gauss-Newton: from zero force the first linearisation is the
    /// straight beam, far from a large deflection).
    fn balance_start(&self, balance: &Balance) -> DVector<f64> {
        let m = 2 * self.loci.len();
        let mut a = DMatrix::zeros(balance.rows(), m);
        for (k, locus) in self.loci.iter().enumerate() {
            let block = point_load_columns(balance, &Station::at(self.shape, locus.s));
            a.set_column(2 * k, &block.column(0));
            a.set_column(2 * k + 1, &block.column(1));
        }
        let at = a.transpose();
        let mut normal = &at * &a;
        let ridge = 1e-9 * normal.trace().max(1e-300) / m as f64;
        for i in 0..m {
            normal[(i, i)] += ridge;
        }
        normal
            .cholesky()
            .map(|ch| ch.solve(&(&at * &balance.rhs)))
            .unwrap_or_else(|| DVector::zeros(m))
    }

    /// Gauss-Newton from the balance's forces: (p, solution, J, RSS mm^2).
    fn fit(
        &self,
        balance: &Balance,
        iterations: usize,
    ) -> Option<(DVector<f64>, BeamSolution, DMatrix<f64>, f64)> {
        let m = 2 * self.loci.len();
        let mut p = self.balance_start(balance);
        let mut sol = self.solve(&p, None, 3).or_else(|| {
            p = DVector::zeros(m);
            self.solve(&p, None, 1)
        })?;
        let mut r = self.misfit(&sol);
        let mut rss = r.norm_squared();
        let mut jac = DMatrix::zeros(r.len(), m);
        for _ in 0..iterations {
            for j in 0..m {
                let sens = sol.position_sensitivity(&self.pattern(j, &p))?;
                for (node, v) in sens.iter().enumerate() {
                    for c in 0..3 {
                        jac[(3 * node + c, j)] = v[c];
                    }
                }
            }
            let jt = jac.transpose();
            let mut normal = &jt * &jac;
            // A whisper of ridge: neighbouring candidates are nearly
            // collinear before the selection drops one of them.
            let ridge = 1e-9 * normal.trace() / m as f64;
            for i in 0..m {
                normal[(i, i)] += ridge;
            }
            let step = normal.cholesky()?.solve(&(-&jt * &r));
            // Backtrack if the full step does not lower the misfit.
            let mut scale = 1.0;
            let mut accepted = None;
            for _ in 0..6 {
                let trial = &p + &step * scale;
                match self.trial_solve(&trial, &sol) {
                    Some(s) => {
                        let rt = self.misfit(&s);
                        if rt.norm_squared() < rss {
                            accepted = Some((trial, s, rt));
                            break;
                        }
                    }
                    // With friction a step whose equilibrium does not settle
                    // leaves the current one near a buckling load, where the
                    // shorter steps do not settle either.
                    None if self.with_friction() => break,
                    None => {}
                }
                scale *= 0.5;
            }
            let Some((trial, s, rt)) = accepted else {
                break;
            };
            let gain = rss - rt.norm_squared();
            p = trial;
            sol = s;
            r = rt;
            rss = r.norm_squared();
            if gain < 1e-10 * (1.0 + rss) {
                break;
            }
        }
        Some((p, sol, jac, rss))
    }
}

/// Estimates the contact forces of one fitted frame.
pub fn estimate(shape: &Shape, options: &IfemOptions) -> ForceEstimate {
    let length = shape.length_mm();
    let port = shape.sample(0.0);
    let model = BeamModel {
        elements: options.elements.max(4),
        ..BeamModel::new(length, options.ei_nmm2)
    };
    let n = model.elements + 1;
    let target = (0..n)
        .map(|i| shape.sample(i as f64 / (n - 1) as f64).position_mm)
        .collect();
    let tip_moment = options.tip_moment_nmm.unwrap_or_else(Vector3::zeros);
    let mut inverse = Inverse {
        model,
        base: port.position_mm,
        base_rotation: Matrix3::from_columns(&[port.frame.d1, port.frame.d2, port.frame.d3]),
        target,
        loci: Vec::new(),
        tip_moment,
        shape,
    };
    let locus = |s: f64| Locus::at(shape, s, options.friction.as_ref());
    // Fit every candidate, then drop candidates while the Bayesian
    // information criterion of the position misfit improves (in the
    // Gauss-Newton linearisation about the full fit), then refit the rest.
    let balance = Balance::measure(shape, options.ei_nmm2, &tip_moment, options.s_min, 0.95, 60);
    let mut loci = candidate_loci(shape, options);
    inverse.loci = loci.iter().map(|s| locus(*s)).collect();
    let n_eff = 1.5 * effective_samples(shape);
    if let Some((p, _, jac, rss)) = inverse.fit(&balance, options.iterations) {
        let rows = jac.nrows() as f64;
        let scale = rows / n_eff;
        // Misfit of p' in the linearisation: |J p' - y|^2 + const.
        let r0 = rss;
        let y = &jac * &p;
        let linear_rss = |keep: &[usize]| -> f64 {
            if keep.is_empty() {
                return y.norm_squared() + r0;
            }
            let a = DMatrix::from_fn(jac.nrows(), 2 * keep.len(), |r, c| {
                jac[(r, 2 * keep[c / 2] + c % 2)]
            });
            let at = a.transpose();
            match (&at * &a).cholesky() {
                Some(ch) => {
                    let x = ch.solve(&(&at * &y));
                    (&a * x - &y).norm_squared() + r0
                }
                None => f64::INFINITY,
            }
        };
        let criterion = |rss: f64, k: usize| {
            n_eff * (rss.max(1e-300) / scale / n_eff).ln() + (3 * k) as f64 * n_eff.ln()
        };
        let mut keep: Vec<usize> = (0..loci.len()).collect();
        let mut best = criterion(linear_rss(&keep), keep.len());
        while keep.len() > 1 {
            let (drop, b) = (0..keep.len())
                .map(|k| {
                    let mut trial = keep.clone();
                    trial.remove(k);
                    (k, criterion(linear_rss(&trial), trial.len()))
                })
                .min_by(|a, b| a.1.total_cmp(&b.1))
                .expect("candidates");
            if b >= best {
                break;
            }
            best = b;
            keep.remove(drop);
        }
        loci = keep.iter().map(|&k| loci[k]).collect();
    }
    let mut fitted = None;
    while !loci.is_empty() {
        inverse.loci = loci.iter().map(|s| locus(*s)).collect();
        let Some((p, sol, jac, rss)) = inverse.fit(&balance, options.iterations) else {
            break;
        };
        let weakest = (0..loci.len())
            .map(|k| (k, p[2 * k].hypot(p[2 * k + 1])))
            .min_by(|a, b| a.1.total_cmp(&b.1));
        match weakest {
            Some((k, f)) if f < MIN_CONTACT_FORCE_N && loci.len() > 1 => {
                loci.remove(k);
            }
            _ => {
                fitted = Some((p, sol, jac, rss));
                break;
            }
        }
    }

    let Some((p, _sol, jac, rss)) = fitted else {
        return summarize(
            shape,
            FittedLoads {
                contacts: Vec::new(),
                moment_about_port_nmm: Vector3::zeros(),
                design: DMatrix::zeros(balance.rows(), 0),
                unit_forces: Vec::new(),
                rss: balance.rhs.norm_squared(),
                tip_from_s: 1.0,
                residual_nmm: None,
                row_variance: None,
                friction_n: Vector3::zeros(),
            },
            effective_samples(shape),
            options.ei_rel_uncertainty,
            &tip_moment,
        );
    };
    let mut contacts = Vec::new();
    let mut unit_forces = Vec::new();
    let mut moment_about_port_nmm = Vector3::zeros();
    let mut balance_design = DMatrix::zeros(balance.rows(), 2 * loci.len());
    let mut friction_n = Vector3::zeros();
    let mut friction_moments = DVector::zeros(balance.rows());
    for (k, locus) in inverse.loci.iter().enumerate() {
        let force = locus.force_n(p[2 * k], p[2 * k + 1]);
        let friction = locus.friction_n(p[2 * k], p[2 * k + 1]);
        let position = locus.position;
        moment_about_port_nmm += (position - port.position_mm).cross(&force);
        friction_n += friction;
        friction_moments += balance.point_force_moments(locus.s, &position, &friction);
        unit_forces.extend(locus.normal_axes);
        contacts.push(Contact {
            s: locus.s,
            position_mm: position,
            force_n: force,
        });
        // The balance's columns of this load, to report its residual.
        let station = Station::at(shape, locus.s);
        let block = point_load_columns(&balance, &station);
        for c in 0..2 {
            // point_load_columns uses the locus's own d2, d3: the same axes.
            balance_design.set_column(2 * k + c, &block.column(c));
        }
    }
    let moment_fit = &balance_design * &p + friction_moments - &balance.rhs;
    let residual_nmm = (moment_fit.norm_squared() / balance.rows() as f64).sqrt();
    summarize(
        shape,
        FittedLoads {
            contacts,
            moment_about_port_nmm,
            design: jac,
            unit_forces,
            rss,
            tip_from_s: 1.0 - options.min_separation,
            residual_nmm: Some(residual_nmm),
            row_variance: None,
            friction_n,
        },
        n_eff,
        options.ei_rel_uncertainty,
        &tip_moment,
    )
}

#[cfg(test)]
mod tests;
