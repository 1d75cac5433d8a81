//! The measured side of the moment balance along the rod, shared by
//! `balance` and `icord` (docs/thesis.md: the well-posed form of iCORD's Eq.
//! 73-76): stations along the fitted centerline with their normal-plane
//! axes, the bending moment EI u there (less a known tip moment), the
//! effective sample size of the fit, and the assembly of the port's force,
//! moment and uncertainty from fitted loads.

use super::{Contact, ForceEstimate};
use crate::catheter::TipCurve;
use crate::shape::{FittedModel, Shape};
use nalgebra::{DMatrix, DVector, Vector3};

/// A point on the fitted centerline with its normal-plane axes.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Station {
    pub s: f64,
    pub position: Vector3<f64>,
    pub d2: Vector3<f64>,
    pub d3: Vector3<f64>,
}

impl Station {
    pub fn at(shape: &Shape, s: f64) -> Station {
        Station::of(shape.sample(s))
    }

    /// [`Station::at`] to 10 um along the curve ([`Shape::sample_near`]):
    /// the loci a search tries.
    pub fn near(shape: &Shape, s: f64) -> Station {
        Station::of(shape.sample_near(s))
    }

    fn of(x: crate::shape::ShapeSample) -> Station {
        Station {
            s: x.s,
            position: x.position_mm,
            d2: x.frame.d2,
            d3: x.frame.d3,
        }
    }
}

/// The evaluation stations and the measured moment's components there.
pub(crate) struct Balance {
    pub stations: Vec<Station>,
    /// Measured moment minus the known tip moment, as 2 J components
    /// (along d2, d3 of each station), N*mm.
    pub rhs: DVector<f64>,
    /// Each station's cell, when its moments (measured and modelled) are
    /// the means over it ([`Balance::into_cell_means`]); None: the
    /// values at the stations.
    pub cells: Option<Vec<Cell>>,
}

/// The stretch of centerline a station's moment is the mean over, its
/// positions at its ends and midway (a quadratic in s between them).
#[derive(Debug, Clone, Copy)]
pub(crate) struct Cell {
    pub from_s: f64,
    pub to_s: f64,
    pub positions: [Vector3<f64>; 3],
}

impl Cell {
    /// The integral of the centerline's position over the cell's first
    /// share `t` (in units of the cell's length), by the quadratic through
    /// its three positions: Simpson's rule's mean at t = 1.
    fn position_integral(&self, t: f64) -> Vector3<f64> {
        let (t2, t3) = (t * t, t * t * t);
        let weights = [
            2.0 * (t3 / 3.0 - 0.75 * t2 + 0.5 * t),
            -4.0 * (t3 / 3.0 - 0.5 * t2),
            2.0 * (t3 / 3.0 - 0.25 * t2),
        ];
        self.positions.iter().zip(weights).map(|(p, w)| p * w).sum()
    }
}

/// The mean bending vector over a cell whose tangent turns from `a` to
/// `b` over `cell_mm`, 1/mm: the rotation between them over the length.
fn mean_bending_per_mm(a: &Vector3<f64>, b: &Vector3<f64>, cell_mm: f64) -> Vector3<f64> {
    if cell_mm <= 0.0 {
        return Vector3::zeros();
    }
    let axis = a.cross(b);
    let sine = axis.norm();
    let rotation = if sine > 1e-12 {
        axis * (sine.atan2(a.dot(b)) / sine)
    } else {
        axis
    };
    rotation / cell_mm
}

impl Balance {
    /// Where a pre-curved tip's rest curvature starts, in s, when it spans
    /// two or more of the stations (see [`Balance::rest_columns`]).
    pub fn rest_onset(&self, shape: &Shape, tip_curve: Option<TipCurve>) -> Option<f64> {
        tip_curve.and_then(|curve| {
            let from_s = 1.0 - curve.length_mm / shape.length_mm();
            let on_curve = self.stations.iter().filter(|st| st.s >= from_s).count();
            (on_curve >= 2).then_some(from_s)
        })
    }

    /// A pre-curved tip's rest moment EI u0 over its distal length, in an
    /// unknown plane: two free components (2 J rows; the fitted frame turns
    /// little along a planar curve). A curve over fewer than two stations
    /// bends nothing they see (its integrated columns vanish, and projecting
    /// their arbitrary direction out would remove signal): left out.
    pub fn rest_columns(&self, shape: &Shape, tip_curve: Option<TipCurve>) -> Option<DMatrix<f64>> {
        self.rest_onset(shape, tip_curve).map(|from_s| {
            DMatrix::from_fn(self.rows(), 2, |r, c| {
                let station = &self.stations[r / 2];
                f64::from(station.s >= from_s && r % 2 == c)
            })
        })
    }

    /// J stations evenly over [s_min, s_max]: m = EI (u2 d2 + u3 d3) less
    /// the tip moment's components.
    pub fn measure(
        shape: &Shape,
        ei_nmm2: f64,
        tip_moment_nmm: &Vector3<f64>,
        s_min: f64,
        s_max: f64,
        j: usize,
    ) -> Balance {
        let mut stations = Vec::with_capacity(j);
        let mut rhs = DVector::zeros(2 * j);
        for k in 0..j {
            let s = s_min + (s_max - s_min) * k as f64 / (j - 1) as f64;
            let x = shape.sample(s);
            let (d2, d3, u) = (x.frame.d2, x.frame.d3, x.bending_u_per_mm);
            rhs[2 * k] = ei_nmm2 * u.y - tip_moment_nmm.dot(&d2);
            rhs[2 * k + 1] = ei_nmm2 * u.z - tip_moment_nmm.dot(&d3);
            stations.push(Station {
                s,
                position: x.position_mm,
                d2,
                d3,
            });
        }
        Balance {
            stations,
            rhs,
            cells: None,
        }
    }

    /// These stations with each one's moment the mean over its cell
    /// (halfway to its neighbours): EI times the rotation of the
    /// fitted tangent across the cell over its length. Point values alias
    /// what the fit's curvature does between stations (a fit that follows
    /// noise correlated along the curve wiggles on a shorter scale) into
    /// moments the misfit integrates as if they held over the whole cell;
    /// the cells' rotations add up to the fit's own. A load's moments are
    /// then the cells' means too ([`Balance::arm`]).
    pub fn into_cell_means(
        mut self,
        shape: &Shape,
        ei_nmm2: f64,
        tip_moment_nmm: &Vector3<f64>,
    ) -> Balance {
        let j = self.stations.len();
        let (s_min, s_max) = (self.stations[0].s, self.stations[j - 1].s);
        let step = (s_max - s_min) / (j - 1) as f64;
        let bounds: Vec<f64> = (0..=j)
            .map(|k| (s_min + (k as f64 - 0.5) * step).clamp(s_min, s_max))
            .collect();
        let ends: Vec<crate::shape::ShapeSample> =
            bounds.iter().map(|&s| shape.sample(s)).collect();
        let cells: Vec<Cell> = (0..j)
            .map(|k| Cell {
                from_s: bounds[k],
                to_s: bounds[k + 1],
                positions: [
                    ends[k].position_mm,
                    shape.sample(0.5 * (bounds[k] + bounds[k + 1])).position_mm,
                    ends[k + 1].position_mm,
                ],
            })
            .collect();
        let length_mm = shape.length_mm();
        for (k, station) in self.stations.iter().enumerate() {
            let cell_mm = (cells[k].to_s - cells[k].from_s) * length_mm;
            let (a, b) = (&ends[k].frame.d1, &ends[k + 1].frame.d1);
            let bending = mean_bending_per_mm(a, b, cell_mm) * ei_nmm2;
            self.rhs[2 * k] = (bending - tip_moment_nmm).dot(&station.d2);
            self.rhs[2 * k + 1] = (bending - tip_moment_nmm).dot(&station.d3);
        }
        self.cells = Some(cells);
        self
    }

    /// The arm r of a point force at `s`, `position` about station `k`:
    /// its moment there is r x f. Without cells, the arm from the station
    /// when the force is distal of it; with them, the mean arm over the
    /// cell, the part of the cell distal of the force counting none (so
    /// the moment grows continuously as the force moves through).
    fn arm(&self, k: usize, s: f64, position: &Vector3<f64>) -> Option<Vector3<f64>> {
        self.arm_terms(k, s)
            .map(|(share, offset)| position * share - offset)
    }

    /// [`Balance::arm`] as `share` x position less `offset`: (1, station)
    /// without cells; with them (1, cell mean) once the force is past the
    /// cell, (t, integral over its first share t) while it is in it.
    pub(crate) fn arm_terms(&self, k: usize, s: f64) -> Option<(f64, Vector3<f64>)> {
        match &self.cells {
            None => (s > self.stations[k].s).then(|| (1.0, self.stations[k].position)),
            Some(cells) => {
                let cell = &cells[k];
                (s > cell.from_s).then(|| {
                    let share = ((s - cell.from_s) / (cell.to_s - cell.from_s)).min(1.0);
                    (share, cell.position_integral(share))
                })
            }
        }
    }

    pub fn rows(&self) -> usize {
        self.rhs.len()
    }

    /// The 2 J moment components a point force `force_n` at `s`, `position`
    /// makes about the stations proximal of it (N*mm).
    pub fn point_force_moments(
        &self,
        s: f64,
        position: &Vector3<f64>,
        force_n: &Vector3<f64>,
    ) -> DVector<f64> {
        let mut moments = DVector::zeros(self.rows());
        for (row, st) in self.stations.iter().enumerate() {
            if let Some(arm) = self.arm(row, s, position) {
                let m = arm.cross(force_n);
                moments[2 * row] = m.dot(&st.d2);
                moments[2 * row + 1] = m.dot(&st.d3);
            }
        }
        moments
    }
}

/// The 2 J x 2 block of one locus: normal components (n1, n2) of its force
/// and the moments they make about each station distal-ward.
pub(crate) fn point_load_columns(balance: &Balance, locus: &Station) -> DMatrix<f64> {
    let Station {
        s: sigma,
        position: c_i,
        d2: n1,
        d3: n2,
    } = *locus;
    let j = balance.stations.len();
    let mut block = DMatrix::zeros(2 * j, 2);
    for (row, station) in balance.stations.iter().enumerate() {
        let (d2, d3) = (station.d2, station.d3);
        let Some(arm) = balance.arm(row, sigma, &c_i) else {
            continue;
        };
        for (col, n) in [n1, n2].iter().enumerate() {
            let moment = arm.cross(n);
            block[(2 * row, col)] = moment.dot(&d2);
            block[(2 * row + 1, col)] = moment.dot(&d3);
        }
    }
    block
}

/// Curvature a fitted centerline of stereo-noise points cannot resolve,
/// 1/mm: the ceiling of [`curvature_resolution_per_mm`].
pub(crate) const CURVATURE_RESOLUTION_PER_MM: f64 = 1e-4;

/// Curvature below which a fitted centerline says nothing, 1/mm: its
/// residual over the square of its resolved length scale,
/// r_rms (n_eff / L)^2, at most [`CURVATURE_RESOLUTION_PER_MM`] (stereo
/// noise reaches it) and at least 1e-8 / mm. A clean frame of a stiff
/// catheter bends by 1e-4 / mm under tens of mN: a fixed floor there would
/// hide every load.
pub(crate) fn curvature_resolution_per_mm(shape: &Shape) -> f64 {
    let scale = effective_samples(shape) / shape.length_mm();
    (shape.report.residual_rms_mm * scale * scale).clamp(1e-8, CURVATURE_RESOLUTION_PER_MM)
}

/// Smallest contact force reported, N (a tenth of the thesis's 0.1 N peak
/// threshold).
pub(crate) const MIN_CONTACT_FORCE_N: f64 = 0.01;

/// Effective number of independent observations: two bending components
/// per effective parameter of the shape fit.
pub(crate) fn effective_samples(shape: &Shape) -> f64 {
    let dof = match &shape.report.model {
        FittedModel::Bezier { degree, .. } => (*degree + 1) as f64,
        FittedModel::Composite { effective_dof, .. } => *effective_dof,
    };
    2.0 * dof.max(2.0)
}

/// Standard deviations a contact's force must exceed.
pub(crate) const SIGNIFICANCE: f64 = 3.0;

/// Which standard deviation a contact's force is tested against.
#[derive(Debug, Clone, Copy)]
pub(crate) enum ForceSpread {
    /// Along the force's own direction (its direction may be less certain
    /// than its size).
    AlongForce,
    /// Of both components together (the trace of its covariance).
    Total,
}

/// Whether every coefficient pair (one contact's two normal components) of
/// the least-squares solution `x` of design `a` is at least `min_force_n`
/// and exceeds `SIGNIFICANCE` standard deviations, `variance` the variance
/// of a row of `a`: a pair of large opposite forces that only fits noise is
/// not significant.
pub(crate) fn contacts_significant(
    a: &DMatrix<f64>,
    x: &DVector<f64>,
    variance: f64,
    spread: ForceSpread,
    min_force_n: f64,
) -> bool {
    contact_significance(a, x, variance, spread).is_some_and(|z| {
        z.iter()
            .enumerate()
            .all(|(k, z)| x[2 * k].hypot(x[2 * k + 1]) >= min_force_n && *z >= SIGNIFICANCE)
    })
}

/// Each contact's force in standard deviations (see
/// [`contacts_significant`]); None when the design is singular.
pub(crate) fn contact_significance(
    a: &DMatrix<f64>,
    x: &DVector<f64>,
    variance: f64,
    spread: ForceSpread,
) -> Option<Vec<f64>> {
    let p = x.len();
    let inverse = (a.transpose() * a).try_inverse()?;
    Some(
        (0..p / 2)
            .map(|k| {
                let f = x[2 * k].hypot(x[2 * k + 1]);
                let var = match spread {
                    ForceSpread::AlongForce => {
                        let (u, v) = (x[2 * k] / f.max(1e-300), x[2 * k + 1] / f.max(1e-300));
                        u * u * inverse[(2 * k, 2 * k)]
                            + 2.0 * u * v * inverse[(2 * k, 2 * k + 1)]
                            + v * v * inverse[(2 * k + 1, 2 * k + 1)]
                    }
                    ForceSpread::Total => inverse[(2 * k, 2 * k)] + inverse[(2 * k + 1, 2 * k + 1)],
                } * variance;
                f / var.max(1e-300).sqrt()
            })
            .collect(),
    )
}

/// Bayesian information criterion of a least-squares fit.
pub(crate) fn bic(rss: f64, n: f64, parameters: usize) -> f64 {
    n * (rss.max(1e-300) / n).ln() + parameters as f64 * n.ln()
}

/// Fitted loads, ready to be summed at the port.
pub(crate) struct FittedLoads {
    pub contacts: Vec<Contact>,
    /// Sum over the loads of their moment about the port, N*mm.
    pub moment_about_port_nmm: Vector3<f64>,
    /// The design matrix (2 J x p) the coefficients were solved with.
    pub design: DMatrix<f64>,
    /// Force on the catheter per unit of each coefficient (p vectors).
    pub unit_forces: Vec<Vector3<f64>>,
    /// Residual sum of squares, N^2*mm^2.
    pub rss: f64,
    /// Contacts at or beyond this s are the tip load.
    pub tip_from_s: f64,
    /// The moment-balance misfit to report, N*mm, when `rss` is not one
    /// (a method that fits positions); default sqrt(rss / rows).
    pub residual_nmm: Option<f64>,
    /// The variance of each design row, when the method knows it (in the
    /// design's units squared); the misfit's (`rss` over the fit's
    /// effective samples) when that is larger or this is None.
    pub row_variance: Option<f64>,
    /// The contacts' total kinetic friction (included in their forces), N.
    pub friction_n: Vector3<f64>,
}

/// The estimate from fitted loads: port force and moment by equilibrium,
/// the fit's uncertainty through the normal equations (inflated for the
/// correlated stations, `n_eff`), the stiffness's and the contact model's
/// ([`super::model_sigma_n`]) in quadrature.
pub(crate) fn summarize(
    shape: &Shape,
    loads: FittedLoads,
    n_eff: f64,
    ei_rel_uncertainty: f64,
    tip_moment_nmm: &Vector3<f64>,
) -> ForceEstimate {
    let rows = loads.design.nrows().max(1);
    let scale = rows as f64 / n_eff;
    let total: Vector3<f64> = loads.contacts.iter().map(|c| c.force_n).sum();
    let base_force_n = -total;
    let port = shape.sample(0.0);
    let base_moment_nmm = -(loads.moment_about_port_nmm + tip_moment_nmm);
    let insertion_force_n = base_force_n.norm();
    let tip_force_n = loads
        .contacts
        .iter()
        .filter(|c| c.s >= loads.tip_from_s)
        .map(|c| c.force_n)
        .sum();
    let p = loads.design.ncols();
    let uncertainty_n = (p > 0).then(|| {
        let dof = (n_eff - p as f64).max(1.0);
        let sigma2 = loads.rss / scale / dof;
        let a = &loads.design;
        // The rows' variance is the points' noise, or the misfit's when
        // larger (correlated noise, a model that does not follow the rod):
        // the covariance scaled by the reduced chi-square.
        let row_variance = loads
            .row_variance
            .map_or(sigma2 * scale, |v| v.max(sigma2 * scale));
        let covariance = (a.transpose() * a)
            .try_inverse()
            .map(|inv| inv * row_variance)
            .unwrap_or_else(|| DMatrix::zeros(p, p));
        let direction = if insertion_force_n > 0.0 {
            base_force_n / insertion_force_n
        } else {
            Vector3::zeros()
        };
        // base = -sum(coefficient * unit force).
        let gradient = DVector::from_fn(p, |c, _| -direction.dot(&loads.unit_forces[c]));
        let fit_var = (gradient.transpose() * covariance * &gradient)[(0, 0)].max(0.0);
        (fit_var
            + (ei_rel_uncertainty * insertion_force_n).powi(2)
            + super::model_sigma_n(loads.contacts.len()).powi(2))
        .sqrt()
    });
    ForceEstimate {
        insertion_force_n,
        axial_force_n: base_force_n.dot(&port.frame.d1),
        base_force_n,
        base_moment_nmm,
        contacts: loads.contacts,
        tip_force_n,
        friction_n: loads.friction_n,
        residual_nmm: loads
            .residual_nmm
            .unwrap_or_else(|| (loads.rss / rows as f64).sqrt()),
        uncertainty_n,
    }
}

pub use super::position_metric::PortPrior;
pub(crate) use super::position_metric::{MisfitNoise, PointOffsets, PositionMetric};

#[cfg(test)]
mod tests {
    use super::*;
    use crate::shape::{fit, FitOptions};

    const EI: f64 = 715.7;

    /// A planar wave, 120 mm along x, its curvature changing sign every
    /// 30 mm: 400 noise-free points.
    fn wave() -> Shape {
        let points: Vec<[f64; 3]> = (0..400)
            .map(|k| {
                let x = 120.0 * k as f64 / 399.0;
                [x, 6.0 * (std::f64::consts::TAU * x / 60.0).sin(), 0.0]
            })
            .collect();
        fit(&points, &FitOptions::default()).expect("a smooth wave fits")
    }

    /// Eight stations over the first 60 % of the wave.
    fn stations(shape: &Shape) -> Balance {
        Balance::measure(shape, EI, &Vector3::zeros(), 0.0, 0.6, 8)
    }

    /// The tangent's rotation about z over the stations' span, rad, as the
    /// balance's moments say (each station's over its cell, or by the
    /// trapezoid between stations), and as the fit's tangents turn.
    fn rotations(shape: &Shape, balance: &Balance) -> (f64, f64) {
        let about_z = |k: usize| {
            let st = &balance.stations[k];
            (st.d2 * balance.rhs[2 * k] + st.d3 * balance.rhs[2 * k + 1]).z / EI
        };
        let length = shape.length_mm();
        let said = match &balance.cells {
            Some(cells) => (0..cells.len())
                .map(|k| about_z(k) * (cells[k].to_s - cells[k].from_s) * length)
                .sum(),
            None => (1..balance.stations.len())
                .map(|k| {
                    let h = (balance.stations[k].s - balance.stations[k - 1].s) * length;
                    0.5 * (about_z(k - 1) + about_z(k)) * h
                })
                .sum(),
        };
        let angle = |k: usize| {
            let t = shape.sample(balance.stations[k].s).frame.d1;
            t.y.atan2(t.x)
        };
        (said, angle(balance.stations.len() - 1) - angle(0))
    }

    /// Eight stations over 72 mm of the wave: their point values miss what
    /// the curvature does between them, their cells' means add up to the
    /// fit's own rotation.
    #[test]
    fn cell_means_add_up_to_the_fitted_rotation_where_point_values_alias() {
        let shape = wave();
        let (said, fitted) = rotations(&shape, &stations(&shape));
        assert!(
            (said - fitted).abs() > 0.05,
            "point values {said} against {fitted}"
        );
        let cells = stations(&shape).into_cell_means(&shape, EI, &Vector3::zeros());
        let (said, fitted) = rotations(&shape, &cells);
        assert!(
            (said - fitted).abs() < 1e-6,
            "cells {said} against {fitted}"
        );
    }

    /// A load's cell moment grows from nothing as it enters a cell to the
    /// mean arm's as it leaves, with no step on the way, and beyond the
    /// cell its arm is from the cell's mean position.
    #[test]
    fn a_loads_cell_moment_grows_continuously_through_the_cell() {
        let shape = wave();
        let balance = stations(&shape).into_cell_means(&shape, EI, &Vector3::zeros());
        let cell = balance.cells.as_ref().expect("cells")[3];
        let column = |s: f64| point_load_columns(&balance, &Station::at(&shape, s));
        let rows = |m: &DMatrix<f64>| m.rows(6, 2).into_owned();
        let entering = rows(&column(cell.from_s + 1e-6));
        assert!(entering.norm() < 1e-3, "entering: {entering}");
        let inside = rows(&column(cell.to_s - 1e-6));
        let beyond = rows(&column(cell.to_s + 1e-6));
        assert!(
            (&inside - &beyond).norm() < 1e-3 * beyond.norm(),
            "{inside} against {beyond}"
        );
        let far = Station::at(&shape, 0.9);
        let [a, m, b] = cell.positions;
        let moment = (far.position - (a + 4.0 * m + b) / 6.0).cross(&far.d2);
        let station = balance.stations[3];
        let block = column(0.9);
        assert!((block[(6, 0)] - moment.dot(&station.d2)).abs() < 1e-9);
        assert!((block[(7, 0)] - moment.dot(&station.d3)).abs() < 1e-9);
    }
}
